"""Attitude hold on the gimbal bench (``rig run hold``): mixer, Euler-rate derivative, gain design, closed loops.

The closed loops run ``HoldExperiment`` directly on the plant: ``plants.simulate``
steps ``GimbalBench`` built from the rig file's ``[plant]`` (parsed with
``tomllib``, so the runtime's own rig loading is not involved), the loop runs
at the rig's 500 Hz, encoders are quantized to 4096 counts/rev, and the IMU is
``plants.sensors.Imu`` at 100 Hz with its 30 ms delay, white noise, bias walk
and motor vibration. ``TableSensorView`` stands in for the runtime's sensor view.
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from controllers.attitude import matrix_to_euler
from controllers.attitude_design import design_axis
from controllers.attitude_hold import AXES, AttitudeHold, TorqueMixer
from experiments.base import experiment_class
from experiments.hold import HoldExperiment, HoldParams
from plants import allocation, registry
from plants.actuators import esc_speed_target
from plants.gimbal import AXIS_NAMES, GimbalBench
from plants.sensors import Imu, ImuParams, quantize_encoder
from plants.simulate import Simulator
from rig import schema
from rig.errors import ConfigError

RIGS = Path(__file__).parents[2] / "rigs"
QUAD, BIROTOR = RIGS / "gimbal-quad.toml", RIGS / "gimbal-birotor.toml"
LOOP_HZ = 500.0  # rigs/gimbal-birotor.toml rate_hz
RK4_STEP_S = 0.002
COUNTS_PER_REV = 4096  # both rigs' encoder channels
MAG_SCALE = 100.0  # magnetometer channel units per model field unit (the Razor's calibration); the hold normalizes it
IMU_CHANNELS = [f"imu.{s}_{c}" for s in ("gyro", "accel", "mag") for c in "xyz"]
TEN_DEG = math.radians(10.0)


@dataclass
class TableSensorView:
    """A tiny real ``experiments.base.SensorView``: values by name, per-channel ages [s], fresh names."""

    values: dict[str, float]
    ages: dict[str, float]
    fresh: frozenset[str]

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def vector(self, prefix: str) -> np.ndarray:
        return np.array([self.values[f"{prefix}_{c}"] for c in "xyz"])

    def age_s(self, name: str) -> float:
        return self.ages[name]

    def updated(self, name: str) -> bool:
        return name in self.fresh


def rig_document(path: Path, **plant) -> dict:
    """The parsed rig file with ``[plant]`` keys replaced."""
    doc = copy.deepcopy(tomllib.loads(path.read_text()))
    doc["plant"].update(plant)
    return doc


def gimbal(doc: dict) -> GimbalBench:
    return registry.build(registry.load_spec(doc["plant"], "plant"))


def hold_params(doc: dict, **overrides) -> HoldParams:
    return schema.load(HoldParams, {**doc["experiment"]["hold"], **overrides}, "experiment.hold")


@dataclass
class ClosedLoop:
    """One simulated run: the experiment, the true ZYX Euler angles and the records per cycle."""

    experiment: HoldExperiment
    t: np.ndarray
    truth: np.ndarray  # (N, 3) roll, pitch, yaw [rad]
    records: list[dict]
    commands: np.ndarray  # (N, m) in the plant's input order


def close_loop(path: Path, attitude: str, *, seed: int = 0, loop_hz: float = LOOP_HZ) -> ClosedLoop:
    """Run ``hold`` at ``loop_hz`` from 10° off level on every joint for the rig's ``duration_s``."""
    doc = rig_document(path, initial_angles_rad=[TEN_DEG] * 3)
    plant = gimbal(doc)
    experiment = HoldExperiment(hold_params(doc, attitude=attitude), plant)
    imu = Imu(ImuParams(rate_hz=100.0, delay_s=0.030, seed=seed))  # the rigs' Razor rate; seed 002's τ_θ
    joints = [AXIS_NAMES[a] for a in plant.params.joint_order]
    inputs = [s.name for s in plant.inputs]
    dt = 1.0 / loop_hz
    # RK4 steps of 2 ms instead of the plant's 1-ms bound halve the cost; the fastest dynamics (Coulomb
    # smoothing, ≈ −43 1/s on pitch) stay far inside RK4's range: measured ≤ 4e-6° from 1-ms steps
    sim = Simulator(plant, min(dt, RK4_STEP_S), substeps=1)
    values = dict.fromkeys(IMU_CHANNELS, math.nan)
    arrived = dict.fromkeys(IMU_CHANNELS, -math.inf)
    last = None
    n = math.floor(experiment.duration_s() * loop_hz) + 1
    t, truth, records, commands = np.arange(n) * dt, np.zeros((n, 3)), [], np.zeros((n, len(inputs)))
    for k in range(n):
        x = sim.x
        rotation = plant.attitude(x)
        sample = imu.update(t[k], rotation, plant.body_rates(x), None, plant.rotor_speeds(x))
        fresh = frozenset()
        if sample is not None and sample is not last:
            last, fresh = sample, frozenset(IMU_CHANNELS)
            for prefix, vec in (("imu.gyro", sample.gyro), ("imu.accel", sample.accel), ("imu.mag", MAG_SCALE * sample.mag)):
                values.update({f"{prefix}_{c}": float(v) for c, v in zip("xyz", vec)})
            arrived.update(dict.fromkeys(IMU_CHANNELS, t[k]))
        values.update(zip(joints, quantize_encoder(x[0:3], COUNTS_PER_REV).tolist()))
        view = TableSensorView(values, {name: t[k] - a for name, a in arrived.items()}, fresh)
        out, record = experiment.step(float(t[k]), view)
        commands[k] = [out[name] for name in inputs]
        truth[k] = matrix_to_euler(rotation)
        records.append(record)
        sim.set_input(commands[k])
        sim.advance_to(t[k] + dt)
    return ClosedLoop(experiment, t, truth, records, commands)


