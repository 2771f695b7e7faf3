"""Sans-IO DroneCAN (UAVCAN v0) codec of the ESC messages: RawCommand, esc.Status and NodeStatus ⇄ CAN frames.

No I/O happens here. Serialization is the ``dronecan`` package's own: the DSDL
types it ships, ``dronecan.transport.Transfer(payload=…)`` to serialize a
message and ``Transfer.from_frames`` to deserialize a reassembled transfer. The
transport layer around it — frames, tail bytes, the transfer CRC — is this
module's (below), with the CRC from ``binascii.crc_hqx`` (CRC-16/CCITT-FALSE in
C, the same function as dronecan's pure-Python ``crc16_from_bytes``, which cost
a third of a Status decode). ``Publisher`` turns
messages into frames with the sender's transfer ids; ``Decoder.feed(frames)``
turns received frames into events — ``Received`` (a complete transfer) or one
``FrameError`` per malformed transfer, with a counter in ``DecoderStats`` —
and never raises. Frames reach it one transfer's worth at a time or in any
batches, interleaved between nodes; the events are the same.

Wire format (UAVCAN v0 "CAN bus transport layer"; DEVICES.md): 29-bit id =
priority << 24 | data type id << 8 | source node id for a message broadcast
(priority 20 for node broadcasts); the last data byte of a frame is the tail:
start 0x80 | end 0x40 | toggle 0x20 | transfer id (5 bits, +1 per transfer of a
type from a sender). A payload longer than 7 bytes spans frames (toggle 0, 1,
0, … starting at 0) and is preceded by a CRC-16/CCITT seeded with the data
type's signature CRC.

Why the decoder reassembles frames itself instead of through
``dronecan.transport.TransferManager``: that one silently drops a continuation
frame without a start and ``from_frames`` reports every fault as one
``TransferError``; here each fault is typed (bad frame, bad tail sequence,
toggle, CRC, unknown type, payload) and counted. Reassembly state is kept per
CAN id (priority, type and source), as the spec keeps it per type and sender;
a new start frame abandons an unfinished transfer of the same id. Standard
(11-bit) frames are not DroneCAN — a CANopen encoder may share the bus — and are
ignored without counting; service transfers, anonymous frames and data types
other than the three are ``unknown_type``.
"""

from __future__ import annotations

import binascii
import functools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import can
import dronecan
from dronecan import transport
from dronecan.dsdl import CompoundType

PRIORITY = 20  # node broadcasts (DEVICES.md)
MAX_ESCS = 20  # RawCommand.cmd is int14[<=20]; Status.esc_index is uint5
CMD_MIN, CMD_MAX = -8192, 8191
HEALTH_OK, HEALTH_WARNING, HEALTH_ERROR, HEALTH_CRITICAL = 0, 1, 2, 3
MODE_OPERATIONAL, MODE_INITIALIZATION, MODE_MAINTENANCE, MODE_SOFTWARE_UPDATE, MODE_OFFLINE = 0, 1, 2, 3, 7
OFFLINE_TIMEOUT_S = 3.0  # NodeStatus.OFFLINE_TIMEOUT_MS: a node silent this long is offline
FRAME_PAYLOAD = 7  # data bytes per classic CAN frame besides the tail byte

START, END, TOGGLE, TID_MASK = 0x80, 0x40, 0x20, 0x1F


class FieldRangeError(ValueError):
    """A message field was given a value its DSDL field cannot carry (the caller's mistake); ``field`` names it."""

    def __init__(self, name: str, detail: str) -> None:
        super().__init__(detail)
        self.field = name


def _fit(owner: object, name: str, value: int, low: int, high: int) -> None:
    if not isinstance(value, int) or not low <= value <= high:
        label = f"{type(owner).__name__}.{name}"
        raise FieldRangeError(label, f"{label} = {value!r} outside [{low}, {high}]")


@dataclass(frozen=True)
class RawCommand:
    """``uavcan.equipment.esc.RawCommand`` (1030): ``cmd[i]`` for ESC index i, −8192…8191 (0 stop, 8191 full)."""

    DTID: ClassVar[int] = 1030
    cmd: tuple[int, ...]

    def __post_init__(self) -> None:
        if len(self.cmd) > MAX_ESCS:
            raise FieldRangeError("RawCommand.cmd", f"RawCommand carries at most {MAX_ESCS} ESCs, got {len(self.cmd)}")
        for i, value in enumerate(self.cmd):
            _fit(self, f"cmd[{i}]", value, CMD_MIN, CMD_MAX)


