"""A CANopen absolute encoder (CiA 406 objects, ``encoder.eds``) as a rig device: each TPDO1 is a sample.

Rig file: ``[devices.enc_roll] protocol = "canopen_encoder"``, ``bus = "can0"``,
``node_id`` (1–127, unique per bus), ``rate_hz`` (the TPDO1 rate, a whole
number of milliseconds per PDO: 1000, 500, 250, 200, 100 …; default 100 Hz),
and exactly one channel, ``[channels.roll] device = "enc_roll"
counts_per_rev = 4096 sign = 1 offset = 0.0``: the channel's name is the
exported angle [rad] = sign · counts · 2π / counts_per_rev + offset, with the
position value taken as signed about 0 (values at or above half of the total
measuring range 0x6002 are negative turns). The device also exports
``enc_roll.speed`` [rad/s] from the speed value 0x6030.1 [units/s].

``open()`` in pre-operational state reads 0x6001 (must equal the channel's
``counts_per_rev``), 0x6002 and the heartbeat period 0x1017 over SDO, writes the
TPDO1 event timer 0x1800.5 = 1000 / rate_hz ms, sends NMT start and waits for
the first heartbeat or TPDO1 — each step up to ``timeout_ms``, a
``DeviceError`` naming the device and node if the node stays silent. (In
lockstep, where a link has no descriptor, replies are there at once and
nothing is waited for.) A node that reboots (boot-up message) gets its event
timer again and NMT start, without waiting for the SDO reply.

Health: ``samples`` (TPDO1s), ``parse_errors`` (wrong DLC, unknown COB-ID of
the node, bad values), ``stale`` (no TPDO1 for ``stale_s``: once per silence);
``extra``: ``heartbeat_lost`` (no heartbeat within 3 heartbeat periods: once
per silence), ``boot_ups`` (restarts of a node heard before), ``left_operational`` (heartbeats
in another state after start), ``emergencies`` (EMCY frames), ``sdo_aborts``
(after a reboot).
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from canopen.objectdictionary import ObjectDictionaryError

from drivers import canload
from drivers.canbus import link_counters
from drivers.canopen_encoder import codec
from drivers.device import ChannelSpec, DeviceHealth, DeviceSample, EventQueue, StreamingDevice, stale_limit_s
from rig.errors import ConfigError, DeviceError, NoReplyError

DEFAULT_RATE_HZ = 100.0
HEARTBEAT_LOSS_PERIODS = 3  # heartbeats missed before the node counts as lost
RAW_FIELDS = {
    "t_ns": ("integer", "host receive time [ns since run start]"),
    "position": ("integer", "position value 0x6004 [measuring units]"),
    "speed": ("integer", "speed value 0x6030.1 [measuring units/s]"),
    "nmt_state": ("integer", "last heartbeat state: 0 boot-up, 4 stopped, 5 operational, 127 pre-operational"),
}


@dataclass(frozen=True)
class EncoderSettings:
    """The encoder's own ``[devices.NAME]`` keys."""

    node_id: int = field(metadata={"min": 1, "max": 127, "doc": "CANopen node id"})


