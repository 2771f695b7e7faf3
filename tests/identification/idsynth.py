"""Synthetic records for the identification tests: stepped-sine sweeps and PRBS through known models."""

from __future__ import annotations

import numpy as np
from scipy import signal

from identification.frf import SineSegment
from identification.model import TfModel
from identification.validation import simulate


def snr_noise_std(y: np.ndarray, snr_db: float) -> float:
    """Noise std giving ``snr_db`` relative to the rms of ``y`` about its mean."""
    return float(np.std(y) / 10 ** (snr_db / 20))


def stepped_sine(
    model: TfModel,
    freqs_hz: np.ndarray,
    *,
    fs: float = 1000.0,
    settle_s: float = 3.0,
    dwell_s: float = 2.0,
    min_periods: float = 4.0,
    amplitude: float = 1.0,
    snr_db: float | None = None,
    seed: int = 0,
):
    """``t, u, y, segments, settle_s`` of a sweep; each segment is settle + max(dwell, min_periods) long."""
    segments, pieces, t0 = [], [], 0.0
    for f in freqs_hz:
        n = int(round((settle_s + max(dwell_s, min_periods / f)) * fs))
        tl = np.arange(n) / fs
        pieces.append(amplitude * np.sin(2 * np.pi * f * tl))
        segments.append(SineSegment(float(f), t0, t0 + n / fs))
        t0 += n / fs
    u = np.concatenate(pieces)
    t = np.arange(len(u)) / fs
    y = simulate(model, u, 1 / fs)
    if snr_db is not None:
        y = y + np.random.default_rng(seed).normal(0.0, snr_noise_std(y, snr_db), len(y))
    return t, u, y, segments, settle_s


def prbs(n: int, *, hold: int = 1, seed: int = 0) -> np.ndarray:
    """±1 random binary sequence of ``n`` samples, each value held ``hold`` samples."""
    bits = np.random.default_rng(seed).integers(0, 2, size=n // hold + 1) * 2.0 - 1.0
    return np.repeat(bits, hold)[:n]


def prbs_record(model: TfModel, n: int, *, snr_db: float, seed: int, noise_pole: float = 0.0, fs: float = 1000.0):
    """``u, y``: a PRBS of ``n`` samples (each bit held 2, seed ``1000 + seed``) through ``model`` at ``fs`` [Hz], plus
    noise of ``snr_db`` (seed ``seed``): white, or with ``noise_pole`` in (0, 1) first-order autoregressive, each
    sample that fraction of the one before plus a white one (correlated residuals, as an encoder's counts give)."""
    u = prbs(n, hold=2, seed=1000 + seed)
    y = simulate(model, u, 1 / fs)
    noise = signal.lfilter([1.0], [1.0, -noise_pole], np.random.default_rng(seed).standard_normal(n))
    return u, y + noise / np.std(noise) * snr_noise_std(y, snr_db)