@dataclass(frozen=True)
class EscStatus:
    """``uavcan.equipment.esc.Status`` (1034): one ESC's telemetry [V, A, K, rpm, %]; unknown floats are NaN."""

    DTID: ClassVar[int] = 1034
    error_count: int
    voltage_v: float
    current_a: float
    temperature_k: float
    rpm: int
    power_rating_pct: int
    esc_index: int

    def __post_init__(self) -> None:
        _fit(self, "error_count", self.error_count, 0, 0xFFFFFFFF)
        _fit(self, "rpm", self.rpm, -(1 << 17), (1 << 17) - 1)
        _fit(self, "power_rating_pct", self.power_rating_pct, 0, 127)
        _fit(self, "esc_index", self.esc_index, 0, 31)


@dataclass(frozen=True)
class NodeStatus:
    """``uavcan.protocol.NodeStatus`` (341): uptime [s], health (``HEALTH_*``), mode (``MODE_*``), vendor code."""

    DTID: ClassVar[int] = 341
    uptime_s: int
    health: int = HEALTH_OK
    mode: int = MODE_OPERATIONAL
    sub_mode: int = 0
    vendor_status: int = 0

    def __post_init__(self) -> None:
        _fit(self, "uptime_s", self.uptime_s, 0, 0xFFFFFFFF)
        _fit(self, "health", self.health, 0, 3)
        _fit(self, "mode", self.mode, 0, 7)
        _fit(self, "sub_mode", self.sub_mode, 0, 7)
        _fit(self, "vendor_status", self.vendor_status, 0, 0xFFFF)


Message = RawCommand | EscStatus | NodeStatus

# our class → {our field: its DSDL field} (the DSDL type is the one of the class's DTID)
_FIELDS: dict[type, dict[str, str]] = {
    RawCommand: {"cmd": "cmd"},
    EscStatus: {"error_count": "error_count", "voltage_v": "voltage", "current_a": "current", "temperature_k": "temperature",
                "rpm": "rpm", "power_rating_pct": "power_rating_pct", "esc_index": "esc_index"},
    NodeStatus: {"uptime_s": "uptime_sec", "health": "health", "mode": "mode", "sub_mode": "sub_mode",
                 "vendor_status": "vendor_specific_status_code"},
}
_BY_DTID: dict[int, type] = {cls.DTID: cls for cls in _FIELDS}


def _datatype(cls: type) -> CompoundType:
    return dronecan.DATATYPES[(cls.DTID, CompoundType.KIND_MESSAGE)]


def _to_dsdl(message: Message) -> object:
    values = {theirs: list(v) if isinstance(v := getattr(message, ours), tuple) else v for ours, theirs in _FIELDS[type(message)].items()}
    return _datatype(type(message))(**values)


def _from_dsdl(cls: type, payload: object) -> Message:
    values = {}
    for ours, theirs in _FIELDS[cls].items():
        value = getattr(payload, theirs)
        values[ours] = tuple(int(v) for v in value) if ours == "cmd" else value
    return cls(**values)


def can_id(dtid: int, source_node_id: int, priority: int = PRIORITY) -> int:
    """The 29-bit id of a message broadcast of type ``dtid`` from node ``source_node_id``."""
    return (priority & 0x1F) << 24 | dtid << 8 | source_node_id


def encode(message: Message, source_node_id: int, transfer_id: int, priority: int = PRIORITY) -> list[can.Message]:
    """The frames of one broadcast of ``message`` (``FieldRangeError`` for ids the wire cannot carry)."""
    _fit(message, "source_node_id", source_node_id, 1, 127)
    _fit(message, "transfer_id", transfer_id, 0, 31)
    _fit(message, "priority", priority, 0, 31)
    payload = transport.Transfer(payload=_to_dsdl(message)).payload or b""  # dronecan's serialization
    if len(payload) > FRAME_PAYLOAD:  # a multi-frame transfer starts with its CRC (little-endian)
        payload = transfer_crc(type(message), payload).to_bytes(2, "little") + payload
    cid = can_id(message.DTID, source_node_id, priority)
    chunks = [payload[i:i + FRAME_PAYLOAD] for i in range(0, len(payload), FRAME_PAYLOAD)] or [b""]
    last = len(chunks) - 1
    return [can.Message(arbitration_id=cid, is_extended_id=True,
                        data=chunk + bytes([(START if k == 0 else 0) | (END if k == last else 0) | (TOGGLE if k % 2 else 0) | transfer_id]))
            for k, chunk in enumerate(chunks)]