@dataclass(frozen=True)
class EncoderChannel:
    """The encoder's one channel: calibration of its angle (see module docstring)."""

    unit: str = field(default="", metadata={"doc": "optional; must be 'rad'"})
    counts_per_rev: int = field(default=4096, metadata={"gt": 0, "max": 1 << 30, "doc": "must equal the encoder's 0x6001"})
    sign: int = field(default=1, metadata={"choices": (-1, 1)})
    offset: float = field(default=0.0, metadata={"min": -1000.0, "max": 1000.0, "doc": "angle at position 0 [rad]"})

    def validate(self) -> None:
        """The angle is in rad."""
        if self.unit and self.unit != "rad":
            raise ConfigError("unit", f"an encoder channel is in 'rad', got {self.unit!r}")

    def counts_to_angle(self, position: int, total_range: int) -> float:
        """Calibrated angle [rad] of a position value, signed about 0 within ``total_range``."""
        if position >= total_range // 2:
            position -= total_range
        return self.sign * position * (2.0 * math.pi / self.counts_per_rev) + self.offset

    def angle_to_counts(self, angle: float, total_range: int) -> int:
        """The position value an ideal encoder reports at ``angle`` [rad], wrapped into ``total_range``."""
        return round(self.sign * (angle - self.offset) * self.counts_per_rev / (2.0 * math.pi)) % total_range

    def speed_to_si(self, speed: int) -> float:
        """Calibrated angular rate [rad/s] of a speed value [units/s]."""
        return self.sign * speed * (2.0 * math.pi / self.counts_per_rev)


def encoder_channel(rig: Any, name: str) -> tuple[str, EncoderChannel]:
    """The one channel of encoder device ``name``; checks its node id and rate (``ConfigError`` naming the key)."""
    device = rig.devices[name]
    table = rig.device_table(name)
    if len(table) != 1:
        raise ConfigError(f"devices.{name}", f"a CANopen encoder has exactly one channel, got {len(table)}")
    rate = device.rate_hz or DEFAULT_RATE_HZ
    period_ms = 1000.0 / rate
    if not 1 <= period_ms <= 0xFFFF or not math.isclose(period_ms, round(period_ms)):
        raise ConfigError(f"devices.{name}.rate_hz", f"{rate:g} Hz is not a whole number of ms per PDO (the event timer's unit)")
    for other, config in rig.devices.items():  # the devices before this one in the file
        if other == name:
            break
        if config.protocol == device.protocol and config.bus == device.bus and config.settings.node_id == device.settings.node_id:
            raise ConfigError(f"devices.{name}.node_id", f"node {device.settings.node_id} on bus {device.bus!r} is already device {other!r}")
    (channel, config), = table.items()
    return channel, config.settings


def exports(rig: Any, name: str) -> list[ChannelSpec]:
    """The calibrated angle (named after the channel) and ``NAME.speed``."""
    channel, ch = encoder_channel(rig, name)
    node = rig.devices[name].settings.node_id
    return [ChannelSpec(channel, "sensor", "rad", description=f"CANopen encoder node {node}, {ch.counts_per_rev} counts/rev"),
            ChannelSpec(f"{name}.speed", "sensor", "rad/s", description=f"CANopen encoder node {node}, speed value 0x6030.1")]


def bus_load(rig: Any, name: str) -> float:
    """The least [bit/s] encoder ``name`` puts on the bus: its TPDO1 at ``rate_hz``, 4 data bytes at least (the 32-bit
    position it carries; ``drivers.canload``). Heartbeats and SDO add to it."""
    return (rig.devices[name].rate_hz or DEFAULT_RATE_HZ) * canload.frame_bits(4, extended=False)


