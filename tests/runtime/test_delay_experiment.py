"""The delay experiment end to end: a fractional actuation delay, one at its bound 0, the IMU's measurement delay,
latency, refusals."""

from __future__ import annotations

import pytest

from tests.conftest import HELICOPTER, ROOT, edited_log, run_cli, run_cli_json, set_args, stall_tolerant

GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
# Range 3 pinned (6.18) so a ±0.2-V excitation stays one LTI model (the rig file's ±0.025 V inside range 3 moves the arm
# by a few encoder counts only: a delay-free plant's interval is [0, 3.2] ms). The rig file's train otherwise: 6 steps
# of 50 s, 2 PRBS periods.
HELI_WIDE = ["--set", "plant.fixed_range=3", "--set", "experiment.amplitude=0.2"]


def test_a_delay_between_loop_periods_is_recovered_to_a_tenth_of_a_sample(tmp_path, capsys) -> None:
    # 13.7 ms at 100 Hz is 1.37 samples: the simulator applies the command exactly 13.7 ms after it is written (between
    # cycles), and the output-error fit (exact ZOH with fractional delay) finds it despite the 3.07-mrad encoder counts.
    log = tmp_path / "heli.mcap"
    summary = run_cli_json(capsys, "run", "delay", "--rig", HELICOPTER, "--backend", "lockstep", "--out", log,
                           "--set", "plant.delay_s=0.0137", *HELI_WIDE)
    assert summary["stop_reason"] == "completed" and summary["saturated_cycles"] == 0
    (path,) = summary["metrics"]["paths"]
    assert path["name"] == "motor → elevation" and path["method"] == "output-error"
    assert path["delay_s"] == pytest.approx(0.0137, abs=0.001)
    lo, hi = path["ci95_s"]
    assert lo < 0.0137 < hi and hi - lo < 0.001
    assert path["interval"] == "batch-means"  # 13.63 ms, 95 % [13.18, 14.08] ms: far from the bound 0
    # The fitted model is range 3 of the plant: b / (s² + a1 s + a2) = 0.1866 / (s² + 0.1277 s + 0.2535).
    assert path["model"]["num"] == pytest.approx([0.1866], rel=0.01)
    assert path["model"]["den"] == pytest.approx([1.0, 0.1277, 0.2535], rel=0.02)
    # Lockstep: the board's reply and the command write happen at the cycle's instant on the virtual clock.
    assert summary["metrics"]["rig_latency_s"]["p50"] == summary["metrics"]["rig_latency_s"]["p99"] == 0.0
    # rig delay LOG recomputes the same numbers from the log alone.
    report = run_cli_json(capsys, "delay", log)
    assert report["paths"] == summary["metrics"]["paths"] and report["rig_latency_s"] == summary["metrics"]["rig_latency_s"]


def _rig_file_run(tmp_path, capsys, delay_s: float) -> dict:
    """The path of the rig file's delay run (±0.025 V inside range 3: a few encoder counts) with ``plant.delay_s``."""
    summary = run_cli_json(capsys, "run", "delay", "--rig", HELICOPTER, "--backend", "lockstep", "--out", tmp_path / "heli.mcap",
                           "--set", f"plant.delay_s={delay_s}")
    assert summary["stop_reason"] == "completed"
    (path,) = summary["metrics"]["paths"]
    return path


def test_a_delay_free_plant_s_interval_is_one_sided_from_the_bound(tmp_path, capsys) -> None:
    """The README's run: the batch means had given 0.008 ms, 95 % [−1.551, 1.567] ms, six of its pieces within 0.07 ms
    of the bound 0 (the search started on it, at the FRF fit's delay), two at 2.5 and 5.0 ms. The profile's interval
    reaches down to 0 and up to 3.2 ms, a third of the 10-ms loop period; ``rig delay`` says it is one-sided, in its
    text and JSON."""
    path = _rig_file_run(tmp_path, capsys, 0.0)
    lo, hi = path["ci95_s"]
    assert lo == 0.0 and 0.0 < hi < 0.005, path  # reaches down to the bound, and up less than half a sample
    assert 0.0 <= path["delay_s"] < hi and path["interval"] == "one-sided-profile"
    code, out, _ = run_cli(capsys, "delay", tmp_path / "heli.mcap")
    assert code == 0 and f"95 % [0.000, {hi * 1e3:.3f}] ms (one-sided profile)" in out.splitlines()[0]


