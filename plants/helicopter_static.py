"""Helicopter elevation with the seed's nonlinear static map: model (5.26)–(5.27) of seed 003.

``I_m θ'' + B θ' + f(θ) = v`` normalized as ``θ'' = −a1 θ' + b (v − f(θ))``
(``a1 = B/I_m``, ``b = 1/I_m``) with ``f(θ) = A sin(k θ + φ)`` fitted to the
open-loop static map of Table 5.1. ``θ`` here is the *table's* angle
(negative when the arm lifts); the plant's output ``elevation`` is
``sign · θ`` so it matches the rig's encoder convention. The motor command
passes through the ±6 V amplifiers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq, least_squares

from plants.actuators import AmplifierParams, amplify
from plants.base import Signal, VectorPlant


@dataclass(frozen=True)
class StaticMapParams:
    """Model (5.27) coefficients, the static map ``v = A sin(k θ + φ)`` and the output sign."""

    a1: float = field(default=0.0603, metadata={"min": 0.0, "doc": "damping B/I_m [1/s]"})
    b: float = field(default=0.2983, metadata={"gt": 0.0, "doc": "input gain 1/I_m [rad/(V·s²)]"})
    map_amplitude_v: float = -3.4302
    map_gain: float = 1.5154
    map_phase_rad: float = -0.3137
    table_sign: int = field(default=-1, metadata={"choices": (-1, 1), "doc": "table θ = table_sign · ε"})
    trim_voltage_v: float = field(default=2.8, metadata={"doc": "operating point used by linearize [V]"})
    amplifier: AmplifierParams = field(default_factory=AmplifierParams)
    max_step_s: float = field(default=0.01, metadata={"min": 1e-6, "doc": "longest integration sub-step [s]"})


def static_map(theta, a: float, k: float, phi: float):
    """``v = a sin(k θ + φ)`` [V] for table angle ``θ`` [rad]."""
    return a * np.sin(k * np.asarray(theta) + phi)


def fit_static_map(v: np.ndarray, theta: np.ndarray, start: tuple[float, float, float]) -> tuple[np.ndarray, float]:
    """Least-squares ``(a, k, φ)`` of ``v ≈ a sin(k θ + φ)`` and the rms residual [V]."""
    fit = least_squares(lambda p: static_map(theta, *p) - v, np.asarray(start, float))
    return fit.x, float(np.sqrt(np.mean(fit.fun**2)))


class HelicopterStaticMap(VectorPlant):
    """States elevation ε (positive up) and its rate; input ``motor`` [V]; output ``elevation``."""

    model = "helicopter_static_map"
    states = (Signal("elevation", "rad", "positive up"), Signal("elevation_rate", "rad/s"))
    inputs = (Signal("motor", "V", "command of both motor amplifiers"),)
    outputs = (Signal("elevation", "rad"),)

    def __init__(self, params: StaticMapParams) -> None:
        self.max_step_s = params.max_step_s
        super().__init__(params)

    def coefficients(self, p):
        return p

    def rhs(self, t, x, u, c):
        elevation, rate = x[..., 0], x[..., 1]
        v = amplify(u[..., 0:1], c.amplifier)[..., 0]
        f = static_map(c.table_sign * elevation, c.map_amplitude_v, c.map_gain, c.map_phase_rad)
        return np.concatenate([rate[..., None], (-c.a1 * rate + c.b * (v - f))[..., None]], axis=-1)

    def out(self, t, x, u, c):
        return x[..., 0:1].copy()

    def operating_point(self):
        """Equilibrium ``f(θ̄) = v̄`` at ``trim_voltage_v`` on the rising branch of the map."""
        p = self.params
        v0 = p.trim_voltage_v
        peak = (-np.pi / 2 - p.map_phase_rad) / p.map_gain  # where |f| is largest (negative θ side)
        theta = brentq(lambda th: static_map(th, p.map_amplitude_v, p.map_gain, p.map_phase_rad) - v0, peak, 0.5)
        return np.array([p.table_sign * theta, 0.0]), np.array([v0])
