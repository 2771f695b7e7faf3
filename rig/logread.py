"""Reading rig logs: a damage-tolerant MCAP read, into columns per channel.

A log of the current format (``log_format`` metadata, schema version 2) has
one Protobuf message per sample on every channel (``rig.protolog``; events as
``foxglove.Log`` and attitude as ``foxglove.FrameTransform``,
``rig.wellknown``) and a columnar copy of every channel in attachments
(``rig.colstore``). Reading one:

- quick path: a finalized log whose chunks, metadata, attachments and summary
  all check out (``rig.mcapscan.scan(..., shallow=True)``) and whose column
  segments cover every message the summary counts is read from the columnar
  copy — no message is decoded (a 10-minute 1-kHz log in well under a second);
- otherwise (cut short, damaged, recovered): the single damage-tolerant pass
  over the records (``rig.mcapscan``), every intact message decoded with the
  channel's own schema. A log cut short by a crash or a full disk is read up to
  the damage, and a log with damaged bytes inside is read past them: every
  intact chunk and metadata record is kept, and ``Log.damaged`` lists each
  damaged byte range (``Log.damage`` sums them up in one line).

Logs of the previous format (JSON column blocks, schema version 1) are read
by ``rig.legacylog``; a log of a newer version than this rig knows is refused
in one line naming it. Either way each channel gives numpy columns by field
(``column``, ``times_ns``, ``rows``) and records (``messages``); ``cycle_rows`` picks the rows loop cycles wrote
(not ``/commands``' last, the safe values written as the devices closed). A log that is
not rig's — undecodable messages, records without the fields asked for —
raises ``LogError`` naming the channel, never a traceback.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rig import colstore, integrity, mcapscan, protolog, wellknown
from rig.errors import LogError
from rig.legacylog import JsonChannel, json_channel
from rig.log_process import SCHEMA_VERSION
from rig.mcapscan import Damage

ROWS = "rows"
FOREIGN = "foreign"
CLOSING = "closing"  # the flag of ``/commands``' last row: the safe values written as the devices closed, no cycle's


@dataclass
class ProtoChannel:
    """One Protobuf channel: topic, field table (``schema``: title and properties with type, unit, description), records.

    ``kind`` is ``rows`` (a rig channel), ``foxglove.Log``,
    ``foxglove.FrameTransform`` or ``foreign`` (another tool's Protobuf type:
    only ``messages``, decoded to dicts). Columns come from the columnar copy
    when the log has one intact, else from decoding the messages (once, on
    first use); ``raw`` — ``(log_time_ns, bytes)`` per message — is read from
    the file on first use.
    """

    topic: str
    schema: dict[str, Any]
    kind: str
    fields: dict[str, str]  # rig field → JSON type
    decode: Callable[[bytes], dict[str, Any]]
    load_raw: Callable[[], list[tuple[int, bytes]]]
    origin_ns: Callable[[], int]
    count: int | None = None  # messages, when the summary says
    segments: list[bytes] | None = None  # the columnar copy, packed (``rig.colstore``)
    encoding: str = "protobuf"
    layout: str = ROWS
    _raw: list[tuple[int, bytes]] | None = field(default=None, repr=False)
    _columns: dict[str, np.ndarray] | None = field(default=None, repr=False)
    _messages: list[tuple[int, dict[str, Any]]] | None = field(default=None, repr=False)

    @property
    def raw(self) -> list[tuple[int, bytes]]:
        """``(log_time_ns, serialized message)`` per MCAP message, in file order."""
        if self._raw is None:
            self._raw = self.load_raw()
        return self._raw

    @property
    def message_count(self) -> int:
        """MCAP messages of the channel (one per row)."""
        return self.count if self.count is not None and self._raw is None else len(self.raw)

    @property
    def messages(self) -> list[tuple[int, dict[str, Any]]]:
        """``(log_time_ns, record)`` per message (records keyed by rig field names; ``LogError`` if they do not decode)."""
        if self._messages is None:
            if self._raw is None and self.segments is not None:
                cols = self._columns_now()
                lists = {name: col.tolist() for name, col in cols.items()}
                origin = self.origin_ns()
                names = list(lists)
                at = names.index("t_ns")
                self._messages = [(origin + row[at], dict(zip(names, row))) for row in zip(*lists.values())]
            else:
                out = []
                for i, (t, data) in enumerate(self.raw):
                    try:
                        out.append((t, self.decode(data)))
                    except Exception as exc:  # protobuf's DecodeError, or a foreign type's surprises
                        raise LogError(f"channel {self.topic}: message {i} does not decode as {self.schema.get('title')!r} ({exc})") from None
                self._messages = out
        return self._messages

    def _columns_now(self) -> dict[str, np.ndarray]:
        if self._columns is None:
            if self.kind == FOREIGN:
                raise LogError(f"channel {self.topic}: Protobuf type {self.schema.get('title')!r} is not a rig channel (no field table)")
            if self.segments is not None:
                try:
                    self._columns = colstore.join([colstore.unpack(s) for s in self.segments], self.fields)
                except (ValueError, KeyError) as exc:
                    raise LogError(f"channel {self.topic}: its columnar copy does not read ({exc})") from None
            else:
                buffer = colstore.ColumnBuffer(self.fields)
                records = [r for _, r in self.messages]
                buffer.append({name: [r.get(name) for r in records] for name in self.fields}, len(records))
                self._columns = colstore.join([buffer.take()[1]], self.fields)
        return self._columns

    @property
    def rows(self) -> int:
        """Number of rows (samples)."""
        if self.kind == FOREIGN or (self.segments is not None and self.count is not None):
            return self.message_count
        return len(self._columns_now()["t_ns"])

    def column(self, name: str) -> np.ndarray:
        """All values of field ``name``, one per row (``array`` fields: (rows, n), or object dtype if ragged)."""
        columns = self._columns_now()
        if name not in columns:
            raise LogError(f"channel {self.topic}: no field {name!r}")
        return columns[name]

    def times_ns(self) -> np.ndarray:
        """Row times [ns since run start]: the ``t_ns`` field (MCAP log times for a foreign channel)."""
        if self.kind == FOREIGN:
            return np.fromiter((t for t, _ in self.raw), dtype=np.int64, count=len(self.raw))
        return self.column("t_ns").astype(np.int64)


ChannelData = ProtoChannel | JsonChannel


def cycle_rows(channel: ChannelData) -> np.ndarray:
    """Which rows of ``channel`` loop cycles wrote (a boolean mask): all but a row flagged ``closing`` (``/commands``'
    last, the safe values written as the devices closed, which may share the last cycle's ``t_ns``); every row of a
    channel without the flag (the other channels, and logs written before it)."""
    if CLOSING not in channel.schema.get("properties", {}):
        return np.ones(channel.rows, dtype=bool)
    return ~channel.column(CLOSING).astype(bool)


@dataclass
class Log:
    """A whole log: channels by topic, metadata by name, and what was damaged (None if intact).

    ``version`` is the log's schema version (1: JSON column blocks); ``columnar``
    says whether the columns came from the log's columnar copy.
    """

    path: str
    channels: dict[str, ChannelData]
    metadata: dict[str, dict[str, Any]]
    finalized: bool
    damage: str | None = None
    damaged: list[Damage] = field(default_factory=list)
    version: int = SCHEMA_VERSION
    columnar: bool = False
    source_damage: list[str] = field(default_factory=list)  # a `rig recover` copy: what its source lost, one line each

    def channel(self, topic: str) -> ChannelData:
        """The channel ``topic`` (LogError naming the topics present if absent)."""
        if topic not in self.channels:
            raise LogError(f"{self.path}: no channel {topic!r} (has: {', '.join(sorted(self.channels))})")
        return self.channels[topic]

    def origin_epoch_ns(self) -> int:
        """Epoch ns of the run's t = 0: the ``clock`` record's, else what a rig message's log time says (a damaged
        record), else 0."""
        for channel in self.channels.values():
            if isinstance(channel, ProtoChannel):
                return channel.origin_ns()
        clock = self.metadata.get("clock", {}).get("origin_epoch_ns")
        return clock if isinstance(clock, int) else 0

    def meta(self, name: str) -> dict[str, Any]:
        """Metadata record ``name`` with JSON values decoded."""
        if name not in self.metadata:
            raise LogError(f"{self.path}: no metadata {name!r} (has: {', '.join(sorted(self.metadata))})")
        return self.metadata[name]


def decode_metadata(data: dict[str, str]) -> dict[str, Any]:
    """An MCAP metadata record's values as rig wrote them: each a JSON text, or a plain string (kept as it is); its
    integrity checksum left out."""
    out = {}
    for key, value in data.items():
        if key == integrity.CHECKSUM_KEY:
            continue
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def read_bytes(path: str | Path) -> bytes:
    """The whole file at ``path`` (``LogError`` in one line if it is missing, a folder, not a regular file or unreadable)."""
    path = Path(path)
    if path.exists() and not path.is_dir() and not path.is_file():  # a FIFO or a device would block or never end
        raise LogError(f"{path}: is not a regular file (a pipe or a device?), not a log file")
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise LogError(f"{path}: no such log file") from None
    except IsADirectoryError:
        raise LogError(f"{path}: is a folder, not a log file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _readable(path: str | Path, found: mcapscan.Scan) -> mcapscan.Scan:
    if not found.channels and not found.records and (found.header is None or not found.finalized):
        what = "; ".join(str(d) for d in found.damage) or "no records after the header"
        raise LogError(f"{path}: not a readable MCAP log ({what})")
    return found


def scan(path: str | Path) -> mcapscan.Scan:
    """The damage-tolerant walk of the log at ``path``; ``LogError`` if nothing in it is MCAP."""
    return _readable(path, mcapscan.scan(read_bytes(path)))


def _segments(found: mcapscan.Scan) -> dict[str, list[bytes]] | None:
    """Column segments (packed) by topic, if they cover every message the summary counts on every channel; else None."""
    stats = found.statistics
    if stats is None or found.damage or not found.finalized:
        return None
    named: dict[str, list[tuple[int, int, bytes]]] = {}
    for attachment in found.attachments:
        parsed = colstore.parse_name(attachment.name)
        if parsed is not None and attachment.media_type == colstore.MEDIA_TYPE:
            named.setdefault(parsed[0], []).append((parsed[1], parsed[2], attachment.data))
    out: dict[str, list[bytes]] = {}
    for channel_id, channel in found.channels.items():
        if channel.message_encoding != "protobuf":
            return None
        parts, covered = [], 0
        for first, rows, data in sorted(named.get(channel.topic, [])):
            if first != covered:
                return None
            parts.append(data)
            covered += rows
        if covered != stats.channel_message_counts.get(channel_id, 0):
            return None
        out[channel.topic] = parts
    return out


def _version(metadata: dict[str, dict[str, Any]], path: str | Path, channels: Iterable[Any] = ()) -> int:
    """The log's format version: its ``log_format`` record's; without one, 1 (JSON column blocks) unless a channel
    is Protobuf, which only version 2 writes (the record was lost to damage)."""
    fmt = metadata.get("log_format")
    if fmt is None:
        return 2 if any(c.message_encoding == "protobuf" for c in channels) else 1
    version = fmt.get("schema_version")
    if not isinstance(version, int) or version > SCHEMA_VERSION:
        raise LogError(f"{path}: log format version {version} is newer than this rig reads (versions 1–{SCHEMA_VERSION}): update rig")
    return version


def _field_table(channel: Any, schema_name: str, cls: Any) -> tuple[str, dict[str, str], dict[str, Any], Callable[[bytes], dict[str, Any]] | None]:
    """``(kind, fields, schema document, row decoder)`` of a Protobuf channel."""
    if schema_name in wellknown.FIELDS:
        fields = wellknown.FIELDS[schema_name]
        props = {name: {"type": jtype, "description": ""} for name, jtype in fields.items()}
        return schema_name, fields, {"title": schema_name, "properties": props}, None
    table = protolog.field_table(channel.metadata)
    if table is None or cls is None or len(table) != len(cls.DESCRIPTOR.fields):
        return FOREIGN, {}, {"title": schema_name, "properties": {}}, None
    props = {name: {"type": jtype, "unit": unit, "description": desc} for name, jtype, unit, desc in table}
    by_number = [(f.name, table[f.number - 1][0], f.is_repeated) for f in cls.DESCRIPTOR.fields]

    def decode(data: bytes) -> dict[str, Any]:
        m = cls.FromString(data)
        return {rig_name: (list(getattr(m, pname)) if repeated else getattr(m, pname)) for pname, rig_name, repeated in by_number}

    title = channel.metadata.get(protolog.TITLE_KEY, schema_name)
    return ROWS, {name: jtype for name, jtype, _, _ in table}, {"title": title, "properties": props}, decode


def _foreign_decoder(cls: Any) -> Callable[[bytes], dict[str, Any]]:
    from google.protobuf.json_format import MessageToDict

    return lambda data: MessageToDict(cls.FromString(data), preserving_proto_field_name=True)


class _Reader:
    """Builds a ``Log`` from a walk; reads the messages of a quick-path log from the file when first asked."""

    def __init__(self, path: str | Path, found: mcapscan.Scan, segments: dict[str, list[bytes]] | None) -> None:
        self.path = path
        self.found = found
        self.segments = segments
        self.deep: mcapscan.Scan | None = found if segments is None else None
        self.by_channel: dict[int, list[tuple[int, bytes]]] | None = None
        self.metadata = {record.name: decode_metadata(record.metadata) for record in found.metadata}
        self._origin: int | None = None

    def raw(self, channel_id: int) -> list[tuple[int, bytes]]:
        if self.by_channel is None:
            if self.deep is None:
                self.deep = mcapscan.scan(read_bytes(self.path))
            self.by_channel = {}
            for message in self.deep.messages:
                self.by_channel.setdefault(message.channel_id, []).append((message.log_time, message.data))
        return self.by_channel.get(channel_id, [])

    def origin_ns(self) -> int:
        """Epoch ns of the run's t = 0: the ``clock`` metadata, else log time − ``t_ns`` of a rig message."""
        if self._origin is None:
            clock = self.metadata.get("clock", {}).get("origin_epoch_ns")
            self._origin = clock if isinstance(clock, int) else self._origin_from_messages()
        return self._origin

    def _origin_from_messages(self) -> int:
        for channel in self.log.channels.values():
            if isinstance(channel, ProtoChannel) and channel.kind == ROWS and channel.raw:
                t, data = channel.raw[0]
                return t - int(channel.decode(data)["t_ns"])
        return 0

    def channel(self, channel_id: int, channel: Any) -> ChannelData:
        found = self.found
        schema = found.schemas.get(channel.schema_id)
        raw = (lambda cid=channel_id: self.raw(cid))
        if channel.message_encoding != "protobuf" or schema is None or schema.encoding != "protobuf":
            legacy = json_channel(channel.topic, schema.encoding if schema else "", schema.data if schema else b"", channel.metadata,
                                  channel.message_encoding)
            legacy.raw = self.raw(channel_id)
            return legacy
        try:
            cls = protolog.message_class(schema.name, schema.data)
        except Exception:  # a damaged or foreign descriptor set: messages raise when asked for
            cls = None
        kind, fields, doc, decode = _field_table(channel, schema.name, cls)
        if kind in wellknown.FIELDS:
            decode = (lambda data, k=kind: wellknown.decode(k, data, self.origin_ns()))
        elif kind == FOREIGN:
            decode = _foreign_decoder(cls) if cls is not None else _undecodable(schema.name)
        count = found.statistics.channel_message_counts.get(channel_id, 0) if found.statistics and self.segments else None
        return ProtoChannel(channel.topic, doc, kind, fields, decode, raw, self.origin_ns, count,
                            self.segments.get(channel.topic) if self.segments is not None else None)

    def build(self) -> Log:
        found = self.found
        version = _version(self.metadata, self.path, found.channels.values())
        lines = [str(d) for d in found.damage]
        if not found.finalized:
            lines.append("log was not finalized (no footer): recording was interrupted")
        lost = recovered_losses(self.metadata.get("recovered"))
        self.log = Log(str(self.path), {}, self.metadata, found.finalized, "; ".join(lines + lost) or None, list(found.damage),
                       version, self.segments is not None, lost)
        self.log.channels = {c.topic: self.channel(cid, c) for cid, c in found.channels.items()}
        return self.log


