"""Checks of an experiment's plan against the rig, before any actuator moves.

Pure functions of the plan and the rig file: every frequency below the loop's
Nyquist limit with a margin, a finite total duration capped by
``--max-duration``, every command range inside the channel's ``[limits]``,
every reference inside the sensor envelope and, on the bench, every value the
plan bounds there (``Plan.bench_bounds``). The first failure is a
``ConfigError`` naming the experiment parameter. In simulation, ``check_wiring``
asks that the plant has a signal for every rig channel the experiment drives or reads;
on the bench, ``check_limited`` that each one it drives has its ``[limits]``.
"""

from __future__ import annotations

import math
from typing import Any

from experiments.base import Plan
from rig.config import RigConfig
from rig.errors import ConfigError

NYQUIST_MARGIN = 0.8  # highest excited frequency ≤ 0.8 × rate/2: ≥ 2.5 samples per period
DEFAULT_MAX_DURATION_S = 4 * 3600.0  # ``rig run --max-duration`` default: a generous 4 h


def nyquist_limit_hz(rate_hz: float) -> float:
    """Highest frequency [Hz] a plan may excite at loop rate ``rate_hz``."""
    return NYQUIST_MARGIN * rate_hz / 2.0


def check_plan(plan: Plan, cfg: RigConfig, max_duration_s: float = DEFAULT_MAX_DURATION_S, backend: str | None = None) -> None:
    """Raise ``ConfigError`` (naming the parameter) at the first check ``plan`` fails on ``cfg`` (``backend``: where it
    will run; its bench bounds are checked when that is ``bench``)."""
    if not (math.isfinite(plan.duration_s) and plan.duration_s > 0):
        raise ConfigError(plan.duration_key, f"plans a run of {plan.duration_s:g} s (must be finite and > 0)")
    if plan.duration_s > max_duration_s:
        raise ConfigError(plan.duration_key, f"plans {plan.duration_s:.6g} s, more than --max-duration {max_duration_s:g} s")
    limit = nyquist_limit_hz(cfg.rate_hz)
    for f in plan.frequencies:
        if not (math.isfinite(f.hz) and 0 < f.hz <= limit):
            raise ConfigError(f.key, f"{f.hz:g} Hz is above {limit:g} Hz ({NYQUIST_MARGIN:g} × Nyquist of the {cfg.rate_hz:g}-Hz loop)"
                              if math.isfinite(f.hz) and f.hz > 0 else f"{f.hz:g} Hz (must be finite and > 0)")
    for spans, what in ((plan.commands, "command"), (plan.references, "reference")):
        for span in spans:
            if not (math.isfinite(span.low) and math.isfinite(span.high)):
                raise ConfigError(span.key, f"{what} range of {span.channel} [{span.low:g}, {span.high:g}] is not finite")
            bound = cfg.limits.get(span.channel)
            if bound is not None and not (bound.min <= span.low and span.high <= bound.max):
                raise ConfigError(span.key, f"{what} range of {span.channel} [{span.low:.6g}, {span.high:.6g}] "
                                            f"leaves its limits [{bound.min:g}, {bound.max:g}]")
    if backend == "bench":
        for b in plan.bench_bounds:
            if not b.low <= b.value <= b.high:
                raise ConfigError(b.key, f"{b.value:g} {b.unit} is outside {b.what} [{b.low:.4g}, {b.high:.4g}] {b.unit}"
                                         + (f" ({b.why})" if b.why else ""))


SIMULATED_BACKENDS = ("lockstep", "emulated")  # the backends whose devices are emulated on a simulated plant


def check_wiring(outputs: list[str], sensors: list[str], cfg: RigConfig, plant: Any, backend: str) -> None:
    """On a simulated ``backend``, a ``ConfigError`` naming ``plant.model`` unless every rig channel (a
    ``[channels.NAME]`` table) among the experiment's ``outputs`` is an input of ``plant`` of that name and every one
    among its ``sensors`` an output: the emulators wire channels to plant signals by name, and a channel without one
    drives nothing or reads 0, which a run would score as a result (a staircase "settled" at 0.0 on a plant that has
    no input ``motor``). Device channels (an IMU's) come from the plant's state, not from a signal of their name."""
    if backend not in SIMULATED_BACKENDS:
        return
    for names, signals, what, role in ((outputs, plant.inputs, "input", "drives"), (sensors, plant.outputs, "output", "reads")):
        have = [signal.name for signal in signals]
        missing = [name for name in names if name in cfg.channels and name not in have]
        if missing:
            raise ConfigError("plant.model", f"{cfg.plant.model!r} has no {what} {missing[0]!r}, a channel the experiment {role} "
                                             f"(its {what}s: {', '.join(have) or 'none'}): in simulation it would "
                                             f"{'drive nothing' if what == 'input' else 'read 0'}")


def check_limited(outputs: list[str], cfg: RigConfig, backend: str) -> None:
    """On the bench, a ``ConfigError`` naming ``limits.CHANNEL`` for the first of the experiment's ``outputs`` (the
    command channels it drives) without a ``[limits.CHANNEL]``: nothing would clamp what reaches the hardware (a
    rig file without them, or ``--set limits=``, had run a 50-V sweep on the ±6-V helicopter's motor in simulation
    without a word). Simulation runs without limits where the rig file has none."""
    if backend != "bench":
        return
    for channel in outputs:
        if channel not in cfg.limits:
            raise ConfigError(f"limits.{channel}", f"the bench drives {channel!r} and the rig sets it no [limits.{channel}] "
                                                   "(min, max): nothing would clamp what the experiment sends the hardware")
