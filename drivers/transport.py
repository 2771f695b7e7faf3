"""Byte transports: a pyserial port (bench, or a pty to an emulator) and the in-process lockstep link.

A transport moves bytes and owns timeouts; it knows nothing of any protocol.
``read`` returns whatever arrived (``timeout_s = 0``: without waiting; else at
least one byte) or ``b""`` after ``timeout_s``. ``fileno`` is the descriptor
the session waits on (None when there is nothing to wait for: in lockstep every
byte is already there). ``close`` is idempotent; transports are context managers.

A serial port survives being unplugged (``Reconnectable``): pyserial then
raises ``SerialException``, ``OSError`` from ``in_waiting`` or
``termios.error`` from a flush. The port is closed, a ``link_lost`` event
reported, reads return nothing and writes are dropped while it is gone (their
bytes counted in ``dropped_write_bytes``, which the device's health reports),
and the path is reopened every ``retry_s``; when that succeeds ``reconnects``
grows and a ``link_back`` event is reported — the session then
repeats the device's handshake (``Device.open``), which every protocol here
allows. Use a stable path (``/dev/serial/by-id/…``): a replugged USB adapter
may come back as another ``ttyACMn``.

On a POSIX port (a device path or a pty; not a URL like ``loop://``) the
cycle's calls go straight to the descriptor pyserial opened non-blocking: a
non-waiting ``read`` asks ``in_waiting`` (the ``TIOCINQ`` ioctl, which is also
what fails on a hung-up or orphaned port) and reads exactly that many bytes with
one ``os.read``, a ``write`` is one ``os.write`` (pyserial's ``write`` takes over
the rest of a partial one, with its write timeout). pyserial's calls add a
``select`` and its timeout bookkeeping to each: ``benchmarks/bench_transports.py``
measures both paths.

Why ask first, even non-blocking: Linux's tty read (``n_tty_read``), whenever
the line discipline holds less than it was asked for, waits for the port's
buffer work — the kernel worker, at normal priority, that moves what the port
received into the line discipline — before it returns ``EAGAIN`` or a short
read. On a busy machine that worker waits its turn, and so did the real-time
loop: 3.5–5 % of the reads of a pty being written slept, some for 2.6 ms
(``tests/runtime/test_serial_transport.py``); the emulated 1-kHz hold under load
had 101 overruns in 14 858 cycles and latency p99 558 µs, against 33 and 201 µs
asking first. USB-serial ports deliver through the same buffer work. The ioctl
counts only what the line discipline holds; bytes still with the worker are read
by a later call (a ``select`` on the descriptor, which the session uses to wait
for a reply, does flush them).
"""

from __future__ import annotations

import errno
import grp
import os
import select
import stat
import termios
import time
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import serial
from serial.serialposix import Serial as PosixSerial

from drivers.device import EventQueue
from drivers.emulation import LockstepTimer
from rig.errors import DeviceError, os_reason

LINK_ERRORS = (serial.SerialException, OSError, termios.error)  # what an unplugged port raises, by call
RETRY_S = 0.1  # how often a lost serial port is reopened [s]


class Transport(Protocol):
    """What a driver needs from a byte channel."""

    def write(self, data: bytes) -> None:
        """Send ``data`` completely."""

    def read(self, timeout_s: float) -> bytes:
        """Return the bytes available now, waiting up to ``timeout_s`` [s] for the first."""

    def close(self) -> None:
        """Release the channel (idempotent)."""

    def fileno(self) -> int | None:
        """Descriptor to wait on for readable bytes, or None."""


@runtime_checkable
class Reconnectable(Protocol):
    """A transport that can lose its link and regain it (see module docstring)."""

    events: EventQueue
    reconnects: int


def wait_readable(transports: Sequence[Transport], timeout_s: float) -> None:
    """Wait up to ``timeout_s`` [s] until one of ``transports`` has bytes (returns at once if none can wait)."""
    fds = [fd for t in transports if (fd := t.fileno()) is not None]
    if fds and timeout_s > 0:
        select.select(fds, [], [], timeout_s)


