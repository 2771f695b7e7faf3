"""Sans-IO codec of the I/O board protocol v2 (PROTOCOL.md), shared by host driver and emulator.

No I/O happens here: ``encode(message, seq) -> bytes`` builds a frame and a
``FrameDecoder`` turns received bytes into events (h11 style:
``receive_data(bytes)`` then ``next_event()`` until it returns ``None``).
Every malformed frame becomes one ``FrameError`` event and a counter in
``DecoderStats``; the decoder never raises on bad bytes, and any chunking of
a stream (byte by byte, one block, anything between) gives the same events.
Building a message whose values do not fit its wire fields raises
``FieldRangeError`` (the caller's mistake, never the peer's).
"""

from __future__ import annotations

import binascii
import operator
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import ClassVar, Literal

SYNC = b"\xa5\x5a"
HEADER = struct.Struct("<BBH")  # type, len, seq
HEADER_END = len(SYNC) + HEADER.size  # offset of the payload in a frame
FRAME_OVERHEAD = HEADER_END + 2  # sync + header + CRC
MAX_PAYLOAD = 64
MAX_ENCODERS = 8
MAX_OUTPUTS = 8
PROTOCOL_VERSION = 2

PWM_MIN_US, PWM_MAX_US = 500, 2500  # pulse widths a board accepts in CONFIGURE_OUTPUT [µs]

STATUS_WATCHDOG = 0x01
STATUS_ENABLED = 0x02
STATUS_ESTOP = 0x04
STATUS_OUTPUT_CLAMPED = 0x08

ACK_OK, ACK_BAD_VALUE, ACK_UNKNOWN_TYPE, ACK_BUSY = 0, 1, 2, 3

CAP_ANALOG, CAP_PWM = 0x01, 0x02  # INFO capability bits of one output
_OUTPUT_INFO = struct.Struct("<BhhH")  # INFO, per output: capabilities, analog_min_mv, analog_max_mv, pwm_frame_hz

