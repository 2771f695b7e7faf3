"""Link health: device-vs-host clock drift, serial unplug/replug with reconnection, and ``--fault`` parsing."""

from __future__ import annotations

import json
import re
import os
import termios
import time
import tty

import numpy as np
import pytest
import serial

from drivers.clockdrift import DriftEstimator
from drivers.transport import SerialTransport
from rig import config, faults, logread, session
from rig.commands.run import build_experiment
from rig.errors import ConfigError
from tests.conftest import ROOT, run_cli

GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
DRONECAN = ROOT / "rigs" / "gimbal-quad-dronecan.toml"


def test_drift_estimator_recovers_a_crystal_error_under_receive_jitter() -> None:
    rng = np.random.default_rng(4)
    estimator = DriftEstimator()
    for k in range(2000):  # 20 s at 100 Hz; device clock 73 ppm fast, offset 5 s; 40 µs receive jitter
        t_device = 5_000_000_000 + round(k * 10_000_000 * (1 + 73e-6))
        t_host = k * 10_000_000 + round(abs(rng.normal(0, 40_000)))
        estimator.add(t_host, t_device)
    drift = estimator.result()
    assert drift.samples == 2000 and drift.span_s == pytest.approx(19.99, abs=0.01)
    assert drift.drift_ppm == pytest.approx(73.0, abs=1.0)
    assert 15 < drift.jitter_us < 40  # the half-normal's spread: 40 µs × √(1 − 2/π) = 24 µs
    assert drift.offset_change_us == pytest.approx(73.0 * drift.span_s, rel=0.02)


@pytest.mark.parametrize(("hours", "rate_hz", "ppm"), [(4.0, 250.0, 10_000.0), (1.0, 100.0, 10_000.0), (0.00005, 1000.0, 10_000.0)])
def test_the_jitter_of_a_long_run_with_a_large_drift_is_its_own_not_a_rounding_error(hours, rate_hz, ppm) -> None:
    """Raw sums cancelled once the offset grew to seconds: 4 h (the longest run) at 10 000 ppm (the
    largest emulated crystal error) gave a jitter of 0.000 µs for 5 µs; 1 h at 100 Hz gave 3.8 µs. The numbers
    are numpy's least squares over the same pairs (and a run shorter than the estimator's warm-up: 180 pairs)."""
    rng = np.random.default_rng(7)
    k = np.arange(int(hours * 3600 * rate_hz))
    t_host = np.round(k * 1e9 / rate_hz + rng.normal(0.0, 5_000.0, len(k))).astype(np.int64)
    t_device = (3_000_000_000 + np.round(k * 1e9 / rate_hz * (1 + ppm * 1e-6))).astype(np.int64)
    estimator = DriftEstimator()
    for h, d in zip(t_host.tolist(), t_device.tolist()):
        estimator.add(h, d)
    x = (t_host - t_host[0]) * 1e-9
    y = ((t_device - t_device[0]) - (t_host - t_host[0])) * 1e-3
    slope, intercept = np.polyfit(x, y, 1)
    jitter = float(np.sqrt(np.mean((y - (slope * x + intercept)) ** 2)))
    drift = estimator.result()
    assert drift.drift_ppm == pytest.approx(slope, abs=1e-6 * max(1.0, abs(slope)))
    assert drift.jitter_us == pytest.approx(jitter, rel=1e-3) and jitter == pytest.approx(5.0, rel=0.2)


def test_too_few_samples_give_no_drift() -> None:
    estimator = DriftEstimator()
    estimator.add(0, 0)
    estimator.add(1000, 1000)
    assert estimator.result() is None


