"""Sweep + ``rig identify`` recover the plant for every excitation: open and closed loop, helicopter, linear plant, gimbal.

Runs in lockstep on the seeds' rigs (the helicopter at 10 Hz to keep the
seed's 0.03–0.3 Hz band cheap: 1000 s of plant take ~1.5 s), one short run in
emulated mode, one on the gimbal bench around its attitude hold.
"""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest
from scipy.io import loadmat

from experiments.excitation import Chirp, ChirpParams
from identification.logid import identify_sweep
from rig import logread
from tests.conftest import HELICOPTER, ROOT, run_cli, run_cli_json, stall_tolerant

# Range 1 of seed 003 (6.16): G(s) = b / (s² + a1 s + a2); the rig's operating point 0.1732 V ± 0.025 V stays inside it.
A1, A2, B = 0.061824, 0.2890, 0.1613
HELI = ["--set", "rate_hz=10"]
CHIRP = "experiment.chirp={f_start_hz=0.02, f_stop_hz=0.3, t_rec_s=900.0, t_fade_in_s=20.0, t_fade_out_s=10.0}"
MULTISINE = "experiment.multisine={period_s=100.0, f_min_hz=0.02, f_max_hz=0.2, periods=2}"
EXCITATIONS = {
    "stepped": ["--set", "experiment.freq_hz=[0.05, 0.08, 0.09, 0.12]"],  # four of the dwells around the resonance (0.0856 Hz)
    "chirp": ["--set", "experiment.excitation=chirp", "--set", CHIRP],
    "multisine": ["--set", "experiment.excitation=multisine", "--set", MULTISINE],
}
LINEAR = ["--set", "plant.model=linear", "--set", "plant.num=[400.0]", "--set", "plant.den=[1.0, 8.0, 400.0]",
          "--set", "experiment.offset=0.0", "--set", "experiment.amplitude=0.3", "--set", "experiment.approach_s=0.2"]
LINEAR_EXCITATIONS = {
    "stepped": ["--set", "experiment.freq_hz=[1.0, 2.0, 3.0, 5.0]"],
    "chirp": ["--set", "experiment.excitation=chirp",
              "--set", "experiment.chirp={f_start_hz=0.5, f_stop_hz=10.0, t_rec_s=30.0, t_fade_in_s=1.0, t_fade_out_s=1.0}"],
    "multisine": ["--set", "experiment.excitation=multisine", "--set", "experiment.multisine={period_s=4.0, f_min_hz=0.5, f_max_hz=10.0, periods=3}"],
}


def sweep_and_identify(capsys, tmp_path, rig, *args: str, target: str = "plant") -> tuple[dict, dict]:
    """Run a sweep in lockstep and identify it; (run summary, identification)."""
    log = tmp_path / "sweep.mcap"
    summary = run_cli_json(capsys, "run", "sweep", "--rig", rig, "--backend", "lockstep", "--out", log, *args)
    assert summary["stop_reason"] == "completed" and summary["metrics"]["completed"]
    return summary, run_cli_json(capsys, "identify", log, "--target", target)


# Stated tolerances (relative), from what each estimator can do on this noise-free but encoder-quantized plant:
# stepped and multisine demodulate settled whole periods (≈ exact); the chirp's Welch H1 smears the lightly damped
# resonance (ρ = 0.058) over its 205-s segments, which shows up as extra damping: a1 is its weakest parameter.
TOLERANCE = {"stepped": (0.01, 0.01, 0.01), "chirp": (0.03, 0.01, 0.01), "multisine": (0.01, 0.01, 0.01)}
CLOSED_LOOP_TOLERANCE = {"multisine": (0.03, 0.01, 0.02), "chirp": (0.05, 0.02, 0.02)}


@pytest.mark.parametrize("excitation", sorted(EXCITATIONS))
def test_each_excitation_recovers_the_helicopter_range_1_model(tmp_path, capsys, excitation) -> None:
    summary, ident = sweep_and_identify(capsys, tmp_path, HELICOPTER, *HELI, *EXCITATIONS[excitation])
    assert summary["saturated_cycles"] == 0 and summary["metrics"]["excitation"] == excitation
    assert ident["excitation"] == excitation and ident["input"] == "motor_V" and ident["output"] == "elevation_rad"
    p, (t1, t2, tb) = ident["model"]["params"], TOLERANCE[excitation]
    assert p["a1"] == pytest.approx(A1, rel=t1) and p["a2"] == pytest.approx(A2, rel=t2) and p["b"] == pytest.approx(B, rel=tb)


