"""Fault injection in front of a device emulator: what the host receives is damaged, the device itself is not.

``FaultyEmulator`` wraps any emulator (bytes: ``DeviceEmulator``; CAN frames:
``FrameEmulator``) and filters what it answers or emits while a fault window
is open, on the emulator's own clock:

- ``dropout`` — nothing arrives (a hung device, a cut cable, lost heartbeats);
  the emulator keeps running, so it resumes where the device would be;
- ``corrupt`` — one random bit of every reply or emission flipped (bytes only:
  a CAN controller drops a frame with a bad CRC, which is a dropout);
- ``garbage`` — random bytes before every reply or emission (line noise).

Everything else (attributes the tests inspect) is the wrapped emulator's.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from typing import Any

BYTE_KINDS = ("dropout", "corrupt", "garbage")
FRAME_KINDS = ("dropout",)
GARBAGE_BYTES = 16


class FaultyEmulator:
    """``emulator`` with ``windows`` of (kind, start [s], end [s]) applied to its output (see module docstring)."""

    def __init__(self, emulator: Any, windows: Sequence[tuple[str, float, float]], clock_s: Callable[[], float], seed: int = 0) -> None:
        self._emulator = emulator
        self._windows = list(windows)
        self._clock_s = clock_s
        self._rng = random.Random(seed)
        self.damaged = 0  # replies or emissions the faults changed

    def __getattr__(self, name: str) -> Any:
        return getattr(self._emulator, name)

    def _active(self) -> str | None:
        now = self._clock_s()
        return next((kind for kind, start, end in self._windows if start <= now < end), None)

    def _filter(self, out: Any) -> Any:
        kind = self._active()
        if kind is None or not out:
            return out
        self.damaged += 1
        if kind == "dropout":
            return type(out)()
        if kind == "corrupt":
            damaged = bytearray(out)
            bit = self._rng.randrange(8 * len(damaged))
            damaged[bit // 8] ^= 1 << (bit % 8)
            return bytes(damaged)
        return self._rng.randbytes(GARBAGE_BYTES) + out

    def feed(self, data: Any) -> Any:
        return self._filter(self._emulator.feed(data))

    def next_event_s(self) -> float | None:
        return self._emulator.next_event_s()

    def emit(self) -> Any:
        return self._filter(self._emulator.emit())


def wrap(emulator: Any, device: str, faults: Sequence[dict[str, Any]], clock_s: Callable[[], float]) -> Any:
    """``emulator`` behind the ``faults`` (``rig.faults.Fault.as_dict``) that name ``device`` and act on its output."""
    windows = [(f["kind"], f["at_s"], f["at_s"] + f["duration_s"]) for f in faults
               if f["device"] == device and f["kind"] in BYTE_KINDS]
    return FaultyEmulator(emulator, windows, clock_s, seed=len(device)) if windows else emulator
