"""What a device emulator offers its hosts: bytes in → reply bytes out, plus output of its own at chosen times.

An emulator is the device side of a protocol's codec backed by the simulated
world (``drivers.sim_world``). ``feed`` answers host bytes at once (a request
→ a reply). A device that talks on its own — an IMU streaming at its rate, a
board whose watchdog expires — says when via ``next_event_s`` and produces
those bytes in ``emit``. The lockstep link (``drivers.transport.LoopbackLink``)
schedules ``emit`` on the virtual clock; the emulator process
(``drivers.emulator_process``) sleeps until the earliest ``next_event_s`` of
its emulators on the wall clock. Emulators read time from the clock they were
built with, which is the event's time while ``emit`` runs.
"""

from __future__ import annotations

from typing import Protocol


class DeviceEmulator(Protocol):
    """The device side of one link (see module docstring)."""

    def feed(self, data: bytes) -> bytes:
        """Consume host bytes received now; return the bytes the device answers at once."""

    def next_event_s(self) -> float | None:
        """Time [s] of the next output the device produces by itself, or None."""

    def emit(self) -> bytes:
        """The bytes the device sends by itself now (called at ``next_event_s``)."""