@pytest.mark.parametrize(("excitation", "injection", "amplitude"), [("multisine", "reference", 0.03), ("chirp", "actuator", 0.03)])
def test_closed_loop_pid_sweep_recovers_the_plant_not_the_loop(tmp_path, capsys, excitation, injection, amplitude) -> None:
    """The rig file's elevation PID around 0.0967 rad; identify's default input is the logged command, estimated
    against the logged excitation (joint input-output for the chirp, periodic parts for the multisine). The range
    is pinned: ±0.03 of excitation drives the PID's command out of range 1 (0.1458–0.2006 V) into its neighbours.
    Tolerances: the encoder's 3-mrad counts are a tenth of the output swing here, and the chirp's Welch bias (above)
    stays."""
    summary, ident = sweep_and_identify(capsys, tmp_path, HELICOPTER, *HELI, *EXCITATIONS[excitation], "--set", "plant.fixed_range=1",
                                        "--set", "experiment.controller=pid", "--set", f"experiment.injection={injection}",
                                        "--set", f"experiment.amplitude={amplitude}")
    assert summary["metrics"]["controller"] == "pid" and summary["metrics"]["injection"] == injection
    p, (t1, t2, tb) = ident["model"]["params"], CLOSED_LOOP_TOLERANCE[excitation]
    assert p["a1"] == pytest.approx(A1, rel=t1) and p["a2"] == pytest.approx(A2, rel=t2) and p["b"] == pytest.approx(B, rel=tb)


# the README's closed-loop multisine: the rig file's PID, the excitation on its reference, range 1 pinned
REFERENCE_LOOP = [*HELI, *EXCITATIONS["multisine"], "--set", "plant.fixed_range=1", "--set", "experiment.controller=pid",
                  "--set", "experiment.injection=reference", "--set", "experiment.amplitude=0.03"]


def test_reference_injection_target_loop_identifies_the_closed_loop(tmp_path, capsys) -> None:
    """``--target loop`` fits r → y: at DC the PID's integrator makes it 1 (the plant's own DC gain is b/a2 = 0.558)."""
    _, ident = sweep_and_identify(capsys, tmp_path, HELICOPTER, *REFERENCE_LOOP, target="loop")
    assert ident["target"] == "loop" and ident["input"].startswith("excitation")
    # the excitation carries no operating point: scored against the simulation's own window means (it read −877 %
    # when the measured mean was taken from the simulation too)
    assert 80 < ident["model"]["fit_percent"] < 100
    frf = ident["frf_plant"]
    lowest = 10 ** (frf["mag_db"][0] / 20)
    # closed loop b ki / (s³ + 1.14 s² + 0.612 s + 0.108) (rig file) at the lowest line, 0.02 Hz
    s = 2j * math.pi * frf["freq_hz"][0]
    expected = abs(B * 0.67 / (s**3 + (A1 + B * 6.7) * s**2 + (A2 + B * 2.0) * s + B * 0.67) * (1 + 2.0 / 0.67 * s))
    assert lowest == pytest.approx(expected, rel=0.05)


def test_a_delayed_fit_that_trades_a_pole_for_the_delay_is_refused_not_a_traceback(tmp_path, capsys) -> None:
    """r → y of the loop above with ``--delay``: in its 0.02–0.2 Hz band the 0/2 fit's second pole and the delay are
    one and the same lag, so the fit sends that pole out to +7e5 rad/s (its FRF cost is the 0/1 fit's to 1e-11),
    where one 0.1-s sample overflows. The closed loop the sweep measured is stable: refused with one line, before any
    simulation; 0/1 with a delay is what the data determine."""
    log = tmp_path / "sweep.mcap"
    run_cli_json(capsys, "run", "sweep", "--rig", HELICOPTER, "--backend", "lockstep", "--out", log, *REFERENCE_LOOP)
    code, out, err = run_cli(capsys, "identify", log, "--target", "loop", "--delay")
    assert code == 2 and not out and len(err.strip().splitlines()) == 1
    assert str(log) in err and "0/2 fit with a fitted delay is refused" in err and "unstable pole" in err and "--order" in err
    model = run_cli_json(capsys, "identify", log, "--target", "loop", "--delay", "--order", "0/1")["model"]
    assert model["stable"] and model["delay_s"] > 0.1 and model["fit_percent"] > 80


