"""Byte transports: a pyserial port (bench, or a pty to an emulator) and the in-process lockstep link.

A transport moves bytes and owns timeouts; it knows nothing of any protocol.
``read`` returns whatever arrived (``timeout_s = 0``: without waiting; else at
least one byte) or ``b""`` after ``timeout_s``. ``fileno`` is the descriptor
the session waits on (None when there is nothing to wait for: in lockstep every
byte is already there). ``close`` is idempotent; transports are context managers.
"""

from __future__ import annotations

import select
from collections.abc import Sequence
from typing import Protocol

import serial

from drivers.emulation import LockstepTimer
from rig.errors import DeviceError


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


def wait_readable(transports: Sequence[Transport], timeout_s: float) -> None:
    """Wait up to ``timeout_s`` [s] until one of ``transports`` has bytes (returns at once if none can wait)."""
    fds = [fd for t in transports if (fd := t.fileno()) is not None]
    if fds and timeout_s > 0:
        select.select(fds, [], [], timeout_s)


class SerialTransport:
    """pyserial port by path or URL (``/dev/ttyACM0``, a pty path, ``loop://``)."""

    def __init__(self, port: str, baud: int = 115200) -> None:
        try:
            self._serial = serial.serial_for_url(port, baudrate=baud, timeout=0, write_timeout=1.0)
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"cannot open serial port {port!r}: {exc}") from None
        self.port = port

    def write(self, data: bytes) -> None:
        try:
            self._serial.write(data)
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"write to {self.port} failed: {exc}") from None

    def read(self, timeout_s: float) -> bytes:
        try:
            if timeout_s <= 0:
                waiting = self._serial.in_waiting
                return self._serial.read(waiting) if waiting else b""
            self._serial.timeout = timeout_s
            first = self._serial.read(1)
            if not first:
                return b""
            waiting = self._serial.in_waiting
            return first + (self._serial.read(waiting) if waiting else b"")
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"read from {self.port} failed: {exc}") from None

    def close(self) -> None:
        if self._serial.is_open:
            self._serial.close()

    def fileno(self) -> int | None:
        return self._serial.fileno() if self._serial.is_open else None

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
