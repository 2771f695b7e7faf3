"""Excitation signals of the sweep: stepped sine, chirp (ArduPilot SystemID semantics), Schroeder multisine.

Each generator is a pure function of time: ``value(t)`` gives the excitation
[unit of its injection point, ``amplitude`` scale] added to the operating
point, with the part of the plan it is in. Times are seconds from the run's
start; the generator starts at ``t0``. ``describe()`` is plain data for the
log (``rig identify`` reads it back); ``frequencies()`` lists the excited
frequencies [Hz] with the parameter key a refused plan names.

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
from typing import Any

import numpy as np

from rig import schema
from rig.errors import ConfigError

GRID_TOLERANCE = 1e-6  # a listed multisine line may be off k/period_s by this fraction of 1/period_s
PEAK_SAMPLES_PER_LINE = 64  # grid over one period for the multisine's peak


@dataclass(frozen=True)
class Segment:
    """One frequency of a stepped sine; times [s] from the start of the run."""

    index: int
    freq_hz: float
    t_start: float
    t_settle: float
    t_record: float
    t_end: float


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
        return {"type": self.kind, "amplitude": self.amplitude, "segments": [schema.dump(s) for s in self.segments]}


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
        """Type, magnitude, the ArduPilot parameters, the start hold and the FRF window [s]."""
        return {"type": self.kind, "amplitude": self.magnitude, **schema.dump(self.params), "tail_s": self.tail_s,
                "t_hold_s": self.t_hold_s, "sweep": "exponential", "t_start_s": self.t_start,
                "window_s": [self.t_start, self.t_stop], "band_hz": [self.params.f_start_hz, self.params.f_stop_hz]}


@dataclass(frozen=True)
class MultisineParams:
    """``[experiment.sweep.multisine]``: period, lines (a band of harmonics or a list), settling and recorded periods."""

    period_s: float = field(metadata={"gt": 0.0, "doc": "period; the lines are harmonics of 1/period_s [s]"})
    f_min_hz: float | None = field(default=None, metadata={"gt": 0.0, "doc": "lowest line of the band [Hz]"})
    f_max_hz: float | None = field(default=None, metadata={"gt": 0.0, "doc": "highest line of the band [Hz]"})
    freq_hz: list[float] = field(default_factory=list, metadata={"each": True, "gt": 0.0, "doc": "explicit lines instead of a band [Hz]"})
    periods: int = field(default=4, metadata={"min": 2, "doc": "recorded whole periods (≥ 2: coherence from their spread)"})
    settle_periods: int | None = field(default=None, metadata={"min": 1, "doc": "periods before recording; None = ⌈settle time/period⌉ (≥ 1)"})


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
    ks = list(range(math.ceil(p.f_min_hz / f0 - GRID_TOLERANCE), math.floor(p.f_max_hz / f0 + GRID_TOLERANCE) + 1))
    if not ks:
        raise ConfigError(f"{key}.multisine.period_s", f"no harmonic of 1/period_s = {f0:g} Hz lies in [{p.f_min_hz:g}, {p.f_max_hz:g}] Hz")
    return ks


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
        """Start of the recorded periods [s]."""
        return self.t0 + self.settle_periods * self.params.period_s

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
        """Type, peak amplitude, lines, phases, crest factor and the recorded window [s]."""
        return {"type": self.kind, "amplitude": self.amplitude, **schema.dump(self.params), "settle_periods": self.settle_periods,
                "harmonics": list(self.harmonics), "lines_hz": self.lines_hz, "phases_rad": schroeder_phases(len(self.harmonics)).tolist(),
                "line_amplitude": self.amplitude / self.peak_unit, "crest_factor": self.crest_factor,
                "t_start_s": self.t_start, "t_record_s": self.t_record, "window_s": [self.t_record, self.t_stop]}


def _unit_sum(tau: np.ndarray, harmonics: tuple[int, ...] | list[int], period_s: float) -> np.ndarray:
    """``Σ cos(2π k_i τ/period + φ_i)`` of unit amplitudes at times ``tau`` [s]."""
    k = np.asarray(harmonics, dtype=float)[:, None]
    phases = schroeder_phases(len(harmonics))[:, None]
    return np.cos(2.0 * np.pi * k * np.asarray(tau)[None, :] / period_s + phases).sum(axis=0)


Excitation = Stepped | Chirp | Multisine
