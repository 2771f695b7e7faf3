"""Actuator models: ESC + motor, tilt servo M(s), helicopter motor amplifiers.

Each model is a pure map or a small linear ODE, written once as a lane
equation (``plants.lanes``: one actuator, floats or batch arrays, parameters in
``lanes.params`` form) and applied to ``(..., n_actuators)`` arrays by the
array-shaped helpers. Transport delays are not state: a plant declares them per
input (``Plant.input_delays_s``) and the simulator applies them exactly on its
step grid.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Literal

import numpy as np

from plants import lanes
from plants.lanes import NUMPY, Lane, Ops
from rig.errors import ConfigError


@dataclass(frozen=True)
class EscParams:
    """ESC + motor: command → first-order lag of rotor speed, with deadband and saturation.

    ``command`` is ``normalized`` (0..1) or ``us`` (PWM pulse width, ``us_min`` = stop,
    ``us_max`` = full). Commands below ``deadband`` (normalized) leave the motor
    stopped; above it the steady-state speed rises linearly to ``speed_max_rad_s``.
    """

    command: Literal["normalized", "us"] = "normalized"
    us_min: float = 1000.0
    us_max: float = 2000.0
    deadband: float = field(default=0.05, metadata={"min": 0.0, "max": 0.9})
    speed_max_rad_s: float = field(default=1000.0, metadata={"gt": 0.0, "max": 1e5, "doc": "rotor speed at full command [rad/s]"})
    time_constant_s: float = field(default=0.05, metadata={"gt": 0.0})
    delay_s: float = field(default=0.0, metadata={"min": 0.0, "doc": "ESC/PWM transport delay [s]"})

    def validate(self) -> None:
        """``us_max`` must exceed ``us_min``."""
        if not self.us_max > self.us_min:
            raise ConfigError("us_max", f"must exceed us_min ({self.us_min})")


def esc_throttle(command: Lane, p: SimpleNamespace, ops: Ops) -> Lane:
    """Throttle in [0, 1] of one raw command (µs or normalized), saturated; ``p`` in lane form."""
    if p.command == "us":
        command = (command - p.us_min) / (p.us_max - p.us_min)
    return ops.clip(command, 0.0, 1.0)


def esc_speed(command: Lane, p: SimpleNamespace, ops: Ops) -> Lane:
    """Steady-state rotor speed [rad/s] of one command (deadband, then linear, saturated); ``p`` in lane form."""
    db = p.deadband
    return p.speed_max_rad_s * ops.clip((esc_throttle(command, p, ops) - db) / (1.0 - db), 0.0, 1.0)


def esc_speed_target(command: np.ndarray, p: EscParams) -> np.ndarray:
    """Steady-state rotor speeds [rad/s] for commands ``(..., n)`` (deadband, then linear, saturated)."""
    return esc_speed(command, lanes.params(p, member_axis=True), NUMPY)


def esc_command_for_speed(speed_rad_s: np.ndarray, p: EscParams) -> np.ndarray:
    """Inverse of ``esc_speed_target`` above the deadband: the command giving ``speed_rad_s`` (a float gives a float)."""
    speed = speed_rad_s if isinstance(speed_rad_s, float) else np.asarray(speed_rad_s)
    n = p.deadband + (1.0 - p.deadband) * speed / p.speed_max_rad_s
    return n if p.command == "normalized" else p.us_min + n * (p.us_max - p.us_min)


@dataclass(frozen=True)
class ServoParams:
    """Tilt servo ``β(s) = M(s) e^{−τ s} β_r(s)`` with second-order ``M = num/den`` (seed 002 eq. 2.51–2.52).

    ``num`` has at most two coefficients and ``den`` exactly three (descending
    powers of s); ``limit_rad`` saturates the reference.
    """

    num: list[float] = field(default_factory=lambda: [0.4, 6.0])
    den: list[float] = field(default_factory=lambda: [0.06, 1.0, 6.0])
    delay_s: float = field(default=0.018, metadata={"min": 0.0})
    limit_rad: float = field(default=0.5, metadata={"gt": 0.0})

    def validate(self) -> None:
        """``M(s)`` must be strictly proper and second order."""
        if len(self.den) != 3 or self.den[0] == 0:
            raise ConfigError("den", "expected three coefficients with a non-zero leading one")
        if not 1 <= len(self.num) <= 2:
            raise ConfigError("num", "expected one or two coefficients (strictly proper M(s))")


def servo_accel(xi: Lane, xi_dot: Lane, reference: Lane, p: SimpleNamespace, ops: Ops) -> Lane:
    """``ξ''`` [rad/s] of one servo's controllable-canonical states: ``den(s) ξ = β_r``; ``p`` in lane form."""
    a2, a1, a0 = p.den
    r = ops.clip(reference, -p.limit_rad, p.limit_rad)
    return (r - a1 * xi_dot - a0 * xi) / a2


def servo_output(xi: Lane, xi_dot: Lane, p: SimpleNamespace) -> Lane:
    """One servo angle ``β = num(s) ξ`` [rad]; ``p`` in lane form."""
    if len(p.num) == 1:
        return p.num[0] * xi
    return p.num[0] * xi_dot + p.num[1] * xi


def servo_derivative(xi: np.ndarray, xi_dot: np.ndarray, reference: np.ndarray, p: ServoParams) -> np.ndarray:
    """``ξ''`` of the controllable-canonical servo states ``(..., n)``: ``den(s) ξ = β_r``."""
    return servo_accel(xi, xi_dot, reference, lanes.params(p, member_axis=True), NUMPY)


def servo_angle(xi: np.ndarray, xi_dot: np.ndarray, p: ServoParams) -> np.ndarray:
    """Servo angles ``β = num(s) ξ`` [rad]."""
    return servo_output(xi, xi_dot, lanes.params(p, member_axis=True))


def servo_dc_gain(p: ServoParams) -> float:
    """``M(0)``: 1 for the seed's servo."""
    return p.num[-1] / p.den[-1]


@dataclass(frozen=True)
class AmplifierParams:
    """Helicopter motor amplifiers: ``V_motor = clip(gain · v, ±limit_v)``; one signal may drive both."""

    gain: float = field(default=1.0, metadata={"gt": 0.0})
    limit_v: float = field(default=6.0, metadata={"gt": 0.0, "doc": "seed 003 ch. 4: [-6, +6] V"})


def amplifier_output(v: Lane, p: SimpleNamespace, ops: Ops) -> Lane:
    """One motor voltage [V] for command ``v`` [V]; ``p`` in lane form."""
    return ops.clip(p.gain * v, -p.limit_v, p.limit_v)


def amplify(v: np.ndarray, p: AmplifierParams) -> np.ndarray:
    """Motor voltages [V] for commands ``v`` ``(..., n)`` [V]."""
    return amplifier_output(v, lanes.params(p, member_axis=True), NUMPY)
