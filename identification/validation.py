"""Validation: simulate a fitted model on held-out data and score it by NRMSE fit %.

``simulate`` is the exact zero-order-hold discretization of
``num/den · e^{−sτ}`` including a fractional-sample delay (the held input
switches inside a sample interval), run as one IIR filter, so it matches
``plants.simulate.Simulator`` for delays on the sample grid and is fast on long
records. ``validate`` scores each output: ``fit % = 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import signal
from scipy.linalg import expm

from identification.model import TfModel
from identification.tffit import TfFit


def _hold_step(a: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``(e^{Ah}, ∫₀ʰ e^{Aσ} dσ B)``."""
    n = a.shape[0]
    block = np.zeros((n + 1, n + 1))
    block[:n, :n] = a * h
    block[:n, n:] = b * h
    with np.errstate(over="ignore", invalid="ignore"):  # an unstable pole far out: refused by the caller
        phi = expm(block)
    return phi[:n, :n], phi[:n, n:]


class SimulationOverflow(ValueError):
    """A model whose response leaves floating point: an unstable pole far out (a ``ValueError``, as before it had a
    type of its own)."""


def _overflow(model: TfModel, span: str) -> SimulationOverflow:
    """The refusal of a simulation that leaves floating point within ``span``: ``model``'s least stable pole [rad/s]."""
    pole = max(model.poles, key=lambda p: p.real)
    return SimulationOverflow(f"the model cannot be simulated: its unstable pole at {pole.real:+.3g} rad/s overflows within {span}")


def discretize(model: TfModel, sample_period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(b, a)`` in powers of z⁻¹ of the held-input discretization of ``model`` at ``sample_period_s`` [s].

    Raises ``SimulationOverflow`` (a ``ValueError``) for a model whose growth over one sample overflows (an unstable
    pole far out).
    """
    if sample_period_s <= 0:
        raise ValueError("sample_period_s must be positive")
    if model.delay_s < 0:
        raise ValueError("a negative (non-causal) delay cannot be simulated")
    steps = model.delay_s / sample_period_s
    d = int(np.floor(steps + 1e-9))
    frac = max(steps - d, 0.0) * sample_period_s if steps - d > 1e-9 else 0.0
    a_c, b_c, c_c, d_c = signal.tf2ss(model.num, model.den)
    phi_rest, gamma_rest = _hold_step(a_c, b_c, sample_period_s - frac)
    _, gamma_frac = _hold_step(a_c, b_c, frac)
    phi, _ = _hold_step(a_c, b_c, sample_period_s)
    if not np.all(np.isfinite(phi)):
        raise _overflow(model, f"one {sample_period_s:g}-s sample")
    gamma0 = gamma_rest  # input sample u[k−d] acts over the last T − frac of the interval
    gamma1 = phi_rest @ gamma_frac  # u[k−d−1] acts over the first frac
    zero = np.zeros((1, 1))
    num0, den = signal.ss2tf(phi, gamma0, c_c, zero)
    num1, _ = signal.ss2tf(phi, gamma1, c_c, zero)
    n = len(den)
    b = np.zeros(n + 1)
    b[:n] += num0[0]
    b[1:] += num1[0]
    feedthrough = float(d_c[0, 0])
    if feedthrough:
        b[(1 if frac else 0) : n + (1 if frac else 0)] += feedthrough * den
    return np.concatenate([np.zeros(d), b]), den


def simulate(model: TfModel | TfFit, u: np.ndarray, sample_period_s: float) -> np.ndarray:
    """Output of ``model`` driven by the held input samples ``u`` from rest; ``y[k]`` is read at ``kT`` before ``u[k]`` acts.

    Raises ``ValueError`` when an unstable model's output overflows over the record.
    """
    model = model.model if isinstance(model, TfFit) else model
    b, a = discretize(model, sample_period_s)
    u = np.asarray(u, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        y = signal.lfilter(b, a, u)
    if np.all(np.isfinite(u)) and not np.all(np.isfinite(y)):
        raise _overflow(model, f"the {len(u) * sample_period_s:g}-s record")
    return y


def nrmse_fit_percent(y: np.ndarray, y_hat: np.ndarray) -> float:
    """``100 (1 − ‖y − ŷ‖ / ‖y − mean(y)‖)``: 100 is perfect, 0 is as good as the mean, negative is worse."""
    y, y_hat = np.asarray(y, dtype=float), np.asarray(y_hat, dtype=float)
    if y.shape != y_hat.shape:
        raise ValueError(f"y and y_hat shapes differ: {y.shape} vs {y_hat.shape}")
    spread = np.linalg.norm(y - y.mean())
    if spread == 0:
        raise ValueError("measured output is constant: NRMSE is undefined")
    return float(100.0 * (1.0 - np.linalg.norm(y - y_hat) / spread))


@dataclass(frozen=True, eq=False)
class ValidationResult:
    """Per output: ``fit_percent`` (NRMSE fit %) and the simulated output ``y_sim`` (shape ``(N, outputs)``)."""

    fit_percent: tuple[float, ...]
    y_sim: np.ndarray


def validate(
    models: TfModel | TfFit | Sequence[TfModel | TfFit],
    t: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    *,
    offset: str = "initial",
) -> ValidationResult:
    """Simulate each output's model on input ``u`` (sampled at times ``t`` [s]) and compare with ``y``.

    ``y`` is 1-D for one model or ``(N, outputs)`` with one model per column.
    ``offset="initial"`` assumes the record starts at rest at ``(u[0], y[0])``
    and simulates deviations from it; ``"none"`` simulates ``u`` as is from zero.
    The sample period is the median step of ``t``.
    """
    t, u, y = np.asarray(t, dtype=float), np.asarray(u, dtype=float), np.asarray(y, dtype=float)
    single = isinstance(models, (TfModel, TfFit))
    model_list = [models] if single else list(models)
    y2 = y.reshape(len(y), -1) if y.ndim == 1 else y
    if t.ndim != 1 or u.shape != t.shape or len(y2) != len(t):
        raise ValueError(f"t, u and y must have the same number of samples, got {t.shape}, {u.shape}, {y.shape}")
    if y2.shape[1] != len(model_list):
        raise ValueError(f"{len(model_list)} model(s) for {y2.shape[1]} output column(s)")
    if len(t) < 3:
        raise ValueError(f"record of {len(t)} samples is too short to validate")
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise ValueError("t must be strictly increasing")
    period = float(np.median(dt))
    if offset == "initial":
        u0, y0 = u[0], y2[0]
    elif offset == "none":
        u0, y0 = 0.0, np.zeros(y2.shape[1])
    else:
        raise ValueError(f"offset must be 'initial' or 'none', got {offset!r}")
    sims = np.column_stack([simulate(m, u - u0, period) + y0[i] for i, m in enumerate(model_list)])
    fits = tuple(nrmse_fit_percent(y2[:, i], sims[:, i]) for i in range(y2.shape[1]))
    return ValidationResult(fits, sims)