# Range 1 with its stiffness reversed, b / (s² + a1 s − 0.05): unstable open loop, a pole at +0.1948 rad/s. The rig
# file's PID holds it: s³ + (a1 + b kd) s² + (a2 + b kp) s + b ki = s³ + 1.14 s² + 0.273 s + 0.108 (1.14 · 0.273 > 0.108),
# the command around 0 V. settle_s: the plan cannot derive it from an unstable plant; 60 s is five of the loop's
# slowest time constants (poles −0.97, −0.083 ± 0.32j without the derivative filter), then a settling period of 100 s.
A2_UNSTABLE = -0.05
UNSTABLE = ["--set", "plant.model=linear", "--set", f"plant.num=[{B}]", "--set", f"plant.den=[1.0, {A1}, {A2_UNSTABLE}]",
            "--set", "experiment.controller=pid", "--set", "experiment.offset=0.0", "--set", "experiment.amplitude=0.1",
            "--set", "experiment.pid.u_min=-0.5", "--set", "experiment.pid.u_max=0.5", "--set", "experiment.settle_s=60.0"]


def test_an_unstable_plant_held_by_the_pid_is_kept_marked_unstable_and_not_scored(tmp_path, capsys) -> None:
    """The plant a closed loop holds may be unstable: the fit recovers its pole and is kept, flagged, with no
    time-domain fit % (simulated open loop on the logged command it grows e^120 over the record: it was scored −2e23 %)."""
    _, ident = sweep_and_identify(capsys, tmp_path, HELICOPTER, *HELI, *EXCITATIONS["multisine"], *UNSTABLE)
    model = ident["model"]
    assert model["fit_percent"] is None and model["unstable"] and not model["stable"]
    [(re, im)] = model["unstable_poles_rad_s"]
    assert re == pytest.approx((-A1 + math.sqrt(A1**2 - 4 * A2_UNSTABLE)) / 2, rel=0.03) and im == 0
    assert model["params"]["a2"] == pytest.approx(A2_UNSTABLE, rel=0.03) and model["frf_fit_percent"] > 95
    code, out, _ = run_cli(capsys, "identify", tmp_path / "sweep.mcap")
    assert code == 0 and "fit unstable: pole at +0.19" in out and "UNSTABLE model" in out and "--order" in out
    report = run_cli_json(capsys, "report", tmp_path / "sweep.mcap", "--out", tmp_path / "report")
    assert "bode" in report["figures"] and "fit 0/2, unstable: pole at +0.19" in (tmp_path / "report" / "index.html").read_text()


def test_the_plant_file_and_mat_of_a_kept_unstable_fit_say_so_and_plant_warns_as_it_loads_it(tmp_path, capsys) -> None:
    """``--plant-out`` and ``--mat`` wrote the kept unstable fit above as any fit, so whoever loaded it later could not
    tell. The plant file now opens with comment lines naming the pole and that it was not scored, its
    ``[identification]`` says the same for programs (the plant registry never sees it), the .mat holds ``unstable``
    and the poles; ``--plant`` still loads it (a plant held by a loop is a plant to simulate) with one line on stderr."""
    sweep_and_identify(capsys, tmp_path, HELICOPTER, *HELI, *EXCITATIONS["multisine"], *UNSTABLE)
    log, plant, mat = tmp_path / "sweep.mcap", tmp_path / "fitted.toml", tmp_path / "fitted.mat"
    model = run_cli_json(capsys, "identify", log, "--plant-out", plant, "--mat", mat)["model"]
    [(re, im)] = model["unstable_poles_rad_s"]
    record_s = identify_sweep(logread.read(log)).record.duration_s
    note = f"pole at +{re:.3g} rad/s grows more than e-fold over the {record_s:.4g}-s record"
    text = plant.read_text()
    assert text.splitlines()[1] == f"# UNSTABLE FIT, NOT SCORED: its {note}" and re == pytest.approx(0.1948, rel=0.03)
    document = tomllib.loads(text)
    assert document["identification"] == {"unstable": True, "unstable_poles_rad_s": [[re, im]], "record_s": record_s}  # no fit_percent
    assert document["plant"]["den"] == model["den"] and re * record_s > 1
    data = loadmat(mat)
    assert data["unstable"].item() == 1 and data["unstable_poles_rad_s"].tolist() == [[complex(re, im)]]
    assert data["record_s"].item() == record_s and data["den"][0].tolist() == model["den"]
    assert math.isnan(data["fit_percent"].item()) and data["frf_fit_percent"].item() == model["frf_fit_percent"]  # not scored: was the FRF's 99 %
    code, out, err = run_cli(capsys, "plant", "--rig", HELICOPTER, "--plant", plant, "--json")
    assert code == 0 and json.loads(out)["model"] == "linear"
    assert err == f"rig: --plant {plant}: an unstable fit that rig identify did not score: its {note}; it diverges unless a loop holds it\n"


