"""rig replay: controller mode on the replay backend, open and closed loop on the simulated plant, the replay's log.

The reference logs in logs/ were written by lockstep runs (logs/regenerate.py),
so replaying one against its own plant must give its sensor channels back and
today's unchanged experiment code its commands back, exactly.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from rig import logread, replaycompare
from rig.cli import main
from rig.commands.replay import print_report
from rig.replay import Source
from tests.conftest import HELICOPTER, ROOT, edited_log, run_cli, run_cli_json, run_experiment, stall_tolerant

LOGS = Path(__file__).resolve().parents[2] / "logs"
HOLD = LOGS / "gimbal-hold.mcap"
STAIRCASE = LOGS / "helicopter-staircase.mcap"
BENCH_SWEEP = LOGS / "helicopter-sweep-bench.mcap"
GIMBAL = ROOT / "rigs" / "gimbal-quad.toml"


def test_open_loop_against_its_own_plant_reproduces_every_sensor_channel(capsys):
    report = run_cli_json(capsys, "replay", STAIRCASE, "--mode", "open-loop")
    elevation = next(c for c in report["channels"] if c["name"] == "elevation")
    assert elevation["fit_percent"] >= 99.9 and elevation["max_abs_error"] == 0.0 and elevation["lag_cycles"] == 0
    assert report["min_fit_percent"] >= 99.9 and report["backend"] == "lockstep"
    assert {c["name"] for c in report["channels"]} == {"elevation", "pitch", "travel"}
    assert next(c for c in report["channels"] if c["name"] == "pitch")["fit_percent"] is None  # constant 0 on this plant: no fit


def test_open_loop_against_a_mismatched_plant_drops_the_fit_and_names_the_channel(capsys):
    code, out, _ = run_cli(capsys, "replay", STAIRCASE, "--set", "plant.model=linear", "--set", "plant.num=[0.2]",
                           "--set", "plant.den=[1.0, 0.5, 0.5]")
    assert code == 0
    line = next(line for line in out.splitlines() if line.strip().startswith("elevation"))
    fit = float(line.split("fit")[1].split("%")[0])
    assert fit < 90.0, line
    assert "(elevation)" in out.splitlines()[-1]  # min fit … (elevation)


def test_controller_mode_matches_the_logged_commands_and_a_changed_gain_does_not(capsys):
    # Bit for bit only on the CPU kind that wrote the log: the mixer's pseudo-inverse (LAPACK) differs in its last bits
    # between CPU kinds (4.5e-13 µs between the logs' machine and an AVX2 one); a changed gain moves commands by ≫ 1e-9 µs.
    same = run_cli_json(capsys, "replay", HOLD, "--mode", "controller")
    assert same["backend"] == "replay"
    assert set(same["max_abs_command_error"]) == {"motor1", "motor2", "motor3", "motor4"}
    assert max(same["max_abs_command_error"].values()) <= 1e-9
    assert same["cycles"] == np.count_nonzero(logread.cycle_rows(logread.read(HOLD).channel("/commands")))  # not the closing row
    changed = run_cli_json(capsys, "replay", HOLD, "--mode", "controller", "--set", "experiment.kd=[0.5284, 0.15, 1.178]")
    assert changed["exact"] is False and set(changed["differing_channels"]) == {"motor1", "motor2", "motor3", "motor4"}
    assert min(changed["max_abs_command_error"].values()) > 1e-3


def test_controller_mode_on_the_helicopter_sweep_matches_exactly(capsys):
    report = run_cli_json(capsys, "replay", BENCH_SWEEP, "--mode", "controller")
    assert report["max_abs_command_error"] == {"motor": 0.0} and report["max_abs_requested_error"] == {"motor": 0.0}
    code, out, _ = run_cli(capsys, "replay", BENCH_SWEEP, "--mode", "controller", "--set", "experiment.amplitude=0.02")
    assert code == 0 and "commands differ on: motor" in out


def test_closed_loop_reproduces_trajectory_and_metrics(capsys):
    report = run_cli_json(capsys, "replay", STAIRCASE, "--mode", "closed-loop")
    assert report["min_fit_percent"] >= 99.9
    metrics = {m["key"]: m for m in report["metrics"]}
    assert metrics["levels.0.mean"]["abs_diff"] == 0.0 and metrics["levels.1.mean"]["original"] > 0.1
    moved = run_cli_json(capsys, "replay", STAIRCASE, "--mode", "closed-loop", "--set", "plant.fixed_range=6")
    assert {m["key"]: m for m in moved["metrics"]}["levels.0.mean"]["abs_diff"] > 0.01


def test_identify_plant_out_replay_matches_the_identification_validation_fit(capsys, tmp_path):
    """identify → --plant-out → replay on the noisy, quantized, delayed bench-like sweep: the replay's whole-record fit
    agrees with the identification's own time-domain validation fit on the record windows (92.5 % and 91.0 % when made)."""
    plant = tmp_path / "fitted.toml"
    ident = run_cli_json(capsys, "identify", BENCH_SWEEP, "--plant-out", plant)
    report = run_cli_json(capsys, "replay", BENCH_SWEEP, "--plant", plant)
    assert report["plant"] == str(plant)
    elevation = next(c for c in report["channels"] if c["name"] == "elevation")
    assert abs(elevation["fit_percent"] - ident["model"]["fit_percent"]) < 3.0, (elevation, ident["model"]["fit_percent"])
    assert elevation["fit_percent"] < 99.0  # the noise the fitted plant has not got


