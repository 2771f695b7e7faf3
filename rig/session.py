"""One experiment run: backend + drivers + safety + fixed-rate loop + MCAP log, end to end.

Every cycle: read each device → calibrate to channel values → check the
envelope → step the experiment → clamp → write each device → add the cycle's
rows to the log's column channels. Whatever ends the run (completion, an
envelope trip, a device that stops answering, Ctrl-C/SIGTERM), outputs are
made safe and the log is finalized with the timing statistics and the reason
the run stopped.
"""

from __future__ import annotations

import datetime
import math
import platform
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mcap
import numpy as np
import scipy

import rig
from plants import registry as plant_registry
from rig import schema
from rig.backends import Backend, open_backend
from rig.columns import ColumnChannel
from rig.config import RigConfig
from rig.logfile import LogWriter, json_schema
from rig.loop import CycleTiming, TimingRecorder, TimingStats, run as run_loop
from rig.safety import Envelope

MAX_MISSED_SAMPLES = 5
BLOCKS_PER_SECOND = 4  # column blocks per channel per second of run time …
MIN_BLOCK_ROWS = 10  # … but never fewer rows than this in a block

EVENT_SCHEMA = json_schema(
    "rig.Event",
    {
        "t_ns": ("integer", "[ns since run start]"),
        "level": ("string", "info | warning | error"),
        "kind": ("string", "machine-readable event kind"),
        "message": ("string", "one human-readable line"),
    },
)
TIMING_FIELDS = {
    "t_ns": ("integer", "scheduled start [ns since run start]"),
    "cycle": ("integer", "cycle number"),
    "start_error_ns": ("integer", "actual − scheduled start [ns] (period error)"),
    "compute_ns": ("integer", "wall time of the cycle body [ns]"),
    "overrun": ("boolean", "cycle ended after the next scheduled start"),
}


def field_name(channel: str, unit: str) -> str:
    """Log field of a channel value: name + unit suffix (``elevation_rad``, ``rate_rad_s``)."""
    suffix = unit.replace("/", "_").replace(" ", "") if unit else ""
    return f"{channel}_{suffix}" if suffix else channel


@dataclass(frozen=True)
class RunSummary:
    """What a run did; ``speed_x`` is simulated (or real) seconds per wall second."""

    experiment: str
    backend: str
    log_path: str
    stop_reason: str
    cycles: int
    duration_s: float
    wall_s: float
    speed_x: float
    saturated_cycles: int
    dropped_log_messages: int
    timing: TimingStats
    device_stats: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        """Plain data (JSON)."""
        out = dict(self.__dict__)
        out["timing"] = self.timing.as_dict()
        return out


def software_versions() -> dict[str, str]:
    """Versions of rig and of the libraries that shape its numbers."""
    return {
        "rig": rig.__version__,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "mcap": mcap.__version__,
        "platform": platform.platform(),
    }


