"""Full 3-DOF laboratory helicopter (Quanser-style): elevation, pitch and travel, nonlinear.

Seed 003 uses only the elevation axis and gives no masses, lengths or
inertias; the defaults (rigs/helicopter-3dof.toml says where each comes from)
describe a Quanser 3-DOF helicopter. Model, angles positive up / nose-front-up
/ counter-clockwise from above:

``J_e ε'' = l_a (F_f + F_b) cos p − g (m_h l_a − m_w l_w) cos ε − g M h sin ε − B_e ε'``
``J_p p'' = l_h (F_f − F_b) − B_p p'``
``J_t λ'' = l_a (F_f + F_b) sin p cos ε − B_t λ'``

with ``F = K_f V`` per motor, ``V`` a first-order lag of the amplifier output,
``h`` the drop of the arm's centre of mass below the elevation axis (it makes
the static map rise with elevation, as in Table 5.1) and stops at the
mechanical limits. Inertias are constant (the classic decoupled model). The
equations are lane equations (``plants.lanes``): floats in a single run,
arrays over the members in a batch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Literal

import numpy as np

from plants import lanes
from plants.actuators import AmplifierParams, amplifier_output
from plants.base import Signal, VectorPlant
from plants.mechanics import friction, limits_array, stop


@dataclass(frozen=True)
class Helicopter3DofParams:
    """Geometry [m], masses [kg], inertias [kg·m²], thrust constant [N/V]; see the rig file."""

    body_mass_kg: float = field(default=1.15, metadata={"gt": 0.0})
    counterweight_kg: float = field(default=1.552, metadata={"min": 0.0})
    arm_m: float = field(default=0.66, metadata={"gt": 0.0, "doc": "l_a: elevation axis → pitch axis"})
    counterweight_arm_m: float = field(default=0.47, metadata={"min": 0.0, "doc": "l_w"})
    motor_arm_m: float = field(default=0.178, metadata={"gt": 0.0, "doc": "l_h: pitch axis → each motor"})
    com_drop_m: float = field(default=0.0417, metadata={"doc": "h: arm CoM below the elevation axis"})
    thrust_constant_n_v: float = field(default=0.22, metadata={"gt": 0.0})
    inertia_elevation: float = field(default=0.0, metadata={"min": 0.0, "doc": "0 = point-mass estimate"})
    inertia_pitch: float = field(default=0.0, metadata={"min": 0.0, "doc": "0 = point-mass estimate"})
    inertia_travel: float = field(default=0.0, metadata={"min": 0.0, "doc": "0 = point-mass estimate"})
    viscous_nms: tuple[float, float, float] = field(default=(0.05, 0.005, 0.05), metadata={"each": True, "min": 0.0})
    coulomb_nm: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), metadata={"each": True, "min": 0.0})
    coulomb_smoothing_rad_s: float = field(default=0.01, metadata={"gt": 0.0})
    limits_rad: tuple[float, float, float] = (0.55, 0.56, 0.0)
    stop_stiffness_nm_rad: float = 200.0
    stop_damping_nms_rad: float = 5.0
    motor_time_constant_s: float = field(default=0.05, metadata={"gt": 0.0})
    input_mode: Literal["common", "separate"] = "separate"
    amplifier: AmplifierParams = field(default_factory=AmplifierParams)
    gravity_m_s2: float = field(default=9.81, metadata={"min": 0.0, "doc": "[m/s²], down"})
    max_step_s: float = field(default=2e-3, metadata={"min": 1e-6, "doc": "longest integration sub-step [s]"})

    def inertias(self) -> tuple[float, float, float]:
        """``(J_e, J_p, J_t)``: the given values, or point masses (body split between the two motors)."""
        je = self.body_mass_kg * self.arm_m**2 + self.counterweight_kg * self.counterweight_arm_m**2
        jp = self.body_mass_kg * self.motor_arm_m**2
        return (self.inertia_elevation or je, self.inertia_pitch or jp, self.inertia_travel or je)


class Helicopter3Dof(VectorPlant):
    """States ε, p, λ, their rates and the two motor voltages; outputs the three encoder angles."""

    model = "helicopter_3dof"
    states = (
        Signal("elevation", "rad"),
        Signal("pitch", "rad"),
        Signal("travel", "rad"),
        Signal("elevation_rate", "rad/s"),
        Signal("pitch_rate", "rad/s"),
        Signal("travel_rate", "rad/s"),
        Signal("voltage_front", "V", "front motor voltage after the lag"),
        Signal("voltage_back", "V"),
    )
    outputs = (Signal("elevation", "rad"), Signal("pitch", "rad"), Signal("travel", "rad"))

    def __init__(self, params: Helicopter3DofParams) -> None:
        self.max_step_s = params.max_step_s
        if params.input_mode == "common":
            self.inputs = (Signal("motor", "V", "one signal to both amplifiers (seed 003)"),)
        else:
            self.inputs = (Signal("motor_front", "V"), Signal("motor_back", "V"))
        super().__init__(params)

    def coefficients(self, p):
        """Lane-form numbers: inertias [kg·m²], arms [m], thrust [N/V], gravity torques [N·m], joint terms."""
        return SimpleNamespace(
            J=tuple(float(v) for v in p.inertias()),
            la=float(p.arm_m),
            lh=float(p.motor_arm_m),
            kf=float(p.thrust_constant_n_v),
            grav_cos=float(p.gravity_m_s2 * (p.body_mass_kg * p.arm_m - p.counterweight_kg * p.counterweight_arm_m)),
            grav_sin=float(p.gravity_m_s2 * (p.body_mass_kg + p.counterweight_kg) * p.com_drop_m),
            viscous=tuple(float(v) for v in p.viscous_nms),
            coulomb=tuple(float(v) for v in p.coulomb_nm),
            v_c=float(p.coulomb_smoothing_rad_s),
            limit=tuple(float(v) for v in limits_array(list(p.limits_rad))),
            k_stop=float(p.stop_stiffness_nm_rad),
            d_stop=float(p.stop_damping_nms_rad),
            tau_m=float(p.motor_time_constant_s),
            amplifier=lanes.params(p.amplifier),
        )

    def rhs(self, t, x, u, c):
        ops = lanes.ops_for(x, c.la)
        xs, us = lanes.split(x, ops), lanes.split(u, ops)
        ang, rate, volt = xs[0:3], xs[3:6], xs[6:8]
        cmd = (us[0], us[0]) if self.params.input_mode == "common" else us[0:2]
        d_volt = [(amplifier_output(v, c.amplifier, ops) - v_m) / c.tau_m for v, v_m in zip(cmd, volt)]
        front, back = c.kf * volt[0], c.kf * volt[1]
        total, diff = front + back, front - back
        cos_e, lift = ops.cos(ang[0]), c.la * total
        torque = (
            lift * ops.cos(ang[1]) - c.grav_cos * cos_e - c.grav_sin * ops.sin(ang[0]),
            c.lh * diff,
            lift * ops.sin(ang[1]) * cos_e,
        )
        acc = [
            (torque[k] + friction(rate[k], c.viscous[k], c.coulomb[k], c.v_c, ops) + stop(ang[k], rate[k], c.limit[k], c.k_stop, c.d_stop, ops)) / c.J[k]
            for k in range(3)
        ]
        return lanes.join([*rate, *acc, *d_volt], ops)

    def out(self, t, x, u, c):
        return x[..., 0:3].copy()

    def hover_voltage_v(self) -> float:
        """Per-motor voltage that holds the arm level at zero pitch."""
        c = self.c
        return float(c.grav_cos / (2 * c.la * c.kf))

    def operating_point(self):
        """Arm level, pitch zero, both motors at the hover voltage."""
        v = self.hover_voltage_v()
        x = np.zeros(8)
        x[6:8] = v
        return x, np.full(len(self.inputs), v)
