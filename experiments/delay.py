"""Transport delay per path (``rig run delay``): a step train and a PRBS around an operating point.

Plan: ramp the command from ``rest`` to the operating point ``offset`` over
``approach_s``; hold ``settle_s``; a step train of ``steps`` steps alternating
``offset ± amplitude``, each held ``hold_s`` (long enough to settle); a
maximum-length PRBS (``scipy.signal.max_len_seq`` of register length
``prbs_order``: 2^order − 1 bits of ``bit_s``), ``prbs_periods`` times, between
the same two levels; ramp back to ``rest``. The channels of ``mix`` move with
the input — same rest and operating point, deviation × gain (the gimbal's
four ESCs as a pure pitch torque: gains +1, −1, −1 for motors 2, 3, 4).

Estimated (``identification.delaylog``) over the step train and PRBS:

* ``input → output`` for each of ``outputs``: actuation delay, by an
  output-error fit of a model of ``order`` (zeros, poles) with free delay;
* ``angle → rate`` for each pair of ``rate_channels``/``angle_channels`` (an
  IMU gyro against an encoder): measurement delay, sample instant to arrival;
* the rig's own latency: per cycle, newest sensor sample received → last
  command write returned (``t_rx_ns`` of ``/sensors`` → ``t_tx_ns`` of
  ``/commands``), as percentiles.

Metrics: ``paths`` (``name``, ``delay_s``, ``ci95_s`` [lo, hi], ``method``, ``interval``, …) and
``rig_latency_s`` {p50, p99}. ``rig delay LOG`` recomputes them from the log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from scipy import signal

from experiments.base import ExperimentBase, Frequency, Plan, SensorView, Span
from identification.delaylog import DelayRecord, delay_paths
from plants.base import Plant
from rig import schema
from rig.errors import ConfigError

KEY = "experiment.delay"
SEGMENTS = ("approach", "settle", "steps", "prbs", "return")


@dataclass(frozen=True)
class DelayParams:
    """``[experiment.delay]``; command values in the input channel's unit."""

    amplitude: float = field(metadata={"gt": 0.0, "doc": "step and PRBS amplitude around the operating point [input unit]"})
    offset: float = field(default=0.0, metadata={"doc": "operating point [input unit]"})
    rest: float = field(default=0.0, metadata={"doc": "command before and after the run [input unit]"})
    input: str = field(default="motor", metadata={"channel": "command", "doc": "the command channel stepped"})
    mix: dict[str, float] = field(default_factory=dict, metadata={"doc": "other channels moving with the input: gain on the deviation"})
    outputs: list[str] = field(default_factory=lambda: ["elevation"], metadata={"channel": "sensor", "unique": True, "doc": "sensors of the actuation paths"})
    order: tuple[int, int] = field(default=(0, 2), metadata={"each": True, "min": 0, "doc": "model zeros, poles of the actuation paths"})
    rate_channels: list[str] = field(default_factory=list, metadata={"doc": "rate sensors (IMU gyro) of the measurement pairs"})
    angle_channels: list[str] = field(default_factory=list, metadata={"doc": "angle sensors (encoders) they are compared with"})
    approach_s: float = field(default=5.0, metadata={"min": 0.0, "doc": "ramps rest ↔ operating point [s]"})
    settle_s: float = field(default=0.0, metadata={"min": 0.0, "doc": "hold at the operating point before the steps [s]"})
    steps: int = field(default=10, metadata={"min": 0, "doc": "steps in the train"})
    hold_s: float = field(default=5.0, metadata={"gt": 0.0, "doc": "hold of each step [s]"})
    prbs_order: int = field(default=8, metadata={"min": 2, "max": 16, "doc": "PRBS register length (2^order − 1 bits)"})
    bit_s: float = field(default=0.2, metadata={"gt": 0.0, "doc": "PRBS bit period [s]"})
    prbs_periods: int = field(default=1, metadata={"min": 0, "doc": "PRBS periods"})
    n_segments: int = field(default=8, metadata={"min": 2, "doc": "pieces for the batch-means 95 % intervals"})
    max_delay_s: float = field(default=0.25, metadata={"gt": 0.0, "doc": "largest measurement delay searched [s]"})

    def validate(self) -> None:
        """A proper model order, an angle sensor per rate sensor, some excitation (``schema.load`` calls it: a rig
        file's ``[experiment.delay]`` and a delay log's recorded parameters, ``identification.delaylog``)."""
        if len(self.order) != 2 or self.order[1] < 1 or self.order[0] > self.order[1]:
            raise ConfigError("order", f"expected [zeros, poles] with 0 <= zeros <= poles and poles >= 1, got {list(self.order)}")
        if len(self.rate_channels) != len(self.angle_channels):
            raise ConfigError("angle_channels", f"one angle sensor per rate sensor: {len(self.angle_channels)} for {len(self.rate_channels)}")
        if self.steps == 0 and self.prbs_periods == 0:
            raise ConfigError("steps", "no excitation: set steps or prbs_periods above 0")
        if self.input in self.mix:
            raise ConfigError(f"mix.{self.input}", f"{self.input!r} is the input, stepped by itself: mix names the other "
                                                   "channels that move with it")