def test_an_integrator_is_validated_not_refused_as_unstable(tmp_path, capsys) -> None:
    """0.5 / (s (s + 0.5)) open loop, a stepped sine around 0 V: the 0/2 fit puts the integrator a hair right of 0
    (+8e-5 rad/s when made: e^0.03 over the 313-s record), which no record of that length tells from 0. It is
    simulated and scored like a stable fit."""
    _, ident = sweep_and_identify(capsys, tmp_path, HELICOPTER, *HELI, "--set", "plant.model=linear", "--set", "plant.num=[0.5]",
                                  "--set", "plant.den=[1.0, 0.5, 0.0]", "--set", "experiment.freq_hz=[0.05, 0.08, 0.12, 0.2]",
                                  "--set", "experiment.offset=0.0", "--set", "experiment.amplitude=0.1", "--set", "experiment.settle_s=30.0")
    model = ident["model"]
    assert model["fit_percent"] > 95 and not model["unstable"] and model["unstable_poles_rad_s"] == []
    assert abs(model["params"]["a2"]) < 1e-3 and model["params"]["a1"] == pytest.approx(0.5, rel=0.01)
    # --order auto judges stability over the record too: every candidate's integrator lands a hair right of 0, so the
    # strict test (every pole left of 0) found none stable and fell back to the lowest BIC, a 2/4 fit with a pair at
    # +0.55 ± 1.19j, refused; now a candidate that the record cannot tell from stable is chosen and scored
    auto = run_cli_json(capsys, "identify", tmp_path / "sweep.mcap", "--order", "auto")["model"]
    assert auto["fit_percent"] > 95 and not auto["unstable"]


@pytest.mark.parametrize("excitation", sorted(LINEAR_EXCITATIONS))
def test_each_excitation_recovers_a_known_linear_plant(tmp_path, capsys, excitation) -> None:
    _, ident = sweep_and_identify(capsys, tmp_path, HELICOPTER, *LINEAR, *LINEAR_EXCITATIONS[excitation])
    model = ident["model"]
    rel = 0.02 if excitation == "chirp" else 0.005
    assert model["den"] == pytest.approx([1.0, 8.0, 400.0], rel=rel) and model["num"] == pytest.approx([400.0], rel=rel)


GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
GIMBAL_CHIRP = {"f_start_hz": 0.5, "f_stop_hz": 5.0, "t_rec_s": 6.0, "t_fade_in_s": 0.5, "t_fade_out_s": 0.5}


def hold_table() -> str:
    """The gimbal rig file's [experiment.hold] gains and throttle as an inline table for ``experiment.sweep.hold``."""
    from rig import config

    hold = config.read_document(GIMBAL_QUAD)["experiment"]["hold"]
    return "experiment.hold={" + ", ".join(f"{k} = {hold[k]}" for k in ("kp", "ki", "kd", "throttle_us")) + "}"


HOLD_ON_PITCH = [*sum((["--set", a] for a in ("experiment.controller=hold", "experiment.output=pitch", "experiment.amplitude=0.1",
                                              "experiment.settle_s=1.0", "experiment.approach_s=1.0", "experiment.freq_hz=[0.5]")), [])]


def test_a_reference_swept_through_the_gimbal_attitude_hold_moves_the_attitude(tmp_path, capsys) -> None:
    """The sweep moves the hold's pitch reference ±0.1 rad at 0.5 Hz, and the hold follows it: the closed loop
    passes 0.75 of it, 72° late, here. It did not follow: the hold read a copy of its reference taken when it was
    built, so pitch sat within one encoder count (0.0015 rad peak to peak) while the logged reference swung."""
    log = tmp_path / "hold-reference.mcap"
    summary = run_cli_json(capsys, "run", "sweep", "--rig", GIMBAL_QUAD, "--out", log, "--set", hold_table(), *HOLD_ON_PITCH,
                           "--set", "experiment.input=motor1", "--set", "experiment.injection=reference")
    assert summary["stop_reason"] == "completed" and summary["metrics"]["completed"]
    data = logread.read(log)
    record, sensors = data.channel("/experiment/sweep"), data.channel("/sensors")
    t_ns = record.times_ns()
    recorded = record.column("segment") == "record"
    pitch = sensors.column("pitch_rad")[np.searchsorted(sensors.times_ns(), t_ns)][recorded]
    reference, t = record.column("reference")[recorded], t_ns[recorded] * 1e-9
    assert np.ptp(reference) == pytest.approx(0.2)
    turn = np.exp(-2j * math.pi * 0.5 * t)
    ratio = np.sum((pitch - pitch.mean()) * turn) / np.sum((reference - reference.mean()) * turn)
    assert 0.5 < abs(ratio) < 1.0 and -120 < math.degrees(np.angle(ratio)) < -30


