"""rig identify / delay / staticmap and --plant end to end, on the reference log and on logs made here."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from scipy.io import loadmat

from experiments.base import EXPERIMENTS, experiment_class
from identification.delay import DelayEstimate
from identification.export import to_control
from identification.logid import _require_agreement, delay_report, grouped_reasons, identify_sweep
from identification.model import TfModel
from identification.synthlog import write_log
from rig import logread
from rig.errors import LogError, RigError
from tests.conftest import HELICOPTER, ROOT, run_cli, run_cli_json

REFERENCE = ROOT / "logs" / "helicopter-sweep.mcap"
# seed 003 (6.16), range 1: b / (s² + a1 s + a2)
A1, A2, B = 0.061824, 0.2890, 0.1613
LINEAR = ["--set", "plant.model=linear", "--set", "plant.num=[400.0]", "--set", "plant.den=[1.0, 8.0, 400.0]",
          "--set", "experiment.offset=0.0", "--set", "experiment.amplitude=0.3", "--set", "experiment.approach_s=0.2"]


def test_identify_reference_log_recovers_range1_within_its_standard_errors(tmp_path, capsys):
    out = run_cli_json(capsys, "identify", REFERENCE, "--plot", tmp_path / "b.png", "--mat", tmp_path / "m.mat", "--plant-out", tmp_path / "p.toml")
    frf, model = out["frf"], out["model"]
    assert len(frf["freq_hz"]) == len(frf["mag_db"]) == len(frf["phase_deg"]) == len(frf["coherence"]) == 6
    assert min(frf["coherence"]) > 0.95  # 1 mrad noise on ≥ 15 mrad sines
    p, s = model["params"], model["params_std"]
    true = {"k": B / A2, "wn_rad_s": math.sqrt(A2), "rho": A1 / (2 * math.sqrt(A2))}
    for name, value in true.items():
        assert abs(p[name] - value) < 4 * s[name], (name, p[name], value, s[name])
        assert 0 < s[name] < 0.01 * value
    assert model["num"] == [pytest.approx(p["b"])] and model["den"] == [1.0, pytest.approx(p["a1"]), pytest.approx(p["a2"])]
    assert model["delay_s"] == 0.0 and not model["delay_fitted"]
    assert 80 < model["fit_percent"] < 100 and model["frf_fit_percent"] > 99
    assert (tmp_path / "b.png").stat().st_size > 10_000
    mat = loadmat(tmp_path / "m.mat")
    np.testing.assert_allclose(mat["den"][0], model["den"])
    assert mat["unstable"].item() == 0 and mat["unstable_poles_rad_s"].size == 0 and mat["record_s"].item() > 1000
    # named as in the JSON (and the plant file): fit_percent is the time domain's; the .mat's fit_percent was the FRF's
    assert mat["fit_percent"].item() == model["fit_percent"] and mat["frf_fit_percent"].item() == model["frf_fit_percent"]
    document = tomllib.loads((tmp_path / "p.toml").read_text())
    verdict = document["identification"]  # stable, and scored as the JSON says
    assert verdict == {"unstable": False, "unstable_poles_rad_s": [], "record_s": mat["record_s"].item(), "fit_percent": model["fit_percent"]}
    plant = document["plant"]
    assert plant["model"] == "linear" and plant["input"] == "motor" and plant["output"] == "elevation"
    assert plant["num"] == model["num"] and plant["den"] == model["den"]
    g = to_control(TfModel(plant["num"], plant["den"]))
    assert complex(g(1j * 0.3)) == pytest.approx(TfModel(plant["num"], plant["den"]).freq_response(np.array([0.3 / (2 * np.pi)]))[0])


def test_identify_orders_and_errors(tmp_path, capsys):
    auto = run_cli_json(capsys, "identify", REFERENCE, "--order", "auto")
    assert auto["model"]["order"] == "0/2"  # BIC picks the true structure
    assert {c["order"] for c in auto["order_candidates"]} >= {"0/1", "0/2", "1/2", "0/3"}
    first = run_cli_json(capsys, "identify", REFERENCE, "--order", "0/1")["model"]
    assert first["frf_fit_percent"] < auto["model"]["frf_fit_percent"] and "k" not in first["params"]
    code, _, err = run_cli(capsys, "identify", REFERENCE, "--order", "3/2")
    assert code == 2 and "--order" in err and len(err.strip().splitlines()) == 1
    code, _, err = run_cli(capsys, "identify", REFERENCE, "--min-coherence", "1.0")
    assert code == 2 and "coherence" in err
    t = np.arange(200) / 10.0
    write_log(tmp_path / "other.mcap", t, np.ones_like(t), t, experiment={"name": "staircase"}, excitation={"value": np.ones_like(t)}, rate_hz=10.0)
    code, _, err = run_cli(capsys, "identify", tmp_path / "other.mcap")
    assert code == 2 and "not a sweep log" in err
    # a sweep log cut before its plan was written: it said "not a sweep log (its experiment metadata does not name
    # 'sweep')", though there is none to name anything
    (tmp_path / "cut.mcap").write_bytes(REFERENCE.read_bytes()[:5000])
    code, _, err = run_cli(capsys, "identify", tmp_path / "cut.mcap")
    assert code == 2 and "no experiment metadata (cut short before it, or not a log of `rig run`)" in err
    # cut before its first window ended: the line named no log ("no complete recorded window in this sweep log")
    (tmp_path / "early.mcap").write_bytes(REFERENCE.read_bytes()[:60_000])
    code, _, err = run_cli(capsys, "identify", tmp_path / "early.mcap")
    assert code == 2 and err.startswith(f"rig identify: error: {tmp_path / 'early.mcap'}: no complete recorded window (6 planned")
    code, _, err = run_cli(capsys, "staticmap", REFERENCE)
    assert code == 2 and err.startswith(f"rig staticmap: error: {REFERENCE}: 6 steady states: too few for any fit")
    with pytest.raises(SystemExit) as exc:
        run_cli(capsys, "identify", REFERENCE, "--bogus")
    assert exc.value.code == 2 and "--bogus" in capsys.readouterr().err


def test_an_unstable_fit_of_the_open_loop_reference_sweep_is_refused_naming_its_pole(capsys):
    """``--order 0/4`` on the reference sweep (open loop, six points 0.03–0.12 Hz): beside the plant's pair the fit puts
    a pair the band does not determine out near 16 rad/s, at +0.04 rad/s, e-fold every 25 s. Its simulation over the
    1727-s record stays finite and was scored (−7.9e26 %) and shown as a model. An open-loop sweep's steady sine
    response shows the plant stable: the fit is refused with one line naming the pole and --order."""
    code, out, err = run_cli(capsys, "identify", REFERENCE, "--order", "0/4")
    assert code == 2 and not out and len(err.strip().splitlines()) == 1
    assert f"{REFERENCE}: motor_V → elevation_rad: the 0/4 fit is refused: its unstable pole at +0.04" in err
    assert "±16.1j rad/s" in err and "1727-s record" in err and "fit fewer poles with --order" in err


def test_a_bug_under_identify_or_delay_is_a_traceback_not_a_message_about_the_log(tmp_path):
    """Only what the data cannot give (``IdentificationError``) becomes a one-line ``LogError``. An order no parser
    lets through — a caller's bug — failed inside the fit with a plain ``ValueError``, and both catches turned it into
    a message about the log: identify blamed the reference log's path, delay said no path had coherent excitation."""
    log = logread.read(REFERENCE)
    with pytest.raises(LogError, match=r"motor_V → elevation_rad: no frequency point has coherence >= 1\.0"):
        identify_sweep(log, min_coherence=1.0)  # the data: still one line naming the path
    with pytest.raises(ValueError, match=r"need n_poles >= 1 and 0 <= n_zeros <= n_poles, got 2, 3") as bug:
        identify_sweep(log, order=(3, 2))
    assert not isinstance(bug.value, RigError)
    rng = np.random.default_rng(5)
    u = np.repeat(rng.choice([-0.5, 0.5], 1000), 2)
    write_log(tmp_path / "prbs.mcap", np.arange(len(u)) / 100.0, u, np.roll(u, 3), experiment={"name": "prbs"}, excitation={"value": u}, rate_hz=100.0)
    with pytest.raises(ValueError, match=r"need n_poles >= 1 and 0 <= n_zeros <= n_poles, got 2, 3") as bug:
        delay_report(logread.read(tmp_path / "prbs.mcap"), order=(3, 2))
    assert not isinstance(bug.value, RigError)


