"""Vectorized batch simulation: many parameter sets of one plant stepped at once (Monte Carlo).

All members share the plant's structure (signals, layout); their coefficients
are stacked along a leading axis and one vectorized RK4 step advances them all.
Inputs and noise behave as in ``plants.simulate.Simulator``, and so do delays on
the step grid; a delay between grid points takes effect at the next one (``HeldInput``:
a 1.5-ms delay on a 1-ms step acts as 2 ms, where ``Simulator`` splits the step).
With the same seed the run is deterministic. Plants whose equations compile
(``plants.kernels``) step every member in one C call per step, with one row of
coefficients per member.
"""

from __future__ import annotations

import collections
import ctypes
import math
import sys

import numpy as np

from plants import kernels
from plants.base import VectorPlant, stack_coefficients
from plants.simulate import check_settings, default_substeps, rk4_step
from plants.trace import leaves


CALL_WORK = 1_000_000  # member RK4 steps of one kernel call at most (~0.1 s on one core): Python checks for Ctrl-C between calls


class HeldInput:
    """The batch's held input ``(N, m)`` with a transport delay per input, on its step grid; one command row kept as a row.

    Commands take effect at step ``ceil((t + delay) / step)`` per group of
    inputs with one delay (delays rounded up to the grid), in the order given. With one
    delay for every input (the common case) a command of one row ``(m,)`` for
    all members is held as that row (``value`` is then a read-only broadcast
    view of it), so neither applying it nor the kernel's read costs a copy per
    member; a command ``(N, m)`` is held in full. ``rowwise`` tells which holds.
    ``delays_s`` is one delay per input ``(m,)`` or one per member and input
    ``(N, m)`` (members whose actuators differ); a group then holds the cells
    ``(member, input)`` of one delay.
    """

    def __init__(self, n: int, m: int, step_s: float, delays_s: np.ndarray) -> None:
        self.step_s = step_s
        self.full_store = np.zeros((n, max(1, m)))  # at least one column: the kernel reads NU >= 1
        self.row_store = np.zeros(max(1, m))
        self.full, self.row = self.full_store[:, :m], self.row_store[:m]
        self._row_view = np.broadcast_to(self.row, (n, m))
        delays = np.asarray(delays_s, dtype=float)
        if delays.ndim == 2 and (delays == delays[:1]).all():
            delays = delays[0]  # every member alike: one delay per input
        if delays.ndim == 2:  # per member: a group is a mask of (member, input) cells
            self._groups = [(float(d), delays == d, collections.deque()) for d in np.unique(delays)]
        else:
            delays = np.broadcast_to(delays, (m,))
            self._groups = [(float(d), np.flatnonzero(delays == d), collections.deque()) for d in np.unique(delays)]
        self._single = len(self._groups) == 1
        if self._single:
            self._delay, _, self._pending = self._groups[0]
        self.rowwise = self._single  # zeros either way

    @property
    def value(self) -> np.ndarray:
        """The held input ``(N, m)`` (read it, do not write it)."""
        return self._row_view if self.rowwise else self.full

    def command(self, u: np.ndarray, t_cmd: float, now_step: int) -> None:
        """Hold ``u`` (``(m,)`` or ``(N, m)``; copied) from time ``t_cmd`` [s] plus each input's delay."""
        if self._single:
            step = math.ceil((t_cmd + self._delay) / self.step_s - 1e-9)
            if step <= now_step:
                self._apply(u)
            else:
                self._pending.append((step, np.array(u)))
            return
        for delay, idx, pending in self._groups:
            step = math.ceil((t_cmd + delay) / self.step_s - 1e-9)
            part = np.array(u) if idx.ndim == 2 else u[..., idx]  # a copy (fancy index)
            if step <= now_step:
                self._put(idx, part)
            else:
                pending.append((step, part))

    def _put(self, idx: np.ndarray, part: np.ndarray) -> None:
        """Hold ``part`` in the cells of one delay group: columns ``idx``, or a per-member ``(N, m)`` mask."""
        if idx.ndim == 2:
            np.copyto(self.full, np.broadcast_to(part, self.full.shape), where=idx)
        else:
            self.full[..., idx] = part

    def _apply(self, u: np.ndarray) -> None:
        if u.ndim == 1:
            self.row[...] = u
            self.rowwise = True
        else:
            self.full[...] = u
            self.rowwise = False

    def next_change(self, default: int) -> int:
        """The step at which the next held command takes effect (``default`` if none is pending)."""
        if self._single:
            return self._pending[0][0] if self._pending else default
        return min((pending[0][0] for _, _, pending in self._groups if pending), default=default)

    def at(self, step: int) -> bool:
        """Apply every command due by ``step``; returns ``rowwise``."""
        if self._single:
            pending = self._pending
            while pending and pending[0][0] <= step:
                self._apply(pending.popleft()[1])
            return self.rowwise
        for _, idx, pending in self._groups:
            while pending and pending[0][0] <= step:
                self._put(idx, pending.popleft()[1])
        return False


