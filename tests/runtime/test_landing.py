"""The right-inversion landing (seed 003 ch. 8) on the helicopter rig: three cases, the log, refusals, emulated."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.right_inverse import design
from experiments.base import experiment_class
from experiments.landing import LandingParams, final_fit
from plants import registry
from rig import config, logread, schema
from rig.errors import ConfigError
from rig.plancheck import check_plan
from tests.conftest import HELICOPTER, run_cli, run_experiment

COUNT_RAD = 2 * np.pi / 2048  # one count of the rig's elevation encoder (seed 003 ch. 4)


def land(capsys, tmp_path, *sets, backend="lockstep"):
    out = tmp_path / f"landing-{len(list(tmp_path.iterdir()))}.mcap"
    return run_experiment(capsys, out, "landing", HELICOPTER, *sets, backend=backend), out


@pytest.mark.parametrize(("case", "v_f", "a_f"), [(1, 0.0, 0.0), (2, 0.01, 0.0), (3, 0.01, 0.001)])
def test_each_reference_case_lands_on_target_with_its_final_velocity_and_acceleration(capsys, tmp_path, case, v_f, a_f):
    summary, out = land(capsys, tmp_path, f"experiment.landing.case={case}")
    m = summary["metrics"]
    assert summary["stop_reason"] == "completed"
    assert m["planned_final_velocity_rad_s"] == v_f and m["planned_final_accel_rad_s2"] == a_f
    assert abs(m["final_error_rad"]) < 0.7 * COUNT_RAD  # 1 rad at t_f = 100 s, within a count
    assert m["final_velocity_rad_s"] == pytest.approx(v_f, abs=5e-4)
    # Limited by the 3-mrad encoder counts (with a 2^20-count encoder see the next test): ±4e-4 rad/s².
    assert m["final_accel_rad_s2"] == pytest.approx(a_f, abs=4e-4)
    assert m["knots"] == 1001  # t_f / t1 = 1000 plans, plus the check at t_f
    assert m["max_knot_error_rad"] < 1.5 * COUNT_RAD  # one interval late, as planned, within the encoder's counts
    assert m["saturated_fraction"] == 0.0 and 0.5 < m["max_abs_command"] < 6.0
    # Everything is recomputable from the log: the fit from /sensors, the command from /experiment/landing.
    log = logread.read(out)
    sensors, record = log.channel("/sensors"), log.channel("/experiment/landing")
    t = sensors.times_ns() * 1e-9
    window = np.abs(t - 100.0) <= 3.0 + 1e-9
    theta, velocity, accel = final_fit(t[window] - 100.0, sensors.column("elevation_rad")[window])
    assert (theta - 1.0, velocity, accel) == pytest.approx((m["final_error_rad"], m["final_velocity_rad_s"], m["final_accel_rad_s2"]))
    assert np.max(np.abs(record.column("command_V"))) == pytest.approx(m["max_abs_command"])
    knots = record.column("knot")
    assert int(np.sum(knots)) == 1001 and np.all(np.diff(t[knots]) == pytest.approx(0.1))
    assert np.nanmax(np.abs(record.column("knot_error_rad")[knots][1:])) == pytest.approx(m["max_knot_error_rad"])
    settle = record.column("phase") == "settle"
    commands = log.channel("/commands")
    assert np.ptp(commands.column("motor_V")[logread.cycle_rows(commands)][settle]) == 0.0  # final control held after t_f
    assert log.meta("experiment")["checked_plan"]["excitation"]["identified_range_rad"] == pytest.approx([0.08138, 0.4381], abs=1e-4)


def test_with_a_fine_encoder_the_final_acceleration_is_the_planned_one(capsys, tmp_path):
    summary, _ = land(capsys, tmp_path, "experiment.landing.case=3", "channels.elevation.counts_per_rev=1048576")
    m = summary["metrics"]
    assert abs(m["final_error_rad"]) < 2e-4
    assert m["final_velocity_rad_s"] == pytest.approx(0.01, abs=1e-4)
    assert m["final_accel_rad_s2"] == pytest.approx(0.001, abs=1.5e-4)
    assert m["max_knot_error_rad"] < 1e-3


def test_final_fit_recovers_value_velocity_and_acceleration_across_a_jerk_jump():
    s = np.linspace(-3.0, 3.0, 601)
    theta = 1.0 + 0.01 * s + 0.5e-3 * s**2 + np.where(s > 0, -4e-4 * s**3, 2e-5 * s**3)
    assert final_fit(s, theta) == pytest.approx((1.0, 0.01, 1e-3), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(
    ("assignments", "message"),
    [
        (["experiment.landing.t_final_s=0"], "experiment.landing.t_final_s: 0 s: must be > 0"),
        (["experiment.landing.t1_s=-0.1"], "experiment.landing.t1_s: -0.1 s: must be > 0"),
        (["experiment.landing.t1_s=0.3"], "experiment.landing.t1_s: 0.3 s must divide t_final_s 100 s into ≥ 2 intervals"),
        (["experiment.landing.t1_s=0.02"], "experiment.landing.t1_s: 50 Hz is above 40 Hz (0.8 × Nyquist of the 100-Hz loop)"),
        (["experiment.landing.target_rad=1.3"], "experiment.landing.target_rad: reference range of elevation [0, 1.3] leaves its limits [-1.2, 1.2]"),
        (["experiment.landing.command_limit_v=7"], "experiment.landing.command_limit_v: command range of motor [-7, 7] leaves its limits [-6, 6]"),
        (["experiment.landing.fit_half_window_s=6"], "experiment.landing.fit_half_window_s: 6 s exceeds settle_s 5 s or t_final_s"),
        # the longer of the two parts of the plan is named (it had always been t_final_s)
        (["experiment.landing.settle_s=20000"], "experiment.landing.settle_s: plans 20100 s, more than --max-duration 14400 s"),
        (["experiment.landing.t_final_s=20000", "experiment.landing.t1_s=1"],
         "experiment.landing.t_final_s: plans 20005 s, more than --max-duration 14400 s"),
        (["plant.model=linear"], "plant.model: the landing runs on the helicopter's range models "
                                   "(model 'helicopter_elevation_refined' or 'helicopter_elevation_closed_loop')"),
    ],
)
def test_a_bad_landing_plan_is_refused_with_one_line_and_no_log(tmp_path, capsys, assignments, message):
    out = tmp_path / "never.mcap"
    code, _, err = run_cli(capsys, "run", "landing", "--rig", HELICOPTER, "--out", out, *sum((["--set", a] for a in assignments), []))
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.strip().endswith(message)
    assert not out.exists()


def _experiment(target: float):
    cfg, _ = config.load(HELICOPTER)
    params = schema.load(LandingParams, {**cfg.experiment["landing"], "target_rad": target}, "experiment.landing")
    return experiment_class("landing")(params, registry.build(cfg.plant))


def test_on_the_bench_the_target_must_lie_in_the_identified_range():
    exp = _experiment(1.0)  # seed 003 ch. 8's target: above every range model's equilibrium
    lo, hi = exp.plant.identified_elevation_rad()
    # Equilibria b u / a2 at the ends of range 1 (6.16) and range 6 (6.21).
    assert (lo, hi) == pytest.approx((0.1613 * 0.1458 / 0.2890, 0.2097 * 0.4745 / 0.2271))
    cfg, _ = config.load(HELICOPTER)
    for backend in ("lockstep", "emulated", None):  # simulation: any target inside the envelope
        check_plan(exp.plan(), cfg, backend=backend)
    with pytest.raises(ConfigError, match=r"^experiment.landing.target_rad: 1 rad is outside the identified range \[0.08138, 0.4381\] rad "
                                          r"\(equilibria of the rig's range models\)$"):
        check_plan(exp.plan(), cfg, backend="bench")
    check_plan(_experiment(0.4).plan(), cfg, backend="bench")


def test_the_bench_refuses_the_seeds_target_before_anything_opens(capsys, tmp_path):
    """The refusal comes with the plan check: the board's port (absent here) is never opened and no log is written."""
    out = tmp_path / "landing.mcap"
    code, _, err = run_cli(capsys, "run", "landing", "--rig", HELICOPTER, "--backend", "bench", "--out", out,
                           "--set", f"devices.ioboard.port={tmp_path / 'no-board'}")
    assert code == 2 and err.strip().splitlines() == [
        "rig run: error: experiment.landing.target_rad: 1 rad is outside the identified range [0.08138, 0.4381] rad "
        "(equilibria of the rig's range models)"]
    assert list(tmp_path.iterdir()) == []