@pytest.mark.slow
def test_a_delay_of_a_third_of_a_sample_at_the_rig_file_s_amplitude_is_inside_its_interval(tmp_path, capsys) -> None:
    """3 ms at 100 Hz, 0.3 samples, as the coverage tests' (``test_coverage``): 0.04 ms, 95 % [0, 5.6] ms."""
    path = _rig_file_run(tmp_path, capsys, 0.003)
    lo, hi = path["ci95_s"]
    assert 0.0 <= lo < 0.003 < hi < 0.010, path
    assert path["interval"] in ("profile", "one-sided-profile")


def test_a_whole_sample_delay_is_found_as_well(tmp_path, capsys) -> None:
    summary = run_cli_json(capsys, "run", "delay", "--rig", HELICOPTER, "--backend", "lockstep", "--out", tmp_path / "whole.mcap",
                           "--set", "plant.delay_s=0.03", *HELI_WIDE, "--set", "experiment.steps=2", "--set", "experiment.prbs_periods=1")
    (path,) = summary["metrics"]["paths"]
    assert path["delay_s"] == pytest.approx(0.03, abs=0.001)


def test_the_imu_measurement_delay_on_the_gimbal_is_the_emulated_30_ms(tmp_path, capsys) -> None:
    log = tmp_path / "gimbal.mcap"
    summary = run_cli_json(capsys, "run", "delay", "--rig", GIMBAL_QUAD, "--backend", "lockstep", "--out", log, "--set", "experiment.prbs_periods=1")
    assert summary["stop_reason"] == "completed"
    (path,) = summary["metrics"]["paths"]
    assert path["name"] == "pitch → imu.gyro_y" and path["kind"] == "measurement"
    # [devices.imu.model] delay_s = 0.030 (seed 002: τ_θ); the Razor prints each sample exactly that late, on the 2-ms cycle grid.
    assert path["delay_s"] == pytest.approx(0.030, abs=0.003)
    assert path["ci95_s"][0] < 0.030 < path["ci95_s"][1]
    assert run_cli_json(capsys, "delay", log)["paths"] == summary["metrics"]["paths"]


def test_two_rate_sensors_against_one_angle_sensor_buffer_it_once(tmp_path, capsys) -> None:
    """Both pairs name pitch: its samples went into the buffer once per pair (twice per cycle), and the run's own
    scoring raised on the mismatched lengths (the log scored fine afterwards). (A repeated output did the same; it is
    refused now, as a path named twice.)"""
    log = tmp_path / "shared.mcap"
    summary = run_cli_json(capsys, "run", "delay", "--rig", GIMBAL_QUAD, "--backend", "lockstep", "--out", log,
                           *set_args(['experiment.rate_channels=["imu.gyro_y", "imu.gyro_x"]', 'experiment.angle_channels=["pitch", "pitch"]',
                                      'experiment.outputs=["pitch"]']))
    assert summary["stop_reason"] == "completed" and "error" not in summary
    paths = {p["name"]: p for p in summary["metrics"]["paths"]}
    assert paths["pitch → imu.gyro_y"]["delay_s"] == pytest.approx(0.030, abs=0.003)  # the pair that sees pitch's motion
    assert set(paths) == {"motor1 → pitch", "pitch → imu.gyro_y", "pitch → imu.gyro_x"}
    assert run_cli_json(capsys, "delay", log)["paths"] == summary["metrics"]["paths"]


def test_a_record_that_drives_the_fit_to_an_overflowing_pole_gives_that_path_an_error(tmp_path, capsys) -> None:
    """Two steps and no PRBS: the 0/2 search reached a pole at +1.4e5 rad/s, whose one-sample discretization
    overflowed, and the ValueError escaped the run's scoring (and ``rig delay``) as a traceback. (Holds of 2 s did it
    until the broadband FRF that starts the search had the window's smoothing undone; 3-s holds still do.)"""
    log = tmp_path / "weak.mcap"
    summary = run_cli_json(capsys, "run", "delay", "--rig", HELICOPTER, "--backend", "lockstep", "--out", log, *HELI_WIDE,
                           *set_args(["experiment.steps=2", "experiment.hold_s=3", "experiment.prbs_periods=0",
                                      "experiment.approach_s=1", "experiment.settle_s=1"]))
    assert summary["stop_reason"] == "completed" and "error" not in summary
    (path,) = summary["metrics"]["paths"]
    assert path["delay_s"] is None and path["error"].startswith("the output-error fit diverged: the model with poles ")
    # `rig delay` recomputes the same error; with no path left that gives an estimate it stops in one line (exit 2),
    # as on a broadband log (it printed "no estimate" and exited 0)
    code, out, err = run_cli(capsys, "delay", log)
    assert code == 2 and not out and err.count("\n") == 1
    assert err == f"rig delay: error: {log}: no path of this delay run gives an estimate ({path['name']}: {path['error']})\n"


