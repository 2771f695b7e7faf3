"""Excitation signals of the sweep: stepped sine, chirp (ArduPilot SystemID semantics), Schroeder multisine.

Each generator is a pure function of time: ``value(t)`` gives the excitation
[unit of its injection point, ``amplitude`` scale] added to the operating
point, with the part of the plan it is in. Times are seconds from the run's
start; the generator starts at ``t0``. ``describe()`` is plain data for the
log — a ``*Description`` dataclass dumped, which ``rig identify`` reads back
through ``rig.schema`` (so a hand-edited description is refused naming its key
before any analysis); ``frequencies()`` lists the excited frequencies [Hz] with
the parameter key a refused plan names.

* ``Stepped`` — sinestream: per frequency a linear amplitude ramp-in of
  ``ramp_periods`` periods, ``settle_s`` of settling, ``periods`` recorded whole periods.
* ``Chirp`` — ArduPilot's ``AP_Math/chirp.cpp`` as its SystemID mode calls it:
  the waveform lasts ``t_rec_s``; its first ``2/f_start`` s (SystemID's
  ``time_const_freq``, "two full cycles at the starting frequency") hold
  ``f_start``, then the frequency rises exponentially,
  ``ω(t) = ω_start exp(B (t − t_c)/(t_rec − t_c))``, ``B = ln(ω_stop/ω_start)``,
  phase ``ω_start (t_rec − t_c)/B (exp(·) − 1)``; a raised-cosine window fades
  the magnitude in over the first ``t_fade_in_s`` and out over the last
  ``t_fade_out_s``. SystemID's 1-s delay before the waveform is our settle
  time; after the waveform a ``tail_s`` of zero excitation lets the response decay
  (the FRF window includes it).
* ``Multisine`` — harmonics ``k_i / period_s`` on a band (or listed), equal
  amplitudes, Schroeder phases ``φ_i = −π i (i − 1)/N`` (i = 1..N, low crest
  factor); scaled so that its peak is ``amplitude``; amplitude ramped in over
  the first period, ``settle_periods`` periods of settling, then ``periods``
  recorded whole periods.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from rig import schema
from rig.errors import ConfigError

GRID_TOLERANCE = 1e-6  # a listed multisine line may be off k/period_s by this fraction of 1/period_s
PEAK_SAMPLES_PER_LINE = 64  # grid over one period for the multisine's peak
MAX_PEAK_SAMPLES = 20_000_000  # lines × grid points of that peak search (~160 MB of float64 at most)


def _agrees(key: str, logged: tuple[float, ...], derived: tuple[float, ...], source: str, unit: str) -> None:
    """``ConfigError`` naming ``key`` unless the logged values are the ones derived from ``source`` (to rounding)."""
    if not all(math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9) for a, b in zip(logged, derived)):
        text = ", ".join(f"{v:g}" for v in logged), ", ".join(f"{v:g}" for v in derived)
        raise ConfigError(key, f"[{text[0]}] {unit} is not {source} = [{text[1]}] {unit} (one of them edited?)")


@dataclass(frozen=True)
class Segment:
    """One frequency of a stepped sine; times [s] from the start of the run (its ``record`` window is demodulated)."""

    index: int = field(metadata={"min": 0})
    freq_hz: float = field(metadata={"gt": 0.0, "doc": "[Hz]"})
    t_start: float = field(metadata={"min": 0.0, "doc": "ramp-in starts [s]"})
    t_settle: float = field(metadata={"doc": "settling starts [s]"})
    t_record: float = field(metadata={"doc": "recorded periods start [s]"})
    t_end: float = field(metadata={"doc": "recorded periods end [s]"})

    def validate(self) -> None:
        """Times in order, ``t_start ≤ t_settle ≤ t_record < t_end`` (``rig.schema`` calls it as a log is read back)."""
        for earlier, later in (("t_start", "t_settle"), ("t_settle", "t_record")):
            if not getattr(self, earlier) <= getattr(self, later):
                raise ConfigError(later, f"{getattr(self, later):g} s is before {earlier} {getattr(self, earlier):g} s")
        if not self.t_record < self.t_end:
            raise ConfigError("t_end", f"{self.t_end:g} s is not after t_record {self.t_record:g} s")


@dataclass(frozen=True)
class SteppedDescription:
    """A stepped sine as logged (``Stepped.describe``): the segments, back to back."""

    type: Literal["stepped"]
    amplitude: float = field(metadata={"gt": 0.0, "doc": "[injection unit]"})
    segments: tuple[Segment, ...] = field(metadata={"nonempty": True})

    def validate(self) -> None:
        """Each segment numbered by its place and starting at or after the end of the one before."""
        for i, (before, seg) in enumerate(zip((None, *self.segments), self.segments)):
            if seg.index != i:
                raise ConfigError(f"segments[{i}].index", f"is {seg.index}, not its place {i}")
            if before is not None and seg.t_start < before.t_end - 1e-9:
                raise ConfigError(f"segments[{i}].t_start", f"{seg.t_start:g} s is inside segment {i - 1} (ends {before.t_end:g} s)")


@dataclass(frozen=True)
class Stepped:
    """Stepped sine of ``amplitude`` over ``segments`` (see module docstring)."""

    amplitude: float
    segments: tuple[Segment, ...]
    kind: str = "stepped"

    @classmethod
    def build(cls, freq_hz: list[float], amplitude: float, periods: int, ramp_periods: float, settle_s: float, t0: float) -> Stepped:
        """Segments back to back from ``t0`` [s], each ``ramp_periods/f + settle_s + periods/f`` long."""
        t, segments = t0, []
        for i, f in enumerate(freq_hz):
            t_settle = t + ramp_periods / f
            t_record = t_settle + settle_s
            t_end = t_record + periods / f
            segments.append(Segment(i, f, t, t_settle, t_record, t_end))
            t = t_end
        return cls(amplitude, tuple(segments))

    @property
    def t_start(self) -> float:
        """Start of the excitation [s]."""
        return self.segments[0].t_start

    @property
    def t_stop(self) -> float:
        """End of the excitation [s]."""
        return self.segments[-1].t_end

    def value(self, t: float) -> tuple[float, str, int, float]:
        """(excitation, segment ramp | settle | record, frequency index, frequency [Hz]) at ``t`` inside the excitation."""
        seg = self.segments[max(0, bisect_right([s.t_start for s in self.segments], t) - 1)]
        phase = 2.0 * math.pi * seg.freq_hz * (t - seg.t_start)
        if t < seg.t_settle:
            gain, name = (t - seg.t_start) / (seg.t_settle - seg.t_start), "ramp"
        else:
            gain, name = 1.0, "settle" if t < seg.t_record else "record"
        return gain * self.amplitude * math.sin(phase), name, seg.index, seg.freq_hz

    def frequencies(self, key: str) -> list[tuple[str, float]]:
        """Every dwell frequency with its parameter key ``KEY.freq_hz[i]``."""
        return [(f"{key}.freq_hz[{s.index}]", s.freq_hz) for s in self.segments]

    def describe(self) -> dict[str, Any]:
        """Type, amplitude and the segments (their ``record`` windows are what ``rig identify`` demodulates)."""
        return schema.dump(SteppedDescription(self.kind, self.amplitude, self.segments))


@dataclass(frozen=True)
class ChirpParams:
    """``[experiment.sweep.chirp]``: ArduPilot SystemID's SID_F_START_HZ, SID_F_STOP_HZ, SID_T_REC, SID_T_FADE_IN/OUT.

    The magnitude (SID_MAGNITUDE) is ``experiment.sweep.amplitude``.
    """

    f_start_hz: float = field(metadata={"gt": 0.0, "doc": "start frequency, held for 2/f_start s first [Hz]"})
    f_stop_hz: float = field(metadata={"gt": 0.0, "doc": "stop frequency [Hz]"})
    t_rec_s: float = field(metadata={"gt": 0.0, "doc": "waveform length incl. the start hold and the fades [s]"})
    t_fade_in_s: float = field(default=0.0, metadata={"min": 0.0, "doc": "raised-cosine fade-in [s]"})
    t_fade_out_s: float = field(default=0.0, metadata={"min": 0.0, "doc": "raised-cosine fade-out [s]"})
    tail_s: float | None = field(default=None, metadata={"min": 0.0, "doc": "zero excitation after the waveform, in the FRF window [s]; None = settle time"})


@dataclass(frozen=True, kw_only=True)
class ChirpDescription(ChirpParams):
    """A chirp as logged (``Chirp.describe``): its parameters, the tail it got, the start hold and the FRF window.

    ``rig identify`` analyses ``window_s`` over the bins in ``band_hz``; both must be what the parameters give.
    """

    type: Literal["chirp"]
    amplitude: float = field(metadata={"gt": 0.0, "doc": "magnitude [injection unit]"})
    tail_s: float = field(metadata={"min": 0.0, "doc": "zero excitation after the waveform [s]"})
    t_hold_s: float = field(metadata={"gt": 0.0, "doc": "constant-frequency start, 2/f_start [s]"})
    sweep: Literal["exponential"] = "exponential"
    t_start_s: float = field(metadata={"min": 0.0, "doc": "waveform starts [s]"})
    window_s: tuple[float, float] = field(metadata=schema.WINDOW | {"doc": "FRF window: waveform and tail [s]"})
    band_hz: tuple[float, float] = field(metadata={"each": True, "gt": 0.0, "increasing": True, "doc": "[f_start, f_stop] [Hz]"})

    def validate(self) -> None:
        """``band_hz`` is ``[f_start_hz, f_stop_hz]``, ``window_s`` is ``[t_start_s, t_start_s + t_rec_s + tail_s]``."""
        _agrees("band_hz", self.band_hz, (self.f_start_hz, self.f_stop_hz), "[f_start_hz, f_stop_hz]", "Hz")
        stop = self.t_start_s + self.t_rec_s + self.tail_s
        _agrees("window_s", self.window_s, (self.t_start_s, stop), "[t_start_s, t_start_s + t_rec_s + tail_s]", "s")


@dataclass(frozen=True)
class Chirp:
    """ArduPilot SystemID chirp of ``magnitude`` starting at ``t0`` [s] (see module docstring)."""

    params: ChirpParams
    magnitude: float
    t0: float
    tail_s: float
    kind: str = "chirp"

    @classmethod
    def build(cls, params: ChirpParams, magnitude: float, t0: float, tail_s: float, key: str) -> Chirp:
        """Check the waveform's own consistency (``ConfigError`` naming ``KEY.chirp.*``) and build it."""
        p = params
        if not p.f_start_hz < p.f_stop_hz:
            raise ConfigError(f"{key}.chirp.f_start_hz", f"{p.f_start_hz:g} Hz must be below f_stop_hz {p.f_stop_hz:g} Hz "
                                                         "(a single frequency is the stepped excitation)")
        hold = 2.0 / p.f_start_hz
        if not p.t_rec_s > hold:
            raise ConfigError(f"{key}.chirp.t_rec_s", f"{p.t_rec_s:g} s leaves no sweep after the {hold:g}-s hold at f_start (2/f_start)")
        if p.t_fade_in_s + p.t_fade_out_s > p.t_rec_s:
            raise ConfigError(f"{key}.chirp.t_fade_in_s", f"fade-in {p.t_fade_in_s:g} s + fade-out {p.t_fade_out_s:g} s exceed t_rec_s {p.t_rec_s:g} s")
        return cls(p, magnitude, t0, tail_s)

    @property
    def t_hold_s(self) -> float:
        """ArduPilot's constant-frequency start, ``2/f_start`` [s]."""
        return 2.0 / self.params.f_start_hz

    @property
    def t_start(self) -> float:
        """Start of the waveform [s]."""
        return self.t0

    @property
    def t_stop(self) -> float:
        """End of the tail [s] (waveform end + ``tail_s``)."""
        return self.t0 + self.params.t_rec_s + self.tail_s

    def window(self, tau: float) -> float:
        """Fade window at ``tau`` [s] into the waveform: raised cosine in and out, 1 between, 0 outside."""
        p = self.params
        if tau <= 0.0 or tau > p.t_rec_s:
            return 0.0
        if tau < p.t_fade_in_s:
            return 0.5 - 0.5 * math.cos(math.pi * tau / p.t_fade_in_s)
        out_start = p.t_rec_s - p.t_fade_out_s
        if tau > out_start:
            return 0.5 + 0.5 * math.cos(math.pi * (tau - out_start) / p.t_fade_out_s)
        return 1.0

    def phase_and_frequency(self, tau: float) -> tuple[float, float]:
        """Phase [rad] and instantaneous frequency [Hz] at ``tau`` [s] into the waveform."""
        p, hold = self.params, self.t_hold_s
        w_start = 2.0 * math.pi * p.f_start_hz
        if tau <= hold:
            return w_start * (tau - hold), p.f_start_hz
        growth = math.log(p.f_stop_hz / p.f_start_hz)
        x = math.exp(growth * (tau - hold) / (p.t_rec_s - hold))
        return w_start * (p.t_rec_s - hold) / growth * (x - 1.0), p.f_start_hz * x

    def value(self, t: float) -> tuple[float, str, int, float]:
        """(excitation, segment hold | sweep | tail, 0, instantaneous frequency [Hz] or 0 in the tail) at ``t``."""
        tau = t - self.t0
        if tau > self.params.t_rec_s:
            return 0.0, "tail", 0, 0.0
        phase, freq = self.phase_and_frequency(tau)
        return self.window(tau) * self.magnitude * math.sin(phase), "hold" if tau <= self.t_hold_s else "sweep", 0, freq

    def frequencies(self, key: str) -> list[tuple[str, float]]:
        """Start and stop frequency with their keys."""
        return [(f"{key}.chirp.f_start_hz", self.params.f_start_hz), (f"{key}.chirp.f_stop_hz", self.params.f_stop_hz)]

    def describe(self) -> dict[str, Any]:
        """Type, magnitude, the ArduPilot parameters, the start hold and the FRF window [s] (``ChirpDescription``)."""
        p = self.params
        return schema.dump(ChirpDescription(**(schema.dump(p) | {"tail_s": self.tail_s}), type=self.kind, amplitude=self.magnitude,
                                            t_hold_s=self.t_hold_s, t_start_s=self.t_start, window_s=(self.t_start, self.t_stop),
                                            band_hz=(p.f_start_hz, p.f_stop_hz)))