def transfer_crc(cls: type, payload: bytes) -> int:
    """The transfer CRC of a multi-frame ``payload`` of message class ``cls``: CRC-16/CCITT-FALSE seeded with its
    data type's signature CRC."""
    return binascii.crc_hqx(payload, _datatype(cls).base_crc)


class Publisher:
    """One node's broadcasts: ``frames(message)`` with the transfer id of its type, then the id advances (mod 32)."""

    def __init__(self, node_id: int, priority: int = PRIORITY) -> None:
        self.node_id = node_id
        self.priority = priority
        self._next: dict[int, int] = {}

    def frames(self, message: Message) -> list[can.Message]:
        """The frames of ``message`` from this node."""
        tid = self._next.get(message.DTID, 0)
        frames = encode(message, self.node_id, tid, self.priority)
        self._next[message.DTID] = (tid + 1) & TID_MASK
        return frames


# -- decoding -----------------------------------------------------------------------------
ErrorKind = Literal["bad_frame", "bad_tail", "toggle", "crc", "unknown_type", "payload"]


@dataclass(frozen=True)
class Received:
    """A complete, valid transfer: the message, its sender, transfer id (0–31) and priority."""

    message: Message
    source_node_id: int
    transfer_id: int
    priority: int


@dataclass(frozen=True)
class FrameError:
    """One malformed frame or transfer (the peer's fault): ``kind``, the CAN id it came on, what was wrong."""

    kind: ErrorKind
    can_id: int
    detail: str


Event = Received | FrameError


@dataclass
class DecoderStats:
    """Counters since the decoder was made: complete transfers, errors by kind, transfer-id jumps."""

    transfers: int = 0
    bad_frame: int = 0
    bad_tail: int = 0
    toggle: int = 0
    crc: int = 0
    unknown_type: int = 0
    payload: int = 0
    out_of_order: int = 0

    @property
    def parse_errors(self) -> int:
        """Malformed frames and transfers other than CRC mismatches (unknown types are not errors of the peer)."""
        return self.bad_frame + self.bad_tail + self.toggle + self.payload


@dataclass
class _Partial:
    """A multi-frame transfer being reassembled; ``failed`` swallows its remaining frames after an error."""

    transfer_id: int
    parts: list[bytes] = field(default_factory=list)
    failed: bool = False


def _max_payload(cls: type) -> int:
    return math.ceil(_datatype(cls).get_max_bitlen() / 8)


@functools.cache
def _fixed_payload(cls: type) -> int | None:
    """The payload size [bytes] of every ``cls`` message when its DSDL type has one size (Status, NodeStatus), else None."""
    datatype = _datatype(cls)
    return _max_payload(cls) if datatype.get_min_bitlen() == datatype.get_max_bitlen() else None


