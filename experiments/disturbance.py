"""Disturbance-load test on the gimbal (``rig run disturbance``; seed 002 ch. 5, seed 000's torque profile).

The attitude hold of ``experiments.hold`` (its PID per axis, or a PD with
``hold.ki = [0, 0, 0]``) runs unchanged — this experiment wraps a
``HoldExperiment`` built from ``[experiment.disturbance.hold]`` — while a
disturbance starts at ``load_at_s``:

* ``kind = "load"`` — an asymmetric load (``load_mass_kg``; seed 002 gives no
  mass or position) is attached. Bench: an operator prompt; the load time is
  the confirmation time. Simulation: the plant attaches ``[plant.disturbances.load]``
  at its ``attach_s`` and the prompt is confirmed at once; mass and time must
  equal the experiment's (refused otherwise, so before/after are split where
  the load really came).
* ``kind = "torque"`` — seed 000's sinusoidal torques
  ``[plant.disturbances.torque]`` (simulation only; its ``start_s`` must equal
  ``load_at_s``, its frequencies enter the plan check).

Metrics per axis (roll, pitch, yaw), from the hold's error (reference − attitude):
``rms_error_before_rad`` (engaged cycles before the load), ``peak_deviation_rad``
and ``rms_error_after_rad`` (from the load on), ``recovery_time_s`` (from the
load until |error| stays inside the band max(``band_rms_factor`` × pre-load RMS,
``band_floor_rad``) to the end, for at least the last ``residual_window_s``; None if it
does not: an oscillation still swinging through the band is not a recovery), and the residual
oscillation over the last ``residual_window_s``: ``residual_amplitude_rad`` and
``residual_frequency_hz`` of a least-squares sine fit (started at the
zero-padded FFT peak; between one period in the window and Nyquist; a fit
pinned at one period, or none converging: NaN, with half the peak-to-peak
when none converges).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy.optimize import curve_fit

from controllers.attitude_hold import AXES
from experiments.base import ExperimentBase, Frequency, Plan, RunControl, SensorView
from experiments.hold import HoldExperiment, HoldParams
from plants.base import Plant
from plants.gimbal import GimbalBench
from rig import schema
from rig.errors import ConfigError

KEY = "experiment.disturbance"
HOLD_KEY = "experiment.hold"


@dataclass(frozen=True)
class DisturbanceParams:
    """``[experiment.disturbance]``: the hold (``.hold``), the disturbance and the scoring band."""

    hold: HoldParams
    kind: Literal["load", "torque"] = "load"
    load_at_s: float = field(default=5.0, metadata={"gt": 0.0, "doc": "load attached / torque started at [s]"})
    load_mass_kg: float = field(default=0.02, metadata={"gt": 0.0, "doc": "mass of the load (kind load) [kg]"})
    band_rms_factor: float = field(default=3.0, metadata={"gt": 0.0, "doc": "recovery band: this × pre-load RMS error [1] …"})
    band_floor_rad: float = field(default=0.0035, metadata={"gt": 0.0, "doc": "… but at least this [rad]"})
    residual_window_s: float = field(default=5.0, metadata={"gt": 0.0, "doc": "residual oscillation: last part of the run [s]"})


def _rekey(key: str) -> str:
    """The hold's parameter key as this experiment's (``experiment.hold.x`` → ``experiment.disturbance.hold.x``)."""
    return key.replace(HOLD_KEY, f"{KEY}.hold", 1) if key.startswith(HOLD_KEY) else key


def sine_fit(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(amplitude, frequency [Hz]) of the sine best fitting ``y(t)`` (offset free), its frequency between one period
    in the record and Nyquist; start: the zero-padded FFT peak. A record that holds no whole period of any sine (the
    fit does not converge) gives half its peak-to-peak and NaN: unbounded, a fit at 1/(16 × the record) traded two
    huge cancelling terms for a 0.45-rad "amplitude" of a ±1.5-mrad error. A sine that swings less than one step of a
    quantized record (an encoder count) is the flicker of a count, not an oscillation: it has no frequency (NaN)."""
    y = y - np.mean(y)
    if len(y) < 4 or not np.any(y):
        return 0.0, math.nan
    dt = float(np.mean(np.diff(t)))
    s = t - t[0]
    f_min, f_max = 1.0 / float(s[-1]), 0.5 / dt
    n = 16 * len(y)
    spectrum = np.abs(np.fft.rfft(y * np.hanning(len(y)), n))
    f0 = min(max(float(np.fft.rfftfreq(n, dt)[1 + np.argmax(spectrum[1:])]), f_min), f_max)

    def model(s, f, a, b, c):
        return a * np.sin(2 * np.pi * f * s) + b * np.cos(2 * np.pi * f * s) + c

    try:
        (f, a, b, _), _ = curve_fit(model, s, y, p0=(f0, np.std(y), 0.0, 0.0),
                                    bounds=([f_min, -np.inf, -np.inf, -np.inf], [f_max, np.inf, np.inf, np.inf]))
    except RuntimeError:  # no sine: what the record swings, and no frequency (not the FFT's start as a result)
        return float(np.ptp(y) / 2.0), math.nan
    pinned = f <= f_min * (1 + 1e-6)  # the slowest sine the window holds: no oscillation of its own was found
    amplitude = float(math.hypot(a, b))
    flicker = 2.0 * amplitude < quantum(y)  # swings less than one step of a quantized record
    return amplitude, math.nan if pinned or flicker else float(f)


