"""A damage-tolerant walk over the records of an MCAP file: everything intact, and where the damage is.

mcap's ``StreamReader`` stops at the first bad byte, and a chunk whose
compressed bytes are damaged raises a zstd error. This walk reads the file
record by record instead (MCAP: 8-byte magic, then records of 1-byte opcode,
u64 length, content): each chunk is decompressed and checked against its CRC
on its own, so a bad chunk is skipped — reported as a damaged byte range, with
the log times its header claims — and every later intact chunk still read.
A record that does not parse, or whose length runs off the file, is skipped by
resynchronizing on the next offset where a record validates (a chunk whose CRC
matches, a metadata record whose checksum matches, or any other record that
parses to its exact length). Metadata records are checked against their
``sha256`` key (``rig.integrity``), and the summary section against the
footer's CRC, attachments against their CRC. Channel and schema definitions
live in the chunk where they were first used; if that chunk is lost, a
finalized file's summary section (CRC valid) still defines them.

``scan(data, shallow=True)`` is the quick check of a finalized log: every
chunk is decompressed and checked against its CRC but its records are not
parsed, message indexes are not parsed, and the schemas, channels and
statistics come from the summary section only; ``rig.logread`` reads the
columnar copy (the attachments) when that check finds nothing damaged.

Nothing here raises on damage; ``scan`` returns what it could read.
"""

from __future__ import annotations

import datetime
import re
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from io import BytesIO
from typing import Any

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message,
                          MessageIndex, Metadata, MetadataIndex, Schema, Statistics, SummaryOffset)

from rig import integrity

MAGIC = b"\x89MCAP0\r\n"
RECORD_HEADER = struct.Struct("<BQ")  # opcode, content length
MESSAGE_HEADER = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
MAX_CHUNK_BYTES = 256 * 1024 * 1024  # a larger uncompressed size is damage, not data
FOOTER_BYTES = RECORD_HEADER.size + 20
_OPCODE = re.compile(b"[\x02-\x0f]")  # candidate record starts when resynchronizing (not the header)


@dataclass(frozen=True)
class Damage:
    """Bytes ``[start, end)`` of the file that could not be read, and what they were (one line)."""

    start: int
    end: int
    what: str

    def __str__(self) -> str:
        return f"bytes {self.start}–{self.end}: {self.what}"


    def as_dict(self) -> dict[str, Any]:
        """Plain data (JSON)."""
        return {"start": self.start, "end": self.end, "what": self.what}


@dataclass
class Scan:
    """What a walk found. ``records`` holds the messages and metadata in file order."""

    size: int
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    records: list[Message | Metadata] = field(default_factory=list)
    damage: list[Damage] = field(default_factory=list)
    finalized: bool = False
    attachments: list[Attachment] = field(default_factory=list)
    statistics: Statistics | None = None

    @property
    def messages(self) -> list[Message]:
        """Every readable message whose channel is defined, in file order."""
        return [r for r in self.records if isinstance(r, Message)]

    @property
    def metadata(self) -> list[Metadata]:
        """Every metadata record that is intact (checksum matches, or it carries none), in file order."""
        return [r for r in self.records if isinstance(r, Metadata)]


class _Bad(Exception):
    """A record that does not hold what its opcode says (the message is the reason, one line)."""


class _Strict(ReadDataStream):
    """A ``ReadDataStream`` over ``content`` that raises when fewer bytes remain than a field claims."""

    def __init__(self, content: bytes) -> None:
        super().__init__(BytesIO(content))
        self._size = len(content)

    def read(self, length: int) -> bytes:
        if length > self._size - self.count:
            raise EndOfFile()
        return super().read(length)


def _parse(read: Callable[[ReadDataStream], Any], content: bytes) -> Any:
    """``read`` the record in ``content``, which it must consume exactly."""
    stream = _Strict(content)
    try:
        record = read(stream)
    except (McapError, UnicodeDecodeError, struct.error) as exc:
        raise _Bad(f"does not parse ({type(exc).__name__})") from None
    if stream.count != len(content):
        raise _Bad(f"does not parse ({len(content) - stream.count} bytes left over)")
    return record


