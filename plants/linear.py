"""Generic SISO linear plant ``num(s)/den(s)`` so any identified model can be simulated."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from plants.base import Plant, Signal, StateSpace
from rig.errors import ConfigError


@dataclass(frozen=True)
class LinearParams:
    """Transfer function coefficients in descending powers of s."""

    num: list[float] = field(default_factory=lambda: [1.0], metadata={"nonempty": True})
    den: list[float] = field(default_factory=lambda: [1.0, 1.0], metadata={"nonempty": True})
    input: str = "u"
    output: str = "y"
    input_unit: str = "V"
    output_unit: str = "rad"

    def validate(self) -> None:
        """Reject improper or degenerate transfer functions."""
        if self.den[0] == 0:
            raise ConfigError("den", "leading coefficient must be non-zero")
        if len(self.num) > len(self.den):
            raise ConfigError("num", f"improper transfer function: num has {len(self.num)} coefficients, den {len(self.den)}")
        if len(self.den) < 2:
            raise ConfigError("den", "needs at least one pole (two coefficients)")
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # the realization divides by den[0]
            scaled = np.concatenate([np.asarray(self.num, dtype=float), np.asarray(self.den, dtype=float)]) / self.den[0]
        if not np.all(np.isfinite(scaled)):
            raise ConfigError("den", f"leading coefficient {self.den[0]:g} is too small: the coefficients divided by it "
                                     "leave floating point")


class LinearPlant(Plant):
    """``Y(s)/U(s) = num(s)/den(s)``, realized in controllable canonical form."""

    model = "linear"

    def __init__(self, params: LinearParams) -> None:
        super().__init__(params)
        A, B, C, D = signal.tf2ss(params.num, params.den)
        self._ss = StateSpace(np.atleast_2d(A), np.atleast_2d(B), np.atleast_2d(C), np.atleast_2d(D))
        n = self._ss.A.shape[0]
        self.states = tuple(Signal(f"x{i}", "", "canonical state") for i in range(n))
        self.inputs = (Signal(params.input, params.input_unit),)
        self.outputs = (Signal(params.output, params.output_unit),)

    def f(self, t, x, u, params):
        return self._ss.A @ x + self._ss.B @ u

    def h(self, t, x, u, params):
        return self._ss.C @ x + self._ss.D @ u

    def lti(self, u=None):
        return self._ss