@pytest.mark.parametrize(
    ("rig", "assignments", "message"),
    [
        (HELICOPTER, ["experiment.amplitude=6.0"], "experiment.delay.amplitude: command range of motor [-5.7172, 6.2828] leaves its limits [-6, 6]"),
        # the offset itself out of range: it named amplitude, whose span around the offset is checked too
        (HELICOPTER, ["experiment.offset=-7.0"], "experiment.delay.offset: command range of motor [-7, 0] leaves its limits [-6, 6]"),
        (GIMBAL_QUAD, ["experiment.mix={motor2 = 2000.0}"],
         "experiment.delay.mix.motor2: command range of motor2 [-6480, 9520] leaves its limits [1000, 2000]"),
        (HELICOPTER, ["experiment.bit_s=0.01"], "experiment.delay.bit_s: 50 Hz is above 40 Hz (0.8 × Nyquist of the 100-Hz loop)"),
        (HELICOPTER, ["experiment.hold_s=0.001"], "experiment.delay.hold_s: 500 Hz is above 40 Hz (0.8 × Nyquist of the 100-Hz loop)"),
        # the count that makes the run long, not the hold it multiplies (it named hold_s)
        (HELICOPTER, ["experiment.steps=400"], "experiment.delay.steps: plans 20157 s, more than --max-duration 14400 s"),
        (HELICOPTER, ["experiment.hold_s=3000"], "experiment.delay.hold_s: plans 18157 s, more than --max-duration 14400 s"),
        (HELICOPTER, ["experiment.prbs_periods=500"], "experiment.delay.prbs_periods: plans 32080 s, more than --max-duration 14400 s"),
        (HELICOPTER, ["experiment.prbs_order=16"], "experiment.delay.prbs_order: plans 65865 s, more than --max-duration 14400 s"),
        (HELICOPTER, ["experiment.bit_s=60"], "experiment.delay.bit_s: plans 15570 s, more than --max-duration 14400 s"),
        (HELICOPTER, ["experiment.order=[3, 2]"], "experiment.delay.order: expected [zeros, poles] with 0 <= zeros <= poles and poles >= 1, got [3, 2]"),
        (HELICOPTER, ["experiment.rate_channels=['pitch']"], "experiment.delay.angle_channels: one angle sensor per rate sensor: 0 for 1"),
        (HELICOPTER, ["experiment.steps=0", "experiment.prbs_periods=0"], "experiment.delay.steps: no excitation: set steps or prbs_periods above 0"),
        # silently one path
        (HELICOPTER, ["experiment.outputs=['elevation', 'elevation']"], "experiment.delay.outputs: lists 'elevation' twice, got ['elevation', 'elevation']"),
        # a mix entry on the input replaced the input's own command: the motor sat still while the fit's u stepped
        (HELICOPTER, ["experiment.mix={motor = 0.0}"],
         "experiment.delay.mix.motor: 'motor' is the input, stepped by itself: mix names the other channels that move with it"),
    ],
)
def test_a_delay_plan_that_fails_a_check_is_refused_naming_the_parameter(tmp_path, capsys, rig, assignments, message) -> None:
    out = tmp_path / "never.mcap"
    code, _, err = run_cli(capsys, "run", "delay", "--rig", rig, "--out", out, *set_args(assignments))
    assert code == 2 and err.strip().endswith(message)
    assert not out.exists()