def loop_timing(log: Log) -> dict[str, Any] | None:
    """The loop's timing statistics: the ``timing`` record, else recomputed from ``/loop/timing`` (a log cut short
    before its summary), else None."""
    if log.metadata.get("timing"):
        return log.metadata["timing"]
    if "/loop/timing" not in log.channels or not log.channels["/loop/timing"].rows:
        return None
    ch = log.channels["/loop/timing"]
    err = ch.column("start_error_ns").astype(float)
    comp = ch.column("compute_ns").astype(float)
    return {
        "cycles": len(err),
        "start_error_p50_ns": float(np.percentile(err, 50)),
        "start_error_p99_ns": float(np.percentile(err, 99)),
        "start_error_max_ns": float(err.max()),
        "compute_p50_ns": float(np.percentile(comp, 50)),
        "compute_p99_ns": float(np.percentile(comp, 99)),
        "compute_max_ns": float(comp.max()),
        "overruns": int(ch.column("overrun").sum()),
        "source": "recomputed from /loop/timing",
    }


def recovered_losses(record: Any) -> list[str]:
    """What the source of a ``rig recover`` copy had lost (its ``recovered`` record, and the ``earlier_recoveries`` of
    a copy recovered again), one line each: the copy reads intact, but it holds only what the damage left."""
    if not isinstance(record, dict):
        return []
    earlier = record.get("earlier_recoveries")
    # an earlier pass's record as ``rig recover`` reports it (decoded), or as copies recovered before 25 Dec 2026 kept
    # it (its raw metadata: JSON texts)
    passes = [record] + [{**{k: v for k, v in e.items() if not isinstance(v, str)},
                          **decode_metadata({k: v for k, v in e.items() if isinstance(v, str)})}
                         for e in (earlier if isinstance(earlier, list) else []) if isinstance(e, dict)]
    lines = []
    for found in passes:
        source = found.get("source", "?")
        damaged = found.get("damaged")
        for d in damaged if isinstance(damaged, list) else []:
            if isinstance(d, dict):
                lines.append(f"recovered from {source}, which lost bytes {d.get('start')}–{d.get('end')}: {d.get('what')}")
        if found.get("source_finalized") is False:
            lines.append(f"recovered from {source}, which was not finalized: its recording was interrupted")
    return lines


def _undecodable(name: str) -> Callable[[bytes], dict[str, Any]]:
    def decode(data: bytes) -> dict[str, Any]:
        raise ValueError(f"its schema {name!r} is not a readable Protobuf descriptor set")

    return decode


def read(path: str | Path) -> Log:
    """Read a log; never raises on damage after the start (see ``Log.damaged``); ``LogError`` for a newer format."""
    data = read_bytes(path)
    if data.endswith(mcapscan.MAGIC):
        quick = mcapscan.scan(data, shallow=True)
        segments = _segments(quick)
        if segments is not None:
            return _Reader(path, quick, segments).build()
    return _Reader(path, _readable(path, mcapscan.scan(data)), None).build()