def test_replay_log_names_its_source_and_keeps_the_schemas(capsys, tmp_path):
    out, plot = tmp_path / "replay.mcap", tmp_path / "replay.png"
    report = run_cli_json(capsys, "replay", STAIRCASE, "--mode", "closed-loop", "--out", out, "--plot", plot)
    assert report["log"] == str(out) and plot.stat().st_size > 10_000
    replayed, source = logread.read(out), logread.read(STAIRCASE)
    assert replayed.meta("replay") == {"source": str(STAIRCASE), "mode": "closed-loop", "plant": "log", "overrides": []}
    assert replayed.meta("rig")["document"]["replay"]["source"] == str(STAIRCASE)
    fields = {"/sensors": ["t_ns", "t_rx_ns", "elevation_rad", "pitch_rad", "travel_rad"],
              "/commands": ["t_ns", "motor_V", "motor_V_requested", "saturated", "t_tx_ns"]}
    for topic, names in fields.items():  # the same fields, cycle for cycle (through logread's stable API only)
        for name in names:
            lengths = {len(log.channel(topic).column(name)[logread.cycle_rows(log.channel(topic))]) for log in (replayed, source)}
            assert len(lengths) == 1, (topic, name)
    code, _, err = run_cli(capsys, "replay", STAIRCASE, "--out", out)
    assert code == 2 and "--out" in err and "already exists" in err
    # a replay of the replay: its own document's replay table does not get in the way
    assert run_cli_json(capsys, "replay", out, "--mode", "controller")["exact"] is True


def test_failed_start_writes_nothing(capsys, tmp_path):
    out = tmp_path / "replay.mcap"
    code, _, err = run_cli(capsys, "replay", STAIRCASE, "--mode", "closed-loop", "--out", out, "--set", "experiment.levels=[9.0]")
    assert code == 2 and "experiment.staircase" in err and not out.exists()
    with pytest.raises(SystemExit) as refused:  # the parser's: rig run's --backend does not list replay (rig replay's)
        main(["run", "sweep", "--rig", str(HELICOPTER), "--backend", "replay", "--out", str(out)])
    err = capsys.readouterr().err
    assert refused.value.code == 2 and not out.exists()
    assert err == ("rig run: error: argument --backend: replay plays a log back: use `rig replay LOG --mode controller` "
                   "(see rig run --help)\n")


def test_a_log_without_channel_metadata_is_refused_in_one_line(capsys, tmp_path):
    bad = tmp_path / "bad.mcap"
    shutil.copy(STAIRCASE, bad)
    bad.write_bytes(bad.read_bytes()[:200])  # cut inside the header records
    code, _, err = run_cli(capsys, "replay", bad)
    assert code == 2 and str(bad) in err and len(err.strip().splitlines()) == 1


LANDING = LOGS / "helicopter-landing.mcap"


