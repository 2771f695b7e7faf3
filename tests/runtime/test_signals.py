"""Real signals on a real `rig run` process: Ctrl-C and SIGKILL leave a readable, finalized log."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rig import cli, interrupts, logread
from rig.errors import LogError
from rig.loop import StopRequest
from rig.processes import TERMINATING_SIGNALS
from tests.conftest import HELICOPTER, stall_tolerant

RIG = Path(sys.executable).with_name("rig")
LONG_EMULATED = [
    "--set", "plant.model=linear", "--set", "plant.num=[400.0]", "--set", "plant.den=[1.0, 8.0, 400.0]",
    "--set", "experiment.freq_hz=[2.0]", "--set", "experiment.offset=0.0", "--set", "experiment.amplitude=0.5",
    "--set", "experiment.settle_s=60", "--set", "experiment.approach_s=0.2",
    *stall_tolerant(HELICOPTER),  # a stall of this shared machine must not end the run before the signal
]


def start(tmp_path: Path, backend: str, *extra: str, env: dict[str, str] | None = None) -> tuple[subprocess.Popen, Path]:
    out = tmp_path / f"{backend}.mcap"
    process = subprocess.Popen(
        [str(RIG), "run", "sweep", "--rig", str(HELICOPTER), "--backend", backend, "--out", str(out), "--json", *LONG_EMULATED,
         *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, like a terminal job
        env=env,
    )
    return process, out


def wait_for_rows(out: Path, rows: int, process: subprocess.Popen, timeout_s: float = 30.0) -> None:
    """Until ``out`` has ``rows`` sensor rows; a run that ends first, or a timeout, fails with the run's own output."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and process.poll() is None:
        try:
            log = logread.read(out)
        except LogError:  # not created yet, or only its header is on disk so far
            log = None
        if log is not None and "/sensors" in log.channels and log.channel("/sensors").rows >= rows:
            return
        time.sleep(0.2)
    if process.poll() is None:
        process.kill()
    stdout, stderr = process.communicate(timeout=30)
    raise AssertionError(f"{out} never reached {rows} rows (run exit {process.returncode}): {stdout[-2000:]} {stderr[-2000:]}")


def test_ctrl_c_to_the_process_group_stops_safely_and_finalizes(tmp_path) -> None:
    process, out = start(tmp_path, "emulated")
    wait_for_rows(out, 100, process)
    os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C at a terminal does: the whole group
    stdout, stderr = process.communicate(timeout=30)
    assert process.returncode == 130, stderr
    summary = json.loads(stdout)
    assert summary["stop_reason"] == "interrupted"
    assert re.fullmatch(r"SIGINT at t = \d+\.\d{3} s", summary["stop_detail"])  # it had been '': who stopped it, and when
    log = logread.read(out)
    assert log.finalized and log.damage is None
    kinds = [r["kind"] for _, r in log.channel("/events").messages]
    assert kinds[-3:] == ["interrupted", "outputs_safe", "stop"]
    assert log.meta("summary")["cycles"] == log.channel("/sensors").rows
    # The seeking reader of the mcap library reads the summary and index.
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == sum(len(c.messages) for c in log.channels.values())


