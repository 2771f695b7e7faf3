"""Scoring a replay against its source log: sensor fit per channel, command errors, metric differences.

Both logs are read through ``rig.logread``; the rows cycles wrote (``rig.logread.cycle_rows``: not ``/commands``'
last, the safe values written as the devices closed) are matched by their cycle
time (``t_ns``), so a replay that stopped early is compared on the cycles both
have, and a damaged source log only up to the first hole in the channels the replay reads (``intact_until_ns``). The fit is the NRMSE fit % of ``identification.validation``
(``100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖)``, y measured, ŷ replayed); a channel whose
measured values are constant has no fit (None) and is scored by its largest
error alone. The time alignment is the lag (in cycles, within ± ``MAX_LAG``)
that maximises the cross-correlation of the de-meaned signals: positive
means the replay runs late.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from drivers.device import ChannelSpec
from identification.validation import nrmse_fit_percent
from rig.logread import cycle_rows
from rig.session import field_name

MAX_LAG = 5  # cycles searched either side for the time alignment


HOLE_INTERVALS = 3.0  # rows further apart than this many of a channel's median intervals: rows lost between them


def compared_topics(log: Any, mode: str) -> list[str]:
    """The source channels a replay in ``mode`` reads: ``/sensors`` (compared in every mode), ``/commands`` (played
    back in open loop, compared by the controller replay) and, for the controller replay, every device's samples
    (its replay devices deliver at their logged times). A closed-loop replay reads ``/sensors`` alone."""
    topics = ["/sensors"] + (["/commands"] if mode in ("open-loop", "controller") else [])
    return topics + ([t for t in log.channels if t.startswith("/devices/")] if mode == "controller" else [])


def intact_until_ns(log: Any, topics: Iterable[str]) -> int | None:
    """None for an undamaged log; for a damaged one, the time [ns since run start] up to which every one of
    ``topics`` (``compared_topics``) is whole: the last row before the first hole in any of them
    (``HOLE_INTERVALS``), or the end of the one that ends first (0 if one has no intact row)."""
    if log.damage is None:
        return None
    until = None
    for topic in topics:
        t = _cycles(log.channel(topic))[0]
        if len(t) == 0:
            return 0
        steps = np.diff(t)
        holes = np.flatnonzero(steps > HOLE_INTERVALS * np.median(steps)) if len(steps) else steps
        end = int(t[holes[0]] if len(holes) else t[-1])
        until = end if until is None else min(until, end)
    return until


def _cycles(channel: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(t_ns, row index)`` of the rows of ``channel`` that cycles wrote (``cycle_rows``)."""
    rows = np.flatnonzero(cycle_rows(channel))
    return channel.column("t_ns").astype(np.int64)[rows], rows