class DelayExperiment(ExperimentBase):
    """Runs the step train and PRBS (see module docstring) and estimates the delays at the end."""

    name = "delay"
    params_class = DelayParams
    record_title = "rig.DelayExcitation"

    def __init__(self, params: DelayParams, plant: Plant | None) -> None:
        self.params = params
        self.bits = [2.0 * b - 1.0 for b in signal.max_len_seq(params.prbs_order)[0].tolist()] if params.prbs_periods else []
        p = params
        t_steps = p.approach_s + p.settle_s
        t_prbs = t_steps + p.steps * p.hold_s
        t_return = t_prbs + p.prbs_periods * len(self.bits) * p.bit_s
        self.times = {"approach": 0.0, "settle": p.approach_s, "steps": t_steps, "prbs": t_prbs, "return": t_return, "end": t_return + p.approach_s}
        self.record_fields = {
            "t_ns": ("integer", "scheduled cycle time [ns since run start]"),
            "value": ("number", "input command, in its unit"),
            "segment": ("string", " | ".join(SEGMENTS)),
            **{f"{rate}_rx_s": ("number", f"arrival time of the newest {rate} sample [s since run start]; NaN before any") for rate in p.rate_channels},
        }
        self.buffer = DelayRecord(p.input, tuple(p.order), list(zip(p.rate_channels, p.angle_channels)), p.n_segments, p.max_delay_s, 0.0)
        # each channel buffered once, however many paths or pairs name it (two rate sensors against one angle)
        self._rates, self._angles, self._outputs = (list(dict.fromkeys(c)) for c in (p.rate_channels, p.angle_channels, p.outputs))
        self._t_prev: float | None = None

    def plan(self) -> Plan:
        """Duration, the step and PRBS rates, the command range of every driven channel."""
        p = self.params
        spans = [Span(f"{KEY}.offset", p.input, min(p.rest, p.offset), max(p.rest, p.offset)),  # first: an offset out of
                 Span(f"{KEY}.amplitude", p.input, p.offset - p.amplitude, p.offset + p.amplitude)]  # range is named as such
        for name, gain in p.mix.items():
            spans += [Span(f"{KEY}.offset", name, min(p.rest, p.offset), max(p.rest, p.offset)),
                      Span(f"{KEY}.mix.{name}", name, p.offset - abs(gain) * p.amplitude, p.offset + abs(gain) * p.amplitude)]
        frequencies = []
        if p.steps:
            frequencies.append(Frequency(f"{KEY}.hold_s", 0.5 / p.hold_s))
        if p.prbs_periods:
            frequencies.append(Frequency(f"{KEY}.bit_s", 0.5 / p.bit_s))  # a bit per half period at the highest rate
        return Plan(
            duration_s=self.times["end"],
            duration_key=f"{KEY}.{self._longest_factor()}",
            frequencies=tuple(frequencies),
            commands=tuple(spans),
            excitation={"type": "steps+prbs", "injection": "actuator", "channel": p.input, "mix": dict(p.mix),
                        "steps": p.steps, "hold_s": p.hold_s, "prbs_order": p.prbs_order, "prbs_bits": len(self.bits),
                        "bit_s": p.bit_s, "t_start_s": self.times["steps"], "t_stop_s": self.times["return"]},
        )

    def _longest_factor(self) -> str:
        """The parameter behind most of the run time (what a refused duration names): of the longest part, the
        factor furthest above its default (``steps = 400`` is named, not the ``hold_s`` it multiplies)."""
        p, default = self.params, {f.name: f.default for f in fields(DelayParams)}
        parts = [(2 * p.approach_s, {"approach_s": 1.0}), (p.settle_s, {"settle_s": 1.0}),
                 (p.steps * p.hold_s, {"steps": p.steps / default["steps"], "hold_s": p.hold_s / default["hold_s"]}),
                 (p.prbs_periods * len(self.bits) * p.bit_s,
                  {"prbs_periods": p.prbs_periods / default["prbs_periods"],
                   "prbs_order": len(self.bits) / (2 ** default["prbs_order"] - 1), "bit_s": p.bit_s / default["bit_s"]})]
        factors = max(parts, key=lambda part: part[0])[1]
        return max(factors, key=lambda name: factors[name])

    def outputs(self) -> list[str]:
        """The input and the channels mixed with it."""
        return [self.params.input, *self.params.mix]

    def sensors(self) -> list[str]:
        """Output sensors, then the rate and angle sensors of the measurement pairs."""
        p = self.params
        return list(dict.fromkeys([*p.outputs, *p.rate_channels, *p.angle_channels]))

    def _value(self, t: float) -> tuple[float, str]:
        p, times = self.params, self.times
        if t < times["settle"]:
            return p.rest + (p.offset - p.rest) * t / p.approach_s, "approach"
        if t < times["steps"]:
            return p.offset, "settle"
        if t < times["prbs"]:
            k = int((t - times["steps"]) // p.hold_s)
            return p.offset + p.amplitude * (1.0 if k % 2 == 0 else -1.0), "steps"
        if t < times["return"]:
            k = int((t - times["prbs"]) // p.bit_s) % len(self.bits)
            return p.offset + p.amplitude * self.bits[k], "prbs"
        left = max(0.0, 1.0 - (t - times["return"]) / p.approach_s) if p.approach_s > 0 else 0.0
        return p.rest + (p.offset - p.rest) * left, "return"

    def step(self, t_s: float, sensors: SensorView) -> tuple[dict[str, float], dict[str, Any]]:
        """This cycle's commands; inside the excitation the samples are buffered for the estimates."""
        p, buf = self.params, self.buffer
        value, segment = self._value(t_s)
        excited = segment in ("steps", "prbs")
        record: dict[str, Any] = {"value": value, "segment": segment}
        for rate in self._rates:
            age = sensors.age_s(rate)
            rx = round((t_s - age) * 1e9) * 1e-9 if math.isfinite(age) else math.nan  # to the clock's ns
            record[f"{rate}_rx_s"] = rx
            if excited and sensors.updated(rate):
                buf.rates.setdefault(rate, ([], []))
                buf.rates[rate][0].append(rx)
                buf.rates[rate][1].append(sensors[rate])
        io = self.control.last_cycle_io_s if self.control is not None else None
        if io is not None and self._t_prev is not None and self.times["steps"] - 1e-9 <= self._t_prev < self.times["return"] - 1e-9:
            buf.latency_s.append(io[1] - io[0])
        self._t_prev = t_s
        if excited:
            buf.t.append(t_s)
            buf.u.append(value)
            for name in self._outputs:
                buf.outputs.setdefault(name, []).append(sensors[name])
            for name in self._angles:
                buf.angles.setdefault(name, []).append(sensors[name])
        ramping = segment in ("approach", "return")  # every driven channel ramps alike; around the operating point, gain × deviation
        commands = {p.input: value, **{name: value if ramping else p.offset + gain * (value - p.offset) for name, gain in p.mix.items()}}
        return commands, record

    def metrics(self) -> dict[str, Any]:
        """``paths`` with ``delay_s`` and ``ci95_s`` [s]; ``rig_latency_s`` {p50, p99} [s] (see module docstring)."""
        buf = self.buffer
        buf.rate_hz = self.control.rate_hz if self.control is not None else 0.0
        for name in self.params.outputs:
            buf.outputs.setdefault(name, [])
        if len(buf.t) < 2:
            return {"paths": [], "rig_latency_s": None, "error": "the run ended before the excitation"}
        return delay_paths(buf)

    def describe(self) -> dict[str, Any]:
        """Parameters, segment start times [s] and the excited window [s] the estimates use."""
        return {"params": schema.dump(self.params), "segments_s": self.times, "excited_s": [self.times["steps"], self.times["return"]]}
