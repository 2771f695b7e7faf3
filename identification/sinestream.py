"""Stepped-sine (sinestream) demodulation: one complex FRF point per excitation frequency.

Each frequency's recorded window holds whole periods; correlating input and
output with ``exp(-jωt)`` over that window gives their complex amplitudes at
the excitation frequency and rejects harmonics and (mostly) the DC offset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig.errors import IdentificationError


@dataclass(frozen=True)
class FrfPoint:
    """One measured point: ``H = Y/U`` at ``freq_hz``; amplitudes in signal units."""

    freq_hz: float
    h: complex
    u_amplitude: float
    y_amplitude: float
    samples: int


@dataclass(frozen=True)
class SineFit:
    """``x ≈ offset + Re(amplitude e^{jωt})`` fitted over a window; ``residual_std`` in signal units."""

    amplitude: complex
    offset: float
    residual_std: float


def sine_fit(t: np.ndarray, x: np.ndarray, freq_hz: float) -> SineFit:
    """Least-squares fit of a constant plus one sinusoid at ``freq_hz`` [Hz] to ``x(t)``, ``t`` in s.

    Least squares with a constant term (rather than a plain correlation) stays
    exact when the window is not a whole number of periods of the sample grid.
    The residual (harmonics, noise, drift) gives ``residual_std``.
    """
    w = 2.0 * np.pi * freq_hz
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.shape != x.shape or t.ndim != 1:
        raise ValueError(f"t and x must be 1-D arrays of equal length, got shapes {t.shape} and {x.shape}")
    if len(t) < 4:
        raise IdentificationError(f"window at {freq_hz} Hz has {len(t)} samples; at least 4 are needed")
    basis = np.column_stack([np.ones_like(t), np.cos(w * t), np.sin(w * t)])
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    residual = x - basis @ coef
    dof = max(len(t) - 3, 1)
    return SineFit(amplitude=complex(coef[1], -coef[2]), offset=float(coef[0]), residual_std=float(np.sqrt(residual @ residual / dof)))


def demodulate(t: np.ndarray, u: np.ndarray, y: np.ndarray, freq_hz: float) -> FrfPoint:
    """FRF point from input ``u`` and output ``y`` sampled at times ``t`` [s]."""
    cu = sine_fit(t, u, freq_hz).amplitude
    cy = sine_fit(t, y, freq_hz).amplitude
    if cu == 0:
        raise IdentificationError(f"no excitation at {freq_hz} Hz in the recorded window")
    return FrfPoint(freq_hz=freq_hz, h=cy / cu, u_amplitude=abs(cu), y_amplitude=abs(cy), samples=len(t))