def test_a_board_crystal_error_shows_as_its_drift_in_the_run_summary(tmp_path) -> None:
    cfg, doc = config.load(GIMBAL_QUAD, ["experiment.hold.duration_s=2.0", "devices.ioboard.emulated_clock_ppm=120"])
    summary = session.run(cfg, doc, build_experiment("hold", cfg), "lockstep", str(tmp_path / "drift.mcap"))
    clock = summary.device_stats["ioboard"]["clock"]
    assert clock["samples"] == 1001 and clock["drift_ppm"] == pytest.approx(120.0, abs=0.5)
    assert clock["jitter_us"] < 1.0  # lockstep: receive times are exact; only the board's whole-µs stamps remain
    assert summary.device_stats["imu"]["clock"] is None  # the Razor does not stamp its frames
    logged = logread.read(tmp_path / "drift.mcap").meta("summary")["device_stats"]["ioboard"]["clock"]
    assert logged["drift_ppm"] == clock["drift_ppm"]


def test_a_device_clock_jump_is_an_event_and_the_clock_fit_starts_again_after_it(tmp_path) -> None:
    """The fit ran straight across the jump it had reported: a 0.5-s jump of the board's clock at 1 s gave a
    "crystal drift" of 143 923 ppm. The fit now covers the samples after the last jump (``clock_jumps`` counts them)."""
    cfg, doc = config.load(GIMBAL_QUAD, ["experiment.hold.duration_s=2.0", "devices.ioboard.emulated_clock_ppm=120"])
    out = tmp_path / "jump.mcap"
    summary = session.run(cfg, doc, build_experiment("hold", cfg), "lockstep", str(out), faults=[faults.parse("ioboard.clock_jump@1.0:0.5", cfg, "lockstep", 2.0)])
    stats = summary.device_stats["ioboard"]
    events = [r for _, r in logread.read(out).channel("/events").messages if r["kind"] == "device_clock_jump"]
    assert len(events) == 1 and "+500.0 ms" in events[0]["message"] and stats["clock_jumps"] == 1
    assert stats["clock"]["drift_ppm"] == pytest.approx(120.0, abs=0.5) and stats["clock"]["span_s"] == pytest.approx(1.0, abs=0.01)
    assert summary.device_stats["imu"]["clock_jumps"] == 0


def pty_behind_symlink(path: str) -> int:
    master, slave = os.openpty()
    tty.setraw(slave)
    staging = path + ".new"
    os.symlink(os.ttyname(slave), staging)
    os.replace(staging, path)
    os.close(slave)
    return master


def test_an_unplugged_port_is_reported_reads_nothing_and_reconnects_when_it_comes_back(tmp_path) -> None:
    address = str(tmp_path / "ttyACM-board")
    master = pty_behind_symlink(address)
    transport = SerialTransport(address, retry_s=0.02)
    os.write(master, b"hello")
    time.sleep(0.05)
    assert transport.read(0.2) == b"hello"
    os.close(master)  # the cable is pulled
    os.unlink(address)
    assert transport.read(0.05) == b"" and transport.fileno() is None
    transport.write(b"lost")
    assert transport.dropped_write_bytes == 4
    (lost,) = transport.events.drain()
    assert lost.kind == "link_lost" and address in lost.message
    time.sleep(0.05)
    assert transport.read(0) == b"" and transport.reconnects == 0  # still gone: retried, failed quietly
    master = pty_behind_symlink(address)  # plugged back in
    deadline = time.monotonic() + 2.0
    while transport.reconnects == 0 and time.monotonic() < deadline:
        assert transport.read(0.01) == b""
    os.write(master, b"again")
    assert transport.read(0.5) == b"again" and transport.reconnects == 1
    (back,) = transport.events.drain()
    assert back.kind == "link_back" and back.message.endswith("; 4 bytes written meanwhile were dropped")
    os.close(master)  # pulled again, noticed by a write this time: its bytes count in this outage, not the last
    os.unlink(address)
    transport.write(b"12345")
    transport.write(b"67")
    assert transport.dropped_write_bytes == 11
    master = pty_behind_symlink(address)
    deadline = time.monotonic() + 2.0
    while transport.reconnects == 1 and time.monotonic() < deadline:
        transport.read(0.01)
    assert [e.message.endswith("; 7 bytes written meanwhile were dropped") for e in transport.events.drain()
            if e.kind == "link_back"] == [True]
    transport.close()
    os.close(master)


