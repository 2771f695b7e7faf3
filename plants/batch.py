"""Vectorized batch simulation: many parameter sets of one plant stepped at once (Monte Carlo).

All members share the plant's structure (signals, layout); their coefficients
are stacked along a leading axis and one vectorized RK4 step advances them all.
Inputs, delays and noise behave as in ``plants.simulate.Simulator``; with the
same seed the run is deterministic. Plants whose equations compile
(``plants.kernels``) step every member in one C call per step, with one row of
coefficients per member.
"""

from __future__ import annotations

import math

import numpy as np

from plants import kernels
from plants.base import VectorPlant, stack_coefficients
from plants.simulate import InputSchedule, default_substeps, rk4_step


class BatchSimulator:
    """Steps ``len(plants)`` members of one ``VectorPlant`` class; ``x`` has shape ``(N, n)``."""

    def __init__(
        self,
        plants: list[VectorPlant],
        step_s: float,
        *,
        delay_s: float = 0.0,
        noise_std: float | np.ndarray = 0.0,
        seed: int = 0,
        substeps: int | None = None,
    ) -> None:
        if not plants or any(type(p) is not type(plants[0]) for p in plants):
            raise ValueError("a batch needs at least one plant, all of the same class")
        if step_s <= 0:
            raise ValueError("step_s must be positive")
        self.plant = plants[0]
        self.n = len(plants)
        self.step_s = step_s
        self.substeps = default_substeps(self.plant, step_s) if substeps is None else substeps
        self.c = stack_coefficients([p.c for p in plants])
        self.x = np.stack([p.initial_state().astype(float) for p in plants])
        self.noise_std = np.broadcast_to(np.asarray(noise_std, dtype=float), (len(self.plant.outputs),)).copy()
        self._rng = np.random.default_rng(seed)
        self._steps = 0
        m = len(self.plant.inputs)
        self._schedule = InputSchedule((self.n, m), step_s, delay_s + self.plant.input_delays_s())
        self._kernel = kernels.kernel_for(self.plant)
        self._p = np.stack([self._kernel.params(p) for p in plants]) if self._kernel is not None else None

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self._steps * self.step_s

    def set_input(self, u: np.ndarray, t: float | None = None) -> None:
        """Hold ``u`` (``(m,)`` for all members or ``(N, m)``) from ``t`` plus the delays."""
        value = np.broadcast_to(np.asarray(u, dtype=float), (self.n, len(self.plant.inputs))).copy()
        self._schedule.command(value, self.t if t is None else t, self._steps)

    def advance_to(self, t: float) -> None:
        """Integrate every member up to the last step boundary not after ``t`` [s]."""
        target = math.floor(t / self.step_s + 1e-9)
        h = self.step_s / self.substeps
        rhs = self.plant.rhs
        kernel = self._kernel
        if kernel is not None and self._steps < target:
            self.x = np.array(self.x, dtype=float)
        while self._steps < target:
            u = self._schedule.at(self._steps)
            t0 = self.t
            if kernel is not None:
                kernel.rk4_batch(t0, h, self.substeps, self.x, np.ascontiguousarray(u), self._p)
                self._steps += 1
                continue
            for i in range(self.substeps):
                self.x = rk4_step(rhs, t0 + i * h, self.x, u, h, self.c)
            self._steps += 1

    def output(self, noisy: bool = True) -> np.ndarray:
        """Outputs ``(N, p)``; with measurement noise unless ``noisy`` is False."""
        y = self.plant.out(self.t, self.x, self._schedule.value, self.c)
        if noisy and self.noise_std.any():
            y = y + self.noise_std * self._rng.standard_normal(y.shape)
        return y
