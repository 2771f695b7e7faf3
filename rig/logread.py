"""Reading rig logs: a linear MCAP read that survives truncation, into columns per channel.

The read is a single pass over the records (no reliance on the summary at the
end of the file), so a log cut short by a crash or a full disk is read up to
the damage; ``Log.damage`` then says where and why. Messages are JSON; each
channel becomes a table of numpy columns, one per field.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from rig.columns import COLUMNS, LAYOUT_KEY
from rig.errors import LogError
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
    _decoded: list[tuple[int, dict[str, Any]]] | None = field(default=None, repr=False)

    @property
    def messages(self) -> list[tuple[int, dict[str, Any]]]:
        """``(log_time_ns, record)`` per MCAP message, JSON decoded (once)."""
        if self._decoded is None:
            self._decoded = [(t, json.loads(data)) for t, data in self.raw]
        return self._decoded

    @property
    def rows(self) -> int:
        """Number of rows (samples), whatever the layout."""
        if self.layout == COLUMNS:
            return sum(_length(record["t_ns"]) for _, record in self.messages)
        return len(self.messages)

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
        try:
            return np.asarray(values)
        except ValueError:
            return np.asarray(values, dtype=object)

    def times_ns(self) -> np.ndarray:
        """Row times [ns]: the ``t_ns`` column of a column channel, else the MCAP log times."""
        if self.layout == COLUMNS:
            return self.column("t_ns").astype(np.int64)
        return np.fromiter((t for t, _ in self.messages), dtype=np.int64, count=len(self.messages))


@dataclass
class Log:
    """A whole log: channels by topic, metadata by name, and what was damaged (None if intact)."""

    path: str
    channels: dict[str, ChannelData]
    metadata: dict[str, dict[str, Any]]
    finalized: bool
    damage: str | None = None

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


def _length(value: Any) -> int:
    return int(value["shape"][0]) if is_packed(value) else len(value)


def _decode_meta(data: dict[str, str]) -> dict[str, Any]:
    out = {}
    for key, value in data.items():
        if key == "sha256":
            continue
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def read(path: str | Path) -> Log:
    """Read a log linearly; never raises on damage after the header (see ``Log.damage``)."""
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such log file")
    schemas: dict[int, dict[str, Any]] = {}
    by_id: dict[int, ChannelData] = {}
    metadata: dict[str, dict[str, Any]] = {}
    finalized = False
    damage = None
    with open(path, "rb") as f:
        reader = StreamReader(f, validate_crcs=True)
        records = reader.records
        try:
            for record in records:
                if isinstance(record, Message):
                    channel = by_id.get(record.channel_id)
                    if channel is not None:
                        channel.raw.append((record.log_time, record.data))
                elif isinstance(record, Schema):
                    schemas[record.id] = json.loads(record.data) if record.data else {}
                elif isinstance(record, Channel):
                    if record.id not in by_id:
                        layout = record.metadata.get(LAYOUT_KEY, "rows")
                        by_id[record.id] = ChannelData(record.topic, schemas.get(record.schema_id, {}), layout)
                elif isinstance(record, Metadata):
                    metadata[record.name] = _decode_meta(record.metadata)
                elif isinstance(record, Footer):
                    finalized = True
        except (McapError, EOFError, ValueError, OSError, struct.error) as exc:
            if not by_id and not metadata:
                raise LogError(f"{path}: not a readable MCAP log ({type(exc).__name__}: {exc})") from None
            damage = f"read stopped at byte {f.tell()} of {path.stat().st_size}: {type(exc).__name__}: {exc}"
    if not finalized and damage is None:
        damage = "log was not finalized (no footer): recording was interrupted"
    return Log(str(path), {c.topic: c for c in by_id.values()}, metadata, finalized, damage)
