"""What the runtime needs from a device, whatever its bus: exported channels, non-blocking polls, named commands.

Like ros2_control's hardware interfaces, a device *exports* descriptions of
the channels it provides (sensors) and accepts (commands) — name, unit, type,
safe value, vector group — and the runtime builds the log schemas, the
envelope and the experiment's view from them; protocol, transport and
calibration stay inside the device. Vector quantities (gyro, accelerometer,
quaternion) are exported as named scalar components sharing a ``group``
(``imu.gyro_x``, ``imu.gyro_y``, ``imu.gyro_z`` in group ``imu.gyro``).

Each loop cycle the runtime calls ``begin_cycle()`` on every device (a polled
device sends its request), then ``poll()`` until no device is ``awaiting()`` a
reply or the cycle's reply deadline passes (``missed()``), so one slow or
silent device never blocks the others. Streaming devices are never awaiting:
``poll()`` returns whatever samples arrived since the last call, at the
device's own rate. Every sample keeps its host receive time and, when the
device has a clock, the device time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from rig.errors import ConfigError

SERIAL_BITS_PER_BYTE = 10
"""Bits on the wire per byte of an 8N1 serial line: start bit, 8 data bits, stop bit."""


@dataclass(frozen=True)
class ChannelSpec:
    """One exported channel: ``unit`` is SI (or ``us`` for pulse widths); ``safe`` is a command's safe value."""

    name: str
    direction: Literal["sensor", "command"]
    unit: str
    dtype: Literal["float", "int"] = "float"
    safe: float = 0.0
    group: str = ""
    description: str = ""


@dataclass(frozen=True)
class DeviceSample:
    """One reading: host receive time [ns], device time [ns] or None, values by channel, raw record.

    ``clock`` says whether its device time is the device's clock at its finest (the session fits drift and watches for
    jumps on those): a flight controller's ``time_usec`` is, its ATTITUDE_QUATERNION's ``time_boot_ms`` (whole ms,
    an estimate of another age) is not.
    """

    t_rx_ns: int
    t_device_ns: int | None
    values: dict[str, float]
    raw: dict[str, Any]
    clock: bool = True


@dataclass
class DeviceHealth:
    """Per-device counters (PX4 style: all zero = healthy, except ``samples`` and ``commands``).

    ``dropped_write_bytes`` and ``dropped_write_datagrams`` are what the host wrote to the device that its link
    dropped unsent, so commands (and requests) that never reached it (``link_write_losses``): bytes while a serial
    port was gone (unplugged, until it reopened), datagrams on a ``udpin`` UDP endpoint before the peer first spoke.
    Links that drop no write silently read 0: lockstep's in-process links, and a CAN bus, which counts the frames
    python-can failed to send (bus-off, transmit buffer full, an SLCAN adapter's serial port gone) in
    ``extra["send_errors"]`` (its own frames; error frames, garbled SLCAN lines and the frames an SLCAN adapter
    refused to queue are the bus's, in ``extra["bus_error_frames"]``, ``["bus_malformed_lines"]`` and
    ``["bus_adapter_refusals"]``: ``drivers.canbus.link_counters``).
    """

    samples: int = 0
    commands: int = 0
    parse_errors: int = 0
    crc_errors: int = 0
    timeouts: int = 0
    stale: int = 0
    out_of_order: int = 0
    skipped_bytes: int = 0
    dropped_write_bytes: int = 0
    dropped_write_datagrams: int = 0
    extra: dict[str, int] = field(default_factory=dict)


WRITE_LOSSES = ("dropped_write_bytes", "dropped_write_datagrams")
"""The counters a byte transport that drops writes keeps, each by its unit (``drivers.transport``, ``drivers.udp``)."""


def link_write_losses(transport: Any) -> dict[str, int]:
    """The ``DeviceHealth`` dropped-write fields of a device behind ``transport``: each counter of ``WRITE_LOSSES``
    the transport keeps (``SerialTransport`` [bytes], ``UdpTransport`` [datagrams]), 0 for one it does not."""
    return {name: getattr(transport, name, 0) for name in WRITE_LOSSES}


@dataclass(frozen=True)
class Alarm:
    """A lasting condition a device reports (unlike an event, it holds until it clears); the supervisor acts by kind.

    Kinds: ``estop`` (a hardware emergency stop is pressed), ``board_watchdog``
    (the device's command watchdog forced its outputs safe: the I/O board's watchdog, the Maestro's serial
    timeout), ``stream_silent``
    (one stream of several within the device stopped, e.g. one ESC node), ``device_restarted`` (the device
    restarted during the run and lost state its readings depend on, e.g. encoder zeros).
    """

    kind: str
    message: str