class Decoder:
    """Frames → events (see module docstring); ``stats`` counts them."""

    def __init__(self) -> None:
        self.stats = DecoderStats()
        self._partial: dict[int, _Partial] = {}
        self._last_tid: dict[tuple[int, int], int] = {}

    def feed(self, frames: Iterable[can.Message]) -> list[Event]:
        """The events completed by ``frames`` (received in this order)."""
        events: list[Event] = []
        for frame in frames:
            if frame.is_extended_id and not frame.is_remote_frame and not frame.is_error_frame:
                self._frame(frame.arbitration_id, bytes(frame.data), events)
        return events

    def _error(self, events: list[Event], kind: ErrorKind, can_id: int, detail: str) -> None:
        setattr(self.stats, kind, getattr(self.stats, kind) + 1)
        events.append(FrameError(kind, can_id, detail))

    def _frame(self, cid: int, data: bytes, events: list[Event]) -> None:
        if not 1 <= len(data) <= 8:
            self._error(events, "bad_frame", cid, f"{len(data)} data bytes (a classic frame has a tail byte and at most 7 more)")
            return
        tail = data[-1]
        tid, start, end, toggle = tail & TID_MASK, bool(tail & START), bool(tail & END), bool(tail & TOGGLE)
        dtid, source, service = (cid >> 8) & 0xFFFF, cid & 0x7F, bool(cid & 0x80)
        known = not service and source != 0 and dtid in _BY_DTID
        if not start:
            self._continue(cid, data, tid, end, toggle, known, events)
            return
        abandoned = self._partial.pop(cid, None)
        if abandoned is not None and not abandoned.failed:
            self._error(events, "bad_tail", cid, "new transfer started before the previous one ended")
        if not known:
            kind = "service" if service else "anonymous" if source == 0 else "data type"
            self._error(events, "unknown_type", cid, f"{kind} {dtid} is not one this decoder knows")
        elif toggle:
            self._error(events, "toggle", cid, "first frame of a transfer has its toggle bit set")
        elif end:
            self._complete(cid, tid, [data], events)
        else:
            self._partial[cid] = _Partial(tid, [data])

    def _continue(self, cid: int, data: bytes, tid: int, end: bool, toggle: bool, known: bool, events: list[Event]) -> None:
        partial = self._partial.get(cid)
        if partial is None:
            if known:  # frames of an unknown type were counted once, at their start
                self._error(events, "bad_tail", cid, "continuation frame without a start frame")
            return
        if end:
            del self._partial[cid]
        if partial.failed:
            return
        if tid != partial.transfer_id:
            partial.failed = True
            self._error(events, "bad_tail", cid, f"transfer id {tid} in the middle of transfer {partial.transfer_id}")
        elif toggle != (len(partial.parts) % 2 == 1):
            partial.failed = True
            self._error(events, "toggle", cid, f"toggle bit wrong on frame {len(partial.parts)}")
        else:
            partial.parts.append(data)
            if sum(len(p) - 1 for p in partial.parts) > 2 + _max_payload(_BY_DTID[(cid >> 8) & 0xFFFF]):
                partial.failed = True
                self._error(events, "bad_tail", cid, "transfer longer than its data type allows")
            elif end:
                self._complete(cid, tid, partial.parts, events)

    def _complete(self, cid: int, tid: int, parts: list[bytes], events: list[Event]) -> None:
        cls = _BY_DTID[(cid >> 8) & 0xFFFF]
        datatype = _datatype(cls)
        payload = b"".join(p[:-1] for p in parts)
        if len(parts) > 1:
            crc, payload = int.from_bytes(payload[:2], "little"), payload[2:]
            if transfer_crc(cls, payload) != crc:
                self._error(events, "crc", cid, f"transfer CRC 0x{crc:04x} does not match its payload")
                return
        decoded = transport.Transfer()
        try:  # the checked payload as one frame: dronecan deserializes it, with no tail sequence or CRC left to check
            decoded.from_frames([transport.Frame(cid, payload + bytes([START | END | tid]))])
            message = _from_dsdl(cls, decoded.payload)
        except (transport.TransferError, ValueError, IndexError) as exc:
            self._error(events, "payload", cid, f"{datatype.full_name}: {exc}")
            return
        canonical = _fixed_payload(cls)
        if canonical is None:  # a variable-size type: the size of these values re-encoded
            canonical = len(transport.Transfer(payload=decoded.payload).payload or b"")
        if len(payload) != canonical:  # the bytes beyond the message (or a partial command) are not a valid encoding
            self._error(events, "payload", cid, f"{datatype.full_name} of these values is {canonical} bytes, got {len(payload)}")
            return
        self._received(cid, tid, message, events)

    def _received(self, cid: int, tid: int, message: Message, events: list[Event]) -> None:
        source = cid & 0x7F
        key = (source, message.DTID)
        last = self._last_tid.get(key)
        if last is not None and tid != (last + 1) & TID_MASK:
            self.stats.out_of_order += 1
        self._last_tid[key] = tid
        self.stats.transfers += 1
        events.append(Received(message, source, tid, cid >> 24 & 0x1F))
