"""Device side of the Razor AHRS firmware v1.4.2 (sans-IO): its commands, the bytes it prints, its state.

Commands: ``encode_command`` builds the bytes a host sends; ``CommandDecoder``
parses host bytes exactly as the firmware's ``loop()`` does (Razor_AHRS.ino):
bytes other than ``#`` are skipped; ``#`` takes the next byte as the command,
whatever it is, and a command reads its parameter bytes blindly, so ``##o1`` or
``#o#o1`` do not switch streaming on. Commands need no newline and may be
concatenated (``#ob#o1#oe0#s01``). The firmware ignores unknown commands
silently; here they are ``ParseError("unknown_command")``; ``#C``/``#D``
(Bluetooth-module builds only) are unknown.

Output: ``encode_*`` give exactly the bytes the firmware prints (formats and
the float rounding rule: ``drivers.razor.codec``). ``RazorFirmwareState``
applies commands to the firmware's output state, for the device emulator.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Literal

from drivers.razor.codec import DEFAULT_MODE, EOL, SYNCH_PREFIX, Encoding, Format, OutputMode, ParseError, Vec3

_F32 = struct.Struct("<f")
_VEC = struct.Struct("<3f")
_OVF = 4294967040.0  # Print::printFloat prints "ovf" beyond this magnitude


# -- output (what the firmware prints) ----------------------------------------------


def to_float32(x: float) -> float:
    """``x`` rounded to float32 (± inf beyond its range), as the firmware holds it."""
    try:
        return _F32.unpack(_F32.pack(x))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


_ROUNDING = to_float32(0.005)  # printFloat's 0.5 / 10 / 10, computed in float32


def format_arduino_float(x: float) -> str:
    """``x`` as ``Serial.print(x)`` prints it: AVR Arduino ``Print::printFloat(x, 2)``, float32 arithmetic."""
    x = to_float32(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf"
    if abs(x) > _OVF:
        return "ovf"
    sign = "-" if x < 0.0 else ""
    x = to_float32(abs(x) + _ROUNDING)
    int_part = int(x)
    remainder = to_float32(x - int_part)
    digits = []
    for _ in range(2):
        remainder = to_float32(remainder * 10.0)
        digit = int(remainder)
        digits.append(str(digit))
        remainder = to_float32(remainder - digit)
    return f"{sign}{int_part}.{''.join(digits)}"


def _text(values: tuple[float, ...]) -> bytes:
    return ",".join(format_arduino_float(v) for v in values).encode("ascii")


def encode_angles(yaw_deg: float, pitch_deg: float, roll_deg: float, encoding: Encoding = "text") -> bytes:
    """One angles frame [deg]: ``#YPR=…\\r\\n`` or 12 bytes of float32."""
    if encoding == "binary":
        return _VEC.pack(*map(to_float32, (yaw_deg, pitch_deg, roll_deg)))
    return b"#YPR=" + _text((yaw_deg, pitch_deg, roll_deg)) + EOL


def encode_sensors(
    accel: Vec3, mag: Vec3, gyro: Vec3, which: Literal["raw", "calibrated"], encoding: Encoding = "text"
) -> bytes:
    """One sensor frame in firmware units: three ``#A-R=``/``#M-R=``/``#G-R=`` lines (``C`` if calibrated) or 36 bytes.

    For ``sensors_both`` the firmware prints the raw frame, then the calibrated one.
    """
    if encoding == "binary":
        return b"".join(_VEC.pack(*map(to_float32, v)) for v in (accel, mag, gyro))
    letter = b"C" if which == "calibrated" else b"R"
    return b"".join(b"#" + s + b"-" + letter + b"=" + _text(v) + EOL for s, v in zip((b"A", b"M", b"G"), (accel, mag, gyro)))


def encode_synch(token: bytes) -> bytes:
    """The reply to ``#s<token>``: ``#SYNCH<token>\\r\\n`` (token: exactly 2 bytes)."""
    if len(token) != 2:
        raise ValueError(f"synch token must be 2 bytes, got {token!r}")
    return SYNCH_PREFIX + token + EOL


def encode_error(text: str) -> bytes:
    """An error line ``!ERR: <text>\\r\\n`` (the firmware's texts: ``reading accelerometer`` etc.)."""
    return b"!ERR: " + text.encode("ascii") + EOL


def encode_error_counts(accel: int, mag: int, gyro: int) -> bytes:
    """The reply to ``#oec``: ``#AMG-ERR:<accel>,<mag>,<gyro>\\r\\n``."""
    return f"#AMG-ERR:{accel},{mag},{gyro}".encode("ascii") + EOL


