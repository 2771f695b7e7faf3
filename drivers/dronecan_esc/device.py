"""DroneCAN ESCs as one rig device: one RawCommand per cycle commands every ESC on the bus, each Status is a sample.

Rig file: ``[devices.esc] protocol = "dronecan_esc"``, ``bus = "can0"``,
``node_id`` (the rig's own node id, 1–127: the source of its RawCommand and of
the NodeStatus it broadcasts at 1 Hz), ``rate_hz`` (the Status rate of each ESC,
default 50 Hz); ``esc_node_id_base`` and ``command_timeout_ms`` describe the
ESCs for their emulator. A channel ``[channels.motor1] device = "esc"
index = [0]`` is the ESC with ``esc_index`` 0 (0–19, one ESC per channel). Its
command is a pulse width [µs], as the I/O board's ``pwm`` channels, so
experiments do not change with the bus: ``pulse_min_us``…``pulse_max_us``
(1000–2000) maps linearly onto RawCommand 0…8191, clamped (no reverse);
``safe`` defaults to ``pulse_min_us`` (cmd 0, stopped); a NaN command is the
safe value.

Exported sensor channels per ESC channel ``motorN`` of device ``esc``:
``esc.motorN_speed`` [rad/s] (Status rpm, taken as mechanical rpm),
``esc.motorN_voltage`` [V], ``esc.motorN_current`` [A],
``esc.motorN_temperature`` [K] (NaN when the ESC does not measure it, as the
DSDL says), ``esc.motorN_error_count`` [1]; group ``esc.motorN``.

Health: ``parse_errors`` (bad frames, tail-byte sequence, toggle, payload),
``crc_errors``, ``out_of_order`` (transfer-id jumps = lost transfers),
``stale`` (an ESC's newest Status older than ``stale_s``: once per silence),
``timeouts`` (an ESC node's NodeStatus missing for 3 s, the DSDL's
OFFLINE_TIMEOUT_MS); ``extra``: ``unknown_type`` (other DroneCAN traffic),
``foreign_commands`` (RawCommand from another node: two masters),
``node_warning``/``node_error``/``node_critical`` (NodeStatus health ≠ OK),
``unmapped_status`` (Status of an ESC index no channel uses).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from drivers.device import Alarm, ChannelSpec, DeviceHealth, DeviceSample, EventQueue, StreamingDevice, stale_limit_s
from drivers import canload
from drivers.canbus import link_counters
from drivers.dronecan_esc import codec
from rig.errors import ConfigError, DeviceError

DEFAULT_RATE_HZ = 50.0  # AP_Periph's ESC_TELEM_RATE default; rig files set rate_hz
NODE_STATUS_PERIOD_NS = 1_000_000_000  # NodeStatus at 1 Hz (MAX_BROADCASTING_PERIOD_MS = 1000)
RPM_TO_RAD_S = 2.0 * math.pi / 60.0
QUANTITIES = (  # sensor suffix, unit, dtype, Status field, description
    ("speed", "rad/s", "float", "rpm", "rotor speed (Status rpm)"),
    ("voltage", "V", "float", "voltage_v", "ESC supply voltage"),
    ("current", "A", "float", "current_a", "ESC current (negative when braking regeneratively)"),
    ("temperature", "K", "float", "temperature_k", "ESC temperature"),
    ("error_count", "1", "int", "error_count", "ESC error count (resets when the motor restarts)"),
)
RAW_FIELDS = {
    "t_ns": ("integer", "host receive time [ns since run start]"),
    "node_id": ("integer", "source node id of the Status"),
    "esc_index": ("integer", "ESC index (0-19)"),
    "transfer_id": ("integer", "DroneCAN transfer id (0-31)"),
    "error_count": ("integer", "ESC error count"),
    "voltage_v": ("number", "supply voltage [V]"),
    "current_a": ("number", "current [A]"),
    "temperature_k": ("number", "temperature [K]"),
    "rpm": ("integer", "rotor speed [rpm]"),
    "power_rating_pct": ("integer", "instant demand [% of maximum power]"),
}


@dataclass(frozen=True)
class EscSettings:
    """The ESC bus device's own ``[devices.NAME]`` keys (see module docstring)."""

    node_id: int = field(default=10, metadata={"min": 1, "max": 127, "doc": "the rig's own DroneCAN node id"})
    esc_node_id_base: int = field(default=20, metadata={"min": 1, "max": 108, "doc": "emulation: ESC i is node base + i"})
    command_timeout_ms: float = field(default=200.0, metadata={
        "gt": 0.0, "doc": "emulation: an ESC stops its motor this long after the last RawCommand [ms] (AP_Periph ESC_CMD_TIMO default)"})