def test_sigkill_still_leaves_a_finalized_log_of_what_was_sent(tmp_path) -> None:
    # An hour of settling: at ~100× real time the other tests' 60-s sweep ends in under a second, and the kill
    # could then come after the run had finished and written its summary (seen under load)
    process, out = start(tmp_path, "lockstep", "--set", "experiment.settle_s=3600")
    wait_for_rows(out, 2000, process)
    os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=10)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not logread.read(out).finalized:
        time.sleep(0.2)  # the writer process sees its pipe close and finalizes
    log = logread.read(out)
    assert log.finalized and log.damage is None
    assert log.channel("/sensors").rows >= 2000
    assert "summary" not in log.metadata  # the run itself never got to write one
    deadline = time.monotonic() + 10
    while _group_alive(process.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _group_alive(process.pid)  # the writer exits by itself once the log is final


def _child_running(parent: int, fragment: str) -> int:
    """PID of the child of ``parent`` whose command line contains ``fragment`` (read from /proc)."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == parent and fragment in cmdline:
            return int(entry.name)
    raise AssertionError(f"no child of {parent} running {fragment}")


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def test_a_device_that_dies_mid_run_stops_the_run_and_the_log_says_why(tmp_path) -> None:
    temp = tmp_path / "temp"  # where the emulator process makes its folder of pty addresses
    temp.mkdir()
    process, out = start(tmp_path, "emulated", env={**os.environ, "TMPDIR": str(temp)})
    wait_for_rows(out, 100, process)
    # Each pty stays allocated (hung up) while this test holds its slave, so a test running beside this one cannot be
    # given the same /dev/pts/N: the host's reopen through the dead emulator's symlink would reach that test's
    # device (a "restarted" board) instead of finding the port gone.
    held = [os.open(address, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK) for address in temp.glob("rig-emulated-*/*")
            if address.is_symlink()]
    assert held
    try:
        os.kill(_child_running(process.pid, "drivers.emulator_process"), signal.SIGKILL)  # the "board" is unplugged for good
        stdout, stderr = process.communicate(timeout=30)
    finally:
        for fd in held:
            os.close(fd)
    # The host sees the pty hang up on its next read or write: the link is lost, the host finds the emulator process
    # ended and removes its addresses (so nothing reopens through them), and the board goes stale.
    assert process.returncode == 1 and stderr == ""
    summary = json.loads(stdout)
    assert summary["stop_reason"] == "device_stale"
    # ... and its safe command, written as the host closed it, went nowhere: the host says so (no outputs_safe)
    assert re.match(r"ioboard: no sample for [\d.]+ ms \(stale_ms [\d.]+\) \(the device emulator process was killed by SIGKILL\); "
                    r"outputs not made safe: ioboard \(motor\): its link \S+/ioboard was gone as it closed: its safe command was "
                    r"dropped \(\d+ bytes of it\)$", summary["stop_detail"]), summary["stop_detail"]
    log = logread.read(out)
    assert log.finalized and log.meta("summary")["stop_reason"] == "device_stale"
    events = [r for _, r in log.channel("/events").messages]
    kinds = [r["kind"] for r in events]
    assert kinds.index("link_lost") < kinds.index("emulator_exited") < kinds.index("device_stale")
    assert kinds[-2:] == ["outputs_unsafe", "stop"]
    assert kinds.count("emulator_exited") == 1
    assert events[kinds.index("emulator_exited")]["message"] == \
        "the device emulator process was killed by SIGKILL: its devices will not come back"
    assert list(temp.iterdir()) == []  # the dead emulator's address folder was removed by the host


TERMINATING = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _in_mask(pid: int, mask: str, signals) -> bool:
    """True once every one of ``signals`` is in process ``pid``'s ``mask`` in /proc (``SigIgn``: ignored, ``SigCgt``:
    caught by a handler); False while the process is not there."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    bits = int(re.search(rf"^{mask}:\s*([0-9a-f]+)", status, re.M).group(1), 16)
    return all(bits >> (s - 1) & 1 for s in signals)


def _ignores(pid: int, signals=TERMINATING) -> bool:
    """True once process ``pid`` ignores every one of ``signals``."""
    return _in_mask(pid, "SigIgn", signals)


def _catches(pid: int, signum: int) -> bool:
    """True once process ``pid`` has a handler for ``signum``."""
    return _in_mask(pid, "SigCgt", [signum])


