"""Where the sweep's excitation enters: open loop, a PID on the output, or the gimbal's attitude hold.

Injection points (``experiment.sweep.injection``), excitation ``e`` [unit of the point]:

* ``actuator`` — added to the command on ``input`` after the controller (open loop: the command is
  ``offset + e``);
* ``reference`` — added to the controller's reference (closed loop only; output unit);
* ``controller_output`` — added to the controller's output before its limits (PID: the command
  before the ``u_min``/``u_max`` clamp; hold: the torque demand [N·m] of the ``output`` axis
  before the mixer).

``PidLoop`` (``controller = "pid"``): ``controllers.pid.PID`` on ``output`` with the operating point
``offset`` as feedforward, ``u = offset + PID(reference − y)``; the reference is
``pid.reference`` or, if unset, the plant model's steady state at ``offset`` (planning only).
During the approach and return ramps the feedforward and the reference scale together.
``HoldLoop`` (``controller = "hold"``): the hold experiment itself (``experiments.hold``, gains
and throttle from ``experiment.sweep.hold``) steps every cycle; its throttle and reference are the
operating point, so a non-zero ``offset`` is refused, and the sweep's plan sets the run's length (the
table's ``duration_s`` is the hold experiment's own and is not used here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controllers.attitude_hold import AXES
from controllers.pid import PID
from experiments.base import RunControl, SensorView, Span
from experiments.hold import HoldExperiment, HoldParams
from plants.base import Plant
from rig import schema
from rig.errors import ConfigError


@dataclass(frozen=True)
class PidLoopParams:
    """``[experiment.sweep.pid]``: PID on the output, command bounds, reference."""

    kp: float = field(metadata={"min": 0.0, "doc": "proportional gain [input unit / output unit]"})
    u_min: float = field(metadata={"doc": "lowest command; the PID clamps there (anti-windup) [input unit]"})
    u_max: float = field(metadata={"doc": "highest command [input unit]"})
    ki: float = field(default=0.0, metadata={"min": 0.0, "doc": "integral gain [input unit / (output unit · s)]"})
    kd: float = field(default=0.0, metadata={"min": 0.0, "doc": "derivative gain on the measurement [input unit · s / output unit]"})
    t_filter_s: float = field(default=0.0, metadata={"min": 0.0, "doc": "first-order filter of the derivative [s]"})
    reference: float | None = field(default=None, metadata={"doc": "operating reference [output unit]; None = model steady state at offset"})


class _DrivesInput:
    """A loop that drives the one ``input`` channel and reads nothing beyond the sweep's output."""

    input: str

    def outputs(self) -> list[str]:
        """The input channel."""
        return [self.input]

    def sensors(self) -> list[str]:
        """None beyond the sweep's output."""
        return []

    def bind(self, control: RunControl) -> None:
        """Nothing to bind."""


class OpenLoop(_DrivesInput):
    """The command on ``input`` is ``offset · ramp + e``."""

    kind = "none"

    def __init__(self, input: str, offset: float) -> None:
        self.input, self.offset = input, offset

    def spans(self, key: str, amplitude: float) -> tuple[tuple[Span, ...], tuple[Span, ...]]:
        """Command range: the ramp from 0 to ``offset`` (first, so an offset out of range is named as such), then
        ``offset ± amplitude``; no reference."""
        return (Span(f"{key}.offset", self.input, min(0.0, self.offset), max(0.0, self.offset)),
                Span(f"{key}.amplitude", self.input, self.offset - amplitude, self.offset + amplitude)), ()

    def step(self, t_s: float, sensors: SensorView, ramp: float, e: float) -> tuple[dict[str, float], float]:
        """Commands and the reference (NaN: none)."""
        return {self.input: self.offset * ramp + e}, math.nan

    def describe(self) -> dict[str, Any]:
        """Plain data for the log."""
        return {"controller": self.kind, "operating_point": self.offset}


def steady_output(plant: Plant | None, input: str, output: str, offset: float) -> float:
    """The model's steady ``output`` [its unit] at ``input = offset`` (``(D − C A⁻¹ B) u``); ``ValueError`` without one."""
    if plant is None:
        raise ValueError("no plant model")
    names, outputs = [s.name for s in plant.inputs], [s.name for s in plant.outputs]
    if input not in names or output not in outputs:
        raise ValueError(f"the model has no input {input!r} or no output {output!r}")
    u = np.zeros(len(names))
    u[names.index(input)] = offset
    ss = plant.lti(u)
    if ss is None:
        raise ValueError(f"plant model {plant.model!r} has no linear model")
    return float(((ss.D - ss.C @ np.linalg.solve(ss.A, ss.B)) @ u)[outputs.index(output)])


