"""Transport delay of a path with dynamics, to a fraction of a sample: a time-domain output-error fit with free delay.

The model is ``num(s)/den(s) · e^{−sτ}`` driven by the held (ZOH) command and
simulated exactly, fractional τ included (``identification.validation.discretize``),
plus a free initial state and a constant offset, so a record may start
anywhere (mid-transient, at an operating point). Only ``den`` and ``τ`` enter
nonlinearly: for each trial the numerator, the initial-state responses and
the offset are solved by linear least squares (variable projection). The fit
starts from the frequency-domain fit of the record (``logid.fit_model`` on
its broadband FRF). The interval is a batch-means one, as in
``identification.delay.xcorr_delay``: ``den`` and τ are refitted on each of
``n_segments`` pieces (numerator, initial state and offset free in each, as
in the whole fit) and the spread of their τ (Student t) sets the interval.

A delay is not negative: τ ≥ 0 in every fit, each search started off that
bound (``_search``). Near it the pieces' τ are censored at 0 (about half of a
delay-free plant's find 0), which Student t over them does not know: their
interval reached below 0, and narrowed as the pieces piled up at 0. Where the
batch-means interval reaches 0 or any piece sits at the bound (``_censored``),
the interval is the profile's instead: the delays whose sum of squares, ``den``
refitted at each, rises above the whole fit's by at most what an F test
allows, the residuals' autocorrelation in the variance
(``tffit.correlated_covariance``); it reads ``[0, upper]`` ("one-sided") where
0 itself passes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import signal, stats
from scipy.optimize import brentq, least_squares, minimize_scalar

from identification.delay import DelayEstimate, batch_means
from identification.frf import require_finite
from identification.frf import broadband_frf
from identification.model import TfModel
from identification.tffit import correlated_covariance, correlated_dof
from identification.validation import SimulationOverflow, discretize
from rig.errors import IdentificationError

START_COHERENCE = 0.3  # the start model needs only rough poles: accept weakly coherent FRF points
START_OFF_BOUND = 0.5  # the delay's search starts at least this many samples above 0 (``_search``)
PROFILE_XTOL_SAMPLES = 0.01  # the profile interval's ends to a hundredth of a sample
BOUND_SAMPLES = 1e-3  # a piece's delay within this many samples of 0 sits at the bound (a search ends 10⁻⁷ above it)


def _columns(den: np.ndarray, delay_s: float, u: np.ndarray, period_s: float, n_zeros: int) -> np.ndarray:
    """Regressors: one simulated response per numerator power, the free responses of ``den``, a constant."""
    cols, a = [], None
    for j in range(n_zeros + 1):
        num = np.zeros(j + 1)
        num[0] = 1.0
        b, a = discretize(TfModel(tuple(num), tuple(den), delay_s), period_s)
        cols.append(signal.lfilter(b, a, u))
    for j in range(len(den) - 1):
        impulse = np.zeros(len(u))
        impulse[j] = 1.0
        cols.append(signal.lfilter([1.0], a, impulse))
    cols.append(np.ones(len(u)))
    return np.column_stack(cols)


def _diverged(den: np.ndarray, n_samples: int) -> IdentificationError:
    """The refusal of a search that reached poles growing past every float: the record holds no model of this order."""
    poles = ", ".join(f"{p:.4g}" for p in np.roots(den))
    return IdentificationError(f"the output-error fit diverged: the model with poles {poles} rad/s grows past every float over "
                               f"the {n_samples}-sample record (fit a lower order, or a longer or richer excitation)")


def _residual(den: np.ndarray, delay_s: float, u: np.ndarray, y: np.ndarray, period_s: float, n_zeros: int) -> tuple[np.ndarray, np.ndarray]:
    """Output error and the linear coefficients for ``den`` and ``delay_s``; ``IdentificationError`` (``_diverged``)
    when the model's response over the record is not finite, or overflows within one sample already."""
    try:
        x = _columns(den, delay_s, u, period_s, n_zeros)
    except SimulationOverflow:
        raise _diverged(den, len(u)) from None
    if not np.isfinite(x).all():
        raise _diverged(den, len(u))
    beta, *_ = np.linalg.lstsq(x, y, rcond=None)
    return y - x @ beta, beta


