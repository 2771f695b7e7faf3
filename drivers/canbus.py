"""CAN links: one bus shared by several devices, on python-can (bench, emulated) or in-process (lockstep).

A CAN device is handed a ``FrameLink`` instead of a byte transport: ``send``
a ``can.Message``; ``recv()`` returns every frame seen on the bus since the
last call, without waiting. Several devices on one ``[buses.NAME]`` each get
their own link onto the same bus:

- ``SharedBus`` wraps one python-can bus (``socketcan`` on the bench,
  ``slcan`` over a pty to the emulator process, ``virtual`` in-process) and fans
  every received frame out to each device's link;
- ``LockstepCanBus`` is the bus in lockstep: a host send reaches every node
  emulator on it at once (``FrameEmulator.feed``), their answers and their
  self-timed frames (scheduled on the virtual clock) reach every host link.

As on a real bus a node does not receive its own frames.
"""

from __future__ import annotations

import errno
from typing import Any, Protocol

import can

from drivers.emulation import FrameEmulator, LockstepTimer
from drivers.faulty import ERROR_FLOOD_PER_S
from drivers.slcan_bus import BufferedSlcanBus
from drivers.transport import port_reason
from rig.errors import DeviceError, os_reason

SLCAN_PROBE_S = 1.0  # an SLCAN adapter answers its version command within this [s] (USB CDC: ~1 ms)


class FrameLink(Protocol):
    """What a CAN device needs from its bus (see module docstring)."""

    def send(self, frame: can.Message) -> None:
        """Put ``frame`` on the bus."""

    def recv(self) -> list[can.Message]:
        """The frames seen on the bus since the last call (never waits)."""

    def fileno(self) -> int | None:
        """Descriptor to wait on for frames, or None."""

    def close(self) -> None:
        """Release this device's view of the bus (idempotent)."""

    @property
    def error_frames(self) -> int:
        """CAN error frames seen on the bus so far (not delivered as frames; devices put them in their health)."""

    @property
    def send_errors(self) -> int:
        """Frames of this link the controller could not send (bus-off, transmit buffer full): counted, never raised.

        Per link, so per device: each device on a shared bus counts its own lost frames."""

    @property
    def malformed_lines(self) -> int:
        """Garbled lines from an SLCAN adapter (bytes damaged on its serial link): dropped, counted; 0 elsewhere."""

    @property
    def adapter_refusals(self) -> int:
        """Commands an SLCAN adapter refused (its BEL reply: a frame it could not queue, lost); 0 elsewhere."""


def link_counters(link: FrameLink) -> dict[str, int]:
    """A CAN device's share of its link's counters, for its health's ``extra``: ``send_errors`` (its own frames
    python-can failed to send) and the bus's ``bus_error_frames``, ``bus_malformed_lines`` and
    ``bus_adapter_refusals`` (frames an SLCAN adapter refused to queue, whoever sent them)."""
    return {"bus_error_frames": link.error_frames, "send_errors": link.send_errors, "bus_malformed_lines": link.malformed_lines,
            "bus_adapter_refusals": link.adapter_refusals}


class _Endpoint:
    """One device's view of a shared bus."""

    def __init__(self, owner: Any) -> None:
        self._owner = owner
        self.queue: list[can.Message] = []
        self.closed = False
        self.send_errors = 0

    def send(self, frame: can.Message) -> None:
        if self.closed:
            raise DeviceError("send on a closed CAN link")
        if not self._owner.send_from(self, frame):
            self.send_errors += 1

    def recv(self) -> list[can.Message]:
        self._owner.pump()
        frames, self.queue = self.queue, []
        return frames

    def fileno(self) -> int | None:
        return self._owner.fileno()

    @property
    def error_frames(self) -> int:
        return self._owner.error_frames

    @property
    def malformed_lines(self) -> int:
        return self._owner.malformed_lines

    @property
    def adapter_refusals(self) -> int:
        return self._owner.adapter_refusals

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._owner.release(self)


class SharedBus:
    """A python-can bus shared by several devices; the bus shuts down when the last link closes."""

    def __init__(self, bus: can.BusABC, name: str = "") -> None:
        self._bus = bus
        self.name = name
        self._endpoints: list[_Endpoint] = []
        self.error_frames = 0

    def endpoint(self) -> FrameLink:
        """A new device link onto this bus."""
        link = _Endpoint(self)
        self._endpoints.append(link)
        return link

    @property
    def malformed_lines(self) -> int:
        """The SLCAN reader's garbled lines (``BufferedSlcanBus``); 0 on other interfaces."""
        return getattr(self._bus, "malformed_lines", 0)

    @property
    def adapter_refusals(self) -> int:
        """The SLCAN adapter's BEL replies (``BufferedSlcanBus``); 0 on other interfaces."""
        return getattr(self._bus, "refusals", 0)

    def send_from(self, sender: _Endpoint, frame: can.Message) -> bool:
        """Send ``frame``; whether it went (a controller that refuses — bus-off, buffer full — costs the frame)."""
        try:
            self._bus.send(frame)
        except can.CanError:
            return False
        return True

    def pump(self) -> None:
        """Move every frame waiting on the bus into each link's queue."""
        try:
            while (frame := self._bus.recv(0)) is not None:
                if frame.is_error_frame:
                    self.error_frames += 1
                    continue
                for link in self._endpoints:
                    link.queue.append(frame)
        except can.CanError as exc:
            raise DeviceError(f"CAN bus {self.name}: receive failed: {exc}") from None

    def fileno(self) -> int | None:
        try:
            fd = self._bus.fileno()
        except NotImplementedError:
            return None
        return fd if isinstance(fd, int) and fd >= 0 else None

    def release(self, link: _Endpoint) -> None:
        self._endpoints.remove(link)
        if not self._endpoints:
            self._bus.shutdown()


