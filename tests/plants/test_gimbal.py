"""Gimbal bench (seed 002): energy, kinematics, linearization, stops, load, registry."""

import dataclasses

import numpy as np
import pytest

from plants.disturbances import Disturbances, Load
from plants.discretize import zoh
from plants.gimbal import GimbalBench, GimbalParams, JointParams
from plants.linearize import linearize
from plants.registry import build
from plants.rotations import euler_rate_matrix, matrix_to_euler_zyx
from plants.simulate import Simulator
from rig.config import load


def frictionless(**kw) -> GimbalParams:
    base = dict(
        outer=JointParams(inertia_kgm2=(0.03, 0.02, 0.05)),
        inner=JointParams(inertia_kgm2=(0.02, 0.012, 0.015)),
        bar=JointParams(inertia_kgm2=(0.002, 0.003, 0.001)),
        com_offset_m=(0.01, -0.004, 0.02),
    )
    return GimbalParams(**{**base, **kw})


@pytest.mark.parametrize("order", ["zxy", "zyx"])
def test_frictionless_gimbal_conserves_energy(order):
    plant = GimbalBench(frictionless(joint_order=order))
    sim = Simulator(plant, 1e-3)
    sim.x[0:6] = [0.1, 0.2, -0.1, 0.8, 0.5, -0.6]
    e0 = plant.energy(0.0, sim.x)
    sim.advance_to(1.5)
    assert np.max(np.abs(sim.x[3:6])) > 0.1  # it kept moving
    # RK4 at 1 ms: stated tolerance 1e-9 relative over 1.5 s (observed ~1e-13)
    assert abs(plant.energy(1.5, sim.x) - e0) < 1e-9 * abs(e0)


def test_friction_dissipates_energy():
    p = dataclasses.replace(frictionless(), inner=JointParams(inertia_kgm2=(0.02, 0.012, 0.015), viscous_nms=0.01, coulomb_nm=0.005))
    plant = GimbalBench(p)
    sim = Simulator(plant, 1e-3)
    sim.x[3:6] = [0.0, 0.5, 0.0]
    e0 = plant.energy(0.0, sim.x)
    sim.advance_to(2.0)
    assert plant.energy(2.0, sim.x) < e0 - 1e-4


def test_zyx_joint_angles_are_zyx_euler_angles_and_rates_follow_the_euler_map():
    plant = GimbalBench(frictionless(joint_order="zyx"))
    x = plant.initial_state()
    x[0:6] = [0.4, -0.3, 0.2, 0.3, -0.7, 0.5]  # joints: yaw ψ, pitch θ, roll φ
    rpy = matrix_to_euler_zyx(plant.attitude(x))
    assert np.allclose(rpy, [0.2, -0.3, 0.4])
    # seed 002 Euler-rate map applied to the body rates gives the joint rates back
    eul_rates = euler_rate_matrix(0.2, -0.3) @ plant.body_rates(x)
    assert np.allclose(eul_rates, [0.5, -0.7, 0.3])


def test_bench_joint_order_agrees_with_euler_to_first_order():
    plant = GimbalBench(frictionless())  # zxy: yaw, roll, pitch
    x = plant.initial_state()
    x[0:3] = [0.0, 0.01, 0.02]
    rpy = matrix_to_euler_zyx(plant.attitude(x))
    assert np.allclose(rpy, [0.01, 0.02, 0.0], atol=3e-4)  # first order: the same angles
    assert rpy[2] == pytest.approx(0.01 * 0.02, rel=0.01)  # second order: yaw ≈ φθ, not a ZYX gimbal


def test_small_signal_roll_pitch_response_matches_linearization():
    cfg, _ = load("rigs/gimbal-quad.toml", ["plant.inner.coulomb_nm=0.0", "plant.bar.coulomb_nm=0.0", "plant.outer.coulomb_nm=0.0", "plant.esc.delay_s=0.0"])
    plant = build(cfg.plant)
    x0, u0 = plant.operating_point()
    ss = linearize(plant, x0, u0)
    dt = 1e-3
    ad, bd = zoh(ss, dt)
    unit = 1000.0 if plant.params.esc.command == "us" else 1.0  # ESC command span: 1000 µs or 1 (normalized)
    du = 0.002 * unit * np.array([1.0, -1.0, -1.0, 1.0])  # roll-ish (X layout) pulse
    du2 = 0.002 * unit * np.array([1.0, 1.0, -1.0, -1.0])  # pitch-ish
    sim = Simulator(plant, dt)
    sim.x = x0.copy()
    dx = np.zeros_like(x0)
    worst, peak = 0.0, 0.0
    for k in range(2000):
        u = u0 + (du if k < 300 else du2 if k < 600 else 0.0)
        sim.set_input(u)
        sim.advance_to((k + 1) * dt)
        dx = ad @ dx + bd @ (u - u0)
        worst = max(worst, float(np.max(np.abs(sim.x[0:3] - x0[0:3] - dx[0:3]))))
        peak = max(peak, float(np.max(np.abs(dx[1:3]))))
    assert peak > 1e-3  # roll and pitch really moved (mrad)
    assert worst < 0.02 * peak  # within 2 % of the excursion


def test_stop_holds_the_roll_joint_near_its_limit():
    p = dataclasses.replace(frictionless(), inner=JointParams(inertia_kgm2=(0.02, 0.012, 0.015), limit_rad=0.2))
    plant = GimbalBench(p)
    sim = Simulator(plant, 1e-3)
    sim.x[4] = 3.0  # throw the roll ring against its stop
    sim.advance_to(1.0)
    assert abs(sim.x[1]) < 0.2 + 0.1


def test_asymmetric_load_tilts_after_attach_time():
    load = Load(mass_kg=0.1, position_m=(0.16, 0.16, 0.0), attach_s=0.2)
    plant = GimbalBench(frictionless(disturbances=Disturbances(load=load), com_offset_m=(0.0, 0.0, 0.02)))
    sim = Simulator(plant, 1e-3)
    sim.advance_to(0.2)
    assert np.allclose(sim.x[0:3], 0.0)
    sim.advance_to(0.5)
    # load on +x, +y (front right, NED): gravity rolls right (+φ) and pitches down (−θ)
    assert sim.x[1] > 1e-3 and sim.x[2] < -1e-3


def test_tilt_birotor_on_the_gimbal_has_servo_inputs():
    cfg, _ = load("rigs/gimbal-quad.toml", ["plant.frame.layout=tilt_birotor_y", "plant.frame.arm_m=0.1"])
    plant = build(cfg.plant)
    assert [s.name for s in plant.inputs] == ["motor1", "motor2", "tilt1", "tilt2"]
    x, u = plant.operating_point()
    assert np.max(np.abs(plant.f(0, x, u, plant.params))) < 1e-9
    u[2:] = 0.1  # both tilted forward: the drag-torque reaction now has a roll component
    sim = Simulator(plant, 1e-3)
    sim.x = x
    sim.set_input(u)
    sim.advance_to(0.5)
    assert np.all(sim.x[6:8] > 0)
    assert plant.input_delays_s()[2] == pytest.approx(0.018)
