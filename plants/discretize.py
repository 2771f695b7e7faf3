"""Zero-order-hold discretization of a continuous state-space model."""

from __future__ import annotations

import numpy as np

from plants.base import StateSpace


def zoh(ss: StateSpace, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretization ``(Ad, Bd)`` of ``ss`` for sample time ``dt`` [s]."""
    from scipy.linalg import expm  # here: only LTI plants are discretized, and a gimbal run then starts 0.3 s sooner

    n, m = ss.B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = ss.A * dt
    block[:n, n:] = ss.B * dt
    phi = expm(block)
    return phi[:n, :n], phi[:n, n:]


def discrete_poles(ss: StateSpace, dt: float) -> np.ndarray:
    """Eigenvalues of ``Ad = e^{A dt}`` (the z-plane poles at sample time ``dt`` [s])."""
    ad, _ = zoh(ss, dt)
    return np.linalg.eigvals(ad)
