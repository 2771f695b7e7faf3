"""Right-inverse (one-interval-delay) tracking controller (seed 003 ch. 3 and 8).

One job: the runtime block of Theorem 3.2. Every interval t1 [s] it re-plans,
for each Brunovsky chain, a Hermite polynomial flat output that starts at the
measured state and at the previous interval's final control and ends at the
reference (state and control) sampled at the start of the interval; inside the
interval it applies ``u = F_B x + G_B D(d/dt) f`` (eq. 3.11) with x measured.
The end control of an interval becomes the next initial control, so the law has
no algebraic loop. The output therefore follows the reference one interval late.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controllers.brunovsky import Brunovsky, brunovsky, companion_realization
from controllers.hermite import HermiteSegment

Reference = Callable[[float], tuple[np.ndarray, np.ndarray]]
"""``reference(t) -> (x_r, u_r)``: reference state (n,) and control (m,) at time t [s]."""


@dataclass(frozen=True)
class RightInverseDesign:
    """Plant (A, B) and its Brunovsky data, as printed by ``rig design right-inverse``."""

    A: np.ndarray
    B: np.ndarray
    form: Brunovsky


def design(a: np.ndarray, b: np.ndarray) -> RightInverseDesign:
    """Brunovsky design for ``x' = A x + B u``."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.asarray(b, dtype=float).reshape(a.shape[0], -1)
    return RightInverseDesign(a, b, brunovsky(a, b))


def design_from_transfer_function(num: list[float], den: list[float]) -> RightInverseDesign:
    """Design for ``num(s)/den(s)`` in the coordinates of ``companion_realization``."""
    a, b, _ = companion_realization(num, den)
    return design(a, b)


def second_order(rho: float, omega_n: float, k: float) -> RightInverseDesign:
    """SISO ``θ'' + 2ρωn θ' + ωn² θ = k ωn² u`` with x = [θ, θ'] (eq. 3.21–3.22)."""
    return design_from_transfer_function([k * omega_n**2], [1.0, 2.0 * rho * omega_n, omega_n**2])


class RightInverseController:
    """Runtime right-inverse tracker; ``step(x_measured, dt) -> u``.

    ``reference`` gives (x_r, u_r) at the start of each interval; ``t1`` [s] is the
    re-planning interval; ``u0`` [input units] is the control assumed before t = 0.
    """

    def __init__(self, plant: RightInverseDesign, *, t1: float, reference: Reference, u0: np.ndarray | None = None) -> None:
        if t1 <= 0:
            raise ValueError("t1 must be > 0 s")
        self.plant = plant
        self.t1 = float(t1)
        self.reference = reference
        form = plant.form
        self._f_b, self._g_b = form.F_B, form.G_B
        self._g_b_inv = np.linalg.inv(form.G_B)
        self._t_inv = form.T_B_inv
        self._chains = [HermiteSegment(k) for k in form.indices]
        self._offsets = np.concatenate([[0], np.cumsum(form.indices)])
        self._m = len(form.indices)
        self._u_init = np.zeros(self._m) if u0 is None else np.asarray(u0, dtype=float).reshape(self._m)
        self._start = [np.zeros(k + 1) for k in form.indices]
        self._end = [np.zeros(k + 1) for k in form.indices]
        self._der = [np.zeros(k + 1) for k in form.indices]
        self._v = np.zeros(self._m)
        self._u = np.zeros(self._m)
        self.reset()

    def reset(self) -> None:
        """Back to t = 0; the next step re-plans from the measured state."""
        self._t = 0.0
        self._tau = 0.0
        self._planned = False
        self._u_end = self._u_init.copy()
        self._u[:] = self._u_init
        self.replans = 0

    def plan_interval(self, x0: np.ndarray, u0: np.ndarray, x1: np.ndarray, u1: np.ndarray) -> None:
        """Plan one interval of length t1: from state ``x0`` and control ``u0`` to ``x1`` and ``u1`` [plant units].

        Afterwards ``planned_state(τ)`` and ``planned_control(τ)``, τ ∈ [0, t1], give the plan.
        """
        x0, x1 = np.asarray(x0, dtype=float), np.asarray(x1, dtype=float)
        u0 = np.asarray(u0, dtype=float).reshape(self._m)
        u1 = np.asarray(u1, dtype=float).reshape(self._m)
        z0, z1 = self._t_inv @ x0, self._t_inv @ x1
        v0 = self._g_b_inv @ (u0 - self._f_b @ x0)
        v1 = self._g_b_inv @ (u1 - self._f_b @ x1)
        for i, seg in enumerate(self._chains):
            lo, hi = self._offsets[i], self._offsets[i + 1]
            self._start[i][:-1], self._start[i][-1] = z0[lo:hi], v0[i]
            self._end[i][:-1], self._end[i][-1] = z1[lo:hi], v1[i]
            seg.plan(self._start[i], self._end[i], self.t1)

    def _plan(self, x: np.ndarray) -> None:
        x_r, u_r = self.reference(self._t)
        u_r = np.asarray(u_r, dtype=float).reshape(self._m)
        self.plan_interval(x, self._u_end, x_r, u_r)
        self._u_end = u_r
        self._tau = 0.0
        self._planned = True
        self.replans += 1

    def step(self, measurement: np.ndarray, dt: float) -> np.ndarray:
        """Control u(t) for the measured state x(t) [plant units]; then advance time by dt [s].

        The interval is re-planned when t reaches a multiple of t1 (within 1e-9 s).
        """
        x = np.asarray(measurement, dtype=float)
        if not self._planned or self._tau >= self.t1 - 1e-9:
            self._plan(x)
        for i, seg in enumerate(self._chains):
            self._v[i] = seg.evaluate(self._tau, self._der[i])[-1]
        np.dot(self._f_b, x, out=self._u)
        self._u += self._g_b @ self._v
        self._tau += dt
        self._t += dt
        return self._u

    def planned_state(self, tau: float) -> np.ndarray:
        """Planned state x at time ``tau`` [s] into the current interval (for logs and tests)."""
        z = np.concatenate([seg.evaluate(tau, np.zeros(seg.k + 1))[:-1] for seg in self._chains])
        return self.plant.form.T_B @ z

    def planned_control(self, tau: float) -> np.ndarray:
        """Planned control at ``tau`` [s] into the current interval, from the planned state."""
        v = np.array([seg.evaluate(tau, np.zeros(seg.k + 1))[-1] for seg in self._chains])
        return self._f_b @ self.planned_state(tau) + self._g_b @ v

    def state(self) -> dict[str, float | list[float]]:
        """Loggable state: time [s], time into the interval [s], last command, end control."""
        return {"t_s": self._t, "tau_s": self._tau, "u": self._u.tolist(), "u_end": self._u_end.tolist(),
                "replans": float(self.replans)}


