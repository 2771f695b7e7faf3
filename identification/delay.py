"""Pure-delay estimation with confidence intervals: cross-correlation, phase slope, model.

* ``xcorr_delay``: lag of the cross-correlation peak, refined below one sample
  by band-limited (Fourier) interpolation; for two records that differ by a
  delay and a gain (a loopback channel, command vs. measured actuator). On a
  plant with dynamics it measures the lag of the impulse response's peak,
  not the dead time; use ``phase_slope_delay`` with the rational part, or the fit.
* ``phase_slope_delay``: weighted line through the unwrapped phase over the
  coherent band (optionally after dividing out a delay-free model).
* ``model_delay``: the delay of a ``TfFit`` and its standard error.

Each ``DelayEstimate`` says how its interval was found (``interval``); the
output-error fit with free delay (``identification.delayfit``) gives one too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats
from scipy.optimize import minimize_scalar

from identification.frf import Frf, gate, require_finite
from identification.model import TfModel
from identification.tffit import TfFit, correlated_covariance, correlated_dof
from rig.errors import IdentificationError


@dataclass(frozen=True)
class DelayEstimate:
    """``delay_s`` [s] with standard error ``std_s`` and the ``confidence`` interval ``ci_s`` [s].

    ``method`` names the estimator, ``interval`` how ``ci_s`` was found: ``"batch-means"`` (Student t over the
    estimates of ``n_segments`` pieces), ``"student-t"`` (over the fit's own standard error), ``"profile"`` (the delays
    whose refitted output error stays within the threshold, ``identification.delayfit``) or ``"one-sided-profile"``
    (the same, reaching down to the bound 0: ``ci_s`` is ``(0, upper)``, read as "no delay above ``upper`` shows").
    """

    delay_s: float
    std_s: float
    ci_s: tuple[float, float]
    confidence: float
    method: str
    interval: str


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")


def batch_means(pieces: np.ndarray, confidence: float) -> tuple[float, float]:
    """Standard error of the mean of ``pieces`` (one estimate per piece of a record, any unit) and the Student-t
    half-width of its ``confidence`` interval over ``len(pieces) − 1`` degrees of freedom, in that unit."""
    std = float(np.std(pieces, ddof=1) / np.sqrt(len(pieces)))
    return std, float(stats.t.ppf(0.5 + confidence / 2, len(pieces) - 1)) * std


def _peak_lag(u: np.ndarray, y: np.ndarray, max_lag: int) -> float:
    """Sub-sample lag [samples] maximizing the band-limited cross-correlation of ``u`` and ``y``."""
    n = len(u)
    nfft = int(2 ** np.ceil(np.log2(2 * n)))
    cross = np.conj(np.fft.rfft(u - u.mean(), nfft)) * np.fft.rfft(y - y.mean(), nfft)
    corr = np.fft.irfft(cross, nfft)
    lags = np.concatenate([np.arange(0, max_lag + 1), np.arange(-max_lag, 0)])
    values = np.concatenate([corr[: max_lag + 1], corr[nfft - max_lag :]])
    best = lags[int(np.argmax(np.abs(values)))]
    sign = np.sign(values[int(np.argmax(np.abs(values)))])
    omega = 2 * np.pi * np.arange(len(cross)) / nfft
    weight = np.full(len(cross), 2.0)
    weight[0] = 1.0
    weight[-1] = 1.0

    def neg_corr(lag: float) -> float:
        return -sign * float(np.sum(weight * (cross * np.exp(1j * omega * lag)).real))

    sol = minimize_scalar(neg_corr, bounds=(best - 1.0, best + 1.0), method="bounded", options={"xatol": 1e-5})
    return float(sol.x)


DEFAULT_MAX_LAG_S = 1.0  # xcorr_delay's lag range at most, unless given [s]


def default_max_lag_s(n: int, sample_rate_hz: float) -> float:
    """``xcorr_delay``'s lag range [s] for ``n`` samples at ``sample_rate_hz`` unless given: a 40th of the record,
    at most ``DEFAULT_MAX_LAG_S`` (with 8 pieces a range may be at most about a 32nd of the record)."""
    return min(n / sample_rate_hz / 40, DEFAULT_MAX_LAG_S)


def xcorr_delay(
    u: np.ndarray,
    y: np.ndarray,
    sample_rate_hz: float,
    *,
    max_lag_s: float | None = None,
    n_segments: int = 8,
    confidence: float = 0.95,
) -> DelayEstimate:
    """Delay [s] of ``y`` behind ``u`` from the cross-correlation peak, sub-sample.

    Lags up to ``max_lag_s`` either way (default ``default_max_lag_s``).
    The interval is a batch-means one: the record is cut into ``n_segments``
    pieces, each gives an estimate, and their spread (Student t) sets the
    interval around the whole-record estimate. With lags either way a zero delay is no bound, unlike
    ``delayfit.output_error_delay``'s: the pieces of a pair without delay land either side of it (100 seeded
    band-limited pairs of 8000 samples: 49 % of the pieces below 0, 95 % intervals covered 92 %). Raises
    ``IdentificationError`` when a sample is NaN or infinite, a piece is not much longer than the lag range, the input
    is constant, or the correlation peaks at the edge of the lag range (no dead time inside it).
    """
    _check_confidence(confidence)
    u, y = np.asarray(u, dtype=float), np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        raise ValueError(f"u and y must be 1-D of equal length, got {u.shape} and {y.shape}")
    if sample_rate_hz <= 0:
        raise ValueError("sample_rate_hz must be positive")
    require_finite("input", u)
    require_finite("output", y)
    if np.ptp(u) == 0:
        raise IdentificationError("input is constant: no excitation to correlate")
    if n_segments < 2:
        raise ValueError("n_segments must be at least 2 for a confidence interval")
    n = len(u)
    max_lag = int(np.ceil((default_max_lag_s(n, sample_rate_hz) if max_lag_s is None else max_lag_s) * sample_rate_hz))
    seg = n // n_segments
    if max_lag < 1 or seg < 4 * max_lag + 16:
        raise IdentificationError(f"record of {n} samples is too short: each of {n_segments} pieces needs more than {4 * max_lag + 16} samples for lags up to {max_lag}")
    lag = _peak_lag(u, y, max_lag)
    if abs(lag) >= max_lag:  # the correlation still rises at the edge: a slow response's lag, not a dead time
        raise IdentificationError(f"the cross-correlation peaks at the edge of the lag range (±{max_lag / sample_rate_hz:g} s): "
                                  "no dead time inside it")
    pieces = np.array([_peak_lag(u[i * seg : (i + 1) * seg], y[i * seg : (i + 1) * seg], max_lag) for i in range(n_segments)])
    std, half = (x / sample_rate_hz for x in batch_means(pieces, confidence))
    d = lag / sample_rate_hz
    return DelayEstimate(d, std, (d - half, d + half), confidence, "xcorr", "batch-means")


def phase_slope_delay(
    frf: Frf,
    *,
    min_coherence: float = 0.9,
    band_hz: tuple[float, float] | None = None,
    rational: TfModel | None = None,
    confidence: float = 0.95,
) -> DelayEstimate:
    """Delay [s] as minus the slope of the unwrapped phase versus ω over the coherent band.

    Points with coherence below ``min_coherence`` (or outside ``band_hz``)
    are dropped. When ``rational`` is given its delay-free response is divided
    out first, so only the dead time is left; without it the result is the
    group delay of the whole plant over the band. A free intercept absorbs a
    constant phase (sign inversion, an integrator). Points must be dense
    enough for unwrapping (phase step below π between neighbours). Needs at
    least three points; the interval is Student t from the weighted residuals
    (over correlated points as ``fit_tf``: ``correlated_covariance``).
    """
    _check_confidence(confidence)
    sel = gate(frf, min_coherence, band_hz=band_hz)
    if len(sel.freq_hz) < 3:
        raise IdentificationError(f"phase slope needs at least 3 coherent points, got {len(sel.freq_hz)}")
    h = sel.h
    if rational is not None:
        h = h / TfModel(rational.num, rational.den, 0.0).freq_response(sel.freq_hz)
    omega = sel.omega_rad_s
    phase = np.unwrap(np.angle(h))
    sigma = sel.h_std / np.abs(sel.h) / np.sqrt(2.0)  # phase std [rad]: half the relative error power
    w = 1.0 / sigma if np.all(np.isfinite(sigma) & (sigma > 0)) else np.ones_like(omega)
    a = np.column_stack([np.ones_like(omega), -omega]) * w[:, None]
    coef, *_ = np.linalg.lstsq(a, phase * w, rcond=None)
    resid = phase * w - a @ coef
    if sel.correlated_points:
        cov = correlated_covariance(a.T @ a, a * resid[:, None], len(omega), sel.correlated_points)
        dof = correlated_dof(len(omega), sel.correlated_points)
    else:
        dof = len(omega) - 2
        cov = float(resid @ resid) / dof * np.linalg.pinv(a.T @ a)
    std = float(np.sqrt(cov[1, 1]))
    half = float(stats.t.ppf(0.5 + confidence / 2, dof)) * std
    d = float(coef[1])
    return DelayEstimate(d, std, (d - half, d + half), confidence, "phase-slope", "student-t")


def model_delay(fit: TfFit, confidence: float = 0.95) -> DelayEstimate:
    """The fitted delay of ``fit`` [s] with a Student-t interval from its standard error: the fit scaled its covariance
    by the residuals, over ``fit.dof`` degrees of freedom (a stepped sine's 6 points and 4 parameters leave 8, where
    the normal quantile covered 92 %)."""
    _check_confidence(confidence)
    if not fit.delay_fitted:
        raise ValueError("the fit did not estimate the delay (it was fixed)")
    half = float(stats.t.ppf(0.5 + confidence / 2, fit.dof)) * fit.delay_std_s
    d = fit.model.delay_s
    return DelayEstimate(d, fit.delay_std_s, (d - half, d + half), confidence, "model", "student-t")
