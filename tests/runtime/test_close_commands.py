"""``/commands`` ends with what the devices were last told: the safe values written as they closed, in a row marked
``closing`` that every reader of cycles leaves out (replay, identification) and every plot of the channel shows."""

from __future__ import annotations

import numpy as np

from identification import logsignals
from rig import logread
from tests.conftest import ROOT, run_cli, run_cli_json, stall_tolerant

GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
BIROTOR_MAESTRO = ROOT / "rigs" / "gimbal-birotor-maestro.toml"
MOTORS = [f"motor{i}_us" for i in range(1, 5)]


def hold_log(capsys, tmp_path) -> logread.Log:
    """A 0.2-s lockstep attitude hold of the gimbal bench (its ESCs commanded near hover while it runs)."""
    out = tmp_path / "hold.mcap"
    code, _, _ = run_cli(capsys, "run", "hold", "--rig", GIMBAL_QUAD, "--out", out, "--set", "experiment.hold.duration_s=0.2")
    assert code == 0
    return logread.read(out)


def test_the_commands_end_with_the_safe_values_written_as_the_devices_closed(capsys, tmp_path) -> None:
    log = hold_log(capsys, tmp_path)
    commands = log.channel("/commands")
    closing = commands.column("closing")
    assert closing[-1] and not closing[:-1].any()
    assert commands.rows == log.meta("summary")["cycles"] + 1
    for name in MOTORS:  # the last cycle ran the motors; the close stopped them (each ESC's safe 1000 µs)
        written, requested = commands.column(name), commands.column(name + "_requested")
        assert written[-2] > 1000.0 and written[-1] == requested[-1] == 1000.0
    t = commands.column("t_ns")
    assert t[-1] >= t[-2] and commands.column("t_tx_ns")[-1] >= t[-1] and not commands.column("saturated")[-1]
    assert logread.cycle_rows(commands).tolist() == (~closing).tolist()
    assert logsignals.signal_fields(log, "/commands") == MOTORS  # the flag is no command signal
    rates = {c["topic"]: c["rate_hz"] for c in run_cli_json(capsys, "info", log.path)["channels"]}
    assert rates["/commands"] == rates["/sensors"] == 500.0  # the cycles' rate


def test_a_device_whose_link_dropped_its_safe_values_is_not_claimed_safe_in_the_close_row(capsys, tmp_path) -> None:
    """The I/O board unplugged as the run closes (its ESCs left to its own watchdog), the Maestro closing as it
    should: the close row holds the tilt servos' safe 0 rad and NaN for the motors, written by nobody."""
    out = tmp_path / "unplugged.mcap"
    code, _, _ = run_cli(capsys, "run", "hold", "--rig", BIROTOR_MAESTRO, "--backend", "emulated", "--out", out,
                         "--set", "experiment.hold.duration_s=1.5", "--set", "devices.ioboard.stale_ms=150",
                         "--set", "devices.imu.stale_ms=500", "--set", "devices.servo.stale_ms=500",
                         "--set", "safety.loop_stall_ms=500", "--fault", "ioboard.unplug@0.5:1.0")
    assert code == 1
    commands = logread.read(out).channel("/commands")
    assert commands.column("closing")[-1]
    for name in ("motor1_us", "motor2_us"):
        assert np.isnan(commands.column(name)[-1]) and np.isnan(commands.column(name + "_requested")[-1])
    for name in ("tilt1_rad", "tilt2_rad"):
        assert commands.column(name)[-1] == commands.column(name + "_requested")[-1] == 0.0


def test_replays_of_a_log_that_ends_with_its_close_row_compare_its_cycles_alone(capsys, tmp_path) -> None:
    """The close row is no cycle's: open loop does not play it back on the last cycle, and the controller replay,
    whose own log ends with one too, matches the source cycle for cycle."""
    source = hold_log(capsys, tmp_path)
    replayed = tmp_path / "replay.mcap"
    report = run_cli_json(capsys, "replay", source.path, "--mode", "controller", "--out", replayed)
    assert report["exact"] is True and report["cycles"] == source.meta("summary")["cycles"]
    played = tmp_path / "played.mcap"
    run_cli_json(capsys, "replay", source.path, "--mode", "open-loop", "--out", played)
    cycles = source.channel("/commands")
    ours = logread.read(played).channel("/commands")
    for name in MOTORS:
        mine, theirs = (ch.column(name)[logread.cycle_rows(ch)] for ch in (ours, cycles))
        assert np.array_equal(mine, theirs)
        assert ours.column(name)[-1] == 1000.0


def test_the_outputs_are_commanded_safe_as_the_loop_ends_not_after_its_clean_up(capsys, tmp_path) -> None:
    """Between a run's last cycle and its devices' close, the loop restores the collector, sums its timing and the
    devices' statistics: 16–27 ms of an emulated 500-Hz hold (36–90 ms on a loaded host), the motors at their last
    command all the while. The loop's end now writes every safe value first: one write more than the cycles' before
    the close, and the close row's time within a few ms of the last cycle's write (0.3–0.4 ms measured)."""
    out = tmp_path / "hold.mcap"
    summary = run_cli_json(capsys, "run", "hold", "--rig", GIMBAL_QUAD, "--backend", "emulated", "--out", out,
                           "--set", "experiment.hold.duration_s=0.5", *stall_tolerant(GIMBAL_QUAD))
    assert summary["stop_reason"] == "completed"
    assert summary["device_stats"]["ioboard"]["commands"] == summary["cycles"] + 1
    commands = logread.read(out).channel("/commands")
    t_ns, t_tx_ns = commands.column("t_ns"), commands.column("t_tx_ns")
    assert commands.column("closing")[-1] and 0 <= t_ns[-1] - t_tx_ns[-2] < 10e6, (t_ns[-1] - t_tx_ns[-2]) * 1e-6
    for name in MOTORS:
        assert commands.column(name)[-1] == 1000.0