class RunLog:
    """The run's log channels: column channels for the per-cycle streams, rows for events."""

    def __init__(self, log: LogWriter, cfg: RigConfig, experiment: Any, devices: dict[str, Any]) -> None:
        rows = max(MIN_BLOCK_ROWS, round(cfg.rate_hz / BLOCKS_PER_SECOND))
        self.log = log
        self.sensor_fields = {n: field_name(n, c.unit) for n, c in cfg.channels.items() if c.kind == "encoder"}
        self.command_fields = {n: field_name(n, c.unit) for n, c in cfg.channels.items() if c.kind == "motor"}
        sensor_schema = {
            "t_ns": ("integer", "scheduled cycle time [ns since run start]"),
            "t_rx_ns": ("integer", "host receive time of the cycle's last device sample [ns since run start]"),
        }
        for name, fname in self.sensor_fields.items():
            ch = cfg.channels[name]
            sensor_schema[fname] = ("number", f"{name} [{ch.unit}], calibrated: sign·counts·2π/{ch.counts_per_rev} + offset")
        command_schema = {"t_ns": ("integer", "scheduled cycle time [ns since run start]")}
        for name, fname in self.command_fields.items():
            unit = cfg.channels[name].unit
            command_schema[fname] = ("number", f"{name} [{unit}] as written, after clamping")
            command_schema[fname + "_requested"] = ("number", f"{name} [{unit}] as the experiment asked")
        command_schema["saturated"] = ("boolean", "any command clamped by [limits] this cycle")
        self.sensors = ColumnChannel(log, "/sensors", "rig.Sensors", sensor_schema, rows)
        self.commands = ColumnChannel(log, "/commands", "rig.Commands", command_schema, rows)
        self.experiment = ColumnChannel(
            log, f"/experiment/{experiment.name}", experiment.record_title, experiment.record_fields, rows
        )
        self.timing = ColumnChannel(log, "/loop/timing", "rig.LoopTiming", TIMING_FIELDS, rows)
        self.device_samples = {
            name: ColumnChannel(log, f"/devices/{name}/sample", device.raw_title, device.raw_fields, rows)
            for name, device in devices.items()
        }
        self._events = log.channel("/events", EVENT_SCHEMA)

    def event(self, t_ns: int, level: str, kind: str, message: str) -> None:
        """Log one event row."""
        self.log.write(self._events, t_ns, {"t_ns": t_ns, "level": level, "kind": kind, "message": message})

    def flush_blocks(self) -> None:
        """Write every open column block (at the end of a run)."""
        for channel in (self.sensors, self.commands, self.experiment, self.timing, *self.device_samples.values()):
            channel.flush()


class _Cycle:
    """The body of one loop cycle, with the state it carries between cycles."""

    def __init__(self, run_log: RunLog, backend: Backend, experiment: Any, envelope: Envelope, n_cycles: int,
                 progress: Callable[[float, float], None] | None) -> None:
        self.log = run_log
        self.backend = backend
        self.experiment = experiment
        self.envelope = envelope
        self.n_cycles = n_cycles
        self.duration_s = experiment.duration_s()
        self.progress = progress
        self.stop = "completed"
        self.saturated = 0
        self.missed = 0
        self.sensors: dict[str, float] = {}
        self.sensor_row: dict[str, Any] = {fname: None for fname in run_log.sensor_fields.values()}

    def event(self, level: str, kind: str, message: str) -> None:
        self.log.event(self.backend.clock.now_ns(), level, kind, message)

    def __call__(self, k: int, t_ns: int) -> bool:
        run_log, sensors, row = self.log, self.sensors, self.sensor_row
        row["t_ns"] = row["t_rx_ns"] = t_ns
        for name, device in self.backend.devices.items():
            sample = device.read()
            if sample is None:
                self.missed += 1
                if self.missed >= MAX_MISSED_SAMPLES:
                    self.stop = "device_timeout"
                    self.event("error", "device_timeout", f"{name}: {MAX_MISSED_SAMPLES} samples in a row missed; stopping")
                    return False
                self.event("warning", "sample_missed", f"{name}: no sample within timeout; holding last values")
                continue
            self.missed = 0
            row["t_rx_ns"] = sample.t_rx_ns
            run_log.device_samples[name].add(sample.raw)
            sensors.update(sample.values)
        for channel, fname in run_log.sensor_fields.items():
            row[fname] = sensors.get(channel)
        run_log.sensors.add(row)
        trip = self.envelope.check(sensors)
        if trip is not None:
            self.stop = "envelope_trip"
            self.event("error", "envelope_trip", trip.message())
            return False
        requested, record = self.experiment.step(t_ns * 1e-9, sensors)
        commands: dict[str, float] = {}
        command_row: dict[str, Any] = {"t_ns": t_ns}
        saturated = False
        for channel, fname in run_log.command_fields.items():
            asked = requested.get(channel, 0.0)
            commands[channel], sat = self.envelope.clamp(channel, asked)
            saturated |= sat
            command_row[fname] = commands[channel]
            command_row[fname + "_requested"] = asked
        for device in self.backend.devices.values():
            device.write(commands)
        command_row["saturated"] = saturated
        self.saturated += saturated
        run_log.commands.add(command_row)
        record["t_ns"] = t_ns
        run_log.experiment.add(record)
        if self.progress is not None and k % 50 == 0:
            self.progress(t_ns * 1e-9, self.duration_s)
        return k + 1 < self.n_cycles