class PidLoop(_DrivesInput):
    """``u = offset · ramp + PID(reference · ramp − y)`` on ``output`` (see module docstring)."""

    kind = "pid"

    def __init__(self, params: PidLoopParams, input: str, output: str, offset: float, injection: str, plant: Plant | None, key: str) -> None:
        if not params.u_min <= offset <= params.u_max:
            raise ConfigError(f"{key}.pid.u_min", f"command bounds [{params.u_min:g}, {params.u_max:g}] must contain the operating point offset {offset:g}")
        if params.u_min >= params.u_max:
            raise ConfigError(f"{key}.pid.u_max", f"must exceed u_min {params.u_min:g}")
        if params.reference is not None:
            self.reference, self.reference_source = params.reference, "set explicitly"
        else:
            try:
                self.reference, self.reference_source = steady_output(plant, input, output, offset), "model steady state at offset"
            except (ValueError, np.linalg.LinAlgError) as exc:
                raise ConfigError(f"{key}.pid.reference", f"cannot derive it from the plant model ({exc}); set it") from None
        self.params, self.input, self.output, self.offset, self.injection = params, input, output, offset, injection
        self.pid = PID(kp=params.kp, ki=params.ki, kd=params.kd, u_min=params.u_min - offset, u_max=params.u_max - offset,
                       t_filter=params.t_filter_s)
        self._t_prev: float | None = None

    def spans(self, key: str, amplitude: float) -> tuple[tuple[Span, ...], tuple[Span, ...]]:
        """Commands inside ``[u_min, u_max]`` (± amplitude for actuator injection); the reference (± amplitude when injected)."""
        p, extra = self.params, amplitude if self.injection == "actuator" else 0.0
        band = amplitude if self.injection == "reference" else 0.0
        return ((Span(f"{key}.pid.u_max", self.input, p.u_min - extra, p.u_max + extra),),
                (Span(f"{key}.amplitude" if band else f"{key}.pid.reference", self.output, self.reference - band, self.reference + band),))

    def step(self, t_s: float, sensors: SensorView, ramp: float, e: float) -> tuple[dict[str, float], float]:
        """Command for this cycle and the reference [output unit]; the PID starts on the second cycle (dt > 0)."""
        p = self.params
        reference = self.reference * ramp + (e if self.injection == "reference" else 0.0)
        dt = None if self._t_prev is None else t_s - self._t_prev
        self._t_prev = t_s
        correction = self.pid.step(sensors[self.output], dt, setpoint=reference) if dt else 0.0
        u = self.offset * ramp + correction + (e if self.injection == "controller_output" else 0.0)
        u = min(max(u, p.u_min), p.u_max) + (e if self.injection == "actuator" else 0.0)
        return {self.input: u}, reference

    def describe(self) -> dict[str, Any]:
        """Gains, bounds, reference and where it came from."""
        return {"controller": self.kind, "operating_point": self.offset, "pid": schema.dump(self.params),
                "reference": self.reference, "reference_source": self.reference_source}


class HoldLoop:
    """The gimbal attitude hold (``experiments.hold``) with the excitation injected (see module docstring)."""

    kind = "hold"

    def __init__(self, params: HoldParams, input: str, output: str, injection: str, plant: Plant | None, key: str) -> None:
        try:
            self.hold = HoldExperiment(params, plant)
        except ConfigError as exc:
            raise ConfigError(exc.key if exc.key.startswith("plant") else f"{key}.hold.{exc.key.rpartition('.')[2]}", exc.message) from None
        self.input, self.output, self.injection = input, output, injection
        if input not in self.hold.outputs():  # with every injection: each cycle records the command on the input
            raise ConfigError(f"{key}.input", f"{input!r} is not driven by the hold (drives {', '.join(self.hold.outputs())})")
        if injection != "actuator" and output not in AXES:
            raise ConfigError(f"{key}.output", f"{injection} injection needs an attitude axis as output ({', '.join(AXES)}), got {output!r}")
        controlled = self.hold.hold.mixer.axes
        if injection != "actuator" and output not in controlled:  # its PID is off: the excitation would move nothing
            raise ConfigError(f"{key}.output", f"{injection} injection on {output!r}, an axis this mixer cannot control "
                                               f"(it controls {', '.join(controlled) or 'none'})")
        self.axis = AXES.index(output) if output in AXES else None
        self.reference0 = self.hold.reference.copy()

    def _base(self) -> float:
        """The input's command at zero torque demand (the hold's base throttle or zero tilt)."""
        return self.hold.hold.mixer.mix(np.zeros(3))[self.input]

    def spans(self, key: str, amplitude: float) -> tuple[tuple[Span, ...], tuple[Span, ...]]:
        """The hold's spans, the excitation's range on the input (actuator) or on the reference (reference)."""
        plan = self.hold.plan()
        commands, references = plan.commands, plan.references
        if self.injection == "actuator":
            base = self._base()
            commands += (Span(f"{key}.amplitude", self.input, base - amplitude, base + amplitude),)
        if self.injection == "reference":
            r = float(self.reference0[self.axis])
            references += (Span(f"{key}.amplitude", self.output, r - amplitude, r + amplitude),)
        return commands, references

    def outputs(self) -> list[str]:
        """Every channel the hold drives."""
        return self.hold.outputs()

    def sensors(self) -> list[str]:
        """The hold's sensors."""
        return self.hold.sensors()

    def bind(self, control: RunControl) -> None:
        """The hold gets the run's control too."""
        self.hold.bind(control)

    def step(self, t_s: float, sensors: SensorView, ramp: float, e: float) -> tuple[dict[str, float], float]:
        """The hold's commands with ``e`` injected, and the output axis's reference [rad] (NaN for a non-axis output)."""
        if self.injection == "reference":
            self.hold.reference[self.axis] = self.reference0[self.axis] + e
        elif self.injection == "controller_output":
            self.hold.hold.torque_offset_nm[self.axis] = e
        commands, _ = self.hold.step(t_s, sensors)
        if self.injection == "actuator":
            commands[self.input] += e
        return commands, float(self.hold.reference[self.axis]) if self.axis is not None else math.nan

    def describe(self) -> dict[str, Any]:
        """The hold's description, and that the operating point is its own."""
        return {"controller": self.kind, "operating_point": "the hold's throttle and reference", "hold": self.hold.describe()}


Loop = OpenLoop | PidLoop | HoldLoop
