"""Coverage of the 95 % intervals identification reports, over seeded trials through known plants: PRBS records
(Welch H1, ``broadband_frf``) and two-period multisines (``multisine_frf``), each fitted by ``fit_tf``; PRBS records
whose delay is at or near its bound 0, by the output-error fit (``output_error_delay``)."""

import numpy as np
import pytest
from idsynth import prbs, prbs_record
from scipy import stats

from identification.delay import model_delay, phase_slope_delay
from identification.delayfit import output_error_delay
from identification.frf import broadband_frf, gate, multisine_frf
from identification.model import TfModel
from identification.tffit import fit_tf
from identification.validation import simulate

FS = 1000.0
PLANT = TfModel((400.0,), (1.0, 28.0, 400.0), 0.0046)
TRUE = {"b": 400.0, "a1": 28.0, "a2": 400.0}


def _covered(fit, true: dict[str, float]) -> dict[str, bool]:
    """Whether each of b, a1, a2's Student-t 95 % interval (over the fit's degrees of freedom) holds its true value."""
    q = float(stats.t.ppf(0.975, fit.dof))
    values = {"b": (fit.model.num[0], fit.num_std[0]), "a1": (fit.model.den[1], fit.den_std[1]), "a2": (fit.model.den[2], fit.den_std[2])}
    return {k: abs(v - true[k]) <= q * sd for k, (v, sd) in values.items()}


def _broadband_coverage(trials: int) -> dict[str, float]:
    """Fraction of ``trials`` PRBS records (40 000 samples at 1 kHz, SNR 20 dB, default Welch segments, coherence ≥ 0.8)
    whose intervals hold the truth: b, a1, a2, the model delay and the phase-slope delay."""
    hits = {k: 0 for k in (*TRUE, "model delay", "phase slope")}
    for seed in range(trials):
        u = prbs(40_000, hold=2, seed=1000 + seed)
        y = simulate(PLANT, u, 1 / FS)
        y += np.random.default_rng(seed).normal(0, np.std(y) / 10, len(y))
        frf = gate(broadband_frf(u, y, FS), 0.8)
        fit = fit_tf(frf, 2, 0, delay="fit")
        for d, name in ((model_delay(fit), "model delay"), (phase_slope_delay(frf, min_coherence=0.8, rational=fit.model), "phase slope")):
            hits[name] += d.ci_s[0] <= PLANT.delay_s <= d.ci_s[1]
        for k, ok in _covered(fit, TRUE).items():
            hits[k] += ok
    return {k: v / trials for k, v in hits.items()}


def _multisine_coverage(trials: int) -> dict[str, float]:
    """Fraction of ``trials`` two-period multisines (20 Schroeder-phased lines 2–40 Hz, 0.5-s period, SNR 20 dB) through
    the delay-free plant whose b, a1, a2 intervals hold the truth."""
    plant = TfModel(PLANT.num, PLANT.den, 0.0)
    lines = 2.0 * np.arange(1, 21)
    tp = np.arange(500) / FS
    phases = -np.pi * np.arange(1, 21) * np.arange(20) / 20
    one = np.cos(2 * np.pi * lines[:, None] * tp + phases[:, None]).sum(axis=0)
    u = np.tile(one / np.abs(one).max(), 3)  # a settling period, then the two recorded
    t = np.arange(len(u)) / FS
    y0 = simulate(plant, u, 1 / FS)
    hits = dict.fromkeys(TRUE, 0)
    for seed in range(trials):
        y = y0 + np.random.default_rng(seed).normal(0, np.std(y0) / 10, len(y0))
        for k, ok in _covered(fit_tf(multisine_frf(t, u, y, lines, 0.5, 0.5, 2), 2, 0, delay=0.0), TRUE).items():
            hits[k] += ok
    return {k: v / trials for k, v in hits.items()}


def test_broadband_intervals_cover_95_percent():
    """60 seeded PRBS records. Treated as independent, Welch's correlated bins gave delays 1.4× too narrow and the
    window's smoothing biased a2 by 1.5 standard errors: over these 60 records b, a1, a2 covered 88, 90, 80 %, the model
    and phase-slope delays 80 and 87 % (now 92, 95, 93, 92, 90 %)."""
    coverage = _broadband_coverage(60)
    # binomial std of a 95 % coverage over 60 trials: 2.8 %; the old code's 80–87 % lies 3–5 std below 95 %
    assert all(0.88 <= c <= 1.0 for c in coverage.values()), coverage
    assert np.mean(list(coverage.values())) >= 0.9, coverage


def test_multisine_intervals_of_two_periods_cover_95_percent():
    """80 seeded two-period multisines: weighted by each line's variance over 2 periods (2 degrees of freedom, as if
    known), b, a1, a2 covered 81, 91, 92.5 % (now 96, 97.5, 95 %)."""
    coverage = _multisine_coverage(80)
    assert all(0.88 <= c <= 1.0 for c in coverage.values()), coverage  # binomial std over 80 trials: 2.4 %