@pytest.mark.parametrize(("record", "edit", "modes", "message"), [
    ("channels", lambda meta: meta["specs"][0].update(direction="sideways"), ("open-loop", "controller"),
     "metadata 'channels': specs[0].direction: expected one of ['sensor', 'command'], got 'sideways'"),  # named neither log nor record
    ("channels", lambda meta: meta.update(specs="x"), ("open-loop",), "metadata 'channels': specs: expected a list, got 'x'"),
    ("experiment", lambda meta: meta.pop("name"), ("open-loop", "closed-loop"), "metadata 'experiment': name: missing required key"),  # KeyError
    ("metrics", lambda meta: meta.update(metrics="x"), ("closed-loop",), "metadata 'metrics': metrics: expected a table, got 'x'"),  # compared nothing
])
def test_an_edited_record_that_replay_reads_is_one_line_naming_its_key(capsys, tmp_path, record, edit, modes, message):
    log = edited_log(LANDING, tmp_path / "edited.mcap", record, edit)
    for mode in modes:
        code, out, err = run_cli(capsys, "replay", log, "--mode", mode)
        assert code == 2 and not out and err == f"rig replay: error: {log}: {message}\n", (mode, err)


@pytest.mark.parametrize("mode", ["sideways"])
def test_unknown_mode_is_refused(capsys, mode):
    with pytest.raises(SystemExit):
        run_cli(capsys, "replay", STAIRCASE, "--mode", mode)


@pytest.fixture
def cut_hold(capsys, tmp_path) -> tuple[Path, Path]:
    """A 6-s lockstep hold (``whole``) and a copy cut inside a chunk holding IMU samples (``cut``: that chunk is lost, a
    damaged record), the last such cut that leaves the IMU's samples ending 0.2 s before /sensors' do (the writer's
    chunks differ from run to run: a cut that left the two ending together replayed to the end, not stale).

    A lockstep run sends each channel's rows in blocks of at least 250 (``rig.session.rows_per_block``): the
    reference hold's 200 IMU samples (2 s at 100 Hz) are all in its last chunk, so no cut of it leaves a part of
    them. Cutting where the chunks say, not at a fraction of the bytes, keeps the test off the writer's layout.
    """
    whole, cut = tmp_path / "whole.mcap", tmp_path / "cut.mcap"
    run_experiment(capsys, whole, "hold", GIMBAL, "experiment.duration_s=6.0")
    with open(whole, "rb") as f:
        index = make_reader(f).get_summary()
    imu = next(c.id for c in index.channels.values() if c.topic == "/devices/imu/sample")
    data = whole.read_bytes()
    for start in sorted((c.chunk_start_offset for c in index.chunk_indexes if imu in c.message_index_offsets), reverse=True):
        cut.write_bytes(data[: start + 100])
        left = logread.read(cut)
        imu_rows, sensor_rows = (left.channel(topic).column("t_ns") for topic in ("/devices/imu/sample", "/sensors"))
        # the IMU must end well before /sensors does (by more than its 60-ms staleness) for the replay to run out of it
        if len(imu_rows) and sensor_rows[-1] - imu_rows[-1] > 200_000_000:
            return whole, cut
    raise AssertionError(f"no cut of {whole} inside an IMU chunk leaves its samples ending 0.2 s before /sensors'")


def test_a_cut_log_replays_up_to_its_damage_and_says_so(capsys, cut_hold):
    """A hold's log cut inside a chunk of IMU samples: they end before /sensors does; the controller replay
    runs out of them (its IMU goes stale), matches every command up to there, names the damage and does not fail."""
    whole_log, cut = cut_hold
    source = logread.read(cut)
    imu_end_s = source.channel("/devices/imu/sample").column("t_ns")[-1] * 1e-9
    assert imu_end_s < source.channel("/sensors").column("t_ns")[-1] * 1e-9  # what made the replay fail before
    code, out, err = run_cli(capsys, "replay", cut, "--mode", "controller", "--json")
    report = __import__("json").loads(out)
    assert code == 0, err
    assert report["damage"] == source.damage and report["compared_up_to_s"] == pytest.approx(imu_end_s)
    assert report["stopped_by_damage"] and report["stop_reason"] == "device_stale"
    assert max(report["max_abs_command_error"].values()) <= 1e-9  # as the whole log (see above)
    whole = run_cli_json(capsys, "replay", whole_log, "--mode", "controller")
    assert whole["damage"] is None and whole["compared_up_to_s"] is None and not whole["stopped_by_damage"]


