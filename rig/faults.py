"""Fault injection requests: ``--fault DEVICE.KIND@T[:DURATION]`` parsed and checked against the rig.

A fault is applied by the device emulators (never by the host code under
test), at ``at_s`` seconds of run time for ``duration_s`` seconds. ``KINDS``
lists what is implemented and on which backends: the host sees exactly what
the hardware fault would show it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from rig.config import RigConfig
from rig.errors import ConfigError

KINDS = {
    "dropout": ("nothing arrives from the device (hung, cable cut, heartbeats lost)", ("lockstep", "emulated")),
    "corrupt": ("one bit of every reply or emission flipped (serial devices)", ("lockstep", "emulated")),
    "garbage": ("random bytes before every reply or emission (serial devices)", ("lockstep", "emulated")),
    "unplug": ("the device's serial port disappears (USB cable pulled) and comes back after the duration", ("emulated",)),
    "stall": ("the host loop blocks for the duration (device name: loop)", ("emulated", "bench")),
}
LOOP = "loop"  # the pseudo-device of host faults
_SYNTAX = re.compile(r"^(?P<device>[A-Za-z0-9_-]+)\.(?P<kind>[a-z_]+)@(?P<at>[^:]+)(?::(?P<duration>.+))?$")


@dataclass(frozen=True)
class Fault:
    """``kind`` on ``device`` from ``at_s`` [s of run time] for ``duration_s`` [s]."""

    device: str
    kind: str
    at_s: float
    duration_s: float

    def as_dict(self) -> dict[str, object]:
        """Plain data (for the emulator process and the log)."""
        return dict(self.__dict__)


def _seconds(text: str, what: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError("--fault", f"{spec!r}: {what} {text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and value >= 0):
        raise ConfigError("--fault", f"{spec!r}: {what} must be a finite number of seconds >= 0, got {text}")
    return value


def parse(spec: str, cfg: RigConfig, backend: str) -> Fault:
    """One ``DEVICE.KIND@T[:DURATION]`` (duration default 0.5 s), checked against ``cfg`` and ``backend``."""
    match = _SYNTAX.match(spec)
    if match is None:
        raise ConfigError("--fault", f"{spec!r}: expected DEVICE.KIND@T[:DURATION], e.g. ioboard.unplug@2:0.5")
    device, kind = match["device"], match["kind"]
    if (device == LOOP) != (kind == "stall"):
        raise ConfigError("--fault", f"{spec!r}: stall is a fault of the host loop ({LOOP}.stall@T:D), the rest of devices")
    if device != LOOP and device not in cfg.devices:
        raise ConfigError("--fault", f"{spec!r}: no device {device!r} (devices: {', '.join(sorted(cfg.devices))})")
    if kind not in KINDS:
        raise ConfigError("--fault", f"{spec!r}: unknown kind {kind!r} (kinds: {', '.join(sorted(KINDS))})")
    backends = KINDS[kind][1]
    if backend not in backends:
        raise ConfigError("--fault", f"{spec!r}: {kind} is injected on backend {' or '.join(backends)}, not {backend}")
    if kind == "unplug" and (cfg.devices[device].bus or cfg.devices[device].transport != "serial"):
        raise ConfigError("--fault", f"{spec!r}: unplug needs a device on its own serial port")
    if kind in ("corrupt", "garbage") and cfg.devices[device].bus:
        raise ConfigError("--fault", f"{spec!r}: {kind} damages bytes; a CAN controller drops a damaged frame (use dropout)")
    at_s = _seconds(match["at"], "time", spec)
    duration_s = _seconds(match["duration"], "duration", spec) if match["duration"] is not None else 0.5
    return Fault(device, kind, at_s, duration_s)
