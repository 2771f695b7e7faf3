"""FRF estimators on simulated records: stepped sine, H1/H2, closed loop, gating."""

import warnings

import numpy as np
import pytest
from scipy import signal
from idsynth import prbs, stepped_sine

from identification.frf import Frf, broadband_frf, closed_loop_frf, gate, hold_response, stepped_sine_frf
from identification.model import SecondOrder, TfModel
from identification.sinestream import demodulate
from identification.validation import discretize, simulate
from rig.errors import IdentificationError
from plants.linear import LinearParams, LinearPlant
from plants.simulate import Simulator

PLANT = SecondOrder(1.5, 2 * np.pi * 2.0, 0.15)
FS = 1000.0


def test_stepped_sine_on_project_simulator_matches_model():
    """Sweep run through plants.simulate (3-sample delay): the ZOH-corrected FRF equals G(jω)e^{−jωτ}."""
    model = PLANT.model(0.003)
    sim = Simulator(LinearPlant(LinearParams(num=list(model.num), den=list(model.den))), 1 / FS, delay_s=0.003)
    freqs = [0.5, 2.0, 8.0]
    settle = model.settling_time_s(1e-6)
    t_list, u_list, y_list, segments, k = [], [], [], [], 0
    for f in freqs:
        n = int((settle + 4 / f) * FS)
        segments.append((f, k / FS, (k + n) / FS))
        for i in range(n):
            u = np.sin(2 * np.pi * f * i / FS)
            t_list.append(k / FS)
            u_list.append(u)
            y_list.append(sim.output()[0])
            sim.set_input([u])
            k += 1
            sim.advance_to(k / FS)
    frf = stepped_sine_frf(np.array(t_list), np.array(u_list), np.array(y_list), segments, settle_s=settle)
    truth = model.freq_response(frf.freq_hz)
    np.testing.assert_allclose(frf.h, truth, rtol=2e-4)
    assert np.all(frf.coherence > 0.9999)
    # without the hold correction the phase lags by about half a sample (ωT/2)
    raw = stepped_sine_frf(np.array(t_list), np.array(u_list), np.array(y_list), segments, settle_s=settle, input_hold="none")
    np.testing.assert_allclose(np.angle(raw.h / truth), -np.pi * raw.freq_hz / FS, atol=1e-4)


def test_stepped_sine_transient_discarded_and_periods_whole():
    model = PLANT.model(0.0)
    t, u, y, segments, _ = stepped_sine(model, np.array([1.0, 3.0]), settle_s=model.settling_time_s(1e-6), dwell_s=1.37)
    good = stepped_sine_frf(t, u, y, segments, settle_s=model.settling_time_s(1e-6))
    early = stepped_sine_frf(t, u, y, segments, settle_s=0.0)
    err_good = np.max(np.abs(good.h / model.freq_response(good.freq_hz) - 1))
    err_early = np.max(np.abs(early.h / model.freq_response(early.freq_hz) - 1))
    assert err_good < 1e-4 < err_early
    assert early.coherence.min() < good.coherence.min()


def test_stepped_sine_std_matches_scatter():
    """h_std predicts the actual spread of repeated noisy estimates (within 30 %)."""
    model = PLANT.model(0.0)
    errs, stds = [], []
    for seed in range(30):
        t, u, y, segments, settle = stepped_sine(model, np.array([2.5]), settle_s=4.0, dwell_s=1.0, snr_db=10, seed=seed)
        frf = stepped_sine_frf(t, u, y, segments, settle_s=settle)
        errs.append(frf.h[0] - model.freq_response(2.5))
        stds.append(frf.h_std[0])
    rms = np.sqrt(np.mean(np.abs(errs) ** 2))
    assert rms == pytest.approx(np.mean(stds), rel=0.3)


def test_stepped_sine_bad_input():
    t = np.arange(2000) / FS
    u = np.sin(2 * np.pi * 5 * t)
    with pytest.raises(ValueError, match="less than one whole period"):
        stepped_sine_frf(t, u, u, [(5.0, 0.0, 2.0)], settle_s=1.9)
    with pytest.raises(ValueError, match="no excitation at 5.0 Hz"):
        stepped_sine_frf(t, np.zeros_like(t), u, [(5.0, 0.0, 2.0)])
    with pytest.raises(ValueError, match="input_hold"):
        stepped_sine_frf(t, u, u, [(5.0, 0.0, 2.0)], input_hold="foh")
    with pytest.raises(ValueError, match="equal length"):
        stepped_sine_frf(t, u[:-1], u, [(5.0, 0.0, 2.0)])