_LIMITS = {"u8": (0, 0xFF), "u16": (0, 0xFFFF), "u32": (0, 0xFFFFFFFF), "i16": (-0x8000, 0x7FFF), "i32": (-0x80000000, 0x7FFFFFFF)}
OUTPUT_VALUE_RANGE = _LIMITS["i16"]  # an output's value on the wire (COMMAND values, CONFIGURE_OUTPUT limits and safe) [mV or µs]
# COMMAND and SAMPLE per count of values, compiled once (``struct.pack(f"…")`` formats and looks up its string each call)
_COMMAND = [struct.Struct(f"<BB{n}h") for n in range(MAX_OUTPUTS + 1)]  # flags, n, n values
_VALUES = [struct.Struct(f"<{n}h") for n in range(MAX_OUTPUTS + 1)]
_SAMPLE = [struct.Struct(f"<IB{n}iBHH") for n in range(MAX_ENCODERS + 1)]  # t_us, n, n counts, status, last seq, rx errors


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of ``data``."""
    return binascii.crc_hqx(data, 0xFFFF)


class OutputKind(IntEnum):
    """What a board output produces; its unit is the unit of every value it is given."""

    ANALOG = 0  # voltage [mV]
    PWM = 1  # pulse width [µs]


_KINDS = frozenset(OutputKind)


class FieldRangeError(ValueError):
    """A message field was given a value its wire field cannot carry; ``field`` names it (e.g. ``Sample.counts[3]``)."""

    def __init__(self, name: str, detail: str) -> None:
        super().__init__(detail)
        self.field = name


class PayloadError(ValueError):
    """A received frame's payload does not fit its message type (the peer's fault)."""


def _fit(owner: object, name: str, value: object, ctype: str) -> None:
    """Raise ``FieldRangeError`` unless ``value`` is an integer that fits wire type ``ctype``."""
    low, high = _LIMITS[ctype]
    if type(value) is int and low <= value <= high:  # the common case, without building the label
        return
    label = f"{type(owner).__name__}.{name}"
    try:
        number = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise FieldRangeError(label, f"{label} = {value!r} is not an integer") from None
    if not low <= number <= high:
        raise FieldRangeError(label, f"{label} = {number} does not fit {ctype} [{low}, {high}]")


def _fit_all(owner: object, name: str, values: tuple[object, ...], ctype: str, max_len: int) -> None:
    """``_fit`` every element of ``values`` (at most ``max_len`` of them)."""
    if len(values) > max_len:
        label = f"{type(owner).__name__}.{name}"
        raise FieldRangeError(label, f"{label} has {len(values)} elements, at most {max_len} fit a frame")
    low, high = _LIMITS[ctype]
    if all(type(v) is int for v in values) and (not values or (low <= min(values) and max(values) <= high)):
        return
    for i, value in enumerate(values):
        _fit(owner, f"{name}[{i}]", value, ctype)


def _as_tuple(owner: object, name: str, values: Iterable[object]) -> None:
    """Store a sequence field of a frozen dataclass as a tuple."""
    object.__setattr__(owner, name, tuple(values))


def _exact(name: str, payload: bytes, size: int) -> None:
    """Raise ``PayloadError`` unless ``payload`` has exactly ``size`` bytes."""
    if len(payload) != size:
        raise PayloadError(f"{name} payload must be {size} bytes, got {len(payload)}")


@dataclass(frozen=True, kw_only=True)
class Message:
    """Base of all messages; ``seq`` is filled in by the decoder (0 when building one)."""

    TYPE: ClassVar[int] = 0
    seq: int = field(default=0, compare=False)

    def payload(self) -> bytes:
        """The payload bytes of this message."""
        return b""

    @classmethod
    def unchecked(cls, **fields: object) -> "Message":
        """A message of every field (``seq`` included), each already known to fit its wire field — just unpacked from a
        frame, or computed within it (masked, wrapped) by an emulator — so the range checks are skipped; sequence
        fields must be tuples. A frozen dataclass's own ``__init__`` costs about 1 µs a message besides its checks."""
        message = object.__new__(cls)
        message.__dict__.update(fields)
        return message

    @classmethod
    def parse(cls, payload: bytes, seq: int) -> "Message":
        """Decode a payload (raises ``PayloadError`` when it does not fit)."""
        if payload:
            raise PayloadError(f"{cls.__name__} takes no payload, got {len(payload)} bytes")
        return cls.unchecked(seq=seq)


# -- host → board -------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class RequestSample(Message):
    """Ask for one SAMPLE (answered with the same seq)."""

    TYPE: ClassVar[int] = 0x01


@dataclass(frozen=True, kw_only=True)
class Command(Message):
    """Set outputs 0 … len(values)−1, each in its configured unit (mV or µs); ``enable`` arms them.

    Outputs not named (and every output when ``enable`` is false) go to their safe value.
    """

    TYPE: ClassVar[int] = 0x02
    values: tuple[int, ...]
    enable: bool = True

    def __post_init__(self) -> None:
        _as_tuple(self, "values", self.values)
        _fit_all(self, "values", self.values, "i16", MAX_OUTPUTS)

    def payload(self) -> bytes:
        n = len(self.values)
        return _COMMAND[n].pack(1 if self.enable else 0, n, *self.values)

    @classmethod
    def parse(cls, payload: bytes, seq: int) -> "Command":
        if len(payload) < 2:
            raise PayloadError("COMMAND payload shorter than 2 bytes")
        flags, n = payload[0], payload[1]
        if n > MAX_OUTPUTS or len(payload) != 2 + 2 * n:
            raise PayloadError(f"COMMAND with n={n} outputs has {len(payload)} payload bytes")
        return cls.unchecked(values=_VALUES[n].unpack_from(payload, 2), enable=bool(flags & 1), seq=seq)


