"""The Pololu Maestro as a rig device: servo commands in rad → Set Target, positions read back with Get Position.

Rig-file keys. ``[devices.NAME]``: ``n_channels`` (6, 12, 18 or 24: the
Maestro model), ``serial_timeout_ms`` (the Maestro's own "Serial timeout"
setting, which the compact protocol cannot set: what it is set to; 0 =
disabled, the factory setting; else a multiple of its 10-ms resolution, at
most 655350, and longer than the loop period, since the host sends Set Target
every cycle); the reply timeout is the generic ``timeout_ms``, the read-back
rate the generic ``rate_hz`` (None: every loop cycle). ``[channels.X]`` on a
Maestro: ``index`` (Maestro channel), the linear calibration between
(``pulse_min_us``, ``angle_min_rad``) and (``pulse_max_us``,
``angle_max_rad``), ``safe`` [rad], and the Maestro's own ramp limits
``speed`` [0.25 µs per 10 ms] and ``acceleration`` [0.25 µs per 10 ms per
80 ms] (0 = unlimited), which ``open()`` sets on every channel so the rig file,
not the Maestro's stored settings, decides them, and ``home``, what the
Maestro's "On startup or error" setting of the channel is set to: ``off``
(the factory setting: no pulses), ``ignore`` (the pulse is kept) or ``safe``
(Go to the channel's ``safe`` angle).

Exports: each channel ``X`` as a command [rad] with its safe value, and the
pulse the Maestro outputs now as the sensor ``NAME.X_position`` [rad] (NaN
while the channel sends no pulses), so the runtime sees the Maestro alive.

Per read-back: Get Position for every channel (in file order), then Get
Errors; the sample is complete when all replies came. The Maestro's error
bits (cleared by each read) are counted per bit in ``DeviceHealth.extra``
(those ``open()`` clears too: the errors from before the run). A serial timeout
(bit 5) in a read-back (or in a reopen's Get Errors) means the Maestro heard no command for
``serial_timeout_ms`` and sent its servos home, so it is also a warning event
(``serial_timeout``) and the alarm ``board_watchdog`` (the supervisor trips the
run) until a read-back without it; the next Set Target (the next ``write``)
moves them again.
A reply given up on (``missed``) is still expected, so its bytes, when they
come, are counted ``stale`` instead of shifting every later reply; no new
read-back is sent until they came, then one is sent at once (not a period
later). If they have not come after one more reply timeout (at least one
read-back period) the decoder is reset (``extra["resyncs"]``). Bytes found
before a read-back is sent answer nothing and are counted as parse errors;
only bytes still on the wire at a reset can be misread (the replies carry no
framing to tell). ``write`` sends Set Target for every channel
(commands clamped to the pulse range; absent or NaN → safe); ``close`` sends
the safe targets — not 0 (pulses off), so the servos hold the safe angle
rather than going limp — and releases the transport.

Link capacity: when the rig loads, what each end sends a second over a
``serial`` transport (``link_streams``: the bytes as the codec encodes them)
must fit ``baud`` / 10 bytes/s, else a one-line ``ConfigError`` names the rate
key and the highest rate that fits: with any channel the loop's ``rate_hz``,
since a channel's Set Target every cycle outweighs its Get Position (and the
reply) at most every cycle. As for a MAVLink FC, the configured baud counts
whatever the port: the Maestro's USB command port
ignores it, but its TTL serial port (or a UART behind a USB bridge) is bound by
it, and a path does not tell them apart.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from drivers.device import (Alarm, ChannelSpec, DeviceHealth, DeviceSample, EventQueue, SerialStream, check_polled_rate,
                            check_serial_duplex, link_write_losses, polled_rate, stale_limit_s)
from drivers.maestro import codec
from drivers.transport import Transport
from rig.errors import ConfigError, DeviceError, NoReplyError

OPEN_TIMEOUT_S = 1.0  # the first reply may take longer than a cycle's reply timeout
MAX_PULSE_US = codec.MAX_14BIT / codec.QUARTER_US_PER_US
SERIAL_TIMEOUT_STEP_MS = 10  # the Maestro's serial timeout: 0.01-s resolution …
MAX_SERIAL_TIMEOUT_MS = 0xFFFF * SERIAL_TIMEOUT_STEP_MS  # … up to 655.35 s
HOMES = ("off", "ignore", "safe")  # "On startup or error": Off, Ignore, Go to (the safe angle)
RAW_FIELDS = {
    "t_ns": ("integer", "host receive time [ns since run start]"),
    "position_qus": ("array", "Get Position per channel, in rig-file order [quarter-µs; 0 = no pulses]"),
    "errors": ("integer", "Get Errors bits since the previous read (0 serial signal, 1 overrun, 2 RX full, 3 CRC, 4 protocol, 5 timeout, 6–8 script)"),
}


@dataclass(frozen=True)
class MaestroSettings:
    """The Maestro's own ``[devices.NAME]`` keys."""

    n_channels: int = field(default=codec.MAX_CHANNELS, metadata={"choices": (6, 12, 18, 24), "doc": "channels of the Maestro model"})
    serial_timeout_ms: int = field(default=0, metadata={
        "min": 0, "max": MAX_SERIAL_TIMEOUT_MS, "doc": "the Maestro's serial timeout [ms, in 10-ms steps]; 0 = disabled (factory)"})

    def validate(self) -> None:
        """The serial timeout in the Maestro's 0.01-s steps."""
        if self.serial_timeout_ms % SERIAL_TIMEOUT_STEP_MS:
            raise ConfigError("serial_timeout_ms", f"must be a multiple of {SERIAL_TIMEOUT_STEP_MS} ms (the Maestro's 0.01-s "
                                                   f"resolution), got {self.serial_timeout_ms}")


