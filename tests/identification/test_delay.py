"""Delay estimators: cross-correlation, phase slope, model-based and output-error, each with a confidence interval;
a delay run's paths (``delaylog``): what the data cannot give is a path's error, a bug a traceback."""

import numpy as np
import pytest
from idsynth import prbs, prbs_record, stepped_sine

from identification import delay, delayfit
from identification.delay import model_delay, phase_slope_delay, xcorr_delay
from identification.delayfit import output_error_delay
from identification.delaylog import DelayRecord, delay_paths, measurement_delay
from identification.frf import Frf, broadband_frf, gate, stepped_sine_frf
from identification.model import SecondOrder, TfModel
from identification.tffit import fit_tf
from identification.validation import simulate
from rig.errors import IdentificationError, RigError

FS = 1000.0


def _delayed_pair(delay_samples, n=40_000, snr_db=20, seed=0):
    """A band-limited random signal and its copy delayed by a fractional number of samples, plus noise."""
    rng = np.random.default_rng(seed)
    m = n + 400
    spec = np.fft.rfft(rng.standard_normal(m))
    f = np.fft.rfftfreq(m)
    spec[f > 0.2] = 0  # band-limited to 0.2 fs, so a fractional shift is well defined
    u = np.fft.irfft(spec, m)
    y = 0.8 * np.fft.irfft(spec * np.exp(-2j * np.pi * f * delay_samples), m)
    u, y = u[200:-200], y[200:-200]  # drop the ends, so the shift is not circular
    y += rng.normal(0, np.std(y) / 10 ** (snr_db / 20), n)
    return u, y


@pytest.mark.parametrize("delay_samples", [3.37, 17.5, 40.02])
def test_xcorr_subsample(delay_samples):
    u, y = _delayed_pair(delay_samples)
    est = xcorr_delay(u, y, FS, max_lag_s=0.1)
    assert est.delay_s * FS == pytest.approx(delay_samples, abs=0.05)
    assert est.ci_s[0] < delay_samples / FS < est.ci_s[1]
    assert est.ci_s[1] - est.ci_s[0] < 0.05 / FS


def test_xcorr_errors():
    with pytest.raises(ValueError, match="constant"):
        xcorr_delay(np.ones(1000), np.ones(1000), FS)
    with pytest.raises(ValueError, match="too short"):
        xcorr_delay(np.arange(100.0), np.arange(100.0), FS, max_lag_s=0.01)
    with pytest.raises(ValueError, match="confidence"):
        xcorr_delay(np.arange(100.0), np.arange(100.0), FS, confidence=1.5)


def test_phase_slope_pure_delay_and_with_rational_part():
    f = np.geomspace(0.5, 50, 80)
    pure = Frf(f, 2 * np.exp(-2j * np.pi * f * 0.0123), np.ones_like(f), np.full_like(f, 1e-3), "x")
    est = phase_slope_delay(pure)
    assert est.delay_s == pytest.approx(0.0123, abs=1e-9)
    plant = SecondOrder(1.5, 12.0, 0.2).model(0.0123)
    frf = Frf(f, plant.freq_response(f), np.ones_like(f), 1e-3 * np.abs(plant.freq_response(f)), "x")
    group = phase_slope_delay(frf)
    dead = phase_slope_delay(frf, rational=plant)
    assert dead.delay_s == pytest.approx(0.0123, abs=1e-9)
    assert abs(group.delay_s - 0.0123) > 1e-3  # the plant's own phase is not dead time


def test_phase_slope_on_noisy_prbs_record():
    """PRBS through a fast plant with a 4.6-sample delay, SNR 20 dB: residual phase slope within 0.1 sample."""
    plant = TfModel((400.0,), (1.0, 28.0, 400.0), 0.0046)
    u = prbs(120_000, hold=2, seed=7)
    y = simulate(plant, u, 1 / FS)
    y += np.random.default_rng(8).normal(0, np.std(y) / 10, len(y))
    frf = broadband_frf(u, y, FS, nperseg=8192)
    for est in (phase_slope_delay(frf, min_coherence=0.9, rational=plant), model_delay(fit_tf(gate(frf, 0.9), 2))):
        assert abs(est.delay_s - 0.0046) < 0.1 / FS, est.method
        assert abs(est.delay_s - 0.0046) < 4 * est.std_s, est.method
        assert est.ci_s[0] < est.delay_s < est.ci_s[1]


def test_model_delay_needs_a_fitted_delay():
    plant = SecondOrder(1.0, 10.0, 0.3).model(0.0)
    t, u, y, segments, settle = stepped_sine(plant, np.geomspace(0.5, 10, 8), settle_s=2.0, dwell_s=1.0)
    fit = fit_tf(stepped_sine_frf(t, u, y, segments, settle_s=settle), 2, delay=0.0)
    with pytest.raises(ValueError, match="fixed"):
        model_delay(fit)
    with pytest.raises(ValueError, match="at least 3"):
        phase_slope_delay(Frf([1.0, 2.0], [1, 1], [1, 1], [0.1, 0.1], "x"))