@pytest.fixture(scope="module")
def runs() -> dict[tuple[str, str], ClosedLoop]:
    return {(rig.stem, mode): close_loop(rig, mode) for rig in (QUAD, BIROTOR) for mode in ("encoders", "imu")}


def scores(error: np.ndarray, t: np.ndarray) -> dict[str, np.ndarray]:
    """RMS, max |e| and mean |e| over the last 1 s, (t_end − 1 s, t_end], of (N, 3) errors at times t."""
    final = t > t[-1] - 1.0 + 1e-9
    assert np.sum(final) == round(1.0 / np.median(np.diff(t)))  # a second's cycles: the closed [t − 1, t] had one more
    return {"rms_error_rad": np.sqrt(np.mean(error**2, axis=0)), "max_abs_error_rad": np.max(np.abs(error), axis=0),
            "final_abs_error_rad": np.mean(np.abs(error[final]), axis=0)}


def metric_array(run: ClosedLoop, key: str) -> np.ndarray:
    metrics = run.experiment.metrics()
    return np.array([metrics[axis][key] for axis in AXES])


def engaged(run: ClosedLoop) -> np.ndarray:
    return np.array([r["engaged"] for r in run.records])


# -- kinematics and the Euler-rate derivative -------------------------------------------------


def test_zxy_joint_angles_are_the_euler_angles_only_to_first_order():
    plant = gimbal(rig_document(QUAD))
    x = plant.initial_state()
    x[0:3] = [0.0, TEN_DEG, TEN_DEG]  # yaw, roll, pitch joints
    euler = np.degrees(matrix_to_euler(plant.attitude(x)))
    # the Euler yaw is ≈ φθ off the yaw joint (1.75° at 10°/10°), roll and pitch ≈ ±0.15° off: hence the conversion
    assert euler == pytest.approx([10.151, 9.847, 1.754], abs=1e-3)


