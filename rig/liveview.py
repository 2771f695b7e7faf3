"""A run as a rerun recording: live from the log writer process (``rig run --view``), or afterwards (``rig view``).

One entity layout for both (``RerunSink``):

- ``<topic>/<field>``: a time series (``Scalars``) per numeric or boolean
  field of every rig channel — ``/sensors`` angles and rates,
  ``/commands``, ``/experiment/<name>`` references and excitation,
  ``/loop/timing`` (start error, compute time) and each device's samples;
- ``/events``: ``TextLog``;
- ``/attitude/<rig>/<joint>/…``: the encoders' joint chain as nested
  ``Transform3D`` (``rig.attitude``) with a bar on the last joint, and
  ``/attitude/<imu>/…`` the IMU's own estimate beside it (shifted 1 m along
  y), so the two orientations are seen side by side in one 3D view.

Timelines: ``t`` (run time, a duration) and ``log_time`` (wall clock). Data
goes in columns, one ``send_columns`` per field per block of rows (a quarter
second of a run, at least 250 rows in lockstep; or a whole log), never a call per sample. All of it runs
outside the control loop: live, in the log writer process, which already
receives every row. rerun's analytics are kept off (``rig.rerunenv``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from rig import outputs, rerunenv, wellknown
from rig.errors import OutputError

TRANSFORM_PREFIX = "/tf/"
ATTITUDE = "/attitude/"
SIDE_BY_SIDE_M = 1.0


def has_display() -> bool:
    """An X or Wayland display to open the viewer on."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def live_recording(log_path: str | os.PathLike[str], overwrite: bool = False) -> Path | None:
    """Where ``rig run --view`` records: None when a viewer opens (a display), else the log's name with ``.rrd``.

    The path is checked as an output (``rig.outputs.check``, option ``--view``) before the run starts: not the log
    itself (an ``--out`` ending in ``.rrd``), not a folder, not an existing file unless ``overwrite``.
    """
    if has_display():
        return None
    log = Path(log_path)
    rrd = log.with_suffix(".rrd")
    if rrd.absolute() == log.absolute():
        raise OutputError("--view", rrd, "would be the log itself (--out ends in .rrd); give --out a .mcap name")
    return outputs.check(rrd, "--view", overwrite)


def entity_of_transform(topic: str) -> str:
    """``/tf/gimbal/yaw/roll`` → ``/attitude/gimbal/yaw/roll``."""
    return ATTITUDE + topic[len(TRANSFORM_PREFIX):]


class RerunSink:
    """Channels and blocks of rows → a rerun recording stream, in the layout above."""

    def __init__(self, recording: Any, origin_ns: int) -> None:
        import rerun as rr

        self.rr = rr
        self.rec = recording
        self.origin_ns = origin_ns
        self.channels: dict[str, tuple[str, dict[str, str]]] = {}  # topic → (kind, fields)
        self._roots: list[str] = []
        self._bodies: set[str] = set()

    def channel(self, topic: str, kind: str, fields: Mapping[str, str]) -> None:
        """Register a channel before its rows."""
        self.channels[topic] = (kind, dict(fields))

    def _times(self, t_ns: np.ndarray) -> list[Any]:
        rr = self.rr
        return [rr.TimeColumn("t", duration=t_ns.astype("timedelta64[ns]")),  # integer ns: float seconds lose ~0.3 µs of epoch
                rr.TimeColumn("log_time", timestamp=(self.origin_ns + t_ns).astype("datetime64[ns]"))]

    def rows(self, topic: str, block: Mapping[str, Any]) -> None:
        """Send a block of rows of ``topic`` (``t_ns`` and every field as columns)."""
        rr = self.rr
        kind, fields = self.channels[topic]
        t_ns = np.asarray(block["t_ns"], dtype=np.int64)
        if not len(t_ns):
            return
        times = self._times(t_ns)
        if kind == wellknown.LOG:
            rr.send_columns(topic, indexes=times, columns=rr.TextLog.columns(
                text=[str(m) for m in block["message"]], level=[str(v).upper() for v in block["level"]]), recording=self.rec)
        elif kind == wellknown.TRANSFORM:
            entity = entity_of_transform(topic)
            self._statics(entity)
            q = np.column_stack([np.asarray(block[f"rotation.{a}"], dtype=np.float64) for a in ("x", "y", "z", "w")])
            rr.send_columns(entity, indexes=times, columns=rr.Transform3D.columns(quaternion=q), recording=self.rec)
        else:
            for name, jtype in fields.items():
                if name != "t_ns" and jtype in ("number", "integer", "boolean") and name in block:
                    values = np.asarray(block[name], dtype=np.float64)
                    rr.send_columns(f"{topic}/{name}", indexes=times, columns=rr.Scalars.columns(scalars=values), recording=self.rec)

    def _statics(self, entity: str) -> None:
        """Once per transform entity: its root's place in the 3D view; a bar on the last joint of a chain."""
        rr = self.rr
        root = "/".join(entity.split("/")[:3])
        if root not in self._roots:
            rr.log(root, rr.Transform3D(translation=[0.0, SIDE_BY_SIDE_M * len(self._roots), 0.0]), static=True, recording=self.rec)
            self._roots.append(root)
        transforms = [entity_of_transform(t) for t, (k, _) in self.channels.items() if k == wellknown.TRANSFORM]
        leaf = not any(other.startswith(entity + "/") for other in transforms)
        if leaf and entity not in self._bodies:
            rr.log(f"{entity}/body", rr.Boxes3D(half_sizes=[[0.4, 0.05, 0.02]], colors=[[200, 120, 40]]), static=True, recording=self.rec)
            self._bodies.add(entity)