@pytest.fixture(scope="module")
def delayed_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("delay") / "delayed.mcap"
    from rig.cli import main

    assert main(["run", "sweep", "--rig", str(HELICOPTER), "--backend", "lockstep", "--out", str(path), *LINEAR,
                 "--set", "plant.delay_s=0.05", "--set", "experiment.freq_hz=[0.5, 1, 1.5, 2, 2.5, 3, 4, 5]"]) == 0
    return path


def test_delay_of_a_linear_plant_with_50_ms_dead_time(delayed_log, capsys):
    out = run_cli_json(capsys, "delay", delayed_log)
    (path,) = out["paths"]
    assert (path["input"], path["output"], path["method"]) == ("motor_V", "elevation_rad", "model")
    # the FRF has the command's zero-order hold divided out: no half-sample (5 ms) to add
    lo, hi = path["ci95_s"]
    assert lo < 0.05 < hi and hi - lo < 1e-3
    slope = next(e for e in path["estimates"] if e["method"] == "phase-slope")
    assert slope["delay_s"] == pytest.approx(0.05, abs=5e-4)
    ident = run_cli_json(capsys, "identify", delayed_log, "--delay")["model"]
    assert ident["delay_s"] == pytest.approx(0.05, abs=3 * ident["params_std"]["delay_s"] + 1e-5)
    assert ident["params"]["wn_rad_s"] == pytest.approx(20.0, rel=1e-3) and ident["params"]["rho"] == pytest.approx(0.2, rel=2e-3)


