"""Deterministic simulation of a plant with input delays and output noise.

``Simulator`` integrates one plant exactly to any requested time: LTI plants
(``Plant.lti``) by the exact zero-order-hold solution (cached per model and
piece length), others by classical RK4 sub-steps of at most ``step_s`` (and
the plant's ``max_step_s``). The input is held between ``set_input`` calls; an
input delay (``delay_s`` plus the plant's own per-input actuator delays) shifts
when a new input takes effect by exactly that delay — the integration is split
there, so delays need not be whole steps. Measurement noise is Gaussian with
a per-run seed, so two runs with the same seed and the same input sequence are
bit-identical. A ``VectorPlant`` whose equations compile (``plants.kernels``)
takes its RK4 steps in C, with the same results to rounding.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from plants import kernels
from plants.base import Plant, StateSpace
from plants.discretize import zoh

__all__ = ["Simulator", "rk4", "rk4_step", "zoh", "default_substeps"]


def default_substeps(plant: Plant, step_s: float) -> int:
    """Fewest RK4 sub-steps per ``step_s`` that keep each below ``plant.max_step_s``."""
    return max(1, math.ceil(step_s / plant.max_step_s - 1e-9)) if math.isfinite(plant.max_step_s) else 1


def check_settings(step_s: float, delay_s: float, noise_std: float | np.ndarray) -> None:
    """``ValueError`` naming the setting unless ``step_s`` [s] is finite and > 0, ``delay_s`` [s] finite and >= 0 and
    every ``noise_std`` finite and >= 0 (a NaN step had passed ``step_s <= 0`` and simulated nothing)."""
    if not (math.isfinite(step_s) and step_s > 0):
        raise ValueError(f"step_s must be a finite number > 0, got {step_s}")
    if not (math.isfinite(delay_s) and delay_s >= 0):
        raise ValueError(f"delay_s must be a finite number >= 0, got {delay_s}")
    noise = np.asarray(noise_std, dtype=float)
    if not (np.all(np.isfinite(noise)) and np.all(noise >= 0)):
        raise ValueError(f"noise_std must be finite and >= 0, got {noise_std}")


class Simulator:
    """Steps one plant exactly to any time; ``t`` [s] is the simulated time, ``x`` the state.

    ``advance_to(t)`` integrates up to ``t`` itself, splitting the interval at
    every moment a delayed input takes effect, so neither the caller's times
    nor the input delays need to sit on a grid: an LTI plant is propagated by
    the exact ZOH solution over each piece, any other plant by RK4 sub-steps of
    at most ``step_s`` (and at most ``plant.max_step_s``).
    """

    MAX_ZOH_CACHE = 64  # distinct (model, piece length) pairs kept

    def __init__(
        self,
        plant: Plant,
        step_s: float,
        *,
        delay_s: float = 0.0,
        noise_std: float | np.ndarray = 0.0,
        seed: int = 0,
        substeps: int | None = None,
    ) -> None:
        check_settings(step_s, delay_s, noise_std)
        self.plant = plant
        self.step_s = step_s
        self.delay_s = delay_s
        self.substeps = default_substeps(plant, step_s) if substeps is None else substeps
        self.noise_std = np.broadcast_to(np.asarray(noise_std, dtype=float), (len(plant.outputs),)).copy()
        self._noisy = bool(self.noise_std.any())
        self._rng = np.random.default_rng(seed)
        self.t = 0.0
        self.x = plant.initial_state().astype(float)
        self._u = np.zeros(len(plant.inputs))
        delays = np.broadcast_to(delay_s + plant.input_delays_s(), (len(plant.inputs),))
        self._groups = [(float(d), np.flatnonzero(delays == d)) for d in np.unique(delays)]
        self._pending: list[tuple[float, int, np.ndarray, np.ndarray]] = []  # heap of (t_effect, order, idx, value)
        self._order = 0
        self._zoh: dict[tuple[int, float], tuple[StateSpace, np.ndarray, np.ndarray]] = {}
        self._kernel = kernels.kernel_for(plant)
        self._p = self._kernel.params(plant) if self._kernel is not None else None

    def set_input(self, u: np.ndarray | list[float], t: float | None = None) -> None:
        """Hold input ``u`` from time ``t`` (default: now) plus each input's delay [s]."""
        value = np.array(u, dtype=float).reshape(len(self.plant.inputs))
        t_cmd = self.t if t is None else t
        for delay, idx in self._groups:
            t_effect = t_cmd + delay
            if t_effect <= self.t + 1e-12:
                self._u[idx] = value[idx]
            else:
                heapq.heappush(self._pending, (t_effect, self._order, idx, value[idx]))
                self._order += 1

    def advance_to(self, t: float) -> None:
        """Integrate exactly up to time ``t`` [s] (no-op if ``t`` is not ahead)."""
        if not -math.inf < t < math.inf:  # (one comparison on the per-cycle path) NaN had been a silent no-op
            raise ValueError(f"advance_to needs a finite time [s], got {t}")
        pending = self._pending
        while self.t < t - 1e-12:
            while pending and pending[0][0] <= self.t + 1e-12:
                _, _, idx, value = heapq.heappop(pending)
                self._u[idx] = value
            end = min(t, pending[0][0]) if pending else t
            self._integrate(end - self.t)
            self.t = end
        while pending and pending[0][0] <= self.t + 1e-12:
            _, _, idx, value = heapq.heappop(pending)
            self._u[idx] = value

    def output(self, noisy: bool = True) -> np.ndarray:
        """Plant outputs now; with measurement noise unless ``noisy`` is False."""
        y = self.plant.h(self.t, self.x, self._u, self.plant.params)
        if noisy and self._noisy:
            y = y + self.noise_std * self._rng.standard_normal(len(y))
        return y

    def _integrate(self, duration: float) -> None:
        u = self._u
        ss = self.plant.lti(u)
        if ss is not None:
            ns = round(duration * 1e9)  # pieces are exact to the nanosecond, so float noise cannot defeat the cache
            key = (id(ss), ns)
            cached = self._zoh.get(key)
            if cached is None or cached[0] is not ss:
                if len(self._zoh) >= self.MAX_ZOH_CACHE:
                    self._zoh.clear()
                cached = self._zoh[key] = (ss, *zoh(ss, ns * 1e-9))
            _, ad, bd = cached
            self.x = ad @ self.x + bd @ u
            return
        n = max(1, math.ceil(duration / self.step_s * self.substeps - 1e-9))
        h = duration / n
        if self._kernel is not None:
            x = np.array(self.x, dtype=float)  # a new array, as the Python path makes: callers may hold the old one
            self._kernel.rk4(self.t, h, n, x, u, self._p)
            self.x = x
            return
        for i in range(n):
            self.x = rk4_step(self.plant.f, self.t + i * h, self.x, u, h, self.plant.params)


def rk4_step(f, t: float, x: np.ndarray, u: np.ndarray, h: float, p) -> np.ndarray:
    """One classical Runge–Kutta step of ``x' = f(t, x, u, p)`` of length ``h`` [s], ``u`` held."""
    k1 = f(t, x, u, p)
    k2 = f(t + h / 2, x + h / 2 * k1, u, p)
    k3 = f(t + h / 2, x + h / 2 * k2, u, p)
    k4 = f(t + h, x + h * k3, u, p)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4(plant: Plant, t: float, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """One classical Runge–Kutta step of ``plant`` of length ``h`` [s] with input ``u`` held."""
    return rk4_step(plant.f, t, x, u, h, plant.params)
