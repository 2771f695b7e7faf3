"""Protobuf message types of log channels, built at run time from their field descriptions.

A rig channel is described as ``fields``: name → (JSON type, description with
unit) — what devices export (``drivers.device``) and experiments declare
(``record_fields``). ``RowType`` turns that into one small proto3 message type
(a ``FileDescriptorProto`` made with ``descriptor_pb2``, no ``.proto`` file):
``number`` → ``double``, ``integer`` → ``int64``, ``boolean`` → ``bool``,
``string`` → ``string``, ``array`` → ``repeated double``; field numbers follow
the declared order, each field's description (with its unit) is its comment.
Rig field names may hold characters protobuf names may not (``imu.gyro_x_rad_s``):
the schema uses a sanitized name, and the channel metadata
(``channel_metadata``) keeps the rig names, types, units and descriptions in
field order, which is how ``rig.logread`` maps them back.

The MCAP schema of a channel is the serialized ``FileDescriptorSet`` of its
file and dependencies (``descriptor_set``), as Foxglove, rerun and
``mcap-protobuf-support`` expect. ``message_class`` rebuilds a class from such
a schema (the reader's side).

``RowType.encode_block`` encodes a whole block of rows (columns, as
``rig.columns`` sends them) at once, with NumPy, straight to the wire format —
no message object per row: a proto3 message of ``double``, ``int64`` and
``bool`` fields is, per field present, its tag and then 8 little-endian bytes
(``double``, present unless all 64 bits are 0: -0.0 and NaN are written) or a
varint (``int64`` as two's complement, ``bool`` as 1; present unless 0 or
False). Those bytes are the same as ``encode`` gives row by row (tested against
``SerializeToString``); a block with a ``string`` or ``array`` field, or a column
NumPy cannot take as its type exactly (``None``, a float in an ``integer``
field), is encoded row by row.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import Descriptor, FileDescriptor

FDP = descriptor_pb2.FieldDescriptorProto
PROTO_TYPES = {"number": FDP.TYPE_DOUBLE, "integer": FDP.TYPE_INT64, "boolean": FDP.TYPE_BOOL, "string": FDP.TYPE_STRING,
               "array": FDP.TYPE_DOUBLE}
DEFAULTS = {"number": math.nan, "integer": 0, "boolean": False, "string": "", "array": ()}
FIELDS_KEY = "rig.fields"  # channel metadata: JSON [[rig name, JSON type, unit, description], ...] in field order
TITLE_KEY = "rig.title"
UNIT = re.compile(r"\[([^\]\s,]+)[\]\s]")  # the first bracketed word of a description: its unit ("[−π, π)" is not one)


def unit_of(description: str) -> str:
    """The unit in a field description (``"elevation [rad], ..."`` → ``rad``; ``""`` if none)."""
    found = UNIT.search(description)
    return found.group(1) if found else ""


def proto_name(name: str) -> str:
    """A protobuf-legal field name for rig field ``name`` (``imu.gyro_x_rad_s`` → ``imu_gyro_x_rad_s``)."""
    clean = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return clean if clean and not clean[0].isdigit() else "f_" + clean


def _split_title(title: str) -> tuple[str, str]:
    """``rig.Sensors`` → (``rig``, ``Sensors``); a title without a package goes to ``rig``."""
    package, _, message = title.rpartition(".")
    message = re.sub(r"[^A-Za-z0-9_]", "_", message) or "Record"
    return (re.sub(r"[^A-Za-z0-9_.]", "_", package) or "rig"), message


def descriptor_set(file: FileDescriptor) -> bytes:
    """Serialized ``FileDescriptorSet`` of ``file`` and its dependencies (dependencies first)."""
    out = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(f: FileDescriptor) -> None:
        for dep in f.dependencies:
            if dep.name not in seen:
                seen.add(dep.name)
                add(dep)
        f.CopyToProto(out.file.add())

    add(file)
    return out.SerializeToString()


VARINT_BYTES = 10  # the longest varint: a negative int64
_SHIFTS = np.arange(0, 7 * VARINT_BYTES, 7, dtype=np.uint64)
_THRESHOLDS = np.left_shift(np.uint64(1), _SHIFTS[1:])  # a value ≥ 2**(7k) takes more than k bytes
_FIXED64, _VARINT = 1, 0  # wire types
_KINDS = {"number": "fiu", "integer": "iu", "boolean": "b"}  # NumPy kinds a column may have to be encoded as a block


def varint(value: int) -> bytes:
    """The protobuf varint of a non-negative ``value``."""
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _varints(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(bytes (n, width), lengths)``: the varints of the uint64 values ``u``, ``width`` the longest of them."""
    lengths = np.searchsorted(_THRESHOLDS, u, side="right") + 1
    width = int(lengths.max()) if len(u) else 1
    groups = ((u[:, None] >> _SHIFTS[None, :width]) & np.uint64(0x7F)).astype(np.uint8)
    groups[_COLUMNS[None, :width] < (lengths[:, None] - 1)] |= 0x80
    return groups, lengths