def test_a_gimbal_sweep_without_settle_s_names_its_key_as_every_sweep_error_does(tmp_path, capsys) -> None:
    """The gimbal model has no time constant to derive the settling from: the error names experiment.sweep.settle_s
    (it said experiment.settle_s, unlike the sweep's other keys)."""
    code, _, err = run_cli(capsys, "run", "sweep", "--rig", GIMBAL_QUAD, "--out", tmp_path / "x.mcap", "--set", hold_table(),
                           "--set", "experiment.controller=hold", "--set", "experiment.input=motor1", "--set", "experiment.amplitude=5.0")
    assert code == 2 and err.startswith("rig run: error: experiment.sweep.settle_s: ") and "set settle_s explicitly" in err


@pytest.mark.parametrize(("assignments", "message"), [
    # the hold sets its own operating point: an offset was logged as the operating point and changed nothing
    (["experiment.injection=actuator", "experiment.offset=1700"],
     "experiment.sweep.offset: the hold's throttle_us and reference_rad are its operating point: offset applies to controller 'none' or 'pid'"),
    # without yaw torque (k_m = 0) the mixer leaves yaw uncontrolled: the logged reference swung, yaw sat still
    (["plant.frame.k_m=0.0", "experiment.output=yaw", "experiment.injection=reference"],
     "experiment.sweep.output: reference injection on 'yaw', an axis this mixer cannot control (it controls roll, pitch)"),
    (["plant.frame.k_m=0.0", "experiment.output=yaw", "experiment.injection=controller_output"],
     "experiment.sweep.output: controller_output injection on 'yaw', an axis this mixer cannot control (it controls roll, pitch)"),
])
def test_a_hold_sweep_option_that_would_change_nothing_is_refused(tmp_path, capsys, assignments, message) -> None:
    out = tmp_path / "refused.mcap"
    code, stdout, err = run_cli(capsys, "run", "sweep", "--rig", GIMBAL_QUAD, "--out", out, "--set", hold_table(), *HOLD_ON_PITCH,
                                "--set", "experiment.input=motor1", *sum((["--set", a] for a in assignments), []))
    assert code == 2 and not stdout and not out.exists() and err.strip().splitlines() == [f"rig run: error: {message}"]


@pytest.mark.parametrize("injection", ["reference", "controller_output", "actuator"])
def test_a_hold_sweep_whose_input_the_hold_does_not_drive_is_refused_before_it_runs(tmp_path, capsys, injection) -> None:
    """Every cycle records the command on the input, whatever the injection: with the reference or the controller's
    output excited, an input the hold does not drive ended the run on its first cycle in a KeyError."""
    out = tmp_path / "refused.mcap"
    code, stdout, err = run_cli(capsys, "run", "sweep", "--rig", GIMBAL_QUAD, "--out", out, "--set", hold_table(), *HOLD_ON_PITCH,
                                "--set", "experiment.input=motor", "--set", f"experiment.injection={injection}")
    assert code == 2 and not stdout and not out.exists()
    assert err.strip().splitlines() == ["rig run: error: experiment.sweep.input: 'motor' is not driven by the hold "
                                        "(drives motor1, motor2, motor3, motor4)"]


