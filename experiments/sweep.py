"""Stepped-sine sweep (sinestream semantics) for Bode identification around an operating point.

Plan: ramp the command from 0 to the operating point ``offset`` over
``approach_s``; then for each frequency a ramp-in of ``ramp_periods`` periods
(amplitude growing linearly from 0), a settling time, and ``periods`` whole
recorded periods; finally ramp back to 0. Settling defaults to the plant's
slowest time constant times ln(1/settle_tolerance) — for the seed-003 models
(τ ≈ 32 s) that is ≈ 220 s, longer than the seed's fixed 120 s.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from experiments.base import ExperimentBase, Frequency, Plan, Span
from plants.base import Plant
from rig import schema
from rig.errors import ConfigError

SEGMENTS = ("approach", "ramp", "settle", "record", "return")


@dataclass(frozen=True)
class SweepParams:
    """Sweep parameters; command values in the input channel's unit (e.g. V)."""

    freq_hz: list[float] = field(metadata={"nonempty": True, "each": True, "gt": 0.0, "max": 10000.0, "doc": "excitation frequencies [Hz]"})
    amplitude: float = field(metadata={"gt": 0.0, "doc": "sine amplitude [input unit]"})
    offset: float = field(default=0.0, metadata={"doc": "operating point [input unit]"})
    input: str = "motor"
    output: str = "elevation"
    periods: int = field(default=4, metadata={"min": 1, "doc": "recorded whole periods per frequency"})
    ramp_periods: float = field(default=1.0, metadata={"min": 0.0, "doc": "amplitude ramp-in [periods]"})
    settle_s: float | None = field(default=None, metadata={"min": 0.0, "doc": "settling per frequency [s]; None = derived"})
    settle_tolerance: float = field(default=1e-3, metadata={"gt": 0.0, "max": 0.5, "doc": "residual transient for derived settling"})
    approach_s: float = field(default=5.0, metadata={"min": 0.0, "doc": "ramp to/from the operating point [s]"})


@dataclass(frozen=True)
class Segment:
    """One frequency of the plan; times [s] from the start of the run."""

    index: int
    freq_hz: float
    t_start: float
    t_settle: float
    t_record: float
    t_end: float


@dataclass(frozen=True)
class SweepPlan:
    """The whole schedule of a sweep."""

    params: SweepParams
    settle_s: float
    settle_source: str
    segments: tuple[Segment, ...]
    duration_s: float
    starts: tuple[float, ...]

    @classmethod
    def build(cls, params: SweepParams, plant: Plant | None) -> "SweepPlan":
        """Plan a sweep; settling from ``params.settle_s`` or from ``plant`` around ``offset``."""
        if params.settle_s is not None:
            settle, source = params.settle_s, "set explicitly"
        else:
            if plant is None:
                raise ConfigError("experiment.settle_s", "no plant model to derive settling from; set it explicitly")
            try:
                tau = plant.slowest_time_constant_s(_operating_input(plant, params))
            except (NotImplementedError, ValueError) as exc:
                raise ConfigError("experiment.settle_s", str(exc)) from None
            settle = tau * math.log(1.0 / params.settle_tolerance)
            source = f"derived: slowest time constant {tau:.4g} s × ln(1/{params.settle_tolerance:g})"
        t = params.approach_s
        segments = []
        for i, f in enumerate(params.freq_hz):
            period = 1.0 / f
            t_settle = t + params.ramp_periods * period
            t_record = t_settle + settle
            t_end = t_record + params.periods * period
            segments.append(Segment(i, f, t, t_settle, t_record, t_end))
            t = t_end
        return cls(params, settle, source, tuple(segments), t + params.approach_s, tuple(s.t_start for s in segments))

    def value(self, t: float) -> tuple[float, str, int, float]:
        """Command at time ``t`` [s]: (value, segment name, frequency index or -1, frequency [Hz])."""
        p = self.params
        first = self.segments[0].t_start
        if t < first:
            return p.offset * (t / first if first > 0 else 1.0), "approach", -1, 0.0
        i = bisect_right(self.starts, t) - 1
        seg = self.segments[i]
        if t >= seg.t_end:
            remaining = self.duration_s - t
            return p.offset * max(0.0, remaining / p.approach_s) if p.approach_s > 0 else 0.0, "return", -1, 0.0
        phase = 2.0 * math.pi * seg.freq_hz * (t - seg.t_start)
        if t < seg.t_settle:
            gain, name = (t - seg.t_start) / (seg.t_settle - seg.t_start), "ramp"
        else:
            gain, name = 1.0, "settle" if t < seg.t_record else "record"
        return p.offset + gain * p.amplitude * math.sin(phase), name, seg.index, seg.freq_hz

    def describe(self) -> dict[str, Any]:
        """Plain data for the log."""
        return {
            "params": schema.dump(self.params),
            "settle_s": self.settle_s,
            "settle_source": self.settle_source,
            "duration_s": self.duration_s,
            "segments": [schema.dump(s) for s in self.segments],
        }


