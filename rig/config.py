"""The rig description: one TOML file → typed, validated objects.

A rig file names its buses and devices (protocol + transport or bus, rate,
staleness limit), its channels (which device; the device protocol's own keys:
hardware slot, calibration), its limits and the plant used in simulation;
``[experiment.NAME]`` tables hold per-experiment defaults (and the tables that
``DATA_TABLES`` lists, which other commands read; any other name is refused, a
typo would run on defaults). Devices export
channel descriptions (``drivers.device.ChannelSpec``) derived from their part
of the file; limits and experiments refer to those names. The same
file drives the bench, the emulators and the lockstep simulation. Every
validation failure is a one-line ``ConfigError`` naming the dotted key.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers import canload, registry as device_registry
from drivers.device import ChannelSpec
from experiments.base import EXPERIMENTS
from plants import registry as plant_registry
from rig import overrides, schema
from rig.errors import ConfigError

@dataclass(frozen=True)
class BusConfig:
    """A link shared by several devices (``[buses.NAME]``), e.g. one CAN bus with many ESC nodes."""

    transport: str = field(metadata={"choices": tuple(device_registry.TRANSPORTS)})
    port: str = field(default="", metadata={"doc": "serial path/URL, CAN channel or UDP URL"})
    baud: int = field(default=115200, metadata={"gt": 0, "doc": "serial baud rate [bit/s]"})
    bitrate: int = field(default=1_000_000, metadata={"gt": 0, "doc": "CAN bitrate [bit/s] (CAN transports)"})


@dataclass(frozen=True)
class DeviceConfig:
    """A device: its protocol and either its own link (``transport`` + ``port``) or a shared ``bus``.

    ``rate_hz`` is the rate the device delivers samples at (None: one per loop
    cycle, for polled devices); the run stops when the newest sample is older
    than ``stale_ms`` (None: 5 sample periods, at least ``timeout_ms``).
    """

    protocol: str = field(metadata={"choices": tuple(device_registry.PROTOCOLS)})
    transport: str = field(default="", metadata={"choices": ("", *device_registry.TRANSPORTS)})
    port: str = ""
    bus: str = ""
    baud: int = field(default=115200, metadata={"gt": 0})
    timeout_ms: float = field(default=50.0, metadata={"gt": 0.0, "max": 60000.0, "doc": "reply timeout [ms]"})
    rate_hz: float | None = field(default=None, metadata={"min": 0.001, "max": 20000.0, "doc": "sample rate [Hz]; None = every loop cycle"})
    stale_ms: float | None = field(default=None, metadata={"gt": 0.0, "doc": "staleness limit [ms]: the run is disarmed"})
    warn_ms: float | None = field(default=None, metadata={"gt": 0.0, "doc": "sample age that logs a warning [ms]; None = half of hold_ms, else of stale_ms"})
    hold_ms: float | None = field(default=None, metadata={"gt": 0.0, "doc": "sample age that holds the outputs [ms]; None = no hold"})
    settings: Any = None

    def validate(self) -> None:
        """Exactly one of ``transport`` and ``bus``; ``warn_ms`` < ``hold_ms`` < ``stale_ms`` where given."""
        if bool(self.transport) == bool(self.bus):
            raise ConfigError("transport", "give either transport (with port) or bus, not both or neither")
        given = [(k, v) for k, v in (("warn_ms", self.warn_ms), ("hold_ms", self.hold_ms), ("stale_ms", self.stale_ms)) if v is not None]
        for (low_key, low), (high_key, high) in zip(given, given[1:]):
            if not low < high:
                raise ConfigError(low_key, f"must be below {high_key} ({high:g}): the actions are ordered warn < hold < disarm")


@dataclass(frozen=True)
class ChannelConfig:
    """A named signal wired to a device; ``settings`` holds the device protocol's own keys (slot, calibration)."""

    device: str
    description: str = ""
    settings: Any = None


@dataclass(frozen=True)
class Limit:
    """Command channels are clamped to [min, max]; sensor channels trip the run outside it."""

    min: float
    max: float
    rate_max: float | None = field(default=None, metadata={"gt": 0.0, "doc": "sensor: largest |rate| between samples [unit/s]; trips"})
    rate_window_ms: float | None = field(default=None, metadata={"min": 0.0, "max": 10000.0,
                                         "doc": "sensor: rate_max is judged over at least this span of the value's changes "
                                                "[ms]; None = 5 (rig.safety.RATE_WINDOW_S); 0 = between two changes"})
    slew_max: float | None = field(default=None, metadata={"gt": 0.0, "doc": "command: largest change [unit/s]; limits the step"})

    def validate(self) -> None:
        """``max`` must exceed ``min``."""
        if not self.max > self.min:
            raise ConfigError("max", f"must exceed min ({self.min})")