@dataclass(frozen=True)
class EscChannel:
    """One ESC: ``index`` = [esc_index]; pulse-width command mapped onto RawCommand (see module docstring)."""

    index: list[int] = field(metadata={"nonempty": True, "each": True, "min": 0, "doc": "[esc_index], 0-19"})
    unit: str = field(default="", metadata={"doc": "optional; must be 'us'"})
    pulse_min_us: int = field(default=1000, metadata={"min": 500, "max": 2500, "doc": "pulse width of cmd 0 (stopped) [µs]"})
    pulse_max_us: int = field(default=2000, metadata={"min": 500, "max": 2500, "doc": "pulse width of cmd 8191 (full) [µs]"})
    safe: float | None = field(default=None, metadata={"doc": "safe command [µs]; default pulse_min_us"})

    def validate(self) -> None:
        """One ESC index below 20, unit µs, ordered pulse range, safe value inside it."""
        if len(self.index) != 1:
            raise ConfigError("index", f"a DroneCAN ESC channel drives one ESC, got {len(self.index)} indices")
        if self.index[0] >= codec.MAX_ESCS:
            raise ConfigError("index", f"ESC index {self.index[0]} beyond RawCommand's {codec.MAX_ESCS} ESCs (0-{codec.MAX_ESCS - 1})")
        if self.unit and self.unit != "us":
            raise ConfigError("unit", f"an ESC channel is in 'us', got {self.unit!r}")
        if not self.pulse_min_us < self.pulse_max_us:
            raise ConfigError("pulse_max_us", f"must exceed pulse_min_us ({self.pulse_min_us})")
        if self.safe is not None and not self.pulse_min_us <= self.safe <= self.pulse_max_us:
            raise ConfigError("safe", f"must lie in [{self.pulse_min_us}, {self.pulse_max_us}] us")

    @property
    def esc_index(self) -> int:
        """The ESC's index in RawCommand.cmd and Status.esc_index."""
        return self.index[0]

    def safe_value(self) -> float:
        """Safe command [µs]: ``safe``, else ``pulse_min_us`` (stopped)."""
        return float(self.pulse_min_us) if self.safe is None else self.safe

    def to_cmd(self, pulse_us: float) -> int:
        """RawCommand value of a pulse width [µs]: linear, clamped to 0…8191; NaN → the safe value's."""
        if math.isnan(pulse_us):
            pulse_us = self.safe_value()
        fraction = (pulse_us - self.pulse_min_us) / (self.pulse_max_us - self.pulse_min_us)
        return round(min(1.0, max(0.0, fraction)) * codec.CMD_MAX)

    def to_pulse_us(self, cmd: int) -> float:
        """The pulse width [µs] a RawCommand value stands for (negative = reverse, clamped to stop)."""
        return self.pulse_min_us + max(0, cmd) / codec.CMD_MAX * (self.pulse_max_us - self.pulse_min_us)


def esc_channels(rig: Any, device: str) -> dict[str, EscChannel]:
    """The ESC channels of ``device``, by name; two channels on one ESC index are a ``ConfigError``."""
    channels = {name: ch.settings for name, ch in rig.device_table(device).items()}
    taken: dict[int, str] = {}
    for name, ch in channels.items():
        other = taken.setdefault(ch.esc_index, name)
        if other != name:
            raise ConfigError(f"channels.{name}.index", f"ESC index {ch.esc_index} is already used by channel {other!r}")
    return channels


def exports(rig: Any, name: str) -> list[ChannelSpec]:
    """Per ESC channel: its command [µs] and its telemetry sensors (see module docstring)."""
    specs = []
    for channel, ch in esc_channels(rig, name).items():
        specs.append(ChannelSpec(channel, "command", "us", safe=ch.safe_value(),
                                 description=f"DroneCAN ESC {ch.esc_index}: {ch.pulse_min_us}-{ch.pulse_max_us} us -> RawCommand 0-8191"))
        specs += [ChannelSpec(f"{name}.{channel}_{suffix}", "sensor", unit, dtype, group=f"{name}.{channel}",
                              description=f"{what}, ESC {ch.esc_index}")
                  for suffix, unit, dtype, _, what in QUANTITIES]
    return specs


