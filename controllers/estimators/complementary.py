"""Complementary attitude filter: gyro-integrated Euler angles blended with accel/mag angles."""

from __future__ import annotations

import numpy as np

from controllers.attitude import euler_rates, heading_from_magnetometer, tilt_from_gravity, wrap_angle


class ComplementaryFilter:
    """``angle ← α (angle + rate·dt) + (1 − α) angle_meas`` with α = T/(T + dt), T = ``time_constant`` [s]."""

    def __init__(self, *, time_constant: float = 1.0) -> None:
        if time_constant <= 0:
            raise ValueError("time_constant must be > 0 s")
        self.time_constant = float(time_constant)
        self.angles = np.zeros(3)
        self._started = False

    def reset(self) -> None:
        """Forget the estimate; the next step initializes from accel/mag."""
        self.angles[:] = 0.0
        self._started = False

    def step(self, measurement: tuple[np.ndarray, np.ndarray, np.ndarray], dt: float) -> np.ndarray:
        """(φ, θ, ψ) [rad] after one sample of (gyro, accel, mag)."""
        gyro, accel, mag = measurement
        phi_m, theta_m = tilt_from_gravity(-np.asarray(accel))
        psi_m = heading_from_magnetometer(mag, phi_m, theta_m)
        meas = (phi_m, theta_m, psi_m)
        if not self._started:
            self.angles[:] = meas
            self._started = True
            return self.angles
        alpha = self.time_constant / (self.time_constant + dt)
        pred = self.angles + euler_rates(self.angles[0], self.angles[1], gyro) * dt
        for i in range(3):
            self.angles[i] = wrap_angle(pred[i] + (1 - alpha) * wrap_angle(meas[i] - pred[i]))
        return self.angles

    def state(self) -> dict[str, list[float]]:
        """Current (φ, θ, ψ) [rad]."""
        return {"angles_rad": self.angles.tolist()}