@dataclass(frozen=True)
class SafetyConfig:
    """``[safety]``: arming and the host watchdog (``rig.supervisor``)."""

    prearm_timeout_s: float = field(default=1.0, metadata={"gt": 0.0, "max": 60.0,
                                    "doc": "pre-arm checks must all pass within this time of the start [s]"})
    loop_stall_ms: float | None = field(default=None, metadata={"gt": 0.0, "max": 10000.0,
                                        "doc": "host watchdog: no cycle for this long → outputs safe [ms]; None = max(3 periods, 10 ms)"})


@dataclass(frozen=True)
class RigConfig:
    """A whole rig: see module docstring. ``rate_hz`` is the control-loop rate."""

    name: str
    rate_hz: float = field(metadata={"min": 0.001, "max": 20000.0, "doc": "control-loop rate [Hz]"})
    devices: dict[str, DeviceConfig]
    channels: dict[str, ChannelConfig]
    plant: Any
    buses: dict[str, BusConfig] = field(default_factory=dict)
    limits: dict[str, Limit] = field(default_factory=dict)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    request_lead_us: float = field(default=0.0, metadata={
        "min": 0.0, "doc": "polled devices' requests go out this long before each cycle starts, so their replies are in "
                           "by then [µs] (wall-clock backends; lockstep and replay ignore it); below one period"})
    description: str = ""
    experiment: dict[str, dict[str, Any]] = field(default_factory=dict)

    def validate(self) -> None:
        """Cross-references: devices name buses, channels name devices, limits name exported channels (a command's
        hold its safe value); the request lead is shorter than a period; no CAN bus carries more than its bitrate
        (``drivers.canload``)."""
        if self.request_lead_us * 1e-6 >= 1.0 / self.rate_hz:
            raise ConfigError("request_lead_us", f"{self.request_lead_us:g} µs is not shorter than the {1e6 / self.rate_hz:g}-µs period")
        for name, device in self.devices.items():
            if device.bus and device.bus not in self.buses:
                raise ConfigError(f"devices.{name}.bus", f"no bus {device.bus!r} (buses: {', '.join(self.buses) or 'none'})")
        for name, ch in self.channels.items():
            if ch.device not in self.devices:
                raise ConfigError(f"channels.{name}.device", f"no device {ch.device!r} (devices: {', '.join(self.devices)})")
        exported: dict[str, ChannelSpec] = {}
        owner: dict[str, str] = {}
        for device in self.devices:
            for spec in self.device_exports(device):
                if spec.name in owner:  # one column per name in the log, one value per name in a cycle: one would be lost
                    key = f"channels.{spec.name}" if spec.name in self.channels else f"devices.{device}"
                    raise ConfigError(key, f"channel {spec.name!r} is exported by {owner[spec.name]!r} and by {device!r}: "
                                           "every channel needs a name of its own")
                exported[spec.name], owner[spec.name] = spec, device
        for name, limit in self.limits.items():
            if name not in exported:
                raise ConfigError(f"limits.{name}", f"no channel {name!r} (channels: {', '.join(sorted(exported))})")
            # each rate bound acts on one direction only: on the other it would be accepted and do nothing
            direction = exported[name].direction
            if limit.rate_max is not None and direction == "command":
                raise ConfigError(f"limits.{name}.rate_max", f"{name!r} is a command channel: rate_max trips on sensors; "
                                                             "slew_max limits a command's change")
            if limit.rate_window_ms is not None and limit.rate_max is None:
                raise ConfigError(f"limits.{name}.rate_window_ms", "is the span rate_max is judged over: without a rate_max "
                                                                   "it would do nothing")
            if limit.slew_max is not None and direction == "sensor":
                raise ConfigError(f"limits.{name}.slew_max", f"{name!r} is a sensor channel: slew_max limits commands; "
                                                             "rate_max trips on a sensor's change")
            safe = exported[name].safe
            if direction == "command" and not limit.min <= safe <= limit.max:  # a stop writes it unclamped
                raise ConfigError(f"limits.{name}", f"[{limit.min:g}, {limit.max:g}] leaves out {name}'s safe value "
                                                    f"{safe:g} {exported[name].unit}, which a stop writes unclamped")
        for name, device in self.devices.items():  # after each protocol's own checks of its rate (a link's capacity)
            rate_hz = device.rate_hz or self.rate_hz  # its samples come at its own rate, or one per loop cycle
            if device.stale_ms is not None and not device.stale_ms > 1000.0 / rate_hz:
                raise ConfigError(f"devices.{name}.stale_ms", f"{device.stale_ms:g} ms is not longer than one sample period "
                                                              f"({1000.0 / rate_hz:g} ms at {rate_hz:g} Hz): every sample would be stale")
        canload.check_buses(self, device_registry.bus_loads(self))

    def device_exports(self, device: str) -> list[ChannelSpec]:
        """The channels device ``device`` exports, as its protocol derives them from this rig file."""
        return device_registry.exports(self, device)

    def exports(self) -> list[ChannelSpec]:
        """Every device's exported channels, devices in file order."""
        return [spec for name in self.devices for spec in self.device_exports(name)]

    def channel_names(self, direction: str) -> list[str]:
        """Names of the exported channels of ``direction`` ('sensor' or 'command'), in file order."""
        return [s.name for s in self.exports() if s.direction == direction]

    def device_table(self, name: str) -> dict[str, Any]:
        """The channels of device ``name`` (``channels`` tables whose ``device`` is ``name``)."""
        return {n: ch for n, ch in self.channels.items() if ch.device == name}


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


