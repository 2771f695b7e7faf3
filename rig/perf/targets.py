"""The speed targets set for this class of machine (2 cores, shared, no RT kernel), checked on ``rig bench`` figures.

Each ``Target`` reads one value from a bench run's flat figures (``group.name``
keys) and compares it with its bound. A target whose figures were not measured
(``rig bench --only``), or measured on a span it is not set for (the
identification target is for a 10-minute log), is left out rather than called
met or missed. The figures are this machine's, now: ``rig bench`` reports the
verdicts and never fails on them.
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

RELATIONS: dict[str, Callable[[float, float], bool]] = {"≤": operator.le, "≥": operator.ge, "<": operator.lt}
IDENTIFY_LOG_S = 600.0  # the identification target's log: 10 minutes at 1 kHz


@dataclass(frozen=True)
class Target:
    """``value(figures) RELATION bound``; ``value`` returns None when the figures do not hold what it reads."""

    name: str  # its key under ``targets.``
    what: str
    value: Callable[[Mapping[str, Any]], float | None]
    relation: str  # a key of RELATIONS
    bound: float
    unit: str

    def label(self) -> str:
        """What it asks, with its bound, e.g. ``1 kHz loop period error p99 ≤ 50 µs``."""
        return f"{self.what} {self.relation} {self.bound:,g}{' ' if self.unit not in ('', '×', '%') else ''}{self.unit}"


def _get(key: str, scale: float = 1.0) -> Callable[[Mapping[str, Any]], float | None]:
    """The figure ``key`` times ``scale`` (None when it was not measured)."""
    return lambda f: scale * float(f[key]) if key in f else None


def below_baseline(f: Mapping[str, Any], baseline: str) -> float | None:
    """How many times lower the loop's p99 is than ``baseline``'s (``baseline_sleep``, ``baseline_deadline``), or None."""
    if "loop.p99_us" not in f or f"{baseline}.p99_us" not in f:
        return None
    return float(f[f"{baseline}.p99_us"]) / max(float(f["loop.p99_us"]), 1e-3)


def _identify(f: Mapping[str, Any]) -> float | None:
    return float(f["identify.seconds"]) if f.get("identify.log_s", 0.0) >= IDENTIFY_LOG_S - 1.0 else None


TARGETS = (
    Target("loop_p99", "1 kHz loop period error p99", _get("loop.p99_us"), "≤", 50.0, "µs"),
    Target("loop_p999", "1 kHz loop period error p99.9", _get("loop.p999_us"), "≤", 1000.0, "µs"),
    Target("loop_overruns", "1 kHz loop overruns", _get("loop.overrun_fraction", 100.0), "≤", 0.1, "%"),
    Target("loop_below_sleep", "1 kHz loop p99 below the plain sleep loop's by", lambda f: below_baseline(f, "baseline_sleep"),
           "≥", 20.0, "×"),
    Target("latency_p99", "latency sensor in → command out p99", _get("latency.p99_us"), "≤", 200.0, "µs"),
    Target("logger_rate", "logger throughput", _get("logger.msgs_per_s"), "≥", 100_000.0, "msg/s"),
    Target("logger_drops", "logger drops at 20 k msg/s", _get("logger.dropped_at_20k"), "≤", 0.0, ""),
    Target("lockstep_gimbal", "lockstep gimbal hold at 1 kHz", _get("lockstep.gimbal_x_realtime"), "≥", 50.0, "×"),
    Target("lockstep_helicopter", "lockstep helicopter sweep at 100 Hz", _get("lockstep.helicopter_x_realtime"), "≥", 500.0, "×"),
    Target("gimbal_batch", "gimbal batch of 256", _get("lockstep.gimbal_batch_x_realtime"), "≥", 10_000.0, "×"),
    Target("identify", "identification of a 10-minute 1 kHz sweep log", _identify, "<", 2.0, "s"),
)


def verdicts(figures: Mapping[str, Any]) -> dict[str, tuple[float, bool]]:
    """(value, met) of every target whose figures ``figures`` holds, by name, in ``TARGETS`` order."""
    out = {}
    for target in TARGETS:
        value = target.value(figures)
        if value is not None:
            out[target.name] = (value, RELATIONS[target.relation](value, target.bound))
    return out


def figures_of(figures: Mapping[str, Any]) -> dict[str, Any]:
    """Flat ``targets.*`` keys: ``targets.NAME`` True when met, ``targets.met`` and ``targets.checked`` counts."""
    judged = verdicts(figures)
    return {**{f"targets.{name}": met for name, (_, met) in judged.items()},
            "targets.met": sum(met for _, met in judged.values()), "targets.checked": len(judged)}


def lines(figures: Mapping[str, Any]) -> list[str]:
    """The report's block: a head line, then one line per checked target (label, value, met or missed)."""
    judged = verdicts(figures)
    if not judged:
        return []
    out = [f"targets for this machine: {sum(met for _, met in judged.values())} of {len(judged)} met"]
    for target in TARGETS:
        if target.name in judged:
            value, met = judged[target.name]
            out.append(f"  {target.label():60s} {value:12,.2f} {target.unit:5s} {'met' if met else 'MISSED'}")
    return out
