"""Where the emulator process's host reaches its emulators: a pseudo-terminal (``Pty``) or a UDP socket (``UdpPort``).

Each is a ``Port``: the host's bytes go to every emulator behind it, and what those emulators send by themselves
goes out when due (``drivers.emulator_process`` serves them). A CAN bus is a pty with an SLCAN adapter in front of
its node emulators (``drivers.slcan_pty``, kept apart: it needs python-can, which a rig without a CAN bus never
imports).
"""

from __future__ import annotations

import os
import tty
from typing import Any

from drivers.udp import UdpTransport


class Port:
    """Where a host reaches emulators: ``host_bytes`` hands the host's bytes to every emulator and returns
    the answer to send back; ``due_output(now)`` the bytes of every emulator whose own output is due."""

    def __init__(self) -> None:
        self.emulators: list[Any] = []

    def host_bytes(self, data: bytes) -> bytes:
        return b"".join(emulator.feed(data) for emulator in self.emulators)

    def due_output(self, now: float) -> bytes:
        return b"".join(emulator.emit() for emulator in self.emulators if (t := emulator.next_event_s()) is not None and t <= now)


class UdpPort(Port):
    """A MAVLink-over-UDP device: listens on 127.0.0.1 only and answers whoever spoke last; datagrams go whole.

    Its address is what a host connects with: ``udpout:127.0.0.1:PORT`` (pymavlink; mavsdk ``udpout://…``).
    """

    transport = "udp"
    plugged = True

    def __init__(self) -> None:
        super().__init__()
        self.link = UdpTransport("udpin:127.0.0.1:0")
        self.master = self.link.fileno()
        host, port = self.link.local_address
        self.address = f"udpout:{host}:{port}"

    def receive(self) -> bytes:
        return self.link.read(0)

    def send(self, data: bytes) -> None:
        if data:
            self.link.write(data)  # dropped (counted) until a host has spoken

    def close(self) -> None:
        self.link.close()


class Pty(Port):
    """One pseudo-terminal and the emulators behind it. ``drivers.slcan_pty.SlcanPty`` speaks SLCAN instead, for a CAN bus.

    Output the pty cannot take now is dropped (``dropped_bytes``), never queued: a device on a UART or USB CDC
    sends what its link takes and loses what nobody reads. What the pty does hold (~22 KB of kernel buffers on
    Linux) is the host tty's input queue, which a host's open discards (pyserial flushes it, as a closed real
    port never queued it), so a host that connects late reads telemetry from now, not from when it stopped.
    """

    transport = "serial"

    def __init__(self, address: str) -> None:
        super().__init__()
        self.address = address  # a symlink to the current pty
        self.dropped_bytes = 0
        self.master = -1
        self._slave = -1
        self.plug()

    def plug(self) -> None:
        """Open a new pty and point ``address`` at it (atomically)."""
        self.master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(self.master, False)
        self._slave = slave  # kept open so the master never sees EOF/EIO between host opens
        staging = self.address + ".new"
        os.symlink(os.ttyname(slave), staging)
        os.replace(staging, self.address)

    def unplug(self) -> None:
        """Close the pty and remove ``address``: the host's next read fails, as on a pulled cable."""
        os.unlink(self.address)
        self.close()
        self.master = self._slave = -1

    @property
    def plugged(self) -> bool:
        return self.master >= 0

    def receive(self) -> bytes:
        """What the host wrote (nothing if the read fails: the host closed its side)."""
        try:
            return os.read(self.master, 4096)
        except (BlockingIOError, OSError):
            return b""

    def send(self, data: bytes) -> None:
        """Write ``data`` for the host; what the pty cannot take now is dropped and counted (see class docstring)."""
        if not data:
            return
        try:
            written = os.write(self.master, data)
        except (BlockingIOError, OSError):
            written = 0
        self.dropped_bytes += len(data) - written

    def close(self) -> None:
        if self.master >= 0:
            os.close(self.master)
            os.close(self._slave)
