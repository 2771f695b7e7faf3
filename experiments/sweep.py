"""Sweep for identification around an operating point: any actuator → any sensor, open or closed loop.

Plan: ramp the operating point in from 0 over ``approach_s``; then the
excitation (``experiments.excitation``: ``stepped`` sinestream — the default —,
``chirp`` with ArduPilot SystemID semantics, or a Schroeder ``multisine``);
finally ramp back to 0. The excitation enters at ``injection``
(``experiments.sweep_loop``: ``actuator``, ``reference`` or
``controller_output``), open loop (``controller = "none"``) or around the
rig's controller (``pid`` on the output, or the gimbal's attitude ``hold``).

Settling — before each stepped frequency, before a multisine's recorded
periods, before a chirp and in its tail — defaults to the plant's slowest time
constant times ln(1/settle_tolerance): for the seed-003 models (τ ≈ 32 s) that
is ≈ 220 s, longer than the seed's fixed 120 s.

Each cycle's record holds the command asked of ``input``, the excitation at its
injection point, the injection point and the reference. ``rig identify``
fits, by default, the plant from the logged command on ``input`` to
``output``; ``--target loop`` fits from the excitation to ``output`` instead
(for ``reference`` injection, the closed loop r → y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

from experiments.base import ExperimentBase, Frequency, Plan, SensorView
from experiments.excitation import Chirp, ChirpParams, Excitation, Multisine, MultisineParams, Segment, Stepped
from experiments.hold import HoldParams
from experiments.sweep_loop import HoldLoop, Loop, OpenLoop, PidLoop, PidLoopParams
from plants.base import Plant
from rig import schema
from rig.errors import ConfigError

KEY = "experiment.sweep"
SEGMENTS = ("approach", "ramp", "settle", "record", "hold", "sweep", "tail", "return")
__all__ = ["Segment", "SweepExperiment", "SweepParams", "SweepPlan"]


@dataclass(frozen=True)
class SweepParams:
    """Sweep parameters; ``amplitude`` in the unit of the injection point (command unit for ``actuator``)."""

    amplitude: float = field(metadata={"gt": 0.0, "doc": "sine amplitude, chirp magnitude or multisine peak [injection unit]"})
    freq_hz: list[float] = field(default_factory=list, metadata={"each": True, "gt": 0.0, "max": 10000.0, "doc": "stepped: frequencies [Hz]"})
    offset: float = field(default=0.0, metadata={"doc": "operating point [input unit] (controller none or pid; the hold has its own)"})
    input: str = field(default="motor", metadata={"channel": "command", "doc": "the command channel driven"})
    output: str = field(default="elevation", metadata={"channel": "sensor", "doc": "the sensor channel measured"})
    excitation: Literal["stepped", "chirp", "multisine"] = "stepped"
    injection: Literal["actuator", "reference", "controller_output"] = "actuator"
    controller: Literal["none", "pid", "hold"] = "none"
    periods: int = field(default=4, metadata={"min": 1, "doc": "stepped: recorded whole periods per frequency"})
    ramp_periods: float = field(default=1.0, metadata={"min": 0.0, "doc": "stepped: amplitude ramp-in [periods]"})
    settle_s: float | None = field(default=None, metadata={"min": 0.0, "doc": "settling [s]; None = derived"})
    settle_tolerance: float = field(default=1e-3, metadata={"gt": 0.0, "max": 0.5, "doc": "residual transient for derived settling"})
    approach_s: float = field(default=5.0, metadata={"min": 0.0, "doc": "ramp to/from the operating point [s] (under the hold: a wait, the hold running)"})
    chirp: ChirpParams | None = None
    multisine: MultisineParams | None = None
    pid: PidLoopParams | None = None
    hold: HoldParams | None = None


def _derived_settle(params: SweepParams, plant: Plant | None) -> tuple[float, str]:
    if params.settle_s is not None:
        return params.settle_s, "set explicitly"
    if plant is None:
        raise ConfigError(f"{KEY}.settle_s", "no plant model to derive settling from; set it explicitly")
    try:
        tau = plant.slowest_time_constant_s(_operating_input(plant, params))
    except (NotImplementedError, ValueError) as exc:
        raise ConfigError(f"{KEY}.settle_s", str(exc)) from None
    return tau * math.log(1.0 / params.settle_tolerance), f"derived: slowest time constant {tau:.4g} s × ln(1/{params.settle_tolerance:g})"


def _table(params: SweepParams, name: str) -> Any:
    table = getattr(params, name)
    if table is None:
        raise ConfigError(f"{KEY}.{name}", f"{name} {'excitation' if name in ('chirp', 'multisine') else 'controller'} needs the table [{KEY}.{name}]")
    return table


def _excitation(params: SweepParams, settle: float) -> Excitation:
    t0, p = params.approach_s, params
    if p.excitation == "stepped":
        if not p.freq_hz:
            raise ConfigError(f"{KEY}.freq_hz", "must not be empty (stepped excitation)")
        return Stepped.build(p.freq_hz, p.amplitude, p.periods, p.ramp_periods, settle, t0)
    if p.excitation == "chirp":
        chirp = _table(p, "chirp")
        return Chirp.build(chirp, p.amplitude, t0 + settle, settle if chirp.tail_s is None else chirp.tail_s, KEY)
    return Multisine.build(_table(p, "multisine"), p.amplitude, t0, settle, KEY)


@dataclass(frozen=True)
class SweepPlan:
    """The whole schedule of a sweep: approach, the excitation, return."""

    params: SweepParams
    settle_s: float
    settle_source: str
    excitation: Excitation
    duration_s: float

    @classmethod
    def build(cls, params: SweepParams, plant: Plant | None) -> SweepPlan:
        """Plan a sweep; settling from ``params.settle_s`` or from ``plant`` around ``offset``."""
        settle, source = _derived_settle(params, plant)
        excitation = _excitation(params, settle)
        return cls(params, settle, source, excitation, excitation.t_stop + params.approach_s)

    @property
    def segments(self) -> tuple[Segment, ...]:
        """The stepped excitation's frequencies (empty for chirp and multisine)."""
        return self.excitation.segments if isinstance(self.excitation, Stepped) else ()

    def parts(self, t: float) -> tuple[float, float, str, int, float]:
        """(operating-point ramp in [0, 1], excitation, segment, index, frequency [Hz]) at ``t`` [s]."""
        first, stop, approach = self.excitation.t_start, self.excitation.t_stop, self.params.approach_s
        if t < min(first, approach):
            return t / approach, 0.0, "approach", -1, 0.0
        if t < first:  # a chirp settles at the operating point before its waveform
            return 1.0, 0.0, "settle", -1, 0.0
        if t >= stop:
            return (max(0.0, (self.duration_s - t) / approach) if approach > 0 else 0.0), 0.0, "return", -1, 0.0
        return (1.0, *self.excitation.value(t))

    def value(self, t: float) -> tuple[float, str, int, float]:
        """Open-loop command at time ``t`` [s]: (value, segment name, frequency index or -1, frequency [Hz])."""
        ramp, e, segment, index, freq = self.parts(t)
        return self.params.offset * ramp + e, segment, index, freq

    def describe(self) -> dict[str, Any]:
        """Plain data for the log (``segments``: the stepped frequencies, as ``rig identify`` has always read them)."""
        return {
            "params": schema.dump(self.params),
            "settle_s": self.settle_s,
            "settle_source": self.settle_source,
            "duration_s": self.duration_s,
            "segments": [schema.dump(s) for s in self.segments],
            "excitation": self.excitation.describe(),
        }


