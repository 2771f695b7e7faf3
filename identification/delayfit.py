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
Every search for τ (≥ 0) starts off that bound (``_search``).
"""

from __future__ import annotations

import numpy as np
from scipy import signal, stats
from scipy.optimize import least_squares, minimize_scalar

from identification.delay import DelayEstimate, require_finite
from identification.frf import broadband_frf
from identification.model import TfModel
from identification.validation import SimulationOverflow, discretize
from rig.errors import IdentificationError

START_COHERENCE = 0.3  # the start model needs only rough poles: accept weakly coherent FRF points
START_OFF_BOUND = 0.5  # the delay's search starts at least this many samples above 0 (``_search``)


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
    frequency-domain fit of the record's broadband FRF). Raises ``IdentificationError``
    for a NaN or infinite sample, a constant input, a record too short for
    ``n_segments`` pieces or a fit that diverged, ``LogError`` (``logid.fit_model``)
    for a start that cannot be found, ``ValueError`` for bad arguments.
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
    std = float(np.std(pieces, ddof=1) / np.sqrt(n_segments))
    half = float(stats.t.ppf(0.5 + confidence / 2, n_segments - 1)) * std
    return DelayEstimate(delay, std, (delay - half, delay + half), confidence, "output-error"), TfModel(tuple(num), tuple(den), delay)
