"""Sensor models: encoder quantization, delay lines and a 9-DOF IMU with vibration noise.

These are stateful, seeded objects sampled by the emulators at the simulation
step; they never feed back into a plant, so the plant stays pure. The IMU's
white noise is given as a density (σ = density · √rate), biases drift as random
walks, samples appear at ``rate_hz`` and reach the reader ``delay_s`` later
(seed 002: τ_θ = 0.030 s), and motor vibration adds, per rotor, a sinusoid at
the rotor's rotation frequency whose amplitude grows with ``(Ω/Ω_ref)²``
(imbalance force ∝ Ω²) — aliased by the sample rate, as on a real frame.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

from plants.rotations import matrix_to_euler_zyx


def quantize_encoder(angle_rad: np.ndarray, counts_per_rev: int) -> np.ndarray:
    """Angle [rad] an ideal quadrature encoder of ``counts_per_rev`` reports (floor to a count)."""
    step = 2.0 * math.pi / counts_per_rev
    return np.floor(np.asarray(angle_rad) / step + 1e-12) * step


class DelayLine:
    """Delays a sampled signal by ``delay_s``: ``push(t, value)`` then ``read(t)`` gives the value of ``t − delay``."""

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self._buffer: collections.deque[tuple[float, object]] = collections.deque()
        self._current: object = None

    def push(self, t: float, value: object) -> None:
        """Record ``value`` produced at time ``t`` [s]."""
        self._buffer.append((t, value))

    def read(self, t: float) -> object:
        """Latest value produced no later than ``t − delay_s`` (None before the first)."""
        while self._buffer and self._buffer[0][0] <= t - self.delay_s + 1e-12:
            self._current = self._buffer.popleft()[1]
        return self._current


@dataclass(frozen=True)
class ImuParams:
    """9-DOF IMU (seed 002 used a 9DOF Razor: ITG-3200, ADXL345, HMC5883L); see rigs/gimbal-quad.toml."""

    rate_hz: float = field(default=100.0, metadata={"gt": 0.0})
    delay_s: float = field(default=0.030, metadata={"min": 0.0})
    gyro_noise_density: float = field(default=6.6e-4, metadata={"min": 0.0, "doc": "rad/s/√Hz"})
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_bias_walk: float = field(default=1e-5, metadata={"min": 0.0, "doc": "rad/s/√s"})
    accel_noise_density: float = field(default=3.9e-3, metadata={"min": 0.0, "doc": "m/s²/√Hz"})
    accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_bias_walk: float = field(default=1e-4, metadata={"min": 0.0, "doc": "m/s²/√s"})
    mag_noise: float = field(default=0.005, metadata={"min": 0.0, "doc": "per sample, field units"})
    mag_field: tuple[float, float, float] = (0.27, 0.0, 0.42)
    vibration_gyro: float = field(default=0.05, metadata={"min": 0.0, "doc": "rad/s at the reference speed"})
    vibration_accel: float = field(default=2.0, metadata={"min": 0.0, "doc": "m/s² at the reference speed"})
    vibration_ref_speed_rad_s: float = field(default=500.0, metadata={"gt": 0.0})
    gravity_m_s2: float = 9.81
    seed: int = field(default=0, metadata={"min": 0, "doc": "seed of the noise generator"})


@dataclass(frozen=True)
class ImuSample:
    """One IMU reading: sample time [s], gyro [rad/s], accel [m/s²] (specific force), mag, all body axes."""

    t: float
    gyro: np.ndarray
    accel: np.ndarray
    mag: np.ndarray


class Imu:
    """Sampled, noisy, biased, delayed IMU; call ``update`` every simulation step."""

    def __init__(self, params: ImuParams) -> None:
        self.p = params
        self._rng = np.random.default_rng(params.seed)
        self._period = 1.0 / params.rate_hz
        self._next_t = 0.0
        self._gyro_bias = np.array(params.gyro_bias, float)
        self._accel_bias = np.array(params.accel_bias, float)
        self._rotor_phase: np.ndarray | None = None
        self._last_t = 0.0
        self._delay = DelayLine(params.delay_s)
        self._vib_dir = self._rng.standard_normal((2, 3))  # fixed vibration directions (gyro, accel)
        self._vib_dir /= np.linalg.norm(self._vib_dir, axis=1, keepdims=True)

    def update(
        self,
        t: float,
        R: np.ndarray,
        omega_body: np.ndarray,
        accel_inertial: np.ndarray | None = None,
        rotor_speeds: np.ndarray | None = None,
    ) -> ImuSample | None:
        """Feed the truth at time ``t``; returns the newest sample visible now (after the delay).

        ``R`` body → NED, ``omega_body`` [rad/s], ``accel_inertial`` [m/s²] (default 0:
        a fixed pivot), ``rotor_speeds`` [rad/s] for the vibration term.
        """
        speeds = np.zeros(0) if rotor_speeds is None else np.asarray(rotor_speeds, float)
        if self._rotor_phase is None:
            self._rotor_phase = self._rng.uniform(0, 2 * math.pi, len(speeds))
        self._rotor_phase = self._rotor_phase + speeds * (t - self._last_t)
        self._last_t = t
        while t + 1e-12 >= self._next_t:
            self._delay.push(self._next_t, self._sample(self._next_t, R, omega_body, accel_inertial, speeds))
            self._next_t += self._period
        return self._delay.read(t)

    def _sample(self, t, R, omega_body, accel_inertial, speeds) -> ImuSample:
        p, rng = self.p, self._rng
        rate = p.rate_hz
        self._gyro_bias = self._gyro_bias + p.gyro_bias_walk * math.sqrt(self._period) * rng.standard_normal(3)
        self._accel_bias = self._accel_bias + p.accel_bias_walk * math.sqrt(self._period) * rng.standard_normal(3)
        vib = float(np.sum((speeds / p.vibration_ref_speed_rad_s) ** 2 * np.sin(self._rotor_phase))) if len(speeds) else 0.0
        acc = np.zeros(3) if accel_inertial is None else np.asarray(accel_inertial, float)
        specific = R.T @ (acc - np.array([0.0, 0.0, p.gravity_m_s2]))
        gyro = omega_body + self._gyro_bias + p.gyro_noise_density * math.sqrt(rate) * rng.standard_normal(3)
        accel = specific + self._accel_bias + p.accel_noise_density * math.sqrt(rate) * rng.standard_normal(3)
        gyro = gyro + p.vibration_gyro * vib * self._vib_dir[0]
        accel = accel + p.vibration_accel * vib * self._vib_dir[1]
        mag = R.T @ np.asarray(p.mag_field) + p.mag_noise * rng.standard_normal(3)
        return ImuSample(t=t, gyro=gyro, accel=accel, mag=mag)


def accel_tilt(sample: ImuSample) -> np.ndarray:
    """Roll and pitch [rad] from the accelerometer alone (what a complementary filter trusts at DC)."""
    ax, ay, az = sample.accel
    return np.array([math.atan2(-ay, -az), math.atan2(ax, math.hypot(ay, az))])


def true_euler(R: np.ndarray) -> np.ndarray:
    """ZYX Euler angles [rad] of ``R`` (reference for estimator comparisons)."""
    return matrix_to_euler_zyx(R)
