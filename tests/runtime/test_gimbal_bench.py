"""The gimbal bench end to end: two devices at different rates, attitude hold, a silent device, `rig emulate`."""

from __future__ import annotations

import gc
import json
import math
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drivers.emulator_process import Emulators, WorldClock
from drivers.ioboard import codec
from drivers.ioboard.device import from_rig as ioboard_from_rig
from drivers.razor import codec as razor
from drivers.transport import SerialTransport
from experiments.base import experiment_class
from plants import registry
from rig import config, logread, schema, session
from tests.conftest import ROOT, emulators_served, run_cli, run_cli_json, stall_tolerant

QUAD = ROOT / "rigs" / "gimbal-quad.toml"
BIROTOR = ROOT / "rigs" / "gimbal-birotor.toml"
TEN_DEG = math.radians(10.0)
OFF_LEVEL = f"plant.initial_angles_rad=[{TEN_DEG}, {TEN_DEG}, {TEN_DEG}]"


def hold(capsys, tmp_path, rig, backend, *extra):
    out = tmp_path / f"{rig.stem}-{backend}.mcap"
    tolerant_args = stall_tolerant(rig) if backend == "emulated" else []
    summary = run_cli_json(capsys, "run", "hold", "--rig", rig, "--backend", backend, "--out", out, "--set", OFF_LEVEL, *tolerant_args, *extra)
    return summary, out


@pytest.mark.parametrize("rig", [QUAD, BIROTOR], ids=["quad", "birotor"])
def test_hold_in_lockstep_brings_every_axis_within_1_degree_from_10_off(capsys, tmp_path, rig) -> None:
    summary, out = hold(capsys, tmp_path, rig, "lockstep")
    assert summary["stop_reason"] == "completed" and summary["log"] == str(out)
    for axis in ("roll", "pitch", "yaw"):
        assert summary["metrics"][axis]["final_abs_error_rad"] < math.radians(1.0), axis
        assert summary["metrics"][axis]["max_abs_error_rad"] > math.radians(9.0), axis  # it did start 10° off
    info = run_cli_json(capsys, "info", out)
    rates = {c["topic"]: c["rate_hz"] for c in info["channels"]}
    cfg, _ = config.load(rig)
    assert rates["/devices/imu/sample"] == pytest.approx(cfg.devices["imu"].rate_hz, rel=0.01)
    for topic in ("/devices/ioboard/sample", "/sensors", "/commands"):
        assert rates[topic] == pytest.approx(cfg.rate_hz, rel=1e-6), topic
    for name in ("ioboard", "imu"):
        device = info["devices"][name]
        assert device["parse_errors"] == device["crc_errors"] == device["timeouts"] == 0, name
    # The metrics come from the log's own record: recompute the final error from /sensors.
    sensors = logread.read(out).channel("/sensors")
    t = sensors.times_ns() * 1e-9
    tail = t > t[-1] - 1.0
    source = cfg.experiment["hold"].get("attitude", "encoders")
    if source == "encoders":
        for axis in ("roll", "pitch", "yaw"):
            final = np.mean(np.abs(sensors.column(f"{axis}_rad")[tail]))
            assert final == pytest.approx(summary["metrics"][axis]["final_abs_error_rad"], abs=2e-3)