def run(
    cfg: RigConfig,
    document: dict[str, Any],
    experiment: Any,
    backend_name: str,
    out_path: str,
    *,
    progress: Callable[[float, float], None] | None = None,
    source: str = "",
    overwrite: bool = False,
) -> RunSummary:
    """Run ``experiment`` on ``backend_name`` and log to ``out_path``; returns the summary."""
    period_ns = round(1e9 / cfg.rate_hz)
    n_cycles = math.floor(experiment.duration_s() * cfg.rate_hz) + 1
    plant = plant_registry.build(cfg.plant)
    recorder = TimingRecorder(period_ns)
    log = LogWriter(out_path, blocking=backend_name == "lockstep", overwrite=overwrite)
    spec = cfg.plant
    log.metadata("rig", {"source": source, "name": cfg.name, "document": document})
    log.metadata("experiment", {"name": experiment.name, **experiment.describe()})
    log.metadata("plant", {"delay_s": spec.delay_s, "noise_std": spec.noise_std, "seed": spec.seed, **plant.describe()})
    log.metadata("software", software_versions())
    log.metadata(
        "run",
        {
            "backend": backend_name,
            "rate_hz": cfg.rate_hz,
            "started_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(),
            "argv": sys.argv,
        },
    )
    log.flush()
    backend: Backend | None = None
    run_log: RunLog | None = None
    cycle: _Cycle | None = None
    stop = "completed"

    def on_timing(timing: CycleTiming) -> None:
        run_log.timing.add(timing.__dict__)
        log.flush()

    try:
        backend = open_backend(backend_name, cfg, document)
        log.commit()
        run_log = RunLog(log, cfg, experiment, backend.devices)
        cycle = _Cycle(run_log, backend, experiment, Envelope(cfg.limits), n_cycles, progress)
        cycle.event("info", "start", f"{experiment.name} on {backend_name}: {n_cycles} cycles at {cfg.rate_hz:g} Hz")
        run_loop(backend.clock, period_ns, cycle, on_timing=on_timing, recorder=recorder)
        stop = cycle.stop
    except KeyboardInterrupt:
        stop = "interrupted"
        if run_log is not None:
            run_log.event(backend.clock.now_ns(), "warning", "interrupted", "Ctrl-C / SIGTERM: outputs made safe, log finalized")
    except Exception as exc:  # a device or plant failure: record it, make safe, finalize, then re-raise
        stop = "error"
        if run_log is not None:
            run_log.event(backend.clock.now_ns(), "error", "exception", f"{type(exc).__name__}: {exc}")
        raise
    finally:
        device_stats = {}
        if backend is not None:
            device_stats = {name: schema.dump(d.stats) for name, d in backend.devices.items()}
            backend.close()
        if run_log is not None:
            run_log.event(backend.clock.now_ns(), "info", "stop", f"stopped: {stop}")
            run_log.flush_blocks()
        stats = recorder.stats()
        summary = RunSummary(
            experiment=experiment.name,
            backend=backend_name,
            log_path=out_path,
            stop_reason=stop,
            cycles=stats.cycles,
            duration_s=stats.cycles / cfg.rate_hz,
            wall_s=stats.wall_s,
            speed_x=(stats.cycles / cfg.rate_hz) / stats.wall_s if stats.wall_s > 0 else float("inf"),
            saturated_cycles=cycle.saturated if cycle else 0,
            dropped_log_messages=log.dropped_messages,
            timing=stats,
            device_stats=device_stats,
        )
        log.metadata("timing", stats.as_dict())
        log.metadata("summary", summary.as_dict())
        log.close()
    return summary