@dataclass(frozen=True, kw_only=True)
class Configure(Message):
    """Set the board's command watchdog [ms] (the board accepts 10–60000)."""

    TYPE: ClassVar[int] = 0x03
    watchdog_ms: int
    _FMT: ClassVar[struct.Struct] = struct.Struct("<H")

    def __post_init__(self) -> None:
        _fit(self, "watchdog_ms", self.watchdog_ms, "u16")

    def payload(self) -> bytes:
        return self._FMT.pack(self.watchdog_ms)

    @classmethod
    def parse(cls, payload: bytes, seq: int) -> "Configure":
        _exact("CONFIGURE", payload, cls._FMT.size)
        return cls(watchdog_ms=cls._FMT.unpack(payload)[0], seq=seq)


@dataclass(frozen=True, kw_only=True)
class Hello(Message):
    """Ask the board who it is (answered with INFO); the board then returns to its power-up state."""

    TYPE: ClassVar[int] = 0x04


@dataclass(frozen=True, kw_only=True)
class ConfigureOutput(Message):
    """Give output ``index`` a kind and its ``minimum``, ``maximum`` and ``safe`` values [mV or µs, per kind].

    Only field widths are checked here; whether the board accepts the values
    is ``Info.check_output``'s (and the board's) business.
    """

    TYPE: ClassVar[int] = 0x05
    index: int
    kind: OutputKind
    minimum: int
    maximum: int
    safe: int
    _FMT: ClassVar[struct.Struct] = struct.Struct("<BBhhh")

    def __post_init__(self) -> None:
        _fit(self, "index", self.index, "u8")
        try:
            object.__setattr__(self, "kind", OutputKind(self.kind))
        except ValueError:
            raise FieldRangeError("ConfigureOutput.kind", f"ConfigureOutput.kind = {self.kind!r} is not an OutputKind") from None
        for name in ("minimum", "maximum", "safe"):
            _fit(self, name, getattr(self, name), "i16")

    def payload(self) -> bytes:
        return self._FMT.pack(self.index, self.kind, self.minimum, self.maximum, self.safe)

    @classmethod
    def parse(cls, payload: bytes, seq: int) -> "ConfigureOutput":
        _exact("CONFIGURE_OUTPUT", payload, cls._FMT.size)
        index, kind, minimum, maximum, safe = cls._FMT.unpack(payload)
        if kind not in _KINDS:
            raise PayloadError(f"CONFIGURE_OUTPUT kind {kind} is neither 0 (analog) nor 1 (PWM)")
        return cls(index=index, kind=OutputKind(kind), minimum=minimum, maximum=maximum, safe=safe, seq=seq)


# -- board → host -------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Sample(Message):
    """Encoder ``counts`` (one per board counter, i32, wrapping) latched at board time ``t_us`` [µs, wraps at 2³²]."""

    TYPE: ClassVar[int] = 0x81
    t_us: int
    counts: tuple[int, ...]
    status: int
    last_command_seq: int
    rx_errors: int
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<IB")
    _TAIL: ClassVar[struct.Struct] = struct.Struct("<BHH")

    def __post_init__(self) -> None:
        _as_tuple(self, "counts", self.counts)
        _fit(self, "t_us", self.t_us, "u32")
        _fit_all(self, "counts", self.counts, "i32", MAX_ENCODERS)
        _fit(self, "status", self.status, "u8")
        _fit(self, "last_command_seq", self.last_command_seq, "u16")
        _fit(self, "rx_errors", self.rx_errors, "u16")

    def payload(self) -> bytes:
        n = len(self.counts)
        return _SAMPLE[n].pack(self.t_us, n, *self.counts, self.status, self.last_command_seq, self.rx_errors)

    @classmethod
    def parse(cls, payload: bytes, seq: int) -> "Sample":
        if len(payload) < cls._HEAD.size:
            raise PayloadError(f"SAMPLE payload shorter than {cls._HEAD.size} bytes")
        t_us, n = cls._HEAD.unpack_from(payload)
        size = cls._HEAD.size + 4 * n + cls._TAIL.size
        if n > MAX_ENCODERS or len(payload) != size:
            raise PayloadError(f"SAMPLE with n_enc={n} has {len(payload)} payload bytes")
        fields = _SAMPLE[n].unpack(payload)  # t_us, n, the counts, status, last seq, rx errors
        return cls.unchecked(t_us=t_us, counts=fields[2:-3], status=fields[-3], last_command_seq=fields[-2], rx_errors=fields[-1], seq=seq)


