"""Right-inversion landing of the helicopter's elevation (``rig run landing``; seed 003 ch. 8).

From rest at the measured angle θ0 to ``target_rad`` at ``t_final_s``, re-planned
every ``t1_s`` by the right inverse (seed 003 ch. 3, Theorem 3.2;
``controllers.right_inverse``):

* Reference: the quintic from (θ0, 0, 0) at t = 0 to (target, v_f, a_f) at
  T = t_f − t1 (value, velocity, acceleration; ``controllers.hermite``), so that,
  one interval late, the output lands at t_f. ``case`` picks the seed's three
  reference cases: 1 — final reference velocity and acceleration zero; 2 — only
  the final acceleration zero (v_f = ``final_velocity_rad_s``); 3 — both
  non-zero (v_f and a_f = ``final_accel_rad_s2``). The seed passes a step through
  a low-pass filter; the quintic is as smooth (C², rest at the start) and hits
  the end values exactly.
* Knots t_k = k t1, k = 0 … t_f/t1 − 1: from the estimated state at t_k and the
  previous interval's final control (its planned end control, saturated; 0 V
  before the run), plan the interval's flat output to the reference state and
  control sampled at t_k; inside the interval apply the plan's control
  ``u = F_B x_plan + G_B f''`` (open loop within the interval). The control of
  interval k thus uses only what was measured at its start: no algebraic loop.
* Plant: the rig's range models, either of seed 003's two sets
  (``plants.helicopter``): the refined loop's (6.16)–(6.21), switched on the
  input (the rig's default), or the ch. 7 inner loop's (7.9)–(7.12), switched on
  θ — the plant seed 003 ch. 8 lands (``--set
  plant.model=helicopter_elevation_closed_loop``).
* Design model (``design``): ``ranges`` — per range, the plant's own models. At
  each knot the range is the one whose switching rule holds the model's own
  reference (its control for the refined models, its θ for the closed-loop
  ones), or the nearest. The refined ranges' equilibria b u / a2 do not join up
  (gaps at 0.112–0.144, 0.183–0.188, 0.228–0.247 and 0.325–0.388 rad; ranges 4
  and 5 overlap over 0.283–0.291 rad), so in a gap the plant runs another range
  than the design and the re-plans absorb the mismatch — the seed's "transients
  at the range switches". ``averaged`` — one model, the mean (ρ, ωn, k) of the
  ranges, as seed 003 (8.2) designs (8.3) on (7.9)–(7.12); every range differs
  from it a little, and every knot corrects that.
* State: θ from the elevation encoder; θ' from a Luenberger observer
  (``controllers.luenberger``) on the plant's range models, switched as the
  plant is, driven by the applied command, poles ``observer_omega_rad_s``,
  ``observer_zeta``. The seed's Gauss derivative filter lags ~1 s, ten
  intervals of t1 = 0.1 s.
* Saturation at ±``command_limit_v`` (declared to the plan check against
  ``[limits.motor]``), flagged per cycle (``saturated``).
* After t_f the final control is held for ``settle_s``; final value, velocity
  and acceleration come from a least-squares C² cubic spline with a knot at t_f
  through the encoder samples within ±``fit_half_window_s`` of t_f (``final_fit``).

On the bench the target must lie inside the identified range (the equilibrium
angles b u / a2 of the refined ranges' inputs u_min … u_max; the closed-loop
ranges' θ span) (``identified_range_rad`` in
the plan's excitation, and a bound of its ``bench_bounds``: checked with the plan,
before anything opens).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from controllers.hermite import HermiteSegment
from controllers.luenberger import SwitchedObserver
from controllers.right_inverse import RightInverseController, design
from experiments.base import BenchBound, ExperimentBase, Frequency, Plan, RunControl, SensorView, Span
from plants.base import Plant
from identification.model import SecondOrder
from plants.helicopter import SwitchedElevation
from rig import schema
from rig.errors import ConfigError

KEY = "experiment.landing"
KNOT_TOLERANCE_S = 1e-9
MAX_INTERVALS = 100_000  # re-plans of a landing: each solves the right inverse (seed 003's runs: 10)


@dataclass(frozen=True)
class LandingParams:
    """``[experiment.landing]``: target, timing, reference case, command limit, observer, settle window."""

    target_rad: float = field(metadata={"doc": "elevation to land at [rad]"})
    t_final_s: float = field(metadata={"max": 86400.0, "doc": "landing time t_f [s]"})
    t1_s: float = field(metadata={"doc": "re-planning interval t1 [s]; must divide t_f"})
    case: Literal[1, 2, 3] = 1
    design: Literal["ranges", "averaged"] = field(default="ranges", metadata={"doc": "design model: each range's own (switched per knot) | one model, the mean (ρ, ωn, k) of the ranges (seed 003 (8.2))"})
    final_velocity_rad_s: float = field(default=0.01, metadata={"min": -1000.0, "max": 1000.0, "doc": "reference velocity at the end (cases 2, 3) [rad/s]"})
    final_accel_rad_s2: float = field(default=0.001, metadata={"min": -1000.0, "max": 1000.0, "doc": "reference acceleration at the end (case 3) [rad/s²]"})
    command_limit_v: float = field(default=6.0, metadata={"gt": 0.0, "doc": "saturation of the motor command, ± [V]"})
    observer_omega_rad_s: float = field(default=2.0, metadata={"gt": 0.0, "max": 10000.0, "doc": "observer natural frequency [rad/s]"})
    observer_zeta: float = field(default=0.7071, metadata={"gt": 0.0, "max": 1000.0, "doc": "observer damping [1]"})
    settle_s: float = field(default=5.0, metadata={"min": 0.0, "doc": "final control held after t_f [s]"})
    fit_half_window_s: float = field(default=3.0, metadata={"gt": 0.0, "doc": "half width of the final fit around t_f [s]"})
    input: str = field(default="motor", metadata={"channel": "command", "doc": "the command channel driven"})
    output: str = field(default="elevation", metadata={"channel": "sensor", "doc": "the sensor channel measured"})


class LandingReference:
    """The quintic reference θ_r(t) on [0, T] (clamped outside) and its control per range model."""

    def __init__(self, theta0: float, end: tuple[float, float, float], t_end: float) -> None:
        self._seg = HermiteSegment(2)
        self._seg.plan(np.array([theta0, 0.0, 0.0]), np.array(end, dtype=float), t_end)
        self._t_end = t_end
        self._out = np.zeros(3)

    def derivatives(self, t: float) -> np.ndarray:
        """(θ_r, θ_r', θ_r'') at ``t`` [s], time clamped to [0, T]."""
        return self._seg.evaluate(min(max(t, 0.0), self._t_end), self._out).copy()

    def at(self, t: float, model: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
        """Reference state [θ, θ'] and the control (θ'' + a1 θ' + a2 θ)/b of ``model`` = (a1, a2, b)."""
        th, dth, ddth = self.derivatives(t)
        a1, a2, b = model
        return np.array([th, dth]), np.array([(ddth + a1 * dth + a2 * th) / b])


def averaged_model(models: list[tuple[float, float, float]]) -> tuple[float, float, float]:
    """``(a1, a2, b)`` of the mean ``(ρ, ωn, k)`` of ``models`` — how seed 003 (8.2) averages (7.9)–(7.12)."""
    forms = [SecondOrder.from_coefficients(*m) for m in models]
    return SecondOrder(k=float(np.mean([f.k for f in forms])), wn_rad_s=float(np.mean([f.wn_rad_s for f in forms])),
                       rho=float(np.mean([f.rho for f in forms]))).coefficients()


def final_fit(s: np.ndarray, theta: np.ndarray) -> tuple[float, float, float]:
    """(θ, θ', θ'') at s = 0 [rad, rad/s, rad/s²] from samples ``theta`` at times ``s`` [s] around it.

    Least squares of a C² cubic spline with one knot at s = 0 — basis 1, s, s²,
    s³, max(s, 0)³: value, velocity and acceleration continuous (the held
    control continues the last planned one), the jerk free to jump (after t_f
    the plant's own dynamics take over from the plan).
    """
    basis = np.column_stack([np.ones_like(s), s, s**2, s**3, np.maximum(s, 0.0) ** 3])
    c = np.linalg.lstsq(basis, theta, rcond=None)[0]
    return float(c[0]), float(c[1]), 2.0 * float(c[2])


class LandingExperiment(ExperimentBase):
    """Runs the landing on the elevation axis (see module docstring)."""

    name = "landing"
    closed_loop = True
    params_class = LandingParams
    record_title = "rig.Landing"
    record_fields = {
        "t_ns": ("integer", "scheduled cycle time [ns since run start]"),
        "phase": ("string", "landing (re-planned every t1) | settle (final control held)"),
        "range": ("integer", "design range of the current interval (1-based)"),
        "reference_rad": ("number", "reference θ_r(t) [rad]"),
        "planned_rad": ("number", "planned θ of the current interval at this time [rad]"),
        "theta_hat_rad": ("number", "observer estimate of θ [rad]"),
        "rate_hat_rad_s": ("number", "observer estimate of θ' [rad/s]"),
        "command_V": ("number", "command before saturation [V]"),
        "saturated": ("boolean", "command clamped at ±command_limit_v this cycle"),
        "knot": ("boolean", "a re-plan knot (or t_f)"),
        "knot_error_rad": ("number", "at a knot: θ − the state the previous interval planned for it [rad]; NaN elsewhere"),
    }

    def __init__(self, params: LandingParams, plant: Plant | None) -> None:
        if not isinstance(plant, SwitchedElevation):
            raise ConfigError("plant.model", "the landing runs on the helicopter's range models "
                                             "(model 'helicopter_elevation_refined' or 'helicopter_elevation_closed_loop')")
        if not params.t_final_s > 0:
            raise ConfigError(f"{KEY}.t_final_s", f"{params.t_final_s:g} s: must be > 0")
        if not params.t1_s > 0:
            raise ConfigError(f"{KEY}.t1_s", f"{params.t1_s:g} s: must be > 0")
        intervals = params.t_final_s / params.t1_s
        if not intervals <= MAX_INTERVALS:
            raise ConfigError(f"{KEY}.t1_s", f"{params.t1_s:g} s divides t_final_s {params.t_final_s:g} s into more than {MAX_INTERVALS} intervals")
        if abs(intervals - round(intervals)) > 1e-6 or round(intervals) < 2:
            raise ConfigError(f"{KEY}.t1_s", f"{params.t1_s:g} s must divide t_final_s {params.t_final_s:g} s into ≥ 2 intervals")
        if params.fit_half_window_s > min(params.settle_s, params.t_final_s):
            raise ConfigError(f"{KEY}.fit_half_window_s",
                              f"{params.fit_half_window_s:g} s exceeds settle_s {params.settle_s:g} s or t_final_s")
        self.params = params
        self.plant = plant
        self.models = [averaged_model(plant.models)] if params.design == "averaged" else plant.models
        self.range_rad = plant.identified_elevation_rad()
        self.intervals = round(intervals)
        p = params
        v_f = p.final_velocity_rad_s if p.case in (2, 3) else 0.0
        a_f = p.final_accel_rad_s2 if p.case == 3 else 0.0
        self.end = (p.target_rad, v_f, a_f)
        self.t_ref_end = p.t_final_s - p.t1_s
        self.reference: LandingReference | None = None
        self.controllers = [
            RightInverseController(design(np.array([[0.0, 1.0], [-m[1], -m[0]]]), np.array([[0.0], [m[2]]])), t1=p.t1_s,
                                   reference=lambda t, m=m: self.reference.at(t, m))
            for m in self.models
        ]
        self.observer = SwitchedObserver(plant.models, plant.range_index, omega=p.observer_omega_rad_s, zeta=p.observer_zeta)
        self._dt = 0.0
        self._u_end = 0.0
        self._knot = 0
        self._t_knot = 0.0
        self._active = 0
        self._knot_target = math.nan
        self._knot_errors: list[float] = []
        self._rows: list[tuple[float, float, float, bool]] = []  # (t, θ, requested command, saturated)

    def plan(self) -> Plan:
        """Duration t_f + settle, re-planning rate 1/t1, command ±limit, the reference up to the target."""
        p = self.params
        return Plan(
            duration_s=p.t_final_s + p.settle_s, duration_key=f"{KEY}.{'settle_s' if p.settle_s > p.t_final_s else 't_final_s'}",
            frequencies=(Frequency(f"{KEY}.t1_s", 1.0 / p.t1_s),),
            commands=(Span(f"{KEY}.command_limit_v", p.input, -p.command_limit_v, p.command_limit_v),),
            references=(Span(f"{KEY}.target_rad", p.output, min(0.0, p.target_rad), max(0.0, p.target_rad)),),
            excitation={"type": "right_inverse_landing", "injection": "actuator", "channel": p.input, "case": p.case,
                        "target_rad": p.target_rad, "final_velocity_rad_s": self.end[1], "final_accel_rad_s2": self.end[2],
                        "t_start_s": 0.0, "t_final_s": p.t_final_s, "t1_s": p.t1_s, "t_stop_s": p.t_final_s + p.settle_s,
                        "identified_range_rad": list(self.range_rad)},
            bench_bounds=(BenchBound(f"{KEY}.target_rad", p.target_rad, *self.range_rad, "rad", "the identified range",
                                     self.plant.identified_by),),
        )

    def bind(self, control: RunControl) -> None:
        """Keep the run's control and the loop period."""
        super().bind(control)
        self._dt = 1.0 / control.rate_hz

    def outputs(self) -> list[str]:
        """The motor command."""
        return [self.params.input]

    def sensors(self) -> list[str]:
        """The elevation encoder."""
        return [self.params.output]

    def _replan(self, t_s: float, theta: float) -> float:
        """Knot k: record its error, plan the next interval; returns the knot error [rad]."""
        error = theta - self._knot_target
        self._t_knot = self._knot * self.params.t1_s
        self._active, x_r, u_r = self._design_range(self._t_knot)
        self.controllers[self._active].plan_interval(self.observer.x, np.array([self._u_end]), x_r, u_r)
        self.control.replan({"t_s": t_s, "knot": self._knot, "range": self._active + 1, "state": self.observer.x.tolist(),
                             "u0": self._u_end, "x1": x_r.tolist(), "u1": float(u_r[0])})
        self._knot_target = float(x_r[0])
        self._u_end = self._clamp(float(u_r[0]))
        self._knot += 1
        return error

    def _design_range(self, t: float) -> tuple[int, np.ndarray, np.ndarray]:
        """The design range at knot ``t`` and its reference (x_r, u_r).

        The first range whose model's reference control the plant's own switching
        rule (``range_index``: nearest range outside the table) puts in that same
        range, at that model's reference state and control; if none, the range
        that lies nearest its own. Depends on the reference only: the range
        sequence is fixed by the plan. With the averaged design, its one model.
        """
        if self.params.design == "averaged":
            x_r, u_r = self.controllers[0].reference(t)
            return 0, x_r, u_r
        best = None
        for i, ctrl in enumerate(self.controllers):
            x_r, u_r = ctrl.reference(t)
            u, theta = float(u_r[0]), float(x_r[0])
            if self.plant.range_index(u, theta) == i:
                return i, x_r, u_r
            distance = self.plant.range_distance(i, u, theta)
            if best is None or distance < best[0]:
                best = (distance, i, x_r, u_r)
        return best[1], best[2], best[3]

    def _clamp(self, command: float) -> float:
        limit = self.params.command_limit_v
        return min(max(command, -limit), limit)

    def step(self, t_s: float, sensors: SensorView) -> tuple[dict[str, float], dict[str, Any]]:
        """Command for this cycle and its record."""
        p = self.params
        theta = sensors[p.output]
        if self.reference is None:
            self.reference = LandingReference(theta, self.end, self.t_ref_end)
            self.observer.reset([theta, 0.0])
        landing = t_s < p.t_final_s - KNOT_TOLERANCE_S
        knot_error = math.nan
        is_knot = False
        if self._knot < self.intervals and t_s >= self._knot * p.t1_s - KNOT_TOLERANCE_S:
            knot_error, is_knot = self._replan(t_s, theta), True
        elif not landing and self._knot == self.intervals:
            knot_error, is_knot = theta - self._knot_target, True
            self._knot += 1
        ctrl = self.controllers[self._active]
        tau = min(t_s - self._t_knot, p.t1_s)
        command = float(ctrl.planned_control(tau)[0]) if landing else self._u_end
        applied = self._clamp(command)
        saturated = applied != command
        if is_knot and self._knot > 1:
            self._knot_errors.append(knot_error)
        self._rows.append((t_s, theta, command, saturated))
        record = {"phase": "landing" if landing else "settle", "range": self._active + 1,
                  "reference_rad": float(self.reference.derivatives(t_s)[0]), "planned_rad": float(ctrl.planned_state(tau)[0]),
                  "theta_hat_rad": float(self.observer.x[0]), "rate_hat_rad_s": float(self.observer.x[1]),
                  "command_V": command, "saturated": saturated, "knot": is_knot, "knot_error_rad": knot_error}
        self.observer.update(applied, theta, self._dt)
        return {p.input: applied}, record

    def metrics(self) -> dict[str, Any]:
        """Landing figures (None before t_f + fit window was reached).

        ``final_error_rad`` (fitted θ(t_f) − target), ``final_velocity_rad_s``,
        ``final_accel_rad_s2`` (``final_fit`` of the encoder samples within
        ±fit_half_window_s of t_f), ``max_abs_command`` [V, before
        saturation], ``saturated_fraction`` (of all cycles), ``max_knot_error_rad``
        (max |θ(t_k) − planned θ(t_k)| over the knots after the first, t_f included).
        """
        p = self.params
        if not self._rows:
            return {}
        t, theta, command, saturated = (np.array(c) for c in zip(*self._rows))
        window = np.abs(t - p.t_final_s) <= p.fit_half_window_s + KNOT_TOLERANCE_S
        fit = None
        if t[-1] >= p.t_final_s + p.fit_half_window_s - 1e-6:
            fit = final_fit(t[window] - p.t_final_s, theta[window])
            fit = (fit[0] - p.target_rad, fit[1], fit[2])
        return {
            "case": p.case,
            "target_rad": p.target_rad,
            "planned_final_velocity_rad_s": self.end[1],
            "planned_final_accel_rad_s2": self.end[2],
            "final_error_rad": None if fit is None else float(fit[0]),
            "final_velocity_rad_s": None if fit is None else float(fit[1]),
            "final_accel_rad_s2": None if fit is None else float(fit[2]),
            "max_abs_command": float(np.max(np.abs(command))),
            "saturated_fraction": float(np.mean(saturated)),
            "max_knot_error_rad": float(np.max(np.abs(self._knot_errors))) if self._knot_errors else None,
            "knots": self._knot,
            "identified_range_rad": list(self.range_rad),
        }

    def describe(self) -> dict[str, Any]:
        """Parameters and plan: reference end values, design and state source, identified range."""
        p = self.params
        return {
            "params": schema.dump(p),
            "plan": {
                "duration_s": p.t_final_s + p.settle_s,
                "intervals": self.intervals,
                "reference": {"kind": "quintic", "start": "rest at the first measured θ", "end_at_s": self.t_ref_end,
                              "end": list(self.end)},
                "design_model": ("one model: the mean (ρ, ωn, k) of the plant's range models (seed 003 (8.2))"
                                 if p.design == "averaged" else
                                 f"per range: the plant's range models ({self.plant.model}), the one whose switching rule "
                                 "holds the reference at each knot"),
                "models": [list(m) for m in self.models],
                "state": "θ from the encoder, θ' from a Luenberger observer on the range models",
                "within_interval": "planned control (open loop), plan from the state at the knot",
                "final_fit": f"C² cubic spline, knot at t_f, least squares over t_f ± {p.fit_half_window_s:g} s of the encoder",
                "identified_range_rad": list(self.range_rad),
            },
        }
