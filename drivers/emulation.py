"""What a device emulator offers its hosts: bytes in → reply bytes out, plus output of its own at chosen times.

An emulator is the device side of a protocol's codec backed by the simulated
world (``drivers.sim_world``). ``feed`` answers host bytes at once (a request
→ a reply). A device that talks on its own — an IMU streaming at its rate, a
board whose watchdog expires — says when via ``next_event_s`` and produces
those bytes in ``emit``. The lockstep link (``drivers.transport.LoopbackLink``)
schedules ``emit`` on the virtual clock (``LockstepTimer``); the emulator process
(``drivers.emulator_process``) sleeps until the earliest ``next_event_s`` of
its emulators on the wall clock. Emulators read time from the clock they were
built with, which is the event's time while ``emit`` runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol


class DeviceEmulator(Protocol):
    """The device side of one link (see module docstring)."""

    def feed(self, data: bytes) -> bytes:
        """Consume host bytes received now; return the bytes the device answers at once."""

    def next_event_s(self) -> float | None:
        """Time [s] of the next output the device produces by itself, or None."""

    def emit(self) -> bytes:
        """The bytes the device sends by itself now (called at ``next_event_s``)."""


class FrameEmulator(Protocol):
    """The device side of a CAN node: frames instead of bytes (``drivers.canbus``)."""

    def feed(self, frame: Any) -> list[Any]:
        """A frame seen on the bus now; return the frames the node answers at once."""

    def next_event_s(self) -> float | None:
        """Time [s] of the node's next spontaneous transmission, or None."""

    def emit(self) -> list[Any]:
        """The frames the node sends by itself now."""


def next_period_s(scheduled: float, period: float, now: float) -> float:
    """The first slot of ``scheduled``'s phase after ``now`` [s]: one ``period`` on when on time. A late wall-clock
    emit — the emulator process fell behind, not the device — skips the slots it missed and keeps the phase:
    re-phased to ``now``, every node one process serves would be late together and line up for good (four ESCs
    sending their Status in one host cycle), as separate devices never are."""
    t = scheduled + period
    if t > now:
        return t
    late = scheduled + (math.floor((now - scheduled) / period) + 1) * period
    return late if late > now else late + period


class LockstepTimer:
    """Runs an emulator's self-timed output on the virtual clock: ``deliver(emulator.emit())`` at each ``next_event_s``.

    Call ``reschedule()`` after anything that may change the emulator's next
    event (construction, a ``feed``). An emulator whose next event does not
    move past the one just handled would loop forever at one instant; that is
    a bug, raised as ``RuntimeError``.

    An event that moves later (a watchdog every command pushes back) keeps its
    queue entry: when that comes due it is armed again for the new time, so a
    1-kHz command stream costs one entry per watchdog period, not one per command.
    """

    def __init__(self, emulator: Any, clock: Any, deliver: Callable[[Any], None]) -> None:
        self._emulator = emulator
        self._clock = clock
        self._deliver = deliver
        self._scheduled: int | None = None  # when the emulator's next event is due [ns]
        self._armed: int | None = None  # when the live queue entry comes due [ns] (at or before _scheduled)
        self._generation = 0
        self.stopped = False
        self.reschedule()

    def reschedule(self) -> None:
        """Schedule the emulator's next event if it changed."""
        t_s = self._emulator.next_event_s()
        t_ns = None if t_s is None else round(t_s * 1e9)
        if t_ns == self._scheduled:
            return
        self._scheduled = t_ns
        if t_ns is not None and (self._armed is None or t_ns < self._armed):
            self._arm(t_ns)

    def _arm(self, t_ns: int) -> None:
        self._generation += 1
        self._armed = t_ns
        generation = self._generation
        self._clock.schedule(t_ns, lambda: self._fire(generation))

    def _fire(self, generation: int) -> None:
        if generation != self._generation or self.stopped:
            return
        self._armed = None
        if self._scheduled is None:  # the event went away after this entry was armed
            return
        if self._scheduled > self._clock.now_ns():  # it moved later: come back then
            self._arm(self._scheduled)
            return
        fired, self._scheduled = self._scheduled, None
        self._deliver(self._emulator.emit())
        t_s = self._emulator.next_event_s()
        if t_s is not None and fired is not None and round(t_s * 1e9) <= fired:
            raise RuntimeError(f"{type(self._emulator).__name__} asked for its next event at or before the one it just handled")
        self.reschedule()
