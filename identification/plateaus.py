"""Static-map points from records: plateaus of constant command, and whole-period windows of a sweep.

A static map needs steady states. ``constant_plateaus`` finds the runs where
the command stays constant long enough (a staircase, the operating point
before a sweep) and averages input and output over the settled tail of each;
``window_means`` averages over given windows that hold whole periods of a
sine around an operating point (a sweep's record windows), where the sine
averages out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from identification.frf import SineSegment


@dataclass(frozen=True)
class Plateau:
    """A steady state: mean command ``u`` and output ``y`` (their units) over ``[t_start_s, t_stop_s)`` [s].

    ``u_std``/``y_std`` are the spreads over that interval, ``samples`` its
    length; ``source`` is ``"constant"``, ``"sweep-window"`` or ``"staircase"``
    (a level the staircase experiment settled, ``settle_time_s`` [s] after its step).
    """

    t_start_s: float
    t_stop_s: float
    u: float
    y: float
    u_std: float
    y_std: float
    samples: int
    source: str
    settle_time_s: float | None = None


def _plateau(t: np.ndarray, u: np.ndarray, y: np.ndarray, inside: np.ndarray, source: str) -> Plateau:
    ti = t[inside]
    step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return Plateau(float(ti[0]), float(ti[-1] + step), float(u[inside].mean()), float(y[inside].mean()),
                   float(u[inside].std()), float(y[inside].std()), int(inside.sum()), source)


def _check(t: np.ndarray, u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t, u, y = (np.asarray(a, dtype=float) for a in (t, u, y))
    if not (t.shape == u.shape == y.shape and t.ndim == 1):
        raise ValueError(f"t, u, y must be 1-D of equal length, got {t.shape}, {u.shape}, {y.shape}")
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    return t, u, y


def constant_plateaus(
    t: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    *,
    min_duration_s: float,
    tail_fraction: float = 0.5,
    tolerance: float | None = None,
) -> list[Plateau]:
    """Runs where ``u`` stays within ``tolerance`` of its first value for at least ``min_duration_s`` [s].

    Each plateau is averaged over its last ``tail_fraction`` (the settled
    tail: the output's transient after the step is in the first part).
    ``tolerance`` defaults to 1e-9 of the command's largest magnitude (a
    held digital command is exactly constant). ``t`` [s].
    """
    t, u, y = _check(t, u, y)
    if min_duration_s <= 0:
        raise ValueError(f"min_duration_s must be positive, got {min_duration_s}")
    if not 0 < tail_fraction <= 1:
        raise ValueError(f"tail_fraction must be in (0, 1], got {tail_fraction}")
    tol = 1e-9 * max(float(np.max(np.abs(u))) if len(u) else 0.0, 1.0) if tolerance is None else float(tolerance)
    out, start = [], 0
    for k in range(1, len(t) + 1):
        if k < len(t) and abs(u[k] - u[start]) <= tol:
            continue
        if t[k - 1] - t[start] >= min_duration_s:
            first = start + int(np.floor((k - start) * (1 - tail_fraction)))
            inside = np.zeros(len(t), dtype=bool)
            inside[first:k] = True
            out.append(_plateau(t, u, y, inside, "constant"))
        start = k
    return out


def window_means(t: np.ndarray, u: np.ndarray, y: np.ndarray, windows: Sequence[SineSegment]) -> list[Plateau]:
    """Means over each window ``[t_start_s, t_stop_s)`` [s] (whole periods of its sine: the sine averages out)."""
    t, u, y = _check(t, u, y)
    out = []
    for w in windows:
        inside = (t >= w.t_start_s) & (t < w.t_stop_s)
        if inside.sum() >= 2:
            out.append(_plateau(t, u, y, inside, "sweep-window"))
    return out