def matched_rows(original: Any, replayed: Any, topic: str, until_ns: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Indices into ``original`` and ``replayed`` channel ``topic`` of the cycles both logged (equal ``t_ns``), up to
    ``until_ns`` (``intact_until_ns``: the whole of a damaged log the replay can be compared with) when given."""
    (a, rows_a), (b, rows_b) = _cycles(original.channel(topic)), _cycles(replayed.channel(topic))
    if until_ns is not None:
        kept = a <= until_ns
        a, rows_a = a[kept], rows_a[kept]
    _, ia, ib = np.intersect1d(a, b, assume_unique=True, return_indices=True)
    return rows_a[ia], rows_b[ib]


def fit_or_none(y: np.ndarray, y_hat: np.ndarray) -> float | None:
    """NRMSE fit % of ``y_hat`` to ``y``; None when ``y`` is constant (or too short)."""
    if len(y) < 2 or np.ptp(y) == 0:
        return None
    return nrmse_fit_percent(y, y_hat)


def best_lag(y: np.ndarray, y_hat: np.ndarray, max_lag: int = MAX_LAG) -> int:
    """Lag [cycles] of ``y_hat`` behind ``y`` within ± ``max_lag`` maximising their normalised cross-correlation."""
    best, best_score = 0, -np.inf
    for lag in range(-max_lag, max_lag + 1):
        a, b = (y[: len(y) - lag], y_hat[lag:]) if lag >= 0 else (y[-lag:], y_hat[: len(y_hat) + lag])
        if len(a) < 3:
            continue
        a, b = a - a.mean(), b - b.mean()
        norm = np.linalg.norm(a) * np.linalg.norm(b)
        score = float(a @ b / norm) if norm > 0 else -np.inf
        if score > best_score + 1e-12:
            best, best_score = lag, score
    return best


def sensor_fits(original: Any, replayed: Any, specs: Iterable[ChannelSpec], rate_hz: float,
                until_ns: int | None = None) -> list[dict[str, Any]]:
    """Per sensor channel: ``name``, ``fit_percent``, ``max_abs_error`` [unit], ``lag_cycles``, ``lag_s``, ``fit_at_lag_percent``
    (rows up to ``until_ns``, see ``matched_rows``)."""
    ia, ib = matched_rows(original, replayed, "/sensors", until_ns)
    a, b = original.channel("/sensors"), replayed.channel("/sensors")
    out = []
    for spec in specs:
        if spec.direction != "sensor":
            continue
        fname = field_name(spec.name, spec.unit)
        y, y_hat = a.column(fname).astype(float)[ia], b.column(fname).astype(float)[ib]
        ok = np.isfinite(y) & np.isfinite(y_hat)
        y, y_hat = y[ok], y_hat[ok]
        lag = best_lag(y, y_hat) if fit_or_none(y, y_hat) is not None else 0
        shifted = (y[: len(y) - lag], y_hat[lag:]) if lag >= 0 else (y[-lag:], y_hat[: len(y_hat) + lag])
        out.append({
            "name": spec.name,
            "unit": spec.unit,
            "fit_percent": fit_or_none(y, y_hat),
            "max_abs_error": float(np.max(np.abs(y - y_hat))) if len(y) else None,
            "lag_cycles": lag,
            "lag_s": lag / rate_hz,
            "fit_at_lag_percent": fit_or_none(*shifted),
            "rows": int(len(y)),
        })
    return out


def min_fit(channels: list[dict[str, Any]]) -> tuple[float | None, str | None]:
    """The lowest ``fit_percent`` of ``channels`` and the channel it belongs to (None, None if no channel has a fit)."""
    scored = [c for c in channels if c["fit_percent"] is not None]
    if not scored:
        return None, None
    worst = min(scored, key=lambda c: c["fit_percent"])
    return worst["fit_percent"], worst["name"]


def command_errors(original: Any, replayed: Any, specs: Iterable[ChannelSpec], until_ns: int | None = None) -> dict[str, dict[str, float]]:
    """Per command channel: largest |replayed − logged| of the written (``written``) and requested (``requested``) values
    (rows up to ``until_ns``, see ``matched_rows``)."""
    ia, ib = matched_rows(original, replayed, "/commands", until_ns)
    a, b = original.channel("/commands"), replayed.channel("/commands")
    out = {}
    for spec in specs:
        if spec.direction != "command":
            continue
        fname = field_name(spec.name, spec.unit)
        errors = {}
        for key, column in (("written", fname), ("requested", fname + "_requested")):
            diff = np.abs(a.column(column).astype(float)[ia] - b.column(column).astype(float)[ib])
            errors[key] = float(np.max(diff)) if len(diff) else 0.0
        out[spec.name] = errors
    return out


def flat_numbers(data: Any, prefix: str = "") -> dict[str, float]:
    """The numeric leaves of nested dicts as ``{"a.b.c": value}`` (lists: index keys; booleans and text skipped)."""
    if isinstance(data, dict):
        items = data.items()
    elif isinstance(data, (list, tuple)):
        items = ((str(i), v) for i, v in enumerate(data))
    else:
        if isinstance(data, (int, float)) and not isinstance(data, bool) and data is not None:
            return {prefix: float(data)}
        return {}
    out: dict[str, float] = {}
    for key, value in items:
        out.update(flat_numbers(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def metric_differences(original: dict[str, Any], replayed: dict[str, Any]) -> list[dict[str, Any]]:
    """Per numeric metric both have: ``key``, ``original``, ``replayed``, ``abs_diff``."""
    a, b = flat_numbers(original), flat_numbers(replayed)
    out = []
    for key in (k for k in a if k in b):
        diff = 0.0 if a[key] == b[key] else abs(a[key] - b[key])
        out.append({"key": key, "original": a[key], "replayed": b[key], "abs_diff": diff if np.isfinite(diff) else None})
    return out
