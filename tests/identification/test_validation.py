"""Simulation of fitted models (vs plants.simulate) and NRMSE validation on held-out data."""

import numpy as np
import pytest
from idsynth import prbs, stepped_sine

from identification.frf import stepped_sine_frf
from identification.model import SecondOrder, TfModel
from identification.tffit import fit_tf
from identification.validation import nrmse_fit_percent, simulate, validate
from plants.linear import LinearParams, LinearPlant
from plants.simulate import Simulator

FS = 1000.0
MODEL = SecondOrder(1.5, 12.0, 0.2).model(0.0)


def _project_sim(model, u, delay_s, substeps):
    sim = Simulator(LinearPlant(LinearParams(num=list(model.num), den=list(model.den))), 1 / FS / substeps, delay_s=delay_s)
    y = np.empty(len(u))
    for k in range(len(u)):
        y[k] = sim.output()[0]
        sim.set_input([u[k]])
        sim.advance_to((k + 1) / FS)
    return y


@pytest.mark.parametrize(("delay_s", "substeps"), [(0.003, 1), (0.0034, 10)])
def test_simulate_matches_project_simulator(delay_s, substeps):
    """Integer delay at 1 kHz, and a 3.4-sample delay (project simulator at 10 kHz with the same held input)."""
    u = prbs(1500, hold=7, seed=1)
    ours = simulate(TfModel(MODEL.num, MODEL.den, delay_s), u, 1 / FS)
    np.testing.assert_allclose(ours, _project_sim(MODEL, u, delay_s, substeps), atol=1e-10)


def test_validate_held_out_record():
    """Fit on a sweep, validate on a different PRBS record: ≈ 100 % noise-free, ≈ 90 % at 20 dB SNR."""
    true = SecondOrder(1.5, 12.0, 0.2).model(0.0123)
    t, u, y, segments, settle = stepped_sine(true, np.geomspace(0.3, 20, 15), settle_s=3.0, dwell_s=1.0, snr_db=20, seed=2)
    fit = fit_tf(stepped_sine_frf(t, u, y, segments, settle_s=settle), 2)
    u_val = 0.5 + prbs(20_000, hold=150, seed=3)
    y_clean = simulate(true, u_val, 1 / FS)
    t_val = np.arange(len(u_val)) / FS
    y_val = y_clean + np.random.default_rng(4).normal(0, np.std(y_clean) / 10, len(u_val))
    clean = validate(fit, t_val, u_val, y_clean, offset="none")
    noisy = validate(fit, t_val, u_val, y_val, offset="none")
    assert clean.fit_percent[0] > 99.0
    assert noisy.fit_percent[0] == pytest.approx(90.0, abs=1.5)  # 1 − 1/10 for noise 20 dB below the signal
    wrong = validate(SecondOrder(1.5, 9.0, 0.2).model(0.0123), t_val, u_val, y_clean, offset="none")
    assert wrong.fit_percent[0] < clean.fit_percent[0] - 20


def test_validate_two_outputs_and_initial_offset():
    u = 2.0 + np.concatenate([np.zeros(100), prbs(4900, hold=100, seed=5)])  # at rest at u = 2 first
    t = np.arange(len(u)) / FS
    m2 = TfModel((3.0,), (1.0, 3.0), 0.01)
    y = np.column_stack([simulate(MODEL, u - 2.0, 1 / FS) + 7.0, simulate(m2, u - 2.0, 1 / FS) - 1.0])
    res = validate([MODEL, m2], t, u, y)
    assert res.fit_percent == pytest.approx((100.0, 100.0), abs=1e-6)
    assert res.y_sim.shape == (5000, 2)
    with pytest.raises(ValueError, match="1 model"):
        validate(MODEL, t, u, y)
    with pytest.raises(ValueError, match="offset"):
        validate(MODEL, t, u, y[:, 0], offset="mean")


def test_nrmse_definition():
    y = np.array([0.0, 1.0, 2.0, 3.0])
    assert nrmse_fit_percent(y, y) == 100.0
    assert nrmse_fit_percent(y, np.full(4, y.mean())) == pytest.approx(0.0)
    with pytest.raises(ValueError, match="constant"):
        nrmse_fit_percent(np.ones(4), np.ones(4))


def test_an_unstable_model_that_overflows_is_refused_by_name():
    """A pole at +1e4 rad/s overflows e^{pT} within one 0.1-s sample (it crashed inside scipy's ss2tf); one at
    +2 rad/s discretizes but its output leaves floating point over a 500-s record (it returned inf)."""
    with pytest.raises(ValueError, match=r"unstable pole at \+1e\+04 rad/s overflows within one 0.1-s sample"):
        simulate(TfModel((1.0,), (1.0, -1e4)), np.ones(10), 0.1)
    with pytest.raises(ValueError, match=r"unstable pole at \+2 rad/s overflows within the 500-s record"):
        simulate(TfModel((1.0,), (1.0, -2.0)), np.ones(5000), 0.1)
    assert np.isfinite(simulate(TfModel((1.0,), (1.0, -0.01)), np.ones(5000), 0.1)).all()  # unstable, in range: simulated


def test_unstable_poles_over_a_horizon_spare_integrators_and_undamped_modes():
    """A pole is unstable over a horizon when its mode grows more than e-fold within it: a fitted integrator lands
    on either side of 0, and +1e-4 rad/s is e^0.1 over 1000 s (one of 0 as far as that record can tell), e^10 over 1e5 s."""
    assert TfModel((1.0,), (1.0, 0.5, 0.0)).unstable_poles(1000.0) == ()
    near_integrator = TfModel((1.0,), (1.0, 0.5, -5e-5))  # poles −0.5001 and +0.99980e-4 rad/s
    assert near_integrator.unstable_poles(1000.0) == ()
    (pole,) = near_integrator.unstable_poles(1e5)
    assert pole == pytest.approx(0.9998e-4, rel=1e-4)
    assert TfModel((1.0,), (1.0, 0.0, 1.0)).unstable_poles(1e6) == ()  # undamped: ±1j
    assert sorted(p.imag for p in TfModel((1.0,), (1.0, -0.1, 1.0)).unstable_poles(100.0)) == pytest.approx([-0.99875, 0.99875], rel=1e-4)
