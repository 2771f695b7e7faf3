"""Foxglove's well-known Protobuf schemas in rig logs: events as ``foxglove.Log``, attitude as ``foxglove.FrameTransform``.

Both tools give these a meaning of their own: Foxglove's Log panel and 3D
panel, rerun's ``TextLog`` and ``Transform3D``. A rig event ``{level, kind,
message}`` becomes a ``foxglove.Log`` with ``name`` = the event kind and the
level mapped onto ``foxglove.LogLevel``; its run time ``t_ns`` is its
timestamp minus the log's clock origin (``rig.logfile``: ``log_time`` =
origin + ``t_ns``). A transform carries the rotation of ``child_frame_id``
in ``parent_frame_id`` as a quaternion (no translation: the rig's joint axes
meet at one point). ``FIELDS`` gives each kind's record fields as rig reads
them back (``rig.logread``), the same names in the columnar copy.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Log_pb2 import Log
from google.protobuf.timestamp_pb2 import Timestamp

from rig.protolog import descriptor_set

LOG, TRANSFORM = "foxglove.Log", "foxglove.FrameTransform"
CLASSES = {LOG: Log, TRANSFORM: FrameTransform}
LEVELS = {"debug": Log.DEBUG, "info": Log.INFO, "warning": Log.WARNING, "error": Log.ERROR, "fatal": Log.FATAL}
LEVEL_NAMES = {v: k for k, v in LEVELS.items()} | {Log.UNKNOWN: "unknown"}
AXES = ("x", "y", "z")
FIELDS: dict[str, dict[str, str]] = {
    LOG: {"t_ns": "integer", "level": "string", "kind": "string", "message": "string"},
    TRANSFORM: {"t_ns": "integer", "parent_frame_id": "string", "child_frame_id": "string",
                **{f"translation.{a}": "number" for a in AXES}, **{f"rotation.{a}": "number" for a in (*AXES, "w")}},
}


def schema(kind: str) -> tuple[str, bytes]:
    """``(schema name, FileDescriptorSet bytes)`` of ``kind`` for an MCAP schema record."""
    cls = CLASSES[kind]
    return cls.DESCRIPTOR.full_name, descriptor_set(cls.DESCRIPTOR.file)


def _stamp(epoch_ns: int) -> Timestamp:
    return Timestamp(seconds=epoch_ns // 1_000_000_000, nanos=epoch_ns % 1_000_000_000)


def encode_log(epoch_ns: int, record: Mapping[str, Any]) -> bytes:
    """A rig event (``level``, ``kind``, ``message``) at wall time ``epoch_ns`` as a ``foxglove.Log``."""
    level = LEVELS.get(str(record.get("level", "info")), Log.UNKNOWN)
    return Log(timestamp=_stamp(epoch_ns), level=level, name=str(record.get("kind", "")),
               message=str(record.get("message", ""))).SerializeToString()


def encode_transform(epoch_ns: int, parent: str, child: str, q_xyzw: tuple[float, float, float, float]) -> bytes:
    """The rotation ``q_xyzw`` of ``child`` in ``parent`` at wall time ``epoch_ns`` as a ``foxglove.FrameTransform``."""
    m = FrameTransform(timestamp=_stamp(epoch_ns), parent_frame_id=parent, child_frame_id=child)
    m.translation.SetInParent()
    m.rotation.x, m.rotation.y, m.rotation.z, m.rotation.w = q_xyzw
    return m.SerializeToString()


def decode(kind: str, data: bytes, origin_ns: int) -> dict[str, Any]:
    """The rig record of a message of ``kind`` (``FIELDS[kind]`` keys); ``t_ns`` = its timestamp − ``origin_ns``."""
    m = CLASSES[kind].FromString(data)
    t_ns = m.timestamp.seconds * 1_000_000_000 + m.timestamp.nanos - origin_ns
    if kind == LOG:
        return {"t_ns": t_ns, "level": LEVEL_NAMES.get(m.level, "unknown"), "kind": m.name, "message": m.message}
    return {"t_ns": t_ns, "parent_frame_id": m.parent_frame_id, "child_frame_id": m.child_frame_id,
            **{f"translation.{a}": getattr(m.translation, a) for a in AXES},
            **{f"rotation.{a}": getattr(m.rotation, a) for a in (*AXES, "w")}}