def test_a_nan_sample_or_an_empty_record_is_refused_naming_the_signal():
    """A NaN in one output sample had given a broadband FRF of 203 points at coherence 0 (then "no frequency point
    has coherence >= 0.8"), and a stepped-sine point h = nan that ``gate`` dropped without a word."""
    t = np.arange(2000) / FS
    u = np.sin(2 * np.pi * 5 * t)
    y = u.copy()
    y[700] = np.nan
    with pytest.raises(IdentificationError, match="^the output has 1 NaN or infinite samples of 2000$"):
        stepped_sine_frf(t, u, y, [(5.0, 0.0, 2.0)])
    noise = np.random.default_rng(1).standard_normal(4000)
    bad = noise.copy()
    bad[100] = np.inf
    with pytest.raises(IdentificationError, match="^the output has 1 NaN or infinite samples of 4000$"):
        broadband_frf(noise, bad, FS)
    with pytest.raises(IdentificationError, match="^the reference has 1 NaN"):
        closed_loop_frf(bad, noise, noise, FS)
    with pytest.raises(ValueError, match="^input is empty"):
        broadband_frf([], [], FS)
    with pytest.raises(ValueError, match="sample_rate_hz must be a finite number > 0, got nan"):
        broadband_frf(noise, noise, float("nan"))


def test_demodulate_one_window():
    t = np.arange(1000) / FS
    p = demodulate(t, np.sin(2 * np.pi * 4 * t), 2 * np.sin(2 * np.pi * 4 * t - 0.5), 4.0)
    assert p.h == pytest.approx(2 * np.exp(-0.5j), abs=1e-9)
    assert (p.u_amplitude, p.y_amplitude, p.samples) == (pytest.approx(1.0), pytest.approx(2.0), 1000)


def test_h1_broadband_prbs():
    model = PLANT.model(0.005)
    u = prbs(200_000, hold=3, seed=1)
    y = simulate(model, u, 1 / FS)
    frf = gate(broadband_frf(u, y, FS, nperseg=16384), 0.99, band_hz=(0.3, 40))
    err = np.abs(frf.h - model.freq_response(frf.freq_hz))
    # noise-free, the error is leakage of the aperiodic input; h_std (from coherence) bounds it
    assert np.mean(err < 4 * frf.h_std) > 0.99
    assert np.median(err / np.abs(frf.h)) < 0.01


def test_h1_vs_h2_under_input_noise():
    """Measurement noise on u biases H1 low by Suu/(Suu+Snn); H2 stays unbiased."""
    rng = np.random.default_rng(2)
    u_true = prbs(200_000, seed=3)
    model = TfModel((20.0,), (1.0, 20.0))
    y = simulate(model, u_true, 1 / FS)
    u_meas = u_true + rng.normal(0, 0.5, len(u_true))  # Snn = Suu/4: H1 ≈ 0.8 H
    band = (0.5, 10.0)
    h1 = gate(broadband_frf(u_meas, y, FS, nperseg=2048, input_hold="none"), 0.0, band_hz=band)
    h2 = gate(broadband_frf(u_meas, y, FS, nperseg=2048, estimator="H2", input_hold="none"), 0.0, band_hz=band)
    ratio1 = np.mean(np.abs(h1.h / model.freq_response(h1.freq_hz)))
    ratio2 = np.mean(np.abs(h2.h / model.freq_response(h2.freq_hz)))
    assert ratio1 == pytest.approx(0.8, abs=0.03)
    assert ratio2 == pytest.approx(1.0, abs=0.03)