def test_a_short_landing_runs_in_emulated_mode(capsys, tmp_path):
    summary, out = land(capsys, tmp_path, "experiment.landing.target_rad=0.05", "experiment.landing.t_final_s=2",
                        "experiment.landing.settle_s=1", "experiment.landing.fit_half_window_s=1", backend="emulated")
    m = summary["metrics"]
    assert summary["stop_reason"] == "completed" and m["knots"] == 21
    assert abs(m["final_error_rad"]) < 2 * COUNT_RAD
    assert logread.read(out).meta("run")["backend"] == "emulated"


CLOSED_LOOP = ("plant.model=helicopter_elevation_closed_loop", "experiment.landing.design=averaged")
FINE_ENCODER = "channels.elevation.counts_per_rev=1048576"  # seed 003 ch. 8 simulated θ unquantized (Simulink)


def test_seed_ch8_lands_on_the_closed_loop_models_with_the_averaged_design(capsys, tmp_path):
    """Seed 003 ch. 8 as it ran: θ 0 → 1 rad at t_f = 100 s, t1 = 0.1 s, plant (7.9)–(7.12) switched on θ, design
    on the mean of their (ρ, ωn, k) — (8.2), whose gains are (8.3) — and θ unquantized, as in its Simulink model."""
    summary, out = land(capsys, tmp_path, *CLOSED_LOOP, FINE_ENCODER)
    m = summary["metrics"]
    assert summary["stop_reason"] == "completed" and m["knots"] == 1001
    assert abs(m["final_error_rad"]) < 1e-5 and abs(m["final_accel_rad_s2"]) < 2e-4
    # Range 4 (7.12) holds θ = 1 rad at r = a2 / b = 2.355 V; the plan never needs the amplifiers' ±6 V.
    assert m["saturated_fraction"] == 0.0 and 0.0219 / 0.0093 < m["max_abs_command"] < 6.0
    # Every range's model differs from the averaged design (range 3's b by 24 %): each knot absorbs its interval's share.
    assert 2e-5 < m["max_knot_error_rad"] < 2e-4
    assert m["identified_range_rad"] == [0.1431, 0.7041]
    log = logread.read(out)
    theta = log.channel("/sensors").column("elevation_rad")
    assert [int(np.argmax(theta >= edge)) > 0 for edge in (0.2806, 0.4638, 0.5632)] == [True] * 3  # through every switch
    assert np.all(log.channel("/experiment/landing").column("range") == 1)  # one design model throughout
    (model,) = log.meta("experiment")["plan"]["models"]
    a1, a2, b = model
    # (8.2) printed (ρ, ωn, k) = (0.0227, 0.1574, 0.4221); the mean of (7.9)–(7.12)'s is (0.02273, 0.15758, 0.42209):
    # ωn differs by 0.0002 (tests/identification/test_schedule.py), so G_B = 1/(k ωn²) is 95.41, printed 95.63 (8.3).
    form = design(np.array([[0.0, 1.0], [-a2, -a1]]), np.array([[0.0], [b]])).form
    assert form.F_B.ravel() == pytest.approx([2.3691, 0.6833], abs=2e-4)
    assert form.G_B[0, 0] == pytest.approx(95.41, abs=0.01) and abs(form.G_B[0, 0] - 95.6258) > 0.2


