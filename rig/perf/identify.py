"""Identification time of a long 1 kHz sweep log: the whole ``rig identify LOG --delay`` analysis path."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from identification.model import SecondOrder
from identification.synthlog import sweep_log
from rig.commands.identify import analyse

TRUE = SecondOrder(1.5, 2 * np.pi * 2.0, 0.15)
DELAY_S = 0.01234
RATE_HZ = 1000.0


def sweep_log_of(path: Path, minutes: float) -> float:
    """Write a ``minutes``-long stepped-sine sweep log of ``TRUE`` (24 frequencies, 0.3–30 Hz); its duration [s]."""
    model = TRUE.model(DELAY_S)
    freqs = np.geomspace(0.3, 30, 24)
    settle = model.settling_time_s(1e-3)
    inv = float(np.sum(1 / freqs))
    periods = max(1, round((60 * minutes - 2 - len(freqs) * settle - inv) / inv))
    plan = sweep_log(path, model, freqs.tolist(), rate_hz=RATE_HZ, amplitude=0.5, settle_s=settle, periods=periods, noise_std=0.01, seed=5)
    return plan.duration_s


def identify_seconds(path: Path) -> float:
    """Wall time [s] of ``rig identify`` 's analysis (log read, FRF, fit with delay, validation) of ``path``."""
    t0 = time.perf_counter()
    analyse(str(path), fit_delay=True)
    return time.perf_counter() - t0