_COLUMNS = np.arange(64)


class RowType:
    """The message type of one rig channel: ``encode(row)`` → bytes, ``schema`` for MCAP, ``metadata`` for the channel."""

    def __init__(self, topic: str, title: str, fields: Mapping[str, tuple[str, str]]) -> None:
        self.topic = topic
        self.title = title
        self.fields = {name: (jtype if jtype in PROTO_TYPES else "string", desc) for name, (jtype, desc) in fields.items()}
        names = [proto_name(n) for n in self.fields]
        if len(set(names)) != len(names):
            raise ValueError(f"{topic}: field names {list(self.fields)} collide once made protobuf names")
        package, message = _split_title(title)
        file = descriptor_pb2.FileDescriptorProto(name=f"{package.replace('.', '/')}/{message}.proto", package=package, syntax="proto3")
        msg = file.message_type.add(name=message)
        for number, ((name, (jtype, desc)), pname) in enumerate(zip(self.fields.items(), names), start=1):
            label = FDP.LABEL_REPEATED if jtype == "array" else FDP.LABEL_OPTIONAL
            msg.field.add(name=pname, number=number, type=PROTO_TYPES[jtype], label=label, json_name=name)
            location = file.source_code_info.location.add(path=[4, 0, 2, number - 1], span=[0, 0, 0])
            location.leading_comments = f" {name}: {desc}"
        pool = descriptor_pool.DescriptorPool()
        pool.Add(file)
        self.descriptor: Descriptor = pool.FindMessageTypeByName(f"{package}.{message}")
        self.cls = message_factory.GetMessageClass(self.descriptor)
        self.full_name = self.descriptor.full_name
        self.schema = descriptor_pb2.FileDescriptorSet(file=[file]).SerializeToString()  # with the comments
        self._names = list(zip(self.fields, names, (jtype for jtype, _ in self.fields.values())))
        wire = {"number": _FIXED64, "integer": _VARINT, "boolean": _VARINT}
        self._block = None if any(jtype not in wire for jtype, _ in self.fields.values()) else [
            (name, jtype, varint(number << 3 | wire[jtype])) for number, (name, (jtype, _)) in enumerate(self.fields.items(), start=1)]

    def metadata(self) -> dict[str, str]:
        """Channel metadata: the rig field names, types, units and descriptions in field order, and the title."""
        table = [[name, jtype, unit_of(desc), desc] for name, (jtype, desc) in self.fields.items()]
        return {FIELDS_KEY: json.dumps(table, ensure_ascii=False), TITLE_KEY: self.title}

    def encode(self, row: Mapping[str, Any]) -> bytes:
        """One row as a serialized message (missing or None values: NaN for numbers, the type's zero otherwise)."""
        kwargs = {}
        for name, pname, jtype in self._names:
            value = row.get(name)
            kwargs[pname] = DEFAULTS[jtype] if value is None else (value if jtype != "string" else str(value))
        return self.cls(**kwargs).SerializeToString()

    def _column(self, values: Any, jtype: str, n: int) -> np.ndarray | None:
        """``values`` as an array of the field's type, or None if it is not exactly one (then the block goes row by row)."""
        if values is None:
            return np.full(n, DEFAULTS[jtype], dtype={"number": np.float64, "integer": np.int64, "boolean": np.bool_}[jtype])
        array = np.ascontiguousarray(values)
        if array.shape != (n,) or array.dtype.kind not in _KINDS[jtype]:
            return None
        if jtype == "number":
            return array.astype(np.float64, copy=False)
        if jtype == "integer":
            if array.dtype.kind == "u" and array.dtype.itemsize == 8 and n and int(array.max()) > np.iinfo(np.int64).max:
                return None
            return array.astype(np.int64, copy=False)
        return array

    def block_matrix(self, block: Mapping[str, Any], n: int, prefix: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``n`` rows given as columns (``block``: field → n values) as ``(matrix, keep, lengths)``, or None if they
        cannot be encoded as a block (see the module's docstring).

        Row ``i``'s serialized message is ``matrix[i, prefix:][keep[i, prefix:]]`` (``lengths[i]`` bytes), so
        ``matrix[keep]`` is every message one after the other; the first ``prefix`` columns (kept) are the
        caller's, to fill with whatever goes before each message.
        """
        if self._block is None:
            return None
        columns = [self._column(block.get(name), jtype, n) for name, jtype, _ in self._block]
        if any(c is None for c in columns):
            return None
        parts = []  # (column offset, tag, value bytes (n, w) or None, present, varint lengths or None)
        width = prefix
        for (name, jtype, tag), column in zip(self._block, columns):
            if jtype == "number":
                values, present, sizes = column.astype("<f8", copy=False).view(np.uint8).reshape(n, 8), column.view(np.uint64) != 0, None
            elif jtype == "integer":
                values, sizes = _varints(column.view(np.uint64))
                present = column != 0
            else:
                values, present, sizes = None, column.astype(bool, copy=False), None
                tag += b"\x01"
            parts.append((width, tag, values, present, sizes))
            width += len(tag) + (0 if values is None else values.shape[1])
        matrix = np.empty((n, width), dtype=np.uint8)
        keep = np.empty((n, width), dtype=bool)
        keep[:, :prefix] = True
        lengths = np.zeros(n, dtype=np.int64)
        for offset, tag, values, present, sizes in parts:
            end = offset + len(tag)
            matrix[:, offset:end] = np.frombuffer(tag, dtype=np.uint8)
            keep[:, offset:end] = present[:, None]
            if values is not None:
                w = values.shape[1]
                matrix[:, end:end + w] = values
                if sizes is None:
                    keep[:, end:end + w] = present[:, None]
                    lengths += present * (len(tag) + w)
                else:
                    keep[:, end:end + w] = (_COLUMNS[None, :w] < sizes[:, None]) & present[:, None]
                    lengths += present * (len(tag) + sizes)
            else:
                lengths += present * len(tag)
        return matrix, keep, lengths

    def encode_block(self, block: Mapping[str, Any], n: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` rows given as columns (``block``: field → n values) as serialized messages: ``(bytes, lengths)``.

        ``bytes`` (uint8) holds the messages one after the other, ``lengths`` their sizes:
        the same bytes as ``encode`` of each row.
        """
        encoded = self.block_matrix(block, n)
        if encoded is None:
            listed = {name: (v.tolist() if isinstance(v, np.ndarray) else list(v)) for name, v in block.items()}
            messages = [self.encode({name: values[i] for name, values in listed.items()}) for i in range(n)]
            return np.frombuffer(b"".join(messages), dtype=np.uint8), np.fromiter(map(len, messages), dtype=np.int64, count=n)
        matrix, keep, lengths = encoded
        return matrix[keep], lengths


def message_class(schema_name: str, schema_data: bytes) -> Any:
    """The message class named ``schema_name`` from a serialized ``FileDescriptorSet`` (``KeyError``/``TypeError`` if absent or bad)."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    pending = {f.name: f for f in fds.file}

    def add(f: descriptor_pb2.FileDescriptorProto) -> None:
        for dep in f.dependency:
            if dep in pending:
                add(pending.pop(dep))
        pool.Add(f)

    while pending:
        add(pending.popitem()[1])
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def field_table(metadata: Mapping[str, str]) -> list[tuple[str, str, str, str]] | None:
    """``(rig name, JSON type, unit, description)`` per field number of a channel's metadata, or None if it has none."""
    try:
        table = json.loads(metadata[FIELDS_KEY])
        return [(str(a), str(b), str(c), str(d)) for a, b, c, d in table]
    except (KeyError, ValueError, TypeError):
        return None
