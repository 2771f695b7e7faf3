"""``SerialTransport`` on a POSIX port goes straight to the descriptor: what it must keep of pyserial's behaviour.

Bytes in order and complete (more queued than a tty's line discipline holds, a
write the port can only take in part), a port that is gone still reported as a
lost link though it reads empty like an idle one, and a non-waiting read that
does not sleep on the kernel's tty buffer work while another process writes.
"""

from __future__ import annotations

import fcntl
import os
import resource
import select
import subprocess
import sys
import threading
import time
import tty

import pytest

from drivers.transport import SerialTransport
from rig.errors import DeviceError

TIOCVHANGUP = 0x5437  # Linux: hang up the tty (what a USB adapter's disconnect does to an open port)


@pytest.fixture
def pty_port():
    master, slave = os.openpty()
    tty.setraw(slave)
    transport = SerialTransport(os.ttyname(slave))
    yield master, slave, transport
    transport.close()
    for fd in (master, slave):
        try:
            os.close(fd)
        except OSError:
            pass


def _read_until(transport: SerialTransport, n: int, timeout_s: float = 5.0) -> bytes:
    got = b""
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        got += transport.read(0)
    return got


LINE_DISCIPLINE_BYTES = 4096  # Linux's n_tty buffer: a read gets at most 4095 bytes, the rest waits in the pty


def test_a_non_waiting_read_takes_everything_queued_in_order_even_past_one_chunk(pty_port) -> None:
    master, _, transport = pty_port
    data = bytes(i % 251 for i in range(3 * LINE_DISCIPLINE_BYTES + 123))
    sent = 0
    while sent < len(data):  # 12 KiB: the pty's buffers hold it all until the transport reads, 4 KiB at most a call
        sent += os.write(master, data[sent : sent + 1024])
    assert _read_until(transport, len(data)) == data
    assert transport.read(0) == b"" and not transport.events.drain()


def test_a_write_the_port_takes_only_in_part_is_finished_by_pyserial_in_order(pty_port) -> None:
    master, _, transport = pty_port
    data = bytes(i % 253 for i in range(300_000))  # far more than a pty buffers: the first os.write is partial
    received = bytearray()

    def drain() -> None:
        time.sleep(0.05)  # the writer fills the pty first
        while len(received) < len(data) and select.select([master], [], [], 2.0)[0]:  # ends 2 s after the last byte
            received.extend(os.read(master, 65536))

    reader = threading.Thread(target=drain)
    reader.start()
    transport.write(data)
    reader.join(10.0)
    assert bytes(received) == data and transport.dropped_write_bytes == 0 and not transport.events.drain()


def test_a_port_whose_other_end_closed_reads_empty_but_is_reported_lost(pty_port) -> None:
    master, slave, transport = pty_port
    os.write(master, b"last")
    assert _read_until(transport, 4) == b"last"
    os.close(master)  # the device side is gone: its reads return nothing, as an idle port's do
    os.close(slave)
    assert transport.read(0) == b""
    (lost,) = transport.events.drain()
    assert lost.kind == "link_lost" and "OSError" in lost.message and transport.fileno() is None


def test_a_hung_up_port_is_reported_lost(pty_port) -> None:
    _, _, transport = pty_port
    try:
        fcntl.ioctl(transport._serial.fd, TIOCVHANGUP)
    except OSError as exc:  # needs CAP_SYS_ADMIN
        pytest.skip(f"cannot hang up a tty here: {exc}")
    assert transport.read(0) == b""
    (lost,) = transport.events.drain()
    assert lost.kind == "link_lost"


def test_a_closed_transport_reads_nothing_and_refuses_writes_by_name(pty_port) -> None:
    _, _, transport = pty_port
    transport.close()  # pyserial has dropped the descriptor: neither call may reach it (a TypeError once)
    assert transport.read(0) == b"" and transport.read(0.01) == b""
    with pytest.raises(DeviceError, match="after close"):  # every driver's close catches it (a second close writes)
        transport.write(b"late")
    assert not transport.events.drain()  # closing is not a lost link


WRITER = """
import os, sys, time
fd = int(sys.argv[1])
os.set_blocking(fd, False)
end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:  # a device streaming 30-byte frames at 5 kHz
    try:
        os.write(fd, bytes(30))
    except BlockingIOError:  # the reader fell behind: drop, as a UART does
        pass
    time.sleep(0.0002)
"""


def test_a_non_waiting_read_of_a_port_being_written_never_sleeps_on_the_tty_buffer_work(pty_port) -> None:
    """A read that asks for more than the line discipline holds waits, in the kernel, for the worker that moves what
    the port received into it (``drivers.transport``'s docstring): a voluntary context switch of the reading thread,
    milliseconds on a busy machine. Reading what ``in_waiting`` reports never does: of the ~8 000 reads here, the
    4096-byte read this replaced slept in 295–432 (four runs on a quiet machine); this one in none. (On a machine
    so loaded that the writer itself starves, the old read may pass too: this tells them apart when it is quiet.)"""
    master, _, transport = pty_port
    writer = subprocess.Popen([sys.executable, "-c", WRITER, str(master), "2.5"], pass_fds=(master,))
    try:
        time.sleep(0.3)  # the writer is running
        reads = slept = received = 0
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            before = resource.getrusage(resource.RUSAGE_THREAD).ru_nvcsw
            received += len(transport.read(0))
            slept += resource.getrusage(resource.RUSAGE_THREAD).ru_nvcsw > before
            reads += 1
            time.sleep(0.0001)
    finally:
        writer.wait(timeout=10)
    assert reads > 3000 and received > 100_000  # the reads ran, and took the stream (30 B every ~0.25 ms)
    assert slept <= reads // 1000, f"{slept} of {reads} reads slept"