LEVEL_MERGE = 0.01  # values closer than this fraction of a record's range are one level (``quantum``)
LEVEL_WIDTH = 0.01  # a quantized record's levels are this narrow against the step between them, at most


def quantum(y: np.ndarray) -> float:
    """The step of a quantized record ``y`` (an encoder's count, seen through the attitude's conversion), 0 for one
    that is not quantized.

    Values within ``LEVEL_MERGE`` of the record's range of one another are one level: an Euler error of joint
    angles takes, for one count, −1.539 and −1.534 mrad, and for none, 0 and −5 µrad (a count of 4096/rev is 1.534
    mrad). The record is quantized when every level is narrower than ``LEVEL_WIDTH`` of the smallest step between
    levels; the step is that smallest step. A continuous record (an estimator's) forms levels as wide as its swing.
    """
    levels = np.unique(y)
    span = float(levels[-1] - levels[0]) if len(levels) else 0.0
    if span == 0.0:
        return 0.0
    gaps = np.diff(levels)
    breaks = np.nonzero(gaps > LEVEL_MERGE * span)[0]  # a new level starts after each
    if breaks.size == 0:
        return 0.0
    starts = np.concatenate(([0], breaks + 1))
    ends = np.concatenate((breaks, [len(levels) - 1]))
    step = float(np.min(levels[starts[1:]] - levels[ends[:-1]]))
    width = float(np.max(levels[ends] - levels[starts]))
    return step if width <= LEVEL_WIDTH * step else 0.0


