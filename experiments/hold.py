"""Attitude hold on the gimbal bench (``rig run hold``; seed 002 §5.4.4): a PID per axis at a fixed reference.

Plan: the rotors run at ``throttle_us`` from the first cycle; once an IMU gyro
sample has arrived (and from the second cycle, so that dt > 0),
``controllers.attitude_hold.AttitudeHold`` holds ``reference_rad`` — (roll,
pitch, yaw), the vehicle's ZYX Euler angles [rad] — until ``duration_s``.
Before that the torque demand is zero. The loop rate is the runtime's: dt is
the difference of successive ``t_s``.

Attitude source (``attitude``):

* ``encoders`` — the joint angles (channels named after the joints: ``yaw``,
  ``roll``, ``pitch``) through the bench's own kinematics (``GimbalBench.attitude``)
  to ZYX Euler angles. With joint order ``zxy`` the joint angles equal the Euler
  angles only to first order: joints (0, 10°, 10°) are Euler (10.15°, 9.85°, 1.75°)
  — the Euler yaw is ≈ φθ off the yaw joint — hence the conversion.
* ``imu`` — seed 002's estimator (``estimator``: vector Kalman or DCM) on the IMU
  gyro/accel/mag stream, stepped once per new sample (``updated("<imu>.gyro_x")``; ``imu`` names the device)
  with dt the difference of the samples' arrival times (``t_s − age_s``); the
  magnetometer enters as a unit vector (its unit is the IMU calibration's, e.g.
  the Razor's), so ``kalman.mag_noise`` is relative to the field. Yaw 0 is then
  magnetic north as the estimator sees it.

Either way the derivative term is the IMU gyro through the Euler-rate map.
``metrics()`` scores the error (reference − attitude used, wrapped) over the
cycles with the controller engaged: per axis RMS, max |error| and the mean
|error| over the last 1 s of those cycles.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from controllers.attitude import euler_of_columns, wrap_angle
from controllers.attitude_hold import AXES, AttitudeHold, TorqueMixer
from controllers.estimators import DCMFilter, VectorKalmanFilter
from experiments.base import ExperimentBase, Plan, SensorView, Span
from plants.base import Plant
from plants.gimbal import AXIS_NAMES, GimbalBench
from rig import schema
from rig.errors import ConfigError

RANGE_RAD = 0.2618  # seed 002 ch. 5: operating range |angle| <= 15°
FINAL_WINDOW_S = 1.0
GAIN = {"each": True, "min": 0.0}


@dataclass(frozen=True)
class KalmanTuning:
    """Vector Kalman filter noise (``controllers.estimators.VectorKalmanFilter``): per-sample std, sensor units.

    Defaults: the X quad at hover, ``controllers.estimators.bench.noise_levels(ImuParams(), 495, 4)``.
    """

    gyro_noise_rad_s: float = field(default=0.07, metadata={"gt": 0.0, "max": 1000.0, "doc": "gyro noise incl. motor vibration [rad/s]"})
    accel_noise_m_s2: float = field(default=2.8, metadata={"gt": 0.0, "max": 1000.0, "doc": "accelerometer noise incl. vibration [m/s²]"})
    mag_noise: float = field(default=0.01, metadata={"gt": 0.0, "max": 1000.0, "doc": "magnetometer noise / field magnitude [1]"})
    gyro_bias_rad_s: float = field(default=0.0, metadata={"min": 0.0, "max": 1000.0, "doc": "unmodelled gyro bias [rad/s]"})


@dataclass(frozen=True)
class DcmTuning:
    """DCM drift-correction gains (``controllers.estimators.DCMFilter``)."""

    kp: float = field(default=1.0, metadata={"gt": 0.0, "doc": "proportional gain [1/s]"})
    ki: float = field(default=0.02, metadata={"min": 0.0, "doc": "integral gain [1/s²]"})


@dataclass(frozen=True)
class HoldParams:
    """``[experiment.hold]``: gains per axis (roll, pitch, yaw), base throttle, reference, attitude source."""

    kp: tuple[float, float, float] = field(metadata={**GAIN, "doc": "proportional gains [N·m/rad]"})
    ki: tuple[float, float, float] = field(metadata={**GAIN, "doc": "integral gains [N·m/(rad·s)]"})
    kd: tuple[float, float, float] = field(metadata={**GAIN, "doc": "derivative gains on the Euler rates [N·m·s/rad]"})
    throttle_us: float = field(metadata={"doc": "base ESC command every rotor mixes around [µs]"})
    duration_s: float = field(default=20.0, metadata={"gt": 0.0, "doc": "run time [s]"})
    reference_rad: tuple[float, float, float] = field(
        default=(0.0, 0.0, 0.0),
        metadata={"each": True, "min": -RANGE_RAD, "max": RANGE_RAD, "doc": "roll, pitch, yaw reference, ZYX Euler [rad]"})
    attitude: Literal["encoders", "imu"] = "encoders"
    imu: str = field(default="imu", metadata={"device": "sensor", "doc": "the device whose <imu>.gyro/.accel/.mag groups the hold reads"})
    estimator: Literal["kalman", "dcm"] = "kalman"
    kalman: KalmanTuning = field(default_factory=KalmanTuning)
    dcm: DcmTuning = field(default_factory=DcmTuning)


def _axis_fields() -> dict[str, tuple[str, str]]:
    """Per-axis record fields: reference, attitude used, error, torque demand."""
    fields: dict[str, tuple[str, str]] = {}
    for axis in AXES:
        fields[f"{axis}_ref_rad"] = ("number", f"{axis} reference, ZYX Euler angle [rad]")
        fields[f"{axis}_rad"] = ("number", f"{axis} attitude used (encoders or IMU estimate) [rad]; NaN before any")
        fields[f"{axis}_error_rad"] = ("number", f"{axis} reference − attitude, wrapped to [−π, π) [rad]")
        fields[f"{axis}_torque_nm"] = ("number", f"{axis} body torque demand [N·m]")
    return fields


class HoldExperiment(ExperimentBase):
    """Holds ``params.reference_rad`` on a gimbal plant (see module docstring)."""

    name = "hold"
    closed_loop = True
    params_class = HoldParams
    record_title = "rig.AttitudeHold"
    record_fields = {
        "t_ns": ("integer", "scheduled cycle time [ns since run start]"),
        "engaged": ("boolean", "controller running (an IMU gyro sample has arrived)"),
        "imu_age_s": ("number", "age of the latest IMU gyro sample [s]"),
        **_axis_fields(),
    }

    def __init__(self, params: HoldParams, plant: Plant | None) -> None:
        if not isinstance(plant, GimbalBench):
            raise ConfigError("plant.model", "the hold experiment runs on the gimbal bench (model 'gimbal')")
        p = plant.params
        self._gyro_x = f"{params.imu}.gyro_x"  # its arrival marks a new IMU sample
        self._gyro = [f"{params.imu}.gyro_{c}" for c in "xyz"]  # read as floats each cycle (no array)
        if p.esc.command != "us":
            raise ConfigError("plant.esc.command", "hold writes ESC pulse widths: set it to 'us'")
        try:
            mixer = TorqueMixer(p.frame, p.esc, p.servo, params.throttle_us)
        except ValueError as exc:
            raise ConfigError("experiment.hold.throttle_us", str(exc)) from None
        self.params = params
        self.plant = plant
        self.hold = AttitudeHold(mixer, kp=params.kp, ki=params.ki, kd=params.kd)
        self.joints = [AXIS_NAMES[a] for a in p.joint_order]
        self.estimator = None
        if params.attitude == "imu":
            k = params.kalman
            self.estimator = (VectorKalmanFilter(gyro_noise=k.gyro_noise_rad_s, accel_noise=k.accel_noise_m_s2,
                                                 mag_noise=k.mag_noise, gyro_bias=k.gyro_bias_rad_s)
                              if params.estimator == "kalman" else DCMFilter(kp=params.dcm.kp, ki=params.dcm.ki))
        self.reference = np.array(params.reference_rad, dtype=float)
        self._reference = self.reference.tolist()
        self._joints_seen: list[float] | None = None  # the joint angles [rad] _joints_attitude is of
        self._joints_attitude = [math.nan] * 3
        self._t_prev: float | None = None
        self._imu_prev: float | None = None
        self._attitude = [math.nan] * 3  # (φ, θ, ψ) [rad] the controller acts on
        self._gyro_seen = False
        self._count = 0
        self._sum_sq = [0.0, 0.0, 0.0]
        self._max_abs = [0.0, 0.0, 0.0]
        self._recent: collections.deque[tuple[float, list[float]]] = collections.deque()
        self._record_keys = [(f"{axis}_ref_rad", f"{axis}_rad", f"{axis}_error_rad", f"{axis}_torque_nm") for axis in AXES]

    def plan(self) -> Plan:
        """Duration, the base throttle on every rotor, and the reference on the joint channels of its axes."""
        key = "experiment.hold"
        throttle = self.params.throttle_us
        motors = tuple(Span(f"{key}.throttle_us", name, throttle, throttle) for name in self.hold.mixer.names if name.startswith("motor"))
        refs = tuple(Span(f"{key}.reference_rad", axis, float(r), float(r)) for axis, r in zip(AXES, self.reference))
        return Plan(duration_s=self.params.duration_s, duration_key=f"{key}.duration_s", commands=motors, references=refs,
                    excitation={"type": "none", "reference_rad": list(self.params.reference_rad)})

    def outputs(self) -> list[str]:
        """ESC channels ``motor1..N`` [µs], and ``tilt1..N`` [rad] for tilting layouts."""
        return list(self.hold.mixer.names)

    def sensors(self) -> list[str]:
        """IMU gyro (always), encoders (``encoders``) or IMU accel and mag (``imu``)."""
        imu = [f"{self.params.imu}.{s}_{c}" for s in ("gyro", "accel", "mag") for c in "xyz"]
        return imu[:3] + (imu[3:] if self.estimator else self.joints)

    def _encoder_attitude(self, sensors: SensorView) -> list[float]:
        """ZYX Euler angles [rad] of the joint angles through the bench's kinematics, as floats.

        Encoders are quantized, so most fast cycles read the angles of the cycle before (three in four of the 1-kHz
        hold's): those reuse its attitude, which is the same function of the same numbers. A cycle whose encoders
        moved computes it on floats (``GimbalBench.attitude_columns``): those rare cycles made the latency's tail
        when they built arrays (33 µs against 3 µs for a reused attitude, in an emulated 1-kHz hold).
        """
        joints = [sensors[name] for name in self.joints]
        if joints != self._joints_seen:
            self._joints_seen = joints
            self._joints_attitude = euler_of_columns(self.plant.attitude_columns(joints))
        return self._joints_attitude

    def _estimate(self, t_s: float, dt: float, sensors: SensorView) -> None:
        """Step the estimator on a new IMU sample; its first step only initializes (dt unused).

        The magnetometer goes in as a unit vector: its unit is the IMU calibration's.
        """
        arrived = t_s - sensors.age_s(self._gyro_x)
        dt_imu = dt if self._imu_prev is None else arrived - self._imu_prev
        self._imu_prev = arrived
        imu = self.params.imu
        mag = sensors.vector(f"{imu}.mag")
        sample = (sensors.vector(f"{imu}.gyro"), sensors.vector(f"{imu}.accel"), mag / np.linalg.norm(mag))
        self._attitude = np.asarray(self.estimator.step(sample, dt_imu), dtype=float).tolist()

    def step(self, t_s: float, sensors: SensorView) -> tuple[dict[str, float], dict[str, Any]]:
        """Commands for this cycle and its record."""
        first = self._t_prev is None
        dt = 0.0 if first else t_s - self._t_prev
        self._reference = self.reference.tolist()  # as floats; a swept loop moves ``reference`` between cycles
        self._t_prev = t_s
        fresh = sensors.updated(self._gyro_x)
        self._gyro_seen = self._gyro_seen or fresh
        if self.estimator is None:
            self._attitude = self._encoder_attitude(sensors)
        elif fresh:
            self._estimate(t_s, dt, sensors)
        engaged = self._gyro_seen and not first
        if engaged:
            commands = self.hold.step(self._attitude, [sensors[name] for name in self._gyro], self._reference, dt)
        else:
            commands = self.hold.mixer.mix([0.0, 0.0, 0.0])
        attitude = self._attitude
        error = [wrap_angle(r - a) for r, a in zip(self._reference, attitude)]
        if engaged:
            self._score(t_s, error)
        record: dict[str, Any] = {"engaged": engaged, "imu_age_s": sensors.age_s(self._gyro_x)}
        for (ref_key, angle_key, error_key, torque_key), ref, angle, err, torque in zip(
                self._record_keys, self._reference, attitude, error, self.hold.torque_nm.tolist()):
            record[ref_key], record[angle_key], record[error_key], record[torque_key] = ref, angle, err, torque
        return commands, record

    def _score(self, t_s: float, error: list[float]) -> None:
        magnitude = [abs(e) for e in error]
        self._count += 1
        self._sum_sq = [total + m * m for total, m in zip(self._sum_sq, magnitude)]
        self._max_abs = [max(peak, m) for peak, m in zip(self._max_abs, magnitude)]
        self._recent.append((t_s, magnitude))
        while t_s - self._recent[0][0] > FINAL_WINDOW_S - 1e-9:  # (t − 1 s, t]: a whole second's cycles, no more
            self._recent.popleft()

    def metrics(self) -> dict[str, dict[str, float]]:
        """Per axis ``rms_error_rad``, ``max_abs_error_rad`` and ``final_abs_error_rad`` [rad].

        Over the engaged cycles; ``final`` is the mean |error| over the last
        1 s of them. NaN if the controller never engaged.
        """
        if self._count:
            rms, peak = np.sqrt(np.array(self._sum_sq) / self._count), self._max_abs
            final = np.mean([m for _, m in self._recent], axis=0)
        else:
            rms = peak = final = np.full(3, math.nan)
        return {axis: {"rms_error_rad": float(rms[k]), "max_abs_error_rad": float(peak[k]),
                       "final_abs_error_rad": float(final[k])} for k, axis in enumerate(AXES)}

    def describe(self) -> dict[str, Any]:
        """Parameters and plan: controlled axes, torque authority, base thrust, engage rule, scoring window."""
        mixer = self.hold.mixer
        return {
            "params": schema.dump(self.params),
            "plan": {
                "duration_s": self.params.duration_s,
                "attitude_source": self.params.attitude,
                "estimator": self.params.estimator if self.estimator else None,
                "controlled_axes": list(mixer.axes),
                "uncontrolled_axes": [a for a in AXES if a not in mixer.axes],
                "authority_nm": dict(zip(AXES, mixer.authority_nm.tolist())),
                "base_speed_rad_s": mixer.base_speed_rad_s,
                "base_thrust_n": mixer.base_thrust_n,
                "outputs": mixer.names,
                "engage": "from the first cycle with a new IMU gyro sample; zero torque before",
                "final_window_s": FINAL_WINDOW_S,
            },
        }
