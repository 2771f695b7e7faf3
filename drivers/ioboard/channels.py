"""The I/O board's channel keys in a rig file, their calibration, and the channels the board exports.

A ``[channels.X]`` table of an ioboard channel says which board slot it uses
and how raw values map to SI: encoders (``counts_per_rev``, ``sign``,
``offset``: value = sign · counts · 2π / counts_per_rev + offset [rad]),
analog outputs [V ↔ mV], PWM outputs for ESCs [µs, the pulse width itself]
and servo outputs [rad ↔ µs, linear between (``pulse_min_us``,
``angle_min_rad``) and (``pulse_max_us``, ``angle_max_rad``)]. Slots are
checked here against the protocol's maxima and against each other (two
channels on one counter or one output are refused); ``open()`` checks them
again against the board's INFO. On a ``serial`` transport, what each end sends
a second (``link_streams``: frames as the codec encodes them) must fit
``baud`` / 10 bytes/s, else the rig is refused naming the rate key
(``drivers.device.check_serial_link``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Literal

from drivers.device import ChannelSpec, SerialStream, check_polled_rate, check_serial_duplex, polled_rate
from drivers.ioboard import codec
from rig.errors import ConfigError

Kind = Literal["encoder", "analog", "pwm", "servo"]
UNITS: dict[str, str] = {"encoder": "rad", "analog": "V", "pwm": "us", "servo": "rad"}
OUTPUT_KIND: dict[str, codec.OutputKind] = {
    "analog": codec.OutputKind.ANALOG,
    "pwm": codec.OutputKind.PWM,
    "servo": codec.OutputKind.PWM,
}
I32 = 1 << 32


def wrap_i32(counts: int) -> int:
    """``counts`` as a signed 32-bit hardware counter holds it (wrapped into [−2³¹, 2³¹))."""
    return (counts + (I32 >> 1)) % I32 - (I32 >> 1)


@dataclass(frozen=True)
class IOBoardChannel:
    """One channel on the board (see module docstring); ``safe`` [channel unit] defaults per kind."""

    kind: Kind
    index: list[int] = field(metadata={"nonempty": True, "unique": True, "each": True, "min": 0, "doc": "board slot(s); outputs may drive several"})
    unit: str = field(default="", metadata={"doc": "optional; must be the kind's unit (rad, V, us, rad)"})
    counts_per_rev: int = field(default=2048, metadata={"gt": 0, "max": 1 << 30})
    sign: int = field(default=1, metadata={"choices": (-1, 1)})
    offset: float = field(default=0.0, metadata={"min": -1000.0, "max": 1000.0, "doc": "encoder offset [rad]"})
    pulse_min_us: int = field(default=1000, metadata={"min": 500, "max": 2500})
    pulse_max_us: int = field(default=2000, metadata={"min": 500, "max": 2500})
    angle_min_rad: float = field(default=-math.pi / 4, metadata={"doc": "servo angle at pulse_min_us [rad]"})
    angle_max_rad: float = field(default=math.pi / 4, metadata={"doc": "servo angle at pulse_max_us [rad]"})
    safe: float | None = field(default=None, metadata={"doc": "safe command [unit]; default 0 V, pulse_min_us, 0 rad"})

    def validate(self) -> None:
        """Unit matches the kind; an encoder has one slot; pulse and angle ranges are ordered; safe inside (and, analog,
        on the wire's 16 bits)."""
        if self.unit and self.unit != UNITS[self.kind]:
            raise ConfigError("unit", f"a {self.kind} channel is in {UNITS[self.kind]!r}, got {self.unit!r}")
        if self.kind == "encoder" and len(self.index) != 1:
            raise ConfigError("index", f"an encoder reads one counter, got {len(self.index)} slots")
        limit = codec.MAX_ENCODERS if self.kind == "encoder" else codec.MAX_OUTPUTS
        if max(self.index) >= limit:
            raise ConfigError("index", f"slot {max(self.index)} beyond the protocol's {limit} {'counters' if self.kind == 'encoder' else 'outputs'}")
        if not self.pulse_min_us < self.pulse_max_us:
            raise ConfigError("pulse_max_us", f"must exceed pulse_min_us ({self.pulse_min_us})")
        if self.kind == "servo" and not self.angle_min_rad != self.angle_max_rad:
            raise ConfigError("angle_max_rad", "must differ from angle_min_rad")
        if self.kind in ("pwm", "servo") and self.safe is not None:
            low, high = sorted((self.from_raw(self.pulse_min_us), self.from_raw(self.pulse_max_us)))
            if not low <= self.safe <= high:
                raise ConfigError("safe", f"must lie in the output's range [{low:g}, {high:g}] {UNITS[self.kind]}")
        if self.kind == "analog" and self.safe is not None:  # CONFIGURE_OUTPUT carries it in mV as i16 (the codec raised at open)
            raw, (low, high) = round(self.safe * 1000.0), codec.OUTPUT_VALUE_RANGE  # unclamped: to_raw ends at the i16
            if not low <= raw <= high:
                raise ConfigError("safe", f"is {raw} mV on the wire, outside the protocol's 16-bit range [{low}, {high}] mV")

    @property
    def unit_name(self) -> str:
        """The channel's unit."""
        return UNITS[self.kind]

    def safe_value(self) -> float:
        """Safe command [unit]: ``safe``, else 0 V (analog), ``pulse_min_us`` (ESC stopped), 0 rad (servo)."""
        if self.safe is not None:
            return self.safe
        return float(self.pulse_min_us) if self.kind == "pwm" else 0.0

    # -- calibration ------------------------------------------------------------------
    def counts_to_value(self, counts: int) -> float:
        """Calibrated angle [rad] of an encoder reading."""
        return self.sign * counts * (2.0 * math.pi / self.counts_per_rev) + self.offset

    def value_to_counts(self, value: float) -> int:
        """Counts an ideal encoder reports for ``value`` [rad], wrapped like a 32-bit hardware counter."""
        return wrap_i32(round(self.sign * (value - self.offset) * self.counts_per_rev / (2.0 * math.pi)))

    def to_raw(self, value: float) -> int:
        """An output command [unit] in the board's unit (mV, or µs of pulse width), within the wire's i16 (an
        infinite command is its end; the board clamps to the output's configured range)."""
        if self.kind == "analog":
            raw = value * 1000.0
        elif self.kind == "pwm":
            raw = value
        else:
            span = self.pulse_max_us - self.pulse_min_us
            raw = self.pulse_min_us + (value - self.angle_min_rad) / (self.angle_max_rad - self.angle_min_rad) * span
        return round(min(32767.0, max(-32768.0, raw)))

    def from_raw(self, raw: float) -> float:
        """An output value in the board's unit (mV or µs) back in the channel's unit."""
        if self.kind == "analog":
            return raw / 1000.0
        if self.kind == "pwm":
            return float(raw)
        span = self.pulse_max_us - self.pulse_min_us
        return self.angle_min_rad + (raw - self.pulse_min_us) / span * (self.angle_max_rad - self.angle_min_rad)


def board_channels(rig: Any, device: str) -> dict[str, IOBoardChannel]:
    """The ioboard channels of ``device`` in ``rig``, by name, with slots checked for collisions."""
    channels = {name: ch.settings for name, ch in rig.device_table(device).items()}
    taken: dict[tuple[str, int], str] = {}
    for name, ch in channels.items():
        space = "encoder" if ch.kind == "encoder" else "output"
        for slot in ch.index:
            other = taken.setdefault((space, slot), name)
            if other != name:
                raise ConfigError(f"channels.{name}.index", f"{space} slot {slot} is already used by channel {other!r}")
    return channels


def slots_used(channels: Iterable[IOBoardChannel], space: Literal["encoder", "output"]) -> int:
    """One more than the highest board slot of ``space`` (encoder counters or outputs) ``channels`` use; 0 for none."""
    return max((slot for ch in channels if (ch.kind == "encoder") == (space == "encoder") for slot in ch.index), default=-1) + 1


def link_streams(rig: Any, device: str, n_encoders: int | None = None) -> tuple[list[SerialStream], list[SerialStream]]:
    """What board ``device`` sends and what its host sends, each frame as ``codec.encode`` builds it.

    The host sends REQUEST_SAMPLE at the poll rate (``drivers.device.polled_rate``) and, each loop cycle, one COMMAND
    naming outputs 0 … the highest slot the rig drives (none when it drives none); the board answers each request with
    one SAMPLE. A SAMPLE carries INFO's n_encoders counts, which only the board knows: ``n_encoders`` once INFO has
    said (``IOBoardDevice.open``), else the highest encoder slot the rig reads + 1, the fewest counters of a board
    that passes ``open()``'s check (the emulated boards have 3, as many as the shipped rigs read). The handshake
    (HELLO, CONFIGURE, CONFIGURE_OUTPUT) is one-off and not counted.
    """
    channels = board_channels(rig, device).values()
    n_outputs = slots_used(channels, "output")
    n_encoders = slots_used(channels, "encoder") if n_encoders is None else n_encoders
    poll_hz, poll_key = polled_rate(rig, device)
    sample = codec.Sample(t_us=0, counts=(0,) * n_encoders, status=0, last_command_seq=0, rx_errors=0)
    counters = f"{n_encoders} encoder{'' if n_encoders == 1 else 's'}"
    board = [SerialStream(poll_hz, len(codec.encode(sample, 0)), f"SAMPLE frames ({counters})", poll_key)]
    host = [SerialStream(poll_hz, len(codec.encode(codec.RequestSample(), 0)), "REQUEST_SAMPLE frames", poll_key)]
    if n_outputs:
        command = codec.Command(values=(0,) * n_outputs)
        host.append(SerialStream(rig.rate_hz, len(codec.encode(command, 0)), f"COMMAND frames ({n_outputs} outputs)", "rate_hz"))
    return board, host


WATCHDOG_PERIODS = 2  # the board watchdog must outlast this many loop periods (a command per period, one may be late)


def exports(rig: Any, device: str) -> list[ChannelSpec]:
    """Encoders as sensor channels, outputs as command channels with their safe values.

    The board's command watchdog must outlast ``WATCHDOG_PERIODS`` loop periods
    of a rig whose outputs it drives: otherwise it expires between two commands.
    Each end's frames must fit a serial link (``link_streams``, ``drivers.device.check_serial_duplex``), and the board's
    own ``rate_hz`` may not exceed the loop's (``drivers.device.check_polled_rate``).
    """
    watchdog_ms = rig.devices[device].settings.watchdog_ms
    if any(ch.kind != "encoder" for ch in board_channels(rig, device).values()) and watchdog_ms <= WATCHDOG_PERIODS * 1000.0 / rig.rate_hz:
        raise ConfigError(f"devices.{device}.watchdog_ms", f"{watchdog_ms} ms does not outlast {WATCHDOG_PERIODS} loop periods "
                                                           f"({WATCHDOG_PERIODS * 1000.0 / rig.rate_hz:g} ms at {rig.rate_hz:g} Hz): "
                                                           "the board would go safe between commands")
    check_polled_rate(rig, device, "REQUEST_SAMPLE")
    check_serial_duplex(rig, device, link_streams(rig, device))
    specs = []
    for name, ch in board_channels(rig, device).items():
        if ch.kind == "encoder":
            specs.append(ChannelSpec(name, "sensor", "rad", description=f"encoder slot {ch.index[0]}, {ch.counts_per_rev} counts/rev"))
        else:
            specs.append(ChannelSpec(name, "command", ch.unit_name, safe=ch.safe_value(), description=f"{ch.kind} output {ch.index}"))
    return specs
