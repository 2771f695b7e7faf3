"""Frequency-response estimation: stepped sine, broadband H1/H2 with coherence, closed loop.

Every estimator returns an ``Frf``: frequencies [Hz], the complex response
``h`` (output unit per input unit), a coherence in [0, 1] per point and
``h_std``, the standard deviation of the complex estimation error
(``sqrt(E|ĥ − h|²)``), which the transfer-function fit uses as weights, and
``correlated_points``, how far apart points' errors still correlate (a Welch
estimate's neighbouring bins share data), which the fit and the phase slope
take their intervals' covariance over.

The rig logs the *command* it held between samples (zero-order hold). With
``input_hold="zoh"`` (default) the estimators divide out the hold's response
``(1 − e^{−jωT})/(jωT)`` so that the result is the continuous plant seen by
the held signal: without it, a fit would report the hold's half-sample lag
as extra delay.

What the data cannot give (no excitation, no coherent point, a window too short)
raises ``rig.errors.IdentificationError`` (a ``ValueError``); bad arguments, a
plain ``ValueError``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy import signal

from identification.sinestream import demodulate, sine_fit
from rig.errors import IdentificationError


COHERENCE_ROUNDING = 1e-9  # an estimated coherence may pass 1 by rounding, no more


@dataclass(frozen=True, eq=False)
class Frf:
    """A measured frequency response.

    ``freq_hz`` [Hz], ascending; ``h`` complex, output/input units;
    ``coherence`` in [0, 1]; ``h_std`` std of the complex error of ``h``;
    ``method`` names the estimator; ``correlated_points``, how many points on
    either side of one have errors correlated with its own: 0 for independent
    points (stepped sine, multisine lines), 2 for ``broadband_frf``'s Welch bins.
    """

    freq_hz: np.ndarray
    h: np.ndarray
    coherence: np.ndarray
    h_std: np.ndarray
    method: str
    correlated_points: int = 0

    def __post_init__(self) -> None:
        arrays = {}
        for name, dtype in (("freq_hz", float), ("h", complex), ("coherence", float), ("h_std", float)):
            value = np.array(getattr(self, name), dtype=dtype).reshape(-1)
            value.setflags(write=False)
            arrays[name] = value
            object.__setattr__(self, name, value)
        n = len(arrays["freq_hz"])
        if n == 0:
            raise ValueError("an Frf needs at least one frequency point")
        if any(len(a) != n for a in arrays.values()):
            raise ValueError("freq_hz, h, coherence and h_std must have the same length")
        if not (np.all(arrays["freq_hz"] > 0) and np.all(np.diff(arrays["freq_hz"]) > 0)):  # (NaN fails both)
            raise ValueError("freq_hz must be positive and strictly ascending")
        if not np.all((arrays["coherence"] >= 0) & (arrays["coherence"] <= 1 + COHERENCE_ROUNDING)):
            raise ValueError("coherence must lie in [0, 1]")
        if np.any(arrays["h_std"] < 0):
            raise ValueError("h_std must be >= 0")
        if self.correlated_points < 0:
            raise ValueError(f"correlated_points must be non-negative, got {self.correlated_points}")

    @property
    def omega_rad_s(self) -> np.ndarray:
        """Angular frequencies [rad/s]."""
        return 2.0 * np.pi * self.freq_hz

    def select(self, mask: np.ndarray) -> Frf:
        """The points where boolean ``mask`` is true."""
        mask = np.asarray(mask, dtype=bool)
        if not mask.any():
            raise IdentificationError("selection leaves no frequency point")
        return replace(self, freq_hz=self.freq_hz[mask], h=self.h[mask], coherence=self.coherence[mask], h_std=self.h_std[mask])


def gate(frf: Frf, min_coherence: float = 0.8, *, band_hz: tuple[float, float] | None = None) -> Frf:
    """Keep the points with coherence ≥ ``min_coherence`` (and inside ``band_hz`` [Hz] if given)."""
    if not 0.0 <= min_coherence <= 1.0:
        raise ValueError(f"min_coherence must be in [0, 1], got {min_coherence}")
    mask = frf.coherence >= min_coherence
    if band_hz is not None:
        mask &= (frf.freq_hz >= band_hz[0]) & (frf.freq_hz <= band_hz[1])
    if not mask.any():
        raise IdentificationError(f"no frequency point has coherence >= {min_coherence} (max {frf.coherence.max():.6g})" + (f" in {band_hz} Hz" if band_hz else ""))
    return frf.select(mask)


def hold_response(freq_hz: np.ndarray, sample_period_s: float) -> np.ndarray:
    """Frequency response of a zero-order hold of period ``sample_period_s`` [s] (unit DC gain)."""
    x = 2j * np.pi * np.asarray(freq_hz, dtype=float) * sample_period_s
    small = np.abs(x) < 1e-8
    return np.where(small, 1.0 - x / 2, (1.0 - np.exp(-x)) / np.where(small, 1.0, x))


def _hold_correction(freq_hz: np.ndarray, input_hold: str, sample_period_s: float) -> np.ndarray:
    if input_hold == "zoh":
        return hold_response(freq_hz, sample_period_s)
    if input_hold == "none":
        return np.ones(len(freq_hz), dtype=complex)
    raise ValueError(f"input_hold must be 'zoh' or 'none', got {input_hold!r}")


def _sample_period(t: np.ndarray) -> float:
    dt = np.diff(t)
    if len(dt) == 0 or np.any(dt <= 0):
        raise ValueError("t must be strictly increasing with at least two samples")
    return float(np.median(dt))


@dataclass(frozen=True)
class SineSegment:
    """One dwell of a stepped-sine sweep: excitation at ``freq_hz`` [Hz] from ``t_start_s`` to ``t_stop_s`` [s]."""

    freq_hz: float
    t_start_s: float
    t_stop_s: float


def require_finite(name: str, x: np.ndarray) -> None:
    """``IdentificationError`` when the samples ``x`` of the signal ``name`` hold a NaN or an infinity (a NaN reading,
    a value the log lacks): a spectrum, a correlation or a fit over them gives no estimate, or a meaningless one."""
    bad = int(np.count_nonzero(~np.isfinite(x)))
    if bad:
        raise IdentificationError(f"the {name} has {bad} NaN or infinite samples of {len(x)}")


def _require_record(**signals: np.ndarray) -> None:
    """``require_finite`` for each of ``signals`` by name, and ``ValueError`` for an empty record."""
    for name, x in signals.items():
        if not len(x):
            raise ValueError(f"{name} is empty: no record to estimate from")
        require_finite(name, x)


def stepped_sine_frf(
    t: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    segments: Sequence[SineSegment | tuple[float, float, float]],
    *,
    settle_s: float = 0.0,
    settle_periods: float = 0.0,
    input_hold: str = "zoh",
    min_input_snr: float = 10.0,
) -> Frf:
    """FRF of a stepped-sine sweep, one point per segment.

    ``t`` [s], ``u``, ``y``: the record. Each segment's first
    ``max(settle_s, settle_periods / freq_hz)`` seconds are discarded as
    transient, then the longest whole number of periods that fits is
    demodulated. Coherence is the fraction of the output's variance explained
    by the sinusoid at the excitation frequency (1 for a noise-free linear
    plant; harmonics, drift and noise lower it). Raises ``IdentificationError`` when a
    segment holds less than one period after settling, or when the input's
    amplitude at the frequency is below ``min_input_snr`` times its residual.
    """
    t, u, y = (np.asarray(a, dtype=float) for a in (t, u, y))
    if not (t.shape == u.shape == y.shape and t.ndim == 1):
        raise ValueError(f"t, u, y must be 1-D of equal length, got {t.shape}, {u.shape}, {y.shape}")
    _require_record(time=t, input=u, output=y)
    if settle_s < 0 or settle_periods < 0:
        raise ValueError("settle_s and settle_periods must be non-negative")
    period = _sample_period(t)
    freqs, hs, coh, std = [], [], [], []
    for seg in sorted((SineSegment(*s) if not isinstance(s, SineSegment) else s for s in segments), key=lambda s: s.freq_hz):
        if seg.freq_hz <= 0:
            raise IdentificationError(f"segment frequency must be positive, got {seg.freq_hz} Hz")
        t0 = seg.t_start_s + max(settle_s, settle_periods / seg.freq_hz)
        n_periods = np.floor((seg.t_stop_s - t0) * seg.freq_hz + 1e-9)
        if n_periods < 1:
            raise IdentificationError(f"segment at {seg.freq_hz} Hz: less than one whole period left after settling ({seg.t_stop_s - t0:.4g} s)")
        inside = (t >= t0 - 1e-12) & (t < t0 + n_periods / seg.freq_hz - 1e-9)
        n = int(inside.sum())
        if n < 4:
            raise IdentificationError(f"segment at {seg.freq_hz} Hz: only {n} samples in {n_periods:.0f} whole periods")
        fu = sine_fit(t[inside], u[inside], seg.freq_hz)
        fy = sine_fit(t[inside], y[inside], seg.freq_hz)
        if abs(fu.amplitude) <= min_input_snr * fu.residual_std * np.sqrt(4.0 / n) or abs(fu.amplitude) == 0:
            raise IdentificationError(f"no excitation at {seg.freq_hz} Hz: input amplitude {abs(fu.amplitude):.3g} is not above its noise")
        point = demodulate(t[inside], u[inside], y[inside], seg.freq_hz)
        freqs.append(seg.freq_hz)
        hs.append(point.h)
        power = abs(fy.amplitude) ** 2 / 2
        coh.append(power / (power + fy.residual_std**2) if power > 0 else 0.0)
        # each LS sinusoid coefficient has variance 2σ²/N, so E|Δc|² = 4σ²/N
        std.append(np.sqrt(4.0 * (fy.residual_std**2 + abs(point.h) ** 2 * fu.residual_std**2) / n) / abs(fu.amplitude))
    if not freqs:
        raise IdentificationError("no segments given")
    if len(set(freqs)) != len(freqs):
        raise IdentificationError("two segments share one frequency; merge them or drop one")
    freqs_a = np.array(freqs)
    corr = _hold_correction(freqs_a, input_hold, period)
    return Frf(freqs_a, np.array(hs) / corr, np.array(coh), np.array(std) / np.abs(corr), "stepped-sine")


def _welch_setup(n: int, sample_rate_hz: float, nperseg: int | None, noverlap: int | None) -> tuple[int, int]:
    if sample_rate_hz <= 0:
        raise ValueError("sample_rate_hz must be positive")
    if nperseg is None:
        nperseg = min(n, max(256, int(2 ** np.floor(np.log2(max(n // 8, 1))))))
    if nperseg < 16 or nperseg > n:
        raise IdentificationError(f"record of {n} samples is too short for segments of {nperseg} samples (need at least 16 and at most the record)")
    if noverlap is None:
        noverlap = nperseg // 2
    return nperseg, noverlap


def _band(f: np.ndarray, sample_rate_hz: float, max_freq_hz: float | None) -> np.ndarray:
    """Bins up to ``max_freq_hz`` (default a tenth of the rate) that ``_unsmoothed`` can correct: from the second bin
    on (the first's neighbour, DC, is the detrended mean) and below the last (it has no upper neighbour)."""
    top = 0.1 * sample_rate_hz if max_freq_hz is None else float(max_freq_hz)
    inner = np.arange(len(f)) < len(f) - 1
    keep = (f >= 2 * f[1]) & (f <= top) & inner if len(f) > 1 else np.zeros(len(f), dtype=bool)
    if not keep.any():
        raise IdentificationError(f"no frequency bin between the second and max_freq_hz = {top} Hz; use longer segments")
    return keep


def _n_segments(n: int, nperseg: int, noverlap: int) -> int:
    return max(1, (n - noverlap) // (nperseg - noverlap))


def _spectra(a: np.ndarray, b: np.ndarray, fs: float, nperseg: int, noverlap: int) -> tuple[np.ndarray, np.ndarray]:
    f, p = signal.csd(a, b, fs=fs, window="hann", nperseg=nperseg, noverlap=noverlap, detrend="constant")
    return f, p


# The periodic Hann window's DFT is (−X[k−1] + 2 X[k] − X[k+1]) / 4 of the unwindowed one, so a Welch spectrum is
# the true one smoothed over adjacent bins with weights (1, 4, 1) / 6: an estimate ĥ = Ŝ_uy / Ŝ_uu of a plant under a
# locally flat input spectrum is h + Δ²h / 6 (Δ² the second difference over bins), a bias that does not average
# out (noise-free PRBS through 400 / (s² + 28 s + 400) with segments of 4096 samples: a2 401.6 ± 0.2 over 30 records).
# Subtracting the measured second difference, (−ĥ[k−1] + 8 ĥ[k] − ĥ[k+1]) / 6, leaves a bias of fourth order.
_UNSMOOTH = np.array([-1.0, 8.0, -1.0]) / 6.0


def _error_covariance(nperseg: int, noverlap: int, n_segments: int) -> np.ndarray:
    """Covariance of a Welch-averaged estimate's error at bins k and k + m, for m = 0 … nperseg − 1 (circular in m),
    in units of one segment's error variance over ``n_segments``.

    Under locally white input and noise, segment i's error at bin k is U_i(k)* N_i(k) / S_uu. Segments i and i + s
    overlap where the window products w(n) w(n + s·step) are non-zero (step = nperseg − noverlap); the DFT of that
    product over Σ w² is the correlation ρ_s(m) of U (and of N) between bin k of one and bin k + m of the other, so
    the errors' correlation is |ρ_s(m)|², summed over the (n_segments − |s|) pairs of each shift. At m = 0 this is
    Welch's overlap correction: for Hann with 50 % overlap, 1 + 2 (1/6)² (1 − 1/K), the standard equivalent degrees of
    freedom 36 K² / (19 K − 1); over all m (Parseval) it sums to 2 for that window: 50 % overlap and Hann's 1.5-bin
    noise bandwidth give twice as many bins × segments as independent values. Once ``_unsmoothed``, the errors'
    correlation is 0.27 one bin apart, −0.07 two apart and below 0.2 % further (``correlated_points`` = 2).
    """
    w = signal.get_window("hann", nperseg)
    step = nperseg - noverlap
    cov = np.zeros(nperseg)
    for s in range(min(n_segments - 1, (nperseg - 1) // step) + 1):
        product = np.zeros(nperseg)
        product[: nperseg - s * step] = w[: nperseg - s * step] * w[s * step :]
        pairs = (n_segments - s) / n_segments * (1 if s == 0 else 2)
        cov += pairs * np.abs(np.fft.fft(product) / np.sum(w**2)) ** 2
    return cov


@dataclass(frozen=True)
class _WelchErrors:
    """``correlation`` of the Welch estimate's errors at lags 0, 1, 2 bins; ``averages``, the number of independent
    segments its variance equals (Welch's equivalent averages); ``correlated_points`` (see ``Frf``) of the estimate
    once ``_unsmoothed``."""

    correlation: np.ndarray
    averages: float
    correlated_points: int


_NEGLIGIBLE_CORRELATION = 0.01  # errors correlated less than this count as uncorrelated (correlated_points)


def _welch_errors(nperseg: int, noverlap: int, n_segments: int) -> _WelchErrors:
    """The error statistics of ``_unsmoothed`` estimates from ``n_segments`` Welch segments (``_error_covariance``)."""
    cov = _error_covariance(nperseg, noverlap, n_segments)
    pair = np.subtract.outer(np.arange(3), np.arange(3))
    unsmoothed = np.array([_UNSMOOTH @ cov[(pair + m) % nperseg] @ _UNSMOOTH for m in range(nperseg // 2)])
    reach = int(np.flatnonzero(np.abs(unsmoothed) >= _NEGLIGIBLE_CORRELATION * unsmoothed[0]).max())
    return _WelchErrors(cov[:3] / cov[0], n_segments / float(cov[0]), reach)


def _unsmoothed(h: np.ndarray, h_std: np.ndarray, correlation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``_UNSMOOTH`` applied to the Welch estimate ``h`` (all bins), and the std of each result from the bins' ``h_std``
    and their error ``correlation`` at lags 0, 1, 2; the first and last bin (no neighbour) are left as they are."""
    hc, std = h.copy(), h_std.copy()
    hc[1:-1] = _UNSMOOTH[0] * (h[:-2] + h[2:]) + _UNSMOOTH[1] * h[1:-1]
    s = [h_std[:-2], h_std[1:-1], h_std[2:]]
    with np.errstate(invalid="ignore"):  # an infinite neighbour's std (no coherence) gives an infinite one: 0 · ∞ is not
        var = sum(_UNSMOOTH[i] * _UNSMOOTH[j] * correlation[abs(i - j)] * s[i] * s[j] for i in range(3) for j in range(3))
    std[1:-1] = np.where(np.isfinite(s[0] * s[1] * s[2]), np.sqrt(np.abs(var)), np.inf)
    return hc, std


def broadband_frf(
    u: np.ndarray,
    y: np.ndarray,
    sample_rate_hz: float,
    *,
    estimator: str = "H1",
    nperseg: int | None = None,
    noverlap: int | None = None,
    input_hold: str = "zoh",
    max_freq_hz: float | None = None,
) -> Frf:
    """Welch-averaged FRF of a broadband record (PRBS, chirp, noise), Hann windows.

    ``estimator="H1"`` (``S_uy/S_uu``, unbiased under output noise) or
    ``"H2"`` (``S_yy/S_yu``, unbiased under input noise). ``nperseg`` samples
    per segment (default about an eighth of the record, a power of two);
    the frequency resolution is ``sample_rate_hz / nperseg``. The window's
    smoothing over adjacent bins is undone to second order (``_UNSMOOTH``).
    Bins without excitation get coherence 0; ``gate`` removes them. The DC
    bin and the first are dropped, and so are bins above ``max_freq_hz``
    (default a tenth of the sample rate: nearer Nyquist the aliased images of
    the held input make the hold correction inexact and bias phase and delay).
    """
    u, y = np.asarray(u, dtype=float), np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        raise ValueError(f"u and y must be 1-D of equal length, got {u.shape} and {y.shape}")
    _require_record(input=u, output=y)
    if not (np.isfinite(sample_rate_hz) and sample_rate_hz > 0):
        raise ValueError(f"sample_rate_hz must be a finite number > 0, got {sample_rate_hz}")
    if np.ptp(u) == 0:
        raise IdentificationError("input is constant: no excitation at any frequency")
    if estimator not in ("H1", "H2"):
        raise ValueError(f"estimator must be 'H1' or 'H2', got {estimator!r}")
    nperseg, noverlap = _welch_setup(len(u), sample_rate_hz, nperseg, noverlap)
    f, puu = _spectra(u, u, sample_rate_hz, nperseg, noverlap)
    _, pyy = _spectra(y, y, sample_rate_hz, nperseg, noverlap)
    _, puy = _spectra(u, y, sample_rate_hz, nperseg, noverlap)
    puu, pyy = puu.real, pyy.real
    keep = _band(f, sample_rate_hz, max_freq_hz)
    tiny = 1e-12 * max(puu[keep].max(), np.finfo(float).tiny)
    excited = puu > tiny
    safe_uu = np.where(excited, puu, 1.0)
    coherence = np.where(excited & (pyy > 0), np.abs(puy) ** 2 / (safe_uu * np.where(pyy > 0, pyy, 1.0)), 0.0)
    coherence = np.clip(coherence, 0.0, 1.0)
    if estimator == "H1":
        h = np.where(excited, puy / safe_uu, 0.0)
    else:
        h = np.where(np.abs(puy) > 0, pyy / np.where(np.abs(puy) > 0, np.conj(puy), 1.0), 0.0)
    errors = _welch_errors(nperseg, noverlap, _n_segments(len(u), nperseg, noverlap))
    h, h_std = _unsmoothed(h, _coherence_std(h, coherence, errors.averages), errors.correlation)
    f, h, coherence, h_std = f[keep], h[keep], coherence[keep], h_std[keep]
    corr = _hold_correction(f, input_hold, 1.0 / sample_rate_hz)
    return Frf(f, h / corr, coherence, h_std / np.abs(corr), f"broadband-{estimator}", errors.correlated_points)


def _coherence_std(h: np.ndarray, coherence: np.ndarray, n_avg: float) -> np.ndarray:
    """``sqrt(E|ΔH|²) ≈ |H| sqrt((1 − γ²) / (n γ²))`` (Bendat & Piersol) for ``n_avg`` independent averages, infinite
    where γ² = 0."""
    with np.errstate(divide="ignore", invalid="ignore"):  # γ² = 0 (and |H| = 0 there: 0 · ∞) is set to ∞ below
        rel = np.abs(h) * np.sqrt((1.0 - coherence) / (n_avg * coherence))
    return np.where(coherence > 0, rel, np.inf)


def closed_loop_frf(
    r: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    sample_rate_hz: float,
    *,
    nperseg: int | None = None,
    noverlap: int | None = None,
    input_hold: str = "zoh",
    max_freq_hz: float | None = None,
) -> Frf:
    """Plant FRF ``y/u`` from closed-loop data with a known external reference ``r``.

    Joint input-output method: ``G = S_ry / S_ru``. Noise entering the loop
    is uncorrelated with ``r``, so the estimate is not biased by feedback, unlike
    ``broadband_frf(u, y)``, which tends to ``−1/C`` where noise dominates.
    Coherence is the smaller of the ``r→u`` and ``r→y`` coherences.
    Other arguments (and the window's smoothing undone) as ``broadband_frf``.
    """
    r, u, y = (np.asarray(a, dtype=float) for a in (r, u, y))
    if not (r.shape == u.shape == y.shape and r.ndim == 1):
        raise ValueError(f"r, u, y must be 1-D of equal length, got {r.shape}, {u.shape}, {y.shape}")
    _require_record(reference=r, input=u, output=y)
    if np.ptp(r) == 0:
        raise IdentificationError("reference is constant: no excitation at any frequency")
    nperseg, noverlap = _welch_setup(len(r), sample_rate_hz, nperseg, noverlap)
    f, prr = _spectra(r, r, sample_rate_hz, nperseg, noverlap)
    _, puu = _spectra(u, u, sample_rate_hz, nperseg, noverlap)
    _, pyy = _spectra(y, y, sample_rate_hz, nperseg, noverlap)
    _, pru = _spectra(r, u, sample_rate_hz, nperseg, noverlap)
    _, pry = _spectra(r, y, sample_rate_hz, nperseg, noverlap)
    keep = _band(f, sample_rate_hz, max_freq_hz)
    prr, puu, pyy = prr.real, puu.real, pyy.real
    ok = (prr > 1e-12 * prr[keep].max()) & (np.abs(pru) > 0) & (puu > 0) & (pyy > 0)
    one = np.ones_like(prr)
    coh_ru = np.where(ok, np.abs(pru) ** 2 / np.where(ok, prr * puu, one), 0.0)
    coh_ry = np.where(ok, np.abs(pry) ** 2 / np.where(ok, prr * pyy, one), 0.0)
    coherence = np.clip(np.minimum(coh_ru, coh_ry), 0.0, 1.0)
    h = np.where(ok, pry / np.where(ok, pru, one), 0.0)
    errors = _welch_errors(nperseg, noverlap, _n_segments(len(r), nperseg, noverlap))
    with np.errstate(divide="ignore", invalid="ignore"):  # no coherence (the DC bin, an unexcited one): set to ∞ below
        std = np.abs(h) * np.sqrt(((1 - coh_ru) / coh_ru + (1 - coh_ry) / coh_ry) / errors.averages)
    h, h_std = _unsmoothed(h, np.where(coherence > 0, std, np.inf), errors.correlation)
    f, h, coherence, h_std = f[keep], h[keep], coherence[keep], h_std[keep]
    corr = _hold_correction(f, input_hold, 1.0 / sample_rate_hz)
    return Frf(f, h / corr, coherence, h_std / np.abs(corr), "closed-loop-joint-io", errors.correlated_points)


def _line_amplitudes(t: np.ndarray, x: np.ndarray, freqs_hz: np.ndarray) -> np.ndarray:
    """Complex amplitudes ``c_k`` of ``x ≈ offset + Σ Re(c_k e^{jω_k t})`` by least squares (``t`` [s])."""
    w = 2.0 * np.pi * freqs_hz[None, :] * t[:, None]
    basis = np.hstack([np.ones((len(t), 1)), np.cos(w), np.sin(w)])
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    n = len(freqs_hz)
    return coef[1 : n + 1] - 1j * coef[n + 1 :]


# One line's variance over P periods has 2 (P − 1) degrees of freedom: 2 at the default 2 periods, an exponential
# variate, often a tenth or ten times the truth. Weighted by it as if known, a fit leans on the lines whose noise
# happened to look small: 95 % intervals of b covered 74.5 % (200 trials). Noise spectra are smooth over
# neighbouring lines, so each line's variance is pooled with its neighbours' until the estimate has at least this
# many degrees of freedom (its relative std sqrt(2 / dof) ≤ 32 %).
_POOLED_DOF = 20


def _pooled(var: np.ndarray, periods: int) -> np.ndarray:
    """Each line's noise variance ``var`` (over ``periods`` periods) averaged with its neighbours' (fewer at the ends)
    to ``_POOLED_DOF`` degrees of freedom."""
    half = max(0, int(np.ceil((_POOLED_DOF / (2 * (periods - 1)) - 1) / 2)))
    k = np.arange(len(var))
    low, high = np.clip(k - half, 0, len(var)), np.clip(k + half + 1, 0, len(var))
    sums = np.concatenate([[0.0], np.cumsum(var)])
    return (sums[high] - sums[low]) / (high - low)


def multisine_frf(
    t: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    lines_hz: Sequence[float],
    period_s: float,
    t_start_s: float,
    periods: int,
    *,
    input_hold: str = "zoh",
) -> Frf:
    """FRF at the lines of a periodic multisine, from ``periods`` whole periods starting at ``t_start_s`` [s].

    Per period, a least-squares fit of a constant plus one sinusoid per line
    (exact on any sample grid) gives the complex amplitudes ``U_p``, ``Y_p``;
    ``H = mean Y_p / mean U_p`` (the periodic parts only: noise and, in closed
    loop, the feedback of noise average out). The spread over periods is the
    noise: coherence ``|Ȳ|² / (|Ȳ|² + s_Y²)`` (1 for a noise-free linear plant
    in steady state), ``h_std = sqrt((s_Y² + |H|² s_U²) / P) / |Ū|`` with the
    variances pooled over neighbouring lines (``_pooled``). Needs at
    least two periods; raises ``IdentificationError`` when a period has too few samples
    or a line no excitation.
    """
    t, u, y = (np.asarray(a, dtype=float) for a in (t, u, y))
    if not (t.shape == u.shape == y.shape and t.ndim == 1):
        raise ValueError(f"t, u, y must be 1-D of equal length, got {t.shape}, {u.shape}, {y.shape}")
    _require_record(time=t, input=u, output=y)
    if periods < 2:
        raise IdentificationError("a multisine FRF needs at least two periods (their spread is the noise estimate)")
    freqs = np.sort(np.asarray(lines_hz, dtype=float))
    sample_period = _sample_period(t)
    amps_u, amps_y = [], []
    for p in range(periods):
        a = t_start_s + p * period_s
        inside = (t >= a - 1e-9) & (t < a + period_s - 1e-9)
        if inside.sum() < 2 * len(freqs) + 1:
            raise IdentificationError(f"period {p} holds {int(inside.sum())} samples; {2 * len(freqs) + 1} are needed for {len(freqs)} lines")
        amps_u.append(_line_amplitudes(t[inside], u[inside], freqs))
        amps_y.append(_line_amplitudes(t[inside], y[inside], freqs))
    cu, cy = np.array(amps_u), np.array(amps_y)
    mu, my = cu.mean(axis=0), cy.mean(axis=0)
    if np.any(np.abs(mu) == 0):
        raise IdentificationError("a multisine line has no excitation in the input")
    var_u = np.sum(np.abs(cu - mu) ** 2, axis=0) / (periods - 1)
    var_y = np.sum(np.abs(cy - my) ** 2, axis=0) / (periods - 1)
    h = my / mu
    power = np.abs(my) ** 2
    coherence = np.where(power + var_y > 0, power / np.where(power + var_y > 0, power + var_y, 1.0), 0.0)
    std = np.sqrt((_pooled(var_y, periods) + np.abs(h) ** 2 * _pooled(var_u, periods)) / periods) / np.abs(mu)
    corr = _hold_correction(freqs, input_hold, sample_period)
    return Frf(freqs, h / corr, coherence, std / np.abs(corr), "multisine")