def test_derivative_is_the_euler_rate_of_the_gyro_and_opposes_the_motion():
    plant = gimbal(rig_document(QUAD))
    x = plant.initial_state()
    x[0:6] = [0.1, 0.15, -0.12, 0.05, -0.04, 0.06]  # joint angles and rates (torques below the authority)
    attitude = matrix_to_euler(plant.attitude(x))
    h = 1e-6
    ahead, behind = x.copy(), x.copy()
    ahead[0:3] += h * x[3:6]
    behind[0:3] -= h * x[3:6]
    true_rates = (matrix_to_euler(plant.attitude(ahead)) - matrix_to_euler(plant.attitude(behind))) / (2 * h)
    doc = rig_document(QUAD)
    params = hold_params(doc)
    mixer = TorqueMixer(plant.params.frame, plant.params.esc, plant.params.servo, params.throttle_us)
    hold = AttitudeHold(mixer, kp=params.kp, ki=(0.0, 0.0, 0.0), kd=params.kd)
    hold.step(attitude, plant.body_rates(x), attitude, 0.002)  # rate only: zero angle error
    # torque = −kd · (Euler rate of the gyro) = −kd · d/dt(Euler angles of the true attitude)
    assert hold.torque_nm == pytest.approx(-np.array(params.kd) * true_rates, rel=1e-6)


# -- mixer ------------------------------------------------------------------------------------


def realized_torque(plant: GimbalBench, commands: dict[str, float]) -> np.ndarray:
    """Steady-state body torque [N·m] of the commands through the plant's own ESC map and allocation."""
    p, geo = plant.params, plant.geo
    speed = esc_speed_target(np.array([commands[f"motor{i + 1}"] for i in range(geo.n)]), p.esc)
    beta = np.array([commands[f"tilt{i + 1}"] for i in range(geo.n)]) if geo.tilting else None
    return allocation.wrench_matrix(geo, p.frame.k_m / p.frame.k_f, beta)[3:] @ (p.frame.k_f * speed**2)


@pytest.mark.parametrize("path", [QUAD, BIROTOR])
def test_mixer_reproduces_the_demanded_torque_through_the_plant_allocation(path):
    doc = rig_document(path)
    plant = gimbal(doc)
    mixer = TorqueMixer(plant.params.frame, plant.params.esc, plant.params.servo, hold_params(doc).throttle_us)
    controlled = [AXES.index(a) for a in mixer.axes]
    rng = np.random.default_rng(2)
    for _ in range(20):
        demand = rng.uniform(-0.45, 0.45, 3) * mixer.authority_nm  # mixed axes, no actuator saturated
        got = realized_torque(plant, mixer.mix(demand))
        assert got[controlled] == pytest.approx(demand[controlled], rel=0.01, abs=1e-4 * mixer.authority_nm.max())
    assert mixer.axes == ["roll", "pitch", "yaw"]  # the lateral birotor (rotors above the pivot) has all three


def test_the_seeds_longitudinal_birotor_cannot_yaw_on_its_own():
    """tilt_birotor_y (seed 002 ch. 5): the yaw torque is always (c/d) × the pitch torque, so the mixer drops yaw."""
    doc = rig_document(BIROTOR)
    doc["plant"]["frame"] = {**doc["plant"]["frame"], "layout": "tilt_birotor_y", "rotor_height_m": 0.0}
    plant = gimbal(doc)
    frame = plant.params.frame
    mixer = TorqueMixer(frame, plant.params.esc, plant.params.servo, hold_params(doc).throttle_us)
    assert mixer.axes == ["roll", "pitch"]
    got = realized_torque(plant, mixer.mix(np.array([0.0, 0.3, 0.0]) * mixer.authority_nm))
    assert got[2] == pytest.approx(frame.k_m / frame.k_f / frame.arm_m * got[1], rel=1e-9)


@pytest.mark.parametrize("path", [QUAD, BIROTOR])
def test_commands_saturate_at_the_esc_range_and_servo_travel(path):
    doc = rig_document(path)
    plant = gimbal(doc)
    experiment = HoldExperiment(hold_params(doc), plant)
    mixer, esc, limit = experiment.hold.mixer, plant.params.esc, plant.params.servo.limit_rad
    for demand in ([100.0, -100.0, 100.0], [-100.0, 100.0, -100.0], [0.0, 50.0, 0.0], [50.0, 0.0, 0.0]):
        out = mixer.mix(np.array(demand))
        motors = np.array([v for k, v in out.items() if k.startswith("motor")])
        tilts = np.array([v for k, v in out.items() if k.startswith("tilt")])
        assert np.all((motors >= esc.us_min) & (motors <= esc.us_max))
        assert np.all(np.abs(tilts) <= limit + 1e-12)
        assert motors.max() == esc.us_max or np.abs(tilts).max() == pytest.approx(limit)
    # a huge attitude error: the torque demand stops at each axis's authority (anti-windup limits)
    hold = experiment.hold
    for _ in range(500):
        hold.step(np.array([0.26, -0.26, 0.26]), np.zeros(3), np.zeros(3), 0.002)
    assert np.all(np.abs(hold.torque_nm) <= mixer.authority_nm + 1e-12)