def test_hold_against_emulated_devices_agrees_with_lockstep(capsys, tmp_path) -> None:
    short = ("--set", "experiment.duration_s=6")
    lock, lock_log = hold(capsys, tmp_path, QUAD, "lockstep", *short)
    emu, emu_log = hold(capsys, tmp_path, QUAD, "emulated", *short)
    assert emu["stop_reason"] == "completed"
    assert emu["device_stats"]["imu"]["parse_errors"] == 0 and emu["device_stats"]["ioboard"]["crc_errors"] == 0
    # Tolerance: the emulated devices answer on the wall clock — the board's reply takes about 1 ms over
    # the pty (lockstep: 0), IMU frames land a loop period earlier or later, a few cycles overrun on this
    # shared 2-core machine. A lockstep run with 1 ms of extra input delay differs from the plain one by
    # 1.05° on the pitch bar (the fastest axis, J = 0.0092 kg·m²) while the attitude swings through 10°,
    # and a loaded machine's skipped ticks add more (2.5° seen with the suite running twice over): 4° during
    # the transient — a wrong sign, unit or a 10-ms timing error would differ by far more. Once settled (t > 4 s) the axes sit still inside their bearings' Coulomb
    # band — on the pitch bar ±1.06° (0.004 N·m over kp 0.216 N·m/rad) until the integral breaks it loose —
    # so where each run stops depends on its path: 0.6° (7 counts; 0.26° seen), and the final errors agree
    # to 0.25°.
    a, b = logread.read(lock_log).channel("/sensors"), logread.read(emu_log).channel("/sensors")
    ta, tb = a.times_ns() * 1e-9, b.times_ns() * 1e-9
    for axis in ("roll", "pitch", "yaw"):
        ya, yb = a.column(f"{axis}_rad"), np.interp(ta, tb, b.column(f"{axis}_rad"))
        # Until the board's first reply a channel has no value (NaN in /sensors): on a loaded machine the emulated
        # board can miss the first cycles' reply budget (seen in CI: two cycles). Compare from its first value.
        first = tb[np.argmax(np.isfinite(b.column(f"{axis}_rad")))]
        assert first < 0.05, axis
        inside = (ta <= tb[-1]) & (ta >= first)
        assert np.max(np.abs(ya - yb)[inside]) < math.radians(4.0), axis
        settled = inside & (ta > 4.0)
        assert np.max(np.abs(ya - yb)[settled]) < math.radians(0.6), axis
        assert abs(lock["metrics"][axis]["final_abs_error_rad"] - emu["metrics"][axis]["final_abs_error_rad"]) < math.radians(0.25)


def test_hold_of_the_birotor_against_emulated_devices_completes(capsys, tmp_path) -> None:
    # Pitch, held through the tilt servos, is the slowest axis: 0.99° off at 8 s in lockstep, 0.76° at 10 s. (At 8 s
    # this test passed only while ticks skipped after overruns made emulated runs last longer than planned.)
    summary, out = hold(capsys, tmp_path, BIROTOR, "emulated", "--set", "experiment.duration_s=10")
    assert summary["stop_reason"] == "completed"
    assert summary["device_stats"]["imu"]["parse_errors"] == summary["device_stats"]["ioboard"]["crc_errors"] == 0
    for axis in ("roll", "pitch", "yaw"):
        assert summary["metrics"][axis]["final_abs_error_rad"] < math.radians(1.0), axis
    servo = logread.read(out).channel("/commands").column("tilt1_rad")
    assert np.abs(servo).max() > 0.01  # pitch and yaw were held through the tilt servos


def _run_with_event(tmp_path, at_s: float, action) -> tuple[session.RunSummary, logread.Log]:
    """A 3-s lockstep hold on the quad rig; ``action(backend)`` runs at virtual time ``at_s``."""
    cfg, doc = config.load(QUAD, ["experiment.hold.duration_s=3"])
    cls = experiment_class("hold")
    experiment = cls(schema.load(cls.params_class, cfg.experiment["hold"], "experiment.hold"), registry.build(cfg.plant))
    original = session.open_backend

    def opened(*args, **kwargs):
        backend = original(*args, **kwargs)
        backend.clock.schedule(round(at_s * 1e9), lambda: action(backend))
        return backend

    session.open_backend = opened
    try:
        summary = session.run(cfg, doc, experiment, "lockstep", str(tmp_path / "run.mcap"))
    finally:
        session.open_backend = original
    return summary, logread.read(tmp_path / "run.mcap")


def test_a_silent_imu_stops_the_run_naming_it_while_the_board_still_answers(tmp_path) -> None:
    def unplug_imu(backend) -> None:
        backend.emulators["imu"].state.streaming = False  # the firmware stops printing frames

    summary, log = _run_with_event(tmp_path, 1.0, unplug_imu)
    assert summary.stop_reason == "device_stale"
    assert summary.stop_detail.startswith("imu: no sample for ") and "stale_ms 60" in summary.stop_detail
    # The IMU's last frame came at ≤ 1.0 s; the run stopped once it was 60 ms old, never before.
    assert 1.05 <= summary.duration_s <= 1.08
    board = summary.device_stats["ioboard"]
    assert board["samples"] == summary.cycles and board["timeouts"] == 0  # the other device kept answering
    assert log.finalized and log.meta("summary")["stop_reason"] == "device_stale"
    assert [r["kind"] for _, r in log.channel("/events").messages][-3:] == ["device_stale", "outputs_safe", "stop"]