def test_a_recovered_copy_of_a_cut_log_replays_as_the_cut_log_does(capsys, tmp_path, monkeypatch, cut_hold):
    """``rig recover``'s copy is finalized and reads intact, but holds only what the cut left: read as an undamaged
    log, its controller replay ran out of data, stopped ``device_stale`` and exited 1 (a regression), and ``rig info``
    showed nothing lost. Its ``recovered`` record now counts as the copy's damage."""
    cut, copy = cut_hold[1], tmp_path / "copy.mcap"
    run_cli_json(capsys, "recover", cut, "--out", copy)
    original = run_cli_json(capsys, "replay", cut, "--mode", "controller")
    code, out, err = run_cli(capsys, "replay", copy, "--mode", "controller", "--json")
    report = json.loads(out)
    assert code == 0, err
    assert report["stopped_by_damage"] and report["compared_up_to_s"] == original["compared_up_to_s"]
    (lost,) = logread.read(cut).damaged  # the cut, inside a record
    assert report["damage"] == (f"recovered from {cut}, which lost bytes {lost.start}–{lost.end}: {lost.what}; "
                                f"recovered from {cut}, which was not finalized: its recording was interrupted")
    monkeypatch.setenv("COLUMNS", "1000")  # rich wraps at the terminal's width, inside a long path too
    code, out, _ = run_cli(capsys, "info", copy)
    assert code == 0 and f"recovered from {cut}, which was not finalized: its recording was interrupted" in out and "finalized: True" in out