# -- gains ------------------------------------------------------------------------------------


def joint_inertias(plant: GimbalBench) -> dict[str, float]:
    """Diagonal of the mass matrix at level [kg·m²], from the kinetic energy of a unit rate per joint."""
    x0 = np.zeros(len(plant.states))
    out = {}
    for k, axis in enumerate(plant.params.joint_order):
        x = x0.copy()
        x[3 + k] = 1.0
        out[AXIS_NAMES[axis]] = 2.0 * float(plant.energy(0.0, x) - plant.energy(0.0, x0))
    return out


def test_shipped_gains_are_the_sigma_design_of_the_rigs_own_numbers():
    imu_delay = 0.030 + 0.5 / 100.0 + 0.5 / LOOP_HZ  # seed 002 τ_θ + half the IMU period + half the loop period
    designs = {}
    for path in (QUAD, BIROTOR):
        doc = rig_document(path)
        plant = gimbal(doc)
        p, params = plant.params, hold_params(doc)
        inertia = joint_inertias(plant)
        esc = ((1.0,), (p.esc.time_constant_s, 1.0), p.esc.delay_s + imu_delay)
        servo = (tuple(p.servo.num), tuple(p.servo.den), p.servo.delay_s + imu_delay)
        # quad: every axis through the ESCs; lateral birotor: roll through the ESCs, pitch and yaw through the servos
        models = {"roll": esc, "pitch": esc, "yaw": esc} if path == QUAD else {"roll": esc, "pitch": servo, "yaw": servo}
        for k, axis in enumerate(AXES):
            if axis not in models:
                assert (params.kp[k], params.ki[k], params.kd[k]) == (0.0, 0.0, 0.0)
                continue
            if models[axis] not in designs:
                designs[models[axis]] = design_axis(1.0, *models[axis])
            d = designs[models[axis]]
            shipped = np.array([params.kp[k], params.ki[k], params.kd[k]])
            assert shipped == pytest.approx(inertia[axis] * np.array([d.kp, d.ki, d.kd]), rel=2e-3), (path.stem, axis)
    esc_design, servo_design = designs.values()
    # the numbers quoted in the rig files' comments
    assert (esc_design.sigma_max, esc_design.decay_rate) == pytest.approx((5.09, 2.01), abs=0.01)
    assert (servo_design.sigma_max, servo_design.decay_rate) == pytest.approx((3.91, 1.21), abs=0.01)


# -- closed loops -----------------------------------------------------------------------------


@pytest.mark.parametrize("rig", ["gimbal-quad", "gimbal-birotor"])
@pytest.mark.parametrize("mode", ["encoders", "imu"])
def test_hold_from_ten_degrees_reaches_one_degree_on_every_controlled_axis(runs, rig, mode):
    run = runs[rig, mode]
    on = engaged(run)
    assert on[-1] and run.t[on][0] == pytest.approx(0.030)  # engaged from the first IMU sample (30 ms delay) on
    controlled = [AXES.index(a) for a in run.experiment.hold.mixer.axes]
    metrics_final = metric_array(run, "final_abs_error_rad")
    reference = np.array(run.experiment.params.reference_rad)
    true_error = (reference - run.truth[on] + np.pi) % (2 * np.pi) - np.pi
    truth = scores(true_error, run.t[on])
    one_deg = math.radians(1.0)
    assert np.all(metrics_final[controlled] < one_deg), np.degrees(metrics_final)
    assert np.all(truth["final_abs_error_rad"][controlled] < one_deg), np.degrees(truth["final_abs_error_rad"])
    assert np.all(truth["max_abs_error_rad"] < math.radians(15.0))  # never left the seed's operating range
    # metrics() is exactly the statistics of the recorded errors ...
    recorded = np.array([[r[f"{a}_error_rad"] for a in AXES] for r in run.records])[on]
    for key, value in scores(recorded, run.t[on]).items():
        assert metric_array(run, key) == pytest.approx(value, rel=1e-9, abs=1e-12), key
    # ... and, with encoders, the true error up to the 4096-count quantization (0.088° a count)
    if mode == "encoders":
        for key, value in truth.items():
            assert metric_array(run, key)[controlled] == pytest.approx(value[controlled], abs=math.radians(0.1)), key


