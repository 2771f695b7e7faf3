"""Rotor geometry and control allocation (seed 002 ch. 2, eqs. 2.40–2.50), built from geometry.

Each rotor ``i`` sits at ``l_i`` (body frame, from the rotation centre), spins
counter-clockwise seen from above (``spin = +1``) or clockwise (``-1``) and
pushes along ``n_i = R_y(β_i) (−e_z)`` (``β_i = 0`` for fixed rotors). A thrust
``f_i = k_f Ω_i²`` gives the body wrench column ``[n_i ; l_i × n_i − spin_i c n_i]``:
the reaction of the drag torque ``k_m Ω_i²`` (``c = k_m / k_f``) acts along
``+z`` (NED yaw) for a CCW rotor. This reproduces the printed matrices M_X (2.41), M_+ (2.44) and M_H (2.46).
The printed tilt matrix (2.50) uses the opposite reaction sign for rotor 1
while its figure 2.20 says rotor 1 is CCW; we keep the geometric derivation.
The lateral tilt birotor (rotors at ``(0, ±d, −h)``, tilting about body y —
the usual "bicopter" on a 3-DOF bench) has, per unit thrust ``f`` and tilt ``β``,
``τ_φ = ∓d f cos β`` (differential thrust rolls), ``τ_θ = h f sin β`` (common
tilt pitches) and ``τ_ψ = ±d f sin β`` (differential tilt yaws), plus the drag
reactions; the seed's longitudinal ``tilt_birotor_y`` cannot yaw on its own
(its yaw torque is always ``c/d`` times its pitch torque).
Each equation is written once per rotor as a lane equation (``plants.lanes``)
and applied to ``(..., 3, n)`` arrays by the array-shaped functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from plants import lanes
from plants.lanes import NUMPY, Lane, Ops, Vec

Layout = Literal["quad_x", "quad_plus", "hexa", "tilt_birotor_y", "tilt_birotor_lateral", "tilt_quad_h"]


@dataclass(frozen=True)
class FrameParams:
    """Multirotor frame: layout, arm geometry [m] and rotor constants.

    ``k_f`` [N/(rad/s)²] and ``k_m`` [N·m/(rad/s)²]: ``f = k_f Ω²``, ``τ = k_m Ω²``.
    ``arm_angle_rad`` is ϕ of the X layout (2.40); ``arm_y_m`` is l_y of the H
    tilt layout (2.49), whose l_x is ``arm_m``. ``rotor_height_m`` puts every
    rotor that far above the rotation centre (body −z): zero in the seed's
    layouts; the lateral tilt birotor needs it for common tilt to pitch.
    """

    layout: Layout = "quad_x"
    arm_m: float = field(default=0.225, metadata={"gt": 0.0})
    arm_angle_rad: float = math.pi / 4
    arm_y_m: float = field(default=0.2, metadata={"min": 0.0})
    rotor_height_m: float = field(default=0.0, metadata={"doc": "rotor plane above the rotation centre [m]"})
    k_f: float = field(default=1.2e-5, metadata={"gt": 0.0})
    k_m: float = field(default=2.0e-7, metadata={"min": 0.0})


@dataclass(frozen=True)
class RotorGeometry:
    """Positions ``(n, 3)`` [m], spins ``(n,)`` (±1) and whether rotors tilt about body y."""

    positions: np.ndarray
    spins: np.ndarray
    tilting: bool

    @property
    def n(self) -> int:
        """Number of rotors."""
        return len(self.spins)


def geometry(frame: FrameParams) -> RotorGeometry:
    """Rotor positions and spins of ``frame.layout`` (rotor numbering as in seed 002)."""
    d = frame.arm_m
    alternating = np.array([1.0, -1.0, 1.0, -1.0])
    if frame.layout == "quad_x":  # (2.40)
        cx, sy = d * math.cos(frame.arm_angle_rad), d * math.sin(frame.arm_angle_rad)
        pos, spins, tilting = [(cx, sy), (cx, -sy), (-cx, -sy), (-cx, sy)], alternating, False
    elif frame.layout == "quad_plus":  # (2.43)
        pos, spins, tilting = [(d, 0.0), (0.0, d), (-d, 0.0), (0.0, -d)], alternating, False
    elif frame.layout == "hexa":  # (2.45), α_i = (i − 1) π / 3
        angles = [i * math.pi / 3 for i in range(6)]
        pos = [(d * math.cos(a), d * math.sin(a)) for a in angles]
        spins, tilting = np.array([1.0, -1.0] * 3), False
    elif frame.layout == "tilt_quad_h":  # (2.49)
        ly = frame.arm_y_m
        pos, spins, tilting = [(d, ly), (d, -ly), (-d, -ly), (-d, ly)], alternating, True
    elif frame.layout == "tilt_birotor_lateral":  # right and left rotor on the body y axis, tilting about y
        pos, spins, tilting = [(0.0, d), (0.0, -d)], np.array([1.0, -1.0]), True
    else:  # tilt_birotor_y: front and rear rotor on the body x axis (seed 002 ch. 5, rotors "1" and "4")
        pos, spins, tilting = [(d, 0.0), (-d, 0.0)], np.array([1.0, -1.0]), True
    positions = np.array([(x, y, -frame.rotor_height_m) for x, y in pos])
    return RotorGeometry(positions=positions, spins=np.asarray(spins, dtype=float), tilting=tilting)


def tilted_direction(beta: Lane, ops: Ops) -> Vec:
    """Unit thrust direction ``R_y(β) (−e_z)`` in the body frame of a rotor tilted by ``beta`` [rad]."""
    return (-ops.sin(beta), 0.0, -ops.cos(beta))


def rotor_torque(position: Vec, direction: Vec, spin: Lane, c: Lane) -> Vec:
    """Body torque [N·m] per unit thrust [N] of one rotor: lever ``l × n`` plus drag reaction ``−spin c n``."""
    return lanes.sub(lanes.cross(position, direction), lanes.scale(direction, spin * c))


def thrust_directions(n_rotors: int, beta: np.ndarray | None = None) -> np.ndarray:
    """Unit thrust directions ``(..., 3, n)`` in the body frame; ``beta`` ``(..., n)`` tilts about y [rad]."""
    if beta is None:
        out = np.zeros((3, n_rotors))
        out[2] = -1.0
        return out
    return lanes.join(tilted_direction(np.asarray(beta, dtype=float), NUMPY), NUMPY, axis=-2)


def wrench_from_directions(positions: np.ndarray, spins: np.ndarray, c, directions: np.ndarray) -> np.ndarray:
    """Allocation ``(..., 6, n)`` for rotor ``positions`` ``(..., n, 3)``, ``spins`` and thrust ``directions`` ``(..., 3, n)``."""
    position = tuple(np.asarray(positions)[..., k] for k in range(3))
    direction = tuple(directions[..., k, :] for k in range(3))
    torque = rotor_torque(position, direction, spins, np.asarray(c)[..., None])
    return np.concatenate([directions, lanes.join(torque, NUMPY, axis=-2)], axis=-2)


def wrench_matrix(geo: RotorGeometry, c: float, beta: np.ndarray | None = None) -> np.ndarray:
    """Full allocation ``(..., 6, n)``: body ``[F; τ] = M f`` per unit rotor thrust [N].

    ``c = k_m / k_f`` [m]; ``beta`` are the tilt angles [rad] of a tilting layout.
    """
    return wrench_from_directions(geo.positions, geo.spins, c, thrust_directions(geo.n, beta))


def reduced_matrix(geo: RotorGeometry, c: float) -> np.ndarray:
    """The printed 4 × n matrix ``[T_z; τ_φ; τ_θ; τ_ψ]`` of a fixed-rotor layout (2.41, 2.44, 2.46)."""
    return wrench_matrix(geo, c)[[2, 3, 4, 5]]


def hover_thrusts(geo: RotorGeometry, c: float, weight_n: float) -> np.ndarray:
    """Minimum-norm rotor thrusts [N] that give ``T_z = −weight`` and zero torque (fixed rotors)."""
    target = np.array([-weight_n, 0.0, 0.0, 0.0])
    return np.linalg.pinv(reduced_matrix(geo, c)) @ target


def rotor_momentum(speeds: list[Lane], spins: list[Lane], directions: list[Vec], rotor_inertia: Lane) -> Vec:
    """Angular momentum ``h = J_r Σ spin_i Ω_i n_i`` [N·m·s] of the rotors (body frame); one lane per rotor."""
    h = (0.0, 0.0, 0.0)
    for speed, spin, direction in zip(speeds, spins, directions):
        h = lanes.add(h, lanes.scale(direction, spin * speed))
    return lanes.scale(h, rotor_inertia)


def gyroscopic_torque(omega_body: np.ndarray, speeds: np.ndarray, spins: np.ndarray, directions: np.ndarray, rotor_inertia) -> np.ndarray:
    """Body torque ``−ω × h`` [N·m] of the rotors' angular momentum ``h = J_r Σ spin_i Ω_i n_i``.

    ``directions`` ``(..., 3, n)`` are the thrust directions (the spin axis of a CCW
    rotor). For fixed rotors this is seed 001's ``τx += J_r q Ω_r``, ``τy −= J_r p Ω_r``
    with ``Ω_r = Ω1 − Ω2 + Ω3 − Ω4``.
    """
    n = np.shape(speeds)[-1]
    h = rotor_momentum(
        [speeds[..., i] for i in range(n)],
        [spins[..., i] for i in range(n)],
        [tuple(directions[..., k, i] for k in range(3)) for i in range(n)],
        np.asarray(rotor_inertia),
    )
    omega = tuple(omega_body[..., k] for k in range(3))
    return lanes.join(lanes.scale(lanes.cross(omega, h), -1.0), NUMPY)