@dataclass(frozen=True)
class MaestroChannel:
    """One servo on a Maestro channel (see module docstring); angles in rad, pulses in µs."""

    index: int = field(metadata={"min": 0, "max": codec.MAX_CHANNELS - 1, "doc": "Maestro channel"})
    pulse_min_us: float = field(default=1000.0, metadata={"gt": 0.0, "max": MAX_PULSE_US, "doc": "pulse at angle_min_rad [µs]"})
    pulse_max_us: float = field(default=2000.0, metadata={"gt": 0.0, "max": MAX_PULSE_US, "doc": "pulse at angle_max_rad [µs]"})
    angle_min_rad: float = field(default=-math.pi / 4, metadata={"doc": "servo angle at pulse_min_us [rad]"})
    angle_max_rad: float = field(default=math.pi / 4, metadata={"doc": "servo angle at pulse_max_us [rad]"})
    safe: float = field(default=0.0, metadata={"doc": "safe command [rad]"})
    speed: int = field(default=0, metadata={"min": 0, "max": codec.MAX_14BIT, "doc": "speed limit [0.25 µs / 10 ms]; 0 = none"})
    acceleration: int = field(default=0, metadata={"min": 0, "max": codec.MAX_ACCELERATION, "doc": "[0.25 µs / 10 ms / 80 ms]; 0 = none"})
    home: str = field(default="off", metadata={"choices": HOMES, "doc": "on startup or error: off (no pulses), ignore, or go to safe"})

    def validate(self) -> None:
        """Pulse range ordered, angle range not empty, safe inside it."""
        if not self.pulse_min_us < self.pulse_max_us:
            raise ConfigError("pulse_max_us", f"must exceed pulse_min_us ({self.pulse_min_us:g})")
        if self.angle_min_rad == self.angle_max_rad:
            raise ConfigError("angle_max_rad", "must differ from angle_min_rad")
        low, high = sorted((self.angle_min_rad, self.angle_max_rad))
        if not low <= self.safe <= high:
            raise ConfigError("safe", f"must lie in the servo's range [{low:g}, {high:g}] rad")

    def to_qus(self, angle_rad: float) -> int:
        """Set Target value [quarter-µs] for ``angle_rad``, clamped to the pulse range."""
        fraction = (angle_rad - self.angle_min_rad) / (self.angle_max_rad - self.angle_min_rad)
        pulse_us = min(self.pulse_max_us, max(self.pulse_min_us, self.pulse_min_us + fraction * (self.pulse_max_us - self.pulse_min_us)))
        return round(pulse_us * codec.QUARTER_US_PER_US)

    def from_qus(self, qus: int) -> float:
        """Servo angle [rad] of a pulse of ``qus`` quarter-µs (0 = no pulses → NaN)."""
        if qus == 0:
            return math.nan
        fraction = (qus / codec.QUARTER_US_PER_US - self.pulse_min_us) / (self.pulse_max_us - self.pulse_min_us)
        return self.angle_min_rad + fraction * (self.angle_max_rad - self.angle_min_rad)