@pytest.mark.parametrize(
    "signals",
    [[signal.SIGTERM], [signal.SIGHUP], [signal.SIGHUP, signal.SIGTERM, signal.SIGINT]],
    ids=["SIGTERM", "SIGHUP", "SIGHUP-then-more"],
)
def test_terminating_signals_to_the_process_group_stop_like_ctrl_c(tmp_path, signals) -> None:
    """``timeout``, ``systemctl stop``, ``kill -- -PGID``, a closed SSH session; repeats cannot cut the clean-up short."""
    process, out = start(tmp_path, "emulated")
    wait_for_rows(out, 100, process)
    for signum in signals:
        os.killpg(process.pid, signum)
        time.sleep(0.02)
    stdout, stderr = process.communicate(timeout=30)
    assert process.returncode == 130, stderr
    assert stderr == ""  # no traceback from the host, the log writer or the emulator
    summary = json.loads(stdout)
    assert summary["stop_reason"] == "interrupted"
    assert summary["stop_detail"].startswith(f"{signal.Signals(signals[0]).name} at t = ")  # the first: later ones are ignored
    log = logread.read(out)
    assert log.finalized and log.damage is None
    kinds = [r["kind"] for _, r in log.channel("/events").messages]
    assert kinds[0] == "start" and kinds[-3:] == ["interrupted", "outputs_safe", "stop"] and "exception" not in kinds
    assert log.meta("summary")["stop_reason"] == "interrupted"
    assert log.meta("summary")["cycles"] == log.channel("/sensors").rows == summary["cycles"] >= 100
    assert not _group_alive(process.pid)


def _rig_document() -> dict:
    """The effective rig document of the helicopter with the fast linear plant (what the host sends the emulator)."""
    from rig import config

    return config.load(HELICOPTER, [a for a in LONG_EMULATED if a.startswith("plant.")])[1]