def test_xcorr_default_lag_range_works_and_a_peak_at_its_edge_is_no_dead_time():
    u, y = _delayed_pair(17.5)  # noisy broadband record, a few thousand samples
    assert xcorr_delay(u, y, FS).delay_s * FS == pytest.approx(17.5, abs=0.05)  # the default range is one that can hold
    t = np.arange(20_000) / FS
    slow = np.sin(2 * np.pi * 0.05 * t)  # a 20-s period: the correlation of a slow sine still rises at ±(record / 40)
    with pytest.raises(ValueError, match="peaks at the edge of the lag range"):
        xcorr_delay(slow, np.roll(slow, 3000), FS)


def _delay_run(n: int = 2000, fs: float = 100.0) -> DelayRecord:
    """A delay run's record: a PRBS command, a first-order output 3 samples late, a rate sensor whose integral is the
    angle sensor (the measurement pair ``angle → rate``)."""
    u = prbs(n, hold=10, seed=3)
    y = simulate(TfModel((10.0,), (1.0, 10.0), 0.03), u, 1 / fs)
    t = np.arange(n) / fs
    record = DelayRecord("motor", (0, 1), [("rate", "angle")], 8, 0.25, fs, t=t.tolist(), u=u.tolist())
    record.outputs["elevation"] = y.tolist()
    record.angles["angle"] = (np.cumsum(u) / fs).tolist()
    record.rates["rate"] = (t.tolist(), u.tolist())
    return record


def test_what_a_delay_record_cannot_give_is_an_identification_error_naming_it():
    """Too short, no excitation, no rate sample, NaN samples (a NaN reading, a value the log lacks), a fit that
    diverged. They were plain ``ValueError``s (the divergence numpy's ``LinAlgError``); a NaN rate or angle failed
    inside scipy's detrend ("array must not contain infs or NaNs"), a NaN output as a start model without coherent
    points, and a NaN in the cross-correlation gave an estimate."""
    record = _delay_run()
    u, y = np.asarray(record.u), np.asarray(record.outputs["elevation"])
    t, angle = np.asarray(record.t), np.asarray(record.angles["angle"])
    nan = np.where(np.arange(len(u)) % 100 == 7, np.nan, 1.0)  # 20 NaN samples in 2000
    cases = [
        (lambda: output_error_delay(u[:300], y[:300], 100.0, (0, 1)), r"^record of 300 samples is too short for 8 pieces of at least 50 samples$"),
        (lambda: output_error_delay(np.ones_like(u), y, 100.0, (0, 1)), r"^input is constant: no excitation$"),
        (lambda: output_error_delay(u, y * nan, 100.0, (0, 1)), r"^the output has 20 NaN or infinite samples of 2000$"),
        (lambda: measurement_delay(t[:1], u[:1], t, angle, n_segments=8, max_delay_s=0.25), r"^no rate samples during the excitation$"),
        (lambda: measurement_delay(t, u * nan, t, angle, n_segments=8, max_delay_s=0.25), r"^the rate sensor has 20 NaN or infinite samples of 2000$"),
        (lambda: measurement_delay(t, u, t, angle * nan, n_segments=8, max_delay_s=0.25), r"^the angle sensor has 20 NaN or infinite samples of 2000$"),
        (lambda: xcorr_delay(u, np.full_like(u, np.nan), 100.0), r"^the output has 2000 NaN or infinite samples of 2000$"),
        # a search that reaches poles whose response overflows (seen: a 2.5-s emulated run); was numpy's LinAlgError
        (lambda: output_error_delay(u, y, 100.0, (0, 2), start=TfModel((1.0,), (1.0, -2000.0, 1.0), 0.0)),
         r"^the output-error fit diverged: the model with poles 2000, 0.0005 rad/s grows past every float over the 2000-sample record"),
    ]
    for estimate, message in cases:
        with pytest.raises(IdentificationError, match=message):
            estimate()
    with pytest.raises(ValueError, match="n_segments must be at least 2") as bad_argument:
        output_error_delay(u, y, 100.0, (0, 1), n_segments=1)
    assert not isinstance(bad_argument.value, RigError)


def test_a_delay_run_lists_what_its_data_cannot_give_as_the_path_s_error():
    """``delay_paths`` (``rig run delay``'s metrics, ``rig delay`` of its log): a record too short, a rate sensor that
    read NaN — each path says why it has no estimate, the others are estimated."""
    good = delay_paths(_delay_run())["paths"]
    assert [(p["name"], p["method"]) for p in good] == [("motor → elevation", "output-error"), ("angle → rate", "xcorr")]
    assert good[0]["delay_s"] == pytest.approx(0.03, abs=1e-3)
    assert delay_paths(_delay_run(300))["paths"][0]["error"] == "record of 300 samples is too short for 8 pieces of at least 50 samples"
    broken = _delay_run()
    broken.rates["rate"] = (broken.t, [np.nan] * len(broken.t))
    paths = delay_paths(broken)["paths"]
    assert paths[0]["delay_s"] == good[0]["delay_s"]
    assert paths[1]["error"] == "the rate sensor has 2000 NaN or infinite samples of 2000"