def test_a_silent_board_stops_the_run_naming_it_while_the_imu_streams(tmp_path) -> None:
    def unplug_board(backend) -> None:
        backend.emulators["ioboard"].feed = lambda data: b""  # the board stops answering anything

    summary, _ = _run_with_event(tmp_path, 1.0, unplug_board)
    assert summary.stop_reason == "device_stale" and summary.stop_detail.startswith("ioboard: ")
    assert summary.device_stats["ioboard"]["timeouts"] >= 24  # one per cycle of the 50-ms limit at 500 Hz
    assert summary.device_stats["imu"]["samples"] >= 100  # it streamed all along


def test_every_experiment_prints_stop_reason_log_and_metrics(capsys, tmp_path) -> None:
    helicopter = ROOT / "rigs" / "helicopter.toml"
    fast = ["--set", "plant.model=linear", "--set", "plant.num=[400.0]", "--set", "plant.den=[1.0, 8.0, 400.0]",
            "--set", "experiment.freq_hz=[5.0]", "--set", "experiment.settle_s=0.2", "--set", "experiment.offset=0"]
    runs = {
        "sweep": ["--rig", helicopter, *fast],
        "hold": ["--rig", QUAD, "--set", "experiment.duration_s=0.5"],
    }
    for name, args in runs.items():
        out = tmp_path / f"{name}.mcap"
        summary = run_cli_json(capsys, "run", name, *args, "--out", out)
        assert summary["stop_reason"] == "completed" and summary["log"] == str(out)
        assert isinstance(summary["metrics"], dict) and summary["metrics"], name
        assert logread.read(out).meta("summary")["metrics"] == summary["metrics"]
        if name == "sweep":
            assert summary["metrics"]["completed_frequencies"] == 1
            assert summary["metrics"]["recorded_s"] == pytest.approx(3 / 5.0)  # 3 periods of 5 Hz (rigs/helicopter.toml)