class EncoderDevice(StreamingDevice):
    """One CANopen encoder node behind a frame ``link``; ``clock_ns`` stamps receive times."""

    raw_title = "rig.CanOpenEncoderSample"
    raw_fields = RAW_FIELDS

    def __init__(self, name: str, link: Any, node_id: int, channel: str, calibration: EncoderChannel, *, rate_hz: float,
                 stale_s: float, timeout_s: float, clock_ns: Callable[[], int], specs: list[ChannelSpec]) -> None:
        self.name = name
        self.events = EventQueue()
        self.transport = link
        self.node_id = node_id
        self.rate_hz = rate_hz
        self.stale_s = stale_s
        self._timeout_s = timeout_s
        self._clock_ns = clock_ns
        self._specs = specs
        self._channel = channel
        self._calibration = calibration
        self._od = codec.load_od(node_id)
        self._decoder = codec.HostDecoder(node_id, codec.PdoLayout.from_od(self._od))
        self._counts = DeviceHealth()
        self._total_range = self._od[codec.TOTAL_RANGE].default
        self._heartbeat_ns = self._od[codec.HEARTBEAT_TIME].default * 1_000_000
        self.state: int | None = None  # last heartbeat state
        self._started = False
        self._last_tpdo_ns = 0
        self._last_heartbeat_ns = 0
        self._silent = self._lost = False
        self._closed = False

    def exports(self) -> list[ChannelSpec]:
        """Angle [rad] and speed [rad/s]."""
        return self._specs

    @property
    def health(self) -> DeviceHealth:
        """Decoder and supervision counters (see module docstring)."""
        c = self._counts
        return DeviceHealth(samples=c.samples, parse_errors=self._decoder.stats.parse_errors, stale=c.stale,
                            extra={**link_counters(self.transport), **c.extra})

    def _count(self, key: str) -> None:
        self._counts.extra[key] = self._counts.extra.get(key, 0) + 1

    # -- open: SDO configuration, NMT start --------------------------------------------------
    def _await(self, match: Callable[[Any], bool]) -> Any:
        """Handle arriving frames until an event ``match``es; ``DeviceError`` after ``timeout_s`` (see module docstring)."""
        deadline = time.monotonic() + self._timeout_s
        while True:
            for event in self._decoder.feed(self.transport.recv()):
                self._handle(event, self._clock_ns())
                if match(event):
                    return event
            fd = self.transport.fileno()
            remaining = deadline - time.monotonic()
            if fd is None or remaining <= 0:
                return None
            select.select([fd], [], [], remaining)

    def _sdo(self, request: Any, index: int, subindex: int) -> codec.SdoReply:
        self.transport.send(request)
        reply = self._await(lambda e: isinstance(e, codec.SdoReply) and (e.index, e.subindex) == (index, subindex))
        if reply is None:
            raise NoReplyError(f"{self.name}: CANopen node {self.node_id} did not answer SDO 0x{index:04X}.{subindex} "
                              f"within {self._timeout_s * 1000:g} ms (powered, node id, bus?)")
        if reply.abort:
            raise DeviceError(f"{self.name}: node {self.node_id} aborted SDO 0x{index:04X}.{subindex} with 0x{reply.abort:08X}")
        return reply

    def _read(self, index: int, subindex: int = 0) -> int:
        variable = self._od.get_variable(index, subindex)
        data = self._sdo(codec.sdo_upload_request(self.node_id, index, subindex), index, subindex).data
        try:
            return variable.decode_raw(data)
        except ObjectDictionaryError:  # the reply's size does not match the object's type
            raise DeviceError(f"{self.name}: node {self.node_id} answered 0x{index:04X}.{subindex} with {len(data)} bytes") from None

    def open(self) -> None:
        """Check resolution, read range and heartbeat period, set the PDO rate, start the node (see module docstring)."""
        units = self._read(codec.UNITS_PER_REVOLUTION)
        if units != self._calibration.counts_per_rev:
            raise DeviceError(f"channels.{self._channel}.counts_per_rev: {self._calibration.counts_per_rev}, but encoder node "
                              f"{self.node_id} measures {units} units per revolution (0x6001)")
        self._total_range = self._read(codec.TOTAL_RANGE)
        self._heartbeat_ns = self._read(codec.HEARTBEAT_TIME) * 1_000_000
        self._sdo(self._event_timer_request(), codec.TPDO1_COMMUNICATION, codec.EVENT_TIMER_SUB)
        self._start()
        started = self._await(lambda e: isinstance(e, codec.Tpdo) or (isinstance(e, codec.Heartbeat) and e.state == codec.OPERATIONAL))
        if started is None and self.transport.fileno() is not None:
            raise DeviceError(f"{self.name}: CANopen node {self.node_id} sent neither heartbeat nor TPDO1 within "
                              f"{self._timeout_s * 1000:g} ms of NMT start")

    def _event_timer_request(self) -> Any:
        variable = self._od.get_variable(codec.TPDO1_COMMUNICATION, codec.EVENT_TIMER_SUB)
        return codec.sdo_download_request(self.node_id, variable, round(1000.0 / self.rate_hz))

    def _start(self) -> None:
        self.transport.send(codec.nmt(codec.NMT_START, self.node_id))
        now = self._clock_ns()
        self._started = True
        self._last_tpdo_ns = self._last_heartbeat_ns = now

    # -- running -------------------------------------------------------------------------------
    def poll(self) -> list[DeviceSample]:
        """One sample per TPDO1 since the last poll; then the heartbeat and staleness checks."""
        now = self._clock_ns()
        samples = [s for event in self._decoder.feed(self.transport.recv()) if (s := self._handle(event, now)) is not None]
        self._counts.samples += len(samples)  # what the run is given: not the TPDO open() awaited
        if now - self._last_tpdo_ns > self.stale_s * 1e9 and not self._silent:
            self._silent = True
            self._counts.stale += 1
        if self._heartbeat_ns and now - self._last_heartbeat_ns > HEARTBEAT_LOSS_PERIODS * self._heartbeat_ns and not self._lost:
            self._lost = True
            self._count("heartbeat_lost")
            self.events.report("warning", "heartbeat_lost", f"node {self.node_id}: no heartbeat for {(now - self._last_heartbeat_ns) / 1e6:.0f} ms")
        return samples

    def _handle(self, event: Any, now: int) -> DeviceSample | None:
        if isinstance(event, codec.Heartbeat):
            self._heartbeat(event.state, now)
        elif isinstance(event, codec.Emergency):
            self._count("emergencies")
        elif isinstance(event, codec.SdoReply) and event.abort:
            self._count("sdo_aborts")
        elif isinstance(event, codec.Tpdo):
            return self._sample(event, now)
        return None

    def _heartbeat(self, state: int, now: int) -> None:
        self._last_heartbeat_ns, self._lost = now, False
        if self._started and state == codec.BOOT_UP:  # (re)booted with its defaults: set the PDO rate again, start it
            if self.state is not None:
                self._count("boot_ups")
            self.transport.send(self._event_timer_request())
            self._start()
        elif self._started and state != codec.OPERATIONAL and self.state == codec.OPERATIONAL:
            self._count("left_operational")
        self.state = state

    def _sample(self, tpdo: codec.Tpdo, now: int) -> DeviceSample:
        self._last_tpdo_ns, self._silent = now, False
        cal = self._calibration
        values = {self._channel: cal.counts_to_angle(tpdo.position, self._total_range)}
        if tpdo.speed is not None:
            values[f"{self.name}.speed"] = cal.speed_to_si(tpdo.speed)
        raw = {"t_ns": now, "position": tpdo.position, "speed": tpdo.speed, "nmt_state": self.state}
        return DeviceSample(now, None, values, raw)

    def close(self) -> None:
        """NMT pre-operational (PDOs stop), link released (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.transport.send(codec.nmt(codec.NMT_PRE_OPERATIONAL, self.node_id))
        except DeviceError:
            pass
        self.transport.close()


def from_rig(rig: Any, name: str, link: Any, clock_ns: Callable[[], int]) -> EncoderDevice:
    """The encoder device ``name`` of ``rig`` on frame ``link``."""
    config = rig.devices[name]
    channel, calibration = encoder_channel(rig, name)
    rate = config.rate_hz or DEFAULT_RATE_HZ
    stale_s = stale_limit_s(rate, rig.rate_hz, config.timeout_ms, config.stale_ms)
    return EncoderDevice(name, link, config.settings.node_id, channel, calibration, rate_hz=rate, stale_s=stale_s,
                         timeout_s=config.timeout_ms / 1000.0, clock_ns=clock_ns, specs=exports(rig, name))