@dataclass(frozen=True)
class DeviceEvent:
    """Something a device noticed between polls: ``level`` info | warning | error, a machine ``kind``, one line."""

    level: str
    kind: str
    message: str


class EventQueue:
    """A device's events since the session last drained them; the session logs them on ``/events``."""

    def __init__(self) -> None:
        self._items: list[DeviceEvent] = []

    def report(self, level: str, kind: str, message: str) -> None:
        """Queue one event."""
        self._items.append(DeviceEvent(level, kind, message))

    def drain(self) -> list[DeviceEvent]:
        """The queued events, oldest first; the queue is empty afterwards."""
        items, self._items = self._items, []
        return items


class Device(Protocol):
    """A device as the session drives it (see module docstring)."""

    name: str
    rate_hz: float | None  # samples per second it delivers; None = one per loop cycle (polled)
    stale_s: float  # the run stops when its newest sample is older than this [s]
    raw_title: str
    raw_fields: dict[str, tuple[str, str]]  # name → (JSON type, description with unit); includes t_ns
    health: DeviceHealth
    events: EventQueue  # heartbeat lost, watchdog tripped, … (the session logs them each cycle)
    transport: Any

    def exports(self) -> list[ChannelSpec]:
        """The channels this device provides and accepts."""

    def open(self) -> None:
        """Handshake, check the rig's channels against the hardware, configure; ``DeviceError`` on failure."""

    def begin_cycle(self) -> None:
        """Start of a loop cycle: send any per-cycle request (polled devices)."""

    def poll(self) -> list[DeviceSample]:
        """Decode whatever arrived (never blocks); the samples, oldest first."""

    def awaiting(self) -> bool:
        """A reply to this cycle's request is still due."""

    def missed(self) -> None:
        """The cycle's reply deadline passed while ``awaiting()``: count a timeout, stop waiting."""

    def write(self, commands: Mapping[str, float]) -> None:
        """Apply the commands of the channels this device owns (others are ignored)."""

    def alarms(self) -> list[Alarm]:
        """The device's lasting conditions as of the last poll (see ``Alarm``)."""

    def close(self) -> None:
        """Drive outputs to their safe values and release the transport (idempotent)."""


class StreamingDevice:
    """Defaults for a device that pushes samples by itself: nothing to request, no reply ever due, no commands.

    Subclasses override what they do differently (a streaming flight controller
    still takes commands in ``write`` and sends a heartbeat from ``begin_cycle``).
    """

    def begin_cycle(self) -> None:
        """Nothing to request: the device streams."""

    def awaiting(self) -> bool:
        """Never: a streaming device has no reply due."""
        return False

    def missed(self) -> None:
        """Never called: no reply is ever due."""

    def write(self, commands: Mapping[str, float]) -> None:
        """The device takes no commands."""

    def alarms(self) -> list[Alarm]:
        """None: a stream's staleness is the device's, which the session watches."""
        return []


class StuckDetector:
    """Flags a noisy sensor (an IMU) that repeats the very same reading: real sensor noise never does, ``repeats`` times."""

    def __init__(self, repeats: int = 10) -> None:
        self.repeats = repeats
        self._last: tuple[float, ...] | None = None
        self._count = 0

    def update(self, reading: tuple[float, ...]) -> bool:
        """True on the sample that makes the run of identical readings ``repeats`` long (once per episode)."""
        self._count = self._count + 1 if reading == self._last else 1
        self._last = reading
        return self._count == self.repeats


class Unwrap32:
    """A 32-bit counter that only counts up, unwrapped: a step back by more than half its range is a wrap."""

    def __init__(self) -> None:
        self._last: int | None = None
        self._wraps = 0

    def unwrap(self, value: int) -> int:
        """``value`` (0 … 2³² − 1) plus 2³² per wrap seen so far."""
        if self._last is not None and self._last - value > 1 << 31:
            self._wraps += 1
        self._last = value
        return value + (self._wraps << 32)


def stale_limit_s(rate_hz: float | None, loop_rate_hz: float, timeout_ms: float, stale_ms: float | None) -> float:
    """Staleness limit [s]: ``stale_ms`` if set, else 5 sample periods but at least the reply timeout."""
    if stale_ms is not None:
        return stale_ms / 1000.0
    return max(5.0 / (rate_hz or loop_rate_hz), timeout_ms / 1000.0)