def _search(den: np.ndarray, delay_s: float, u: np.ndarray, y: np.ndarray, period_s: float, n_zeros: int) -> tuple[np.ndarray, float]:
    """``den`` and τ ≥ 0 [s] of least output error, searched from ``den`` and ``delay_s``, τ from at least
    ``START_OFF_BOUND`` samples up.

    scipy's trust-region search started on the bound 0 stayed there, and so did the pieces started from its result: of
    6 seeded PRBS records through a delay-free plant, 5 have their optimum at 0.2–0.5 samples, and 4 of those fits,
    started at 0, ended there (started 0.01 samples up or more, each found its optimum). The FRF fit that starts the
    whole record's search may well put τ at 0 (the helicopter's: 3 · 10⁻²⁹ s)."""
    n_poles = len(den) - 1
    p0 = np.concatenate([den[1:], [max(delay_s, START_OFF_BOUND * period_s)]])
    scale = np.concatenate([np.maximum(np.abs(den[1:]), 1e-6), [period_s]])
    lower = np.concatenate([np.full(n_poles, -np.inf), [0.0]])

    def residual(p: np.ndarray) -> np.ndarray:
        return _residual(np.concatenate([[1.0], p[:-1]]), p[-1], u, y, period_s, n_zeros)[0]

    x = least_squares(residual, p0, bounds=(lower, np.inf), x_scale=scale, diff_step=1e-6).x
    return np.concatenate([[1.0], x[:-1]]), float(x[-1])


def _segment_delay(den: np.ndarray, delay_s: float, u: np.ndarray, y: np.ndarray, period_s: float, n_zeros: int) -> float:
    """τ [s] of one piece, refitted jointly with ``den`` from the whole record's ``den`` and ``delay_s``.

    ``den`` is refitted too: with it held at the whole record's estimate, every piece inherits that estimate's error
    (the delay trades off against the poles' phase), which the pieces' spread then cannot show — 95 % intervals
    covered 85 % (300 trials, PRBS through a 2-pole plant). A piece whose own fit diverges keeps ``den`` fixed."""
    try:
        return _search(den, delay_s, u, y, period_s, n_zeros)[1]
    except IdentificationError:
        lo, hi = max(0.0, delay_s - 2 * period_s), delay_s + 2 * period_s
        sol = minimize_scalar(lambda d: float(np.sum(_residual(den, d, u, y, period_s, n_zeros)[0] ** 2)),
                              bounds=(lo, hi), method="bounded", options={"xatol": 1e-4 * period_s})
        return float(sol.x)


