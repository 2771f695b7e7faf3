"""Razor firmware units ⇄ SI, used by the host driver (to SI at its edge) and the emulator (from the model).

Accelerometer: the firmware prints the gravity vector, 256 counts per g
(``codec.ACCEL_COUNTS_PER_G``), so specific force [m/s²] = −counts · g₀ / 256
with the standard g₀ = 9.80665 m/s² (an accelerometer's "1 g"). Gyro: counts
of 0.06957 °/s (``codec.GYRO_DEG_S_PER_COUNT``). Magnetometer: calibrated
arbitrary units, passed through. Angles: degrees ⇄ radians.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.razor.codec import ACCEL_COUNTS_PER_G, GYRO_DEG_S_PER_COUNT

STANDARD_GRAVITY = 9.80665  # [m/s²]
_ACCEL = STANDARD_GRAVITY / ACCEL_COUNTS_PER_G  # m/s² per count (sign: counts are −specific force)
_GYRO = math.radians(GYRO_DEG_S_PER_COUNT)  # rad/s per count


def accel_to_si(counts: np.ndarray) -> np.ndarray:
    """Specific force [m/s², body axes] from the firmware's accelerometer counts."""
    return -np.asarray(counts, float) * _ACCEL


def accel_from_si(specific_force: np.ndarray) -> np.ndarray:
    """Firmware accelerometer counts from specific force [m/s²]."""
    return -np.asarray(specific_force, float) / _ACCEL


def gyro_to_si(counts: np.ndarray) -> np.ndarray:
    """Body rates [rad/s] from gyro counts."""
    return np.asarray(counts, float) * _GYRO


def gyro_from_si(rates: np.ndarray) -> np.ndarray:
    """Gyro counts from body rates [rad/s]."""
    return np.asarray(rates, float) / _GYRO