class FailingPort:
    """A pyserial port that fails the way an unplugged adapter does, by call."""

    is_open = True

    def __init__(self, exc: BaseException) -> None:
        self.exc = exc

    @property
    def in_waiting(self) -> int:
        raise self.exc

    def write(self, data: bytes) -> int:
        raise self.exc

    def close(self) -> None:
        raise self.exc


@pytest.mark.parametrize("exc", [serial.SerialException("device disconnected"), OSError(5, "Input/output error"),
                                 termios.error(5, "Input/output error")])
def test_each_of_the_three_errors_pyserial_raises_on_unplug_is_a_lost_link_not_a_crash(tmp_path, exc) -> None:
    address = str(tmp_path / "tty")
    master = pty_behind_symlink(address)
    transport = SerialTransport(address, retry_s=10.0)
    transport._serial.close()
    transport._serial = FailingPort(exc)
    assert transport.read(0) == b""
    (lost,) = transport.events.drain()
    assert lost.kind == "link_lost" and type(exc).__name__ in lost.message
    transport.close()
    os.close(master)


def hold_with_unplug(tmp_path, capsys, *extra: str) -> tuple[int, dict, list[dict], logread.Log]:
    out = tmp_path / "unplug.mcap"
    code, stdout, _ = run_cli(capsys, "run", "hold", "--rig", GIMBAL_QUAD, "--backend", "emulated", "--out", out,
                              "--set", "experiment.hold.duration_s=2.5", "--set", "devices.imu.stale_ms=500",
                              "--set", "safety.loop_stall_ms=500",
                              "--fault", "ioboard.unplug@1.0:0.3", *extra, "--json")
    log = logread.read(out)
    return code, json.loads(stdout), [r for _, r in log.channel("/events").messages], log


def test_a_board_unplugged_for_less_than_its_stale_limit_is_reopened_and_the_run_completes(tmp_path, capsys) -> None:
    code, summary, events, log = hold_with_unplug(tmp_path, capsys, "--set", "devices.ioboard.stale_ms=2000")
    assert code == 0 and summary["stop_reason"] == "completed"
    kinds = [e["kind"] for e in events]
    assert kinds.index("link_lost") < kinds.index("link_back") < kinds.index("reopened")
    lost = next(e for e in events if e["kind"] == "link_lost")["t_ns"] * 1e-9
    back = next(e for e in events if e["kind"] == "reopened")["t_ns"] * 1e-9
    assert 0.95 < lost < 1.2 and 0.25 < back - lost < 1.0  # 0.3 s unplugged, ≤ 0.1 s to retry, the handshake
    t = log.channel("/devices/ioboard/sample").times_ns() * 1e-9
    gap = np.diff(t).max()
    assert 0.25 < gap < 1.0 and t[-1] > 2.3  # samples stopped for the unplug and resumed after the handshake
    assert summary["device_stats"]["ioboard"]["reconnects"] == 1
    assert log.meta("run")["faults"] == [{"device": "ioboard", "kind": "unplug", "at_s": 1.0, "duration_s": 0.3}]


