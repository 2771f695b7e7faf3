"""What the free-flight rigid-body models share: parameters, inputs, forces and Euler's equations.

Frames as seed 002 (NED, body z down). Position and velocity are inertial,
angular rates are body rates (seed 000's hybrid frame). Inputs are either the
body wrench ``thrust, tau_x, tau_y, tau_z`` [N, N·m] or rotor speeds
``motor1..`` [rad/s] mixed by ``plants.allocation`` (with seed 001's
gyroscopic rotor term). Seed 000 writes the roll and pitch inputs as force
differences (``p' = (d/Ix) u2``): its ``u2, u3`` are ``tau_x / d``, ``tau_y / d``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Literal

import numpy as np

from plants import allocation, disturbances
from plants.allocation import FrameParams
from plants.base import Signal
from plants.vec import cross, mv

E_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class FreeFlightParams:
    """A multirotor in free flight (seed 000 numbers by default; see rigs/quadrotor-sim.toml)."""

    mass_kg: float = field(default=0.7, metadata={"gt": 0.0})
    inertia_kgm2: tuple[float, float, float] = field(default=(1.2416, 1.2416, 1.2416), metadata={"each": True, "gt": 0.0})
    gravity_m_s2: float = field(default=9.81, metadata={"min": 0.0, "doc": "[m/s²], down"})
    input_mode: Literal["wrench", "rotors"] = "wrench"
    frame: FrameParams = field(default_factory=lambda: FrameParams(layout="quad_plus", arm_m=0.3))
    rotor_inertia_kgm2: float = field(default=0.0, metadata={"min": 0.0})
    disturbances: disturbances.Disturbances = field(default_factory=disturbances.Disturbances)
    initial_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_euler_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    max_step_s: float = field(default=5e-3, metadata={"min": 1e-6, "doc": "longest integration sub-step [s]"})


def input_signals(p: FreeFlightParams, n_rotors: int) -> tuple[Signal, ...]:
    """Wrench or rotor-speed inputs."""
    if p.input_mode == "rotors":
        return tuple(Signal(f"motor{i + 1}", "rad/s", "rotor speed") for i in range(n_rotors))
    return (
        Signal("thrust", "N", "collective thrust along −z_body"),
        Signal("tau_x", "N·m"),
        Signal("tau_y", "N·m"),
        Signal("tau_z", "N·m"),
    )


def coefficients(p: FreeFlightParams, geo: allocation.RotorGeometry) -> SimpleNamespace:
    """Numbers for ``wrench``/``accelerations``."""
    c_ratio = p.frame.k_m / p.frame.k_f
    return SimpleNamespace(
        mass=np.asarray(p.mass_kg),
        inertia=np.asarray(p.inertia_kgm2, float),
        g=np.asarray(p.gravity_m_s2),
        k_f=np.asarray(p.frame.k_f),
        mixer=allocation.reduced_matrix(geo, c_ratio),
        spins=geo.spins,
        directions=allocation.thrust_directions(geo.n),
        rotor_inertia=np.asarray(p.rotor_inertia_kgm2),
        dist=disturbances.coefficients(p.disturbances),
    )


def body_wrench(u: np.ndarray, omega: np.ndarray, c: SimpleNamespace, rotors: bool) -> tuple[np.ndarray, np.ndarray]:
    """Collective thrust [N] ``(...,)`` and body torque [N·m] ``(..., 3)`` from the inputs."""
    if rotors:
        w = mv(c.mixer, c.k_f[..., None] * u * u)
        torque = w[..., 1:4] + allocation.gyroscopic_torque(omega, u, c.spins, c.directions, c.rotor_inertia)
        return -w[..., 0], torque
    return u[..., 0], u[..., 1:4]


def accelerations(t: float, R: np.ndarray, omega: np.ndarray, thrust, torque, c: SimpleNamespace):
    """Inertial acceleration ``g e_z − R e_z T/m`` and body angular acceleration (Euler's equations)."""
    acc = c.g[..., None] * E_Z - R[..., :, 2] * (thrust / c.mass)[..., None]
    if c.dist.active:
        torque = torque + disturbances.body_torque(t, c.dist)
    d_omega = (torque - cross(omega, c.inertia * omega)) / c.inertia
    return acc, d_omega


def hover_input(p: FreeFlightParams, geo: allocation.RotorGeometry) -> np.ndarray:
    """Inputs that hold a level hover: ``thrust = m g`` or each ``Ω_i² = m g / (n k_f)``."""
    weight = p.mass_kg * p.gravity_m_s2
    if p.input_mode == "rotors":
        return np.full(geo.n, math.sqrt(weight / (geo.n * p.frame.k_f)))
    return np.array([weight, 0.0, 0.0, 0.0])


POSITION = (Signal("x", "m", "north"), Signal("y", "m", "east"), Signal("z", "m", "down"))
VELOCITY = (Signal("vx", "m/s"), Signal("vy", "m/s"), Signal("vz", "m/s"))
RATES = (Signal("p", "rad/s", "body roll rate"), Signal("q", "rad/s"), Signal("r", "rad/s"))
ATTITUDE = (Signal("roll", "rad", "ZYX Euler φ"), Signal("pitch", "rad", "ZYX Euler θ"), Signal("yaw", "rad", "ZYX Euler ψ"))
