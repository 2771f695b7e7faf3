"""Fit a continuous-time transfer function with pure delay to a measured FRF.

Weighted nonlinear least squares on the complex response,
``min Σ w² |num(jω)/den(jω) e^{−jωτ} − h|²`` with ``w = 1/h_std`` by default.
The initial guess comes from Sanathanan–Koerner iterations (linear least
squares, reweighted by the previous denominator) on a grid of delays; the
refinement (scipy ``least_squares``) frees all coefficients and the delay.
Frequencies are normalized by their geometric mean for conditioning.
Standard errors come from the Jacobian at the optimum, scaled by the residual
variance; where the FRF's points have correlated errors (neighbouring Welch
bins share data) from the residuals' own covariance over those neighbours
(``correlated_covariance``), over fewer independent values than points.
``select_order`` picks orders by the Bayesian information criterion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from identification.frf import Frf
from identification.model import SecondOrder, TfModel
from rig.errors import IdentificationError

_SK_ITERATIONS = 8


@dataclass(frozen=True, eq=False)
class TfFit:
    """A fitted ``TfModel`` with its uncertainty.

    ``num_std``/``den_std`` are standard errors of the coefficients (``den[0]``
    is fixed at 1, std 0); ``delay_std_s`` [s] (0 when the delay was fixed);
    ``covariance`` is over ``(num..., den[1:]..., delay_s if fitted)``.
    ``cost`` is the weighted sum of squared residuals over ``n_points``
    complex points, ``bic`` the information criterion used by
    ``select_order``, ``fit_percent`` = ``100 (1 − ‖w(ĥ−h)‖/‖w h‖)``;
    ``dof`` the degrees of freedom of the residual variance the covariance is
    scaled by (for a Student-t interval): independent real values less parameters.
    """

    model: TfModel
    n_poles: int
    n_zeros: int
    num_std: tuple[float, ...]
    den_std: tuple[float, ...]
    delay_std_s: float
    covariance: np.ndarray
    cost: float
    n_points: int
    bic: float
    fit_percent: float
    delay_fitted: bool
    dof: float

    @property
    def stable(self) -> bool:
        """True when every pole has a negative real part."""
        return bool(np.all(self.model.poles.real < 0))

    @property
    def second_order(self) -> SecondOrder | None:
        """Seed 003's (k, ωn, ρ) with standard errors, for a 2-pole, 0-zero fit with ``a2 > 0``; else None."""
        if (self.n_poles, self.n_zeros) != (2, 0) or self.model.den[2] <= 0:
            return None
        # parameter order: b, a1, a2 → reorder to (a1, a2, b)
        idx = [1, 2, 0]
        cov = self.covariance[np.ix_(idx, idx)]
        return SecondOrder.from_coefficients(self.model.den[1], self.model.den[2], self.model.num[0], cov)


def _weights(frf: Frf, weights: np.ndarray | None) -> np.ndarray:
    if weights is None:
        floor = 1e-6 * np.abs(frf.h)
        with np.errstate(divide="ignore"):
            w = np.where(np.isfinite(frf.h_std), 1.0 / np.sqrt(frf.h_std**2 + floor**2), 0.0)
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != frf.h.shape or np.any(w < 0) or not np.all(np.isfinite(w)):
            raise ValueError("weights must be finite, non-negative and one per frequency point")
    if np.count_nonzero(w) == 0:
        raise IdentificationError("every frequency point has zero weight (no coherent data)")
    return w


def correlated_covariance(normal: np.ndarray, scores: np.ndarray, n_res: int, lags: int) -> np.ndarray:
    """Covariance of least-squares parameters whose points' errors correlate up to ``lags`` points apart.

    ``normal`` is JᵀJ, ``scores`` one row per point, Jₖᵀrₖ (its Jacobian rows times its residuals). The sandwich
    (JᵀJ)⁻¹ M (JᵀJ)⁻¹ with M = Σ_{|m| ≤ lags} Σₖ gₖ gₖ₊ₘᵀ (Newey–West truncated at the known reach, ×
    n_res / (n_res − parameters)) holds whatever the errors' size and correlation within that reach: a Welch
    estimate's noise correlates positively with its neighbours' (the fit treating the points as independent reported
    delays 1.4× too narrow), its leakage error (a segment's transient, which dominates where the plant's response is
    large) negatively, which a single correlation length cannot describe. M's negative eigenvalues (a truncated sum
    need not be positive) are set to 0.
    """
    n = len(scores)
    m = scores.T @ scores
    for lag in range(1, min(lags, n - 1) + 1):
        cross = scores[:-lag].T @ scores[lag:]
        m += cross + cross.T
    values, vectors = np.linalg.eigh(m)
    m = (vectors * np.clip(values, 0.0, None)) @ vectors.T
    bread = np.linalg.pinv(normal)
    return bread @ m @ bread * n_res / max(n_res - len(normal), 1)