class DisturbanceExperiment(ExperimentBase):
    """Attitude hold with a load attached or a torque profile started mid-run (see module docstring)."""

    name = "disturbance"
    closed_loop = True
    params_class = DisturbanceParams
    record_title = "rig.DisturbanceHold"
    record_fields = {**HoldExperiment.record_fields,
                     "disturbed": ("boolean", "the load is on / the torque profile runs (from the load time on)")}

    def __init__(self, params: DisturbanceParams, plant: Plant | None) -> None:
        try:
            self.hold = HoldExperiment(params.hold, plant)
        except ConfigError as exc:
            raise ConfigError(_rekey(exc.key), exc.message) from None
        assert isinstance(plant, GimbalBench)
        dist = plant.params.disturbances
        self.params = params
        duration = params.hold.duration_s
        if params.load_at_s + params.residual_window_s > duration:
            raise ConfigError(f"{KEY}.load_at_s", f"{params.load_at_s:g} s + residual_window_s {params.residual_window_s:g} s "
                                                  f"is beyond the run's hold.duration_s {duration:g} s")
        if params.kind == "load":
            if not math.isclose(dist.load.mass_kg, params.load_mass_kg, rel_tol=1e-9):
                raise ConfigError(f"{KEY}.load_mass_kg", f"plans {params.load_mass_kg:g} kg but the simulated plant carries "
                                                         f"{dist.load.mass_kg:g} kg (set plant.disturbances.load.mass_kg to match)")
            if not math.isclose(dist.load.attach_s, params.load_at_s, abs_tol=1e-9):
                raise ConfigError(f"{KEY}.load_at_s", f"plans the load at {params.load_at_s:g} s but the simulated plant attaches "
                                                      f"it at {dist.load.attach_s:g} s (plant.disturbances.load.attach_s)")
        else:
            if not any(dist.torque.amplitude_nm):
                raise ConfigError(f"{KEY}.kind", "torque, but plant.disturbances.torque.amplitude_nm is zero")
            if not math.isclose(dist.torque.start_s, params.load_at_s, abs_tol=1e-9):
                raise ConfigError(f"{KEY}.load_at_s", f"plans the torque from {params.load_at_s:g} s but the simulated plant "
                                                      f"starts it at {dist.torque.start_s:g} s (plant.disturbances.torque.start_s)")
        if params.kind == "torque" and dist.load.mass_kg > 0 or params.kind == "load" and any(dist.torque.amplitude_nm):
            raise ConfigError(f"{KEY}.kind", f"{params.kind}, but the simulated plant also has the other disturbance on")
        self.torque = dist.torque
        self.load = dist.load
        self._prompt = None
        self._t_load: float | None = None
        self._rows: list[tuple[float, np.ndarray]] = []

    def plan(self) -> Plan:
        """The hold's plan (keys under ``experiment.disturbance.hold``) and the disturbance's description."""
        p, hold = self.params, self.hold.plan()
        freqs = tuple(Frequency("plant.disturbances.torque.omega_rad_s", w / (2 * math.pi))
                      for w, a in zip(self.torque.omega_rad_s, self.torque.amplitude_nm) if a) if p.kind == "torque" else ()
        if p.kind == "load":
            excitation = {"type": "load", "injection": "operator (bench) / plant (simulation)", "mass_kg": p.load_mass_kg,
                          "position_m": list(self.load.position_m), "t_start_s": p.load_at_s}
        else:
            excitation = {"type": "torque", "injection": "plant (simulation)", **schema.dump(self.torque),
                          "t_start_s": p.load_at_s}
        return Plan(duration_s=hold.duration_s, duration_key=_rekey(hold.duration_key), frequencies=freqs,
                    commands=tuple(dataclasses.replace(s, key=_rekey(s.key)) for s in hold.commands),
                    references=tuple(dataclasses.replace(s, key=_rekey(s.key)) for s in hold.references),
                    excitation={**excitation, "t_stop_s": hold.duration_s, "reference_rad": list(p.hold.reference_rad)})

    def bind(self, control: RunControl) -> None:
        """The torque profile exists only in simulation: refused on the bench."""
        if control.backend == "bench" and self.params.kind == "torque":
            raise ConfigError(f"{KEY}.kind", "torque profiles are simulated only (no actuator applies them on the bench)")
        super().bind(control)
        self.hold.bind(control)

    def outputs(self) -> list[str]:
        """The hold's outputs."""
        return self.hold.outputs()

    def sensors(self) -> list[str]:
        """The hold's sensors."""
        return self.hold.sensors()

    def _disturbed(self, t_s: float) -> bool:
        """Whether the load is on (asked for at ``load_at_s``, on from its confirmation) or the torque runs."""
        p = self.params
        if self._t_load is None and t_s >= p.load_at_s - 1e-9:
            if p.kind == "torque":
                self._t_load = p.load_at_s
                self.control.event("info", "disturbance", f"torque profile from {p.load_at_s:g} s")
            elif self._prompt is None:
                self._prompt = self.control.prompt(f"attach the {p.load_mass_kg:g}-kg load at {list(self.load.position_m)} m now")
        if self._t_load is None and self._prompt is not None and self._prompt.confirmed:
            self._t_load = self._prompt.t_confirmed_s
        return self._t_load is not None and t_s >= self._t_load

    def step(self, t_s: float, sensors: SensorView) -> tuple[dict[str, float], dict[str, Any]]:
        """The hold's commands and record, plus whether the disturbance acts."""
        commands, record = self.hold.step(t_s, sensors)
        record["disturbed"] = self._disturbed(t_s)
        if record["engaged"]:
            self._rows.append((t_s, np.array([record[f"{a}_error_rad"] for a in AXES])))
        return commands, record

    def metrics(self) -> dict[str, Any]:
        """Per axis the figures of the module docstring, plus the load time and the band used."""
        if not self._rows:
            return {}
        t = np.array([r[0] for r in self._rows])
        err = np.array([r[1] for r in self._rows])
        out: dict[str, Any] = {"kind": self.params.kind, "load_time_s": self._t_load}
        if self._t_load is None:
            return out
        before, after = t < self._t_load, t >= self._t_load
        residual = t > t[-1] - self.params.residual_window_s + 1e-9  # (t − W, t]: the window's cycles, not one more
        for k, axis in enumerate(AXES):
            e = np.abs(err[:, k])
            rms_before = float(np.sqrt(np.mean(e[before] ** 2))) if before.any() else math.nan
            band = max(self.params.band_rms_factor * rms_before if math.isfinite(rms_before) else 0.0, self.params.band_floor_rad)
            outside = np.nonzero(after & (e > band))[0]
            if outside.size == 0:
                recovery = 0.0
            elif t[-1] - t[outside[-1]] < self.params.residual_window_s:
                recovery = None  # inside the band for less than the residual window at the end: not shown to stay
            else:
                recovery = float(t[outside[-1] + 1] - self._t_load)
            amplitude, frequency = sine_fit(t[residual], err[residual, k])
            out[axis] = {"rms_error_before_rad": rms_before, "peak_deviation_rad": float(e[after].max()),
                         "rms_error_after_rad": float(np.sqrt(np.mean(e[after] ** 2))), "band_rad": band,
                         "recovery_time_s": recovery, "residual_amplitude_rad": amplitude, "residual_frequency_hz": frequency}
        return out

    def describe(self) -> dict[str, Any]:
        """Parameters, the hold's plan, and the disturbance as the plant models it."""
        hold = self.hold.describe()
        return {"params": schema.dump(self.params),
                "plan": {**hold["plan"], "kind": self.params.kind, "load_at_s": self.params.load_at_s,
                         "load": schema.dump(self.load), "torque": schema.dump(self.torque),
                         "band": "max(band_rms_factor × pre-load RMS, band_floor_rad)",
                         "residual": f"sine fit over the last {self.params.residual_window_s:g} s"}}