RIG_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")  # it names the rig's e-stop latch file: no path, no hidden file


def check_rig_name(name: Any, source: str | None = None) -> str:
    """``name`` if it can name a rig (``RIG_NAME``: letters, digits, ``_ . -``, not leading ``.`` or ``-``), else a
    ``ConfigError`` naming ``name``."""
    if not isinstance(name, str) or not RIG_NAME.fullmatch(name):
        raise ConfigError("name", f"expected the rig's name (letters, digits, '_', '.', '-'; it names its e-stop "
                                  f"latch), got {name!r}", source)
    return name


def rig_name(path: str | Path) -> str:
    """The ``name`` of rig file ``path``, read without validating the rest (``rig estop``: an e-stop must not wait
    for the plant classes to load, nor fail on a typo elsewhere in the file)."""
    return check_rig_name(read_document(path).get("name"), str(path))


# ``[experiment.NAME]`` tables that are no experiment's parameters, by the command that reads them
DATA_TABLES: dict[str, str] = {"imu": "rig estimators", "estimators": "rig estimators"}


def unread_tables(tables: Any) -> list[str]:
    """The names under ``[experiment]`` that no experiment is called and no command reads (``DATA_TABLES``)."""
    return [name for name in tables if name not in EXPERIMENTS and name not in DATA_TABLES] if isinstance(tables, dict) else []


def check_experiment_tables(tables: Any, source: str | None = None) -> None:
    """``ConfigError`` naming ``experiment.NAME`` for a table no experiment is called and no command reads
    (``unread_tables``), with the nearest known name. (Tables that are no table: the schema names what it expected.)"""
    unread = unread_tables(tables)
    if not unread:
        return
    hint = schema.did_you_mean(unread[0], sorted(EXPERIMENTS) + sorted(DATA_TABLES))
    readers = "; ".join(f"read by {reader}: {', '.join(sorted(t for t, r in DATA_TABLES.items() if r == reader))}"
                        for reader in sorted(set(DATA_TABLES.values())))
    raise ConfigError(f"experiment.{unread[0]}", f"no experiment and no table a command reads by that name{hint}; "
                                                 f"experiments: {', '.join(sorted(EXPERIMENTS))}; {readers}", source)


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
    channels = doc.pop("channels", {})
    if not isinstance(channels, dict):
        raise ConfigError("channels", "expected a table", source)
    doc["channels"] = {name: _load_channel(name, table, loaded_devices, source) for name, table in channels.items()}
    doc["plant"] = plant_registry.load_spec(plant_table, "plant", source)
    check_rig_name(doc.get("name"), source)
    check_experiment_tables(doc.get("experiment", {}), source)
    return schema.load(RigConfig, doc, "", source)


def _load_device(name: str, table: Any, source: str | None) -> DeviceConfig:
    return _load_split(DeviceConfig, table, f"devices.{name}", source, lambda d: device_registry.settings_class(d.protocol))


def _load_channel(name: str, table: Any, devices: dict[str, DeviceConfig], source: str | None) -> ChannelConfig:
    def settings_class(channel: ChannelConfig) -> type:
        device = devices.get(channel.device)
        if device is None:
            raise ConfigError(f"channels.{name}.device", f"no device {channel.device!r} (devices: {', '.join(devices)})", source)
        return device_registry.channel_class(device.protocol)

    return _load_split(ChannelConfig, table, f"channels.{name}", source, settings_class)


def _load_split(cls: type, table: Any, key: str, source: str | None, settings_class: Callable[[Any], type]) -> Any:
    """Load the generic keys of ``cls`` from ``table``, the rest into the protocol's ``settings`` class."""
    if not isinstance(table, dict):
        raise ConfigError(key, "expected a table", source)
    common = {f.name for f in dataclasses.fields(cls)} - {"settings"}
    generic = schema.load(cls, {k: v for k, v in table.items() if k in common}, key, source)
    settings = schema.load(settings_class(generic), {k: v for k, v in table.items() if k not in common}, key, source)
    return dataclasses.replace(generic, settings=settings)


def load(path: str | Path, assignments: list[str] | None = None) -> tuple[RigConfig, dict[str, Any]]:
    """Load a rig file with ``--set`` overrides; returns the config and the effective document."""
    doc = overrides.apply(read_document(path), assignments or [])
    return from_document(doc, str(path)), doc