def port_reason(port: str, exc: BaseException) -> str:
    """Why serial path ``port`` did not open (``exc``): what the path is when it is not a terminal — a regular file, a
    FIFO, a character device that is no tty (``/dev/null``: pyserial's configuring fails with ``ENOTTY``) — else the
    operating system's reason."""
    reason = os_reason(exc)
    try:
        mode = os.stat(port).st_mode
    except OSError:  # missing, no permission, a URL: the OS's (or pyserial's) reason says it
        return reason
    for test, kind in ((stat.S_ISREG, "a regular file"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return f"{kind}, not a serial port"
    if reason == os.strerror(errno.ENOTTY):
        return f"not a serial port ({reason})"
    if reason == os.strerror(errno.EACCES):
        return f"{reason} ({_access_hint(port)})"
    return reason


def _access_hint(port: str) -> str:
    """What to do about a serial port this user may not open: join the group that may (``dialout`` on most Linux
    systems), or, if not even its group may, its mode."""
    info = os.stat(port)
    if info.st_mode & 0o060 == 0o060:
        try:
            group = grp.getgrgid(info.st_gid).gr_name
        except KeyError:
            group = str(info.st_gid)
        return f"only root and group {group} may open it: add yourself to {group} and log in again"
    return f"its mode is {stat.S_IMODE(info.st_mode):03o}: only root may open it"


def _read_now(link: PosixSerial) -> bytes:
    """What a POSIX port's line discipline holds now, read without waiting on the kernel's tty buffer work (module
    docstring); ``in_waiting`` raises when the port is gone."""
    waiting = link.in_waiting
    return os.read(link.fd, waiting) if waiting else b""


class SerialTransport:
    """pyserial port by path or URL (``/dev/ttyACM0``, a pty path, ``loop://``) that reconnects when unplugged."""

    def __init__(self, port: str, baud: int = 115200, retry_s: float = RETRY_S) -> None:
        self.port = port
        self.baud = baud
        self.retry_s = retry_s
        self.events = EventQueue()
        self.reconnects = 0
        self.dropped_write_bytes = 0  # bytes written while the port was gone (the failing write's unsent rest too)
        self.bytes_read = 0  # every byte read so far (a failed handshake says whether anything arrived)
        self._lost_at: float | None = None
        self._dropped_at_loss = 0  # dropped_write_bytes when the port was last lost
        self._next_try = 0.0
        self._closed = False
        try:
            self._serial: serial.SerialBase | None = self._open()
        except LINK_ERRORS as exc:
            raise DeviceError(f"cannot open serial port {port!r}: {port_reason(port, exc)}") from None

    def _open(self) -> serial.SerialBase:
        return serial.serial_for_url(self.port, baudrate=self.baud, timeout=0, write_timeout=1.0)

    def _lose(self, what: str, exc: BaseException) -> None:
        try:
            self._serial.close()
        except LINK_ERRORS:
            pass
        self._serial = None
        self._lost_at = time.monotonic()
        self._dropped_at_loss = self.dropped_write_bytes
        self._next_try = self._lost_at + self.retry_s
        self.events.report("error", "link_lost", f"{self.port}: {what} failed ({type(exc).__name__}: {exc}); "
                                                 f"reopening every {self.retry_s:g} s")

    def _link(self) -> serial.SerialBase | None:
        """The open port, after a reopen attempt if it was lost and the retry time has come (None once closed)."""
        if self._closed:
            return None
        if self._serial is None and time.monotonic() >= self._next_try:
            try:
                self._serial = self._open()
            except LINK_ERRORS:
                self._next_try = time.monotonic() + self.retry_s
                return None
            self.reconnects += 1
            self.events.report("info", "link_back", f"{self.port}: reopened after {time.monotonic() - self._lost_at:.3f} s; "
                                                    f"{self.dropped_write_bytes - self._dropped_at_loss} bytes written "
                                                    "meanwhile were dropped")
        return self._serial

    def write(self, data: bytes) -> None:
        link = self._link()
        if link is None:
            if self._closed:
                raise DeviceError(f"write to {self.port} after close")
            self.dropped_write_bytes += len(data)
            return
        try:
            if type(link) is PosixSerial:
                try:
                    written = os.write(link.fd, data)
                except BlockingIOError:
                    written = 0
                if written == len(data):
                    return
                data = data[written:]
            link.write(data)
        except LINK_ERRORS as exc:
            self._lose("write", exc)
            self.dropped_write_bytes += len(data)  # in this outage's count

    def read(self, timeout_s: float) -> bytes:
        link = self._link()
        if link is None:
            return b""
        try:
            if timeout_s <= 0:
                if type(link) is PosixSerial:
                    data = _read_now(link)
                else:
                    waiting = link.in_waiting
                    data = link.read(waiting) if waiting else b""
            else:
                link.timeout = timeout_s
                data = link.read(1)
                if data and (waiting := link.in_waiting):
                    data += link.read(waiting)
        except LINK_ERRORS as exc:
            self._lose("read", exc)
            return b""
        self.bytes_read += len(data)
        return data

    def close(self) -> None:
        self._closed = True
        if self._serial is not None and self._serial.is_open:
            try:
                self._serial.close()
            except LINK_ERRORS:
                pass

    def fileno(self) -> int | None:
        return self._serial.fileno() if self._serial is not None and self._serial.is_open else None

    def __enter__(self) -> "SerialTransport":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LoopbackLink:
    """In-process link to a device emulator on the lockstep clock (``drivers.emulation.DeviceEmulator``).

    Each host write is handed to ``emulator.feed`` at once and its reply queued
    for the host; what the emulator emits by itself (a streaming IMU's frames,
    a watchdog expiry) is scheduled on the virtual clock at the time the
    emulator asks for, so the same codec bytes flow as on a real port with no
    threads, no OS buffers and no wall-clock waits.
    """

    def __init__(self, emulator, clock) -> None:
        self._emulator = emulator
        self._rx = bytearray()
        self.closed = False
        self._timer = LockstepTimer(emulator, clock, self._rx.extend)

    def write(self, data: bytes) -> None:
        if self.closed:
            raise DeviceError("write on a closed loopback link")
        self._rx += self._emulator.feed(data)
        self._timer.reschedule()

    def read(self, timeout_s: float) -> bytes:
        data = bytes(self._rx)
        self._rx.clear()
        return data

    def close(self) -> None:
        self.closed = True
        self._timer.stopped = True

    def fileno(self) -> int | None:
        return None

    def __enter__(self) -> "LoopbackLink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
