"""DCM attitude filter with PI drift correction and renormalization (seed 002 §5.4.3, Fig. 5.17)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from controllers.attitude import euler_to_matrix, heading_from_magnetometer, matrix_to_euler, tilt_from_gravity, wrap_angle


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Sequence[float], b: Sequence[float]) -> list[float]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


class DCMFilter:
    """``R' = R [ω − b̂ + kp e]×``, ``b̂' = −ki e``; e from gravity (roll/pitch) and magnetometer heading (yaw).

    ``kp`` [1/s] and ``ki`` [1/s²] are the PI drift-correction gains.
    """

    def __init__(self, *, kp: float = 1.0, ki: float = 0.02) -> None:
        self.kp, self.ki = float(kp), float(ki)
        self.r = np.eye(3)
        self.bias = np.zeros(3)
        self._started = False

    def reset(self) -> None:
        """Forget the estimate and the bias."""
        self.r = np.eye(3)
        self.bias[:] = 0.0
        self._started = False

    @staticmethod
    def _renormalize(r: list[list[float]]) -> list[list[float]]:
        """Rows x, y share their orthogonality error, z = x × y, each row scaled back to unit length (first order)."""
        x, y = r[0], r[1]
        err = _dot(x, y)
        x2 = [a - 0.5 * err * b for a, b in zip(x, y)]
        y2 = [b - 0.5 * err * a for a, b in zip(x, y)]
        return [[0.5 * (3.0 - _dot(v, v)) * c for c in v] for v in (x2, y2, _cross(x2, y2))]

    def step(self, measurement: tuple[np.ndarray, np.ndarray, np.ndarray], dt: float) -> np.ndarray:
        """(φ, θ, ψ) [rad] after one sample of (gyro, accel, mag).

        A sample with no specific force (free fall, or an accelerometer reading zero) gives no gravity direction:
        it corrects nothing of roll and pitch (the gyro and the heading still act), and before the first estimate
        it starts none (NaN angles until a sample that does). The Razor firmware's AHRS weighs its gravity
        correction to zero there too. Scalar math on 3-vectors (it runs at the IMU's rate, in the loop and in the
        Razor's emulator).
        """
        gyro, accel, mag = measurement
        down = [-float(a) for a in accel]
        norm = math.sqrt(_dot(down, down))
        if norm == 0.0 and not self._started:
            return np.full(3, math.nan)
        g_meas = None if norm == 0.0 else [d / norm for d in down]  # (a NaN reading stays NaN, as before)
        if not self._started:
            phi, theta = tilt_from_gravity(g_meas)
            self.r = euler_to_matrix(phi, theta, heading_from_magnetometer(mag, phi, theta))
            self._started = True
            return matrix_to_euler(self.r)
        r = self.r.tolist()
        g_est = r[2]  # R^T e_z: gravity direction in body axes
        phi, theta, psi = matrix_to_euler(self.r).tolist()
        yaw_err = wrap_angle(heading_from_magnetometer(mag, phi, theta) - psi)
        tilt_err = _cross(g_meas, g_est) if g_meas is not None else [0.0, 0.0, 0.0]
        error = [e + g * yaw_err for e, g in zip(tilt_err, g_est)]
        bias = [b - self.ki * e * dt for b, e in zip(self.bias.tolist(), error)]
        wx, wy, wz = (float(g) - b + self.kp * e for g, b, e in zip(gyro, bias, error))
        step = ((1.0, -wz * dt, wy * dt), (wz * dt, 1.0, -wx * dt), (-wy * dt, wx * dt, 1.0))  # I + [w]× dt
        columns = list(zip(*step))
        self.bias[:] = bias
        self.r = np.array(self._renormalize([[_dot(row, col) for col in columns] for row in r]))
        return matrix_to_euler(self.r)

    def state(self) -> dict[str, list[float]]:
        """Rotation matrix rows and the gyro-bias estimate [rad/s]."""
        return {"R": self.r.ravel().tolist(), "bias_rad_s": self.bias.tolist()}