class BatchSimulator:
    """Steps ``len(plants)`` members of one ``VectorPlant`` class; ``x`` has shape ``(N, n)``.

    Compiled members step in a kernel specialized on the coefficients every
    member shares (``specialize``; ``plants.kernels.source``): ``shared`` lists
    them (indices in ``plants.trace.leaves`` order), and only the others are read per member.
    ``threads`` share the kernel's blocks of members (``plants/batch_pool.c``; results bit for bit those of one
    thread; 1 on the Python path). Its workers wait for the next step spinning 0.2 ms, then sleep.
    """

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
        threads: int = 1,
    ) -> None:
        if not plants or any(type(p) is not type(plants[0]) for p in plants):
            raise ValueError("a batch needs at least one plant, all of the same class")
        check_settings(step_s, delay_s, noise_std)
        if type(threads) is not int or threads < 1:
            raise ValueError(f"threads must be a whole number ≥ 1, got {threads!r}")
        self.plant = plants[0]
        self.n = len(plants)
        self.step_s = step_s
        # the finest sub-step any member asks for, and each member's own actuator delays
        self.substeps = max(default_substeps(p, step_s) for p in plants) if substeps is None else substeps
        self.c = stack_coefficients([p.c for p in plants])
        self.x = np.stack([p.initial_state().astype(float) for p in plants])
        self.noise_std = np.broadcast_to(np.asarray(noise_std, dtype=float), (len(self.plant.outputs),)).copy()
        self._noisy = bool(self.noise_std.any())
        self._rng = np.random.default_rng(seed)
        self._steps = 0
        m = len(self.plant.inputs)
        self._row_shape = (m,)
        self._held = HeldInput(self.n, m, step_s, delay_s + np.stack([p.input_delays_s() for p in plants]).reshape(self.n, m))
        rows = np.array([leaves(p.c) for p in plants], dtype=float).reshape(self.n, -1)
        same = (rows.view(np.int64) == rows[:1].view(np.int64)).all(axis=0)  # bit for bit: ±0 and NaNs told apart
        self.shared = [int(k) for k in np.flatnonzero(same)] if specialize else None  # coefficients baked into the kernel
        self._kernel = kernels.kernel_for(
            self.plant, None if self.shared is None else {k: float(rows[0, k]) for k in self.shared})
        self.threads = threads if self._kernel is not None else 1
        self._call_steps = max(1, CALL_WORK // (self.n * self.substeps))  # steps of one kernel call at most
        if self._kernel is not None:
            self._packed = self._kernel.pack(np.stack([self._kernel.params(p) for p in plants]))
            held = self._held
            self._u_modes = {True: (held.row_store.ctypes.data, 0), False: (held.full_store.ctypes.data, held.full_store.shape[1])}
            self._rowwise = held.rowwise
            self._buffers = [self._buffer(), self._buffer()]  # [array, address]: self.x alternates between them
            # per output buffer j: from the other buffer, and in place (further steps of one advance); a scratch for an assigned x
            self._args = [self._struct() for _ in range(5)]
            self._args_at = [ctypes.addressof(a) for a in self._args]
            for j in (0, 1):
                self._wire(j)

    def _struct(self) -> kernels.Rk4Args:
        us, stride = self._u_modes[self._rowwise]
        return kernels.Rk4Args(self.n, self.step_s / self.substeps, self.substeps, None, None, us, stride,
                               self._packed.ctypes.data, self.threads, self.step_s)

    def _wire(self, j: int) -> None:
        """Point the structs at buffer ``j`` (new or replaced): into it from the other one, in it, and from it into the other."""
        a, b = self._buffers[j][1], self._buffers[1 - j][1]
        into, inplace, out_of = self._args[j], self._args[2 + j], self._args[1 - j]
        into.xin, into.xout = b, a
        inplace.xin = inplace.xout = a
        out_of.xin = a

    def share(self, mode: str) -> None:
        """How a step with ``threads`` > 1 uses the workers, for every batch of this kernel (``Kernel.share``):
        ``"measure"`` (the default) shares or steps alone, whichever has lately cost less; ``"always"`` shares (cores
        nothing else needs); ``"never"`` steps alone. No effect on the Python path."""
        if self._kernel is not None:
            self._kernel.share(mode)

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self._steps * self.step_s

    def set_input(self, u: np.ndarray, t: float | None = None) -> None:
        """Hold ``u`` (``(m,)`` for all members or ``(N, m)``) from ``t`` plus the delays."""
        value = np.asarray(u, dtype=float)
        if value.shape != self._row_shape:  # one row for all members is held as a row
            value = np.broadcast_to(value, (self.n, self._row_shape[0]))
        self._held.command(value, self.t if t is None else t, self._steps)  # copies the value

    def advance_to(self, t: float) -> None:
        """Integrate every member up to the last step boundary not after ``t`` [s]."""
        if not -math.inf < t < math.inf:  # NaN had raised "cannot convert float NaN to integer"
            raise ValueError(f"advance_to needs a finite time [s], got {t}")
        target = math.floor(t / self.step_s + 1e-9)
        if self._steps >= target:
            return
        if self._kernel is not None:
            self._advance_compiled(target)
            return
        h = self.step_s / self.substeps
        rhs = self.plant.rhs
        while self._steps < target:
            self._held.at(self._steps)
            u = self._held.value
            t0 = self.t
            for i in range(self.substeps):
                self.x = rk4_step(rhs, t0 + i * h, self.x, u, h, self.c)
            self._steps += 1

    def _buffer(self) -> list:
        a = np.empty((self.n, len(self.plant.states)))
        return [a, a.ctypes.data]  # ndarray.ctypes costs ~1 µs: asked once per buffer

    def _advance_compiled(self, target: int) -> None:
        """The C steps, from ``self.x`` into the other of two buffers, which becomes ``self.x``: one call for the
        steps between two changes of the held input (each thread steps its blocks through all of them).

        As on the Python path, ``self.x`` is a new array after an advance as far
        as any holder of the old one can tell: a buffer that something besides
        this simulator still references (a caller's name, a view) is let go and
        replaced, never overwritten.
        """
        x, buffers = self.x, self._buffers
        j = 1 if x is buffers[0][0] else 0  # the buffer that is not self.x
        if sys.getrefcount(buffers[j][0]) > 2:  # the list and the call's argument: anything more is a holder
            buffers[j] = self._buffer()
            self._wire(j)
        at = self._args_at[j]
        if x is not buffers[1 - j][0]:  # an array the caller assigned
            x = np.ascontiguousarray(x, dtype=float)
            if x.shape != buffers[j][0].shape:
                raise ValueError(f"x must have shape {buffers[j][0].shape}, not {x.shape}")
            scratch = self._args[4]
            scratch.xin, scratch.xout = x.ctypes.data, buffers[j][1]
            at = self._args_at[4]
        call, held, steps, inplace = self._kernel.batch_args, self._held, self._steps, self._args_at[2 + j]
        while steps < target:
            if held.at(steps) is not self._rowwise:
                self._use_rows(held.rowwise)
            # the steps until a command takes effect, in calls of at most CALL_WORK RK4 steps (Ctrl-C is seen between calls)
            span = min(target, held.next_change(target), steps + self._call_steps) - steps
            call(at, steps, span)
            at = inplace  # further steps in place
            steps += span
        self._steps = steps
        self.x = buffers[j][0]

    def _use_rows(self, rowwise: bool) -> None:
        """Point every struct at the held row (``u_stride`` 0) or at the full ``(N, m)`` input."""
        self._rowwise = rowwise
        us, stride = self._u_modes[rowwise]
        for a in self._args:
            a.us, a.u_stride = us, stride

    def output(self, noisy: bool = True) -> np.ndarray:
        """Outputs ``(N, p)``; with measurement noise unless ``noisy`` is False."""
        y = self.plant.out(self.t, self.x, self._held.value, self.c)
        if noisy and self._noisy:
            y = y + self.noise_std * self._rng.standard_normal(y.shape)
        return y
