"""Fault injection in front of a device emulator: what the host receives is damaged, the device itself is not.

Two places, both on the emulator's own clock, both open only inside a fault's window:

``FaultyEmulator`` wraps any emulator (bytes: ``DeviceEmulator``; CAN frames:
``FrameEmulator``) and filters what it answers or emits:

- ``dropout`` — nothing arrives (a hung device, a cut cable, lost heartbeats);
  the emulator keeps running, so it resumes where the device would be;
- ``corrupt`` — one random bit of every reply or emission flipped (bytes only:
  a CAN controller drops a frame with a bad CRC, which is a dropout);
- ``garbage`` — random bytes before every reply or emission (line noise);
- ``delay`` — everything held back and delivered at once when the window closes;
- ``reorder`` — each reply or emission held until the next one, which overtakes it;
- ``stuck`` — the first reply or emission of the window sent again in place of every later one
  (a hung sensor repeating itself: same bytes, same sequence number);
- ``clock_jump`` — from the fault's start on, the device's own timestamps run ``duration`` seconds
  ahead (the emulator's ``stamp_offset_s``; its physics keep the true time).

``FaultyWorld`` is the device's view of the simulated plant, for faults of the
sensor itself (the bytes are well formed, the values wrong):

- ``spikes`` — a quarter of the reads off by ``SPIKE`` (output units, every state);
- ``nan`` — every value NaN (devices that send floats).

Everything else of the wrapped objects is theirs.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

OUTPUT_KINDS = ("dropout", "corrupt", "garbage", "delay", "reorder", "stuck", "clock_jump")
VALUE_KINDS = ("spikes", "nan")
BUS_KINDS = ("bus_off", "error_flood")  # applied by the lockstep CAN bus itself (drivers.canbus.LockstepCanBus)
ERROR_FLOOD_PER_S = 5000  # error frames a second during an ``error_flood`` fault (a babbling node on a 1-Mbit/s bus)
TIME_RESOLUTION_S = 1e-9  # the lockstep clock runs in ns: a release "at" the window's end may read 1 ns early
GARBAGE_BYTES = 16
SPIKE = 0.3
SPIKE_PROBABILITY = 0.25

Window = tuple[str, float, float]  # kind, start [s], end [s]


def _active(windows: Sequence[Window], now: float) -> Window | None:
    return next((w for w in windows if w[1] <= now < w[2]), None)


class FaultyEmulator:
    """``emulator`` with ``windows`` applied to its output (see module docstring)."""

    def __init__(self, emulator: Any, windows: Sequence[Window], clock_s: Callable[[], float], seed: int = 0) -> None:
        self._emulator = emulator
        self._windows = list(windows)
        self._clock_s = clock_s
        self._rng = random.Random(seed)
        self._held: Any = None  # output waiting for its window to close (delay) or to be overtaken (reorder)
        self._release_at: float | None = None
        self._repeat: Any = None  # what a stuck device keeps sending
        self._jumps = [(start, end - start) for kind, start, end in self._windows if kind == "clock_jump"]
        self._windows = [w for w in self._windows if w[0] != "clock_jump"]
        self.damaged = 0  # replies or emissions the faults changed

    def __getattr__(self, name: str) -> Any:
        return getattr(self._emulator, name)

    def _filter(self, out: Any) -> Any:
        now = self._clock_s()
        window = _active(self._windows, now)
        if window is None or window[0] != "stuck":
            self._repeat = None
        released = self._release(now, window)
        if window is None or not out:
            return released + out if released is not None else out
        self.damaged += 1
        kind = window[0]
        if kind == "dropout":
            out = type(out)()
        elif kind == "corrupt":
            damaged = bytearray(out)
            bit = self._rng.randrange(8 * len(damaged))
            damaged[bit // 8] ^= 1 << (bit % 8)
            out = bytes(damaged)
        elif kind == "garbage":
            out = self._rng.randbytes(GARBAGE_BYTES) + out
        elif kind == "stuck":
            self._repeat = out if self._repeat is None else self._repeat
            out = self._repeat
        elif kind == "delay":
            self._held = out if self._held is None else self._held + out
            self._release_at = window[2]
            out = type(out)()
        elif self._held is None:  # reorder: this one waits for the next …
            self._held, self._release_at = out, window[2]
            out = type(out)()
        else:  # … which overtakes it
            out, self._held, self._release_at = out + self._held, None, None
        return released + out if released is not None else out

    def _release(self, now: float, window: Window | None) -> Any:
        """What a closed window still holds (None if nothing)."""
        if (self._held is None or (window is not None and window[0] in ("delay", "reorder"))
                or now < self._release_at - TIME_RESOLUTION_S):
            return None
        held, self._held, self._release_at = self._held, None, None
        return held

    def _stamp(self) -> None:
        """Move the device's own timestamps by every clock jump that has happened."""
        if self._jumps:
            now = self._clock_s()
            self._emulator.stamp_offset_s = sum(size for start, size in self._jumps if now >= start)

    def feed(self, data: Any) -> Any:
        self._stamp()
        return self._filter(self._emulator.feed(data))

    def next_event_s(self) -> float | None:
        own = self._emulator.next_event_s()
        if self._release_at is None:
            return own
        return self._release_at if own is None else min(own, self._release_at)

    def emit(self) -> Any:
        self._stamp()
        own = self._emulator.next_event_s()
        if own is not None and own <= self._clock_s() + TIME_RESOLUTION_S:
            return self._filter(self._emulator.emit())
        return self._filter(type(self._held)() if self._held is not None else self._emulator.emit())


