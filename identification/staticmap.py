"""Least-squares curve fits for static maps (staircase logs) and parameter schedules.

Forms: seed 003's sinusoid ``a sin(b x + c)`` (eq. 5.25), polynomials
(steady-state lines such as 6.5/6.15 are degree 1), and the shifted power
``c (x − x0)^p + d`` of the schedules (6.8). Every fit returns a ``CurveFit``
with standard errors, residuals, RMSE and R², and is callable on new ``x``.
What the data cannot give (too few points for the form, a NaN or infinite
point, a constant ``x``, exactly linear data for a vertex) is a
``rig.errors.IdentificationError``; a bad argument a plain ``ValueError``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from rig.errors import IdentificationError

_GRID = 400


@dataclass(frozen=True, eq=False)
class CurveFit:
    """A fitted curve ``y = f(x)``.

    ``form`` is ``"sinusoid"`` (coef ``a, b, c``), ``"polynomial"`` (coef in
    descending powers) or ``"shifted_power"`` (coef ``c, x0, d``, exponent
    ``power``). ``coef_std`` are standard errors; ``residuals = y − f(x)``.
    """

    form: str
    coef: tuple[float, ...]
    coef_std: tuple[float, ...]
    residuals: np.ndarray
    rmse: float
    r_squared: float
    power: int = 0

    def __call__(self, x: np.ndarray | float) -> np.ndarray:
        """Evaluate the curve at ``x``."""
        return _evaluate(self.form, np.asarray(self.coef), np.asarray(x, dtype=float), self.power)


def _evaluate(form: str, p: np.ndarray, x: np.ndarray, power: int) -> np.ndarray:
    if form == "sinusoid":
        return p[0] * np.sin(p[1] * x + p[2])
    if form == "polynomial":
        return np.polyval(p, x)
    if form == "shifted_power":
        return p[0] * (x - p[1]) ** power + p[2]
    raise ValueError(f"unknown curve form {form!r}")


def _xy(x: np.ndarray, y: np.ndarray, n_par: int) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x and y must be 1-D of equal length, got {x.shape} and {y.shape}")
    if len(x) <= n_par:
        raise IdentificationError(f"{len(x)} points are too few for {n_par} parameters (need more points than parameters)")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise IdentificationError("x and y must be finite")
    if np.ptp(x) == 0:
        raise IdentificationError("x is constant: the map is not excited")
    return x, y


def _inverse_normal_matrix(jac: np.ndarray) -> np.ndarray:
    """``(JᵀJ)⁻¹`` through the SVD of ``J``, every direction kept: a direction the points barely determine has a huge
    variance (∞ if none), where ``pinv`` dropped it and reported a tiny one (a staircase's sinusoid, where only the
    product a·b is determined: a = 38.047 ± 1.9e-6)."""
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        cov = (vt.T / s**2) @ vt
    return np.where(np.isfinite(cov), cov, np.inf)


def _result(form: str, p: np.ndarray, jac: np.ndarray, x: np.ndarray, y: np.ndarray, power: int = 0) -> CurveFit:
    resid = y - _evaluate(form, p, x, power)
    ssr = float(resid @ resid)
    dof = len(x) - len(p)
    cov = ssr / dof * _inverse_normal_matrix(jac)
    sst = float(np.sum((y - y.mean()) ** 2))
    return CurveFit(
        form=form,
        coef=tuple(float(v) for v in p),
        coef_std=tuple(float(v) for v in np.sqrt(np.clip(np.diag(cov), 0.0, None))),
        residuals=resid,
        rmse=float(np.sqrt(ssr / len(x))),
        r_squared=1.0 - ssr / sst if sst > 0 else float("nan"),
        power=power,
    )


def fit_polynomial(x: np.ndarray, y: np.ndarray, degree: int) -> CurveFit:
    """Least-squares polynomial of ``degree`` (coefficients in descending powers)."""
    if degree < 0:
        raise ValueError("degree must be non-negative")
    x, y = _xy(x, y, degree + 1)
    vander = np.vander(x, degree + 1)
    p, *_ = np.linalg.lstsq(vander, y, rcond=None)
    return _result("polynomial", p, vander, x, y)


def evaluate_fit(form: str, coef: tuple[float, ...] | np.ndarray, x: np.ndarray, y: np.ndarray, *, power: int = 0) -> CurveFit:
    """Score given (e.g. printed) coefficients on data ``(x, y)`` as a ``CurveFit``; standard errors from the local Jacobian."""
    p = np.asarray(coef, dtype=float)
    x, y = _xy(x, y, len(p))
    return _result(form, p, _jacobian(form, p, x, power), x, y, power)


def _jacobian(form: str, p: np.ndarray, x: np.ndarray, power: int) -> np.ndarray:
    if form == "sinusoid":
        arg = p[1] * x + p[2]
        return np.column_stack([np.sin(arg), p[0] * x * np.cos(arg), p[0] * np.cos(arg)])
    if form == "polynomial":
        return np.vander(x, len(p))
    if form == "shifted_power":
        return np.column_stack([(x - p[1]) ** power, -p[0] * power * (x - p[1]) ** (power - 1), np.ones_like(x)])
    raise ValueError(f"unknown curve form {form!r}")


def _refine(form: str, p0: np.ndarray, x: np.ndarray, y: np.ndarray, power: int = 0) -> np.ndarray:
    sol = least_squares(
        lambda p: _evaluate(form, p, x, power) - y,
        p0,
        jac=lambda p: _jacobian(form, p, x, power),
        method="lm",
        xtol=1e-14,
        ftol=1e-14,
    )
    return sol.x


def fit_sinusoid(x: np.ndarray, y: np.ndarray, *, max_cycles: float | None = None) -> CurveFit:
    """Seed 003 (5.25) form ``y = a sin(b x + c)`` (no offset) by nonlinear least squares.

    The initial guess scans ``b`` on a log grid from 0.01 cycle up to
    ``max_cycles`` (default: half the number of points) over the ``x`` range,
    solving ``a, c`` linearly for each; then all three are refined. The
    result is canonical: ``b > 0`` and ``c`` in ``(−π/2, π/2]`` (``a`` carries the sign).
    """
    x, y = _xy(x, y, 3)
    span = float(np.ptp(x))
    cycles = len(x) / 2 if max_cycles is None else float(max_cycles)
    best = None
    for b in np.geomspace(2 * np.pi * 0.01 / span, 2 * np.pi * cycles / span, _GRID):
        basis = np.column_stack([np.sin(b * x), np.cos(b * x)])
        (s, c), *_ = np.linalg.lstsq(basis, y, rcond=None)
        ssr = float(np.sum((basis @ [s, c] - y) ** 2))
        if best is None or ssr < best[0]:
            best = (ssr, np.array([np.hypot(s, c), b, np.arctan2(c, s)]))
    p = _refine("sinusoid", best[1], x, y)
    a, b, c = p
    if b < 0:
        a, b, c = -a, -b, -c
    c = (c + np.pi / 2) % (2 * np.pi) - np.pi / 2  # now in [−π/2, 3π/2)
    if c > np.pi / 2:
        a, c = -a, c - np.pi
    p = np.array([a, b, c])
    return _result("sinusoid", p, _jacobian("sinusoid", p, x, 0), x, y)


def fit_shifted_power(x: np.ndarray, y: np.ndarray, power: int) -> CurveFit:
    """``y = c (x − x0)^power + d`` (seed 003 schedules 6.8) by nonlinear least squares.

    ``power`` ≥ 2 (for 1 the shift and offset are not separable: use
    ``fit_polynomial(x, y, 1)``). For 2 the vertex form of the least-squares
    quadratic is exact; otherwise the initial guess scans ``x0`` over eleven
    times the data range, solving ``c, d`` linearly for each, then refines.
    """
    if int(power) != power or power < 2:
        raise ValueError(f"power must be an integer >= 2, got {power}")
    power = int(power)
    x, y = _xy(x, y, 3)
    if power == 2:  # a quadratic in vertex form: the linear fit is the global optimum
        a2, a1, a0 = fit_polynomial(x, y, 2).coef
        if abs(a2) * np.ptp(x) ** 2 <= 1e-9 * np.ptp(y):  # the curvature moves no point past rounding
            raise IdentificationError("data are exactly linear: the quadratic's vertex is at infinity")
        p = np.array([a2, -a1 / (2 * a2), a0 - a1**2 / (4 * a2)])
        return _result("shifted_power", p, _jacobian("shifted_power", p, x, power), x, y, power)
    span = float(np.ptp(x))
    best = None
    for x0 in np.linspace(x.min() - 5 * span, x.max() + 5 * span, _GRID):
        basis = np.column_stack([(x - x0) ** power, np.ones_like(x)])
        (c, d), *_ = np.linalg.lstsq(basis, y, rcond=None)
        ssr = float(np.sum((basis @ [c, d] - y) ** 2))
        if best is None or ssr < best[0]:
            best = (ssr, np.array([c, x0, d]))
    p = _refine("shifted_power", best[1], x, y, power)
    return _result("shifted_power", p, _jacobian("shifted_power", p, x, power), x, y, power)
