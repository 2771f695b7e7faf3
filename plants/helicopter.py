"""Helicopter elevation axis: the seed's range models, switched by operating range.

Seed 003 identifies ``θ'' = b_i u − a1_i θ' − a2_i θ`` [rad] per operating range
twice: (6.16)–(6.21), six ranges of the refined linearizing loop's input u_r [V]
(``helicopter_elevation_refined``, switched on the instantaneous input); and
(7.9)–(7.12), four ranges of θ under the singularly perturbed inner loop of
ch. 7, driven by its reference r [V] (``helicopter_elevation_closed_loop``,
switched on θ, as seed 003 ch. 8 simulates it). Outside the table the nearest
range applies, and the state stays continuous across switches. The inner loop
is part of the simulated plant either way: its input is the bench's command
channel. The numbers live in the rig file, each with its equation in a comment.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from plants.base import Plant, Signal, StateSpace
from rig.errors import ConfigError


@dataclass(frozen=True)
class ElevationRange:
    """One operating range: ``u_min <= u < u_max`` [V] and its model coefficients."""

    u_min: float
    u_max: float
    a1: float = field(metadata={"min": 0.0})
    a2: float = field(metadata={"gt": 0.0})
    b: float = 0.0


@dataclass(frozen=True)
class ElevationAngleRange:
    """One operating range: ``theta_min <= θ < theta_max`` [rad] and its model coefficients."""

    theta_min: float
    theta_max: float
    a1: float = field(metadata={"min": 0.0})
    a2: float = field(metadata={"gt": 0.0})
    b: float = 0.0


def _check_ranges(ranges: list[Any], key: str, low: str, high: str, fixed_range: int) -> None:
    """Ranges ordered and contiguous in ``low``/``high``; ``fixed_range`` among them (errors name ``key[i].…``)."""
    for i, (lo, hi) in enumerate(zip(ranges, ranges[1:])):
        if abs(getattr(lo, high) - getattr(hi, low)) > 1e-9:
            raise ConfigError(f"{key}[{i + 1}].{low}", f"ranges must be contiguous: {getattr(hi, low)} != previous {high} {getattr(lo, high)}")
    for i, r in enumerate(ranges):
        if not getattr(r, high) > getattr(r, low):
            raise ConfigError(f"{key}[{i}].{high}", f"must exceed {low} ({getattr(r, low)})")
    if fixed_range > len(ranges):
        raise ConfigError("fixed_range", f"only {len(ranges)} ranges defined")


@dataclass(frozen=True)
class ElevationRefinedParams:
    """Switched second-order models; ``fixed_range`` 1..N pins one range (0 = switch on u)."""

    ranges: list[ElevationRange] = field(metadata={"nonempty": True})
    fixed_range: int = field(default=0, metadata={"min": 0})

    def validate(self) -> None:
        """Ranges must be ordered and contiguous; ``fixed_range`` must exist."""
        _check_ranges(self.ranges, "ranges", "u_min", "u_max", self.fixed_range)


@dataclass(frozen=True)
class ElevationClosedLoopParams:
    """Switched second-order models of θ; ``fixed_range`` 1..N pins one range (0 = switch on θ)."""

    closed_loop_ranges: list[ElevationAngleRange] = field(metadata={"nonempty": True})
    fixed_range: int = field(default=0, metadata={"min": 0})

    def validate(self) -> None:
        """Ranges must be ordered and contiguous; ``fixed_range`` must exist."""
        _check_ranges(self.closed_loop_ranges, "closed_loop_ranges", "theta_min", "theta_max", self.fixed_range)


class SwitchedElevation(Plant):
    """Elevation θ [rad] of the range models ``(a1, a2, b)``; subclasses say which range applies when."""

    states = (Signal("elevation", "rad"), Signal("elevation_rate", "rad/s"))
    outputs = (Signal("elevation", "rad"),)
    #: what ``identified_elevation_rad`` spans, for the messages that quote it
    identified_by = ""
    #: the names of a range's lower and upper bound, in the unit of what the ranges switch on
    bounds = ("", "")

    def __init__(self, params: Any, ranges: list[Any]) -> None:
        super().__init__(params)
        self.ranges = ranges
        self.models = [(r.a1, r.a2, r.b) for r in ranges]
        self._lower = [getattr(r, self.bounds[0]) for r in ranges[1:]]
        self._ss = [
            StateSpace(
                A=np.array([[0.0, 1.0], [-a2, -a1]]),
                B=np.array([[0.0], [b]]),
                C=np.array([[1.0, 0.0]]),
                D=np.zeros((1, 1)),
            )
            for a1, a2, b in self.models
        ]

    @staticmethod
    def switched_on(u: float, theta: float) -> float:
        """What the ranges bound, of input ``u`` [V] and elevation ``theta`` [rad]."""
        raise NotImplementedError

    def range_index(self, u: float, theta: float) -> int:
        """0-based range that applies at input ``u`` [V] and elevation ``theta`` [rad] (nearest range outside the table)."""
        if self.params.fixed_range:
            return self.params.fixed_range - 1
        return bisect_right(self._lower, self.switched_on(u, theta))

    def range_distance(self, i: int, u: float, theta: float) -> float:
        """How far (u, θ) lies outside range ``i`` (0 inside it), in the unit of what the ranges switch on."""
        value = self.switched_on(u, theta)
        low, high = (getattr(self.ranges[i], name) for name in self.bounds)
        return max(low - value, 0.0, value - high)

    def identified_elevation_rad(self) -> tuple[float, float]:
        """Lowest and highest elevation [rad] the range models were identified over."""
        raise NotImplementedError

    def f(self, t, x, u, params):
        a1, a2, b = self.models[self.range_index(float(u[0]), float(x[0]))]
        return np.array([x[1], b * u[0] - a1 * x[1] - a2 * x[0]])

    def h(self, t, x, u, params):
        return x[:1].copy()


class HelicopterElevationRefined(SwitchedElevation):
    """Elevation θ [rad] driven by the (linearized) motor command [V], switched on the command."""

    model = "helicopter_elevation_refined"
    inputs = (Signal("motor", "V", "command of both motor amplifiers (refined-loop input u_r)"),)
    identified_by = "equilibria of the rig's range models"
    bounds = ("u_min", "u_max")

    def __init__(self, params: ElevationRefinedParams) -> None:
        super().__init__(params, params.ranges)

    @staticmethod
    def switched_on(u: float, theta: float) -> float:
        """The input ``u`` [V]."""
        return u

    def identified_elevation_rad(self) -> tuple[float, float]:
        """The equilibrium angles b u / a2 over the ranges' inputs u_min … u_max."""
        ends = [r.b * u / r.a2 for r in self.ranges for u in (r.u_min, r.u_max)]
        return min(ends), max(ends)

    def lti(self, u=None):
        """The model of the range that ``u`` falls in (range 1 when ``u`` is None)."""
        return self._ss[self.range_index(float(u[0]), 0.0) if u is not None else 0]


class HelicopterElevationClosedLoop(SwitchedElevation):
    """Elevation θ [rad] under seed 003's ch. 7 inner loop, driven by its reference r [V], switched on θ.

    Not LTI as a whole (the range follows the state), so it is integrated by RK4 through ``f``.
    """

    model = "helicopter_elevation_closed_loop"
    inputs = (Signal("motor", "V", "reference r of the singularly perturbed inner loop (seed 003 ch. 7)"),)
    identified_by = "the elevation ranges of the rig's range models"
    bounds = ("theta_min", "theta_max")

    def __init__(self, params: ElevationClosedLoopParams) -> None:
        super().__init__(params, params.closed_loop_ranges)

    @staticmethod
    def switched_on(u: float, theta: float) -> float:
        """The elevation ``theta`` [rad]."""
        return theta

    def identified_elevation_rad(self) -> tuple[float, float]:
        """From the first range's theta_min to the last one's theta_max."""
        return self.ranges[0].theta_min, self.ranges[-1].theta_max

    def slowest_time_constant_s(self, u=None) -> float:
        """The slowest over every range's model [s]: θ, not u, picks the range."""
        return max(self.time_constant_s(ss, f"in range {i + 1}") for i, ss in enumerate(self._ss))