def test_a_board_that_the_replug_resets_stops_the_run_device_restarted_not_loop_stall(tmp_path, capsys) -> None:
    """An Arduino Mega restarts on the open after a replug (DTR) and its bootloader swallows HELLO for ~1 s: the
    repeated handshake blocked the loop past the host watchdog's 500 ms, and the run stopped ``loop_stall`` ("a busy
    machine"), the restart unseen. Now the outputs go safe before that bounded wait, the watchdog does not count it,
    and the board's clock, begun again at 0, stops the run ``device_restarted`` (its encoder zeros are lost)."""
    code, summary, events, log = hold_with_unplug(tmp_path, capsys, "--set", "devices.ioboard.stale_ms=3000",
                                                  "--set", "devices.ioboard.emulated_reset_ms=800")
    kinds = [e["kind"] for e in events]
    assert code == 1 and summary["stop_reason"] == "device_restarted", (summary["stop_reason"], summary["stop_detail"])
    assert "loop_stall" not in kinds and kinds.index("link_back") < kinds.index("reopened") < kinds.index("device_restarted")
    back = next(e for e in events if e["kind"] == "link_back")["t_ns"] * 1e-9
    reopened = next(e for e in events if e["kind"] == "reopened")["t_ns"] * 1e-9
    assert 0.75 < reopened - back < 1.5  # HELLO every 0.25 s through the 0.8-s bootloader
    commands = log.channel("/commands")
    motors = np.array([commands.column(f"motor{i}_us") for i in range(1, 5)])
    written_after = np.asarray(commands.column("t_tx_ns")) * 1e-9 > back  # the reopen's cycle, then the trip's
    assert written_after.sum() >= 2 and np.all(motors[:, written_after] == motors[:, -1:])  # safe, never the hold's
    assert np.any(motors[:, ~written_after] != motors[:, -1:])  # (the hold ran the motors before)
    assert kinds[-2:] == ["outputs_safe", "stop"]


def test_a_board_unplugged_beyond_its_stale_limit_stops_the_run_with_outputs_safe(tmp_path, capsys) -> None:
    code, summary, events, log = hold_with_unplug(tmp_path, capsys, "--set", "devices.ioboard.stale_ms=150")
    assert code == 1 and summary["stop_reason"] == "device_stale" and summary["stop_detail"].startswith("ioboard: no sample for")
    kinds = [e["kind"] for e in events]
    assert kinds.index("link_lost") < kinds.index("device_stale")
    stop_t = next(e for e in events if e["kind"] == "device_stale")["t_ns"] * 1e-9
    assert 1.1 < stop_t < 1.3  # stale_ms 150 after the pull, before the port comes back at 1.3 s
    assert log.finalized


@pytest.mark.parametrize(
    ("spec", "backend", "rig", "fragment"),
    [
        ("ioboard-unplug@1", "emulated", GIMBAL_QUAD, "expected DEVICE.KIND@T[:DURATION]"),
        ("board.unplug@1", "emulated", GIMBAL_QUAD, "no device 'board' (devices: imu, ioboard)"),
        ("ioboard.melt@1", "emulated", GIMBAL_QUAD, "unknown kind 'melt'"),
        ("ioboard.unplug@1", "lockstep", GIMBAL_QUAD, "unplug is injected on backend emulated, not lockstep"),
        ("ioboard.unplug@-1", "emulated", GIMBAL_QUAD, "time must be a finite number of seconds >= 0, got -1"),
        ("ioboard.unplug@1:nan", "emulated", GIMBAL_QUAD, "duration must be a finite number of seconds > 0, got nan"),
        ("ioboard.dropout@0.5:inf", "emulated", GIMBAL_QUAD, "duration must be a finite number of seconds > 0, got inf"),
        ("ioboard.delay@1:1e300", "lockstep", GIMBAL_QUAD, "duration must be at most 1e+06 s (longer than any run), got 1e300"),
        ("esc.unplug@1", "emulated", DRONECAN, "unplug needs a device on its own serial port"),
    ],
)
def test_a_bad_fault_is_one_line_naming_the_option(spec, backend, rig, fragment) -> None:
    cfg, _ = config.load(rig)
    with pytest.raises(ConfigError, match=r"^--fault: ") as info:
        faults.parse(spec, cfg, backend, 10.0)
    assert fragment in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("spec", "why"),
    [
        ("imu.dropout@100", "starts at 100 s, at or after the end of the 1-s plan: it would never fire"),
        ("imu.dropout@0.5:0", "duration must be > 0 s: a dropout of 0 s would never act"),
        ("ioboard.clock_jump@0.5:0", "duration must be > 0 s: a clock_jump of 0 s would never act"),
    ],
)
def test_a_fault_that_can_never_fire_is_refused_before_anything_opens(tmp_path, capsys, spec, why) -> None:
    out = tmp_path / "never.mcap"
    code, stdout, err = run_cli(capsys, "run", "hold", "--rig", GIMBAL_QUAD, "--out", out, "--set", "experiment.hold.duration_s=1",
                                "--fault", spec)
    assert code == 2 and not stdout and err == f"rig run: error: --fault: {spec!r}: {why}\n" and not out.exists()


