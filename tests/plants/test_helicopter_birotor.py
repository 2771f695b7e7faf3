"""Helicopter static-map, closed-loop range and 3-DOF models (seed 003), tilt-birotor (seed 002)."""

import numpy as np
import pytest

from plants.helicopter_3dof import Helicopter3Dof, Helicopter3DofParams
from plants.helicopter_static import HelicopterStaticMap, StaticMapParams, fit_static_map, static_map
from plants.linearize import ctrb_rank, linearize, obsv_rank
from plants.registry import build
from plants.simulate import Simulator
from rig.config import load
from rig.errors import ConfigError

HELICOPTER = "rigs/helicopter.toml"

TABLE_5_1_V = np.array([-0.6, -0.4, 0, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8, 2.0, 2.2, 2.4, 2.6, 2.8, 3.0, 3.2, 3.4, 3.5])
TABLE_5_1_THETA = np.array([0.0519, 0.0399, 0.0486, 0.0376, 0.0418, 0.0192, -0.0128, -0.0212, -0.0517, -0.0989, -0.1471, -0.1826, -0.2352, -0.2915, -0.3720, -0.4374, -0.5396, -0.6174, -0.7444, -0.8412])


def test_refit_static_map_beats_the_printed_one():
    lifted = TABLE_5_1_V >= 0.8  # below 0.8 V the arm rests on its stop (θ ≈ 0.04 whatever v)
    v, th = TABLE_5_1_V[lifted], TABLE_5_1_THETA[lifted]
    printed_rms = np.sqrt(np.mean((static_map(th, -3.4155, 0.8179, -0.3001) - v) ** 2))
    coef, rms = fit_static_map(v, th, (-3.4155, 0.8179, -0.3001))
    # seed 003 (5.25) as printed misses the table by ~0.5 V rms; the refit (the rig-file defaults) by < 0.1 V
    assert printed_rms > 0.4 and rms < 0.1
    defaults = StaticMapParams()
    assert coef == pytest.approx([defaults.map_amplitude_v, defaults.map_gain, defaults.map_phase_rad], abs=2e-3)


def test_static_map_plant_settles_on_the_table():
    plant = HelicopterStaticMap(StaticMapParams())
    for v, theta in [(2.0, -0.1826), (3.0, -0.5396)]:
        sim = Simulator(plant, 0.01)
        sim.x[0] = -theta  # start on the table point (positive-up elevation)
        sim.set_input([v])
        sim.advance_to(120.0)
        assert sim.output(noisy=False)[0] == pytest.approx(-theta, abs=0.06)  # map residual ≤ 0.1 V ≈ 0.05 rad
    x, u = plant.operating_point()
    assert np.all(np.real(np.linalg.eigvals(linearize(plant).A)) < 0)  # stable on the rising branch


def test_helicopter_3dof_hover_and_coupling():
    cfg, _ = load("rigs/helicopter-3dof.toml")
    plant = build(cfg.plant)
    x, u = plant.operating_point()
    assert u[0] == pytest.approx(1.0, abs=0.01)  # level arm at 1.0 V per motor (Table 5.1 at θ ≈ 0)
    assert np.max(np.abs(plant.f(0, x, u, plant.params))) < 1e-12
    ss = linearize(plant)
    assert ctrb_rank(ss) == 8 and obsv_rank(ss) == 8
    # differential voltage pitches; pitch then drives travel (through the thrust's horizontal part)
    sim = Simulator(plant, 0.01)
    sim.x = x.copy()
    sim.set_input(u + [0.1, -0.1])
    sim.advance_to(1.0)
    assert sim.x[1] > 0.01 and sim.x[2] > 0.0
    # without stops, 3.5 V per motor holds ≈ 0.84 rad (Table 5.1's last point): the CoM drop was fitted to it
    free = build(load("rigs/helicopter-3dof.toml", ["plant.limits_rad=[0.0, 0.0, 0.0]"])[0].plant)
    x_eq = np.zeros(8)
    x_eq[0], x_eq[6:8] = 0.8412, 3.5
    assert abs(free.f(0, x_eq, np.array([3.5, 3.5]), free.params)[3]) < 5e-3  # ≈ 0.004 rad of angle
    x_eq[0] = 0.6
    assert free.f(0, x_eq, np.array([3.5, 3.5]), free.params)[3] > 0.05  # lower: still lifting


