"""``rig run --backend bench`` (and ``emulated``) when the hardware is not right: one line naming the device, its port
and the cause; nothing left at ``--out``; the ports opened before the failing one closed again.

Every case uses real OS objects: ptys (``os.openpty``), symlinks to them, regular files, ``/dev/null``. A pty whose
master nobody reads is a device that never answers; one served by an emulator in a thread answers in its own protocol.
"""

from __future__ import annotations

import contextlib
import copy
import grp
import os
import select
import socket
import subprocess
import sys
import tempfile
import threading
import time
import tty
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from drivers import registry, slcan
from drivers.sim_world import SimWorld
from drivers.transport import SerialTransport
from rig import config
from rig.backends import open_backend
from rig import outputs, ports
from rig.errors import ConfigError, DeviceError, OutputError
from tests.conftest import ROOT, run_cli

GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
DRONECAN = ROOT / "rigs" / "gimbal-quad-dronecan.toml"
SHORT = ["--set", "experiment.hold.duration_s=0.5"]


@pytest.fixture
def pty() -> Iterator[Callable[[], str]]:
    """``pty()`` → the path of a new raw pty's slave (closed here: the port is the test's to open); masters closed after."""
    masters: list[int] = []

    def make() -> str:
        master, slave = os.openpty()
        tty.setraw(slave)
        path = os.ttyname(slave)
        os.close(slave)
        masters.append(master)
        return path

    yield make
    for master in masters:
        os.close(master)


class SlcanAdapter:
    """An SLCAN adapter with nothing on its bus: it answers the host's commands (``drivers.slcan``)."""

    def __init__(self) -> None:
        self._decoder = slcan.SlcanAdapterDecoder()

    def feed(self, data: bytes) -> bytes:
        self._decoder.receive_data(data)
        out = b""
        while (event := self._decoder.next_event()) is not None:
            out += slcan.reply_to(event)
        return out

    def next_event_s(self) -> None:
        return None


def serve(master: int, protocol: str, name: str, stop: threading.Event) -> None:
    """Answer the host on ``master`` as ``protocol``'s emulator of gimbal-quad's device ``name`` would (``slcan``: an
    adapter), until ``stop``."""
    cfg, _ = config.load(GIMBAL_QUAD)
    t0 = time.monotonic()
    emulator = SlcanAdapter() if protocol == "slcan" else registry.resolve(registry.PROTOCOLS[protocol].emulator)(
        cfg, name, SimWorld.from_spec(cfg.plant, 0.002), lambda: time.monotonic() - t0)
    while not stop.is_set():
        readable, _, _ = select.select([master], [], [], 0.002)
        try:
            out = emulator.feed(os.read(master, 4096)) if readable else b""
        except OSError:  # the host has not opened (or has closed) its end
            time.sleep(0.005)
            continue
        due = emulator.next_event_s()
        if due is not None and due <= time.monotonic() - t0:
            out += emulator.emit()
        if out:
            os.write(master, out)


@pytest.fixture
def served() -> Iterator[Callable[[str, str], str]]:
    """``served(protocol, name)`` → a pty path its emulator answers on (threads stopped after)."""
    stops: list[tuple[threading.Event, threading.Thread, int]] = []

    def make(protocol: str, name: str) -> str:
        master, slave = os.openpty()
        tty.setraw(slave)
        path = os.ttyname(slave)
        os.close(slave)
        stop = threading.Event()
        thread = threading.Thread(target=serve, args=(master, protocol, name, stop), daemon=True)
        thread.start()
        stops.append((stop, thread, master))
        return path

    yield make
    for stop, thread, master in stops:
        stop.set()
        thread.join()
        os.close(master)


def open_fds_on(path: str) -> list[int]:
    """This process's descriptors open on ``path``."""
    fds = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            if os.readlink(f"/proc/self/fd/{fd}") == path:
                fds.append(int(fd))
        except OSError:
            pass
    return fds


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def bench_run(capsys, out: Path, rig: Path, *sets: str) -> tuple[int, str]:
    code, _, err = run_cli(capsys, "run", "hold", "--rig", rig, "--backend", "bench", "--out", out, *SHORT,
                           *(arg for s in sets for arg in ("--set", s)))
    return code, err


@pytest.mark.parametrize("rig, first", [(GIMBAL_QUAD, "devices.ioboard.port"), (DRONECAN, "buses.can0.port")])
def test_a_port_that_fails_to_open_closes_the_ports_opened_before_it(pty, served, rig, first) -> None:
    path = served("slcan", "") if rig == DRONECAN else pty()
    extra = ["buses.can0.transport=slcan"] if rig == DRONECAN else []
    cfg, document = config.load(rig, [*extra, f"{first}={path}", "devices.imu.port=/dev/rig-test-no-such-port"])
    with pytest.raises(DeviceError, match="^imu: cannot open serial port '/dev/rig-test-no-such-port'"):
        open_backend("bench", cfg, document)
    assert open_fds_on(path) == []  # the I/O board's port (the CAN adapter's) is closed again, not left to the collector


