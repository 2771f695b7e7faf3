"""3-DOF gimbal bench (seed 002): a multirotor in a cardan mount, ring inertias, friction, gravity.

Joints from the base inwards: outer ring about the vertical (yaw), inner ring,
then the bar through the vehicle (``joint_order`` ``"zxy"``: inner ring = roll,
bar = pitch, as the seed describes the bench; ``"zyx"`` makes the joint angles
exactly the ZYX Euler angles). The vehicle's attitude is
``R = R_a1(q1) R_a2(q2) R_a3(q3)`` (body → NED). All rotation axes meet at the
pivot, so the dynamics are those of three nested rigid bodies about one point:
``M(q) q'' = τ_joint − b(q, q')`` with ``M = Σ J_kᵀ I_k J_k`` (composite
inertias) and ``b`` the velocity-product and external terms (computed
Newton–Euler style in the inertial frame). Bearings: viscous + smoothed Coulomb
friction; stops: stiff spring-damper beyond ``|q| > limit``. Rotors: ESC lag
to Ω, thrust ``k_f Ω²``, drag ``k_m Ω²``, allocation from ``plants.allocation``;
tilt layouts add one servo ``M(s)`` per rotor. A run starts at rest with the
joints at ``initial_angles_rad`` (default level).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Literal

import numpy as np

from plants import allocation, disturbances, lanes
from plants.actuators import EscParams, ServoParams, esc_command_for_speed, esc_speed, servo_accel, servo_output
from plants.allocation import FrameParams
from plants.base import Signal, VectorPlant
from plants.lanes import Cols, Lane, Ops, Vec
from plants.mechanics import friction, limits_array, stop
from plants.rotations import AXES

AXIS_NAMES = {"z": "yaw", "x": "roll", "y": "pitch"}


@dataclass(frozen=True)
class JointParams:
    """One gimbal body and its bearing: inertia [kg·m²] about its own axes, friction, stop."""

    inertia_kgm2: tuple[float, float, float] = field(default=(0.01, 0.01, 0.01), metadata={"each": True, "min": 0.0,
                                                                                           "doc": "principal inertias [kg·m²]"})
    viscous_nms: float = field(default=0.0, metadata={"min": 0.0, "doc": "viscous friction [N·m·s/rad]"})
    coulomb_nm: float = field(default=0.0, metadata={"min": 0.0, "doc": "Coulomb friction [N·m]"})
    limit_rad: float = field(default=0.0, metadata={"min": 0.0, "finite": False, "doc": "|angle| stop [rad]; 0 or inf = none"})


@dataclass(frozen=True)
class GimbalParams:
    """Gimbal bench with a multirotor; see the module docstring and rigs/gimbal-quad.toml."""

    joint_order: Literal["zxy", "zyx"] = "zxy"
    initial_angles_rad: tuple[float, float, float] = field(
        default=(0.0, 0.0, 0.0), metadata={"each": True, "min": -1000.0, "max": 1000.0,
                                          "doc": "joint angles at t = 0 [rad], joint order (outer, inner, bar)"})
    outer: JointParams = field(default_factory=JointParams)
    inner: JointParams = field(default_factory=JointParams)
    bar: JointParams = field(default_factory=JointParams)
    vehicle_mass_kg: float = field(default=1.2, metadata={"gt": 0.0})
    vehicle_inertia_kgm2: tuple[float, float, float] = field(default=(0.0091, 0.0091, 0.0176), metadata={"each": True, "gt": 0.0})
    com_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.005)
    rotor_inertia_kgm2: float = field(default=0.0, metadata={"min": 0.0})
    gravity_m_s2: float = field(default=9.81, metadata={"min": 0.0, "doc": "[m/s²], down"})
    coulomb_smoothing_rad_s: float = field(default=0.01, metadata={"gt": 0.0})
    stop_stiffness_nm_rad: float = field(default=50.0, metadata={"gt": 0.0})
    stop_damping_nms_rad: float = field(default=2.0, metadata={"min": 0.0})
    frame: FrameParams = field(default_factory=FrameParams)
    esc: EscParams = field(default_factory=EscParams)
    servo: ServoParams = field(default_factory=ServoParams)
    disturbances: disturbances.Disturbances = field(default_factory=disturbances.Disturbances)
    max_step_s: float = field(default=1e-3, metadata={"min": 1e-6, "doc": "longest RK4 sub-step [s]"})


def _floats(a: np.ndarray) -> Lane:
    """Lane form of a constant array: nested tuples of floats (rows first)."""
    return tuple(_floats(r) for r in a) if np.ndim(a) else float(a)


def _madd(a: Cols, b: Cols) -> Cols:
    return (lanes.add(a[0], b[0]), lanes.add(a[1], b[1]), lanes.add(a[2], b[2]))


class GimbalBench(VectorPlant):
    """States: 3 joint angles, 3 joint rates, rotor speeds (and servo states); inputs motor1.. (, tilt1..)."""

    model = "gimbal"

    def __init__(self, params: GimbalParams) -> None:
        self.axes = [AXES[a] for a in params.joint_order]
        self.geo = allocation.geometry(params.frame)
        self.max_step_s = params.max_step_s
        super().__init__(params)
        names = [AXIS_NAMES[a] for a in params.joint_order]
        n = self.geo.n
        states = [Signal(nm, "rad", "gimbal joint angle") for nm in names]
        states += [Signal(f"{nm}_rate", "rad/s") for nm in names]
        states += [Signal(f"rotor{i + 1}_speed", "rad/s") for i in range(n)]
        inputs = [Signal(f"motor{i + 1}", "us" if params.esc.command == "us" else "1", "ESC command") for i in range(n)]
        if self.geo.tilting:
            states += [Signal(f"servo{i + 1}_xi", "rad·s", "servo canonical state") for i in range(n)]
            states += [Signal(f"servo{i + 1}_xi_rate", "rad", "servo canonical state rate") for i in range(n)]
            inputs += [Signal(f"tilt{i + 1}", "rad", "tilt servo reference") for i in range(n)]
        self.states = tuple(states)
        self.inputs = tuple(inputs)
        self.outputs = tuple(Signal(nm, "rad", "encoder angle") for nm in names)

    def coefficients(self, p: GimbalParams) -> SimpleNamespace:
        """Lane-form numbers (``plants.lanes``): floats and tuples; inertias [kg·m²] as symmetric 3 × 3."""
        r = np.asarray(p.com_offset_m, float)
        m = p.vehicle_mass_kg
        parallel = m * (float(r @ r) * np.eye(3) - np.outer(r, r))
        c_ratio = p.frame.k_m / p.frame.k_f
        geo = self.geo
        positions = _floats(geo.positions)
        directions = _floats(allocation.thrust_directions(geo.n).T)  # per rotor
        spins = _floats(geo.spins)
        joints = (p.outer, p.inner, p.bar)
        return SimpleNamespace(
            I_outer=_floats(np.diag(p.outer.inertia_kgm2)),
            I_inner=_floats(np.diag(p.inner.inertia_kgm2)),
            I_body=_floats(np.diag(p.bar.inertia_kgm2) + np.diag(p.vehicle_inertia_kgm2) + parallel),
            first_moment=_floats(m * r),
            viscous=tuple(float(j.viscous_nms) for j in joints),
            coulomb=tuple(float(j.coulomb_nm) for j in joints),
            limit=_floats(limits_array([j.limit_rad for j in joints])),
            v_c=float(p.coulomb_smoothing_rad_s),
            k_stop=float(p.stop_stiffness_nm_rad),
            d_stop=float(p.stop_damping_nms_rad),
            g=float(p.gravity_m_s2),
            k_f=float(p.frame.k_f),
            c_ratio=float(c_ratio),
            rotor_inertia=float(p.rotor_inertia_kgm2),
            positions=positions,
            spins=spins,
            directions=directions,
            torques=tuple(allocation.rotor_torque(l, d, s, c_ratio) for l, d, s in zip(positions, directions, spins)),
            gyroscopic=p.rotor_inertia_kgm2 > 0,
            esc=lanes.params(p.esc),
            servo=lanes.params(p.servo),
            dist=disturbances.coefficients(p.disturbances),
        )

    # -- kinematics shared by the dynamics, the energy and the IMU -----------------------
    # Vectors of body k are in body k's own axes; R_k = R_ak(q_k) takes them to body k − 1.
    def _chain(self, q: list[Lane], dq: list[Lane], ops: Ops):
        """Joint rotations ``(a_k, cos, sin)``, body rates ω_k [rad/s] and the NED ``e_z`` in each body's axes."""
        joints = self._joints(q, ops)
        w, down, prev_w, prev_down = [], [], (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)
        for (a, cq, sq), rate in zip(joints, dq):
            prev_w = lanes.add(lanes.unrotate(a, cq, sq, prev_w), lanes.unit(a, rate))
            prev_down = lanes.unrotate(a, cq, sq, prev_down)
            w.append(prev_w)
            down.append(prev_down)
        return joints, w, down

    def _joints(self, q: list[Lane], ops: Ops) -> list[tuple[int, Lane, Lane]]:
        """Joint rotations ``(a_k, cos q_k, sin q_k)``, outer ring first."""
        return [(a, ops.cos(angle), ops.sin(angle)) for a, angle in zip(self.axes, q)]

    def _vehicle(self, t: float, c: SimpleNamespace, ops: Ops) -> tuple[Cols, Vec]:
        """Inertia [kg·m²] about the pivot and first moment Σ m r [kg·m] of bar + vehicle (+ load), body axes."""
        I3, moment = c.I_body, c.first_moment
        if c.dist.has_load:
            load_moment, load_inertia = disturbances.load(t, c.dist, ops)
            I3 = _madd(I3, load_inertia)
            moment = lanes.add(moment, load_moment)
        return I3, moment

    def _lanes(self, x: np.ndarray, c: SimpleNamespace | None) -> tuple[list[Lane], SimpleNamespace, Ops]:
        c = self.c if c is None else c
        ops = lanes.ops_for(x, c.g)
        return lanes.split(x, ops), c, ops

    def energy(self, t: float, x: np.ndarray, c: SimpleNamespace | None = None) -> np.ndarray:
        """Kinetic + gravitational energy [J] of the gimbal and vehicle (rotors excluded)."""
        xs, c, ops = self._lanes(x, c)
        _, w, down = self._chain(xs[0:3], xs[3:6], ops)
        I3, moment = self._vehicle(t, c, ops)
        kinetic = sum(0.5 * lanes.dot(wk, lanes.combine(I, wk)) for I, wk in zip((c.I_outer, c.I_inner, I3), w))
        return np.asarray(kinetic - c.g * lanes.dot(down[2], moment))[()]

    def attitude(self, x: np.ndarray) -> np.ndarray:
        """Vehicle rotation matrix (body → NED) for states ``x``."""
        ops = lanes.ops_for(x, self.c.g)
        return lanes.matrix(self._attitude_columns(lanes.split(x[..., 0:3], ops), ops), ops)

    def attitude_columns(self, joints: Sequence[float]) -> Cols:
        """``attitude``'s matrix by columns, as floats, for joint angles ``joints`` [rad] (the states' first three,
        outer ring first): the form a control cycle reads without building arrays."""
        return self._attitude_columns(list(joints), lanes.MATH)

    def _attitude_columns(self, q: list[Lane], ops: Ops) -> Cols:
        inward = self._joints(q, ops)[::-1]  # the bar's rotation first
        columns = []
        for k in range(3):
            col = lanes.unit(k)
            for a, cq, sq in inward:
                col = lanes.rotate(a, cq, sq, col)
            columns.append(col)
        return tuple(columns)

    def body_rates(self, x: np.ndarray) -> np.ndarray:
        """Vehicle angular velocity in body axes [rad/s] (what a gyro measures)."""
        xs, _, ops = self._lanes(x, None)
        return lanes.join(self._chain(xs[0:3], xs[3:6], ops)[1][2], ops)

    def rotor_speeds(self, x: np.ndarray) -> np.ndarray:
        """Rotor speeds Ω_i [rad/s]."""
        return x[..., 6 : 6 + self.geo.n]

    # -- dynamics --------------------------------------------------------------------------
    def rhs(self, t, x, u, c):
        n = self.geo.n
        xs, c, ops = self._lanes(x, c)
        us = lanes.split(u, ops)
        q, dq, speed = xs[0:3], xs[3:6], xs[6 : 6 + n]
        joints, (w1, w2, w3), down = self._chain(q, dq, ops)
        I1, I2 = c.I_outer, c.I_inner
        I3, moment = self._vehicle(t, c, ops)
        (a1, _, _), (a2, c2, s2), (a3, c3, s3) = joints
        d_speed = [(esc_speed(cmd, c.esc, ops) - s) / c.esc.time_constant_s for cmd, s in zip(us[:n], speed)]
        servo = []
        if self.geo.tilting:
            xi, xi_dot = xs[6 + n : 6 + 2 * n], xs[6 + 2 * n : 6 + 3 * n]
            directions = [allocation.tilted_direction(servo_output(a, b, c.servo), ops) for a, b in zip(xi, xi_dot)]
            torques = [allocation.rotor_torque(*rotor, c.c_ratio) for rotor in zip(c.positions, directions, c.spins)]
            servo = xi_dot + [servo_accel(a, b, ref, c.servo, ops) for a, b, ref in zip(xi, xi_dot, us[n:])]
        else:
            directions, torques = c.directions, c.torques
        tau = lanes.cross(moment, lanes.scale(down[2], c.g))  # gravity on Σ m r
        for torque, s in zip(torques, speed):
            tau = lanes.add(tau, lanes.scale(torque, c.k_f * s * s))  # thrust k_f Ω²
        if c.dist.active:
            tau = lanes.add(tau, disturbances.torque(t, c.dist, ops))
        if c.gyroscopic:
            tau = lanes.sub(tau, lanes.cross(w3, allocation.rotor_momentum(speed, c.spins, directions, c.rotor_inertia)))
        # Newton–Euler with q'' = 0 (body axes) gives the bias b_k = e_ak · H_k, with
        # α_k = R_kᵀ α_k−1 + (ω_k × e_ak) q'_k and H_k = I_k α_k + ω_k × I_k ω_k + R_k+1 H_k+1.
        e1, e2, e3 = lanes.unit(a1), lanes.unit(a2), lanes.unit(a3)
        acc2 = lanes.scale(lanes.cross(w2, e2), dq[1])
        acc3 = lanes.add(lanes.unrotate(a3, c3, s3, acc2), lanes.scale(lanes.cross(w3, e3), dq[2]))
        H3 = lanes.sub(lanes.add(lanes.combine(I3, acc3), lanes.cross(w3, lanes.combine(I3, w3))), tau)
        H2 = lanes.add(lanes.add(lanes.combine(I2, acc2), lanes.cross(w2, lanes.combine(I2, w2))), lanes.rotate(a3, c3, s3, H3))
        H1 = lanes.add(lanes.cross(w1, lanes.combine(I1, w1)), lanes.rotate(a2, c2, s2, H2))
        # M_ij = Σ_k≥max(i,j) z_iᵀ I_k z_j with joint axis z_i in body k's axes (z_k = e_ak).
        z1_2 = lanes.unrotate(a2, c2, s2, e1)
        z1_3, z2_3 = lanes.unrotate(a3, c3, s3, z1_2), lanes.unrotate(a3, c3, s3, e2)
        I2z1, I3z1, I3z2 = lanes.combine(I2, z1_2), lanes.combine(I3, z1_3), lanes.combine(I3, z2_3)
        m11 = I1[a1][a1] + lanes.dot(z1_2, I2z1) + lanes.dot(z1_3, I3z1)
        m12 = I2z1[a2] + lanes.dot(z1_3, I3z2)
        m13, m22, m23, m33 = I3z1[a3], I2[a2][a2] + lanes.dot(z2_3, I3z2), I3z2[a3], I3[a3][a3]
        M = ((m11, m12, m13), (m12, m22, m23), (m13, m23, m33))
        rhs = tuple(
            friction(dq[k], c.viscous[k], c.coulomb[k], c.v_c, ops)
            + stop(q[k], dq[k], c.limit[k], c.k_stop, c.d_stop, ops)
            - H[a]
            for k, (H, a) in enumerate(((H1, a1), (H2, a2), (H3, a3)))
        )
        return lanes.join([*dq, *lanes.solve3(M, rhs), *d_speed, *servo], ops)

    def out(self, t, x, u, c):
        return x[..., 0:3].copy(order="F")  # a batch's (N, 3): column by column, 2.4× faster than 256 rows of 3

    def initial_state(self) -> np.ndarray:
        """At rest with the joints at ``initial_angles_rad``, rotors stopped, servos at zero."""
        x = np.zeros(len(self.states))
        x[0:3] = self.params.initial_angles_rad
        return x

    def hover_speed_rad_s(self) -> float:
        """Ω with ``n k_f Ω² = m g``: the speed at which the vehicle would hover off the bench."""
        p = self.params
        return math.sqrt(p.vehicle_mass_kg * p.gravity_m_s2 / (self.geo.n * p.frame.k_f))

    def operating_point(self) -> tuple[np.ndarray, np.ndarray]:
        """Level, at rest, every rotor at the hover speed (zero net torque for symmetric layouts)."""
        n = self.geo.n
        x = np.zeros(len(self.states))
        speed = self.hover_speed_rad_s()
        x[6 : 6 + n] = speed
        u = np.zeros(len(self.inputs))
        u[:n] = esc_command_for_speed(np.full(n, speed), self.params.esc)
        return x, u

    def input_delays_s(self) -> np.ndarray:
        n = self.geo.n
        delays = [self.params.esc.delay_s] * n
        if self.geo.tilting:
            delays += [self.params.servo.delay_s] * n
        return np.array(delays)