def bus_load(rig: Any, name: str) -> float:
    """The least [bit/s] device ``name`` and its host put on the bus: each ESC's Status at ``rate_hz`` and its
    NodeStatus at 1 Hz, the host's RawCommand every loop cycle and its NodeStatus (``drivers.canload``)."""
    escs = {ch.esc_index for ch in esc_channels(rig, name).values()}
    rate = rig.devices[name].rate_hz or DEFAULT_RATE_HZ
    status = canload.frames_bits(codec.encode(codec.EscStatus(0, 0.0, 0.0, 0.0, 0, 0, 0), 1, 0))
    command = canload.frames_bits(codec.encode(codec.RawCommand((0,) * (max(escs, default=-1) + 1)), 1, 0))
    node_status = canload.frames_bits(codec.encode(codec.NodeStatus(0), 1, 0)) * 1e9 / NODE_STATUS_PERIOD_NS
    return len(escs) * (rate * status + node_status) + rig.rate_hz * command + node_status


class EscBusDevice(StreamingDevice):
    """Every DroneCAN ESC of one bus behind a frame ``link``; ``clock_ns`` stamps receive times."""

    raw_title = "rig.DroneCanEscStatus"
    raw_fields = RAW_FIELDS

    def __init__(self, name: str, link: Any, settings: EscSettings, channels: Mapping[str, EscChannel], *,
                 rate_hz: float, stale_s: float, clock_ns: Callable[[], int], specs: list[ChannelSpec]) -> None:
        self.name = name
        self.events = EventQueue()
        self.transport = link
        self.rate_hz = rate_hz
        self.stale_s = stale_s
        self._clock_ns = clock_ns
        self._specs = specs
        self._channels = dict(channels)
        self._by_index = {ch.esc_index: name for name, ch in channels.items()}
        self._n = max(self._by_index, default=-1) + 1
        self._publisher = codec.Publisher(settings.node_id)
        self._decoder = codec.Decoder()
        self._counts = DeviceHealth()
        self._t_open_ns = 0
        self._next_node_status_ns = 0
        self._last_status_ns: dict[int, int] = {}
        self._silent: set[int] = set()
        self._node_seen_ns: dict[int, int] = {}
        self._offline: set[int] = set()
        self._closed = False

    def exports(self) -> list[ChannelSpec]:
        """Per ESC: command [µs] and telemetry channels."""
        return self._specs

    @property
    def health(self) -> DeviceHealth:
        """Decoder and supervision counters as the runtime's health record (see module docstring)."""
        s, c = self._decoder.stats, self._counts
        return DeviceHealth(samples=c.samples, commands=c.commands, parse_errors=s.parse_errors, crc_errors=s.crc,
                            timeouts=c.timeouts, stale=c.stale, out_of_order=s.out_of_order,
                            extra={"unknown_type": s.unknown_type, **link_counters(self.transport), **c.extra})

    def _count(self, key: str) -> None:
        self._counts.extra[key] = self._counts.extra.get(key, 0) + 1

    def _send(self, message: codec.Message) -> None:
        for frame in self._publisher.frames(message):
            self.transport.send(frame)

    def open(self) -> None:
        """Announce the rig's node (NodeStatus) and start supervising every configured ESC from now."""
        now = self._clock_ns()
        self._t_open_ns = now
        self._last_status_ns = {index: now for index in self._by_index}
        self._next_node_status_ns = now
        self.begin_cycle()

    def begin_cycle(self) -> None:
        """The rig's NodeStatus, when its 1-Hz period is due."""
        now = self._clock_ns()
        if now >= self._next_node_status_ns:
            self._next_node_status_ns = max(self._next_node_status_ns + NODE_STATUS_PERIOD_NS, now)
            self._send(codec.NodeStatus(uptime_s=(now - self._t_open_ns) // 1_000_000_000))

    def poll(self) -> list[DeviceSample]:
        """One sample per Status received since the last poll; then the silence checks."""
        now = self._clock_ns()
        samples = []
        for event in self._decoder.feed(self.transport.recv()):
            if not isinstance(event, codec.Received):
                continue
            message = event.message
            if isinstance(message, codec.EscStatus):
                sample = self._status(event, message, now)
                if sample is not None:
                    samples.append(sample)
            elif isinstance(message, codec.NodeStatus):
                self._node_status(event.source_node_id, message, now)
            elif isinstance(message, codec.RawCommand):
                self._count("foreign_commands")
        self._supervise(now)
        return samples

    def _status(self, event: codec.Received, status: codec.EscStatus, now: int) -> DeviceSample | None:
        channel = self._by_index.get(status.esc_index)
        if channel is None:
            self._count("unmapped_status")
            return None
        self._counts.samples += 1
        self._last_status_ns[status.esc_index] = now
        if status.esc_index in self._silent:
            self._silent.discard(status.esc_index)
            self.events.report("info", "esc_back", f"{channel}: ESC {status.esc_index} Status is back")
        self._node_seen_ns.setdefault(event.source_node_id, now)
        prefix = f"{self.name}.{channel}_"
        values = {f"{prefix}{suffix}": float(getattr(status, attr)) for suffix, _, _, attr, _ in QUANTITIES}
        values[f"{prefix}speed"] *= RPM_TO_RAD_S
        raw = {"t_ns": now, "node_id": event.source_node_id, "esc_index": status.esc_index, "transfer_id": event.transfer_id,
               "error_count": status.error_count, "voltage_v": status.voltage_v, "current_a": status.current_a,
               "temperature_k": status.temperature_k, "rpm": status.rpm, "power_rating_pct": status.power_rating_pct}
        return DeviceSample(now, None, values, raw)

    def _node_status(self, node_id: int, status: codec.NodeStatus, now: int) -> None:
        self._node_seen_ns[node_id] = now
        self._offline.discard(node_id)
        if status.health != codec.HEALTH_OK:
            self._count(("", "node_warning", "node_error", "node_critical")[status.health])

    def _supervise(self, now: int) -> None:
        stale_ns = round(self.stale_s * 1e9)
        for index, t in self._last_status_ns.items():
            if now - t > stale_ns and index not in self._silent:
                self._silent.add(index)
                self._counts.stale += 1
                self.events.report("warning", "esc_silent", f"{self._by_index[index]}: no Status from ESC {index} for {(now - t) / 1e6:.0f} ms")
        offline_ns = round(codec.OFFLINE_TIMEOUT_S * 1e9)
        for node, t in self._node_seen_ns.items():
            if now - t > offline_ns and node not in self._offline:
                self._offline.add(node)
                self._counts.timeouts += 1

    def alarms(self) -> list[Alarm]:
        """``stream_silent`` per channel whose ESC has sent no Status for longer than ``stale_s`` (as of the last poll)."""
        return [Alarm("stream_silent", f"{self._by_index[index]} (ESC {index}) silent for more than stale_ms {self.stale_s * 1e3:g}")
                for index in sorted(self._silent)]

    def write(self, commands: Mapping[str, float]) -> None:
        """One RawCommand with every ESC's setpoint (a channel absent from ``commands`` → its safe value)."""
        cmd = [0] * self._n
        for name, ch in self._channels.items():
            cmd[ch.esc_index] = ch.to_cmd(commands.get(name, ch.safe_value()))
        self._send(codec.RawCommand(tuple(cmd)))
        self._counts.commands += 1

    def close(self) -> None:
        """cmd 0 (stop) for every ESC, link released (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._send(codec.RawCommand((0,) * self._n))
        except DeviceError:
            pass
        self.transport.close()


def from_rig(rig: Any, name: str, link: Any, clock_ns: Callable[[], int]) -> EscBusDevice:
    """The ESC device ``name`` of ``rig`` on frame ``link``."""
    config = rig.devices[name]
    rate = config.rate_hz or DEFAULT_RATE_HZ
    stale_s = stale_limit_s(rate, rig.rate_hz, config.timeout_ms, config.stale_ms)
    return EscBusDevice(name, link, config.settings, esc_channels(rig, name), rate_hz=rate, stale_s=stale_s,
                        clock_ns=clock_ns, specs=exports(rig, name))
