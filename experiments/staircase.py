"""Static map by a staircase (``rig run staircase``): step the command through levels, wait until settled, average.

Plan: ramp the command from 0 to the first level over ``approach_s``; then at
each level hold the command until the output has settled — its range
(max − min) over the last ``window_s`` is at most ``tolerance`` — or until
``timeout_s`` has passed at that level. A settled level records the mean, the
standard deviation and the number of samples of the output over that window
(the settled tail) and its settle time (from the level's start to the start of
that window); a level that times out is recorded as unsettled (a warning
event; its last window's statistics are kept but marked, never used as a
steady state). After the last level the command ramps back to 0 and the run
ends (``control.finish``): the plan's duration — both ramps plus every
level's timeout — is the worst case.

The window must span at least one period of the plant's slowest oscillation
(a lightly damped output is nearly still at each peak of a slow swing). The
levels (``levels``, or ``start``/``stop``/``step``) give seed 003's data shape
of Tables 5.1, 6.1, 6.4 and 7.1 — command [V] → steady output [rad] — which
``rig staticmap LOG`` fits.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from experiments.base import ExperimentBase, Plan, SensorView, Span
from plants.base import Plant
from rig import schema
from rig.errors import ConfigError

KEY = "experiment.staircase"
MAX_LEVELS = 1000


@dataclass(frozen=True)
class StaircaseParams:
    """``[experiment.staircase]``: the levels (a list, or start/stop/step) and the settling criterion."""

    levels: list[float] | None = field(default=None, metadata={"doc": "command levels in order [input unit]"})
    start: float | None = field(default=None, metadata={"doc": "first level, with stop and step [input unit]"})
    stop: float | None = field(default=None, metadata={"doc": "last level (included if on the step grid) [input unit]"})
    step: float | None = field(default=None, metadata={"doc": "level spacing, signed towards stop [input unit]"})
    input: str = field(default="motor", metadata={"channel": "command", "doc": "the command channel driven"})
    output: str = field(default="elevation", metadata={"channel": "sensor", "doc": "the sensor channel measured"})
    window_s: float = field(default=15.0, metadata={"gt": 0.0, "doc": "settling window, also the averaged tail [s]"})
    tolerance: float = field(default=0.005, metadata={"gt": 0.0, "doc": "largest output range over the window [output unit]"})
    timeout_s: float = field(default=300.0, metadata={"gt": 0.0, "doc": "longest wait at one level [s]"})
    approach_s: float = field(default=10.0, metadata={"min": 0.0, "doc": "ramp 0 → first level and last level → 0 [s]"})


def level_list(p: StaircaseParams) -> list[float]:
    """The levels [input unit]: ``levels`` as given, or ``start``, ``start + step``, … up to ``stop``."""
    grid = (p.start, p.stop, p.step)
    if (p.levels is None) == all(v is None for v in grid):
        raise ConfigError(f"{KEY}.levels", "give either levels = [...] or start, stop and step (not both, not neither)")
    if p.levels is not None:
        if not p.levels:
            raise ConfigError(f"{KEY}.levels", "is empty")
        values = list(p.levels)
    else:
        if any(v is None for v in grid):
            missing = [n for n, v in zip(("start", "stop", "step"), grid) if v is None]
            raise ConfigError(f"{KEY}.{missing[0]}", "start, stop and step go together")
        if p.step == 0 or (p.stop - p.start) * p.step < 0:
            raise ConfigError(f"{KEY}.step", f"{p.step:g} does not lead from start {p.start:g} to stop {p.stop:g}")
        span = (p.stop - p.start) / p.step  # inf when stop − start overflows (start −1e308, stop 1e308)
        count = math.floor(span + 1e-9) + 1 if math.isfinite(span) else math.inf
        if count > MAX_LEVELS:
            raise ConfigError(f"{KEY}.step", f"gives {count:.6g} levels (at most {MAX_LEVELS})")
        values = [p.start + i * p.step for i in range(count)]
    if len(values) > MAX_LEVELS:
        raise ConfigError(f"{KEY}.levels", f"{len(values)} levels (at most {MAX_LEVELS})")
    return values


@dataclass
class LevelResult:
    """One level: command [input unit], output statistics over the settled tail [output unit], times [s from start]."""

    index: int
    command: float
    t_start_s: float
    settled: bool = False
    mean: float = math.nan
    std: float = math.nan
    n: int = 0
    settle_time_s: float = math.nan
    t_tail_start_s: float = math.nan
    t_stop_s: float = math.nan


class SlidingRange:
    """Max − min of the samples of the last ``window_s`` [s] (monotonic deques), and those samples."""

    def __init__(self, window_s: float) -> None:
        self.window_s = window_s
        self.samples: collections.deque[tuple[float, float]] = collections.deque()
        self._t_first: float | None = None  # time of the first sample since the last clear
        self._max: collections.deque[tuple[float, float]] = collections.deque()
        self._min: collections.deque[tuple[float, float]] = collections.deque()

    def add(self, t: float, y: float) -> None:
        """Take sample ``y`` at ``t`` [s]; drop what left the window."""
        if self._t_first is None:
            self._t_first = t
        self.samples.append((t, y))
        while self._max and self._max[-1][1] <= y:
            self._max.pop()
        self._max.append((t, y))
        while self._min and self._min[-1][1] >= y:
            self._min.pop()
        self._min.append((t, y))
        start = t - self.window_s
        for queue in (self.samples, self._max, self._min):
            while queue[0][0] < start - 1e-9:
                queue.popleft()

    def full(self) -> bool:
        """Whether a whole window has passed since the first sample (a level's comes a cycle after its start; the
        window then holds every sample of the last ``window_s``, a period's fraction short of it when ``window_s`` is
        not a whole number of periods)."""
        return self._t_first is not None and self.samples[-1][0] - self._t_first >= self.window_s - 1e-9

    def range(self) -> float:
        """Max − min over the window."""
        return self._max[0][1] - self._min[0][1]

    def clear(self) -> None:
        """Forget every sample (a new level)."""
        for queue in (self.samples, self._max, self._min):
            queue.clear()
        self._t_first = None


class StaircaseExperiment(ExperimentBase):
    """Runs the staircase (see module docstring)."""

    name = "staircase"
    params_class = StaircaseParams
    record_title = "rig.Staircase"
    record_fields = {
        "t_ns": ("integer", "scheduled cycle time [ns since run start]"),
        "value": ("number", "command, in the input channel's unit"),
        "segment": ("string", "approach | level | return | done"),
        "level": ("integer", "level index (-1 outside levels)"),
        "window_range": ("number", "output max − min over the settling window so far, in the output's unit; NaN outside levels"),
    }

    def __init__(self, params: StaircaseParams, plant: Plant | None) -> None:
        self.params = params
        self.levels = level_list(params)
        if params.timeout_s < params.window_s:
            raise ConfigError(f"{KEY}.timeout_s", f"{params.timeout_s:g} s is shorter than the settling window window_s = {params.window_s:g} s: no level could settle")
        self.results: list[LevelResult] = []
        self._window = SlidingRange(params.window_s)
        self._segment = "approach"
        self._t_return: float | None = None
        self._finished = False

    def plan(self) -> Plan:
        """Worst-case duration (both ramps + every timeout) and each level on the input."""
        p = self.params
        approach = 2 * p.approach_s
        timeouts = len(self.levels) * p.timeout_s
        spans = tuple(Span(self._level_key(i), p.input, min(v, 0.0), max(v, 0.0)) for i, v in enumerate(self.levels))
        return Plan(
            duration_s=approach + timeouts,
            duration_key=f"{KEY}.{'timeout_s' if timeouts >= approach else 'approach_s'}",
            commands=spans,
            excitation={"type": "staircase", "injection": "actuator", "channel": p.input, "levels": self.levels,
                        "t_start_s": p.approach_s, "t_stop_s": "when the last level has settled or timed out"},
        )

    def _level_key(self, i: int) -> str:
        """The parameter a refusal of level ``i`` names: ``levels[i]``, or ``start`` / ``stop`` of a grid."""
        if self.params.levels is not None:
            return f"{KEY}.levels[{i}]"
        return f"{KEY}.start" if i == 0 else f"{KEY}.stop"

    def outputs(self) -> list[str]:
        """The one actuator channel the staircase drives."""
        return [self.params.input]

    def sensors(self) -> list[str]:
        """The output whose steady states make the map."""
        return [self.params.output]

    def _command(self, t_s: float) -> float:
        p = self.params
        if self._segment == "approach":
            if p.approach_s > 0 and t_s < p.approach_s:
                return self.levels[0] * t_s / p.approach_s
            self._segment = "level"
            self.results.append(LevelResult(0, self.levels[0], t_s))
        if self._segment == "level":
            return self.results[-1].command
        if self._segment == "return":
            left = 1.0 - (t_s - self._t_return) / p.approach_s if p.approach_s > 0 else 0.0
            if left > 0:
                return self.levels[-1] * left
            self._segment = "done"
        return 0.0

    def _close_level(self, t_s: float, settled: bool) -> None:
        """Statistics of the window, an event, and the next level (or the return ramp)."""
        level = self.results[-1]
        times, values = (np.array(c) for c in zip(*self._window.samples))
        level.settled, level.mean, level.std, level.n = settled, float(values.mean()), float(values.std()), len(values)
        level.t_tail_start_s, level.t_stop_s = float(times[0]), t_s
        if settled:
            level.settle_time_s = float(times[0]) - level.t_start_s
            self.control.event("info", "level_settled", f"level {level.index} ({level.command:g}): {self.params.output} = {level.mean:.6g} "
                                                        f"± {level.std:.2g} over {level.n} samples, settled after {level.settle_time_s:.3g} s")
        else:
            self.control.event("warning", "level_unsettled", f"level {level.index} ({level.command:g}): range {self._window.range():.3g} > tolerance "
                                                              f"{self.params.tolerance:g} after timeout_s = {self.params.timeout_s:g} s; not a steady state")
        self._window.clear()
        if level.index + 1 < len(self.levels):
            self.results.append(LevelResult(level.index + 1, self.levels[level.index + 1], t_s))
        else:
            self._segment, self._t_return = "return", t_s

    def step(self, t_s: float, sensors: SensorView) -> tuple[dict[str, float], dict[str, Any]]:
        """The settling test on this cycle's output (the response to the commands so far), then this cycle's command."""
        window_range = math.nan
        if self._segment == "level":
            level = self.results[-1]
            self._window.add(t_s, sensors[self.params.output])
            window_range = self._window.range()
            if self._window.full() and window_range <= self.params.tolerance:
                self._close_level(t_s, settled=True)
            elif t_s - level.t_start_s >= self.params.timeout_s - 1e-9:
                self._close_level(t_s, settled=False)
        value = self._command(t_s)
        if self._segment == "done" and not self._finished:
            self._finished = True
            self.control.finish(f"all {len(self.levels)} levels done ({sum(r.settled for r in self.results)} settled)")
        index = self.results[-1].index if self._segment == "level" else -1
        return {self.params.input: value}, {"value": value, "segment": self._segment, "level": index, "window_range": window_range}

    def metrics(self) -> dict[str, Any]:
        """Per level: command, settled flag, output mean/std/n over the settled tail, settle time [s]; counts."""
        done = [r for r in self.results if not math.isnan(r.t_stop_s)]
        return {
            "input": self.params.input,
            "output": self.params.output,
            "levels": [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in schema.dump(r).items()} for r in done],
            "settled_levels": sum(r.settled for r in done),
            "unsettled_levels": sum(not r.settled for r in done),
            "planned_levels": len(self.levels),
        }

    def describe(self) -> dict[str, Any]:
        """Parameters and the level list."""
        return {"params": schema.dump(self.params), "levels": self.levels}
