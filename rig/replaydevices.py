"""The ``replay`` backend's devices: a log's sensor samples delivered again at their logged times, on a virtual clock.

A ``Recording`` is what a log says each device delivered: the channels the
run exported (the ``channels`` metadata, ``ChannelSpec`` dicts), the loop's
cycle times and the sensor values each cycle saw (``/sensors``), and each
device's sample arrival times (the ``t_ns`` of ``/devices/<name>/sample``, the
host receive time). A ``ReplayDevice`` stands in for one of the rig's devices:
it exports that device's logged channels, and each ``poll()`` returns the
samples the logged cycle of this tick took, carrying that cycle's values —
exactly what the experiment's sensor view held then, with the same ages and
``updated`` flags. The cycle that took a sample is the first one that had not
ended when it was received: on a virtual clock a cycle takes no time, so it is
the first cycle at or after the arrival; on a wall clock a cycle ends at its
scheduled time + its start error + its compute time (``/loop/timing``), and a
sample read during the cycle (a polled reply, a stream read as it comes) is
stamped after the cycle's scheduled time. Commands written to it are counted;
the run's ``/commands`` channel records them as on any backend.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.device import ChannelSpec, DeviceHealth, DeviceSample, EventQueue, StreamingDevice, stale_limit_s
from rig import logmeta
from rig.clock import VIRTUAL_BACKENDS, VirtualClock
from rig.config import RigConfig
from rig.errors import ConfigError, LogError

RAW_TITLE = "rig.ReplaySample"


def logged_specs(log: Any) -> list[ChannelSpec]:
    """The channels the run exported: the ``specs`` of the log's ``channels`` metadata, each a ``ChannelSpec``
    (``rig.logmeta``: a malformed one is a ``MetadataError`` naming ``specs[i].KEY``); a log without that record
    predates replay (``LogError``)."""
    if "channels" not in log.metadata:
        raise LogError(f"{log.path}: no metadata 'channels' (the channels the run exported): the log predates replay")
    return list(logmeta.load(log, "channels", tuple[ChannelSpec, ...], "specs"))


def field_name(channel: str, unit: str) -> str:
    """Log field of a channel value (as ``rig.session.field_name``; imported lazily there to avoid a cycle)."""
    from rig.session import field_name as session_field_name

    return session_field_name(channel, unit)


@dataclass(frozen=True)
class Recording:
    """A log's sensor side: ``specs`` exported; ``cycle_ns`` [ns since run start]; ``values[channel]`` per cycle;
    ``arrivals[device]`` sample receive times [ns]; ``ended_ns`` per cycle, when it had taken its last sample [ns]
    (its end on a wall clock, its scheduled time on a virtual one); ``spanned_ticks``, the ticks the run's loop spanned
    (its summary's ``timing.ticks``: more than its cycles when it skipped some, the last ones included), or None."""

    specs: list[ChannelSpec]
    cycle_ns: np.ndarray
    values: dict[str, np.ndarray]
    arrivals: dict[str, np.ndarray]
    ended_ns: np.ndarray
    spanned_ticks: int | None = None

    @classmethod
    def from_log(cls, log: Any, devices: list[str]) -> "Recording":
        """Read it from ``log`` (``rig.logread.Log``) for the rig's ``devices``; ``LogError`` if the log lacks a part."""
        specs = logged_specs(log)
        sensors = log.channel("/sensors")
        values = {s.name: sensors.column(field_name(s.name, s.unit)).astype(float) for s in specs if s.direction == "sensor"}
        arrivals = {name: log.channel(f"/devices/{name}/sample").column("t_ns").astype(np.int64) for name in devices}
        cycle_ns = sensors.column("t_ns").astype(np.int64)
        timing = log.metadata.get("timing")
        spanned = timing.get("ticks") if isinstance(timing, dict) and isinstance(timing.get("ticks"), int) else None
        return cls(specs, cycle_ns, values, arrivals, cycle_ends_ns(log, cycle_ns), spanned)


def cycle_ends_ns(log: Any, cycle_ns: np.ndarray) -> np.ndarray:
    """When each cycle at ``cycle_ns`` [ns] had taken its samples: on a wall-clock backend its end, scheduled time +
    ``start_error_ns`` + ``compute_ns`` of its ``/loop/timing`` row (a cycle without one, lost to damage: its scheduled
    time); on a virtual clock (lockstep, replay), where a cycle takes no time, its scheduled time."""
    backend = log.metadata.get("run", {}).get("backend") if isinstance(log.metadata.get("run"), dict) else None
    if backend in VIRTUAL_BACKENDS or "/loop/timing" not in log.channels:
        return cycle_ns
    timing = log.channel("/loop/timing")
    t_ns = timing.column("t_ns").astype(np.int64)
    if len(t_ns) == 0:
        return cycle_ns
    took = timing.column("start_error_ns").astype(np.int64) + timing.column("compute_ns").astype(np.int64)
    at = np.minimum(np.searchsorted(t_ns, cycle_ns), len(t_ns) - 1)
    ended = cycle_ns + np.where(t_ns[at] == cycle_ns, took[at], 0)
    return np.maximum.accumulate(ended)  # a cycle starts once the one before has ended (a lost row's fallback may not)


class ReplayDevice(StreamingDevice):
    """One rig device played back from a ``Recording`` on ``clock`` (see module docstring)."""

    transport = None

    def __init__(self, cfg: RigConfig, name: str, recording: Recording, clock: VirtualClock) -> None:
        device = cfg.devices[name]
        own = {s.name for s in cfg.device_exports(name)}
        self.name = name
        self.rate_hz = device.rate_hz
        self.stale_s = stale_limit_s(device.rate_hz, cfg.rate_hz, device.timeout_ms, device.stale_ms)
        self.health = DeviceHealth()
        self.events = EventQueue()
        self._specs = [s for s in recording.specs if s.name in own]
        self._sensors = [s.name for s in self._specs if s.direction == "sensor"]
        self.raw_title = RAW_TITLE
        self.raw_fields = {"t_ns": ("integer", "logged host receive time [ns since run start]")}
        for spec in self._specs:
            if spec.direction == "sensor":
                self.raw_fields[field_name(spec.name, spec.unit)] = ("number", f"{spec.name} [{spec.unit}] as logged")
        self._recording = recording
        self._arrivals = recording.arrivals[name]
        # the cycle that took each arrival: the first one that had not ended when it came
        self._row = np.searchsorted(recording.ended_ns, self._arrivals, side="left")
        self._next = 0
        self._clock = clock

    def exports(self) -> list[ChannelSpec]:
        """This device's channels as the log recorded them."""
        return list(self._specs)

    def open(self) -> None:
        """Nothing to hand-shake: start from the first logged sample."""
        self._next = 0

    def poll(self) -> list[DeviceSample]:
        """The samples that the logged cycle of this tick, or an earlier one, took, oldest first."""
        now, out = self._clock.now_ns(), []
        values, cycle_ns = self._recording.values, self._recording.cycle_ns
        while self._next < len(self._arrivals):
            row = int(self._row[self._next])
            if row >= len(cycle_ns):  # arrived after the last logged cycle: no cycle took it
                self._next = len(self._arrivals)
                break
            if cycle_ns[row] > now:
                break
            t_rx = int(self._arrivals[self._next])
            self._next += 1
            sample = {name: float(values[name][row]) for name in self._sensors}
            raw: dict[str, Any] = {"t_ns": t_rx}
            raw.update({field_name(s.name, s.unit): sample[s.name] for s in self._specs if s.direction == "sensor"})
            out.append(DeviceSample(t_rx, None, sample, raw))
        self.health.samples += len(out)
        return out

    def write(self, commands: Mapping[str, float]) -> None:
        """Count the cycle's commands (``/commands`` logs them)."""
        self.health.commands += 1

    def close(self) -> None:
        """Nothing to release."""


def source_of(document: dict[str, Any]) -> str:
    """The log a replay document plays back (its ``replay.source``); ``ConfigError`` naming ``--backend`` without one."""
    source = document.get("replay", {}).get("source") if isinstance(document.get("replay"), dict) else None
    if not source:
        raise ConfigError("--backend", "replay plays a log back: use `rig replay LOG --mode controller`")
    return str(source)