def test_delay_runs_in_emulated_mode_and_measures_a_real_latency(tmp_path, capsys) -> None:
    log = tmp_path / "emulated.mcap"
    summary = run_cli_json(capsys, "run", "delay", "--rig", HELICOPTER, "--backend", "emulated", "--out", log,
                           "--set", "plant.fixed_range=3", "--set", "experiment.amplitude=0.2", "--set", "experiment.approach_s=0.2",
                           "--set", "experiment.settle_s=0", "--set", "experiment.steps=2", "--set", "experiment.hold_s=0.5",
                           "--set", "experiment.prbs_order=5", "--set", "experiment.bit_s=0.05", "--set", "experiment.n_segments=2",
                           *stall_tolerant(HELICOPTER))
    assert summary["stop_reason"] == "completed"
    latency = summary["metrics"]["rig_latency_s"]
    # Real time: the board's reply is read before the command is written, so every cycle takes > 0 and, here, well under a period.
    assert 0.0 < latency["p50"] <= latency["p99"] < 0.01
    # steps + two PRBS periods at 100 Hz, less the ticks a stall of the shared host skipped (none were measured)
    planned, skipped = (2 * 0.5 + 2 * 31 * 0.05) * 100, summary["timing"]["skipped_ticks"]
    assert planned - skipped - 5 <= latency["cycles"] <= planned + 5
    (path,) = summary["metrics"]["paths"]
    assert path["name"] == "motor → elevation"  # 2.5 s of a 0.5-rad/s plant: an estimate or a reason, either way reported
    assert ("error" in path) or path["delay_s"] is not None


DELAY_LOG = ROOT / "logs" / "gimbal-delay.mcap"


@pytest.mark.parametrize("edit, named", [({"order": [3, 2]}, "params.order: expected [zeros, poles] with 0 <= zeros <= poles"),
                                         ({"n_segments": 1}, "params.n_segments: must be >= 2, got 1"),
                                         ({"rate_channels": ["imu.gyro_y", "imu.gyro_x"]}, "params.angle_channels: one angle sensor per rate sensor")])
def test_a_delay_log_whose_recorded_parameters_the_run_would_refuse_is_a_log_error_naming_them(edit, named, tmp_path, capsys) -> None:
    """``rig delay LOG`` reads the run's parameters back through the run's own checks (``DelayParams.validate``):
    an edited log is one line naming the parameter (an order of 3 zeros over 2 poles, or one segment, got as far as the
    estimators, whose errors were tracebacks)."""
    from identification.delaylog import delay_record
    from rig import logread
    from rig.errors import MetadataError

    assert delay_record(logread.read(DELAY_LOG)).order == (0, 2)  # the log as the run wrote it reads
    log = edited_log(DELAY_LOG, tmp_path / "edited.mcap", "experiment", lambda meta: meta["params"].update(edit))
    with pytest.raises(MetadataError) as raised:
        delay_record(logread.read(log))
    assert str(raised.value).startswith(f"{log}: metadata 'experiment': {named}")
    code, out, err = run_cli(capsys, "delay", log)
    assert code == 2 and not out and err == f"rig delay: error: {raised.value}\n"


@pytest.mark.parametrize(("record", "key", "value", "message"), [
    ("experiment", "excited_s", [1.0], "metadata 'experiment': excited_s: expected 2 items, got 1"),  # was an IndexError traceback
    ("experiment", "excited_s", [3.26, 1.0], "metadata 'experiment': excited_s: must be increasing, got [3.26, 1.0]"),  # IndexError
    ("experiment", "excited_s", [float("nan"), 3.26], "metadata 'experiment': excited_s[0]: must be a finite number, got nan"),
    ("experiment", "excited_s", [-5.0, 1e9], "metadata 'experiment': excited_s: must be >= 0.0, got -5.0"),  # was analysed
    ("experiment", "excited_s", "1-3", "metadata 'experiment': excited_s: expected a list, got '1-3'"),
    ("experiment", "excited_s", None, "metadata 'experiment': excited_s: expected a list, got None"),
    ("experiment", "excited_s", [100.0, 200.0], "no logged cycle inside the excited window excited_s = [100, 200] s (the log holds "),
    ("run", "rate_hz", -100.0, "metadata 'run': rate_hz: must be > 0.0, got -100.0"),  # both were analysed, at that rate
    ("run", "rate_hz", 50.0, "metadata 'run': rate_hz: 50 Hz, but the log's cycles come at 500 Hz"),
    ("run", "rate_hz", "fast", "metadata 'run': rate_hz: expected a number, got 'fast'"),
])
def test_a_delay_log_whose_window_or_rate_was_edited_is_one_line_naming_the_key(record, key, value, message, tmp_path, capsys) -> None:
    log = edited_log(DELAY_LOG, tmp_path / "edited.mcap", record, lambda meta: meta.update({key: value}))
    code, out, err = run_cli(capsys, "delay", log)
    assert code == 2 and not out and err.count("\n") == 1 and err.startswith(f"rig delay: error: {log}: {message}"), err