def correlated_dof(n_points: int, lags: int) -> float:
    """Degrees of freedom of ``correlated_covariance`` over ``n_points`` scores: a truncated sum of 2 lags + 1
    autocovariances estimates the long-run variance with relative variance 2 (2 lags + 1) / n (Andrews 1991), that of
    a χ² over n / (2 lags + 1) degrees of freedom."""
    return max(n_points / (2 * lags + 1), 1.0)


def _sk(x: np.ndarray, hc: np.ndarray, w: np.ndarray, n: int, m: int) -> np.ndarray:
    """Sanathanan–Koerner estimate of scaled ``[b_m..b_0, a_{n-1}..a_0]`` for ``hc(s')``, ``s' = jx``."""
    s = 1j * x
    num_pow = s[:, None] ** np.arange(m, -1, -1)
    den_pow = s[:, None] ** np.arange(n - 1, -1, -1)
    rhs_full = hc * s**n
    d_prev = np.ones_like(s)
    theta = np.zeros(m + 1 + n)
    for _ in range(_SK_ITERATIONS):
        scale = (w / np.abs(d_prev))[:, None]
        a = np.hstack([num_pow, -hc[:, None] * den_pow]) * scale
        rhs = rhs_full * scale[:, 0]
        theta, *_ = np.linalg.lstsq(np.vstack([a.real, a.imag]), np.concatenate([rhs.real, rhs.imag]), rcond=None)
        d_prev = s**n + den_pow @ theta[m + 1:]
    return theta


def _model_response(theta: np.ndarray, x: np.ndarray, n: int, m: int) -> np.ndarray:
    s = 1j * x
    num = np.polyval(theta[: m + 1], s)
    den = np.polyval(np.concatenate([[1.0], theta[m + 1 : m + 1 + n]]), s)
    return num / den