@dataclass(frozen=True)
class LandingResult:
    """Simulated landing: time [s], state (N, n), control (N, m), reference state (N, n)."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    x_ref: np.ndarray
    t1: float
    tf: float


def smooth_reference(theta0: float, theta1: float, t_end: float, plant: RightInverseDesign) -> Reference:
    """Quintic rest-to-rest reference for the first state from θ0 to θ1 by ``t_end`` [s].

    The first state and its derivatives fill x_r (plant in output/derivative
    coordinates); u_r is the control that holds the plant on that path.
    """
    n = plant.A.shape[0]
    b_pinv = np.linalg.pinv(plant.B)

    p = np.polynomial.Polynomial([0.0, 0.0, 0.0, 10.0, -15.0, 6.0])  # s³(10 − 15 s + 6 s²)
    ders = [p.deriv(j) for j in range(n + 1)]

    def ref(t: float) -> tuple[np.ndarray, np.ndarray]:
        s = min(max(t / t_end, 0.0), 1.0)
        scaled = np.array([d(s) / t_end**j for j, d in enumerate(ders)]) * (theta1 - theta0)
        if s >= 1.0:
            scaled[1:] = 0.0
        x_r = scaled[:n].copy()
        x_r[0] += theta0
        return x_r, b_pinv @ (scaled[1 : n + 1] - plant.A @ x_r)

    return ref


def simulate_landing(plant: RightInverseDesign, *, theta0: float, theta1: float, tf: float, t1: float,
                     dt: float = 1e-3) -> LandingResult:
    """Closed-loop landing θ0 → θ1 on the nominal LTI plant (exact ZOH steps of ``dt`` [s]).

    The reference reaches θ1 at tf − t1 so that, one interval late, the output
    lands at tf with zero velocity and acceleration.
    """
    from scipy.linalg import expm

    if tf <= t1:
        raise ValueError("tf must exceed t1")
    ref = smooth_reference(theta0, theta1, tf - t1, plant)
    n, m = plant.B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = plant.A * dt, plant.B * dt
    phi = expm(block)
    ad, bd = phi[:n, :n], phi[:n, n:]
    x0, u0 = ref(0.0)
    x0 = np.zeros(n)
    x0[0] = theta0
    ctrl = RightInverseController(plant, t1=t1, reference=ref, u0=u0)
    steps = int(round(tf / dt))
    t = np.arange(steps + 1) * dt
    xs, us, xr = np.zeros((steps + 1, n)), np.zeros((steps + 1, m)), np.zeros((steps + 1, n))
    x = x0
    for i in range(steps + 1):
        u = ctrl.step(x, dt).copy()
        xs[i], us[i], xr[i] = x, u, ref(t[i])[0]
        x = ad @ x + bd @ u
    return LandingResult(t, xs, us, xr, t1, tf)


def landing_plot(result: LandingResult, path: str) -> None:
    """Plot the landing (first state vs reference, control) to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    ax1.plot(result.t, result.x[:, 0], label="x₁ (closed loop)")
    ax1.plot(result.t, result.x_ref[:, 0], "--", label="reference")
    ax1.set_ylabel("x₁")
    ax1.legend()
    ax2.plot(result.t, result.u)
    ax2.set_ylabel("u")
    ax2.set_xlabel("t [s]")
    ax1.set_title(f"right-inverse landing, t1 = {result.t1} s")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