def test_rig_emulate_says_what_output_no_one_read_it_dropped_as_it_stops() -> None:
    """An IMU streaming ~30 KB/s of text angles that no one reads for 2 s overflows its pty (~22 KB): the emulator
    drops the rest, as a tty does, and ``rig emulate`` says how much as it stops (``--json``: a last line)."""
    process = subprocess.Popen([sys.executable, "-m", "rig.cli", "emulate", "--rig", str(QUAD), "--json",
                                "--set", "devices.imu.baud=1000000", "--set", "devices.imu.rate_hz=1000.0"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert set(json.loads(process.stdout.readline())["devices"]) == {"ioboard", "imu"}
        time.sleep(2.0)
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=10) == 0
        dropped = json.loads(process.stdout.readline())["dropped_bytes"]
        assert dropped["ioboard"] == 0 and dropped["imu"] > 5_000  # ~60 KB sent in 2 s, less what the pty held (~22 KB)
        assert process.stderr.read().strip() == (f"rig emulate: stopped; its ports are closed (output no one read, dropped: "
                                                 f"imu {dropped['imu']} bytes)")
    finally:
        if process.poll() is None:
            process.kill()


@pytest.mark.parametrize("rig", ["birotor-sim", "quadrotor-sim"])
def test_rig_emulate_of_a_rig_without_devices_is_refused_at_once(capsys, rig) -> None:
    """It had printed 'serving; Ctrl-C to stop' (``--json``: ``{"devices": {}, "buses": {}}``) and served nothing until
    a signal came."""
    code, out, err = run_cli(capsys, "emulate", "--rig", ROOT / "rigs" / f"{rig}.toml")
    assert (code, out) == (2, "") and err == (f"rig emulate: error: --rig: {ROOT / 'rigs' / f'{rig}.toml'} has no [devices.NAME]: "
                                              "nothing to emulate (a plant-only rig is for rig plant and the simulations)\n")


def test_rig_emulate_serves_each_device_on_its_own_pty_until_ctrl_c(tmp_path) -> None:
    process = subprocess.Popen([sys.executable, "-m", "rig.cli", "emulate", "--rig", str(QUAD), "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        served = json.loads(process.stdout.readline())
        table = served["devices"]
        assert {n: (d["protocol"], d["transport"]) for n, d in table.items()} == {"ioboard": ("ioboard", "serial"), "imu": ("razor", "serial")}
        assert served["buses"] == {}  # no device of this rig is on a bus
        cfg, _ = config.load(QUAD)
        board = ioboard_from_rig(cfg, "ioboard", SerialTransport(table["ioboard"]["address"]), time.monotonic_ns)
        board.open()
        board.begin_cycle()
        deadline = time.monotonic() + 2.0
        samples = []
        while not samples and time.monotonic() < deadline:
            select.select([board.transport.fileno()], [], [], 0.05)
            samples = board.poll()
        assert samples and set(samples[0].values) == {"yaw", "roll", "pitch"}
        board.close()
        # A third-party reader sees the Razor's power-up output: text angles, streaming.
        decoder = razor.RazorDecoder()
        with SerialTransport(table["imu"]["address"], 57600) as imu:
            while time.monotonic() < deadline + 2.0 and not any(isinstance(e, razor.Angles) for e in decoder.events()):
                decoder.receive_data(imu.read(0.1))
        assert decoder.stats.frames >= 1
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=10) == 0
        # Nothing dropped: the board's replies were read, and the IMU's ~1.5 KB/s of text angles fit the pty's ~22 KB.
        assert json.loads(process.stdout.readline()) == {"dropped_bytes": {"ioboard": 0, "imu": 0}}
        assert process.stderr.read().strip() == "rig emulate: stopped; its ports are closed"
        assert not any((Path(entry["address"]).parent).exists() for entry in table.values())
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def test_the_emulators_leave_the_collector_little_to_scan_while_they_serve() -> None:
    """Built, the emulators freeze what lives (the imports, the world): a full collection while they serve scans only
    what came after, ~1 ms instead of the ~60 ms that made the first bench run against ``rig emulate`` go stale."""
    _, document = config.load(QUAD)
    emulators = Emulators(document, 0.001, WorldClock())
    try:
        assert gc.isenabled()
        assert gc.get_freeze_count() > 20 * len(gc.get_objects())
    finally:
        emulators.close()
    assert gc.get_freeze_count() == 0


def test_help_of_emulate_and_a_missing_rig_fail_cleanly(capsys) -> None:
    code, _, err = run_cli(capsys, "emulate", "--rig", "rigs/none.toml")
    assert code != 0 and "no such rig file" in err and len(err.strip().splitlines()) == 1


CAN_RIG = ROOT / "rigs" / "gimbal-quad-dronecan.toml"


def test_hold_on_the_can_bus_rig_in_lockstep(capsys, tmp_path) -> None:
    """CANopen encoders and DroneCAN ESCs share one bus (the lockstep in-process bus) with the Razor on serial."""
    summary, out = hold(capsys, tmp_path, CAN_RIG, "lockstep", "--set", "experiment.duration_s=8")
    assert summary["stop_reason"] == "completed"
    for axis in ("roll", "pitch", "yaw"):
        assert summary["metrics"][axis]["final_abs_error_rad"] < math.radians(1.0), axis
    info = run_cli_json(capsys, "info", out)
    rates = {c["topic"]: c["rate_hz"] for c in info["channels"]}
    for encoder in ("enc_yaw", "enc_roll", "enc_pitch"):
        assert rates[f"/devices/{encoder}/sample"] == pytest.approx(500.0, rel=1e-3), encoder
    assert rates["/devices/esc/sample"] == pytest.approx(4 * 50.0, rel=0.02)  # four nodes' Status at 50 Hz each
    assert all(d["parse_errors"] == d["crc_errors"] == 0 for d in info["devices"].values())


def test_hold_on_the_can_bus_rig_over_slcan_against_emulated_nodes(capsys, tmp_path) -> None:
    summary, _ = hold(capsys, tmp_path, CAN_RIG, "emulated", "--set", "experiment.duration_s=1")
    assert summary["stop_reason"] == "completed"
    stats = summary["device_stats"]
    assert stats["esc"]["samples"] >= 100 and all(stats[e]["samples"] >= 100 for e in ("enc_yaw", "enc_roll", "enc_pitch"))
    assert all(d["parse_errors"] == d["crc_errors"] == 0 for d in stats.values())


def test_rig_emulate_names_each_can_bus_with_the_address_its_bus_table_takes() -> None:
    """Without ``--json``: a line per device, then one per ``[buses.X]`` (its transport, address and devices)."""
    process = subprocess.Popen([sys.executable, "-m", "rig.cli", "emulate", "--rig", str(CAN_RIG)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        lines = []
        while not lines or lines[-1] != "serving; Ctrl-C to stop":
            lines.append(process.stdout.readline().strip())
    finally:
        process.terminate()
        process.wait(timeout=10)
    esc = next(line for line in lines if line.startswith("esc: "))
    address = esc.rsplit(" at ", 1)[1]
    assert esc == f"esc: dronecan_esc over slcan at {address}"
    assert [line for line in lines if line.startswith("buses.")] == [f"buses.can0: slcan at {address} (esc, enc_yaw, enc_roll, enc_pitch)"]


def test_a_bench_run_on_the_can_bus_drops_what_queued_before_its_loop(capsys, tmp_path) -> None:
    """The bench backend against ``rig emulate`` (nodes streaming since it started; the bus as an SLCAN adapter):
    the ~0.15 s of frames that queue between opening the bus and the loop's start are taken in before t = 0 and
    dropped, not decoded inside the first cycle (13–49 ms there, past the 10-ms host watchdog: 7 of 10 such runs
    stopped ``loop_stall`` at cycle 1). The log starts with the run: the first 2 ms hold about one Status per ESC
    and one position per encoder (bounds with room for an emulator that falls a few ms behind on this shared
    machine), where the backlog put 16–24 Status and ~70 positions each."""
    with emulators_served(CAN_RIG) as served:
        table, can0 = served["devices"], served["buses"]["can0"]
        assert sorted(can0["devices"]) == ["enc_pitch", "enc_roll", "enc_yaw", "esc"] and list(served["buses"]) == ["can0"]
        assert can0["address"] == table["esc"]["address"] and can0["transport"] == "slcan"
        summary = run_cli_json(capsys, "run", "hold", "--rig", CAN_RIG, "--backend", "bench", "--out", tmp_path / "b.mcap",
                               "--set", "experiment.hold.duration_s=1", "--set", f"buses.can0.transport={can0['transport']}",
                               "--set", f"buses.can0.port={can0['address']}", "--set", f"devices.imu.port={table['imu']['address']}",
                               *stall_tolerant(CAN_RIG))
    assert summary["stop_reason"] == "completed"
    log = logread.read(tmp_path / "b.mcap")
    assert np.sum(log.channel("/devices/esc/sample").times_ns() <= 2_000_000) <= 8
    stats = summary["device_stats"]
    assert all(stats[e]["drained_before_start"] > 0 for e in ("enc_yaw", "enc_roll", "enc_pitch"))  # they streamed before
    for name, health in stats.items():  # what was dropped before t = 0 is told apart from what the log holds
        assert health["samples"] - health["drained_before_start"] == len(log.channel(f"/devices/{name}/sample").times_ns()), name
    for encoder in ("enc_yaw", "enc_roll", "enc_pitch"):
        assert np.sum(log.channel(f"/devices/{encoder}/sample").times_ns() <= 2_000_000) <= 10, encoder


def test_the_board_watchdog_bit_is_an_event_and_trips_the_run(tmp_path) -> None:
    """The board's watchdog trips (its limit shrunk to 0.1 ms, shorter than a cycle, so the next SAMPLE shows
    the bit): a device event on /events, named, and — armed — the supervisor trips the run on it."""
    def shorten_watchdog(backend) -> None:
        backend.emulators["ioboard"].watchdog_s = 1e-4

    summary, log = _run_with_event(tmp_path, 1.0, shorten_watchdog)
    assert summary.stop_reason == "board_watchdog"
    assert summary.stop_detail.startswith("ioboard: the board's command watchdog tripped")
    events = [r for _, r in log.channel("/events").messages]
    tripped = [e for e in events if e["kind"] == "board_watchdog"]
    assert [(e["t_ns"], e["level"]) for e in tripped] == [(1_000_000_000, "warning"), (1_000_000_000, "error")]  # event, trip
    assert summary.duration_s == pytest.approx(1.002, abs=1e-9)  # the cycle of that SAMPLE was the last


@pytest.mark.parametrize("jump_s", [-0.5, 100.0])
def test_a_board_that_restarts_mid_run_stops_it_its_encoder_zeros_lost(tmp_path, jump_s) -> None:
    """The board's clock steps back (a restart: it counts up from 0 again, and so do its encoders) or leaps ahead of
    the host's by far more than it could (a restart after > 35 min of uptime, seen through the 32-bit wrap): the run
    trips ``device_restarted`` on that SAMPLE's cycle, outputs safe; a wrap of the clock is no restart."""
    def restart(backend) -> None:
        backend.emulators["ioboard"].stamp_offset_s += jump_s

    summary, log = _run_with_event(tmp_path, 1.0, restart)
    assert summary.stop_reason == "device_restarted"
    assert summary.stop_detail.startswith("ioboard: the board restarted (its clock went from 0.998 s to ")  # the SAMPLE before
    assert summary.stop_detail.endswith("its encoder counts began again at 0, so the angles lost their zero")
    assert summary.duration_s == pytest.approx(1.002, abs=1e-9)  # the cycle of that SAMPLE was the last
    assert log.channel("/commands").column("motor1_us")[-1] == 1000.0


def test_the_board_clock_wrapping_is_no_restart(tmp_path) -> None:
    """2³² µs after boot (71.6 min) the board's clock wraps to 0: a small step forward, unwrapped, not a restart."""
    def near_wrap(backend) -> None:
        backend.emulators["ioboard"].stamp_offset_s = 2**32 / 1e6 - 1.0  # from before the first SAMPLE: it wraps at 1 s

    summary, log = _run_with_event(tmp_path, 0.0, near_wrap)
    assert summary.stop_reason == "completed"
    t_device = log.channel("/devices/ioboard/sample").column("t_device_ns")
    assert np.all(np.diff(t_device) > 0) and t_device[-1] > 2**32 * 1000  # unwrapped past the wrap, always forward


def test_a_pressed_e_stop_trips_the_run_and_refuses_to_arm(tmp_path) -> None:
    (tmp_path / "again").mkdir()
    def press(backend) -> None:
        backend.emulators["ioboard"].status |= codec.STATUS_ESTOP

    summary, _ = _run_with_event(tmp_path, 0.5, press)
    assert (summary.stop_reason, summary.stop_detail) == ("estop", "ioboard: the hardware emergency stop is pressed")
    pressed_from_start, log = _run_with_event(tmp_path / "again", 0.0, press)
    assert pressed_from_start.stop_reason == "prearm_failed"
    assert "ioboard: the hardware emergency stop is pressed" in pressed_from_start.stop_detail
    assert log.channel("/commands").column("motor1_us").max() == 1000.0  # never armed: every output stayed safe


def test_the_next_emulator_removes_the_folder_a_sigkilled_one_left(tmp_path) -> None:
    """A SIGKILL takes an emulator before it can remove its address folder; the next one to start (here ``rig
    emulate``, as the emulated backend's process does) removes it, and leaves a folder whose owner it cannot tell."""
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    unknown = tmp_path / "rig-emulated-unknown"  # no owner file: being made, or an older rig's
    unknown.mkdir()

    def emulate() -> tuple[subprocess.Popen, Path]:
        process = subprocess.Popen([sys.executable, "-m", "rig.cli", "emulate", "--rig", str(QUAD), "--json"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
        table = json.loads(process.stdout.readline())["devices"]
        (folder,) = {Path(entry["address"]).parent for entry in table.values()}
        return process, folder

    first, killed = emulate()
    try:
        assert (killed / ".owner-pid").read_text() == str(first.pid)
    finally:
        first.kill()
        first.wait()
    assert killed.is_dir()  # what a SIGKILL leaves
    second, folder = emulate()
    try:
        assert not killed.exists() and unknown.is_dir() and folder.is_dir()
        second.send_signal(signal.SIGINT)
        assert second.wait(timeout=10) == 0
        assert sorted(p.name for p in tmp_path.iterdir()) == ["rig-emulated-unknown"]
    finally:
        if second.poll() is None:
            second.kill()
            second.wait()