def test_a_fault_may_start_until_the_plan_ends(tmp_path, capsys) -> None:
    """A dropout from 0.9 s, lasting past the plan's 1-s end, is injected and stops the run (the IMU stale 50 ms
    later); from 1 s it is refused."""
    out = tmp_path / "late.mcap"
    hold = ["run", "hold", "--rig", GIMBAL_QUAD, "--out", out, "--set", "experiment.hold.duration_s=1", "--set", "devices.imu.stale_ms=50"]
    code, stdout, err = run_cli(capsys, *hold, "--fault", "imu.dropout@1:5")
    assert code == 2 and err == "rig run: error: --fault: 'imu.dropout@1:5': starts at 1 s, at or after the end of the 1-s plan: it would never fire\n"
    code, stdout, _ = run_cli(capsys, *hold, "--fault", "imu.dropout@0.9:5", "--json")
    summary = json.loads(stdout)
    assert code == 1 and summary["stop_reason"] == "device_stale" and "imu" in summary["stop_detail"] and out.exists()


def test_a_run_whose_devices_never_opened_has_no_metrics(tmp_path, capsys) -> None:
    """The IMU silent from t = 0: its handshake fails, no cycle runs and no log is written; the summary's metrics were
    the hold's table of nulls (roll, pitch, yaw: rms, max, final), as if a run had been scored. Now ``{}``."""
    out = tmp_path / "never.mcap"
    code, stdout, err = run_cli(capsys, "run", "hold", "--rig", GIMBAL_QUAD, "--out", out, "--json", "--fault", "imu.dropout@0:3",
                                "--set", "devices.imu.open_timeout_ms=300")
    summary = json.loads(stdout)
    assert code == 2 and summary["stop_reason"] == "error" and "did not answer" in summary["error"]
    assert summary["log"] is None and summary["cycles"] == 0 and summary["metrics"] == {} and not out.exists()


def test_a_board_whose_port_is_gone_as_the_run_closes_is_said_not_made_safe(tmp_path, capsys) -> None:
    """The safe command of a closing device whose port is gone is dropped by its link: the log had said
    ``outputs_safe`` for it all the same (an audit found the emulated ESCs left at 1482–1554 µs). Now an
    ``outputs_unsafe`` event, the stop detail and the device's stats say that only its own fail-safe (the board's
    watchdog) can act."""
    out = tmp_path / "unplug.mcap"
    code, stdout, _ = run_cli(capsys, "run", "hold", "--rig", GIMBAL_QUAD, "--backend", "emulated", "--out", out,
                              "--set", "experiment.hold.duration_s=2.5", "--set", "devices.imu.stale_ms=500",
                              "--set", "safety.loop_stall_ms=500", "--set", "devices.ioboard.stale_ms=150",
                              "--fault", "ioboard.unplug@1.0:1.0", "--json")
    summary = json.loads(stdout)
    assert code == 1 and summary["stop_reason"] == "device_stale"
    said = summary["device_stats"]["ioboard"]["outputs_left_unsafe"]
    assert re.fullmatch(r"its link \S+/ioboard was gone as it closed: its safe command was dropped \(\d+ bytes of it\)", said)
    assert summary["stop_detail"].endswith(f"; outputs not made safe: ioboard (motor1, motor2, motor3, motor4): {said}")
    assert summary["device_stats"]["imu"].get("outputs_left_unsafe") is None  # the Razor has no outputs, and its port stayed
    events = [r for _, r in logread.read(out).channel("/events").messages]
    assert [e["kind"] for e in events][-2:] == ["outputs_unsafe", "stop"]  # no outputs_safe: every output is the board's
    assert not logread.read(out).channel("/commands").column("closing").any()  # nor a close row claiming it
    assert "only the devices' own fail-safes, a board's watchdog, can act" in events[-2]["message"]
