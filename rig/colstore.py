"""The columnar copy of a log: each channel's rows as numpy columns, in MCAP attachments.

Per-sample Protobuf messages are what other tools read; reading 600 000 of
them back in Python takes seconds. So the writer process also keeps every
channel's rows as columns and writes them, a segment at a time
(``SEGMENT_ROWS`` rows, and the rest at finalize), as attachments named
``rig.columns<topic>@<first row>+<rows>``: an ``.npz`` (numpy's own format, no
pickles) compressed with zstd. ``rig.logread`` uses them when the log is
finalized, intact and its segments cover every message of every channel
(counted against the summary's statistics); otherwise it decodes the messages.

Numeric and boolean fields are plain arrays; strings are unicode arrays;
``array`` fields (a list per row) are stored as ``NAME#values`` (all values,
float64) and ``NAME#lengths`` (values per row).
"""

from __future__ import annotations

import io
import re
import zipfile
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import zstandard

PREFIX = "rig.columns"
MEDIA_TYPE = "application/vnd.rig.columns+npz+zstd"
SEGMENT_ROWS = 1 << 16
_NAME = re.compile(r"^rig\.columns(?P<topic>/.*)@(?P<first>\d+)\+(?P<rows>\d+)$")
DTYPES = {"number": np.float64, "integer": np.int64, "boolean": np.bool_}
_FILL = {"number": np.nan, "integer": 0, "boolean": False, "string": ""}


def attachment_name(topic: str, first_row: int, rows: int) -> str:
    """The attachment name of the segment of ``topic`` holding ``rows`` rows from row ``first_row`` on."""
    return f"{PREFIX}{topic}@{first_row}+{rows}"


def parse_name(name: str) -> tuple[str, int, int] | None:
    """``(topic, first row, rows)`` of a segment's attachment name, or None if it is not one."""
    found = _NAME.match(name)
    return (found["topic"], int(found["first"]), int(found["rows"])) if found else None


def _column(values: Any, jtype: str) -> np.ndarray:
    """One field of a block as an array of its type (None → NaN, 0, False or "")."""
    if jtype in DTYPES:
        try:
            return np.asarray(values, dtype=DTYPES[jtype]).reshape(-1)
        except (TypeError, ValueError):
            return np.asarray([_FILL[jtype] if v is None else v for v in values], dtype=DTYPES[jtype])
    return np.asarray(["" if v is None else str(v) for v in values], dtype=str)


class ColumnBuffer:
    """Rows of one channel gathered as columns: ``append`` blocks, ``take`` a segment."""

    def __init__(self, fields: Mapping[str, str]) -> None:
        self.fields = dict(fields)  # name → JSON type
        self.first_row = 0  # row number of the buffer's first row within the channel
        self._parts: dict[str, list[Any]] = {name: [] for name in self.fields}
        self.rows = 0

    def append(self, block: Mapping[str, Any], n: int) -> None:
        """Add ``n`` rows: ``block`` maps each field to its ``n`` values."""
        for name, jtype in self.fields.items():
            values = block.get(name)
            if values is None:
                values = [None] * n
            if jtype == "array":
                rows = [np.asarray(v if v is not None else (), dtype=np.float64).reshape(-1) for v in values]
                self._parts[name].append(rows)
            else:
                self._parts[name].append(_column(values, jtype))
        self.rows += n

    def take(self) -> tuple[int, dict[str, np.ndarray]]:
        """``(first row, arrays)`` of everything buffered; the buffer then starts after it."""
        out: dict[str, np.ndarray] = {}
        for name, jtype in self.fields.items():
            parts = self._parts[name]
            if jtype == "array":
                rows = [r for part in parts for r in part]
                out[f"{name}#lengths"] = np.fromiter((len(r) for r in rows), dtype=np.int64, count=len(rows))
                out[f"{name}#values"] = np.concatenate(rows) if rows else np.zeros(0)
            else:
                out[name] = np.concatenate(parts) if parts else _column([], jtype)
            self._parts[name] = []
        first = self.first_row
        self.first_row += self.rows
        self.rows = 0
        return first, out


def pack(arrays: Mapping[str, np.ndarray]) -> bytes:
    """A segment's bytes: ``.npz`` of ``arrays``, zstd-compressed.

    The archive is written member by member, as ``np.savez`` does, because ``np.savez(buf, **arrays)`` takes a
    field named ``file`` or ``allow_pickle`` (a channel name a rig file may choose) for its own argument."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED, allowZip64=True) as archive:
        for name, array in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(array), allow_pickle=False)
    return zstandard.ZstdCompressor(level=3).compress(buf.getvalue())


def unpack(data: bytes) -> dict[str, np.ndarray]:
    """The arrays of a segment (``ValueError`` if it is not one)."""
    try:
        raw = zstandard.ZstdDecompressor().decompress(data)
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            return {name: npz[name] for name in npz.files}
    except (zstandard.ZstdError, OSError, ValueError, EOFError) as exc:
        raise ValueError(f"not a column segment ({exc})") from None


def join(segments: Sequence[Mapping[str, np.ndarray]], fields: Mapping[str, str]) -> dict[str, np.ndarray]:
    """One array per field from consecutive segments; ``array`` fields become (rows, n) arrays, or object arrays if ragged.

    No segments (a channel without rows has none) gives each field empty, of its type."""
    segments = segments or [ColumnBuffer(fields).take()[1]]
    out: dict[str, np.ndarray] = {}
    for name, jtype in fields.items():
        if jtype != "array":
            out[name] = np.concatenate([s[name] for s in segments])
            continue
        lengths = np.concatenate([s[f"{name}#lengths"] for s in segments])
        values = np.concatenate([s[f"{name}#values"] for s in segments])
        if len(lengths) and (lengths == lengths[0]).all():
            out[name] = values.reshape(len(lengths), int(lengths[0]))
        else:
            rows = np.empty(len(lengths), dtype=object)
            rows[:] = np.split(values, np.cumsum(lengths)[:-1]) if len(lengths) else []
            out[name] = rows
    return out
