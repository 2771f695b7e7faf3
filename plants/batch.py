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
import sys

import numpy as np

from plants import kernels
from plants.base import VectorPlant, stack_coefficients
from plants.simulate import InputSchedule, default_substeps, rk4_step
from plants.trace import leaves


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
        specialize: bool = True,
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
        rows = np.array([leaves(p.c) for p in plants], dtype=float).reshape(self.n, -1)
        same = (rows.view(np.int64) == rows[:1].view(np.int64)).all(axis=0)  # bit for bit: ±0 and NaNs told apart
        self.shared = [int(k) for k in np.flatnonzero(same)] if specialize else None  # coefficients baked into the kernel
        self._kernel = kernels.kernel_for(
            self.plant, None if self.shared is None else {k: float(rows[0, k]) for k in self.shared})
        if self._kernel is not None:
            self._packed = self._kernel.pack(np.stack([self._kernel.params(p) for p in plants]))
            self._packed_at = self._packed.ctypes.data
            self._u = self._schedule.value  # updated in place by the schedule: one address for the run
            self._u_at = self._u.ctypes.data
            self._buffers = [self._buffer(), self._buffer()]  # [array, address]: self.x alternates between them

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self._steps * self.step_s

    def set_input(self, u: np.ndarray, t: float | None = None) -> None:
        """Hold ``u`` (``(m,)`` for all members or ``(N, m)``) from ``t`` plus the delays."""
        m = len(self.plant.inputs)
        value = np.asarray(u, dtype=float)
        if value.shape != (m,):  # one row for all members is held as is: the schedule broadcasts it when it applies
            value = np.broadcast_to(value, (self.n, m))
        self._schedule.command(value, self.t if t is None else t, self._steps)  # copies (fancy-indexes) the value

    def advance_to(self, t: float) -> None:
        """Integrate every member up to the last step boundary not after ``t`` [s]."""
        target = math.floor(t / self.step_s + 1e-9)
        if self._steps >= target:
            return
        if self._kernel is not None:
            self._advance_compiled(target)
            return
        h = self.step_s / self.substeps
        rhs = self.plant.rhs
        while self._steps < target:
            u = self._schedule.at(self._steps)
            t0 = self.t
            for i in range(self.substeps):
                self.x = rk4_step(rhs, t0 + i * h, self.x, u, h, self.c)
            self._steps += 1

    def _buffer(self) -> list:
        a = np.empty((self.n, len(self.plant.states)))
        return [a, a.ctypes.data]  # ndarray.ctypes costs ~1 µs: asked once per buffer

    def _advance_compiled(self, target: int) -> None:
        """The C steps, from ``self.x`` into the other of two buffers, which becomes ``self.x``.

        As on the Python path, ``self.x`` is a new array after an advance as far
        as any holder of the old one can tell: a buffer that something besides
        this simulator still references (a caller's name, a view) is let go and
        replaced, never overwritten.
        """
        x, buffers = self.x, self._buffers
        j = 1 if x is buffers[0][0] else 0  # the buffer that is not self.x
        if x is buffers[1 - j][0]:
            x_at = buffers[1 - j][1]
        else:  # an array the caller assigned
            x = np.ascontiguousarray(x, dtype=float)
            if x.shape != buffers[j][0].shape:
                raise ValueError(f"x must have shape {buffers[j][0].shape}, not {x.shape}")
            x_at = x.ctypes.data
        if sys.getrefcount(buffers[j][0]) > 2:  # the list and the call's argument: anything more is a holder
            buffers[j] = self._buffer()
        out, out_at = buffers[j]
        h = self.step_s / self.substeps
        batch, n, substeps, schedule, u = self._kernel.batch, self.n, self.substeps, self._schedule, self._u
        while self._steps < target:
            if schedule.at(self._steps) is not u:
                raise RuntimeError("the input schedule replaced its value array")
            batch(n, self._steps * self.step_s, h, substeps, x_at, out_at, self._u_at, self._packed_at)
            x_at = out_at  # further steps in place
            self._steps += 1
        self.x = out

    def output(self, noisy: bool = True) -> np.ndarray:
        """Outputs ``(N, p)``; with measurement noise unless ``noisy`` is False."""
        y = self.plant.out(self.t, self.x, self._schedule.value, self.c)
        if noisy and self.noise_std.any():
            y = y + self.noise_std * self._rng.standard_normal(y.shape)
        return y