@pytest.mark.parametrize(("module", "name"), [(delayfit, "least_squares"), (delay, "_peak_lag")])
def test_a_bug_under_a_delay_run_is_a_traceback_not_a_path_error(monkeypatch, module, name):
    """``delay_paths`` turned every ``ValueError`` into a path's ``error``: a bug inside the output-error fit or the
    cross-correlation read as a reason about the data."""

    def bug(*args, **kwargs):
        raise ValueError("bug")

    monkeypatch.setattr(module, name, bug)
    with pytest.raises(ValueError, match="^bug$") as raised:
        delay_paths(_delay_run())
    assert not isinstance(raised.value, RigError)


def test_output_error_batch_means_interval_carries_the_poles_uncertainty():
    """Monte Carlo (fixed seeds): PRBS through a 2-pole plant with a 4.6-sample delay, SNR 20 dB, 40 records of
    8000 samples. The pieces' spread must carry the error of the fitted poles, which trades off against the delay:
    with ``den`` held at the whole record's estimate in every piece, the trials' spread was 1.5 × the mean reported
    std (300 trials of 40 000 samples: 95 % intervals covered 84.7 ± 2.1 %)."""
    plant = TfModel((400.0,), (1.0, 28.0, 400.0), 0.0046)
    est, std, covered = [], [], 0
    for seed in range(40):
        u = prbs(8000, hold=2, seed=1000 + seed)
        y = simulate(plant, u, 1 / FS)
        y += np.random.default_rng(seed).normal(0, np.std(y) / 10, len(y))
        d, _ = output_error_delay(u, y, FS, (0, 2), start=plant)
        est.append(d.delay_s)
        std.append(d.std_s)
        covered += d.ci_s[0] <= 0.0046 <= d.ci_s[1]
    ratio = np.std(est, ddof=1) / np.sqrt(np.mean(np.square(std)))
    assert ratio < 1.3, ratio  # old code 1.41, new 1.01 (covered 39 of 40); the sampling error of a 40-trial std is about 11 %
    assert covered >= 34, covered  # 95 % of 40 = 38; P(binomial(40, 0.95) < 34) < 0.1 %


def test_a_delay_search_started_on_its_bound_finds_what_one_started_above_it_does() -> None:
    """PRBS through a delay-free plant (4000 samples, SNR 10 dB), started from the plant itself, τ = 0 on the bound,
    and from τ = 1 sample: 5 of these 6 records have their optimum at 0.2–0.5 samples, and 4 of the fits started on
    the bound stayed at 0 (scipy's trust-region search, and the pieces started from its result)."""
    plant = TfModel((400.0,), (1.0, 28.0, 400.0), 0.0)
    found = []
    for seed in range(6):
        u, y = prbs_record(plant, 4000, snr_db=10.0, seed=seed)
        on_bound, _ = output_error_delay(u, y, FS, (0, 2), start=plant)
        above, _ = output_error_delay(u, y, FS, (0, 2), start=TfModel(plant.num, plant.den, 1 / FS))
        assert on_bound.delay_s * FS == pytest.approx(above.delay_s * FS, abs=0.005), seed
        found.append(above.delay_s * FS)
    assert sum(d > 0.1 for d in found) == 5, found


def test_the_model_delays_interval_on_a_few_frf_points_covers_95_percent() -> None:
    """Six FRF points of seed 003's 0/2 model (6.16) with a 0.3-s delay, 3 % complex noise, 400 seeded trials: the fit
    scales its covariance by the residuals over 2 × 6 − 4 = 8 degrees of freedom, so the interval needs Student t
    (2.31), not the normal 1.96, which covered 92.0 % of these trials (t: 95.5 %)."""
    rng = np.random.default_rng(1)
    f = np.array([0.02, 0.05, 0.1, 0.2, 0.35, 0.5])
    s = 2j * np.pi * f
    tau = 0.3
    h0 = 0.1613 / (s**2 + 0.061824 * s + 0.2890) * np.exp(-s * tau)
    sd = 0.03 * np.abs(h0)
    covered = 0
    for _ in range(400):
        h = h0 + sd * (rng.standard_normal(6) + 1j * rng.standard_normal(6)) / np.sqrt(2)
        d = model_delay(fit_tf(Frf(f, h, np.ones(6), sd, "test"), 2, 0, delay="fit", max_delay_s=2.0))
        covered += d.ci_s[0] <= tau <= d.ci_s[1]
    assert 0.935 <= covered / 400 <= 0.975, covered  # binomial std at 95 %: 1.1 %