def test_with_the_seeds_encoder_the_ch8_plan_asks_more_than_the_amplifiers_give_unless_t1_is_longer(capsys, tmp_path):
    """On the bench's 2048-count encoder the same landing fails: b ≈ 0.01 of (7.9)–(7.12) is 18 × smaller than the
    refined models', so re-planning every 0.1 s turns each 3-mrad count into commands of thousands of volts, clamped
    at ±6 V, and the plan is lost. Re-planning every t1 = 1 s lands it within a count."""
    summary, _ = land(capsys, tmp_path, *CLOSED_LOOP)
    m = summary["metrics"]
    assert summary["stop_reason"] == "completed"
    assert m["max_abs_command"] > 100.0 and m["saturated_fraction"] > 0.2 and abs(m["final_error_rad"]) > 0.1
    summary, _ = land(capsys, tmp_path, *CLOSED_LOOP, "experiment.landing.t1_s=1")
    m = summary["metrics"]
    assert m["saturated_fraction"] == 0.0 and m["max_abs_command"] < 6.0
    assert abs(m["final_error_rad"]) < COUNT_RAD and m["max_knot_error_rad"] < 2 * COUNT_RAD


def test_on_the_bench_the_closed_loop_models_bound_the_target_by_their_elevation_ranges(capsys, tmp_path):
    out = tmp_path / "landing.mcap"
    code, _, err = run_cli(capsys, "run", "landing", "--rig", HELICOPTER, "--backend", "bench", "--out", out,
                           "--set", CLOSED_LOOP[0], "--set", f"devices.ioboard.port={tmp_path / 'no-board'}")
    assert code == 2 and err.strip().splitlines() == [
        "rig run: error: experiment.landing.target_rad: 1 rad is outside the identified range [0.1431, 0.7041] rad "
        "(the elevation ranges of the rig's range models)"]
    assert list(tmp_path.iterdir()) == []