class LockstepCanBus:
    """The in-process bus of the lockstep backend: host links and node emulators, on the virtual clock.

    The simulated bus is error-free unless a fault window says otherwise: ``bus_off`` (nothing is delivered,
    every host send fails and is counted) or ``error_flood`` (``ERROR_FLOOD_PER_S`` error frames a second).
    """

    def __init__(self, clock: Any, faults: list[tuple[str, float, float]] | None = None) -> None:
        self._clock = clock
        self._endpoints: list[_Endpoint] = []
        self._timers: list[LockstepTimer] = []
        self._emulators: list[FrameEmulator] = []
        self._faults = faults or []
        self.malformed_lines = 0  # frames, not bytes: nothing to garble
        self.adapter_refusals = 0  # no adapter

    def _fault(self, kind: str) -> bool:
        now = self._clock.now_s()
        return any(k == kind and start <= now < end for k, start, end in self._faults)

    @property
    def error_frames(self) -> int:
        """Error frames so far: those of every ``error_flood`` window up to now."""
        now = self._clock.now_s()
        return sum(round(ERROR_FLOOD_PER_S * max(0.0, min(now, end) - start)) for k, start, end in self._faults if k == "error_flood")

    def attach(self, emulator: FrameEmulator) -> None:
        """Put a node emulator on the bus; its self-timed frames go out at its ``next_event_s``."""
        self._emulators.append(emulator)
        self._timers.append(LockstepTimer(emulator, self._clock, self._broadcast_from_nodes))

    def endpoint(self) -> FrameLink:
        """A new host device link onto this bus."""
        link = _Endpoint(self)
        self._endpoints.append(link)
        return link

    def send_from(self, sender: _Endpoint, frame: can.Message) -> bool:
        """Deliver ``frame`` to the other links and every node at once; False (not sent) while bus-off."""
        if self._fault("bus_off"):
            return False
        frame = _stamped(frame, self._clock.now_s())
        for link in self._endpoints:
            if link is not sender:
                link.queue.append(frame)
        for emulator, timer in zip(self._emulators, self._timers):
            self._broadcast_from_nodes(emulator.feed(frame))
            timer.reschedule()
        return True

    def _broadcast_from_nodes(self, frames: list[can.Message]) -> None:
        if self._fault("bus_off"):
            return
        now = self._clock.now_s()
        for frame in frames:
            frame = _stamped(frame, now)
            for link in self._endpoints:
                link.queue.append(frame)

    def pump(self) -> None:
        """Nothing to move: frames are delivered when they are sent."""

    def fileno(self) -> int | None:
        return None

    def release(self, link: _Endpoint) -> None:
        self._endpoints.remove(link)
        if not self._endpoints:
            for timer in self._timers:
                timer.stopped = True


def _stamped(frame: can.Message, t_s: float) -> can.Message:
    return can.Message(timestamp=t_s, arbitration_id=frame.arbitration_id, is_extended_id=frame.is_extended_id,
                       is_remote_frame=frame.is_remote_frame, dlc=frame.dlc, data=frame.data)


def open_socketcan(channel: str, bitrate: int) -> SharedBus:
    """The bench's SocketCAN interface ``channel`` (e.g. ``can0``)."""
    return open_bus("socketcan", channel, bitrate)


def open_slcan(channel: str, bitrate: int) -> SharedBus:
    """An SLCAN adapter on serial port ``channel`` (the emulator process serves one per bus on a pty)."""
    return open_bus("slcan", channel, bitrate)


def open_virtual(channel: str, bitrate: int) -> SharedBus:
    """python-can's in-process ``virtual`` bus ``channel`` (threads of one process only)."""
    return open_bus("virtual", channel, bitrate)


def _slcan_adapter(channel: str, bitrate: int) -> BufferedSlcanBus:
    """python-can's SLCAN bus on serial port ``channel`` with our reader (``drivers.slcan_bus``), without its 2-s sleep,
    once the adapter has answered its version command ``V``: python-can only writes at open, so a port with no
    adapter behind it (the wrong tty, another device) would otherwise open fine and lose every frame."""
    bus = BufferedSlcanBus(channel=channel, bitrate=bitrate, sleep_after_open=0)
    try:
        answered = bus.get_version(SLCAN_PROBE_S) != (None, None)
    except ValueError:  # a line starting with V that is no version: garbage, or another protocol
        answered = False
    if not answered:
        bus.shutdown()
        raise DeviceError(f"cannot open CAN bus slcan:{channel}: not an SLCAN adapter (no reply to its version command V "
                          f"within {SLCAN_PROBE_S:g} s)")
    return bus


def open_bus(kind: str, channel: str, bitrate: int = 1_000_000) -> SharedBus:
    """A CAN bus of ``kind`` on ``channel`` (slcan: a serial path, opened without its 2-s sleep)."""
    try:
        if kind == "slcan":
            return SharedBus(_slcan_adapter(channel, bitrate), channel)
        return SharedBus(can.Bus(interface=kind, channel=channel), channel)  # socketcan's bitrate is the OS's (ip link)
    except (can.CanError, OSError, ValueError) as exc:
        hint = ""
        if kind == "socketcan" and isinstance(getattr(exc, "errno", None), int) and exc.errno == errno.EAFNOSUPPORT:
            hint = ' (this kernel has no SocketCAN; an SLCAN adapter is transport = "slcan", port = its serial path)'
        reason = port_reason(channel, exc) if kind == "slcan" else os_reason(exc)
        raise DeviceError(f"cannot open CAN bus {kind}:{channel}: {reason}{hint}") from None
