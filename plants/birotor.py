"""Longitudinal tilt-birotor (seed 002 ch. 5): x, z and pitch with a common tilt servo.

``x'' = −(U_T/m) sin(β + θ)``, ``z'' = g − (U_T/m) cos(β + θ)``,
``θ'' = l U_Δ cos β / I_y`` with ``U_T = f1 + f4``, ``U_Δ = f1 − f4`` (front
rotor "1" at +l, rear rotor "4" at −l on body x). Re-derived from the thrust
direction ``R_y(θ + β)(−e_z)`` in NED: these are the printed signs of the
model; the inconsistent signs of (5.8)–(5.13) are not used. The tilt angle
``β`` follows the servo ``M(s) e^{−τ s}`` of ``plants.actuators``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from plants.actuators import ServoParams, servo_angle, servo_derivative
from plants.base import Signal, VectorPlant


@dataclass(frozen=True)
class BirotorParams:
    """Seed 002 Table 5.4 values by default; the servo is seed 002 eq. (2.52)."""

    mass_kg: float = field(default=1.0, metadata={"gt": 0.0})
    inertia_y_kgm2: float = field(default=0.02, metadata={"gt": 0.0})
    arm_m: float = field(default=0.10, metadata={"gt": 0.0})
    gravity_m_s2: float = field(default=9.81, metadata={"min": 0.0, "doc": "[m/s²], down"})
    servo: ServoParams = field(default_factory=ServoParams)
    max_step_s: float = field(default=2e-3, metadata={"min": 1e-6, "doc": "longest integration sub-step [s]"})


class TiltBirotor(VectorPlant):
    """States x, z, pitch, rates and the servo's two states; inputs motor1, motor4 [N], tilt [rad]."""

    model = "birotor_longitudinal"
    states = (
        Signal("x", "m"),
        Signal("z", "m", "down"),
        Signal("pitch", "rad"),
        Signal("vx", "m/s"),
        Signal("vz", "m/s"),
        Signal("pitch_rate", "rad/s"),
        Signal("servo_xi", "rad·s", "servo canonical state"),
        Signal("servo_xi_rate", "rad", "servo canonical state rate"),
    )
    inputs = (Signal("motor1", "N", "front rotor thrust f1"), Signal("motor4", "N", "rear rotor thrust f4"), Signal("tilt", "rad", "servo reference β_r"))
    outputs = (Signal("x", "m"), Signal("z", "m"), Signal("pitch", "rad"), Signal("tilt", "rad", "servo angle β"))

    def __init__(self, params: BirotorParams) -> None:
        self.max_step_s = params.max_step_s
        super().__init__(params)

    def coefficients(self, p):
        return p

    def rhs(self, t, x, u, c):
        theta = x[..., 2]
        xi, xi_dot = x[..., 6:7], x[..., 7:8]
        beta = servo_angle(xi, xi_dot, c.servo)[..., 0]
        total, diff = u[..., 0] + u[..., 1], u[..., 0] - u[..., 1]
        acc_x = -(total / c.mass_kg) * np.sin(beta + theta)
        acc_z = c.gravity_m_s2 - (total / c.mass_kg) * np.cos(beta + theta)
        acc_t = c.arm_m * diff * np.cos(beta) / c.inertia_y_kgm2
        accel = np.concatenate([acc_x[..., None], acc_z[..., None], acc_t[..., None]], axis=-1)
        d_servo = servo_derivative(xi, xi_dot, u[..., 2:3], c.servo)
        return np.concatenate([x[..., 3:6], accel, xi_dot, d_servo], axis=-1)

    def out(self, t, x, u, c):
        beta = servo_angle(x[..., 6:7], x[..., 7:8], c.servo)
        return np.concatenate([x[..., 0:3], beta], axis=-1)

    def operating_point(self):
        """Hover: level, no tilt, ``f1 = f4 = m g / 2``."""
        half = self.params.mass_kg * self.params.gravity_m_s2 / 2
        return np.zeros(8), np.array([half, half, 0.0])

    def input_delays_s(self):
        return np.array([0.0, 0.0, self.params.servo.delay_s])
