"""The rig description: one TOML file → typed, validated objects.

A rig file names its devices (protocol + transport), its channels (which
device, which hardware index, calibration), its limits and the plant used in
simulation; ``[experiment.NAME]`` tables hold per-experiment defaults. The same
file drives the bench, the emulators and the lockstep simulation. Every
validation failure is a one-line ``ConfigError`` naming the dotted key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from drivers import registry as device_registry
from plants import registry as plant_registry
from rig import overrides, schema
from rig.errors import ConfigError

TRANSPORTS = ("serial", "slcan", "socketcan", "virtual", "udp")


@dataclass(frozen=True)
class DeviceConfig:
    """A device on a bus. ``port`` is a serial path/URL, CAN channel or UDP URL."""

    protocol: str = field(metadata={"choices": tuple(device_registry.PROTOCOLS)})
    transport: str = field(metadata={"choices": TRANSPORTS})
    port: str = ""
    baud: int = field(default=115200, metadata={"gt": 0})
    timeout_ms: float = field(default=50.0, metadata={"gt": 0.0, "doc": "reply timeout [ms]"})
    settings: Any = None


@dataclass(frozen=True)
class ChannelConfig:
    """A named signal. Encoders: value = sign · counts · 2π / counts_per_rev + offset [rad]."""

    device: str
    kind: Literal["encoder", "motor"]
    index: list[int] = field(metadata={"nonempty": True, "each": True, "min": 0})
    unit: str = ""
    counts_per_rev: int = field(default=2048, metadata={"gt": 0})
    sign: int = field(default=1, metadata={"choices": (-1, 1)})
    offset: float = 0.0
    description: str = ""

    def counts_to_value(self, counts: int) -> float:
        """Calibrated value [unit] of an encoder reading."""
        return self.sign * counts * (2.0 * math.pi / self.counts_per_rev) + self.offset

    def value_to_counts(self, value: float) -> int:
        """Encoder counts an ideal encoder reports for ``value`` [unit] (used by emulators)."""
        return round(self.sign * (value - self.offset) * self.counts_per_rev / (2.0 * math.pi))


@dataclass(frozen=True)
class Limit:
    """Actuator channels are clamped to [min, max]; sensor channels trip the run outside it."""

    min: float
    max: float

    def validate(self) -> None:
        """``max`` must exceed ``min``."""
        if not self.max > self.min:
            raise ConfigError("max", f"must exceed min ({self.min})")


@dataclass(frozen=True)
class RigConfig:
    """A whole rig: see module docstring. ``rate_hz`` is the control-loop rate."""

    name: str
    rate_hz: float = field(metadata={"min": 0.001, "max": 20000.0, "doc": "control-loop rate [Hz]"})
    devices: dict[str, DeviceConfig]
    channels: dict[str, ChannelConfig]
    plant: Any
    limits: dict[str, Limit] = field(default_factory=dict)
    description: str = ""
    experiment: dict[str, dict[str, Any]] = field(default_factory=dict)

    def validate(self) -> None:
        """Cross-references: channels name devices, limits name channels."""
        for name, ch in self.channels.items():
            if ch.device not in self.devices:
                raise ConfigError(f"channels.{name}.device", f"no device {ch.device!r} (devices: {', '.join(self.devices)})")
        for name in self.limits:
            if name not in self.channels:
                raise ConfigError(f"limits.{name}", f"no channel {name!r}")

    def channel_names(self, kind: str) -> list[str]:
        """Names of the channels of ``kind`` ('encoder' or 'motor'), in file order."""
        return [n for n, c in self.channels.items() if c.kind == kind]


def read_document(path: str | Path) -> dict[str, Any]:
    """Parse a TOML rig file into plain data (errors name the file and line)."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("(file)", "no such rig file", str(path)) from None
    except IsADirectoryError:
        raise ConfigError("(file)", "is a folder, not a rig file", str(path)) from None
    except UnicodeDecodeError as exc:
        raise ConfigError("(file)", f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}); TOML files are UTF-8", str(path)) from None
    except OSError as exc:
        raise ConfigError("(file)", f"cannot read ({exc.strerror or exc})", str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("(syntax)", str(exc), str(path)) from None


def from_document(doc: dict[str, Any], source: str | None = None) -> RigConfig:
    """Validate plain data (a parsed rig file after overrides) into a ``RigConfig``."""
    doc = dict(doc)
    plant_table = doc.pop("plant", None)
    if plant_table is None:
        raise ConfigError("plant", "missing required table", source)
    devices = doc.pop("devices", None)
    if not isinstance(devices, dict):
        raise ConfigError("devices", "missing required table", source)
    loaded_devices = {name: _load_device(name, table, source) for name, table in devices.items()}
    doc["devices"] = loaded_devices
    doc["plant"] = plant_registry.load_spec(plant_table, "plant", source)
    return schema.load(RigConfig, doc, "", source)


def _load_device(name: str, table: Any, source: str | None) -> DeviceConfig:
    key = f"devices.{name}"
    if not isinstance(table, dict):
        raise ConfigError(key, "expected a table", source)
    common = {f.name for f in dataclasses.fields(DeviceConfig)} - {"settings"}
    generic = schema.load(DeviceConfig, {k: v for k, v in table.items() if k in common}, key, source)
    settings_cls = device_registry.settings_class(generic.protocol)
    settings = schema.load(settings_cls, {k: v for k, v in table.items() if k not in common}, key, source)
    return dataclasses.replace(generic, settings=settings)


def load(path: str | Path, assignments: list[str] | None = None) -> tuple[RigConfig, dict[str, Any]]:
    """Load a rig file with ``--set`` overrides; returns the config and the effective document."""
    doc = overrides.apply(read_document(path), assignments or [])
    return from_document(doc, str(path)), doc
