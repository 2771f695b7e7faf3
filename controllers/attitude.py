"""Attitude kinematics shared by estimators and controllers (seed 002 conventions).

One job: ZYX Euler angles (R = Rz(ψ) Ry(θ) Rx(φ), body→NED) ↔ rotation
matrices, angle wrapping, the skew matrix, and the Euler-rate map
``φ' = ωx + sφ tθ ωy + cφ tθ ωz``, ``θ' = cφ ωy − sφ ωz``, ``ψ' = (sφ ωy + cφ ωz)/cθ``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def wrap_angle(angle: float) -> float:
    """An angle [rad] (a float, or an array of them) wrapped to [−π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def skew(v: np.ndarray) -> np.ndarray:
    """[v]× such that skew(v) @ w = v × w."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def euler_to_matrix(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = Rz(ψ) Ry(θ) Rx(φ) [angles in rad]; maps body vectors to NED."""
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    return np.array([
        [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
        [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
        [-st, ct * sf, ct * cf],
    ])


def matrix_to_euler(r: np.ndarray) -> np.ndarray:
    """(φ, θ, ψ) [rad] of one ZYX rotation matrix (3 × 3)."""
    return np.array(euler_of_columns(np.asarray(r, dtype=float).T.tolist()))


def euler_of_columns(columns: Sequence[Sequence[float]]) -> list[float]:
    """(φ, θ, ψ) [rad] of one ZYX rotation matrix given by its columns, as floats (the control cycle's form)."""
    (r00, r10, r20), (_, _, r21), (_, _, r22) = columns
    return [math.atan2(r21, r22), -math.asin(min(max(r20, -1.0), 1.0)), math.atan2(r10, r00)]


def euler_rates(phi: float, theta: float, omega: np.ndarray) -> np.ndarray:
    """(φ', θ', ψ') [rad/s] from body rates ω [rad/s] (eq. 5.19); scalar angles."""
    return np.array(euler_rate_values(phi, theta, *np.asarray(omega, dtype=float).tolist()))


def euler_rate_values(phi: float, theta: float, wx: float, wy: float, wz: float) -> tuple[float, float, float]:
    """``euler_rates`` on floats, as floats (the control cycle's form: no array)."""
    sf, cf, tt, ct = math.sin(phi), math.cos(phi), math.tan(theta), math.cos(theta)
    return wx + sf * tt * wy + cf * tt * wz, cf * wy - sf * wz, (sf * wy + cf * wz) / ct


def tilt_from_gravity(g_body: np.ndarray) -> tuple[float, float]:
    """(φ, θ) [rad] from the gravity direction in body axes (NED: g points along +z)."""
    gx, gy, gz = (float(g) for g in g_body)
    return math.atan2(gy, gz), math.atan2(-gx, math.hypot(gy, gz))


def heading_from_magnetometer(m_body: np.ndarray, phi: float, theta: float) -> float:
    """ψ [rad] from the body magnetic field after de-rotating roll and pitch."""
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    mx, my, mz = (float(m) for m in m_body)
    xh = mx * ct + my * st * sf + mz * st * cf
    yh = my * cf - mz * sf
    return math.atan2(-yh, xh)