@pytest.mark.slow
@pytest.mark.parametrize("coverage", [pytest.param(_broadband_coverage, id="broadband"), pytest.param(_multisine_coverage, id="multisine")])
def test_intervals_cover_95_percent_over_300_trials(coverage):
    result = coverage(300)
    assert all(0.89 <= c <= 0.98 for c in result.values()), result  # binomial std over 300 trials: 1.3 %


def test_a_multisine_of_fewer_lines_than_the_pooling_reaches_keeps_one_point_per_line():
    """Two periods pool each line's variance over 11 neighbouring lines: with 4 lines, ``np.convolve(…, "same")``
    had returned 11 values (the longer input's length), and the emulated 4-line multisine test failed on it."""
    lines = np.array([1.0, 2.0, 3.0, 4.0])
    t = np.arange(3000) / FS
    u = np.cos(2 * np.pi * lines[:, None] * t).sum(axis=0)
    y = simulate(TfModel(PLANT.num, PLANT.den, 0.0), u, 1 / FS) + np.random.default_rng(0).normal(0, 0.01, len(t))
    frf = multisine_frf(t, u, y, lines, 1.0, 1.0, 2)
    assert len(frf.h_std) == 4 and np.all(np.isfinite(frf.h_std)) and np.all(frf.h_std > 0)


def _output_error_coverage(delay_samples: float, snr_db: float, noise_pole: float, trials: int) -> tuple[float, float, int]:
    """Over ``trials`` PRBS records (``prbs_record``: 2400 samples at 1 kHz) through ``PLANT`` with a delay of
    ``delay_samples``: the fraction whose output-error 95 % interval holds it, the intervals' median upper end
    [samples], and how many reach below 0 (a delay that cannot be)."""
    plant = TfModel(PLANT.num, PLANT.den, delay_samples / FS)
    hits, uppers, below = 0, [], 0
    for seed in range(trials):
        u, y = prbs_record(plant, 2400, snr_db=snr_db, noise_pole=noise_pole, seed=seed, fs=FS)
        d, _ = output_error_delay(u, y, FS, (0, 2), start=plant)
        hits += d.ci_s[0] <= plant.delay_s <= d.ci_s[1]
        uppers.append(d.ci_s[1] * FS)
        below += d.ci_s[0] < 0
    return hits / trials, float(np.median(uppers)), below


# (delay [samples], SNR [dB], noise pole, median upper end below [samples]: measured × 1.35, so that an interval without
# an upper end to speak of fails)
AT_THE_BOUND = [pytest.param(0.0, 20.0, 0.0, 0.4, id="no delay"), pytest.param(0.3, 10.0, 0.0, 1.6, id="0.3 samples"),
                pytest.param(0.0, 20.0, 0.9, 1.4, id="no delay, correlated noise")]


@pytest.mark.parametrize(("delay_samples", "snr_db", "noise_pole", "upper_below"), AT_THE_BOUND)
def test_output_error_delay_intervals_at_the_zero_bound_cover_95_percent(delay_samples, snr_db, noise_pole, upper_below):
    """60 seeded records each. Batch means over 8 pieces, each piece's delay bounded by 0 like the whole fit's: with
    the fit's search started on the bound, where it stayed (and most pieces with it, their spread collapsing), a delay of
    0 was covered in 43 % of them (63 % with correlated noise), 0.3 samples in 75 %; started off the bound, 93, 92 and
    92 %, but the interval reached below 0 in most. The profile's F test, the residuals' autocorrelation in its
    variance, covers 97, 97 and 95 % (without that correlation, 58 % of the correlated records), from 0 up.
    Binomial: a 95 % interval covers fewer than 53 of 60 with probability 1 %, a 78 % one at least 53 with 3 %."""
    coverage, upper, below = _output_error_coverage(delay_samples, snr_db, noise_pole, 60)
    assert coverage >= 53 / 60, coverage
    assert upper < upper_below, upper
    assert below == 0, below


@pytest.mark.slow
@pytest.mark.parametrize(("delay_samples", "snr_db", "noise_pole", "upper_below"), AT_THE_BOUND)
def test_output_error_delay_intervals_at_the_zero_bound_cover_95_percent_over_300_trials(delay_samples, snr_db, noise_pole, upper_below):
    """300 seeded records each: 97.3, 96.3 and 96.0 % (the batch means with its search started on the bound: 49.0, 85.3
    and 55.7 %; started off it, 96.3, 95.0 and 94.3 %, but reaching below 0)."""
    coverage, upper, below = _output_error_coverage(delay_samples, snr_db, noise_pole, 300)
    assert 0.92 <= coverage <= 0.99, coverage  # binomial std over 300 trials: 1.3 %; at the bound the test covers 97.5 %
    assert upper < upper_below and below == 0, (upper, below)
