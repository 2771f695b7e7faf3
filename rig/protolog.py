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
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import Descriptor, FileDescriptor

FDP = descriptor_pb2.FieldDescriptorProto
PROTO_TYPES = {"number": FDP.TYPE_DOUBLE, "integer": FDP.TYPE_INT64, "boolean": FDP.TYPE_BOOL, "string": FDP.TYPE_STRING,
               "array": FDP.TYPE_DOUBLE}
DEFAULTS = {"number": math.nan, "integer": 0, "boolean": False, "string": "", "array": ()}
FIELDS_KEY = "rig.fields"  # channel metadata: JSON [[rig name, JSON type, unit, description], ...] in field order
TITLE_KEY = "rig.title"
UNIT = re.compile(r"\[([^\]\s]+)")  # the first bracketed word of a description: its unit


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
