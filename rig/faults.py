"""Fault injection requests: ``--fault DEVICE.KIND@T[:DURATION]`` parsed and checked against the rig and the plan.

A fault is applied by the device emulators (never by the host code under
test), at ``at_s`` seconds of run time for ``duration_s`` seconds. ``KINDS``
lists what is implemented and on which backends: the host sees exactly what
the hardware fault would show it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from drivers.faulty import ERROR_FLOOD_PER_S, SPIKE
from rig.config import RigConfig
from rig.errors import ConfigError

BOTH = ("lockstep", "emulated")
KINDS = {  # kind → (what the host sees, backends that inject it, what it applies to)
    "dropout": ("nothing arrives from the device (hung, cable cut, heartbeats lost)", BOTH, "device"),
    "corrupt": ("one bit of every reply or emission flipped", BOTH, "serial device"),
    "garbage": ("random bytes before every reply or emission", BOTH, "serial device"),
    "delay": ("everything the device sends held back, delivered at once when the window closes", BOTH, "device"),
    "reorder": ("each reply or emission overtaken by the next", BOTH, "device"),
    "stuck": ("the device repeats what it sent when the fault began (same bytes, same sequence number)", BOTH, "device"),
    "spikes": (f"a quarter of the readings off by ±{SPIKE:g} (output units)", BOTH, "device"),
    "nan": ("every reading NaN", BOTH, "float device"),
    "clock_jump": ("the device's timestamps jump forward by DURATION seconds at T", BOTH, "stamped device"),
    "unplug": ("the device's serial port disappears (USB cable pulled) and comes back after the duration", ("emulated",), "serial device"),
    "bus_off": ("the CAN controller goes bus-off: nothing delivered, every send fails", ("lockstep",), "CAN bus"),
    "error_flood": (f"{ERROR_FLOOD_PER_S} CAN error frames a second on the bus", ("lockstep",), "CAN bus"),
    "stall": ("the host loop blocks for the duration", ("emulated", "bench"), "loop"),
}
FLOAT_PROTOCOLS = ("razor", "mavlink_fc")  # devices whose frames carry floats (an encoder count cannot be NaN)
STAMPED_PROTOCOLS = ("ioboard", "mavlink_fc")  # devices whose samples carry their own timestamps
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


MAX_FAULT_S = 1e6  # a fault's time and duration at most [s]: past any run, and their ns still fit an integer clock


def _seconds(text: str, what: str, spec: str, bound: str = ">= 0") -> float:
    """``text`` as the fault's ``what`` [s], finite and >= 0 (``bound`` says what the refusal asks for: a duration's
    0, refused after this with its reason, is no duration either)."""
    try:
        value = float(text)
    except ValueError:
        raise ConfigError("--fault", f"{spec!r}: {what} {text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and value >= 0):
        raise ConfigError("--fault", f"{spec!r}: {what} must be a finite number of seconds {bound}, got {text}")
    if value > MAX_FAULT_S:
        raise ConfigError("--fault", f"{spec!r}: {what} must be at most {MAX_FAULT_S:g} s (longer than any run), got {text}")
    return value


def _check_target(spec: str, device: str, kind: str, cfg: RigConfig) -> None:
    """``device`` must be what ``kind`` applies to: the loop, a CAN bus, a device (of a kind)."""
    target = KINDS[kind][2]
    if target == "loop" or device == LOOP:
        if (target == "loop") != (device == LOOP):
            raise ConfigError("--fault", f"{spec!r}: stall is a fault of the host loop ({LOOP}.stall@T:D), the rest are not")
        return
    if target == "CAN bus":
        if device not in cfg.buses:
            raise ConfigError("--fault", f"{spec!r}: {kind} is a fault of a CAN bus (buses: {', '.join(sorted(cfg.buses)) or 'none'})")
        return
    if device not in cfg.devices:
        raise ConfigError("--fault", f"{spec!r}: no device {device!r} (devices: {', '.join(sorted(cfg.devices))})")
    table = cfg.devices[device]
    if target == "serial device" and kind == "unplug" and (table.bus or table.transport != "serial"):
        raise ConfigError("--fault", f"{spec!r}: unplug needs a device on its own serial port")
    if target == "serial device" and table.bus:
        raise ConfigError("--fault", f"{spec!r}: {kind} damages bytes; a CAN controller drops a damaged frame (use dropout)")
    if target == "stamped device" and table.protocol not in STAMPED_PROTOCOLS:
        raise ConfigError("--fault", f"{spec!r}: {kind} needs a device that stamps its samples ({', '.join(STAMPED_PROTOCOLS)}), "
                                     f"not {table.protocol}")
    if target == "float device" and table.protocol not in FLOAT_PROTOCOLS:
        raise ConfigError("--fault", f"{spec!r}: {kind} needs a device that sends floats ({', '.join(FLOAT_PROTOCOLS)}), "
                                     f"not {table.protocol}")


def parse(spec: str, cfg: RigConfig, backend: str, plan_duration_s: float) -> Fault:
    """One ``DEVICE.KIND@T[:DURATION]`` (duration default 0.5 s), checked against ``cfg``, ``backend`` and the
    plan's duration [s]: a fault must start before the plan ends and last (or, for ``clock_jump``, jump) > 0 s."""
    match = _SYNTAX.match(spec)
    if match is None:
        raise ConfigError("--fault", f"{spec!r}: expected DEVICE.KIND@T[:DURATION], e.g. ioboard.unplug@2:0.5")
    device, kind = match["device"], match["kind"]
    if kind not in KINDS:
        raise ConfigError("--fault", f"{spec!r}: unknown kind {kind!r} (kinds: {', '.join(sorted(KINDS))})")
    _check_target(spec, device, kind, cfg)
    backends = KINDS[kind][1]
    if backend not in backends:
        raise ConfigError("--fault", f"{spec!r}: {kind} is injected on backend {' or '.join(backends)}, not {backend}")
    at_s = _seconds(match["at"], "time", spec)
    duration_s = _seconds(match["duration"], "duration", spec, "> 0") if match["duration"] is not None else 0.5
    if at_s >= plan_duration_s:
        raise ConfigError("--fault", f"{spec!r}: starts at {at_s:g} s, at or after the end of the {plan_duration_s:g}-s plan: it would never fire")
    if duration_s == 0:
        raise ConfigError("--fault", f"{spec!r}: duration must be > 0 s: a {kind} of 0 s would never act")
    return Fault(device, kind, at_s, duration_s)