def fit_tf(
    frf: Frf,
    n_poles: int,
    n_zeros: int = 0,
    *,
    delay: float | str = "fit",
    max_delay_s: float | None = None,
    weights: np.ndarray | None = None,
) -> TfFit:
    """Fit ``num(s)/den(s) e^{−sτ}`` with ``n_poles`` poles and ``n_zeros`` zeros to ``frf``.

    ``delay="fit"`` estimates τ ≥ 0 [s] (searched up to ``max_delay_s``,
    default ``20/ω_max``, a grid then joint refinement); a number fixes τ [s].
    ``weights`` (one per point) override the default ``1/h_std``. Needs more
    real data (2 per point) than parameters; raises ``IdentificationError`` otherwise.
    """
    if n_poles < 1 or n_zeros < 0 or n_zeros > n_poles:
        raise ValueError(f"need n_poles >= 1 and 0 <= n_zeros <= n_poles, got {n_poles}, {n_zeros}")
    fit_delay = delay == "fit"
    if not fit_delay and (isinstance(delay, str) or not np.isfinite(delay) or delay < 0):
        raise ValueError(f"delay must be 'fit' or a non-negative number of seconds, got {delay!r}")
    w = _weights(frf, weights)
    used = w > 0
    n_par = n_poles + n_zeros + 1 + int(fit_delay)
    if 2 * int(used.sum()) <= n_par:
        raise IdentificationError(f"{int(used.sum())} weighted frequency points are too few for {n_par} parameters")
    omega = frf.omega_rad_s[used]
    h, w = frf.h[used], w[used]
    w0 = float(np.exp(np.mean(np.log(omega))))
    x = omega / w0

    def sk_at(tau_s: float) -> tuple[np.ndarray, float]:
        theta = _sk(x, h * np.exp(1j * omega * tau_s), w, n_poles, n_zeros)
        resid = w * (_model_response(theta, x, n_poles, n_zeros) * np.exp(-1j * omega * tau_s) - h)
        return theta, float(np.sum(np.abs(resid) ** 2))

    if fit_delay:
        tau_max = 20.0 / omega.max() if max_delay_s is None else float(max_delay_s)
        if tau_max < 0:
            raise ValueError("max_delay_s must be non-negative")
        grid = np.linspace(0.0, tau_max, max(2, int(np.ceil(tau_max * omega.max() / 0.25)) + 1))
        tau0 = min(grid, key=lambda tau: sk_at(tau)[1])
    else:
        tau0 = float(delay)
    theta0, _ = sk_at(tau0)

    def residual(p: np.ndarray) -> np.ndarray:
        tau = p[-1] / w0 if fit_delay else tau0
        r = w * (_model_response(p, x, n_poles, n_zeros) * np.exp(-1j * omega * tau) - h)
        return np.concatenate([r.real, r.imag])

    def jacobian(p: np.ndarray) -> np.ndarray:
        s = 1j * x
        tau = p[-1] / w0 if fit_delay else tau0
        num = np.polyval(p[: n_zeros + 1], s)
        den = np.polyval(np.concatenate([[1.0], p[n_zeros + 1 : n_zeros + 1 + n_poles]]), s)
        e = np.exp(-1j * omega * tau)
        g = num / den * e
        cols = [s ** (n_zeros - i) * e / den for i in range(n_zeros + 1)]
        cols += [-g * s ** (n_poles - 1 - i) / den for i in range(n_poles)]
        if fit_delay:
            cols.append(-1j * x * g)
        j = np.column_stack(cols) * w[:, None]
        return np.vstack([j.real, j.imag])

    p0 = np.concatenate([theta0, [tau0 * w0]]) if fit_delay else theta0
    lower = np.full(len(p0), -np.inf)
    if fit_delay:
        lower[-1] = 0.0
    sol = least_squares(residual, p0, jac=jacobian, bounds=(lower, np.inf), method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
    p = sol.x
    ssr = float(2 * sol.cost)
    n_res = 2 * len(h)
    jac = jacobian(p)
    if frf.correlated_points:
        r, n = residual(p), len(h)
        scores = jac[:n] * r[:n, None] + jac[n:] * r[n:, None]
        cov_scaled = correlated_covariance(jac.T @ jac, scores, n_res, frf.correlated_points)
        dof = correlated_dof(n, frf.correlated_points)
    else:
        dof = max(n_res - len(p), 1)
        cov_scaled = (ssr / dof) * np.linalg.pinv(jac.T @ jac)
    # unscale: coefficient of s^j (in num or den) is its scaled value times w0^(n−j); τ = τ'/w0
    scale = np.concatenate([
        w0 ** (n_poles - np.arange(n_zeros, -1, -1)),
        w0 ** (n_poles - np.arange(n_poles - 1, -1, -1)),
        [1.0 / w0] if fit_delay else [],
    ])
    values = p * scale
    cov = cov_scaled * np.outer(scale, scale)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    tau = values[-1] if fit_delay else tau0
    model = TfModel(tuple(values[: n_zeros + 1]), (1.0, *values[n_zeros + 1 : n_zeros + 1 + n_poles]), tau)
    rel = np.sqrt(ssr / float(np.sum((w * np.abs(h)) ** 2)))
    return TfFit(
        model=model,
        n_poles=n_poles,
        n_zeros=n_zeros,
        num_std=tuple(std[: n_zeros + 1]),
        den_std=(0.0, *std[n_zeros + 1 : n_zeros + 1 + n_poles]),
        delay_std_s=float(std[-1]) if fit_delay else 0.0,
        covariance=cov,
        cost=ssr,
        n_points=len(h),
        bic=float(n_res * np.log(max(ssr, 1e-300) / n_res) + len(p) * np.log(n_res)),
        fit_percent=float(100 * (1 - rel)),
        delay_fitted=fit_delay,
        dof=dof,
    )


@dataclass(frozen=True, eq=False)
class OrderSelection:
    """``best`` fit and every candidate tried, as ``(n_poles, n_zeros, bic, stable)`` rows."""

    best: TfFit
    candidates: tuple[tuple[int, int, float, bool], ...]


def select_order(
    frf: Frf,
    *,
    max_poles: int = 4,
    delay: float | str = "fit",
    max_delay_s: float | None = None,
    weights: np.ndarray | None = None,
    horizon_s: float | None = None,
) -> OrderSelection:
    """Fit every strictly proper order up to ``max_poles`` and keep the lowest BIC among stable fits.

    Stable means every pole in the left half-plane, or with ``horizon_s`` [s] (the record a fit is validated on) no
    pole that grows e-fold within it (``TfModel.unstable_poles``): a fitted integrator lands on either side of 0, and
    a record that long cannot tell the two apart. Falls back to the lowest BIC overall when no candidate is stable.
    Other arguments as ``fit_tf``; candidates with too few points are skipped. The candidates' ``stable`` is the
    strict left-half-plane one either way.
    """
    if max_poles < 1:
        raise ValueError("max_poles must be at least 1")
    fits: list[TfFit] = []
    for n in range(1, max_poles + 1):
        for m in range(n):
            if 2 * np.count_nonzero(_weights(frf, weights)) <= n + m + 1 + int(delay == "fit"):
                continue
            fits.append(fit_tf(frf, n, m, delay=delay, max_delay_s=max_delay_s, weights=weights))
    if not fits:
        raise IdentificationError("too few frequency points for any model order")
    stable = [f for f in fits if (f.stable if horizon_s is None else not f.model.unstable_poles(horizon_s))]
    best = min(stable or fits, key=lambda f: f.bic)
    return OrderSelection(best, tuple((f.n_poles, f.n_zeros, f.bic, f.stable) for f in fits))