@dataclass(frozen=True, kw_only=True)
class Ack(Message):
    """Answer to CONFIGURE and CONFIGURE_OUTPUT: ``code`` 0 OK, 1 bad value, 2 unknown type, 3 busy (outputs enabled)."""

    TYPE: ClassVar[int] = 0x82
    acked_type: int
    code: int
    _FMT: ClassVar[struct.Struct] = struct.Struct("<BB")

    def __post_init__(self) -> None:
        _fit(self, "acked_type", self.acked_type, "u8")
        _fit(self, "code", self.code, "u8")

    def payload(self) -> bytes:
        return self._FMT.pack(self.acked_type, self.code)

    @classmethod
    def parse(cls, payload: bytes, seq: int) -> "Ack":
        _exact("ACK", payload, cls._FMT.size)
        acked, code = cls._FMT.unpack(payload)
        return cls(acked_type=acked, code=code, seq=seq)


@dataclass(frozen=True, kw_only=True)
class OutputInfo:
    """What one board output can do: analog within [``analog_min_mv``, ``analog_max_mv``] [mV], PWM at ``pwm_frame_hz`` [Hz]."""

    analog: bool = False
    pwm: bool = False
    analog_min_mv: int = 0
    analog_max_mv: int = 0
    pwm_frame_hz: int = 0

    def __post_init__(self) -> None:
        _fit(self, "analog_min_mv", self.analog_min_mv, "i16")
        _fit(self, "analog_max_mv", self.analog_max_mv, "i16")
        _fit(self, "pwm_frame_hz", self.pwm_frame_hz, "u16")

    def supports(self, kind: OutputKind) -> bool:
        """Whether this output can be configured as ``kind``."""
        return self.analog if kind is OutputKind.ANALOG else self.pwm

    def pack(self) -> bytes:
        """This output's part of the INFO payload."""
        caps = (CAP_ANALOG if self.analog else 0) | (CAP_PWM if self.pwm else 0)
        return _OUTPUT_INFO.pack(caps, self.analog_min_mv, self.analog_max_mv, self.pwm_frame_hz)

    @classmethod
    def unpack_from(cls, payload: bytes, offset: int) -> "OutputInfo":
        """The output described at ``offset`` of an INFO payload (reserved capability bits ignored)."""
        caps, low, high, frame_hz = _OUTPUT_INFO.unpack_from(payload, offset)
        return cls(analog=bool(caps & CAP_ANALOG), pwm=bool(caps & CAP_PWM), analog_min_mv=low, analog_max_mv=high, pwm_frame_hz=frame_hz)


