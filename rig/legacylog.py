"""Logs of the previous format (schema version 1): JSON messages, per-cycle channels as column blocks.

Before Protobuf (``rig.log_process`` ``SCHEMA_VERSION`` 2), every channel was
JSON with a JSON Schema; per-cycle channels (``layout = "columns"`` in the
channel metadata) held up to a quarter second of rows per message, numeric
fields packed as ``{"dtype", "shape", "base64"}`` (``unpack``), and
``log_time`` counted from the run start. ``JsonChannel`` reads such a channel
with the same face as a Protobuf one (``rig.logread``): ``column``,
``times_ns``, ``rows``, ``messages``. A JSON channel of any other MCAP file is
read the same way, one row per message.
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rig.errors import LogError

LAYOUT_KEY = "layout"
COLUMNS = "columns"


def is_packed(value: Any) -> bool:
    """True if ``value`` is a packed numeric array ``{"dtype", "shape", "base64"}``."""
    return isinstance(value, dict) and "base64" in value and "dtype" in value


def unpack(value: dict[str, Any]) -> np.ndarray:
    """The array of a packed value."""
    return np.frombuffer(base64.b64decode(value["base64"]), dtype=np.dtype(value["dtype"])).reshape(value["shape"])


@dataclass
class JsonChannel:
    """One JSON channel: topic, JSON schema, layout and MCAP messages ``(log_time_ns, record)``.

    Message payloads are decoded on first use of ``messages``, so reading a log
    costs only the channels a caller looks at. ``layout`` is ``"columns"`` for
    channels written as column blocks and ``"rows"`` otherwise; either way
    ``column`` and ``times_ns`` give one entry per row.
    """

    topic: str
    schema: dict[str, Any]
    layout: str = "rows"
    raw: list[tuple[int, bytes]] = field(default_factory=list)
    encoding: str = "json"
    _decoded: list[tuple[int, dict[str, Any]]] | None = field(default=None, repr=False)

    @property
    def message_count(self) -> int:
        """MCAP messages of the channel (blocks, for a column channel)."""
        return len(self.raw)

    @property
    def messages(self) -> list[tuple[int, dict[str, Any]]]:
        """``(log_time_ns, record)`` per MCAP message, JSON decoded (once); ``LogError`` if they are not JSON objects."""
        if self._decoded is None:
            if self.encoding != "json":
                raise LogError(f"channel {self.topic}: messages are {self.encoding or 'raw bytes'!r}, not JSON or rig Protobuf (not a rig log?)")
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


def json_channel(topic: str, schema_encoding: str, schema_data: bytes, metadata: dict[str, str], message_encoding: str) -> JsonChannel:
    """A ``JsonChannel`` for an MCAP channel (its schema document if it has a JSON Schema)."""
    try:
        doc = json.loads(schema_data) if schema_encoding == "jsonschema" and schema_data else {}
    except ValueError:
        doc = {}
    return JsonChannel(topic, doc if isinstance(doc, dict) else {}, metadata.get(LAYOUT_KEY, "rows"), encoding=message_encoding)