def output_error_delay(
    u: np.ndarray,
    y: np.ndarray,
    sample_rate_hz: float,
    order: tuple[int, int],
    *,
    start: TfModel | None = None,
    n_segments: int = 8,
    confidence: float = 0.95,
) -> tuple[DelayEstimate, TfModel]:
    """Delay [s] of ``y`` behind the held command ``u`` (sampled at ``sample_rate_hz``), and the fitted model.

    ``order`` = (zeros, poles). ``start`` is the initial model (default: the
    frequency-domain fit of the record's broadband FRF). The ``confidence``
    interval is ``"batch-means"`` over ``n_segments`` pieces, or near the bound 0
    (``_censored``) the profile's (``"profile"``, ``"one-sided-profile"``: from 0).
    Raises ``IdentificationError`` for a NaN or infinite sample, a constant input, a
    record too short for ``n_segments`` pieces, a fit that diverged or a profile
    that does not rise with the delay, ``LogError`` (``logid.fit_model``) for a
    start that cannot be found, ``ValueError`` for bad arguments.
    """
    u, y = np.asarray(u, dtype=float), np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        raise ValueError(f"u and y must be 1-D of equal length, got {u.shape} and {y.shape}")
    if n_segments < 2:
        raise ValueError("n_segments must be at least 2 for a confidence interval")
    require_finite("input", u)
    require_finite("output", y)
    if np.ptp(u) == 0:
        raise IdentificationError("input is constant: no excitation")
    if len(u) // n_segments < 50:
        raise IdentificationError(f"record of {len(u)} samples is too short for {n_segments} pieces of at least 50 samples")
    n_zeros = order[0]
    period = 1.0 / sample_rate_hz
    if start is None:
        from identification.logid import fit_model  # the FRF fit (logid imports this module's callers)

        fit, _ = fit_model(broadband_frf(u, y, sample_rate_hz), order, fit_delay=True, min_coherence=START_COHERENCE, what="start model")
        start = fit.model
    den, delay = _search(np.concatenate([[1.0], np.asarray(start.den[1:], dtype=float)]), start.delay_s, u, y, period, n_zeros)
    _, beta = _residual(den, delay, u, y, period, n_zeros)
    num = beta[: n_zeros + 1][::-1]
    seg = len(u) // n_segments
    pieces = np.array([_segment_delay(den, delay, u[i * seg:(i + 1) * seg], y[i * seg:(i + 1) * seg], period, n_zeros) for i in range(n_segments)])
    std, half = batch_means(pieces, confidence)
    if _censored(pieces, delay - half, period):
        estimate = _profile_estimate(den, delay, u, y, period, n_zeros, seg, confidence)
    else:
        estimate = DelayEstimate(delay, std, (delay - half, delay + half), confidence, "output-error", "batch-means")
    return estimate, TfModel(tuple(num), tuple(den), delay)


def _censored(pieces: np.ndarray, lower_s: float, period_s: float) -> bool:
    """Whether the bound 0 makes the batch-means interval meaningless: its lower end ``lower_s`` [s] is at or below 0,
    or a piece's delay (``pieces`` [s]) sits within ``BOUND_SAMPLES`` of 0 — censored there, so the pieces' spread
    understates the uncertainty (Student t over them takes them unconstrained)."""
    return lower_s <= 0 or bool(np.any(pieces <= BOUND_SAMPLES * period_s))


def _profile_rss(delay_s: float, den: np.ndarray, u: np.ndarray, y: np.ndarray, period_s: float, n_zeros: int) -> float:
    """Sum of squared output errors [output unit²] with the delay held at ``delay_s`` [s] and ``den`` refitted (from
    ``den``; the numerator, initial state and offset by variable projection in each trial)."""

    def residual(p: np.ndarray) -> np.ndarray:
        return _residual(np.concatenate([[1.0], p]), delay_s, u, y, period_s, n_zeros)[0]

    return float(2 * least_squares(residual, den[1:], x_scale=np.maximum(np.abs(den[1:]), 1e-6), diff_step=1e-6).cost)


def _delay_variance(r: np.ndarray, den: np.ndarray, delay_s: float, u: np.ndarray, y: np.ndarray, period_s: float,
                    n_zeros: int, max_lags: int) -> tuple[float, float, float]:
    """``(variance [s²], curvature [output unit²/s²], dof)`` of the whole record's delay ``delay_s`` [s], whose output
    error is ``r``.

    The Jacobian of the output error over ``den[1:]`` and τ by forward differences (τ's step forward, off the bound),
    of the residual the numerator, initial state and offset are projected out of; its sandwich variance
    (``tffit.correlated_covariance``) over the lags the residuals correlate (``_residual_reach``, at most ``max_lags``);
    ``curvature`` is 1 / (JᵀJ)⁻¹ of τ, the rise of the refitted sum of squares per s² of delay in its quadratic
    approximation, and ``dof`` those of the variance (``tffit.correlated_dof``).
    """
    columns = []
    for i in range(1, len(den)):
        step = 1e-6 * max(abs(den[i]), 1e-6)
        moved = den.copy()
        moved[i] += step
        columns.append((_residual(moved, delay_s, u, y, period_s, n_zeros)[0] - r) / step)
    step = 1e-3 * period_s
    columns.append((_residual(den, delay_s + step, u, y, period_s, n_zeros)[0] - r) / step)
    jac = np.column_stack(columns)
    normal = jac.T @ jac
    lags = _residual_reach(r, max_lags)
    variance = float(correlated_covariance(normal, jac * r[:, None], len(r), lags)[-1, -1])
    return variance, 1.0 / float(np.linalg.pinv(normal)[-1, -1]), correlated_dof(len(r), lags)