def maestro_channels(rig: Any, device: str) -> dict[str, MaestroChannel]:
    """The channels of Maestro ``device`` in ``rig`` by name, checked against its model and each other."""
    n_channels = rig.devices[device].settings.n_channels
    taken: dict[int, str] = {}
    channels = {}
    for name, ch in rig.device_table(device).items():
        servo: MaestroChannel = ch.settings
        if servo.index >= n_channels:
            raise ConfigError(f"channels.{name}.index", f"channel {servo.index} beyond the {n_channels} of devices.{device} (n_channels)")
        other = taken.setdefault(servo.index, name)
        if other != name:
            raise ConfigError(f"channels.{name}.index", f"Maestro channel {servo.index} is already used by channel {other!r}")
        channels[name] = servo
    return channels


def link_streams(rig: Any, name: str) -> tuple[list[SerialStream], list[SerialStream]]:
    """What Maestro ``name`` sends (each read-back's replies: a position per channel and the error bits) and what its
    host sends (a Set Target per channel every loop cycle, when it has channels; each read-back's Get Position per
    channel and Get Errors, at the read-back rate ``drivers.device.polled_rate``), as the codec encodes them. The
    compact protocol has no framing: a command is its own bytes, a reply its ``REPLY_SIZE``. ``open()``'s Get Errors,
    Set Speed and Set Acceleration are one-off and not counted."""
    servos = maestro_channels(rig, name).values()
    read_hz, read_key = polled_rate(rig, name)
    queries = [*(codec.GetPosition(servo.index) for servo in servos), codec.GetErrors()]
    replies = [SerialStream(read_hz, sum(query.REPLY_SIZE for query in queries), f"read-back replies ({len(servos)} positions, errors)",
                            read_key)]
    host = [SerialStream(read_hz, len(codec.encode(*queries)), f"read-back queries ({len(servos)} Get Position, Get Errors)", read_key)]
    if servos:
        targets = codec.encode(*(codec.SetTarget(servo.index, 0) for servo in servos))
        host.insert(0, SerialStream(rig.rate_hz, len(targets), f"Set Target commands ({len(servos)} channels)", "rate_hz"))
    return replies, host


def exports(rig: Any, name: str) -> list[ChannelSpec]:
    """Per channel ``X``: the command ``X`` [rad] and the read-back ``NAME.X_position`` [rad] (a serial timeout shorter
    than the loop period refused: the Maestro would send its servos home between any two cycles; so is traffic its
    serial link cannot carry either way: ``link_streams``, ``drivers.device.check_serial_duplex``)."""
    timeout_ms = rig.devices[name].settings.serial_timeout_ms
    if timeout_ms and not timeout_ms > 1000.0 / rig.rate_hz:
        raise ConfigError(f"devices.{name}.serial_timeout_ms", f"{timeout_ms} ms is not longer than the loop period "
                                                              f"({1000.0 / rig.rate_hz:g} ms at {rig.rate_hz:g} Hz): the Maestro "
                                                              "would time out between the commands of two cycles")
    check_polled_rate(rig, name, "its read-back queries")
    check_serial_duplex(rig, name, link_streams(rig, name))
    specs = []
    for channel, servo in maestro_channels(rig, name).items():
        specs.append(ChannelSpec(channel, "command", "rad", safe=servo.safe, description=f"servo on Maestro channel {servo.index}"))
        specs.append(ChannelSpec(f"{name}.{channel}_position", "sensor", "rad",
                                 description=f"pulse Maestro channel {servo.index} outputs now (Get Position), as an angle"))
    return specs


@dataclass
class _Counters:
    samples: int = 0
    commands: int = 0
    timeouts: int = 0
    stale: int = 0
    resyncs: int = 0