def test_a_can_adapter_opened_before_a_failing_port_says_nothing_more(tmp_path, served) -> None:
    # python-can logs "BufferedSlcanBus was not properly shut down" (a second stderr line) for a bus left to the
    # collector; a separate process, as pytest captures logging in this one
    argv = [sys.executable, "-m", "rig.cli", "run", "hold", "--rig", DRONECAN, "--backend", "bench", "--out", tmp_path / "a.mcap",
            *SHORT, "--set", "buses.can0.transport=slcan", "--set", f"buses.can0.port={served('slcan', '')}",
            "--set", "devices.imu.port=/dev/rig-test-no-such-port"]
    done = subprocess.run([str(a) for a in argv], capture_output=True, text=True, cwd=ROOT, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 2 and one_line(done.stderr) == ("rig run: error: imu: cannot open serial port "
                                                              "'/dev/rig-test-no-such-port': No such file or directory")
    assert list(tmp_path.iterdir()) == []


def test_a_device_that_never_answers_is_named_with_its_port_and_the_time_waited(tmp_path, capsys, pty) -> None:
    board = pty()
    started = time.monotonic()
    code, err = bench_run(capsys, tmp_path / "a.mcap", GIMBAL_QUAD, f"devices.ioboard.port={board}", f"devices.imu.port={pty()}",
                           "devices.ioboard.boot_ms=300")
    assert code == 2 and one_line(err) == (f"rig run: error: ioboard on {board}: I/O board did not answer HELLO within boot_ms 300 "
                                           "(wrong port, or board not running protocol v2?); nothing arrived from the port "
                                           "meanwhile (not powered, or another port?)")
    assert time.monotonic() - started < 10
    assert list(tmp_path.iterdir()) == []


def test_a_device_answering_another_protocol_is_named_once_with_its_port(tmp_path, capsys, pty, served) -> None:
    # the I/O board's own bytes on the Razor's port (the cables swapped); the board itself answers on its port
    imu = served("ioboard", "ioboard")
    started = time.monotonic()
    code, err = bench_run(capsys, tmp_path / "a.mcap", GIMBAL_QUAD, f"devices.ioboard.port={served('ioboard', 'ioboard')}",
                          f"devices.imu.port={imu}", "devices.imu.open_timeout_ms=300")
    assert time.monotonic() - started < 2.0  # the default 2 s would not have been given up on yet
    assert code == 2 and one_line(err) == (f"rig run: error: imu on {imu}: Razor IMU did not answer #s01 within open_timeout_ms 300 "
                                           "(wrong port or firmware?); nothing arrived from the port meanwhile (not powered, "
                                           "or another port?)")  # the board answers only its own requests
    assert list(tmp_path.iterdir()) == []


def test_a_device_streaming_another_protocol_is_told_from_a_silent_one_by_what_arrived(tmp_path, capsys, served) -> None:
    """The Razor's stream on the I/O board's port: bytes arrive, none a reply; the line says how many came."""
    board = served("razor", "imu")
    code, err = bench_run(capsys, tmp_path / "a.mcap", GIMBAL_QUAD, f"devices.ioboard.port={board}",
                          f"devices.imu.port={served('razor', 'imu')}", "devices.ioboard.boot_ms=300")
    line = one_line(err)
    head = (f"rig run: error: ioboard on {board}: I/O board did not answer HELLO within boot_ms 300 (wrong port, or board "
            "not running protocol v2?); ")
    tail = " bytes arrived meanwhile, none of them its reply (another device, or the wrong baud?)"
    assert code == 2 and line.startswith(head) and line.endswith(tail)
    received = int(line[len(head):-len(tail)])
    assert received > 100  # the Razor streams ~50 frames a second; 0.3 s of it
    assert list(tmp_path.iterdir()) == []


def test_the_arrived_part_is_said_of_an_unanswered_request_only() -> None:
    """``opening_error``: with no count (a CAN link, or an error that is not ``NoReplyError`` — a device that replied
    with a refusal has answered) the line is the device's own; 0 and N bytes are told apart."""
    assert ports.opening_error("imu", "/dev/ttyUSB0", "imu: refused X") == "imu on /dev/ttyUSB0: refused X"
    assert ports.opening_error("esc", None, "node 20 did not answer", None) == "esc: node 20 did not answer"
    assert ports.opening_error("imu", "/dev/x", "no", 0).endswith("; nothing arrived from the port meanwhile (not powered, or another port?)")
    assert ports.opening_error("imu", "/dev/x", "no", 12).endswith("; 12 bytes arrived meanwhile, none of them its reply "
                                                                  "(another device, or the wrong baud?)")


def test_two_devices_on_one_port_is_a_config_error_before_any_port_opens(tmp_path, capsys, pty) -> None:
    board = pty()
    link = tmp_path / "imu-port"
    link.symlink_to(board)  # a stable name (/dev/serial/by-id/…) for the same port
    cfg, document = config.load(GIMBAL_QUAD, [f"devices.ioboard.port={board}", f"devices.imu.port={link}"])
    with pytest.raises(ConfigError) as caught:
        open_backend("bench", cfg, document)
    assert caught.value.key == "devices.imu.port" and open_fds_on(board) == []
    code, err = bench_run(capsys, tmp_path / "a.mcap", GIMBAL_QUAD, f"devices.ioboard.port={board}", f"devices.imu.port={link}")
    assert code == 2 and one_line(err) == (f"rig run: error: devices.imu.port: {link} is the port of devices.ioboard.port "
                                           f"({board}); give each device its own port")
    assert [p.name for p in tmp_path.iterdir()] == ["imu-port"]


@pytest.mark.parametrize("kind", ["regular file", "/dev/null"])
def test_a_port_that_is_not_a_serial_port_says_so(tmp_path, capsys, kind) -> None:
    if kind == "regular file":
        port = tmp_path / "notes.txt"
        port.write_text("not a port")
        reason = "a regular file, not a serial port"
    else:
        port, reason = Path("/dev/null"), "not a serial port (Inappropriate ioctl for device)"
    code, err = bench_run(capsys, tmp_path / "a.mcap", GIMBAL_QUAD, f"devices.ioboard.port={port}")
    assert code == 2 and one_line(err) == f"rig run: error: ioboard: cannot open serial port '{port}': {reason}"
    code, err = bench_run(capsys, tmp_path / "a.mcap", DRONECAN, "buses.can0.transport=slcan", f"buses.can0.port={port}")
    assert code == 2 and one_line(err) == f"rig run: error: buses.can0: cannot open CAN bus slcan:{port}: {reason}"
    assert not (tmp_path / "a.mcap").exists()


def test_a_udp_port_in_use_is_one_line_with_the_os_reason(tmp_path, capsys, pty) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        address = f"udpin:127.0.0.1:{taken.getsockname()[1]}"
        code, err = bench_run(capsys, tmp_path / "a.mcap", ROOT / "rigs" / "gimbal-quad-mavlink.toml",
                              f"devices.ioboard.port={pty()}", "devices.imu.transport=udp", f"devices.imu.port={address}")
    assert code == 2 and one_line(err) == f"rig run: error: imu: cannot open UDP endpoint '{address}': Address already in use"
    assert list(tmp_path.iterdir()) == []


def test_a_udp_host_that_does_not_resolve_is_one_line_with_the_resolvers_reason(tmp_path, capsys, pty, monkeypatch) -> None:
    """The resolver's errors are negative (EAI_*): ``os.strerror(-2)`` said "Unknown error -2"."""
    def no_such_host(host: str) -> str:
        raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")

    monkeypatch.setattr(socket, "gethostbyname", no_such_host)  # no lookup leaves the machine
    address = "udpout:nohost.invalid:14550"
    code, err = bench_run(capsys, tmp_path / "a.mcap", ROOT / "rigs" / "gimbal-quad-mavlink.toml",
                          f"devices.ioboard.port={pty()}", "devices.imu.transport=udp", f"devices.imu.port={address}")
    assert code == 2 and one_line(err) == f"rig run: error: imu: cannot open UDP endpoint '{address}': Name or service not known"


def test_an_emulator_process_that_cannot_start_says_why_in_one_line(tmp_path, capfd, monkeypatch) -> None:
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # where the emulator process makes its address folder
    cfg, document = config.load(GIMBAL_QUAD)
    broken = copy.deepcopy(document)
    broken["rate_hz"] = -1.0  # the emulator process validates the document it is sent
    with pytest.raises(DeviceError) as caught:
        open_backend("emulated", cfg, broken)
    assert str(caught.value).startswith("device emulator process could not start: (emulator): rate_hz: must be")
    assert capfd.readouterr().err == ""  # no traceback from the emulator process
    assert list(tmp_path.iterdir()) == []  # its address folder removed


@pytest.mark.parametrize("behind", ["nothing", "razor"])
def test_an_slcan_port_with_no_adapter_behind_it_is_refused_at_open(tmp_path, capsys, pty, served, behind) -> None:
    # python-can only writes as it opens an SLCAN bus: with no adapter there every frame was lost, and the first CAN
    # device's handshake timed out instead ("enc_yaw: CANopen node 1 did not answer SDO …")
    port = pty() if behind == "nothing" else served("razor", "imu")  # the IMU's stream on the adapter's port
    started = time.monotonic()
    code, err = bench_run(capsys, tmp_path / "a.mcap", DRONECAN, "buses.can0.transport=slcan", f"buses.can0.port={port}",
                          f"devices.imu.port={pty()}")
    assert code == 2 and one_line(err) == (f"rig run: error: buses.can0: cannot open CAN bus slcan:{port}: not an SLCAN adapter "
                                           "(no reply to its version command V within 1 s)")
    assert time.monotonic() - started < 10 and list(tmp_path.iterdir()) == []


@contextlib.contextmanager
def as_nobody() -> Iterator[None]:
    """Open files as user and group nobody if this is root (for whom permissions do not apply), else as oneself."""
    root = os.geteuid() == 0
    if root:
        os.setegid(65534)
        os.seteuid(65534)
    try:
        yield
    finally:
        if root:
            os.seteuid(0)
            os.setegid(0)


def refusal(port: str) -> str:
    with as_nobody(), pytest.raises(DeviceError) as caught:
        SerialTransport(port)
    return str(caught.value)


@pytest.mark.parametrize("how", ["pty", "symlink"])
def test_a_port_this_user_may_not_open_says_permission_denied_and_why(pty, how) -> None:
    """A chmod-000 pty (or a symlink to one, in a folder anyone may read). As root, permissions do not apply: the open
    is tried as user nobody (``seteuid``; every module already imported), so the kernel refuses it for real."""
    path = pty()
    with tempfile.TemporaryDirectory() as folder:
        os.chmod(folder, 0o755)
        port = path if how == "pty" else os.path.join(folder, "by-id")
        if how == "symlink":
            os.symlink(path, port)
        os.chmod(path, 0)
        assert refusal(port) == f"cannot open serial port {port!r}: Permission denied (its mode is 000: only root may open it)"
        os.chmod(path, 0o060)  # its group alone may (as the owner, were this not root, would not)
        group = grp.getgrgid(os.stat(path).st_gid).gr_name
        assert refusal(port) == (f"cannot open serial port {port!r}: Permission denied (only root and group {group} may "
                                 f"open it: add yourself to {group} and log in again)")


def test_an_out_folder_this_user_may_not_write_is_refused_before_anything(tmp_path) -> None:
    """Checked with the rest of ``--out``, first (it was found only as the log's temporary was made, after the rig
    was loaded, and named ``log`` rather than the option). As nobody if this is root (``as_nobody``)."""
    with tempfile.TemporaryDirectory() as folder:
        os.chmod(folder, 0o555)
        with as_nobody(), pytest.raises(OutputError) as caught:
            outputs.check(Path(folder) / "run.mcap", "--out", False, (".mcap",))
        assert str(caught.value) == f"--out {folder}/run.mcap: folder {folder} is not writable by this user"
        assert os.listdir(folder) == []
    assert outputs.check(tmp_path / "run.mcap", "--out", False, (".mcap",)) == tmp_path / "run.mcap"


@pytest.mark.parametrize("removed, channel", [("limits=", "motor1"), ("limits.motor3=", "motor3")])
def test_the_bench_refuses_to_drive_a_channel_without_limits_before_any_port_opens(capsys, tmp_path, removed, channel) -> None:
    """Nothing would clamp what the experiment sends the hardware (``--set limits=`` had run a 50-V sweep on the ±6-V
    helicopter in simulation without a word); the same rig without the ``--set`` gets as far as the board's port."""
    code, err = bench_run(capsys, tmp_path / "a.mcap", GIMBAL_QUAD, removed, "devices.ioboard.port=/dev/rig-test-no-such-port")
    assert code == 2 and one_line(err) == (f"rig run: error: limits.{channel}: the bench drives {channel!r} and the rig sets it no "
                                           f"[limits.{channel}] (min, max): nothing would clamp what the experiment sends the hardware")
    code, err = bench_run(capsys, tmp_path / "a.mcap", GIMBAL_QUAD, "devices.ioboard.port=/dev/rig-test-no-such-port")
    assert code == 2 and "ioboard: cannot open serial port '/dev/rig-test-no-such-port'" in err
    assert list(tmp_path.iterdir()) == []
    code, out, err = run_cli(capsys, "run", "hold", "--rig", GIMBAL_QUAD, "--backend", "lockstep", "--out", tmp_path / "sim.mcap",
                             *SHORT, "--set", removed)
    assert code == 0, err  # a simulation runs as its rig file says