PARSERS: dict[int, Callable[[ReadDataStream], Any]] = {
    Opcode.HEADER: Header.read,
    Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read,
    Opcode.MESSAGE_INDEX: MessageIndex.read,
    Opcode.CHUNK_INDEX: ChunkIndex.read,
    Opcode.ATTACHMENT: Attachment.read,
    Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
    Opcode.STATISTICS: Statistics.read,
    Opcode.METADATA_INDEX: MetadataIndex.read,
    Opcode.SUMMARY_OFFSET: SummaryOffset.read,
    Opcode.DATA_END: DataEnd.read,
    Opcode.FOOTER: Footer.read,
}


def _decompress(chunk: Chunk) -> bytes:
    """The chunk's records, decompressed and checked against its size and CRC."""
    if chunk.uncompressed_size > MAX_CHUNK_BYTES:
        raise _Bad(f"claims {chunk.uncompressed_size} uncompressed bytes")
    try:
        if chunk.compression == "zstd":
            declared = zstandard.frame_content_size(chunk.data)
            if declared not in (-1, chunk.uncompressed_size):
                raise _Bad(f"zstd frame holds {declared} bytes, the chunk says {chunk.uncompressed_size}")
            data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            data = lz4.frame.decompress(chunk.data)
        elif chunk.compression == "":
            data = chunk.data
        else:
            raise _Bad(f"unknown compression {chunk.compression!r}")
    except (zstandard.ZstdError, RuntimeError, ValueError) as exc:
        raise _Bad(f"could not be decompressed ({chunk.compression}: {exc})") from None
    if len(data) != chunk.uncompressed_size:
        raise _Bad(f"decompressed to {len(data)} bytes, not {chunk.uncompressed_size}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise _Bad("failed its CRC")
    return data


def _chunk_records(content: bytes) -> list[Schema | Channel | Message]:
    """The schemas, channels and messages of a chunk record's ``content`` (``_Bad`` if any of it is damaged)."""
    chunk = _parse(Chunk.read, content)
    data = _decompress(chunk)
    out: list[Schema | Channel | Message] = []
    pos, n = 0, len(data)
    while pos < n:
        if n - pos < RECORD_HEADER.size:
            raise _Bad("ends inside a record")
        opcode, length = RECORD_HEADER.unpack_from(data, pos)
        start, end = pos + RECORD_HEADER.size, pos + RECORD_HEADER.size + length
        if end > n:
            raise _Bad("a record inside runs past its end")
        if opcode == Opcode.MESSAGE:
            if length < MESSAGE_HEADER.size:
                raise _Bad("holds a message shorter than its header")
            channel_id, sequence, log_time, publish_time = MESSAGE_HEADER.unpack_from(data, start)
            out.append(Message(channel_id=channel_id, log_time=log_time, data=data[start + MESSAGE_HEADER.size:end],
                               publish_time=publish_time, sequence=sequence))
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            out.append(_parse(PARSERS[opcode], data[start:end]))
        pos = end
    return out


def _chunk_checked(content: bytes) -> list:
    """A chunk record's ``content`` decompressed and checked against its CRC, its records left unparsed (``_Bad`` if damaged)."""
    _decompress(_parse(Chunk.read, content))
    return []


def _attachment(content: bytes) -> Attachment:
    """The attachment in ``content``; its CRC (when written) must match."""
    record = _parse(Attachment.read, content)
    crc = struct.unpack_from("<I", content, len(content) - 4)[0]
    if crc and zlib.crc32(content[:-4]) != crc:
        raise _Bad(f"attachment {record.name!r} failed its CRC")
    return record


EPOCH_FLOOR_NS = 10**17  # log times past this are epoch ns (1973 on); rig's version-1 logs counted from the run's start


def _chunk_times(content: bytes, origin_ns: int | None) -> str:
    """The log-time span a (damaged) chunk's header claims, for the damage report: in seconds of the run when its
    t = 0 (``origin_ns``, epoch ns: the ``clock`` record) is known, else as UTC times."""
    if len(content) < 16:
        return ""
    start, end = struct.unpack_from("<QQ", content)
    if start < EPOCH_FLOOR_NS:
        return f" (messages logged {start * 1e-9:.3f}–{end * 1e-9:.3f} s)"
    if origin_ns is not None:
        return f" (messages logged {(start - origin_ns) * 1e-9:.3f}–{(end - origin_ns) * 1e-9:.3f} s into the run)"
    utc = [datetime.datetime.fromtimestamp(t // 10**9, datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S") + f".{t % 10**9 // 10**6:03d}"
           for t in (start, end)]
    return f" (messages logged {utc[0]}–{utc[1]} UTC)"


def _metadata(content: bytes, sealed: bool = False) -> Metadata:
    """The metadata record in ``content``; its checksum must match, and exist if the file is ``sealed``."""
    record = _parse(Metadata.read, content)
    verified = integrity.verify(record.name, record.metadata)
    if verified is False:
        raise _Bad(f"metadata {record.name!r} failed its checksum")
    if verified is None and sealed:
        raise _Bad(f"metadata {record.name!r} has no checksum, unlike every record of this file (key damaged?)")
    return record


class _Walk:
    """One pass over ``data``; fills a ``Scan``."""

    def __init__(self, data: bytes, shallow: bool = False) -> None:
        self.data = data
        self.shallow = shallow
        self.scan = Scan(size=len(data))
        self.chunked = False
        self.in_summary = False  # past the DataEnd record
        self.summary: list[Schema | Channel] = []
        self.origin: list[tuple[int, int]] = []  # byte range of the record each of scan.records came from
        self.sealed = False  # the header promises a checksum on every metadata record
        self.clock_origin_ns: int | None = None  # epoch ns of the run's t = 0, once a ``clock`` record is read (before the chunks)

    def closing_magic_at(self, pos: int) -> bool:
        """The file's last 8 bytes, the closing magic, start at ``pos``."""
        return len(self.data) - pos == len(MAGIC) and self.data[pos:] == MAGIC

    def record_at(self, pos: int) -> tuple[int, int, bytes] | None:
        """``(opcode, end, content)`` of the record framed at ``pos``, or None if its length runs off the file."""
        if len(self.data) - pos < RECORD_HEADER.size:
            return None
        opcode, length = RECORD_HEADER.unpack_from(self.data, pos)
        end = pos + RECORD_HEADER.size + length
        if end > len(self.data):
            return None
        return opcode, end, self.data[pos + RECORD_HEADER.size:end]

    def interpret(self, opcode: int, content: bytes, pos: int, end: int) -> Any:
        """The record's meaning: a list of chunk records, a Metadata, a parsed record, or ``_Bad``."""
        if opcode == Opcode.HEADER and pos != len(MAGIC):
            raise _Bad("a header that is not at the start of the file")
        if opcode != Opcode.HEADER and pos == len(MAGIC):  # MCAP: the header comes first (it says whether rig sealed it)
            raise _Bad(f"the first record is opcode 0x{opcode:02x}, not the header")
        if opcode == Opcode.CHUNK:
            return _chunk_checked(content) if self.shallow else _chunk_records(content)
        if opcode == Opcode.MESSAGE_INDEX and self.shallow:
            return None
        if opcode == Opcode.ATTACHMENT:
            return _attachment(content)
        if opcode == Opcode.METADATA:
            return _metadata(content, self.sealed)
        if opcode == Opcode.MESSAGE:
            if self.chunked:
                raise _Bad("a message outside the chunks of a chunked file")
            if len(content) < MESSAGE_HEADER.size:
                raise _Bad("message shorter than its header")
            channel_id, sequence, log_time, publish_time = MESSAGE_HEADER.unpack_from(content)
            return [Message(channel_id=channel_id, log_time=log_time, data=content[MESSAGE_HEADER.size:],
                            publish_time=publish_time, sequence=sequence)]
        if opcode == Opcode.FOOTER and not self.closing_magic_at(end):
            raise _Bad("a footer that is not at the end of the file")
        if opcode in PARSERS:
            return _parse(PARSERS[opcode], content)
        if opcode >= 0x80:
            return None  # a private record (MCAP reserves 0x80–0xff for them): skipped
        raise _Bad(f"unknown record opcode 0x{opcode:02x}")

    def salvage(self, content: bytes, pos: int) -> tuple[int, str, Any] | None:
        """``(opcode, what, record)`` of a record whose opcode is damaged but whose content checks out: a chunk, a
        checksummed metadata record or an attachment with its CRC; at the start of the file, the header (which has
        no CRC: there it is the only record the format allows)."""
        if pos == len(MAGIC):
            try:
                return Opcode.HEADER, "header", _parse(Header.read, content)
            except _Bad:
                return None
        for attempt in (_chunk_records, _metadata, _attachment):
            try:
                found = attempt(content)
            except _Bad:
                continue
            if attempt is _metadata and integrity.verify(found.name, found.metadata) is None:
                continue  # without a checksum, a metadata-shaped record proves nothing
            if attempt is _chunk_records and not _parse(Chunk.read, content).uncompressed_crc:
                continue  # likewise a chunk without a CRC
            if attempt is _attachment and not struct.unpack_from("<I", content, len(content) - 4)[0]:
                continue  # and an attachment
            if isinstance(found, list):
                return Opcode.CHUNK, "chunk", found
            if isinstance(found, Metadata):
                return Opcode.METADATA, f"metadata {found.name!r}", found
            return Opcode.ATTACHMENT, f"attachment {found.name!r}", found
        return None

    def valid_at(self, pos: int) -> bool:
        """A record starts at ``pos`` and holds what its opcode says (used to resynchronize)."""
        framed = self.record_at(pos)
        if framed is None:
            return False
        opcode, end, content = framed
        try:
            self.interpret(opcode, content, pos, end)
        except _Bad:
            return False
        return True

    def resync(self, start: int) -> int:
        """The first offset at or after ``start`` where a valid record starts, else the end of the file."""
        for match in _OPCODE.finditer(self.data, start):
            if self.valid_at(match.start()):
                return match.start()
        return len(self.data)

    def keep(self, opcode: int, found: Any, pos: int, end: int) -> None:
        """Add what the record at ``pos``–``end`` held to the scan."""
        scan = self.scan
        if isinstance(found, (Schema, Channel)):
            found = [found]
        if isinstance(found, list):
            self.chunked |= opcode == Opcode.CHUNK
            for record in found:
                if isinstance(record, Message):
                    scan.records.append(record)
                    self.origin.append((pos, end))
                elif self.in_summary:
                    self.summary.append(record)
                else:
                    (scan.schemas if isinstance(record, Schema) else scan.channels).setdefault(record.id, record)
        elif isinstance(found, Metadata):
            scan.records.append(found)
            self.origin.append((pos, end))
            if found.name == "clock" and (origin := found.metadata.get("origin_epoch_ns", "")).isdigit():
                self.clock_origin_ns = int(origin)
        elif isinstance(found, Attachment):
            scan.attachments.append(found)
        elif isinstance(found, Statistics):
            scan.statistics = found
        elif isinstance(found, Header):
            scan.header = found
            self.sealed = integrity.SEALED in found.library
        elif isinstance(found, DataEnd):
            self.in_summary = True
        elif isinstance(found, Footer):
            self.check_summary(found, pos)

    def check_summary(self, footer: Footer, pos: int) -> None:
        """Trust the summary's schemas and channels only if the footer's CRC over it matches (and its offset is sane)."""
        start = footer.summary_start or pos
        if start > pos:  # the footer's own offset is damaged: only the footer is known bad
            self.scan.damage.append(Damage(pos, pos + FOOTER_BYTES, f"footer gives the summary an offset ({start}) past "
                                                                    "the footer itself (summary not used)"))
            self.summary = []
        elif footer.summary_crc and zlib.crc32(self.data[start:pos + RECORD_HEADER.size + 16]) != footer.summary_crc:
            self.scan.damage.append(Damage(start, pos + FOOTER_BYTES, "summary section failed its CRC (not used)"))
            self.summary = []
        self.scan.finalized = True

    def run(self) -> Scan:
        data, scan = self.data, self.scan
        pos = len(MAGIC)
        if data[:len(MAGIC)] != MAGIC:
            pos = self.resync(0)
            scan.damage.append(Damage(0, pos, "no MCAP magic at the start"))
        while pos < len(data):
            if self.closing_magic_at(pos):
                break  # after the footer (or after a damaged one)
            framed = self.record_at(pos)
            if framed is None:
                nxt = self.resync(pos + 1)
                what = "log ends inside a record: recording was cut short" if nxt == len(data) else "record runs past the end of the file"
                scan.damage.append(Damage(pos, nxt, what))
                pos = nxt
                continue
            opcode, end, content = framed
            try:
                found, reason = self.interpret(opcode, content, pos, end), ""
            except _Bad as exc:
                found, reason = None, str(exc)
            if not reason and opcode < 0x80:
                self.keep(opcode, found, pos, end)
                pos = end
                continue
            # A damaged record, or a private one: is it a chunk or metadata record whose opcode was hit?
            damaged_kind = opcode in (Opcode.CHUNK, Opcode.METADATA, Opcode.ATTACHMENT) and pos != len(MAGIC)  # its own damage
            salvaged = None if damaged_kind else self.salvage(content, pos)
            if salvaged is not None:
                kind, what, record = salvaged
                scan.damage.append(Damage(pos, pos + 1, f"record opcode 0x{opcode:02x} damaged; its content is an intact {what}, read"))
                self.keep(kind, record, pos, end)
                pos = end
                continue
            if not reason:  # a private record: skipped, as MCAP says
                pos = end
                continue
            # Trust the damaged record's own end if a record (or the closing magic) follows it, or if the file ends
            # there without its closing magic (cut short inside it); a record never holds an intact file's magic.
            cut_inside = end == len(data) and not data.endswith(MAGIC)
            nxt = end if cut_inside or self.valid_at(end) or self.closing_magic_at(end) else self.resync(pos + 1)
            if opcode == Opcode.CHUNK:
                what = f"chunk {reason}{_chunk_times(content, self.clock_origin_ns)}"
            elif opcode == Opcode.METADATA:
                what = reason if reason.startswith("metadata") else f"metadata record {reason}"
            else:
                what = f"record (opcode 0x{opcode:02x}) {reason}"
            scan.damage.append(Damage(pos, nxt, what))
            pos = nxt
        self.finish()
        return scan

    def finish(self) -> None:
        """Definitions from the summary for channels whose chunk was lost; drop messages of undefined channels."""
        scan = self.scan
        for record in self.summary:
            (scan.schemas if isinstance(record, Schema) else scan.channels).setdefault(record.id, record)
        lost: dict[int, list[int]] = {}  # channel id → [messages, first byte, last byte]
        kept: list[Message | Metadata] = []
        for record, (start, end) in zip(scan.records, self.origin):
            if isinstance(record, Message) and record.channel_id not in scan.channels:
                entry = lost.setdefault(record.channel_id, [0, start, end])
                entry[0], entry[2] = entry[0] + 1, end
            else:
                kept.append(record)
        scan.records = kept
        for channel_id, (count, start, end) in sorted(lost.items()):
            scan.damage.append(Damage(start, end, f"{count} messages of channel id {channel_id} dropped: its definition was in a lost chunk"))


def scan(data: bytes, shallow: bool = False) -> Scan:
    """Walk the MCAP bytes ``data`` (see module docstring)."""
    return _Walk(data, shallow).run()