class FaultyWorld:
    """A device's view of ``world`` with value faults in ``windows`` (see module docstring)."""

    def __init__(self, world: Any, windows: Sequence[Window], seed: int = 0) -> None:
        self._world = world
        self._windows = list(windows)
        self._rng = random.Random(seed)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._world, name)

    def _read(self, what: str, t: float) -> np.ndarray:
        value = getattr(self._world, what)(t)
        window = _active(self._windows, t)
        if window is None:
            return value
        if window[0] == "nan":
            return np.full(np.shape(value), math.nan)
        if self._rng.random() < SPIKE_PROBABILITY:
            return np.asarray(value, dtype=float) + self._rng.choice((-SPIKE, SPIKE))
        return value

    def outputs(self, t: float) -> np.ndarray:
        """The plant outputs the device measures at ``t`` [s], faults applied."""
        return self._read("outputs", t)

    def state(self, t: float) -> np.ndarray:
        """The plant state the device measures at ``t`` [s], faults applied."""
        return self._read("state", t)


def windows(target: str, faults: Sequence[dict[str, Any]], kinds: Sequence[str]) -> list[Window]:
    """(kind, start, end) of every fault of ``kinds`` on ``target`` (a device or a bus; ``Fault.as_dict`` records)."""
    return [(f["kind"], f["at_s"], f["at_s"] + f["duration_s"]) for f in faults if f["device"] == target and f["kind"] in kinds]


def world_view(world: Any, device: str, faults: Sequence[dict[str, Any]]) -> Any:
    """``world`` as device ``device`` sees it under the value ``faults`` (``rig.faults.Fault.as_dict``) naming it."""
    found = windows(device, faults, VALUE_KINDS)
    return FaultyWorld(world, found, seed=len(device)) if found else world


def wrap(emulator: Any, device: str, faults: Sequence[dict[str, Any]], clock_s: Callable[[], float]) -> Any:
    """``emulator`` behind the output ``faults`` that name ``device``."""
    found = windows(device, faults, OUTPUT_KINDS)
    return FaultyEmulator(emulator, found, clock_s, seed=len(device)) if found else emulator


def build(factory: Callable[..., Any], cfg: Any, device: str, world: Any, clock_s: Callable[[], float],
          faults: Sequence[dict[str, Any]]) -> Any:
    """The emulator of ``device`` (``factory(cfg, device, world, clock)``) with every fault of its own applied."""
    emulator = factory(cfg, device, world_view(world, device, faults), clock_s)
    return wrap(emulator, device, faults, clock_s)