@dataclass(frozen=True)
class SerialStream:
    """Frames one end of a serial link sends: ``rate_hz`` [Hz] frames of ``frame_bytes`` [bytes] (``frame`` names them
    in messages); ``key`` is the dotted rig key that sets the rate ('' for a fixed rate, such as a heartbeat). Streams
    that share a key go at the one rate it sets (a polled device's request and command, each loop cycle)."""

    rate_hz: float
    frame_bytes: int
    frame: str
    key: str = ""

    @property
    def bytes_per_s(self) -> float:
        """The stream's load [bytes/s]."""
        return self.rate_hz * self.frame_bytes

    def __str__(self) -> str:
        return f"{self.rate_hz:g} Hz × {self.frame_bytes}-byte {self.frame}"


def check_serial_link(rig: Any, name: str, streams: Sequence[SerialStream]) -> None:
    """Refuse what one end of device ``name``'s serial link cannot send: ``streams`` together against the link's byte
    rate, ``baud`` [bit/s] / 10 (8N1; each direction of a serial line carries that much).

    Raises ``ConfigError`` naming the key whose streams have the largest share and the highest rate of it that fits
    beside the others as configured (its streams' frames together each period); other transports pass.
    """
    device = rig.devices[name]
    if device.transport != "serial":
        return
    capacity = device.baud / SERIAL_BITS_PER_BYTE
    need = sum(s.bytes_per_s for s in streams)
    if need <= capacity:
        return
    shares: dict[str, float] = {}  # key → load of its streams [bytes/s]
    for s in streams:
        if s.key:
            shares[s.key] = shares.get(s.key, 0.0) + s.bytes_per_s
    worst = max(shares, key=shares.__getitem__)
    others = sum(s.bytes_per_s for s in streams if s.key != worst)
    most_hz = max(0.0, (capacity - others) / sum(s.frame_bytes for s in streams if s.key == worst))
    raise ConfigError(worst, f"{' + '.join(map(str, streams))} need{'s' if len(streams) == 1 else ''} "
                             f"{need * SERIAL_BITS_PER_BYTE:.0f} bit/s, more than the serial link's {device.baud} baud: "
                             f"at most {most_hz:.4g} Hz ({SERIAL_BITS_PER_BYTE} bits per byte, 8N1)")


def check_serial_stream(rig: Any, name: str, key: str, rate_hz: float, frame_bytes: int, frame: str) -> None:
    """Refuse a stream that device ``name``'s serial link cannot carry: ``rate_hz`` [Hz] frames of at least
    ``frame_bytes`` [bytes] (``frame`` names them in the message), the link's only traffic that way
    (``check_serial_link``, naming ``devices.NAME.KEY``)."""
    check_serial_link(rig, name, [SerialStream(rate_hz, frame_bytes, frame, f"devices.{name}.{key}")])


def check_serial_duplex(rig: Any, name: str, ends: Sequence[Sequence[SerialStream]]) -> None:
    """``check_serial_link`` for what each end of device ``name``'s serial link sends (``ends``: one list of streams per
    end), the heavier end first: when every stream goes at one key's rate (a device polled each loop cycle), the rate
    its refusal names fits the other end too."""
    for streams in sorted(ends, key=lambda end: sum(s.bytes_per_s for s in end), reverse=True):
        check_serial_link(rig, name, streams)


def check_polled_rate(rig: Any, name: str, request: str) -> None:
    """Refuse an own ``rate_hz`` of polled device ``name`` above the loop's: it is sent ``request`` from
    ``begin_cycle``, at most once a loop cycle, so it would be polled at the loop's rate while the rig file says
    more (a 2-kHz I/O board under a 500-Hz loop delivered 500 SAMPLEs a second, without a word)."""
    own = rig.devices[name].rate_hz
    if own is not None and own > rig.rate_hz:
        raise ConfigError(f"devices.{name}.rate_hz", f"{own:g} Hz is above the loop's rate_hz {rig.rate_hz:g}: the device is sent "
                                                     f"{request} at most once a loop cycle (leave rate_hz out for every cycle)")


def polled_rate(rig: Any, name: str) -> tuple[float, str]:
    """The rate [Hz] polled device ``name`` is sent its request at, and the rig key that sets it. Requests go from
    ``begin_cycle``, at most one a loop cycle: its own ``rate_hz`` when below the loop's (``devices.NAME.rate_hz``),
    else once per loop cycle (``rate_hz``, the key that then moves it; one above it is refused: ``check_polled_rate``)."""
    own = rig.devices[name].rate_hz
    if own is not None and own < rig.rate_hz:
        return own, f"devices.{name}.rate_hz"
    return rig.rate_hz, "rate_hz"