@dataclass(frozen=True)
class MultisineParams:
    """``[experiment.sweep.multisine]``: period, lines (a band of harmonics or a list), settling and recorded periods."""

    period_s: float = field(metadata={"gt": 0.0, "doc": "period; the lines are harmonics of 1/period_s [s]"})
    f_min_hz: float | None = field(default=None, metadata={"gt": 0.0, "doc": "lowest line of the band [Hz]"})
    f_max_hz: float | None = field(default=None, metadata={"gt": 0.0, "doc": "highest line of the band [Hz]"})
    freq_hz: list[float] = field(default_factory=list, metadata={"each": True, "gt": 0.0, "doc": "explicit lines instead of a band [Hz]"})
    periods: int = field(default=4, metadata={"min": 2, "doc": "recorded whole periods (≥ 2: coherence from their spread)"})
    settle_periods: int | None = field(default=None, metadata={"min": 1, "doc": "periods of settling after the one-period ramp-in, before recording; None = ⌈settle time/period⌉ (≥ 1)"})


@dataclass(frozen=True, kw_only=True)
class MultisineDescription(MultisineParams):
    """A multisine as logged (``Multisine.describe``): its parameters, the settling it got, lines, phases, the window.

    ``rig identify`` demodulates ``lines_hz`` over ``periods`` whole periods from ``window_s[0]``: the lines must be
    the harmonics of ``1/period_s`` listed, the window those periods.
    """

    type: Literal["multisine"]
    amplitude: float = field(metadata={"gt": 0.0, "doc": "peak [injection unit]"})
    periods: int = field(metadata={"min": 2, "doc": "recorded whole periods, the ones demodulated (no default here)"})
    settle_periods: int = field(metadata={"min": 1, "doc": "periods of settling after the one-period ramp-in, before recording"})
    harmonics: tuple[int, ...] = field(metadata={"nonempty": True, "each": True, "min": 1, "increasing": True})
    lines_hz: tuple[float, ...] = field(metadata={"nonempty": True, "each": True, "gt": 0.0, "increasing": True, "doc": "[Hz]"})
    phases_rad: tuple[float, ...] = field(metadata={"doc": "Schroeder phases [rad]"})
    line_amplitude: float = field(metadata={"gt": 0.0, "doc": "amplitude of each line [injection unit]"})
    crest_factor: float = field(metadata={"gt": 0.0})
    t_start_s: float = field(metadata={"min": 0.0, "doc": "excitation starts [s]"})
    t_record_s: float = field(metadata={"min": 0.0, "doc": "recorded periods start [s]"})
    window_s: tuple[float, float] = field(metadata=schema.WINDOW | {"doc": "the recorded periods [s]"})

    def validate(self) -> None:
        """Line ``i`` is ``harmonics[i] / period_s``; ``window_s`` is ``[t_record_s, t_record_s + periods × period_s]``."""
        if len(self.lines_hz) != len(self.harmonics):
            raise ConfigError("lines_hz", f"{len(self.lines_hz)} lines for {len(self.harmonics)} harmonics")
        for i, (f, k) in enumerate(zip(self.lines_hz, self.harmonics)):
            if abs(f * self.period_s - k) > GRID_TOLERANCE:
                raise ConfigError(f"lines_hz[{i}]", f"{f:g} Hz is not harmonics[{i}]/period_s = {k / self.period_s:g} Hz")
        stop = self.t_record_s + self.periods * self.period_s
        _agrees("window_s", self.window_s, (self.t_record_s, stop), "[t_record_s, t_record_s + periods × period_s]", "s")