def _operating_input(plant: Plant, params: SweepParams) -> list[float]:
    u = [0.0] * len(plant.inputs)
    names = [s.name for s in plant.inputs]
    if params.input in names:
        u[names.index(params.input)] = params.offset
    return u


class SweepExperiment(ExperimentBase):
    """Runs a ``SweepPlan``: drives ``params.input``, records the plan's segment each cycle."""

    name = "sweep"
    params_class = SweepParams
    record_title = "rig.SweepExcitation"
    record_fields = {
        "t_ns": ("integer", "scheduled cycle time [ns since run start]"),
        "value": ("number", "excitation command, in the input channel's unit"),
        "segment": ("string", "approach | ramp | settle | record | return"),
        "index": ("integer", "frequency index in the plan (-1 outside frequencies)"),
        "freq_hz": ("number", "excitation frequency [Hz] (0 outside frequencies)"),
    }

    def __init__(self, params: SweepParams, plant: Plant | None) -> None:
        self.params = params
        self.schedule = SweepPlan.build(params, plant)
        self._t_last = -math.inf
        self._y_min, self._y_max = math.inf, -math.inf

    def plan(self) -> Plan:
        """Duration, every frequency, and the command range offset ± amplitude on the input."""
        p, key = self.params, "experiment.sweep"
        return Plan(
            duration_s=self.schedule.duration_s,
            duration_key=f"{key}.{self._longest_part()}",
            frequencies=tuple(Frequency(f"{key}.freq_hz[{i}]", f) for i, f in enumerate(p.freq_hz)),
            commands=(Span(f"{key}.amplitude", p.input, p.offset - p.amplitude, p.offset + p.amplitude),),
            excitation={"type": "stepped", "injection": "actuator", "channel": p.input,
                        "t_start_s": self.schedule.segments[0].t_start, "t_stop_s": self.schedule.segments[-1].t_end},
        )

    def _longest_part(self) -> str:
        """The parameter behind most of the run time (what a refused duration names)."""
        p, n = self.params, len(self.params.freq_hz)
        periods = sum(1.0 / f for f in p.freq_hz)
        parts = {"approach_s": 2 * p.approach_s, "settle_s": n * self.schedule.settle_s,
                 "periods": p.periods * periods, "ramp_periods": p.ramp_periods * periods}
        return max(parts, key=lambda name: parts[name])

    def outputs(self) -> list[str]:
        """The one actuator channel the sweep drives."""
        return [self.params.input]

    def sensors(self) -> list[str]:
        """The measured channel whose response the sweep identifies."""
        return [self.params.output]

    def step(self, t_s: float, sensors: Mapping[str, float]) -> tuple[dict[str, float], dict[str, Any]]:
        """Command for this cycle and the excitation record."""
        value, segment, index, freq = self.schedule.value(t_s)
        self._t_last = t_s
        y = sensors[self.params.output]
        if y < self._y_min:
            self._y_min = y
        if y > self._y_max:
            self._y_max = y
        return {self.params.input: value}, {"value": value, "segment": segment, "index": index, "freq_hz": freq}

    def metrics(self) -> dict[str, Any]:
        """What the run covered: frequencies fully recorded, recorded time [s], measured output range [output unit]."""
        segments = self.schedule.segments
        recorded = sum(min(max(self._t_last - s.t_record, 0.0), s.t_end - s.t_record) for s in segments)
        return {
            "frequencies_hz": list(self.params.freq_hz),
            "completed_frequencies": sum(self._t_last >= s.t_end - 1e-9 for s in segments),
            "recorded_s": recorded,
            "output_min": self._y_min if math.isfinite(self._y_min) else None,
            "output_max": self._y_max if math.isfinite(self._y_max) else None,
        }

    def describe(self) -> dict[str, Any]:
        """Parameters and plan."""
        return self.schedule.describe()