def test_helicopter_common_amplifier_mode_and_saturation():
    plant = Helicopter3Dof(Helicopter3DofParams(input_mode="common"))
    assert [s.name for s in plant.inputs] == ["motor"]
    x = plant.initial_state()
    d_sat = plant.f(0, x, np.array([100.0]), plant.params)
    d_six = plant.f(0, x, np.array([6.0]), plant.params)
    assert np.array_equal(d_sat, d_six)  # ±6 V amplifiers


def test_birotor_hover_and_linearization():
    cfg, _ = load("rigs/birotor-sim.toml")
    plant = build(cfg.plant)
    x, u = plant.operating_point()
    assert u[:2] == pytest.approx([4.905, 4.905])  # m g / 2 with seed 002 Table 5.4
    assert np.max(np.abs(plant.f(0, x, u, plant.params))) < 1e-12
    ss = linearize(plant)
    assert ctrb_rank(ss) == 8 and obsv_rank(ss) == 8
    # θ'' = l U_Δ cos β / I_y: B row of pitch_rate = ±l/I_y = ±5 (Table 5.4: 0.10/0.02)
    assert ss.B[5, :2] == pytest.approx([5.0, -5.0])
    # x'' = −(U_T/m)(β + θ): −g per rad of pitch
    assert ss.A[3, 2] == pytest.approx(-9.81)


def _closed_loop(*sets: str):
    return build(load(HELICOPTER, ["plant.model=helicopter_elevation_closed_loop", *sets])[0].plant)


def test_closed_loop_models_switch_on_the_elevation_and_the_state_stays_continuous():
    """Seed 003 (7.9)–(7.12): the range follows θ, not r; each range's equilibrium is its own b r / a2."""
    plant = _closed_loop()
    assert [plant.range_index(0.15, theta) for theta in (0.0, 0.2806 - 1e-9, 0.2806, 0.5, 0.6, 2.0)] == [0, 0, 1, 2, 3, 3]
    assert plant.range_index(0.45, 0.2) == 0  # an r of range 4 [0.4, 0.5] does not pick range 4
    assert plant.lti() is None  # the range follows the state: integrated through f
    assert plant.identified_elevation_rad() == (0.1431, 0.7041)
    assert plant.slowest_time_constant_s() == pytest.approx(2 / 0.0066)  # range 4's decay (7.12)
    # Held at r = 1 V from rest, θ rises through ranges 1 and 2 towards range 2's equilibrium 0.0095 / 0.0274 = 0.347:
    # θ'' = b r − a1 θ' − a2 θ with the coefficients of the range θ is in.
    sim = Simulator(plant, 0.01)
    sim.set_input([1.0])
    sim.advance_to(1500.0)  # ≈ 5 time constants 2/a1 of range 2
    assert sim.output(noisy=False)[0] == pytest.approx(0.0095 / 0.0274, abs=2e-3)
    x = np.array([0.3, 0.01])
    assert plant.f(0.0, x, np.array([1.0]), plant.params) == pytest.approx([0.01, 0.0095 - 0.0067 * 0.01 - 0.0274 * 0.3])


@pytest.mark.parametrize(("assignment", "message"), [
    ("plant.closed_loop_ranges=[{theta_min=0.1, theta_max=0.2, a1=0.007, a2=0.026, b=0.01}, "
     "{theta_min=0.3, theta_max=0.4, a1=0.007, a2=0.026, b=0.01}]",
     "plant.closed_loop_ranges[1].theta_min: ranges must be contiguous: 0.3 != previous theta_max 0.2"),
    ("plant.closed_loop_ranges=[{theta_min=0.2, theta_max=0.2, a1=0.007, a2=0.026, b=0.01}]",
     "plant.closed_loop_ranges[0].theta_max: must exceed theta_min (0.2)"),
    ("plant.fixed_range=5", "plant.fixed_range: only 4 ranges defined"),
])
def test_bad_closed_loop_ranges_are_refused_by_key(assignment, message):
    with pytest.raises(ConfigError) as err:
        _closed_loop(assignment)
    assert str(err.value).endswith(message)