def _residual_reach(r: np.ndarray, max_lags: int) -> int:
    """Lags [samples] over which the residuals ``r`` correlate: those before the first at which their sample
    autocorrelation is 0 or below (0 for white residuals half the time), at most ``max_lags``."""
    n = len(r)
    nfft = int(2 ** np.ceil(np.log2(2 * n)))
    spectrum = np.fft.rfft(r - r.mean(), nfft)
    autocorrelation = np.fft.irfft(np.abs(spectrum) ** 2, nfft)[1 : max_lags + 2]
    below = np.flatnonzero(autocorrelation <= 0)
    return int(min(below[0], max_lags)) if len(below) else max_lags


def _profile_estimate(den: np.ndarray, delay_s: float, u: np.ndarray, y: np.ndarray, period_s: float, n_zeros: int,
                      max_lags: int, confidence: float) -> DelayEstimate:
    """The delays [s] whose refitted sum of squares (``_profile_rss``) exceeds the whole fit's by at most
    F(1, dof) × variance × curvature (``_delay_variance``, over at most ``max_lags`` lags): the profile's F test, the
    residuals' correlation in the variance (where it is the quadratic approximation's, the interval is the sandwich
    variance's Student-t one). ``std_s`` is that variance's root.

    The test holds at every delay ≥ 0, at the bound too, where it covers a little more than ``confidence`` (the
    records that put the fit at 0 always cover it); the interval reaches down to 0 where 0 passes it
    (``"one-sided-profile"``) and is ``"profile"`` otherwise. ``IdentificationError`` when the output error does not
    rise with the delay over the record.
    """
    r, _ = _residual(den, delay_s, u, y, period_s, n_zeros)
    variance, curvature, dof = _delay_variance(r, den, delay_s, u, y, period_s, n_zeros, max_lags)
    rss, allowed = float(r @ r), float(stats.f.ppf(confidence, 1, dof)) * variance * curvature

    def excess(d: float) -> float:
        return _profile_rss(d, den, u, y, period_s, n_zeros) - rss - allowed

    tol = PROFILE_XTOL_SAMPLES * period_s
    upper = _crossing_above(excess, delay_s, max(np.sqrt(allowed / curvature), tol), len(u) * period_s, tol)
    std = float(np.sqrt(variance))
    if excess(0.0) <= 0:
        return DelayEstimate(delay_s, std, (0.0, upper), confidence, "output-error", "one-sided-profile")
    return DelayEstimate(delay_s, std, (brentq(excess, 0.0, delay_s, xtol=tol), upper), confidence, "output-error", "profile")


def _crossing_above(excess: Callable[[float], float], start_s: float, step_s: float, limit_s: float, tol_s: float) -> float:
    """The delay [s] above ``start_s`` (where ``excess`` < 0) at which ``excess`` rises through 0: bracketed by steps
    from ``step_s`` doubling (the first, the quadratic approximation's crossing), then to ``tol_s`` (Brent). The
    ``IdentificationError`` of a profile that stays below its threshold for a step past ``limit_s`` (the record)."""
    inside = start_s
    while excess(start_s + step_s) < 0:
        if step_s > limit_s:
            raise IdentificationError("the output error does not rise with the delay over the record: nothing bounds it")
        inside, step_s = start_s + step_s, 2 * step_s
    return float(brentq(excess, inside, start_s + step_s, xtol=tol_s))