@dataclass(frozen=True, kw_only=True)
class Info(Message):
    """The board's identity: protocol version, number of encoder counters, and what each output can do."""

    TYPE: ClassVar[int] = 0x84
    protocol_version: int = PROTOCOL_VERSION
    n_encoders: int
    outputs: tuple[OutputInfo, ...]
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<BBB")

    def __post_init__(self) -> None:
        _as_tuple(self, "outputs", self.outputs)
        _fit(self, "protocol_version", self.protocol_version, "u8")
        _fit(self, "n_encoders", self.n_encoders, "u8")
        if self.n_encoders > MAX_ENCODERS:
            raise FieldRangeError("Info.n_encoders", f"Info.n_encoders = {self.n_encoders}, at most {MAX_ENCODERS} fit a SAMPLE")
        if len(self.outputs) > MAX_OUTPUTS:
            raise FieldRangeError("Info.outputs", f"Info.outputs has {len(self.outputs)} elements, at most {MAX_OUTPUTS} fit a COMMAND")

    @property
    def n_outputs(self) -> int:
        """Number of outputs."""
        return len(self.outputs)

    def check_output(self, config: ConfigureOutput) -> str | None:
        """Why the board refuses ``config`` with ACK code 1, or None if it accepts it (PROTOCOL.md, CONFIGURE_OUTPUT)."""
        i = config.index
        if i >= self.n_outputs:
            return f"output {i} does not exist (the board has {self.n_outputs})"
        out = self.outputs[i]
        if not out.supports(config.kind):
            return f"output {i} cannot be {config.kind.name}"
        if config.minimum >= config.maximum:
            return f"output {i}: min {config.minimum} is not below max {config.maximum}"
        if not config.minimum <= config.safe <= config.maximum:
            return f"output {i}: safe {config.safe} outside [{config.minimum}, {config.maximum}]"
        if config.kind is OutputKind.PWM:
            if config.minimum < PWM_MIN_US or config.maximum > PWM_MAX_US:
                return f"output {i}: pulses [{config.minimum}, {config.maximum}] µs outside [{PWM_MIN_US}, {PWM_MAX_US}] µs"
            if config.maximum * out.pwm_frame_hz >= 1_000_000:
                return f"output {i}: a {config.maximum} µs pulse does not end within its {out.pwm_frame_hz} Hz frame"
        elif config.minimum < out.analog_min_mv or config.maximum > out.analog_max_mv:
            return f"output {i}: [{config.minimum}, {config.maximum}] mV outside the board's [{out.analog_min_mv}, {out.analog_max_mv}] mV"
        return None

    def payload(self) -> bytes:
        head = self._HEAD.pack(self.protocol_version, self.n_encoders, self.n_outputs)
        return head + b"".join(out.pack() for out in self.outputs)

    @classmethod
    def parse(cls, payload: bytes, seq: int) -> "Info":
        if len(payload) < cls._HEAD.size:
            raise PayloadError(f"INFO payload shorter than {cls._HEAD.size} bytes")
        version, n_encoders, n_outputs = cls._HEAD.unpack_from(payload)
        step = _OUTPUT_INFO.size
        if n_encoders > MAX_ENCODERS or n_outputs > MAX_OUTPUTS or len(payload) != cls._HEAD.size + step * n_outputs:
            raise PayloadError(f"INFO with {n_encoders} encoders and {n_outputs} outputs has {len(payload)} payload bytes")
        outputs = tuple(OutputInfo.unpack_from(payload, cls._HEAD.size + step * i) for i in range(n_outputs))
        return cls(protocol_version=version, n_encoders=n_encoders, outputs=outputs, seq=seq)


HOST_MESSAGES: dict[int, type[Message]] = {m.TYPE: m for m in (RequestSample, Command, Configure, Hello, ConfigureOutput)}
BOARD_MESSAGES: dict[int, type[Message]] = {m.TYPE: m for m in (Sample, Ack, Info)}


def encode(message: Message, seq: int) -> bytes:
    """One complete frame carrying ``message`` with sequence number ``seq`` (mod 2¹⁶)."""
    payload = message.payload()
    body = HEADER.pack(message.TYPE, len(payload), seq & 0xFFFF) + payload
    return SYNC + body + crc16(body).to_bytes(2, "little")


# -- decoding -------------------------------------------------------------------------

ErrorKind = Literal["crc", "length", "truncated", "unknown_type", "payload"]


@dataclass(frozen=True)
class FrameError:
    """One malformed frame: ``kind`` says what was wrong; the peer sent bad bytes."""

    kind: ErrorKind
    detail: str


@dataclass
class DecoderStats:
    """Counters of a decoder since it was made."""

    frames: int = 0
    crc_errors: int = 0
    length_errors: int = 0
    truncated: int = 0
    unknown_type: int = 0
    payload_errors: int = 0
    skipped_bytes: int = 0

    @property
    def errors(self) -> int:
        """All malformed frames."""
        return self.crc_errors + self.length_errors + self.truncated + self.unknown_type + self.payload_errors