def recording(application_id: str = "rig", recording_id: str | None = None) -> Any:
    """A rerun recording stream, analytics off."""
    rerunenv.quiet_here()
    import rerun as rr

    return rr.RecordingStream(application_id, recording_id=recording_id)


class LiveView:
    """The log writer process's viewer: streams into an ``.rrd``, or opens a rerun viewer.

    ``options``: ``rrd`` (path of the file to write, as ``live_recording`` gave it; None opens a viewer),
    ``origin_ns`` (the run's t = 0, epoch ns), ``name``.
    """

    def __init__(self, options: Mapping[str, Any]) -> None:
        self.rec = recording(recording_id=options.get("name"))
        if options.get("rrd") is None:
            self.rec.spawn()
            self.target = "viewer"
        else:
            self.rec.save(str(options["rrd"]))
            self.target = str(options["rrd"])
        self.sink = RerunSink(self.rec, int(options.get("origin_ns", 0)))

    def channel(self, topic: str, kind: str, fields: Mapping[str, str]) -> None:
        self.sink.channel(topic, kind, fields)

    def origin(self, origin_ns: int) -> None:
        self.sink.origin_ns = origin_ns

    def publish(self, target: Path, overwrite: bool) -> None:
        """Give the recording file its final name ``target`` (it was written under a temporary one; it goes on being
        written there: the file is open)."""
        if self.target != "viewer":
            outputs.publish(Path(self.target), target, "--view", overwrite)
            self.target = str(target)

    def rows(self, topic: str, block: Mapping[str, Any]) -> None:
        self.sink.rows(topic, block)

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


def write_log(log: Any, rrd: str | Path | None) -> str:
    """The whole log ``log`` (``rig.logread.Log``) as one recording: to ``rrd``, else a viewer if there is a display, else next to the log."""
    rec = recording(recording_id=Path(log.path).stem)
    if rrd is None and has_display():
        rec.spawn()
        target = "viewer"
    else:
        target = str(rrd or Path(log.path).with_suffix(".rrd"))
        rec.save(target)
    sink = RerunSink(rec, log.origin_epoch_ns())
    channels = {topic: ch for topic, ch in log.channels.items() if getattr(ch, "kind", "rows") != "foreign" and hasattr(ch, "fields")}
    for topic, ch in channels.items():
        sink.channel(topic, ch.kind, ch.fields)
    for topic, ch in channels.items():
        if ch.rows:
            sink.rows(topic, {name: ch.column(name) for name in ch.fields})
    rec.flush()
    rec.disconnect()
    return target
