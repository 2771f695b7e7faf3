"""Writes a link dropped are in the device's health: bytes to an unplugged serial port, through the run's summary,
the log, ``rig info`` and the report; nothing in lockstep. (Datagrams before a UDP peer spoke: ``test_mavlink``.)"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from drivers import registry
from drivers.ioboard import codec
from drivers.transport import SerialTransport
from rig import config, logread, session
from rig.backends import open_backend
from rig.commands.run import build_experiment
from rig.faults import Fault
from tests.conftest import HELICOPTER, ROOT, run_cli, run_cli_json
from tests.runtime.test_link_health import GIMBAL_QUAD, hold_with_unplug, pty_behind_symlink

MAESTRO = ROOT / "rigs" / "gimbal-birotor-maestro.toml"
MAVLINK = ROOT / "rigs" / "gimbal-quad-mavlink.toml"
DRONECAN = ROOT / "rigs" / "gimbal-quad-dronecan.toml"
REQUEST_BYTES = len(codec.encode(codec.RequestSample(), 1))


def command_bytes(outputs: int) -> int:
    """The size [bytes] of an I/O board COMMAND setting ``outputs`` outputs."""
    return len(codec.encode(codec.Command(values=(0,) * outputs), 1))


@pytest.mark.parametrize(("rig", "name"), [(GIMBAL_QUAD, "ioboard"), (GIMBAL_QUAD, "imu"), (MAESTRO, "servo"), (MAVLINK, "imu")],
                         ids=["ioboard", "razor", "maestro", "mavlink_fc"])
def test_every_serial_device_counts_in_its_health_the_bytes_its_unplugged_port_dropped(tmp_path, rig, name) -> None:
    cfg, _ = config.load(rig)
    address = str(tmp_path / "ttyUSB-gone")
    master = pty_behind_symlink(address)
    transport = SerialTransport(address, retry_s=10.0)
    device = registry.resolve(registry.PROTOCOLS[cfg.devices[name].protocol].device)(cfg, name, transport, time.monotonic_ns)
    assert (device.health.dropped_write_bytes, device.health.dropped_write_datagrams) == (0, 0)
    os.close(master)  # the cable is pulled
    os.unlink(address)
    transport.write(b"lost")
    transport.write(b"too")
    assert (device.health.dropped_write_bytes, device.health.dropped_write_datagrams) == (7, 0)
    transport.close()


def test_commands_written_while_the_board_is_unplugged_are_counted_byte_for_byte_in_its_health() -> None:
    """The emulator process pulls the helicopter board's port from 0.2 s to 1.7 s of run time: the two COMMANDs
    (two outputs each) and three REQUEST_SAMPLEs written at 0.5 s never reach it, and its health says how many bytes;
    once the port is back and the board reopened, writes arrive again and the count stays."""
    cfg, doc = config.load(HELICOPTER)
    with open_backend("emulated", cfg, doc, [Fault("ioboard", "unplug", 0.2, 1.5)]) as backend:
        device = backend.devices["ioboard"]
        assert device.health.dropped_write_bytes == 0  # the handshake went through
        backend.start()
        time.sleep(0.5)
        for _ in range(2):
            device.write({"motor_front": 1.0, "motor_back": 1.0})
        for _ in range(3):
            device.begin_cycle()
        lost = 2 * command_bytes(2) + 3 * REQUEST_BYTES
        assert device.health.dropped_write_bytes == lost and device.transport.dropped_write_bytes == lost
        assert [e.kind for e in device.transport.events.drain()] == ["link_lost"]
        deadline = time.monotonic() + 5.0
        while device.transport.reconnects == 0 and time.monotonic() < deadline:
            device.poll()
            time.sleep(0.01)
        assert device.transport.reconnects == 1
        device.open()  # what the session does on link_back
        device.write({"motor_front": 1.0, "motor_back": 1.0})
        assert device.health.dropped_write_bytes == lost and device.health.dropped_write_datagrams == 0


def test_the_command_bytes_an_unplugged_board_lost_are_in_the_summary_the_log_rig_info_and_the_report(tmp_path, capsys) -> None:
    """A 500-Hz loop sends the gimbal's board a REQUEST_SAMPLE and a COMMAND (four outputs) a cycle; its port is gone
    for 0.3 s (and up to 0.1 s more until the reopen). Every cycle the log has between the link_lost and link_back
    events lost its bytes, give or take the frames of the cycle that found the port gone and of the one that reopened
    it. (How many cycles ran meanwhile is the host's business: ~150 on an idle machine, 72 in one CI run.)"""
    code, summary, events, log = hold_with_unplug(tmp_path, capsys, "--set", "devices.ioboard.stale_ms=2000")
    assert code == 0 and summary["stop_reason"] == "completed"
    board, imu = summary["device_stats"]["ioboard"], summary["device_stats"]["imu"]
    lost = board["dropped_write_bytes"]
    per_cycle = REQUEST_BYTES + command_bytes(4)
    gone, back = (next(e["t_ns"] for e in events if e["kind"] == kind) for kind in ("link_lost", "link_back"))
    cycle_t = np.asarray(log.channel("/loop/timing").column("t_ns"))
    n = int(((cycle_t >= gone) & (cycle_t <= back)).sum())
    # one cycle more at the start on a loaded host, which notices the hang-up a cycle late: the cycle before the one
    # that logged link_lost had its frames dropped already (3 796 bytes for 144 cycles, once in `make test`)
    assert n >= 10 and (n - 1) * per_cycle <= lost <= (n + 2) * per_cycle, (lost, n)
    assert board["dropped_write_datagrams"] == 0 and imu["dropped_write_bytes"] == imu["dropped_write_datagrams"] == 0
    assert log.meta("summary")["device_stats"]["ioboard"]["dropped_write_bytes"] == lost
    info = run_cli_json(capsys, "info", log.path)
    assert info["devices"]["ioboard"]["dropped_write_bytes"] == lost
    code, out, _ = run_cli(capsys, "info", log.path)
    board_line = next(line for line in " ".join(out.split()).split("device ") if line.startswith("ioboard:"))
    assert code == 0 and f"dropped_write_bytes {lost}," in board_line
    report = run_cli_json(capsys, "report", log.path, "--out", tmp_path / "report")
    page = Path(report["page"]).read_text(encoding="utf-8")
    assert f"<tr><td>ioboard</td><td>dropped_write_bytes</td><td>{lost}</td></tr>" in page


def test_while_the_board_is_unplugged_the_loop_does_not_wait_for_a_reply_to_a_request_that_went_nowhere(tmp_path, capsys) -> None:
    """The board's REQUEST_SAMPLE written to a lost port is dropped, so no SAMPLE can answer it: an outage cycle
    gives that reply up at once instead of spinning out the board's 1.6-ms reply budget (0.8 of the 2-ms period),
    which the lost port, with no descriptor, cannot wait on. Before, an outage cycle took that budget (median compute
    1.78 ms, against 0.54 ms before the unplug) and, under CI load, the loop ran at half its rate while the board was
    gone; now 0.17-0.23 ms, below the plugged cycles' 0.44 ms, which wait for replies. The missed replies are counted
    as timeouts."""
    code, summary, events, log = hold_with_unplug(tmp_path, capsys, "--set", "devices.ioboard.stale_ms=2000")
    assert code == 0 and summary["stop_reason"] == "completed"
    gone, back = (next(e["t_ns"] for e in events if e["kind"] == kind) for kind in ("link_lost", "link_back"))
    timing = log.channel("/loop/timing")
    cycle_t = np.asarray(timing.column("t_ns"))
    outage = (cycle_t > gone) & (cycle_t < back)
    compute_ms = np.asarray(timing.column("compute_ns")) * 1e-6
    lost_ms, plugged_ms = np.median(compute_ms[outage]), np.median(compute_ms[cycle_t < gone])  # the latter waits for replies
    assert outage.sum() >= 10 and lost_ms < plugged_ms + 0.4, (outage.sum(), lost_ms, plugged_ms)
    assert summary["device_stats"]["ioboard"]["timeouts"] >= outage.sum() - 2


@pytest.mark.parametrize("rig", [MAESTRO, MAVLINK, DRONECAN], ids=["maestro", "mavlink", "dronecan"])
def test_in_lockstep_no_device_drops_a_write(tmp_path, rig) -> None:
    cfg, doc = config.load(rig, ["experiment.hold.duration_s=0.2"])
    summary = session.run(cfg, doc, build_experiment("hold", cfg), "lockstep", str(tmp_path / "lockstep.mcap"))
    stats = summary.device_stats
    assert set(stats) == set(cfg.devices)
    assert all(s["dropped_write_bytes"] == s["dropped_write_datagrams"] == 0 and s["commands"] + s["samples"] > 0 for s in stats.values())
    assert logread.read(tmp_path / "lockstep.mcap").meta("summary")["device_stats"] == stats