class MaestroDevice:
    """A Maestro behind ``transport`` and the servo channels wired to it; ``clock_ns`` stamps receive times."""

    raw_title = "rig.MaestroSample"
    raw_fields = RAW_FIELDS

    def __init__(self, name: str, transport: Transport, channels: Mapping[str, MaestroChannel], *, rate_hz: float | None,
                 stale_s: float, timeout_s: float, clock_ns: Callable[[], int], specs: list[ChannelSpec],
                 serial_timeout_ms: int = 0) -> None:
        self.name = name
        self.events = EventQueue()
        self.transport = transport
        self.rate_hz = rate_hz
        self.stale_s = stale_s
        self._timeout_s = timeout_s
        self._resync_ns = round(max(timeout_s, 1.0 / rate_hz if rate_hz else 0.0) * 1e9)
        self._clock_ns = clock_ns
        self._specs = specs
        self._channels = dict(channels)
        self._decoder = codec.ReplyDecoder()
        self._counters = _Counters()
        self._error_counts = {name: 0 for name in codec.ERROR_BITS.values()}
        self._period_ns = round(1e9 / rate_hz) if rate_hz else 0
        self._next_request_ns = 0
        self._due = 0  # replies of the current read-back still to come
        self._late = 0  # replies of read-backs given up on, still expected
        self._late_since_ns = 0
        self._positions: dict[int, int] = {}
        self._errors = 0
        self._timed_out = False  # a read-back reported the Maestro's serial timeout; until one does not
        self._serial_timeout_ms = serial_timeout_ms
        self._opened = False
        self._closed = False

    def exports(self) -> list[ChannelSpec]:
        """Servo commands and their read-backs."""
        return self._specs

    @property
    def health(self) -> DeviceHealth:
        """Counters as the runtime's health record (with the transport's dropped writes); the Maestro's error bits
        (and resyncs) in ``extra``."""
        c, d = self._counters, self._decoder.stats
        return DeviceHealth(samples=c.samples, commands=c.commands, parse_errors=d.errors, timeouts=c.timeouts, stale=c.stale,
                            skipped_bytes=d.dropped_bytes, **link_write_losses(self.transport),
                            extra={**self._error_counts, "resyncs": c.resyncs})

    def _count_errors(self, errors: codec.Errors) -> None:
        for bit, name in codec.ERROR_BITS.items():
            if errors.bits >> bit & 1:
                self._error_counts[name] += 1

    def _report_timeout(self) -> None:
        self._timed_out = True
        self.events.report("warning", "serial_timeout", f"the Maestro heard no command for its serial timeout "
                                                        f"({self._serial_timeout_ms} ms): its servos went to their home positions")

    def _send(self, *commands: codec.Command) -> None:
        for command in commands:
            if isinstance(command, codec.Query):
                self._decoder.expect(command)
        self.transport.write(codec.encode(*commands))

    def open(self) -> None:
        """Get Errors (clearing them) must be answered; then every channel's speed and acceleration are set. A serial
        timeout it clears is counted; on a reopen (the link came back) it is also the event and the alarm, as in a
        read-back: the servos went home while the link was gone (before the first open, the Maestro just had no host)."""
        self._send(codec.GetErrors())
        wait_s = max(self._timeout_s, OPEN_TIMEOUT_S)
        deadline = time.monotonic() + wait_s
        while self._decoder.pending:
            now = time.monotonic()
            if now >= deadline:
                self._counters.timeouts += 1
                raise NoReplyError(f"{self.name}: Pololu Maestro did not answer Get Errors within {wait_s:g} s "
                                  f"(wrong port, or not in a serial mode that accepts commands?)")
            self._decoder.receive_data(self.transport.read(deadline - now))
            for event in self._decoder.events():
                if isinstance(event, codec.Errors):
                    self._count_errors(event)
                    if event.bits & codec.ERROR_TIMEOUT and self._opened:  # reopened (link back): it timed out meanwhile
                        self._report_timeout()
        self._opened = True
        limits = []
        for servo in self._channels.values():
            limits += [codec.SetSpeed(servo.index, servo.speed), codec.SetAcceleration(servo.index, servo.acceleration)]
        self._send(*limits)

    def begin_cycle(self) -> None:
        """Get Position for every channel and Get Errors, every cycle or once per ``rate_hz`` period."""
        now = self._clock_ns()
        if self._late:
            if now - self._late_since_ns < self._resync_ns:
                return  # let the late replies drain first
            self._decoder.reset()
            self._late = 0
            self._counters.resyncs += 1
        if self._period_ns:
            if now < self._next_request_ns:
                return
            self._next_request_ns = max(self._next_request_ns + self._period_ns, now)
        self.poll()  # stray bytes answer nothing: counted before new replies are expected
        self._positions = {}
        self._send(*(codec.GetPosition(servo.index) for servo in self._channels.values()), codec.GetErrors())
        self._due = len(self._channels) + 1

    def poll(self) -> list[DeviceSample]:
        """The read-back sample, once all its replies arrived (late ones are counted ``stale``)."""
        data = self.transport.read(0)
        if data:
            self._decoder.receive_data(data)
        samples = []
        for event in self._decoder.events():
            if isinstance(event, codec.ParseError):
                continue
            if isinstance(event, codec.Errors):
                self._count_errors(event)
                if event.bits & codec.ERROR_TIMEOUT:
                    self._report_timeout()
                elif not self._late:  # the latest read-back's Get Errors: the all-clear
                    self._timed_out = False
            if self._late:
                self._late -= 1
                self._counters.stale += 1
                continue
            if isinstance(event, codec.Errors):
                self._errors = event.bits
            elif isinstance(event, codec.Position):
                self._positions[event.channel] = event.position_qus
            self._due -= 1
            if self._due == 0:
                samples.append(self._sample())
        return samples

    def _sample(self) -> DeviceSample:
        t = self._clock_ns()
        self._counters.samples += 1
        positions = [self._positions[servo.index] for servo in self._channels.values()]
        values = {f"{self.name}.{name}_position": servo.from_qus(qus) for (name, servo), qus in zip(self._channels.items(), positions)}
        return DeviceSample(t, None, values, {"t_ns": t, "position_qus": positions, "errors": self._errors})

    def awaiting(self) -> bool:
        """Replies of this cycle's read-back are still due."""
        return self._due > 0

    def missed(self) -> None:
        """Give up on this cycle's read-back (a timeout); its replies, if they still come, are counted stale."""
        self._counters.timeouts += 1
        self._late += self._due
        self._late_since_ns = self._next_request_ns = self._clock_ns()
        self._due = 0

    def write(self, commands: Mapping[str, float]) -> None:
        """Set Target for every channel: ``commands[X]`` [rad], or its safe value when absent or NaN."""
        if not self._channels:
            return
        targets = []
        for name, servo in self._channels.items():
            angle = commands.get(name, servo.safe)
            targets.append(codec.SetTarget(servo.index, servo.to_qus(servo.safe if math.isnan(angle) else angle)))
        self._send(*targets)
        self._counters.commands += 1

    def alarms(self) -> list[Alarm]:
        """``board_watchdog`` while the latest read-back reported a serial timeout (the servos went home); the other
        errors are only counted in its health (``serial_*``), its replies' staleness is the device's."""
        if not self._timed_out:
            return []
        return [Alarm("board_watchdog", f"the Maestro's serial timeout ({self._serial_timeout_ms} ms) expired: "
                                        "its servos went to their home positions")]

    def close(self) -> None:
        """Every channel to its safe target, transport released (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.write({})
        except DeviceError:
            pass
        self.transport.close()


def from_rig(rig: Any, name: str, transport: Transport, clock_ns: Callable[[], int]) -> MaestroDevice:
    """The Maestro ``name`` of ``rig`` over ``transport``, stamping receive times with ``clock_ns``."""
    config = rig.devices[name]
    stale_s = stale_limit_s(config.rate_hz, rig.rate_hz, config.timeout_ms, config.stale_ms)
    return MaestroDevice(name, transport, maestro_channels(rig, name), rate_hz=config.rate_hz, stale_s=stale_s,
                         timeout_s=config.timeout_ms / 1000.0, clock_ns=clock_ns, specs=exports(rig, name),
                         serial_timeout_ms=config.settings.serial_timeout_ms)