# -- commands (host → firmware) ---------------------------------------------------


@dataclass(frozen=True)
class SetStreaming:
    """``#o1`` / ``#o0``: continuous output every 20 ms on / off."""

    on: bool


@dataclass(frozen=True)
class SetOutputMode:
    """``#ot``, ``#ob``, ``#os<r|c|b><t|b>``; None = left unchanged.

    The firmware applies the two letters of ``#os<v><f>`` independently, so
    ``#osxt`` sets only the encoding; ``encode_command`` needs both fields.
    """

    format: Format | None
    encoding: Encoding | None


@dataclass(frozen=True)
class SetErrorOutput:
    """``#oe1`` / ``#oe0``: print ``!ERR:`` lines on failed sensor reads, or not."""

    on: bool


@dataclass(frozen=True)
class RequestErrorCounts:
    """``#oec``: reply ``#AMG-ERR:<accel>,<mag>,<gyro>`` at once."""


@dataclass(frozen=True)
class RequestFrame:
    """``#f``: output one frame in the next 20 ms slot (useful with streaming off)."""


@dataclass(frozen=True)
class RequestSynch:
    """``#s<token>``: reply ``#SYNCH<token>\\r\\n`` at once; ``token`` is 2 arbitrary bytes."""

    token: bytes

    def __post_init__(self) -> None:
        encode_synch(self.token)  # validates the token


@dataclass(frozen=True)
class EnterCalibration:
    """``#oc``: print sensor min/max calibration text instead of data (not modelled further)."""


@dataclass(frozen=True)
class CalibrateNextSensor:
    """``#on``: in calibration output, go on to the next sensor (accel → mag → gyro → accel)."""


Command = (
    SetStreaming
    | SetOutputMode
    | SetErrorOutput
    | RequestErrorCounts
    | RequestFrame
    | RequestSynch
    | EnterCalibration
    | CalibrateNextSensor
)

_SENSOR_LETTER: dict[str, bytes] = {"sensors_raw": b"r", "sensors_calibrated": b"c", "sensors_both": b"b"}
_ENCODING_LETTER: dict[str, bytes] = {"text": b"t", "binary": b"b"}
_FORMAT_OF = {letter[0]: fmt for fmt, letter in _SENSOR_LETTER.items()}
_ENCODING_OF = {letter[0]: enc for enc, letter in _ENCODING_LETTER.items()}
_OUTPUT_COMMANDS: dict[bytes, Command] = {
    b"0": SetStreaming(False),
    b"1": SetStreaming(True),
    b"t": SetOutputMode("angles", "text"),
    b"b": SetOutputMode("angles", "binary"),
    b"c": EnterCalibration(),
    b"n": CalibrateNextSensor(),
}
_ERROR_COMMANDS: dict[bytes, Command] = {b"0": SetErrorOutput(False), b"1": SetErrorOutput(True), b"c": RequestErrorCounts()}


def _encode_one(command: Command) -> bytes:
    match command:
        case SetStreaming(on=on):
            return b"#o1" if on else b"#o0"
        case SetErrorOutput(on=on):
            return b"#oe1" if on else b"#oe0"
        case SetOutputMode(format=fmt, encoding=enc) if fmt is not None and enc is not None:
            OutputMode(fmt, enc)  # validates
            prefix = b"#o" if fmt == "angles" else b"#os" + _SENSOR_LETTER[fmt]
            return prefix + _ENCODING_LETTER[enc]
        case RequestErrorCounts():
            return b"#oec"
        case RequestFrame():
            return b"#f"
        case RequestSynch(token=token):
            return b"#s" + token
        case EnterCalibration():
            return b"#oc"
        case CalibrateNextSensor():
            return b"#on"
    raise ValueError(f"cannot encode {command!r}")


def encode_command(*commands: Command) -> bytes:
    """The bytes that send ``commands`` in order (raises ValueError on an incomplete SetOutputMode)."""
    return b"".join(_encode_one(c) for c in commands)


@dataclass
class CommandStats:
    """Counters of a command decoder; ``errors`` maps a ParseError kind to its count."""

    commands: int = 0
    skipped_bytes: int = 0
    errors: dict[str, int] = field(default_factory=dict)

    @property
    def parse_errors(self) -> int:
        """All ParseError events."""
        return sum(self.errors.values())