def test_a_lost_chunk_in_the_middle_ends_the_comparison_at_the_hole(capsys, tmp_path):
    holed = tmp_path / "holed.mcap"
    data = bytearray(STAIRCASE.read_bytes())
    with open(STAIRCASE, "rb") as f:
        summary = make_reader(f).get_summary()
    sensors = next(c.id for c in summary.channels.values() if c.topic == "/sensors")
    chunks = [c for c in summary.chunk_indexes if sensors in c.message_index_offsets]  # chunks holding /sensors rows
    chunk = chunks[len(chunks) // 2]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF  # inside a chunk: its CRC fails and its rows are lost
    holed.write_bytes(bytes(data))
    source = logread.read(holed)
    assert source.damage is not None
    t = source.channel("/sensors").column("t_ns")
    gap = int(np.argmax(np.diff(t)))
    assert np.diff(t)[gap] > 10 * np.median(np.diff(t))  # a hole in /sensors
    report = run_cli_json(capsys, "replay", holed, "--mode", "open-loop")
    assert report["compared_up_to_s"] <= t[gap] * 1e-9 + 1e-12
    elevation = next(c for c in report["channels"] if c["name"] == "elevation")
    assert elevation["fit_percent"] >= 99.9 and elevation["max_abs_error"] == 0.0  # as the whole log: nothing past the hole


def cut_before_first_sample(log: Path, topic: str, out: Path) -> Path:
    """``log`` cut short at the start of the first chunk holding a message of ``topic``: none of its rows are intact."""
    with open(log, "rb") as f:
        summary = make_reader(f).get_summary()
    channel = next(c.id for c in summary.channels.values() if c.topic == topic)
    start = min(i.chunk_start_offset for i in summary.chunk_indexes if channel in i.message_index_offsets)
    out.write_bytes(log.read_bytes()[:start])
    return out


def test_a_log_cut_before_any_device_sample_replays_up_to_its_damage(capsys, tmp_path):
    """A fresh 2-s hold log cut where the IMU's first samples begin (they are written in later chunks than /sensors):
    open and closed loop compare every intact row of what they read; the controller replay, which needs the IMU's
    samples, is refused in one line."""
    run_experiment(capsys, tmp_path / "hold.mcap", "hold", GIMBAL, "experiment.hold.duration_s=2")
    cut = cut_before_first_sample(tmp_path / "hold.mcap", "/devices/imu/sample", tmp_path / "cut.mcap")
    source = logread.read(cut)
    assert source.damage is not None and source.channel("/devices/imu/sample").rows == 0
    sensors_end_s, commands_end_s = (source.channel(t).column("t_ns")[-1] * 1e-9 for t in ("/sensors", "/commands"))
    assert min(sensors_end_s, commands_end_s) > 0.5
    code, out, err = run_cli(capsys, "replay", cut)  # the text report
    assert code == 0 and not err and f"compared up to {min(sensors_end_s, commands_end_s):.3f} s" in out
    report = run_cli_json(capsys, "replay", cut, "--mode", "open-loop")
    assert report["compared_up_to_s"] == pytest.approx(min(sensors_end_s, commands_end_s))
    assert report["min_fit_percent"] >= 99.9 and all(c["rows"] > 0 for c in report["channels"])
    closed = run_cli_json(capsys, "replay", cut, "--mode", "closed-loop")  # reads /sensors alone
    assert closed["compared_up_to_s"] == pytest.approx(sensors_end_s) and not closed["stopped_by_damage"]
    code, _, err = run_cli(capsys, "replay", cut, "--mode", "controller")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "nothing to replay" in err and "/devices/imu/sample" in err


def test_a_sensor_channel_without_comparable_rows_is_printed_as_such(capsys):
    """Rows up to before the first cycle: no channel has a row to compare (fit and error None), and the text report
    says so per channel instead of formatting None."""
    source = Source.read(str(HOLD))
    channels = replaycompare.sensor_fits(source.log, source.log, source.specs, 500.0, until_ns=-1)
    assert channels and all(c["rows"] == 0 and c["max_abs_error"] is None and c["fit_percent"] is None for c in channels)
    print_report({"mode": "open-loop", "source": str(HOLD), "experiment": "playback", "backend": "lockstep", "plant": "log",
                  "stop_reason": "completed", "cycles": 0, "speed_x": 1.0, "source_stop_reason": None, "damage": None, "channels": channels,
                  "min_fit_percent": None})
    lines = capsys.readouterr().out.splitlines()[1:]
    assert len(lines) == len(channels) and all(line.split()[1:] == ["no", "rows", "compared"] for line in lines)


def fit_file(path: Path, den: list[float]) -> Path:
    """A ``rig identify --plant-out`` file (``export.plant_file``) of ``0.16 / den`` on motor → elevation, judged over a
    20-s record: unstable if ``den`` has a pole growing more than e-fold in 20 s."""
    from identification.export import FitVerdict, plant_file
    from identification.model import TfModel

    model = TfModel((0.16,), tuple(den))
    verdict = FitVerdict.of(model.unstable_poles(20.0), 20.0, None if model.unstable_poles(20.0) else 97.0)
    path.write_text(plant_file(model, verdict, "made for a test", input="motor", output="elevation"))
    return path


UNSTABLE_DEN = [1.0, 0.06, -0.05]  # a pole at +0.196 rad/s: e-fold in 5 s, e^4 over the record


def test_an_unstable_fit_is_refused_open_loop_in_one_line_before_anything_runs(capsys, tmp_path):
    """Open loop the logged commands drive the plant and nothing holds it (sensor limits dropped): the unstable fit of
    a closed-loop sweep diverged and was scored (−1.7e10 % on such a sweep), exit 0, after one warning line."""
    plant, out = fit_file(tmp_path / "unstable.toml", UNSTABLE_DEN), tmp_path / "replay.mcap"
    code, stdout, err = run_cli(capsys, "replay", STAIRCASE, "--plant", plant, "--out", out)
    assert code == 2 and not stdout and not out.exists()
    assert err == (f"rig replay: error: {plant}: --plant: an unstable fit that rig identify did not score: its pole at +0.196 rad/s "
                   "grows more than e-fold over the 20-s record; open loop the logged commands drive it and nothing holds it, so "
                   "it diverges (replay --mode closed-loop if the logged experiment holds the plant, or give --allow-unstable to "
                   "replay it open loop anyway)\n")


def test_allow_unstable_replays_it_and_the_report_says_the_fits_are_not_meaningful(capsys, tmp_path):
    plant = fit_file(tmp_path / "unstable.toml", UNSTABLE_DEN)
    code, stdout, err = run_cli(capsys, "replay", STAIRCASE, "--plant", plant, "--allow-unstable", "--json")
    report = json.loads(stdout)
    assert code == 0 and report["stop_reason"] == "completed" and report["meaningful"] is False
    assert report["not_meaningful_because"].startswith(f"--plant {plant}: an unstable fit that rig identify did not score: its pole at +0.196")
    assert report["not_meaningful_because"].endswith("so it diverges: the fits say nothing about the model")
    assert err.count("\n") == 1 and err.startswith(f"rig: --plant {plant}: an unstable fit")
    code, stdout, _ = run_cli(capsys, "replay", STAIRCASE, "--plant", plant, "--allow-unstable")
    assert code == 0 and stdout.splitlines()[-1] == f"NOT MEANINGFUL: {report['not_meaningful_because']}"


def test_a_stable_fit_replays_open_loop_meaningfully_and_an_unstable_one_loads_with_a_warning_in_closed_loop(capsys, tmp_path):
    """A stable fit: no warning, ``meaningful``. Closed loop the experiment's loop may hold an unstable plant (or the
    sensor limits, kept in that mode, stop the run), so it is not refused: one warning line, as ``rig run --plant`` gives."""
    stable = fit_file(tmp_path / "stable.toml", [1.0, 0.06, 0.29])
    code, stdout, err = run_cli(capsys, "replay", STAIRCASE, "--plant", stable, "--json")
    assert code == 0 and not err and json.loads(stdout)["meaningful"] is True and json.loads(stdout)["not_meaningful_because"] is None
    unstable = fit_file(tmp_path / "unstable.toml", UNSTABLE_DEN)
    code, stdout, err = run_cli(capsys, "replay", STAIRCASE, "--mode", "closed-loop", "--plant", unstable, "--json")
    report = json.loads(stdout)  # the staircase holds nothing: the kept sensor limits stop it, exit 1, as a run would be
    assert code == 1 and report["stop_reason"] == "envelope_trip" and report["stop_detail"].startswith("elevation = ")
    assert err == (f"rig: --plant {unstable}: an unstable fit that rig identify did not score: its pole at +0.196 rad/s grows more "
                   "than e-fold over the 20-s record; it diverges unless a loop holds it\n")


def test_a_sweep_whose_settling_was_derived_replays_its_logged_plan_against_an_unstable_fit(capsys, tmp_path):
    """The bench sweep derived its settling from the logged plant (223.5 s). Replayed against an unstable fit, the
    settling was derived again from the fit, which has no time constant, and both modes were refused before running
    (exit 2, ``experiment.settle_s: linear: not asymptotically stable``), against the README: the logged plan runs."""
    unstable = fit_file(tmp_path / "unstable.toml", UNSTABLE_DEN)
    code, stdout, _ = run_cli(capsys, "replay", BENCH_SWEEP, "--mode", "controller", "--plant", unstable, "--json")
    report = json.loads(stdout)  # the controller sees the logged sensors: the plant is not simulated at all
    assert code == 0 and report["exact"] and report["duration_s"] == pytest.approx(Source.read(BENCH_SWEEP).log.meta("summary")["duration_s"])
    code, stdout, _ = run_cli(capsys, "replay", BENCH_SWEEP, "--mode", "closed-loop", "--plant", unstable, "--json")
    report = json.loads(stdout)  # the sweep holds nothing: the kept sensor limits stop it, exit 1
    assert code == 1 and report["stop_reason"] == "envelope_trip" and report["stop_detail"].startswith("elevation = ")


@pytest.fixture
def ctrl_c_in_the_loop():
    """Ctrl-C as the CLI's handlers deliver it (``rig.loop.STOP.request``), once the replay's loop runs."""
    import threading
    import time

    from rig import loop

    def press() -> None:
        deadline = time.monotonic() + 120
        while not loop.STOP.in_loop and time.monotonic() < deadline:
            time.sleep(0.0005)
        loop.STOP.request("SIGINT")

    thread = threading.Thread(target=press, daemon=True)
    thread.start()
    yield
    thread.join(timeout=130)
    loop.STOP.pending = None  # (a request that landed after the last cycle must not stop the next test's loop)


@pytest.mark.parametrize("command", [["replay", str(BENCH_SWEEP)], ["replay-ci", "--logs", str(LOGS)]])
def test_ctrl_c_during_a_replay_stops_the_command_as_interrupted_not_as_a_regression(capsys, ctrl_c_in_the_loop, command):
    """The interrupted replay's run summary read as a replay that had not completed: ``rig replay`` printed a full
    report and exited 1, ``rig replay-ci`` counted a failure and went on to the next log."""
    code, out, err = run_cli(capsys, *command, "--json")
    assert code == 130 and json.loads(out) == {"command": command[0], "error": "interrupted"}


def test_an_emulated_run_that_skipped_ticks_replays_exactly_through_its_controller(capsys, tmp_path):
    """A wall-clock log: a 30-ms host stall at 0.6 s skips ~15 ticks, and every sample is stamped as its cycle reads
    it, after the cycle's scheduled time. The controller replay runs the logged cycles (the skipped ticks skipped
    again) and hands each sample to the cycle that took it: every command matches exactly. Before, the replay gave
    each sample to the first cycle scheduled after its receive time, one cycle late, and ran the skipped ticks: the
    motors differed by 520 µs; and the device times ran ~0.35 ms ahead of the cycles' (two origins)."""
    log = tmp_path / "emulated.mcap"
    summary = run_cli_json(capsys, "run", "hold", "--rig", GIMBAL, "--backend", "emulated", "--out", log,
                           *stall_tolerant(GIMBAL), "--set", "experiment.hold.duration_s=1.5", "--fault", "loop.stall@0.6:0.03")
    assert summary["stop_reason"] == "completed" and summary["timing"]["skipped_ticks"] >= 10
    source = logread.read(log)
    timing, sensors = source.channel("/loop/timing"), source.channel("/sensors")
    ended_ns = (np.asarray(timing.column("t_ns")) + np.asarray(timing.column("start_error_ns"))
                + np.asarray(timing.column("compute_ns")))
    assert np.array_equal(timing.column("t_ns"), sensors.column("t_ns"))
    # one origin: no cycle saw a sample received after it had ended
    assert np.all(np.asarray(sensors.column("t_rx_ns")) <= ended_ns)
    report = run_cli_json(capsys, "replay", log, "--mode", "controller")
    assert report["stop_reason"] == "completed" and report["cycles"] == summary["cycles"]
    assert report["exact"], report["max_abs_command_error"]
    # open loop plays every tick up to the last logged cycle (at most 1.5 s: 751 ticks); it stopped after as many
    # ticks as the log has rows, ~15 short of its end
    ticks = int(sensors.column("t_ns")[-1]) // 2_000_000 + 1
    open_loop = run_cli_json(capsys, "replay", log, "--mode", "open-loop")
    assert open_loop["cycles"] == ticks >= summary["cycles"] + 10 and open_loop["duration_s"] == pytest.approx(ticks / 500)


def test_a_run_that_stopped_early_replays_up_to_where_it_stopped(capsys, tmp_path):
    """A 3-s hold whose IMU drops out at 1 s trips device_stale at 1.05 s. The closed-loop replay (no fault injected)
    ran the whole 3-s plan and compared runs of different lengths; now every mode ends at the source's last cycle. The
    controller replay, fed the same samples, trips as its source did, there: it reproduced the run (exit 0; it was
    exit 1)."""
    log = tmp_path / "dropout.mcap"
    code, out, _ = run_cli(capsys, "run", "hold", "--rig", GIMBAL, "--out", log, "--json", "--set", "experiment.hold.duration_s=3",
                           "--fault", "imu.dropout@1.0:5")
    source = json.loads(out)
    assert code == 1 and source["stop_reason"] == "device_stale"
    last_s = logread.read(log).channel("/sensors").column("t_ns")[-1] * 1e-9
    assert 1.0 < last_s < 1.2
    for mode in ("open-loop", "closed-loop", "controller"):
        code, out, err = run_cli(capsys, "replay", log, "--mode", mode, "--json")
        report = json.loads(out)
        assert code == 0, (mode, err)
        assert report["source_stop_reason"] == "device_stale" and report["ended_with_source_s"] == pytest.approx(last_s)
        assert report["duration_s"] == pytest.approx(last_s + 1 / 500), mode
    assert report["stop_reason"] == "device_stale" and report["ended_as_source"] and report["exact"]
    # the same trip earlier (a tighter staleness limit) did not reproduce the run
    code, out, _ = run_cli(capsys, "replay", log, "--mode", "controller", "--json", "--set", "devices.imu.stale_ms=30")
    report = json.loads(out)
    assert code == 1 and report["stop_reason"] == "device_stale" and not report["ended_as_source"]
    assert report["duration_s"] < last_s


def test_an_experiment_parameter_is_refused_in_open_loop_where_no_experiment_runs(capsys):
    """Open loop plays the logged commands back: `--set experiment.bogus=1` (and any real parameter) was accepted and
    changed nothing, exit 0; closed loop refused the unknown key. Now open loop refuses every experiment key."""
    for key in ("experiment.bogus=1", "experiment.hold.kp=[1, 1, 1]"):
        code, out, err = run_cli(capsys, "replay", HOLD, "--mode", "open-loop", "--set", key)
        assert code == 2 and not out and err.count("\n") == 1
        assert err.startswith(f"rig replay: error: {key.split('=')[0]}: open loop plays the logged commands back")
    assert run_cli_json(capsys, "replay", HOLD, "--mode", "open-loop", "--set", "plant.noise_std=0.0")["stop_reason"] == "completed"


def test_a_controller_replay_planning_past_its_log_runs_out_of_logged_data(capsys):
    """Today's hold planned 3 s against a 2-s log: the replay ended with the logged cycles and said completed (exit 0),
    cutting the plan short without a word. It runs on past the log, whose devices then go stale: a regression."""
    code, out, _ = run_cli(capsys, "replay", HOLD, "--mode", "controller", "--json", "--set", "experiment.duration_s=3")
    report = json.loads(out)
    assert code == 1 and report["stop_reason"] == "device_stale" and report["duration_s"] > 2.002


def test_a_one_cycle_log_replays_open_loop(capsys, tmp_path):
    """A 1-ms hold logs one cycle, at t = 0: open loop planned 0 s ("replay.duration_s: plans a run of 0 s"), though
    the other modes replay it. It replays its one cycle, as the source ran it (never armed: prearm_failed)."""
    log = tmp_path / "one.mcap"
    run_cli(capsys, "run", "hold", "--rig", GIMBAL, "--out", log, "--set", "experiment.hold.duration_s=0.001")
    assert logread.read(log).channel("/sensors").rows == 1
    code, out, err = run_cli(capsys, "replay", log, "--mode", "open-loop", "--json")
    report = json.loads(out)
    assert report["cycles"] == 1 and report["stop_reason"] == "prearm_failed" and report["ended_as_source"], err


def test_a_run_whose_last_ticks_were_skipped_replays_the_same_cycles(capsys, tmp_path):
    """A host stall over the plan's end: the source completed, its last ticks skipped. The controller replay ran them
    (one cycle more than the source, 670 against 669, in a CI run); it skips them too, as its summary's ticks say."""
    log = tmp_path / "late.mcap"
    summary = run_cli_json(capsys, "run", "hold", "--rig", GIMBAL, "--backend", "emulated", "--out", log,
                           *stall_tolerant(GIMBAL), "--set", "experiment.hold.duration_s=1.0", "--fault", "loop.stall@0.98:0.03")
    last_tick = int(logread.read(log).channel("/sensors").column("t_ns")[-1]) // 2_000_000
    assert summary["stop_reason"] == "completed" and last_tick < 500  # the 1.0-s tick (500) was skipped
    report = run_cli_json(capsys, "replay", log, "--mode", "controller")
    assert report["stop_reason"] == "completed" and report["cycles"] == summary["cycles"] and report["exact"]


def test_a_log_whose_rig_had_a_table_nothing_read_still_replays(capsys, tmp_path) -> None:
    """Rig files may no longer hold ``[experiment.NAME]`` tables that nothing reads (``config.DATA_TABLES``); a log
    written before that (``rigs/birotor-sim.toml`` had ``[experiment.inner_loop]``) still replays, without that table
    in its replay's rig. A ``--set`` into such a table is refused, as on a rig file."""
    def add_unread_table(rig: dict) -> None:
        rig["document"]["experiment"]["inner_loop"] = {"kp_z": 16.0, "kd_z": 8.0}

    old = edited_log(STAIRCASE, tmp_path / "old.mcap", "rig", add_unread_table)
    assert logread.read(old).meta("rig")["document"]["experiment"]["inner_loop"] == {"kp_z": 16.0, "kd_z": 8.0}
    result = run_cli_json(capsys, "replay", old, "--mode", "closed-loop", "--out", tmp_path / "r.mcap")
    assert result["stop_reason"] == "completed" and result["min_fit_percent"] >= 99.9
    assert "inner_loop" not in logread.read(tmp_path / "r.mcap").meta("rig")["document"]["experiment"]
    code, _, err = run_cli(capsys, "replay", old, "--mode", "closed-loop", "--out", tmp_path / "s.mcap",
                           "--set", "experiment.inner_loop.kp_z=1")
    assert code == 2 and "experiment.staircase.inner_loop: unknown key" in err