def _harmonics(p: MultisineParams, key: str) -> list[int]:
    """The harmonic numbers of the lines (``ConfigError`` for off-grid, duplicate or missing lines)."""
    f0 = 1.0 / p.period_s
    if p.freq_hz:
        if p.f_min_hz is not None or p.f_max_hz is not None:
            raise ConfigError(f"{key}.multisine.freq_hz", "give either freq_hz or the band f_min_hz/f_max_hz, not both")
        ks = []
        for i, f in enumerate(p.freq_hz):
            k = round(f / f0)
            if k < 1 or abs(f / f0 - k) > GRID_TOLERANCE:
                raise ConfigError(f"{key}.multisine.freq_hz[{i}]", f"{f:g} Hz is not a harmonic of 1/period_s = {f0:g} Hz "
                                                                   f"(nearest {max(k, 1) * f0:g} Hz)")
            ks.append(k)
        if len(set(ks)) != len(ks):
            raise ConfigError(f"{key}.multisine.freq_hz", "two lines fall on the same harmonic")
        return sorted(ks)
    if p.f_min_hz is None or p.f_max_hz is None:
        raise ConfigError(f"{key}.multisine.f_min_hz", "give the band f_min_hz and f_max_hz, or the lines freq_hz")
    if not p.f_min_hz <= p.f_max_hz:
        raise ConfigError(f"{key}.multisine.f_min_hz", f"{p.f_min_hz:g} Hz is above f_max_hz {p.f_max_hz:g} Hz")
    if p.f_max_hz / f0 * PEAK_SAMPLES_PER_LINE > MAX_PEAK_SAMPLES:  # before listing the lines: there could be 1e300
        _refuse_peak_search(f"{key}.multisine.f_max_hz", p.f_max_hz, p.f_max_hz / f0, None)
    ks = list(range(math.ceil(p.f_min_hz / f0 - GRID_TOLERANCE), math.floor(p.f_max_hz / f0 + GRID_TOLERANCE) + 1))
    if not ks:
        raise ConfigError(f"{key}.multisine.period_s", f"no harmonic of 1/period_s = {f0:g} Hz lies in [{p.f_min_hz:g}, {p.f_max_hz:g}] Hz")
    return ks


