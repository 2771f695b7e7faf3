"""Export: [plant] TOML accepted by the project's registry and simulator, MATLAB .mat, python-control."""

import tomllib

import numpy as np
import pytest
from idsynth import prbs
from scipy.io import loadmat

from identification.export import FitVerdict, mat_dict, plant_file, plant_toml, save_mat, to_control
from identification.frf import Frf
from identification.model import TfModel
from identification.tffit import fit_tf
from identification.validation import simulate
from plants.registry import build, load_spec
from plants.simulate import Simulator

MODEL = TfModel((216.0,), (1.0, 3.6, 144.0), 0.012)


def _fit():
    f = np.geomspace(0.2, 10, 30)
    h = MODEL.freq_response(f)
    return fit_tf(Frf(f, h, np.ones_like(f), 1e-3 * np.abs(h), "synthetic"), 2)


def test_plant_block_loads_and_simulates_like_the_fit():
    fit = _fit()
    text = plant_toml(fit, input="u_v", output="theta_rad")
    table = tomllib.loads(text)["plant"]
    assert table["num"] == list(fit.model.num) and table["den"] == list(fit.model.den)
    spec = load_spec(table)
    assert spec.delay_s == fit.model.delay_s
    sim = Simulator(build(spec), 1e-3, delay_s=spec.delay_s)
    u = prbs(400, hold=20, seed=0)
    y = np.empty(len(u))
    for k in range(len(u)):
        y[k] = sim.output()[0]
        sim.set_input([u[k]])
        sim.advance_to((k + 1) * 1e-3)
    np.testing.assert_allclose(y, simulate(fit, u, 1e-3), atol=1e-9)


def test_mat_roundtrip(tmp_path):
    fit = _fit()
    path = tmp_path / "model.mat"
    save_mat(fit, path)
    data = loadmat(path)
    np.testing.assert_allclose(data["num"][0], fit.model.num)
    np.testing.assert_allclose(data["den"][0], fit.model.den)
    assert data["delay_s"].item() == pytest.approx(fit.model.delay_s)
    assert data["covariance"].shape == (4, 4)
    assert set(mat_dict(MODEL)) == {"num", "den", "delay_s"}


def test_the_mat_names_the_time_domain_fit_fit_percent_and_the_frf_fit_frf_fit_percent(tmp_path):
    """As ``rig identify --json`` and the plant file's ``[identification]`` do: ``fit_percent`` was the FRF's in the
    .mat alone, and the time-domain fit was missing; a fit not scored (unstable) has NaN, not the FRF's number."""
    fit = _fit()
    scored, not_scored = tmp_path / "scored.mat", tmp_path / "not-scored.mat"
    save_mat(fit, scored, FitVerdict.of((), 20.0, 87.5))
    save_mat(fit, not_scored, FitVerdict.of((0.3 + 0j,), 20.0, None))
    data = loadmat(scored)
    assert data["fit_percent"].item() == 87.5 and data["frf_fit_percent"].item() == fit.fit_percent != 87.5
    data = loadmat(not_scored)
    assert np.isnan(data["fit_percent"].item()) and data["frf_fit_percent"].item() == fit.fit_percent
    assert "fit_percent" not in mat_dict(fit) and mat_dict(fit)["frf_fit_percent"] == fit.fit_percent  # no verdict: no time-domain fit


def test_an_unstable_verdict_names_each_pole_once_in_the_plant_file_and_every_one_in_the_mat():
    """Poles +0.1 ± 2j and +0.3 rad/s over a 100-s record (e-fold in 10 s and 3.3 s), −1 rad/s stable: the comment names
    the pair once, least stable first; ``[identification]`` and the .mat list all three; the ``[plant]`` still loads."""
    model = TfModel((1.0,), tuple(np.poly([0.1 + 2j, 0.1 - 2j, 0.3, -1.0]).real))
    verdict = FitVerdict.of(model.unstable_poles(100.0), 100.0, None)
    text = plant_file(model, verdict, "made by hand", input="u", output="y")
    lines = text.splitlines()
    assert lines[:2] == ["# made by hand", "# UNSTABLE FIT, NOT SCORED: its poles at +0.3, +0.1±2j rad/s grow more than e-fold over the 100-s record"]
    document = tomllib.loads(text)
    assert load_spec(document["plant"]).params.den == list(model.den)
    table = document["identification"]
    assert table["unstable"] and table["record_s"] == 100.0 and "fit_percent" not in table and "# no fit_percent: not scored" in lines
    listed = sorted((complex(re, im) for re, im in table["unstable_poles_rad_s"]), key=lambda p: (p.real, p.imag))
    assert listed == pytest.approx([0.1 - 2j, 0.1 + 2j, 0.3])
    data = mat_dict(model, verdict)
    assert data["unstable"] is True and data["record_s"] == 100.0 and data["unstable_poles_rad_s"].shape == (3, 1)
    assert sorted(data["unstable_poles_rad_s"].ravel(), key=lambda p: (p.real, p.imag)) == pytest.approx([0.1 - 2j, 0.1 + 2j, 0.3])


def test_to_control():
    control = pytest.importorskip("control")
    g = to_control(MODEL, pade_order=6)
    w = np.array([1.0, 10.0])
    np.testing.assert_allclose(np.asarray(g(1j * w)).ravel(), MODEL.freq_response(w / (2 * np.pi)), rtol=1e-3)
    assert isinstance(to_control(MODEL, pade_order=None), control.TransferFunction)


def test_a_delay_a_fit_left_at_its_bound_0_gets_no_pade_approximant():
    """The reference helicopter sweep's fit returns 2e-28 s: its approximant had coefficients up to 1.5e142 and poles
    at about −3e28 rad/s. Below 1 ns the model is the rational part; 1 µs still gets its approximant."""
    pytest.importorskip("control")
    rational = TfModel(MODEL.num, MODEL.den)
    g = to_control(TfModel(MODEL.num, MODEL.den, 2.003e-28))
    assert (np.ravel(g.num[0][0]).tolist(), np.ravel(g.den[0][0]).tolist()) == (list(rational.num), list(rational.den))
    assert len(np.ravel(to_control(TfModel(MODEL.num, MODEL.den, 1e-6)).den[0][0])) == len(rational.den) + 5