class CommandDecoder:
    """Host bytes → commands, consumed byte for byte as the firmware does (any chunking)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = CommandStats()

    def receive_data(self, data: bytes) -> None:
        """Append received bytes."""
        self._buf += data

    def next_event(self) -> Command | ParseError | None:
        """The next command or unknown-command error, or None when more bytes are needed."""
        buf = self._buf
        start = buf.find(b"#")
        skip = len(buf) if start < 0 else start
        self.stats.skipped_bytes += skip
        del buf[:skip]
        result = self._parse(bytes(buf[:5]))
        if result is None:
            return None
        size, event = result
        del buf[:size]
        if isinstance(event, ParseError):
            self.stats.errors[event.kind] = self.stats.errors.get(event.kind, 0) + 1
        else:
            self.stats.commands += 1
        return event

    def events(self) -> list[Command | ParseError]:
        """Drain every event currently decodable."""
        out = []
        while (event := self.next_event()) is not None:
            out.append(event)
        return out

    @staticmethod
    def _parse(head: bytes) -> tuple[int, Command | ParseError] | None:
        """(bytes consumed, event) for the command at the start of ``head``, None if incomplete."""
        if len(head) < 2:
            return None
        command = head[1:2]
        if command == b"f":
            return 2, RequestFrame()
        if command == b"s":
            return None if len(head) < 4 else (4, RequestSynch(head[2:4]))
        if command != b"o":
            return 2, ParseError("unknown_command", repr(head[:2]))
        if len(head) < 3:
            return None
        param = head[2:3]
        if param in _OUTPUT_COMMANDS:
            return 3, _OUTPUT_COMMANDS[param]
        if param == b"e":
            if len(head) < 4:
                return None
            return 4, _ERROR_COMMANDS.get(head[3:4], ParseError("unknown_command", repr(head[:4])))
        if param == b"s":
            if len(head) < 5:
                return None
            fmt, enc = _FORMAT_OF.get(head[3]), _ENCODING_OF.get(head[4])
            if fmt is None and enc is None:
                return 5, ParseError("unknown_command", repr(head[:5]))
            return 5, SetOutputMode(fmt, enc)
        return 3, ParseError("unknown_command", repr(head[:3]))


@dataclass
class RazorFirmwareState:
    """The firmware's output state, from its start-up defaults, driven by host bytes (sans-IO).

    ``receive_data`` parses and applies commands; replies that the firmware
    prints at once (synch, error counts) wait in ``data_to_send()``. At each
    20-ms output slot the emulator calls ``output_slot()`` and, if True, prints
    one frame of ``mode`` (nothing defined while ``calibrating``). The read-error
    counters are the emulator's to increment.
    """

    streaming: bool = True
    mode: OutputMode = DEFAULT_MODE
    errors_enabled: bool = False
    calibrating: bool = False
    calibration_sensor: int = 0
    frame_requested: bool = False
    accel_errors: int = 0
    mag_errors: int = 0
    gyro_errors: int = 0
    decoder: CommandDecoder = field(default_factory=CommandDecoder, repr=False, compare=False)
    _out: bytearray = field(default_factory=bytearray, repr=False, compare=False)

    def receive_data(self, data: bytes) -> list[Command | ParseError]:
        """Parse host bytes and apply every complete command; return what was decoded."""
        self.decoder.receive_data(data)
        events = self.decoder.events()
        for event in events:
            if not isinstance(event, ParseError):
                self.apply(event)
        return events

    def apply(self, command: Command) -> None:
        """Apply one command as the firmware does."""
        match command:
            case SetStreaming(on=on):
                self.streaming = on
            case SetOutputMode(format=fmt, encoding=enc):
                if fmt is not None:
                    self.calibrating = False
                self.mode = OutputMode(fmt or self.mode.format, enc or self.mode.encoding)
            case SetErrorOutput(on=on):
                self.errors_enabled = on
            case RequestErrorCounts():
                self._out += encode_error_counts(self.accel_errors, self.mag_errors, self.gyro_errors)
            case RequestFrame():
                self.frame_requested = True
            case RequestSynch(token=token):
                self._out += encode_synch(token)
            case EnterCalibration():
                self.calibrating = True
            case CalibrateNextSensor():
                self.calibration_sensor = (self.calibration_sensor + 1) % 3

    def data_to_send(self) -> bytes:
        """Take the replies printed since the last call."""
        out = bytes(self._out)
        self._out.clear()
        return out

    def output_slot(self) -> bool:
        """One 20-ms output slot passes: True if a frame is printed now (streaming or ``#f``); clears ``#f``."""
        due = self.streaming or self.frame_requested
        self.frame_requested = False
        return due