def _operating_input(plant: Plant, params: SweepParams) -> list[float]:
    u = [0.0] * len(plant.inputs)
    names = [s.name for s in plant.inputs]
    if params.input in names:
        u[names.index(params.input)] = params.offset
    return u


def _loop(params: SweepParams, plant: Plant | None) -> Loop:
    p = params
    if p.controller == "none":
        if p.injection != "actuator":
            raise ConfigError(f"{KEY}.injection", f"{p.injection!r} needs a closed loop: set controller to 'pid' or 'hold'")
        return OpenLoop(p.input, p.offset)
    if p.controller == "pid":
        return PidLoop(_table(p, "pid"), p.input, p.output, p.offset, p.injection, plant, KEY)
    if p.offset != 0.0:
        raise ConfigError(f"{KEY}.offset", "the hold's throttle_us and reference_rad are its operating point: offset applies "
                                           "to controller 'none' or 'pid'")
    return HoldLoop(_table(p, "hold"), p.input, p.output, p.injection, plant, KEY)


class SweepExperiment(ExperimentBase):
    """Runs a ``SweepPlan`` through its loop; records command, excitation, injection point and reference each cycle."""

    name = "sweep"
    params_class = SweepParams
    record_title = "rig.SweepExcitation"
    record_fields = {
        "t_ns": ("integer", "scheduled cycle time [ns since run start]"),
        "value": ("number", "command asked of the input channel, in its unit"),
        "segment": ("string", "approach | ramp | settle | record (stepped, multisine) | hold | sweep | tail (chirp) | return"),
        "index": ("integer", "stepped: frequency index; multisine: recorded period; chirp: 0; -1 outside"),
        "freq_hz": ("number", "stepped: frequency; chirp: instantaneous frequency [Hz]; 0 otherwise"),
        "excitation": ("number", "excitation at the injection point, in that point's unit"),
        "injection": ("string", "actuator | reference | controller_output"),
        "reference": ("number", "closed loop: the controller's reference on the output, in its unit; NaN open loop"),
    }

    def __init__(self, params: SweepParams, plant: Plant | None) -> None:
        self.params = params
        self.schedule = SweepPlan.build(params, plant)
        self.loop = _loop(params, plant)
        self._t_last = -math.inf
        self._y_min, self._y_max = math.inf, -math.inf

    def _injection_channel(self) -> str:
        p = self.params
        if p.injection == "actuator":
            return p.input
        if p.injection == "reference":
            return f"reference:{p.output}"
        return f"torque:{p.output}" if p.controller == "hold" else f"controller_output:{p.input}"

    def plan(self) -> Plan:
        """Duration, every excited frequency, the command and reference ranges of the loop and excitation."""
        p, ex = self.params, self.schedule.excitation
        commands, references = self.loop.spans(KEY, p.amplitude)
        return Plan(
            duration_s=self.schedule.duration_s,
            duration_key=f"{KEY}.{self._longest_part()}",
            frequencies=tuple(Frequency(key, f) for key, f in ex.frequencies(KEY)),
            commands=commands,
            references=references,
            excitation={"type": ex.kind, "injection": p.injection, "channel": self._injection_channel(), "controller": p.controller,
                        "t_start_s": ex.t_start, "t_stop_s": ex.t_stop},
        )

    def _longest_part(self) -> str:
        """The parameter behind most of the run time (what a refused duration names)."""
        p, ex = self.params, self.schedule.excitation
        parts = {"approach_s": 2 * p.approach_s}
        if isinstance(ex, Stepped):
            periods = sum(1.0 / f for f in p.freq_hz)
            parts |= {"settle_s": len(p.freq_hz) * self.schedule.settle_s, "periods": p.periods * periods, "ramp_periods": p.ramp_periods * periods}
        elif isinstance(ex, Chirp):
            parts |= {"settle_s": self.schedule.settle_s, "chirp.t_rec_s": ex.params.t_rec_s, "chirp.tail_s": ex.tail_s}
        else:
            period = ex.params.period_s
            parts |= {"multisine.settle_periods": ex.settle_periods * period, "multisine.periods": ex.params.periods * period}
        return max(parts, key=lambda name: parts[name])

    def outputs(self) -> list[str]:
        """The actuator channels the loop drives (open loop: the input)."""
        return self.loop.outputs()

    def sensors(self) -> list[str]:
        """The measured output, and whatever the controller reads."""
        return [self.params.output] + [s for s in self.loop.sensors() if s != self.params.output]

    def bind(self, control: Any) -> None:
        """Keep the run's control and hand it to the loop."""
        super().bind(control)
        self.loop.bind(control)

    def step(self, t_s: float, sensors: SensorView) -> tuple[dict[str, float], dict[str, Any]]:
        """Commands for this cycle and the excitation record."""
        ramp, e, segment, index, freq = self.schedule.parts(t_s)
        commands, reference = self.loop.step(t_s, sensors, ramp, e)
        self._t_last = t_s
        ex = self.schedule.excitation
        if ex.t_start <= t_s < ex.t_stop:  # the output's range under the excitation: not on the way there (a chirp's settling too) and back
            y = sensors[self.params.output]
            self._y_min, self._y_max = min(self._y_min, y), max(self._y_max, y)
        return commands, {"value": commands[self.params.input], "segment": segment, "index": index, "freq_hz": freq,
                          "excitation": e, "injection": self.params.injection, "reference": reference}

    def metrics(self) -> dict[str, Any]:
        """Excitation and injection, what the run covered [s], the measured output range [output unit] while the
        excitation ran (not the approach from rest, a chirp's settling before its waveform, nor the return).

        ``frequencies_hz``: stepped dwells, chirp start and stop, multisine lines;
        ``recorded_s``: time of the analysed windows the run covered;
        ``completed``: every analysed window covered; stepped adds ``completed_frequencies``.
        """
        ex = self.schedule.excitation
        if isinstance(ex, Stepped):
            windows, freqs = [(s.t_record, s.t_end) for s in ex.segments], list(self.params.freq_hz)
        else:
            windows = [tuple(ex.describe()["window_s"])]
            freqs = ex.lines_hz if isinstance(ex, Multisine) else [ex.params.f_start_hz, ex.params.f_stop_hz]
        out: dict[str, Any] = {
            "excitation": ex.kind,
            "injection": self.params.injection,
            "controller": self.params.controller,
            "frequencies_hz": freqs,
            "recorded_s": sum(min(max(self._t_last - a, 0.0), b - a) for a, b in windows),
            "completed": bool(self._t_last >= windows[-1][1] - 1e-9),
            "output_min": self._y_min if math.isfinite(self._y_min) else None,
            "output_max": self._y_max if math.isfinite(self._y_max) else None,
        }
        if isinstance(ex, Stepped):
            out["completed_frequencies"] = sum(self._t_last >= s.t_end - 1e-9 for s in ex.segments)
        return out

    def describe(self) -> dict[str, Any]:
        """Parameters and plan, the injection point, the loop, and what ``rig identify`` takes as input."""
        p = self.params
        plant_input = f"the logged command on {p.input!r}"
        return self.schedule.describe() | {
            "injection": {"point": p.injection, "channel": self._injection_channel(), "controller": p.controller},
            "loop": self.loop.describe(),
            "identify": {"default": f"plant: {plant_input} → {p.output!r}",
                         "estimator": "open loop: u → y; closed loop: joint input-output with the excitation as instrument",
                         "alternative": f"--target loop: the excitation at {self._injection_channel()} → {p.output!r}"},
        }
