"""Sans-IO CANopen codec of one absolute encoder node (CiA 301 services, CiA 406 objects) ⇄ 11-bit CAN frames.

No I/O happens here. The object dictionary is ``encoder.eds`` (loaded with
``canopen.import_od``); PDO payloads and SDO values are encoded and decoded by
its ``ODVariable``s, the TPDO1 layout is read from its 0x1800/0x1A00 entries.
Frame builders return ``can.Message``s; ``HostDecoder`` turns what a node sends
(TPDO1, heartbeat, SDO responses, EMCY) into events for the host and
``NodeDecoder`` what hosts send a node (NMT, SDO requests) into events for its
emulator. Both take frames in any batches and never raise: a malformed frame
is one ``ParseError`` (wrong DLC, a COB-ID of this node that its dictionary
does not use, a value outside the protocol) and a counter in ``DecoderStats``.
Frames of other nodes, extended (29-bit, e.g. DroneCAN) and remote frames are
ignored without counting.

Services used (CiA 301): NMT (COB-ID 0x000, [command, node id or 0 = all]),
heartbeat (0x700 + id, [state]; 0 is the boot-up message), expedited SDO
(requests on 0x600 + id, responses on 0x580 + id, 8 bytes: command, index LE,
sub-index, up to 4 data bytes), EMCY (0x080 + id, [error code LE, error
register, 5 manufacturer bytes]), TPDO1 (0x180 + id by default).
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import can
import canopen
from canopen.objectdictionary import ObjectDictionary, ODVariable

EDS_PATH = Path(__file__).with_name("encoder.eds")

NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_NODE, NMT_RESET_COMMUNICATION = 0x01, 0x02, 0x80, 0x81, 0x82
NMT_COMMANDS = frozenset({NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_NODE, NMT_RESET_COMMUNICATION})
BOOT_UP, STOPPED, OPERATIONAL, PRE_OPERATIONAL = 0x00, 0x04, 0x05, 0x7F
STATE_NAMES = {BOOT_UP: "boot-up", STOPPED: "stopped", OPERATIONAL: "operational", PRE_OPERATIONAL: "pre-operational"}

POSITION, SPEED = 0x6004, 0x6030  # CiA 406 position value, speed value (sub-index 1)
UNITS_PER_REVOLUTION, TOTAL_RANGE = 0x6001, 0x6002
HEARTBEAT_TIME, TPDO1_COMMUNICATION, TPDO1_MAPPING = 0x1017, 0x1800, 0x1A00
EVENT_TIMER_SUB = 5

NMT_COB, EMCY_BASE, TPDO1_BASE, SDO_TX_BASE, SDO_RX_BASE, HEARTBEAT_BASE = 0x000, 0x080, 0x180, 0x580, 0x600, 0x700

# SDO command specifiers (byte 0 >> 5) and abort codes (CiA 301 §7.2.4.3.17)
SDO_DOWNLOAD, SDO_UPLOAD, SDO_ABORT = 1, 2, 4  # client: initiate download / upload; server/client: abort
SDO_UPLOAD_REPLY, SDO_DOWNLOAD_REPLY = 2, 3  # server replies to initiate upload / download
ABORT_COMMAND = 0x05040001  # client/server command specifier not valid or unknown
ABORT_READ_ONLY = 0x06010002  # attempt to write a read-only object
ABORT_NO_OBJECT = 0x06020000  # object does not exist in the object dictionary
ABORT_LENGTH = 0x06070010  # data type does not match, length of service parameter does not match
ABORT_NO_SUBINDEX = 0x06090011  # sub-index does not exist


class FieldRangeError(ValueError):
    """A frame was asked for with a value its field cannot carry (the caller's mistake)."""


@functools.lru_cache(maxsize=None)
def load_od(node_id: int) -> ObjectDictionary:
    """The encoder's object dictionary for ``node_id`` (COB-IDs relative to the node resolved)."""
    if not 1 <= node_id <= 127:
        raise FieldRangeError(f"node id {node_id} outside 1-127")
    return canopen.import_od(str(EDS_PATH), node_id)


@dataclass(frozen=True)
class PdoLayout:
    """A TPDO as its dictionary maps it: COB-ID and the mapped variables, in order (whole bytes each)."""

    cob_id: int
    variables: tuple[ODVariable, ...]

    @classmethod
    def from_od(cls, od: ObjectDictionary, communication: int = TPDO1_COMMUNICATION, mapping: int = TPDO1_MAPPING) -> "PdoLayout":
        """Read COB-ID (sub 1) and mapping entries (0xIIIISSLL: index, sub-index, bit length) from ``od``."""
        entries = od[mapping]
        variables = []
        for sub in range(1, entries[0].default + 1):
            value = entries[sub].default
            index, subindex, bits = value >> 16, (value >> 8) & 0xFF, value & 0xFF
            variable = od.get_variable(index, subindex)
            if variable is None or len(variable) != bits or bits % 8:
                raise FieldRangeError(f"0x{mapping:04X}.{sub}: mapping 0x{value:08X} does not match the dictionary")
            variables.append(variable)
        return cls(cob_id=od[communication][1].default & 0x7FF, variables=tuple(variables))

    @property
    def size(self) -> int:
        """Payload bytes."""
        return sum(len(v) // 8 for v in self.variables)

    def encode(self, values: Mapping[int, int]) -> bytes:
        """The payload carrying ``values`` by object index (each through its ``ODVariable``)."""
        try:
            return b"".join(v.encode_raw(values[v.index]) for v in self.variables)
        except ValueError as exc:
            raise FieldRangeError(str(exc)) from None

    def decode(self, data: bytes) -> dict[int, int]:
        """Values by object index of a payload of exactly ``size`` bytes."""
        values, offset = {}, 0
        for v in self.variables:
            n = len(v) // 8
            values[v.index] = v.decode_raw(data[offset:offset + n])
            offset += n
        return values


# -- frames --------------------------------------------------------------------------------------
def _frame(cob_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=cob_id, data=data, is_extended_id=False)


def nmt(command: int, node_id: int) -> can.Message:
    """NMT command (``NMT_*``) to ``node_id`` (0 = every node)."""
    if command not in NMT_COMMANDS or not 0 <= node_id <= 127:
        raise FieldRangeError(f"NMT command 0x{command:02X} to node {node_id}")
    return _frame(NMT_COB, bytes([command, node_id]))


def heartbeat(node_id: int, state: int) -> can.Message:
    """Heartbeat (or, with state ``BOOT_UP``, the boot-up message) of ``node_id``."""
    return _frame(HEARTBEAT_BASE + node_id, bytes([state]))


def tpdo(layout: PdoLayout, values: Mapping[int, int]) -> can.Message:
    """The TPDO of ``layout`` carrying ``values`` by object index."""
    return _frame(layout.cob_id, layout.encode(values))


def _sdo(cob_id: int, command: int, index: int, subindex: int, data: bytes = b"") -> can.Message:
    return _frame(cob_id, bytes([command]) + index.to_bytes(2, "little") + bytes([subindex]) + data.ljust(4, b"\x00"))


def _expedited(specifier: int, data: bytes) -> int:
    """Command byte of an expedited transfer of ``data`` (1–4 bytes): specifier, size n = 4 − len, e = s = 1."""
    if not 1 <= len(data) <= 4:
        raise FieldRangeError(f"an expedited SDO carries 1-4 bytes, got {len(data)}")
    return specifier << 5 | (4 - len(data)) << 2 | 0x03


def sdo_upload_request(node_id: int, index: int, subindex: int) -> can.Message:
    """Client: read object ``index``.``subindex``."""
    return _sdo(SDO_RX_BASE + node_id, SDO_UPLOAD << 5, index, subindex)


def sdo_download_request(node_id: int, variable: ODVariable, value: int) -> can.Message:
    """Client: write ``value`` to ``variable`` (expedited, encoded by the dictionary)."""
    data = variable.encode_raw(value)
    return _sdo(SDO_RX_BASE + node_id, _expedited(SDO_DOWNLOAD, data), variable.index, variable.subindex, data)


def sdo_upload_reply(node_id: int, index: int, subindex: int, data: bytes) -> can.Message:
    """Server: the value of ``index``.``subindex`` (expedited)."""
    return _sdo(SDO_TX_BASE + node_id, _expedited(SDO_UPLOAD_REPLY, data), index, subindex, data)


def sdo_download_reply(node_id: int, index: int, subindex: int) -> can.Message:
    """Server: the write of ``index``.``subindex`` succeeded."""
    return _sdo(SDO_TX_BASE + node_id, SDO_DOWNLOAD_REPLY << 5, index, subindex)


def sdo_abort(node_id: int, index: int, subindex: int, code: int) -> can.Message:
    """Server: the transfer of ``index``.``subindex`` is aborted with ``code`` (``ABORT_*``)."""
    return _sdo(SDO_TX_BASE + node_id, SDO_ABORT << 5, index, subindex, code.to_bytes(4, "little"))


# -- events --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Tpdo:
    """TPDO1: position value [measuring units] and speed value [units/s] (None when not mapped)."""

    position: int
    speed: int | None


@dataclass(frozen=True)
class Heartbeat:
    """The node's NMT state (``BOOT_UP`` = it has just booted)."""

    state: int


@dataclass(frozen=True)
class SdoReply:
    """Server reply: ``data`` of an upload, empty for a download; ``abort`` code (0 = none)."""

    index: int
    subindex: int
    data: bytes = b""
    abort: int = 0


@dataclass(frozen=True)
class Emergency:
    """EMCY: error code (0 = error reset), error register, manufacturer bytes."""

    error_code: int
    error_register: int
    data: bytes


@dataclass(frozen=True)
class NmtCommand:
    """An NMT command for this node (addressed to it or to all)."""

    command: int


@dataclass(frozen=True)
class SdoRequest:
    """Client request: command specifier (``SDO_*``), object, expedited data (empty when none or not expedited)."""

    specifier: int
    index: int
    subindex: int
    data: bytes
    expedited: bool


ErrorKind = Literal["dlc", "unknown_cob", "bad_value"]


@dataclass(frozen=True)
class ParseError:
    """One malformed frame for this node (the peer's fault)."""

    kind: ErrorKind
    cob_id: int
    detail: str


HostEvent = Tpdo | Heartbeat | SdoReply | Emergency | ParseError
NodeEvent = NmtCommand | SdoRequest | ParseError


@dataclass
class DecoderStats:
    """Counters since the decoder was made."""

    events: int = 0
    dlc: int = 0
    unknown_cob: int = 0
    bad_value: int = 0

    @property
    def parse_errors(self) -> int:
        """Every malformed frame."""
        return self.dlc + self.unknown_cob + self.bad_value


class _Decoder:
    """Shared frame filter and error counting; subclasses decode one direction."""

    def __init__(self, node_id: int) -> None:
        self.node_id = node_id
        self.stats = DecoderStats()

    def feed(self, frames: Iterable[can.Message]) -> list:
        """The events of ``frames`` (frames that are not this node's business give none)."""
        events = []
        for frame in frames:
            if frame.is_extended_id or frame.is_remote_frame or frame.is_error_frame:
                continue
            event = self._decode(frame.arbitration_id, bytes(frame.data))
            if event is not None:
                if isinstance(event, ParseError):
                    setattr(self.stats, event.kind, getattr(self.stats, event.kind) + 1)
                else:
                    self.stats.events += 1
                events.append(event)
        return events

    def _decode(self, cob: int, data: bytes):
        raise NotImplementedError

    @staticmethod
    def _dlc(cob: int, data: bytes, expected: int, what: str) -> ParseError | None:
        if len(data) != expected:
            return ParseError("dlc", cob, f"{what} has {expected} data bytes, got {len(data)}")
        return None


class HostDecoder(_Decoder):
    """What node ``node_id`` sends, decoded for its host (see module docstring)."""

    def __init__(self, node_id: int, layout: PdoLayout) -> None:
        super().__init__(node_id)
        self.layout = layout

    def _decode(self, cob: int, data: bytes) -> HostEvent | None:
        if cob == self.layout.cob_id:
            return self._dlc(cob, data, self.layout.size, "TPDO1") or self._tpdo(data)
        if cob & 0x7F != self.node_id:
            return None  # another node, or NMT / SYNC
        function = cob & 0x780
        if function == HEARTBEAT_BASE:
            if error := self._dlc(cob, data, 1, "a heartbeat"):
                return error
            if data[0] not in STATE_NAMES:
                return ParseError("bad_value", cob, f"heartbeat state 0x{data[0]:02X} is not an NMT state")
            return Heartbeat(data[0])
        if function == SDO_TX_BASE:
            return self._dlc(cob, data, 8, "an SDO reply") or self._sdo_reply(cob, data)
        if function == EMCY_BASE:
            return self._dlc(cob, data, 8, "an EMCY") or Emergency(int.from_bytes(data[0:2], "little"), data[2], data[3:])
        if function == SDO_RX_BASE:
            return None  # another client's request to this node
        return ParseError("unknown_cob", cob, f"COB-ID 0x{cob:03X} is not one node {self.node_id}'s dictionary uses")

    def _tpdo(self, data: bytes) -> Tpdo:
        values = self.layout.decode(data)
        return Tpdo(position=values[POSITION], speed=values.get(SPEED))

    @staticmethod
    def _sdo_reply(cob: int, data: bytes) -> SdoReply | ParseError:
        command, index, subindex = data[0], int.from_bytes(data[1:3], "little"), data[3]
        specifier = command >> 5
        if specifier == SDO_ABORT:
            return SdoReply(index, subindex, abort=int.from_bytes(data[4:8], "little"))
        if specifier == SDO_DOWNLOAD_REPLY:
            return SdoReply(index, subindex)
        if specifier == SDO_UPLOAD_REPLY and command & 0x02:
            size = 4 - (command >> 2 & 0x03) if command & 0x01 else 4
            return SdoReply(index, subindex, data[4:4 + size])
        return ParseError("bad_value", cob, f"SDO reply command 0x{command:02X} (only expedited transfers are used)")


class NodeDecoder(_Decoder):
    """What hosts send node ``node_id``, decoded for the node (its emulator)."""

    def _decode(self, cob: int, data: bytes) -> NodeEvent | None:
        if cob == NMT_COB:
            if error := self._dlc(cob, data, 2, "an NMT command"):
                return error
            if data[1] not in (0, self.node_id):
                return None
            if data[0] not in NMT_COMMANDS:
                return ParseError("bad_value", cob, f"NMT command 0x{data[0]:02X} is not one of CiA 301's")
            return NmtCommand(data[0])
        if cob == SDO_RX_BASE + self.node_id:
            if error := self._dlc(cob, data, 8, "an SDO request"):
                return error
            command = data[0]
            expedited = bool(command & 0x02)
            size = 4 - (command >> 2 & 0x03) if command & 0x01 else 4
            return SdoRequest(command >> 5, int.from_bytes(data[1:3], "little"), data[3], data[4:4 + size] if expedited else b"", expedited)
        return None