def _refuse_peak_search(key: str, f_hz: float, harmonic: float, lines: int | None) -> None:
    """``ConfigError`` naming ``key``: a multisine whose peak search (``PEAK_SAMPLES_PER_LINE`` points per period of its
    highest ``harmonic``, at ``f_hz``, for each of its ``lines``) exceeds ``MAX_PEAK_SAMPLES``."""
    what = f"{lines} line{'s' if lines != 1 else ''} up to" if lines is not None else "a line at"
    raise ConfigError(key, f"{what} {f_hz:g} Hz, harmonic {harmonic:.6g} of 1/period_s: more lines × harmonics than a "
                           f"multisine takes (lines × highest harmonic ≤ {MAX_PEAK_SAMPLES // PEAK_SAMPLES_PER_LINE}); "
                           "a narrower band or a shorter period_s")


def schroeder_phases(n: int) -> np.ndarray:
    """Schroeder's phases ``φ_i = −π i (i − 1)/n`` [rad] for lines i = 1..n of equal amplitude."""
    i = np.arange(1, n + 1)
    return -np.pi * i * (i - 1) / n


@dataclass(frozen=True)
class Multisine:
    """Schroeder multisine with peak ``amplitude`` starting at ``t0`` [s] (see module docstring)."""

    params: MultisineParams
    amplitude: float
    t0: float
    harmonics: tuple[int, ...]
    settle_periods: int
    peak_unit: float  # peak of the unit-amplitude sum over one period
    kind: str = "multisine"

    @classmethod
    def build(cls, params: MultisineParams, amplitude: float, t0: float, settle_s: float, key: str) -> Multisine:
        """Lines from the band or the list; settling periods from ``params`` or ``⌈settle_s/period⌉``."""
        ks = tuple(_harmonics(params, key))
        if len(ks) * PEAK_SAMPLES_PER_LINE * max(ks) > MAX_PEAK_SAMPLES:
            which = "freq_hz" if params.freq_hz else "f_max_hz"
            _refuse_peak_search(f"{key}.multisine.{which}", max(ks) / params.period_s, max(ks), len(ks))
        settle = params.settle_periods if params.settle_periods is not None else max(1, math.ceil(settle_s / params.period_s - 1e-9))
        grid = np.linspace(0.0, params.period_s, PEAK_SAMPLES_PER_LINE * max(ks), endpoint=False)
        peak = float(np.max(np.abs(_unit_sum(grid, ks, params.period_s))))
        return cls(params, amplitude, t0, ks, settle, peak)

    @property
    def lines_hz(self) -> list[float]:
        """Excited frequencies [Hz]."""
        return [k / self.params.period_s for k in self.harmonics]

    @property
    def t_record(self) -> float:
        """Start of the recorded periods [s]: after the one-period ramp-in and the settling periods."""
        return self.t0 + (1 + self.settle_periods) * self.params.period_s

    @property
    def t_start(self) -> float:
        """Start of the excitation [s]."""
        return self.t0

    @property
    def t_stop(self) -> float:
        """End of the recorded periods [s]."""
        return self.t_record + self.params.periods * self.params.period_s

    @property
    def crest_factor(self) -> float:
        """Peak / RMS of the periodic signal (√2 for one sine)."""
        return self.peak_unit / math.sqrt(len(self.harmonics) / 2.0)

    def value(self, t: float) -> tuple[float, str, int, float]:
        """(excitation, segment ramp | settle | record, recorded period number or -1, 0) at ``t``."""
        tau, period = t - self.t0, self.params.period_s
        e = float(_unit_sum(np.array([tau]), self.harmonics, period)[0]) * self.amplitude / self.peak_unit
        if tau < period:
            return e * max(tau, 0.0) / period, "ramp", -1, 0.0
        if t < self.t_record:
            return e, "settle", -1, 0.0
        return e, "record", min(int((t - self.t_record) // period), self.params.periods - 1), 0.0

    def frequencies(self, key: str) -> list[tuple[str, float]]:
        """Lowest and highest line, with the key that sets them."""
        p = self.params
        names = ("freq_hz", "freq_hz") if p.freq_hz else ("f_min_hz", "f_max_hz")
        return [(f"{key}.multisine.{names[0]}", self.lines_hz[0]), (f"{key}.multisine.{names[1]}", self.lines_hz[-1])]

    def describe(self) -> dict[str, Any]:
        """Type, peak amplitude, lines, phases, crest factor and the recorded window [s] (``MultisineDescription``)."""
        return schema.dump(MultisineDescription(
            **(schema.dump(self.params) | {"settle_periods": self.settle_periods}), type=self.kind, amplitude=self.amplitude,
            harmonics=self.harmonics, lines_hz=tuple(self.lines_hz), phases_rad=tuple(schroeder_phases(len(self.harmonics)).tolist()),
            line_amplitude=self.amplitude / self.peak_unit, crest_factor=self.crest_factor, t_start_s=self.t_start,
            t_record_s=self.t_record, window_s=(self.t_record, self.t_stop)))


def _unit_sum(tau: np.ndarray, harmonics: tuple[int, ...] | list[int], period_s: float) -> np.ndarray:
    """``Σ cos(2π k_i τ/period + φ_i)`` of unit amplitudes at times ``tau`` [s]."""
    k = np.asarray(harmonics, dtype=float)[:, None]
    phases = schroeder_phases(len(harmonics))[:, None]
    return np.cos(2.0 * np.pi * k * np.asarray(tau)[None, :] / period_s + phases).sum(axis=0)


Excitation = Stepped | Chirp | Multisine
Description = SteppedDescription | ChirpDescription | MultisineDescription
#: the logged ``type`` of each excitation → the dataclass its description loads as
DESCRIPTIONS: dict[str, type[Description]] = {"stepped": SteppedDescription, "chirp": ChirpDescription, "multisine": MultisineDescription}