def test_a_chirp_on_one_esc_around_the_gimbal_attitude_hold(tmp_path, capsys) -> None:
    """ESC motor1 [µs] → pitch on the X quad, open loop impossible (one rotor alone tips the bar onto its stop):
    the hold runs and the chirp is added to motor1's command after the mixer."""
    log = tmp_path / "gimbal.mcap"
    chirp = "experiment.chirp={" + ", ".join(f"{k} = {v}" for k, v in GIMBAL_CHIRP.items()) + "}"
    summary = run_cli_json(capsys, "run", "sweep", "--rig", GIMBAL_QUAD, "--out", log, "--set", hold_table(),
                           *sum((["--set", a] for a in ("experiment.controller=hold", "experiment.input=motor1", "experiment.output=pitch",
                                                         "experiment.amplitude=20.0", "experiment.settle_s=1.0", "experiment.approach_s=1.0",
                                                         "experiment.excitation=chirp", chirp)), []))
    assert summary["stop_reason"] == "completed" and summary["saturated_cycles"] == 0 and summary["metrics"]["completed"]
    data = logread.read(log)
    record, commands = data.channel("/experiment/sweep"), data.channel("/commands")
    t = record.times_ns() * 1e-9
    expected = Chirp.build(ChirpParams(**GIMBAL_CHIRP), 20.0, 2.0, 1.0, "k")  # starts after 1 s approach + 1 s settle
    inside = (t >= 2.0) & (t < expected.t_stop)
    np.testing.assert_allclose(record.column("excitation")[inside], [expected.value(x)[0] for x in t[inside]], atol=1e-9)
    assert set(record.column("injection")) == {"actuator"}
    # The experiment runs from the cycle the supervisor armed (the IMU's first frame, after its 30-ms delay);
    # from then on every command is the recorded one: nothing clamped.
    cycles = logread.cycle_rows(commands)  # not the close's row (the safe values, at the last cycle's time)
    armed = np.isin(commands.times_ns()[cycles], record.times_ns())
    assert 0 < np.argmax(armed) <= 0.040 * 500 and armed[np.argmax(armed):].all()
    np.testing.assert_allclose(commands.column("motor1_us")[cycles][armed], record.column("value"))
    ident = run_cli_json(capsys, "identify", log, "--order", "auto")
    assert ident["excitation"] == "chirp" and ident["frf_method"] == "closed-loop-joint-io" and ident["input"] == "motor1_us"
    assert min(ident["frf"]["freq_hz"]) >= 0.5 and max(ident["frf"]["freq_hz"]) <= 5.0
    assert sum(c >= 0.8 for c in ident["frf"]["coherence"]) >= 3


def test_emulated_and_lockstep_multisines_measure_the_same_plant(tmp_path, capsys) -> None:
    """A 4.4-s plan in emulated mode (ptys, real time) against lockstep on the linear plant 400/(s² + 8 s + 400):
    four lines 1…4 Hz (through the 3.2-Hz resonance) of a 1-s period, two settling periods (8 time constants), two recorded.

    An emulated run in which this shared host stalled the loop so that it skipped ticks, and identify then refused
    the recorded window (rightly: more than 10 % of its cycles skipped, or a longer hole), is run again, up to three
    times in all."""
    short = [*LINEAR, "--set", "experiment.excitation=multisine",
             "--set", "experiment.multisine={period_s=1.0, f_min_hz=1.0, f_max_hz=4.0, periods=2, settle_periods=2}"]
    results = {}
    for backend in ("lockstep", "emulated"):
        log = tmp_path / f"{backend}.mcap"
        tolerant = stall_tolerant(HELICOPTER) if backend == "emulated" else []
        for _ in range(3 if backend == "emulated" else 1):
            summary = run_cli_json(capsys, "run", "sweep", "--rig", HELICOPTER, "--backend", backend, "--out", log, "--overwrite",
                                   *short, *tolerant)
            assert summary["stop_reason"] == "completed"
            code, out, err = run_cli(capsys, "identify", log, "--json")
            if code == 0 or summary["timing"]["skipped_ticks"] == 0:
                break
        assert code == 0, err or out
        results[backend] = json.loads(out)
    lock, emu = results["lockstep"]["frf"], results["emulated"]["frf"]
    assert lock["freq_hz"] == emu["freq_hz"] == pytest.approx([1.0, 2.0, 3.0, 4.0])
    # Stated tolerance: 0.5 dB and 3°, looser than the stepped sine's 0.2 dB / 3° in test_sweep.py: emulated mode applies
    # each command on the emulator's 1-ms grid after a pty round trip with this loaded machine's jitter, and two periods
    # average it less than a stepped dwell; lines up to 10 Hz gave 2 dB and 16° under load, hence the band.
    np.testing.assert_allclose(emu["mag_db"], lock["mag_db"], atol=0.5)
    np.testing.assert_allclose(emu["phase_deg"], lock["phase_deg"], atol=3.0)
    assert results["lockstep"]["model"]["den"] == pytest.approx([1.0, 8.0, 400.0], rel=0.005)
    assert results["emulated"]["model"]["den"] == pytest.approx([1.0, 8.0, 400.0], rel=0.1)