def test_closed_loop_joint_io_unbiased_where_h1_is_biased():
    """P control with output noise inside the loop: H1(u→y) tends to −1/C where noise dominates; S_ry/S_ru does not."""
    model = PLANT.model(0.002)
    b, a = discretize(model, 1 / FS)  # b[0] == 0: y[k] depends on u up to k − 1
    n, kp = 200_000, 0.5
    r = prbs(n, hold=5, seed=5) * 0.2
    noise = np.random.default_rng(4).normal(0, 0.2, n)
    # loop y = G u + noise, u = r − kp y, closed exactly: G u = B/(A + kp B) (r − kp noise)
    a_cl = np.asarray(a, dtype=float)
    a_cl = np.pad(a_cl, (0, max(0, len(b) - len(a_cl)))) + kp * np.pad(b, (0, max(0, len(a_cl) - len(b))))
    y = signal.lfilter(b, a_cl, r - kp * noise) + noise
    u = r - kp * y
    band = (3.0, 8.0)  # above the resonance, where loop noise dominates the reference's contribution
    joint = gate(closed_loop_frf(r, u, y, FS, nperseg=4096), 0.0, band_hz=band)
    h1 = gate(broadband_frf(u, y, FS, nperseg=4096), 0.0, band_hz=band)
    truth = model.freq_response(joint.freq_hz)
    err_joint = np.median(np.abs(joint.h / truth - 1))
    err_h1 = np.median(np.abs(h1.h / truth - 1))
    assert err_joint < 0.15
    assert err_h1 > 0.25 and err_h1 > 3 * err_joint


def test_gate_and_frf_validation():
    frf = Frf([1.0, 2.0, 3.0], [1, 1j, -1], [0.5, 0.95, 0.99], [0.1, 0.1, 0.1], "x")
    assert list(gate(frf, 0.9).freq_hz) == [2.0, 3.0]
    assert list(gate(frf, 0.9, band_hz=(2.5, 4)).freq_hz) == [3.0]
    with pytest.raises(ValueError, match="no frequency point has coherence >= 0.999"):
        gate(frf, 0.999)
    with pytest.raises(ValueError, match="ascending"):
        Frf([2.0, 1.0], [1, 1], [1, 1], [0, 0], "x")
    # what the docstrings say each field is (exploratory testing: these had been accepted)
    with pytest.raises(ValueError, match="ascending"):
        Frf([np.nan, 1.0], [1, 1], [1, 1], [0, 0], "x")
    with pytest.raises(ValueError, match=r"coherence must lie in \[0, 1\]"):
        Frf([1.0, 2.0], [1, 1], [2.0, -1.0], [0, 0], "x")
    with pytest.raises(ValueError, match="h_std must be >= 0"):
        Frf([1.0, 2.0], [1, 1], [1, 1], [-1.0, 1.0], "x")
    Frf([1.0], [1], [1 + 1e-12], [np.inf], "x")  # an estimate's rounding past 1; no spread known
    with pytest.raises(ValueError, match="num needs at least one coefficient"):
        TfModel((), (1.0, 1.0))
    with pytest.raises(ValueError, match=r"delay_s must be >= 0 \(a model cannot answer before its input\), got -1.0"):
        TfModel((1.0,), (1.0, 1.0), -1.0)
    with pytest.raises(ValueError, match="constant"):
        broadband_frf(np.ones(1000), np.ones(1000), FS)
    with pytest.raises(ValueError, match="too short"):
        broadband_frf(np.arange(10.0), np.arange(10.0), FS)
    with pytest.raises(ValueError, match="estimator"):
        broadband_frf(np.arange(1000.0), np.arange(1000.0), FS, estimator="H3")


def test_hold_response():
    f = np.array([1e-12, 10.0, 250.0])
    h = hold_response(f, 1e-3)
    assert h[0] == pytest.approx(1.0)
    assert np.angle(h[1]) == pytest.approx(-np.pi * 10 * 1e-3)
    assert abs(h[2]) == pytest.approx(np.sinc(0.25))


def test_a_frequency_without_coherence_has_an_infinite_std_without_a_warning():
    """|H| = 0 where γ² = 0 (an output that does not answer): its std is ∞, not NaN, and 0 · ∞ warned
    ("invalid value encountered in multiply") on every `rig run delay` whose output did not move at some frequency."""
    u = np.sign(np.sin(np.arange(4096) * 0.37))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        frf = broadband_frf(u, np.zeros_like(u), FS, nperseg=512)
    assert np.all(frf.coherence == 0) and np.all(np.isinf(frf.h_std))