def test_delay_on_a_non_sweep_log_with_a_pure_delay_path(tmp_path, capsys):
    rng = np.random.default_rng(4)
    n, fs, lag = 8000, 100.0, 3
    u = np.repeat(rng.choice([-0.5, 0.5], n // 2), 2)
    y = np.concatenate([np.zeros(lag), 2.0 * u[:-lag]]) + rng.normal(0, 0.01, n)
    write_log(tmp_path / "loop.mcap", np.arange(n) / fs, u, y, experiment={"name": "prbs"}, excitation={"value": u}, rate_hz=fs)
    out = run_cli_json(capsys, "delay", tmp_path / "loop.mcap", "--order", "0/1")
    (path,) = out["paths"]  # pitch and travel never move: skipped with a reason
    assert {s["output"] for s in out["skipped"]} == {"pitch_rad", "travel_rad"}
    xcorr = next(e for e in path["estimates"] if e["method"] == "xcorr")
    # y[k] holds u[k−3]; the broadband FRF divides out the hold, the correlation does not (+ half a sample)
    assert xcorr["delay_s"] == pytest.approx(lag / fs, abs=0.2 / fs)


def test_delay_refuses_a_log_whose_input_excited_too_narrow_a_band(capsys):
    """The plant has no delay. The staircase's steps leave 3 coherent points (0.63–0.86 Hz) for the model's 4
    parameters: `rig delay` reported 3.6 s, 95 % [3.5, 3.8] s, exit 0. Now each path is skipped with its reason, named
    once, and the command stops in one line. (The reference landing log, 5 points, reported 78 ms, 95 % [66, 91] ms:
    it is now skipped as a closed loop's, below.)"""
    code, out, err = run_cli(capsys, "delay", ROOT / "logs" / "helicopter-staircase.mcap")
    assert code == 2 and not out and err.count("\n") == 1
    assert "motor_V → elevation_rad: " in err and "coherent frequency points" in err and "too narrow a band" in err
    assert err.count("motor_V → elevation_rad") == 1


def test_delay_skips_every_path_of_a_closed_loop_experiments_log(capsys, tmp_path):
    """The default landing (100 s at 100 Hz) leaves enough coherent points for the count above, but its closed loop
    biases the FRF: `rig delay` reported 70.9 ms, 95 % [59.9, 81.8] ms, exit 0, for a plant without delay (a README
    audit). The check that its model and phase-slope delays exclude each other caught it only while the broadband
    intervals were too narrow: with honest ones (69.9 ms [44.7, 95.1] and 34.2 ms [7.7, 60.8]) they overlap, and
    both miss the plant's 0. A closed-loop experiment's log is skipped as such."""
    # the experiments that say so of themselves (``ExperimentBase.closed_loop``)
    assert {name for name in EXPERIMENTS if experiment_class(name).closed_loop} == {"hold", "disturbance", "landing"}
    log = tmp_path / "land.mcap"
    assert run_cli_json(capsys, "run", "landing", "--rig", HELICOPTER, "--out", log)["stop_reason"] == "completed"
    for landing in (log, ROOT / "logs" / "helicopter-landing.mcap"):
        code, out, err = run_cli(capsys, "delay", landing)
        assert code == 2 and not out and err.count("\n") == 1
        reason = err.split("motor_V → elevation_rad, motor_V → pitch_rad, motor_V → travel_rad: ", 1)[1]
        assert reason.startswith("a landing log: its controller closes the loop (the commands follow the measurements)"), reason
    # each reason once, after the paths it stopped: the gimbal hold's 48 paths had made one line of 12 kB
    code, _, err = run_cli(capsys, "delay", ROOT / "logs" / "gimbal-hold.mcap")
    assert code == 2 and err.count("a hold log: its controller closes the loop") == 1 and len(err) < 500
    assert "(motor1_us → yaw_rad, motor1_us → roll_rad, motor1_us → pitch_rad and 45 more: a hold log:" in err


def test_grouped_reasons_name_each_reason_once_after_its_first_paths():
    assert grouped_reasons([("a → x", "flat"), ("b → x", "short"), ("a → y", "flat")]) == "a → x, a → y: flat; b → x: short"
    five = [(f"u → y{k}", "closed loop") for k in range(5)]
    assert grouped_reasons(five) == "u → y0, u → y1, u → y2 and 2 more: closed loop"


def test_two_delay_estimates_whose_intervals_exclude_each_other_refuse_the_path():
    """``_require_agreement``: the model's and the phase slope's 95 % intervals must overlap (touching is enough)."""
    def estimates(slope_ms: float) -> list[DelayEstimate]:
        return [DelayEstimate(0.010, 0.001, (0.008, 0.012), 0.95, "model", "student-t"),
                DelayEstimate(slope_ms * 1e-3, 0.001, (slope_ms * 1e-3 - 0.002, slope_ms * 1e-3 + 0.002), 0.95, "phase-slope", "student-t")]
    _require_agreement(estimates(13.9))
    _require_agreement(estimates(14.0))
    with pytest.raises(LogError, match=r"the model's delay \(10.0 ms, 95 % \[8.0, 12.0\] ms\) and the phase slope's \(14.1 ms"):
        _require_agreement(estimates(14.1))
    with pytest.raises(LogError, match="exclude each other"):
        _require_agreement(estimates(5.9))
    _require_agreement(estimates(10.0)[:1])  # one estimate: nothing to compare


def test_plant_out_round_trip_through_rig_run(tmp_path, capsys):
    first = run_cli_json(capsys, "identify", REFERENCE, "--plant-out", tmp_path / "fitted.toml")["model"]
    log = tmp_path / "again.mcap"
    code, _, err = run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--backend", "lockstep", "--out", log,
                           "--plant", tmp_path / "fitted.toml", "--set", "rate_hz=10", "--set", "plant.noise_std=0.001", "--set", "plant.seed=9")
    assert code == 0 and err == "", err  # a stable fit loads without a word
    again = run_cli_json(capsys, "identify", log)["model"]
    for name in ("k", "wn_rad_s", "rho"):
        tol = 4 * math.hypot(first["params_std"][name], again["params_std"][name])
        assert abs(again["params"][name] - first["params"][name]) < tol, name
    code, _, err = run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--out", tmp_path / "never.mcap", "--plant", HELICOPTER.parent / "missing.toml")
    assert code == 2 and "--plant" in err


@pytest.mark.parametrize(("unstable", "message"), [('"yes"', "expected true or false, got 'yes'"),
                                                    ("true", "is true, but unstable_poles_rad_s has 0 entries")])
def test_a_plant_file_whose_identification_table_is_malformed_stops_with_one_line_naming_the_key(tmp_path, capsys, unstable, message):
    path = tmp_path / "edited.toml"
    path.write_text('[plant]\nmodel = "linear"\nnum = [1.0]\nden = [1.0, 1.0]\n\n'
                    f'[identification]\nunstable = {unstable}\nunstable_poles_rad_s = []\nrecord_s = 10.0\n')
    code, out, err = run_cli(capsys, "plant", "--rig", HELICOPTER, "--plant", path)
    assert code == 2 and not out and len(err.strip().splitlines()) == 1
    assert f"{path}: identification.unstable: {message}" in err


def test_a_plant_file_with_a_table_no_plant_or_rig_file_has_is_refused_naming_it(tmp_path, capsys):
    """A mistyped ``[identifcation]`` had been ignored: the unstable fit it records then loaded without its warning.
    A rig file is a plant file too (its other tables are a rig file's)."""
    path = tmp_path / "edited.toml"
    path.write_text('[plant]\nmodel = "linear"\nnum = [1.0]\nden = [1.0, -1.0]\n\n'
                    '[identifcation]\nunstable = true\nunstable_poles_rad_s = [1.0]\nrecord_s = 10.0\n')
    code, out, err = run_cli(capsys, "plant", "--rig", HELICOPTER, "--plant", path)
    assert code == 2 and not out and err == (f"rig plant: error: {path}: identifcation: no table of a plant file "
                                             "(plant, identification) or of a rig file (did you mean identification?)\n")
    assert run_cli(capsys, "plant", "--rig", HELICOPTER, "--plant", ROOT / "rigs" / "gimbal-quad.toml")[0] == 0


def test_staticmap_of_seed_table_5_1_and_a_staircase_log(tmp_path, capsys):
    table = run_cli_json(capsys, "staticmap", "--table", "table_5_1", "--plot", tmp_path / "map.png")
    sinusoid = table["fits"][0]
    assert sinusoid["form"] == "sinusoid" and len(table["points"]) == 20
    assert sinusoid["rmse"] == pytest.approx(0.350, abs=0.005)  # the refit of (5.25); the printed one gives 0.68 V
    cubic = next(f for f in table["fits"] if f.get("degree") == 3)
    assert cubic["rmse"] < sinusoid["rmse"] and len(cubic["residuals"]) == 20
    # a staircase: 6 steps of 40 s through a lag with 3 s time constant; the tail averages are settled
    levels = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
    t = np.arange(len(levels) * 400) / 10.0
    u = np.repeat(levels, 400)
    target = 0.3 * np.sin(0.8 * u + 0.1)
    y = target.copy()
    for k in range(1, len(t)):
        y[k] = y[k - 1] + (target[k - 1] - y[k - 1]) * (1 - math.exp(-0.1 / 3.0))
    write_log(tmp_path / "stairs.mcap", t, u, y, experiment={"name": "staircase"}, excitation={"value": u}, rate_hz=10.0)
    out = run_cli_json(capsys, "staticmap", tmp_path / "stairs.mcap", "--x", "input", "--min-plateau-s", "10")
    assert [p["u"] for p in out["points"]] == pytest.approx(levels)
    np.testing.assert_allclose([p["y"] for p in out["points"]], 0.3 * np.sin(0.8 * levels + 0.1), atol=1e-4)
    a, b, c = out["fits"][0]["coef"]
    assert (a, b, c) == (pytest.approx(0.3, abs=1e-3), pytest.approx(0.8, abs=3e-3), pytest.approx(0.1, abs=3e-3))
    code, _, err = run_cli(capsys, "staticmap", "--table", "table_9_9")
    assert code == 2 and "table_9_9" in err


def test_staticmap_from_sweeps_at_several_operating_points(tmp_path, capsys):
    """The seed's static map plant driven at five operating points: the sweep windows' means give back its map."""
    logs = []
    for v in (1.2, 1.6, 2.0, 2.4, 2.8):
        logs.append(tmp_path / f"op{v}.mcap")
        code, _, err = run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--backend", "lockstep", "--out", logs[-1],
                               "--set", "plant.model=helicopter_static_map", "--set", "plant.max_step_s=0.1", "--set", "rate_hz=10",
                               "--set", f"experiment.offset={v}", "--set", "experiment.amplitude=0.01", "--set", "experiment.freq_hz=[0.1]",
                               "--set", "experiment.periods=2", "--set", "experiment.approach_s=5", "--set", "experiment.settle_s=250")
        assert code == 0, err
    out = run_cli_json(capsys, "staticmap", *logs)
    assert [p["source"] for p in out["points"]] == ["sweep-window"] * 5
    a, b, c = out["fits"][0]["coef"]
    # plant: v = A sin(k θ + φ) with table θ = −elevation, A = −3.4302, k = 1.5154, φ = −0.3137
    theta = -np.array([p["y"] for p in out["points"]])
    np.testing.assert_allclose([p["u"] for p in out["points"]], -3.4302 * np.sin(1.5154 * theta - 0.3137), atol=0.02)
    assert (a, b, c) == (pytest.approx(3.4302, rel=0.05), pytest.approx(1.5154, rel=0.05), pytest.approx(0.3137, abs=0.05))


@pytest.mark.parametrize(
    ("experiment", "fragment"),
    [
        ({"name": "sweep"}, "metadata 'experiment': params: missing required key"),
        ({"name": "sweep", "params": {"freq_hz": [1.0]}, "segments": []}, "metadata 'experiment': params.amplitude: missing required key"),
        ({"name": "sweep", "params": "hello", "segments": [1, 2]}, "metadata 'experiment': params: expected a table, got 'hello'"),
    ],
)
def test_a_sweep_log_with_missing_or_odd_metadata_is_one_line(tmp_path, capsys, experiment, fragment):
    t = np.arange(200) / 10.0
    write_log(tmp_path / "odd.mcap", t, np.sin(t), np.cos(t), experiment=experiment, excitation={"value": np.ones_like(t)}, rate_hz=10.0)
    for command in ("identify", "delay", "staticmap"):
        code, _, err = run_cli(capsys, command, tmp_path / "odd.mcap")
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert err.startswith(f"rig {command}: error: {tmp_path / 'odd.mcap'}: {fragment}"), err
