"""Disturbances as pure functions of time: torque profiles, an attached load, gusts.

All three are deterministic functions of ``t`` (the gust is a sum of sinusoids
with seeded random phases), so a plant's ``f(t, x, u, params)`` stays pure and
lockstep runs stay bit-identical. Body-frame torques [N·m]. They are lane
equations (``plants.lanes``; a switch-on is ``ops.where`` on ``t``), so a
disturbed plant compiles into its kernel (``plants.kernels``) like an
undisturbed one; ``body_torque`` is their array form for NumPy-written plants.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from plants import lanes
from plants.lanes import Cols, Lane, Ops, Vec


@dataclass(frozen=True)
class TorqueProfile:
    """``τ_k(t) = amplitude_k sin(omega_k t + phase_k)`` about body x, y, z, from ``start_s`` on."""

    amplitude_nm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    omega_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    phase_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_s: float = 0.0


@dataclass(frozen=True)
class Load:
    """Point mass ``mass_kg`` rigidly attached at body position ``position_m`` from ``attach_s`` on."""

    mass_kg: float = field(default=0.0, metadata={"min": 0.0})
    position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attach_s: float = field(default=0.0, metadata={"min": 0.0})


@dataclass(frozen=True)
class Gust:
    """Band-limited random torque: ``components`` sinusoids per axis, log-spaced up to ``bandwidth_hz``.

    Amplitudes follow a first-order (Dryden-like) spectrum and are scaled so the
    standard deviation per axis is ``std_nm``; phases come from ``seed``.
    """

    std_nm: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), metadata={"each": True, "min": 0.0})
    bandwidth_hz: float = field(default=1.0, metadata={"gt": 0.0})
    components: int = field(default=16, metadata={"min": 1, "max": 64, "doc": "sinusoids summed; the kernel compile grows faster than their count (64: ~17 s, 200: ~7 min)"})
    seed: int = field(default=0, metadata={"min": 0, "doc": "seed of the gust generator"})


@dataclass(frozen=True)
class Disturbances:
    """Everything external acting on a vehicle's attitude."""

    torque: TorqueProfile = field(default_factory=TorqueProfile)
    load: Load = field(default_factory=Load)
    gust: Gust = field(default_factory=Gust)


def coefficients(d: Disturbances) -> SimpleNamespace:
    """Lane-form coefficients (``plants.lanes``: tuples of floats, stackable for batch runs) of ``torque`` and ``load``.

    ``profile``, ``gust`` and ``has_load`` are structure: a term that is off is
    not computed (nor compiled, ``plants.kernels``).
    """
    g = d.gust
    rng = np.random.default_rng(g.seed)
    f_hz = np.geomspace(g.bandwidth_hz / 20.0, 2.0 * g.bandwidth_hz, g.components)
    shape = 1.0 / np.sqrt(1.0 + (f_hz / g.bandwidth_hz) ** 2)  # first-order spectrum
    weight = shape / math.sqrt(0.5 * float(np.sum(shape**2)))  # sum of sines with unit std
    amp = weight[:, None] * np.asarray(g.std_nm)[None, :]  # (K, 3)
    omega = np.broadcast_to(2 * math.pi * f_hz[:, None], amp.shape)
    phase = rng.uniform(0.0, 2 * math.pi, amp.shape)
    profile, gust = any(d.torque.amplitude_nm), any(g.std_nm)
    return SimpleNamespace(
        tq_amp=_floats(d.torque.amplitude_nm),
        tq_omega=_floats(d.torque.omega_rad_s),
        tq_phase=_floats(d.torque.phase_rad),
        tq_start=float(d.torque.start_s),
        gust_amp=tuple(map(_floats, amp)),  # K rows of (x, y, z)
        gust_omega=tuple(map(_floats, omega)),
        gust_phase=tuple(map(_floats, phase)),
        load_mass=float(d.load.mass_kg),
        load_pos=_floats(d.load.position_m),
        load_attach=float(d.load.attach_s),
        profile=profile,
        gust=gust,
        has_load=d.load.mass_kg > 0,
        active=profile or gust,
    )


def _floats(values: Iterable[float]) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


def torque(t: Lane, c: SimpleNamespace, ops: Ops) -> Vec:
    """Profile + gust torque [N·m] about body x, y, z at time ``t`` [s], as lanes."""
    out: list[Lane] = [0.0, 0.0, 0.0]
    if c.profile:
        on = ops.where(t >= c.tq_start, 1.0, 0.0)
        out = [on * c.tq_amp[k] * ops.sin(c.tq_omega[k] * t + c.tq_phase[k]) for k in range(3)]
    if c.gust:
        for k in range(3):
            gust = c.gust_amp[0][k] * ops.sin(c.gust_omega[0][k] * t + c.gust_phase[0][k])
            for amp, omega, phase in zip(c.gust_amp[1:], c.gust_omega[1:], c.gust_phase[1:]):
                gust = gust + amp[k] * ops.sin(omega[k] * t + phase[k])
            out[k] = out[k] + gust if c.profile else gust
    return tuple(out)


def load(t: Lane, c: SimpleNamespace, ops: Ops) -> tuple[Vec, Cols]:
    """Attached load at ``t`` [s], as lanes: first moment ``m r`` [kg·m] and inertia about the origin [kg·m²] (columns)."""
    m = ops.where(t >= c.load_attach, c.load_mass, 0.0)
    r = c.load_pos
    rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    inertia = tuple(tuple(m * (rr - r[i] * r[j] if i == j else -(r[i] * r[j])) for i in range(3)) for j in range(3))
    return (m * r[0], m * r[1], m * r[2]), inertia


def body_torque(t: float, c: SimpleNamespace) -> np.ndarray:
    """``torque`` as an array [N·m], shape ``(3,)`` (or ``(N, 3)`` for stacked coefficients)."""
    ops = lanes.MATH if np.ndim(c.tq_start) == 0 else lanes.NUMPY
    return lanes.join(torque(t, c, ops), ops)