def test_hold_runs_at_a_100_hz_loop_too():
    run = close_loop(QUAD, "imu", loop_hz=100.0)  # dt = 10 ms from t_s; the estimator still steps per IMU sample
    assert np.all(metric_array(run, "final_abs_error_rad") < math.radians(1.0))
    assert np.all(np.abs(run.truth[-100:]).mean(axis=0) < math.radians(1.0))


def test_every_run_controls_every_axis_and_stays_inside_the_actuator_ranges(runs):
    for (rig, mode), run in runs.items():
        assert np.all((run.commands[:, :2] >= 1000.0) & (run.commands[:, :2] <= 2000.0))
        assert run.experiment.describe()["plan"]["uncontrolled_axes"] == []
        if rig == "gimbal-birotor":
            assert np.all(np.abs(run.commands[:, 2:]) <= 0.5)
            assert any(r["yaw_torque_nm"] != 0.0 for r in run.records)


# -- experiment contract ----------------------------------------------------------------------


def test_registered_and_described_as_plain_data():
    doc = rig_document(BIROTOR)
    experiment = experiment_class("hold")(hold_params(doc, attitude="imu"), gimbal(doc))
    assert isinstance(experiment, HoldExperiment)
    assert experiment.outputs() == ["motor1", "motor2", "tilt1", "tilt2"]
    assert experiment.sensors() == IMU_CHANNELS
    plan = json.loads(json.dumps(experiment.describe()))["plan"]
    assert plan["controlled_axes"] == ["roll", "pitch", "yaw"] and plan["estimator"] == "kalman"
    assert set(experiment.record_fields) >= {"t_ns", "roll_error_rad", "yaw_torque_nm"}


def test_rejects_a_normalized_esc_and_a_non_gimbal_plant():
    doc = rig_document(QUAD)
    doc["plant"]["esc"]["command"] = "normalized"
    with pytest.raises(ConfigError, match="plant.esc.command"):
        HoldExperiment(hold_params(doc), gimbal(doc))
    with pytest.raises(ConfigError, match="plant.model"):
        HoldExperiment(hold_params(doc), None)
    with pytest.raises(ConfigError, match="reference_rad"):
        hold_params(doc, reference_rad=[0.0, 0.3, 0.0])  # beyond the seed's 15°


def test_encoder_attitude_follows_every_change_of_a_joint_and_reuses_only_unchanged_angles():
    # The hold reuses the attitude of the cycle before when no encoder moved (quantized encoders at 1 kHz); each
    # cycle's attitude must still be the bench kinematics' of that cycle's joints, whichever joint moves.
    doc = rig_document(QUAD)
    plant = gimbal(doc)
    experiment = HoldExperiment(hold_params(doc), plant)
    joints = [AXIS_NAMES[a] for a in plant.params.joint_order]
    step = 2 * math.pi / COUNTS_PER_REV
    angles = [[0.1, -0.05, 0.02], [0.1, -0.05, 0.02], [0.1 + step, -0.05, 0.02], [0.1 + step, -0.05 + step, 0.02],
              [0.1 + step, -0.05 + step, 0.02 - step], [0.1 + step, -0.05 + step, 0.02 - step], [0.1, -0.05, 0.02]]
    seen = []
    for q in angles:
        view = TableSensorView({**dict.fromkeys(IMU_CHANNELS, 0.0), **dict(zip(joints, q))}, dict.fromkeys(IMU_CHANNELS, 0.0),
                               frozenset())
        x = np.zeros(len(plant.states))
        x[0:3] = q
        got = experiment._encoder_attitude(view)
        assert got == matrix_to_euler(plant.attitude(x)).tolist()  # the float path's angles, bit for bit
        seen.append(tuple(got))
    assert len(set(seen)) == 4  # four distinct joint triples: each moved joint changed the attitude
