"""Reading rig logs: a damage-tolerant MCAP read, into columns per channel.

The read is a single pass over the records (``rig.mcapscan``, no reliance on
the summary at the end of the file), so a log cut short by a crash or a full
disk is read up to the damage, and a log with damaged bytes inside is read
past them: every intact chunk and metadata record is kept, and
``Log.damaged`` lists each damaged byte range (``Log.damage`` sums them up in
one line). Messages are JSON; each channel becomes a table of numpy columns,
one per field. A log that is not rig's — binary messages, records without the
fields asked for — raises ``LogError`` naming the channel, never a traceback.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rig import integrity, mcapscan
from rig.columns import COLUMNS, LAYOUT_KEY
from rig.errors import LogError
from rig.mcapscan import Damage
from rig.packed import is_packed, unpack


@dataclass
class ChannelData:
    """One channel: topic, JSON schema, layout and MCAP messages ``(log_time_ns, record)``.

    Message payloads are decoded on first use of ``messages``, so reading a log
    costs only the channels a caller looks at.

    ``layout`` is ``"columns"`` for channels written as column blocks (each
    message holds arrays, see ``rig.columns``) and ``"rows"`` otherwise; either
    way ``column`` and ``times_ns`` give one entry per row.
    """

    topic: str
    schema: dict[str, Any]
    layout: str = "rows"
    raw: list[tuple[int, bytes]] = field(default_factory=list)
    encoding: str = "json"
    _decoded: list[tuple[int, dict[str, Any]]] | None = field(default=None, repr=False)

    @property
    def messages(self) -> list[tuple[int, dict[str, Any]]]:
        """``(log_time_ns, record)`` per MCAP message, JSON decoded (once); ``LogError`` if they are not JSON objects."""
        if self._decoded is None:
            if self.encoding != "json":
                raise LogError(f"channel {self.topic}: messages are {self.encoding or 'raw bytes'!r}, not JSON (not a rig log?)")
            decoded = []
            for i, (t, data) in enumerate(self.raw):
                try:
                    record = json.loads(data)
                except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError
                    raise LogError(f"channel {self.topic}: message {i} is not JSON ({exc})") from None
                if not isinstance(record, dict):
                    raise LogError(f"channel {self.topic}: message {i} is a JSON {type(record).__name__}, not an object")
                decoded.append((t, record))
            self._decoded = decoded
        return self._decoded

    @property
    def rows(self) -> int:
        """Number of rows (samples), whatever the layout."""
        if self.layout == COLUMNS:
            return len(self.column("t_ns"))
        return len(self.raw)

    def column(self, name: str) -> np.ndarray:
        """All values of field ``name``, one per row (object dtype for ragged or missing values)."""
        try:
            if self.layout == COLUMNS:
                parts = [record[name] for _, record in self.messages]
                if parts and all(is_packed(p) for p in parts):
                    return np.concatenate([unpack(p) for p in parts])
                values = [v for p in parts for v in (unpack(p) if is_packed(p) else p)]
            else:
                values = [record[name] for _, record in self.messages]
        except KeyError:
            raise LogError(f"channel {self.topic}: no field {name!r}") from None
        except (TypeError, ValueError) as exc:  # not a column block after all: a scalar, a bad packed array
            raise LogError(f"channel {self.topic}: field {name!r} is not a column ({exc})") from None
        try:
            return np.asarray(values)
        except ValueError:
            return np.asarray(values, dtype=object)

    def times_ns(self) -> np.ndarray:
        """Row times [ns]: the ``t_ns`` column of a column channel, else the MCAP log times."""
        if self.layout == COLUMNS:
            try:
                return self.column("t_ns").astype(np.int64)
            except (TypeError, ValueError):
                raise LogError(f"channel {self.topic}: t_ns is not a column of integers") from None
        return np.fromiter((t for t, _ in self.raw), dtype=np.int64, count=len(self.raw))


@dataclass
class Log:
    """A whole log: channels by topic, metadata by name, and what was damaged (None if intact)."""

    path: str
    channels: dict[str, ChannelData]
    metadata: dict[str, dict[str, Any]]
    finalized: bool
    damage: str | None = None
    damaged: list[Damage] = field(default_factory=list)

    def channel(self, topic: str) -> ChannelData:
        """The channel ``topic`` (LogError naming the topics present if absent)."""
        if topic not in self.channels:
            raise LogError(f"{self.path}: no channel {topic!r} (has: {', '.join(sorted(self.channels))})")
        return self.channels[topic]

    def meta(self, name: str) -> dict[str, Any]:
        """Metadata record ``name`` with JSON values decoded."""
        if name not in self.metadata:
            raise LogError(f"{self.path}: no metadata {name!r} (has: {', '.join(sorted(self.metadata))})")
        return self.metadata[name]


def _decode_meta(data: dict[str, str]) -> dict[str, Any]:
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
    """The whole file at ``path`` (``LogError`` in one line if it is missing, a folder or unreadable)."""
    path = Path(path)
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise LogError(f"{path}: no such log file") from None
    except IsADirectoryError:
        raise LogError(f"{path}: is a folder, not a log file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror or exc})") from None


def scan(path: str | Path) -> mcapscan.Scan:
    """The damage-tolerant walk of the log at ``path``; ``LogError`` if nothing in it is MCAP."""
    found = mcapscan.scan(read_bytes(path))
    if not found.channels and not found.records and (found.header is None or not found.finalized):
        what = "; ".join(str(d) for d in found.damage) or "no records after the header"
        raise LogError(f"{path}: not a readable MCAP log ({what})")
    return found


def read(path: str | Path) -> Log:
    """Read a log; never raises on damage after the start (see ``Log.damaged``)."""
    found = scan(path)
    by_id: dict[int, ChannelData] = {}
    for channel_id, channel in found.channels.items():
        schema = found.schemas.get(channel.schema_id)
        try:
            schema_doc = json.loads(schema.data) if schema is not None and schema.encoding == "jsonschema" and schema.data else {}
        except ValueError:
            schema_doc = {}
        if not isinstance(schema_doc, dict):
            schema_doc = {}
        by_id[channel_id] = ChannelData(channel.topic, schema_doc, channel.metadata.get(LAYOUT_KEY, "rows"), encoding=channel.message_encoding)
    for message in found.messages:
        by_id[message.channel_id].raw.append((message.log_time, message.data))
    metadata = {record.name: _decode_meta(record.metadata) for record in found.metadata}
    lines = [str(d) for d in found.damage]
    if not found.finalized:
        lines.append("log was not finalized (no footer): recording was interrupted")
    return Log(str(path), {c.topic: c for c in by_id.values()}, metadata, found.finalized, "; ".join(lines) or None, list(found.damage))