def _crc_ok(buf: bytearray, start: int, end: int) -> bool:
    """Whether the frame in ``buf[start:end]`` carries the CRC of its header and payload."""
    return binascii.crc_hqx(buf[start + 2 : end - 2], 0xFFFF) == buf[end - 2] | (buf[end - 1] << 8)


def _valid_frame_within(buf: bytearray, start: int, limit: int) -> bool:
    """Whether a complete, CRC-valid frame starts at or after ``start`` and ends at or before ``limit``."""
    p = buf.find(SYNC, start, limit)
    while p >= 0 and p + FRAME_OVERHEAD <= limit:
        length = buf[p + 3]
        end = p + FRAME_OVERHEAD + length
        if length <= MAX_PAYLOAD and end <= limit and _crc_ok(buf, p, end):
            return True
        p = buf.find(SYNC, p + 1, limit)
    return False


class FrameDecoder:
    """Byte stream → messages of the types in ``accept`` (``HOST_MESSAGES`` or ``BOARD_MESSAGES``).

    The buffer always starts at the candidate frame (the earliest sync not yet
    rejected); PROTOCOL.md, "Receiving", gives the rules applied to it.
    """

    def __init__(self, accept: dict[int, type[Message]]) -> None:
        self._accept = accept
        self._buf = bytearray()
        self.stats = DecoderStats()

    def receive_data(self, data: bytes) -> None:
        """Append received bytes (any chunking)."""
        self._buf += data

    @property
    def pending_bytes(self) -> int:
        """Bytes held for a frame not yet complete (a candidate, or a trailing ``A5``)."""
        return len(self._buf)

    def next_event(self) -> Message | FrameError | None:
        """The next decoded message or frame error, or None when more bytes are needed."""
        buf = self._buf
        if not buf:
            return None
        start = buf.find(SYNC)
        if start < 0:
            keep = 1 if buf[-1:] == SYNC[:1] else 0
            self.stats.skipped_bytes += len(buf) - keep
            del buf[: len(buf) - keep]
            return None
        if start:
            self.stats.skipped_bytes += start
            del buf[:start]
        if len(buf) < HEADER_END:
            return None
        mtype, length, seq = HEADER.unpack_from(buf, 2)
        if length > MAX_PAYLOAD:
            del buf[:1]
            self.stats.length_errors += 1
            return FrameError("length", f"payload length {length} > {MAX_PAYLOAD}")
        end = FRAME_OVERHEAD + length
        # Only bytes before `end` are looked at, so this is settled before the candidate is complete. (The find
        # first: a frame seldom holds a second sync, and then the call is spared.)
        limit = min(end - 1, len(buf))
        if buf.find(SYNC, 1, limit) >= 0 and _valid_frame_within(buf, 1, limit):
            del buf[:1]
            self.stats.truncated += 1
            return FrameError("truncated", f"frame of type 0x{mtype:02x} and length {length} cut short by a complete frame")
        if len(buf) < end:
            return None
        if not _crc_ok(buf, 0, end):
            del buf[:1]
            self.stats.crc_errors += 1
            return FrameError("crc", f"CRC mismatch in frame of type 0x{mtype:02x}")
        body = bytes(buf[HEADER_END : end - 2])
        del buf[:end]
        cls = self._accept.get(mtype)
        if cls is None:
            self.stats.unknown_type += 1
            return FrameError("unknown_type", f"unexpected message type 0x{mtype:02x}")
        try:
            message = cls.parse(body, seq)
        except PayloadError as exc:
            self.stats.payload_errors += 1
            return FrameError("payload", str(exc))
        self.stats.frames += 1
        return message

    def events(self) -> list[Message | FrameError]:
        """Drain every event currently decodable."""
        out: list[Message | FrameError] = []
        while (event := self.next_event()) is not None:
            out.append(event)
        return out