def _wait_until_ignoring(pid: int, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not _ignores(pid) and time.monotonic() < deadline:
        time.sleep(0.001)


def test_the_emulator_child_ignores_signals_while_it_starts() -> None:
    """Signals while it imports and waits for the rig neither stop it nor print a traceback; end of input does."""
    child = subprocess.Popen([sys.executable, "-m", "drivers.emulator_process"], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    _wait_until_ignoring(child.pid)  # its first lines ran; the imports take a while longer
    for _ in range(30):
        for signum in TERMINATING:
            os.killpg(child.pid, signum)
        time.sleep(0.01)
    child.stdin.write(json.dumps({"rig": _rig_document(), "faults": []}) + "\n")
    child.stdin.flush()
    devices = json.loads(child.stdout.readline())["devices"]
    assert set(devices) == {"ioboard"} and os.path.realpath(devices["ioboard"]["address"]).startswith("/dev/pts/")
    os.killpg(child.pid, signal.SIGTERM)
    time.sleep(0.1)
    assert child.poll() is None  # still serving: only end of input stops it
    child.stdin.close()
    assert child.wait(timeout=10) == 0
    assert child.stderr.read() == ""


def test_ctrl_c_while_the_emulator_starts_prints_one_line_and_leaves_no_log(tmp_path) -> None:
    process, out = start(tmp_path, "emulated")
    deadline = time.monotonic() + 30
    child = None
    while child is None and time.monotonic() < deadline:
        try:
            child = _child_running(process.pid, "drivers.emulator_process")
        except AssertionError:
            time.sleep(0.002)
    assert child is not None
    _wait_until_ignoring(child)
    os.killpg(process.pid, signal.SIGINT)  # the child is still importing; the host waits for its ports
    stdout, stderr = process.communicate(timeout=30)
    assert process.returncode == 130, stderr
    assert stderr == ""
    assert json.loads(stdout)["stop_reason"] == "interrupted"
    assert not out.exists() and list(tmp_path.iterdir()) == []  # never committed: no log, no temporary left


@pytest.mark.parametrize("where", ["Backend.close", "LogWriter.close", "LogWriter.commit"])
def test_a_signal_while_the_run_commits_its_log_or_closes_cuts_nothing_short(capsys, tmp_path, monkeypatch, where) -> None:
    """A SIGINT at the entry of ``Backend.close`` had left every device unclosed (the board driving its last command,
    no ``outputs_safe``, no summary; exit 130); at ``LogWriter.close``, a completed run's log without its summary and
    ``"log": null``; at ``LogWriter.commit``, a log with no events. While the run closes a signal now changes nothing;
    during the commit it stops the run at the loop's first check, with its events."""
    from drivers.ioboard.emulator import IOBoardEmulator
    from rig import backends, logfile
    from tests.conftest import ROOT, run_cli

    owner, name = where.split(".")
    cls = {"Backend": backends.Backend, "LogWriter": logfile.LogWriter}[owner]
    original = getattr(cls, name)

    def signalled(self, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # its handler runs before the next line
        return original(self, *args, **kwargs)

    monkeypatch.setattr(cls, name, signalled)
    commands: list[tuple[bool, list[int]]] = []
    handle = IOBoardEmulator._command

    def observed(self, message, now):  # what the emulated board applied, command by command
        handle(self, message, now)
        commands.append((message.enable, list(self.outputs_raw)))

    monkeypatch.setattr(IOBoardEmulator, "_command", observed)
    out = tmp_path / "hold.mcap"
    code, stdout, err = run_cli(capsys, "run", "hold", "--rig", ROOT / "rigs" / "gimbal-quad.toml", "--out", out,
                                "--set", "experiment.duration_s=0.5", "--json")
    summary = json.loads(stdout)
    expected = "interrupted" if name == "commit" else "completed"
    assert (summary["stop_reason"], summary["log"], code) == (expected, str(out), 130 if expected == "interrupted" else 0), err
    log = logread.read(out)
    kinds = [r["kind"] for _, r in log.channel("/events").messages]
    assert kinds[-2:] == ["outputs_safe", "stop"] and log.meta("summary")["stop_reason"] == expected
    enabled, raw = commands[-1]
    assert not enabled and raw == [1000] * 4 + [0] * 4  # the ESCs at their safe 1000 µs: the board was closed


def emulated_hold(tmp_path: Path, rig: str, *sets: str, faults: Sequence[str] = ()) -> tuple[subprocess.Popen, Path]:
    """``rig run hold --rig rigs/RIG.toml --backend emulated --json`` in its own process group, with ``--set`` ``sets``,
    ``--fault`` ``faults`` and a 1-s stall limit; its emulator's address folder in ``tmp_path/temp`` (a SIGKILL leaves
    it there)."""
    temp = tmp_path / "temp"
    temp.mkdir()
    out = tmp_path / "hold.mcap"
    rig_file = Path(__file__).resolve().parents[2] / "rigs" / f"{rig}.toml"
    process = subprocess.Popen(
        [str(RIG), "run", "hold", "--rig", str(rig_file), "--backend", "emulated", "--out", str(out), "--json",
         *(arg for item in (*sets, "safety.loop_stall_ms=1000") for arg in ("--set", item)),
         *(arg for fault in faults for arg in ("--fault", fault))],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        env={**os.environ, "TMPDIR": str(temp)})
    return process, out


def test_a_can_rig_whose_emulator_dies_mid_run_stops_in_one_line_and_says_why(tmp_path) -> None:
    """The SLCAN adapter's pty hangs up when the emulator process dies: pyserial's bare ``OSError`` had escaped as a
    traceback (exit 1), and the close's failure had replaced the run's stop detail."""
    process, out = emulated_hold(tmp_path, "gimbal-quad-dronecan", "experiment.hold.duration_s=30")
    wait_for_rows(out, 200, process)
    os.kill(_child_running(process.pid, "drivers.emulator_process"), signal.SIGKILL)
    stdout, stderr = process.communicate(timeout=30)
    summary = json.loads(stdout)
    assert process.returncode == 2 and re.fullmatch(
        r"rig run: error: CAN bus \S+/can0: receive failed: the SLCAN adapter's serial port failed: \[Errno 5\] "
        r"Input/output error\n", stderr), stderr
    assert summary["stop_reason"] == "error"
    assert re.match(r"DeviceError: CAN bus \S+: receive failed: .* \(the device emulator process was killed by SIGKILL\)",
                    summary["stop_detail"]), summary["stop_detail"]
    log = logread.read(out)
    kinds = [r["kind"] for _, r in log.channel("/events").messages]
    assert log.finalized and "emulator_exited" in kinds and "outputs_safe" not in kinds  # the adapter took no safe frame


def _maps(pid: int, fragment: str) -> bool:
    """Whether process ``pid`` has a file whose path contains ``fragment`` mapped (a loaded extension module)."""
    try:
        return fragment in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_a_terminating_signal_while_the_command_loads_stops_it_as_interrupted(tmp_path, signum) -> None:
    """SIGTERM or SIGHUP as ``rig run --json`` imports its modules (~0.5 s) had killed it (exit −15 / −1, no line, no
    object): only SIGINT was caught then. Sent as soon as rig's handler is in place, before the run's own."""
    out = tmp_path / "never.mcap"
    process = subprocess.Popen([str(RIG), "run", "sweep", "--rig", str(HELICOPTER), "--out", str(out), "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 30
    # as soon as rig catches it, or (where it would not) once NumPy, early among the modules the command loads, is in
    while not (_catches(process.pid, signum) or _maps(process.pid, "_multiarray_umath")) and time.monotonic() < deadline:
        time.sleep(0.001)
    assert not _maps(process.pid, "scipy")  # still loading: SciPy comes later
    process.send_signal(signum)
    stdout, stderr = process.communicate(timeout=30)
    assert process.returncode == 130, stderr
    record = json.loads(stdout)
    assert (record["stop_reason"], record["log"], record["metrics"]) == ("interrupted", None, {})
    assert stderr.strip().splitlines()[-1].endswith("interrupted") and len(stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_an_emulator_that_dies_before_the_run_arms_stops_it_at_once(tmp_path) -> None:
    """The IMU's first sample is 4 s away (its model's delay), so the run waits disarmed; the emulator process is
    killed meanwhile. The run had idled until its pre-arm timeout and stopped ``prearm_failed``; its devices will not
    come back, so it stops ``device_stale`` as soon as it sees the process gone."""
    process, out = emulated_hold(tmp_path, "gimbal-quad", "devices.imu.model.delay_s=4", "safety.prearm_timeout_s=20",
                                 "devices.imu.stale_ms=6000")
    wait_for_rows(out, 50, process)  # 0.5 s of disarmed cycles
    os.kill(_child_running(process.pid, "drivers.emulator_process"), signal.SIGKILL)
    stdout, stderr = process.communicate(timeout=30)
    summary = json.loads(stdout)
    assert process.returncode == 1, stderr
    assert summary["stop_reason"] == "device_stale", summary["stop_detail"]
    assert re.match(r"(imu, ioboard|imu|ioboard): link lost before the run armed \(the device emulator process was killed "
                    r"by SIGKILL\)", summary["stop_detail"]), summary["stop_detail"]  # whichever links saw it first
    assert summary["duration_s"] < 3.0  # not the 20-s pre-arm timeout, nor the IMU's 4 s
    kinds = [r["kind"] for _, r in logread.read(out).channel("/events").messages]
    assert "armed" not in kinds and "emulator_exited" in kinds


def _holds_open(pid: int, link: Path) -> bool:
    """Whether process ``pid`` has the pty that symlink ``link`` names open (False while the link is gone)."""
    try:
        target = os.readlink(link)
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return False
    for fd in fds:
        with contextlib.suppress(OSError):  # (closed meanwhile)
            if os.readlink(f"/proc/{pid}/fd/{fd}") == target:
                return True
    return False


def _wait_for_port(process: subprocess.Popen, device: str, tmp_path: Path, changes: Sequence[bool], timeout_s: float = 30.0) -> None:
    """Until ``emulated_hold``'s ``process``, from not holding ``device``'s port open, has held it open or not in turn
    as ``changes`` says (``[True]``: it opened it; ``[True, False, True]``: it lost it and opened it again, so it
    repeats the device's handshake). A run that ends first, or a timeout, fails with the run's own output."""
    wanted, seen = [False, *changes], [False]  # open or not, each change
    deadline = time.monotonic() + timeout_s
    while seen[-len(wanted):] != wanted and process.poll() is None and time.monotonic() < deadline:
        held = any(_holds_open(process.pid, link) for link in (tmp_path / "temp").glob(f"rig-emulated-*/{device}"))
        if held != seen[-1]:
            seen.append(held)
        time.sleep(0.002)
    if seen[-len(wanted):] != wanted:
        process.kill()
        stdout, stderr = process.communicate(timeout=30)
        raise AssertionError(f"{device}'s port was open {seen}, never {wanted} (run exit {process.returncode}): "
                             f"{stdout[-2000:]} {stderr[-2000:]}")


def test_ctrl_c_during_the_handshake_after_a_replug_stops_the_run_at_once(tmp_path) -> None:
    """The board's port comes back at 1.3 s, and the board, reset by the open, is mute in its bootloader for 4 s
    (``emulated_reset_ms``): the host repeats HELLO all that while. A SIGINT 0.2 s into that handshake was honoured
    only once it returned, 3.8 s later (the process ended ~4.4 s after the signal). Now the signal cuts the handshake
    short and the run stops as for any Ctrl-C, outputs safe (the port is back) and its log finalized."""
    process, out = emulated_hold(tmp_path, "gimbal-quad", "experiment.hold.duration_s=30", "devices.ioboard.stale_ms=10000",
                                 "devices.ioboard.emulated_reset_ms=4000", "devices.ioboard.boot_ms=6000",
                                 faults=["ioboard.unplug@1:0.3"])
    _wait_for_port(process, "ioboard", tmp_path, [True, False, True])
    time.sleep(0.2)
    sent, sent_epoch_ns = time.monotonic(), time.time_ns()
    os.killpg(process.pid, signal.SIGINT)
    stdout, stderr = process.communicate(timeout=30)
    took_s = time.monotonic() - sent
    assert process.returncode == 130, stderr
    assert took_s < 3.0, took_s  # a Ctrl-C's closing (~0.4 s: the emulator and the log writer end), not 3.8 s more handshake
    summary = json.loads(stdout)
    assert summary["stop_reason"] == "interrupted"
    log = logread.read(out)
    assert log.finalized and log.damage is None
    events = log.channel("/events").messages  # (epoch ns, event)
    kinds = [r["kind"] for _, r in events]
    assert kinds[-4:] == ["reopen_interrupted", "interrupted", "outputs_safe", "stop"] and "link_back" in kinds, kinds
    cut_ns = next(t for t, r in events if r["kind"] == "reopen_interrupted")
    assert (cut_ns - sent_epoch_ns) * 1e-9 < 0.5  # ~1 ms after the signal (a busy machine may delay its handler)
    assert log.meta("summary")["cycles"] == log.channel("/sensors").rows == summary["cycles"]


def test_ctrl_c_during_the_first_handshake_stops_the_run_at_once(tmp_path) -> None:
    """The IMU is silent from t = 0 and may take 20 s to answer its handshake: a SIGINT 0.3 s into that wait, before
    the loop (whose stops wait for a cycle boundary), stops the run at once, with no log (its devices never opened)."""
    process, out = emulated_hold(tmp_path, "gimbal-quad", "devices.imu.open_timeout_ms=20000", faults=["imu.dropout@0:30"])
    _wait_for_port(process, "imu", tmp_path, [True])
    time.sleep(0.3)
    sent = time.monotonic()
    os.killpg(process.pid, signal.SIGINT)
    stdout, stderr = process.communicate(timeout=30)
    took_s = time.monotonic() - sent
    assert process.returncode == 130 and stderr == "", stderr
    assert took_s < 5.0, took_s  # not the 20 s the handshake may wait
    summary = json.loads(stdout)
    assert (summary["stop_reason"], summary["log"]) == ("interrupted", None) and not out.exists()


def test_ctrl_c_during_an_injected_loop_stall_stops_the_run_at_once(tmp_path) -> None:
    """``--fault loop.stall@1.5:20`` blocks the host loop for 20 s from t = 1.5 s. A SIGINT ~0.5 s into that stall
    was honoured only when the stall's sleep ended, ~19.5 s later. Now the signal cuts the stall short: the run
    stops at that cycle's end, its outputs safe and its log finalized: interrupted, or board_watchdog when that
    cycle's sample already shows the board's own watchdog tripped by the stall (0.5 s without commands), or
    loop_stall, should a loaded host have let the 1-s host watchdog fire first."""
    process, out = emulated_hold(tmp_path, "gimbal-quad", "experiment.hold.duration_s=30", faults=["loop.stall@1.5:20"])
    wait_for_rows(out, 500, process)  # the block that ends at 1 s (on disk by ~1.25 s): the stall comes 0.5 s later
    time.sleep(1.0)
    sent = time.monotonic()
    os.killpg(process.pid, signal.SIGINT)
    stdout, stderr = process.communicate(timeout=60)
    took_s = time.monotonic() - sent
    assert took_s < 5.0, took_s  # a Ctrl-C's closing (~0.4 s), not the ~19 s left of the stall
    summary = json.loads(stdout)
    assert summary["stop_reason"] in ("interrupted", "board_watchdog", "loop_stall"), (summary, stderr)
    log = logread.read(out)
    assert log.finalized and log.damage is None
    kinds = [r["kind"] for _, r in log.channel("/events").messages]
    assert kinds[-2:] == ["outputs_safe", "stop"], kinds
    assert log.channel("/sensors").rows < 1.5 * 500 + 5  # no cycle ran after the stall


def test_a_stop_cuts_a_wait_in_a_cycle_short_and_stays_pending_for_the_loop() -> None:
    """``StopRequest.unless_stopped``: a SIGINT in the wait raises in it at once, and the stop then waits for the
    loop's boundary; a stop already pending skips the wait; a ``KeyboardInterrupt`` it did not raise goes on."""
    stop = StopRequest()
    stop.in_loop = True
    previous = signal.signal(signal.SIGINT, lambda signum, frame: stop.request("SIGINT"))
    try:
        began = time.monotonic()
        assert not stop.unless_stopped(lambda: (os.kill(os.getpid(), signal.SIGINT), time.sleep(5)))
        assert time.monotonic() - began < 1.0 and stop.pending == "SIGINT"
        skipped: list[int] = []
        assert not stop.unless_stopped(lambda: skipped.append(1)) and skipped == []
        with pytest.raises(KeyboardInterrupt, match="SIGINT"):
            stop.check()
        assert stop.unless_stopped(lambda: None)

        def interrupted() -> None:
            raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            stop.unless_stopped(interrupted)
        os.kill(os.getpid(), signal.SIGINT)  # outside a wait, in the loop: only marked
        assert stop.pending == "SIGINT"
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_signal_while_the_handlers_are_being_set_stops_the_command_as_interrupted(monkeypatch, capsys) -> None:
    """``watched`` sets SIGINT's, SIGTERM's and SIGHUP's handlers one after another: a SIGHUP that came as soon as its
    own was set raised in ``watched``'s start, before the block that turns it into exit 130, and the process died of
    an uncaught ``KeyboardInterrupt`` (exit −2; make test saw it once in the test above). The start is in that block
    now. Here the signal comes as the handler for SIGTERM is set."""
    set_handler = signal.signal

    def then_a_signal(signum, handler):
        previous = set_handler(signum, handler)
        if signum == signal.SIGTERM:
            os.kill(os.getpid(), signal.SIGTERM)
        return previous

    before = {signum: signal.getsignal(signum) for signum in TERMINATING_SIGNALS}
    monkeypatch.setattr(interrupts.signal, "signal", then_a_signal)
    try:
        assert cli.main(["info", "--help"]) == 130
    finally:  # what the interrupted start had set stays set in a process that would now exit
        for signum, handler in before.items():
            set_handler(signum, handler)
    assert capsys.readouterr().err == "rig: interrupted\n"


class _SignalOnFirstWrite:
    """A stdout that sends this process ``signum`` as the first byte is written (its handler runs within the write)."""

    def __init__(self, stream, signum: int) -> None:
        self._stream, self._signum, self.sent = stream, signum, False

    def write(self, text: str) -> int:
        if not self.sent:
            self.sent = True
            os.kill(os.getpid(), self._signum)
        return self._stream.write(text)

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("command", ["run", "report"])
def test_a_signal_while_a_command_prints_its_outcome_changes_nothing(capsys, monkeypatch, tmp_path, command, signum) -> None:
    """A completed ``rig run --json`` interrupted as it printed its summary had printed it cut short, an
    ``interrupted`` object glued to it (``"log": null``, though the log was finalized), and exited 130; ``rig report``,
    its files published, said ``interrupted`` too (exploratory testing, 6 runs of 6). The outcome settles the command."""
    from tests.conftest import ROOT

    argv = {"run": ["run", "hold", "--rig", str(ROOT / "rigs" / "gimbal-quad.toml"), "--backend", "lockstep",
                    "--out", str(tmp_path / "hold.mcap"), "--set", "experiment.duration_s=0.3", "--json"],
            "report": ["report", str(ROOT / "logs" / "helicopter-sweep.mcap"), "--out", str(tmp_path / "report"), "--json"]}[command]
    stdout = _SignalOnFirstWrite(sys.stdout, signum)
    monkeypatch.setattr(sys, "stdout", stdout)
    code = cli.main(argv)
    out, err = capsys.readouterr()
    assert stdout.sent and (code, err) == (0, ""), (code, err, out[-300:])
    outcome = json.loads(out)  # one object, whole
    if command == "run":
        assert (outcome["stop_reason"], outcome["log"]) == ("completed", str(tmp_path / "hold.mcap"))
    else:
        assert outcome["page"] == str(tmp_path / "report" / "index.html") and Path(outcome["page"]).exists()
        assert len(outcome["figures"]) == 3 and all(p.suffix != ".tmp" for p in (tmp_path / "report").iterdir())


def test_a_signal_as_the_console_script_exits_after_its_outcome_changes_nothing(tmp_path) -> None:
    """Python puts back the default actions of its handlers as it shuts down: a SIGTERM or SIGINT there killed a
    completed run (exit -15, -2; a script saw a failure). ``rig.cli.entry`` ignores them once ``main`` has returned.
    The signal goes as soon as the summary's first byte is read: in the printing, or in the shutdown after it."""
    out = tmp_path / "hold.mcap"
    for signum in (signal.SIGTERM, signal.SIGINT, signal.SIGTERM):
        out.unlink(missing_ok=True)
        process = subprocess.Popen([str(RIG), "run", "hold", "--rig", str(Path(__file__).resolve().parents[2] / "rigs" / "gimbal-quad.toml"),
                                    "--out", str(out), "--set", "experiment.duration_s=0.3", "--json"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
        first = os.read(process.stdout.fileno(), 1)
        process.send_signal(signum)
        rest, err = process.communicate(timeout=60)
        assert process.returncode == 0, (signum, process.returncode, err.decode()[-300:])
        assert json.loads(first + rest)["stop_reason"] == "completed"


def test_only_the_command_line_settles_an_outcome() -> None:
    """``settle`` outside ``watched`` (a notebook's ``session.run``, a ``Batch``) would have left every later run in
    that process deaf to Ctrl-C; within it, it lasts until the command's end."""
    interrupts.settle()
    assert not interrupts.settled()
    with interrupts.watched():
        assert not interrupts.settled()
        interrupts.settle()
        assert interrupts.settled()
    assert not interrupts.settled()
