"""Replaying a log without hardware, three ways, each an ordinary run of the runtime writing an ordinary log.

- ``controller``: the logged experiment (its ``[experiment.NAME]`` from the
  log's rig document, ``--set`` applied) runs on the ``replay`` backend —
  devices that deliver the logged sensor samples at their logged times — and
  its commands are compared with the logged ``/commands``. Unchanged code
  matches exactly.
- ``open-loop``: the logged written commands, cycle by cycle, drive the
  simulated plant (lockstep backend: the rig's own device emulators, so the
  encoders quantize and the IMU samples as the channel metadata says) from the
  plant's initial state; the simulated sensor channels are compared with the
  measured ones (model validation). Sensor limits are dropped: a model that
  drifts off is scored, not tripped.
- ``closed-loop``: the logged experiment runs against the simulated plant
  (lockstep); trajectories and metrics are compared with the original.

The plant is the one in the log's rig document unless ``plant_path`` (a TOML
file with a ``[plant]`` table, e.g. from ``rig identify --plant-out``)
replaces it. A fit that ``rig identify`` kept though unstable (its
``[identification]`` says so) is refused open loop — the logged commands drive
it and nothing holds it, so it diverges and its fit % say nothing — unless
``allow_unstable``; then the report's ``meaningful`` is false and says why. In
closed loop (the experiment's loop may hold it: if not, the sensor limits stop
the run) and controller mode it loads with a warning, as for ``rig run``. The replay log carries a ``replay`` metadata record (source,
mode, plant) and the same record as the ``replay`` table of its rig document,
which is where the replay backend finds its source.
"""

from __future__ import annotations

import copy
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from drivers.device import ChannelSpec
from experiments.base import ExperimentBase, Plan, Span
from rig import config, logmeta, logread, overrides, replaycompare, session
from rig.commands._common import plant_table, read_plant_file, split_overrides, unstable_fit_text
from rig.errors import ConfigError, LogError
from rig.replaydevices import logged_specs

MODES = ("open-loop", "closed-loop", "controller")
BACKEND_OF = {"open-loop": "lockstep", "closed-loop": "lockstep", "controller": "replay"}


@dataclass(frozen=True)
class Source:
    """A log to replay: its path, the read log, its rig document (without a replay's own table), experiment and channels."""

    path: str
    log: Any
    document: dict[str, Any]
    experiment: str
    specs: list[ChannelSpec]

    @classmethod
    def read(cls, path: str) -> "Source":
        """Read ``path``; ``LogError`` naming what a replay needs and the log lacks."""
        log = logread.read(path)
        document = copy.deepcopy(log.meta("rig").get("document"))
        if not isinstance(document, dict):
            raise LogError(f"{path}: metadata 'rig' has no document (the rig file the run used)")
        document.pop("replay", None)
        return cls(str(path), log, document, logmeta.load(log, "experiment", str, "name"), logged_specs(log))

    def stopped_early(self) -> tuple[str, float] | None:
        """(stop reason, last logged cycle [s]) of a run that stopped before its plan ended (interrupted, tripped,
        failed): its replay ends there too. None for a completed run, and for one without a summary (cut short:
        its damage bounds what is compared)."""
        summary = self.log.metadata.get("summary")
        reason = summary.get("stop_reason") if isinstance(summary, dict) else None
        if reason in (None, "completed") or self.log.channels.get("/sensors") is None or self.log.channel("/sensors").rows == 0:
            return None
        return str(reason), int(self.log.channel("/sensors").column("t_ns")[-1]) * 1e-9


class Playback(ExperimentBase):
    """The open-loop replay's experiment: writes the logged commands of each cycle (held between logged cycles)."""

    name = "playback"
    record_title = "rig.Playback"
    record_fields = {"t_ns": ("integer", "cycle time [ns since run start]"), "row": ("integer", "logged /commands row written")}

    def __init__(self, cycle_ns: np.ndarray, commands: dict[str, np.ndarray], rate_hz: float, source: str) -> None:
        self._cycle_ns = cycle_ns
        self._commands = commands
        self._rate_hz = rate_hz
        self._source = source

    def plan(self) -> Plan:
        """The logged run's length, through its last logged cycle (a run that skipped ticks logged fewer cycles than
        it spanned ticks); each command channel's logged range (checked against the limits)."""
        duration = int(self._cycle_ns[-1]) * 1e-9 + 0.5 / self._rate_hz  # half a period on: a one-cycle log plans > 0 s
        spans = tuple(Span("replay.commands", name, float(np.min(v)), float(np.max(v))) for name, v in self._commands.items() if len(v))
        return Plan(duration, "replay.duration_s", commands=spans, excitation={"type": "playback", "source": self._source})

    def outputs(self) -> list[str]:
        """Every logged command channel."""
        return list(self._commands)

    def sensors(self) -> list[str]:
        """None: the playback reads nothing."""
        return []

    def step(self, t_s: float, sensors: Any) -> tuple[dict[str, float], dict[str, Any]]:
        """The commands of the last logged cycle at or before ``t_s``."""
        row = max(0, int(np.searchsorted(self._cycle_ns, round(t_s * 1e9), side="right")) - 1)
        return {name: float(v[row]) for name, v in self._commands.items()}, {"row": row}

    def describe(self) -> dict[str, Any]:
        """The source log."""
        return {"params": {"source": self._source}, "plan": {"rows": len(self._cycle_ns)}}


def replay_plant(plant_path: str | None, mode: str, allow_unstable: bool) -> tuple[dict[str, Any] | None, str | None]:
    """The ``[plant]`` table of ``plant_path`` (None: the log's own plant) and why the replay's scores say nothing, or None.

    An unstable fit (the file's ``[identification]``) replayed open loop is a ``ConfigError`` naming ``--plant``, or with
    ``allow_unstable`` a warning and that reason; in the other modes it loads with a warning (``plant_table``).
    """
    if not plant_path:
        return None, None
    if mode != "open-loop":
        return plant_table(plant_path), None
    table, verdict = read_plant_file(plant_path)
    if verdict is None or not verdict.unstable:
        return table, None
    why = f"{unstable_fit_text(verdict)}; open loop the logged commands drive it and nothing holds it, so it diverges"
    if not allow_unstable:
        raise ConfigError("--plant", f"{why} (replay --mode closed-loop if the logged experiment holds the plant, or give "
                                     "--allow-unstable to replay it open loop anyway)", plant_path)
    print(f"rig: --plant {plant_path}: {why}: the replay's fits say nothing", file=sys.stderr)
    return table, f"--plant {plant_path}: {why}: the fits say nothing about the model"


def _pin_derived_settling(document: dict[str, Any], source: Source) -> None:
    """A sweep whose settling the logged run derived from its plant replays with the logged value (``--set`` still
    overrides it): the replay's plan is the log's, and a replacement plant it cannot be derived from (an unstable
    fit) is not asked for it."""
    described = source.log.metadata.get("experiment", {})
    derived = str(described.get("settle_source", "")).startswith("derived") and described.get("settle_s") is not None
    table = document.setdefault("experiment", {}).setdefault(source.experiment, {})
    if derived and table.get("settle_s") is None:
        table["settle_s"] = float(described["settle_s"])


def _drop_unread_tables(document: dict[str, Any]) -> None:
    """Remove the ``[experiment.NAME]`` tables that rig files may no longer hold (``config.check_experiment_tables``):
    nothing read them when the log was written, so a replay without them is the same."""
    tables = document.get("experiment")
    for name in config.unread_tables(tables):
        del tables[name]


def replay_rig(source: Source, mode: str, plant: dict[str, Any] | None, plant_path: str | None,
               assignments: list[str]) -> tuple[config.RigConfig, dict[str, Any]]:
    """The rig of the replay: the logged document, ``[plant]`` replaced by ``plant`` (from ``plant_path``), ``--set``
    applied; open loop: no sensor limits."""
    if mode == "open-loop":  # the logged commands are played back: the experiment does not run
        for key in (item.split("=", 1)[0].strip() for item in assignments):
            if key == "experiment" or key.startswith("experiment."):
                raise ConfigError(key, "open loop plays the logged commands back and runs no experiment: its parameters "
                                       "change nothing (--mode closed-loop or controller runs it)")
    document = copy.deepcopy(source.document)
    if plant is not None:
        document["plant"] = plant
    _drop_unread_tables(document)
    _pin_derived_settling(document, source)
    document = overrides.apply(document, split_overrides(assignments, source.experiment))
    if mode == "open-loop":
        sensors = {s.name for s in source.specs if s.direction == "sensor"}
        document["limits"] = {k: v for k, v in document.get("limits", {}).items() if k not in sensors}
    document["replay"] = {"source": source.path, "mode": mode, "plant": plant_path or "log", "overrides": list(assignments)}
    cfg_document = {k: v for k, v in document.items() if k != "replay"}
    return config.from_document(cfg_document, source.path), document


def playback_of(source: Source, rate_hz: float) -> Playback:
    """The open-loop experiment: the written commands of ``source``'s ``/commands``, cycle by cycle (not the safe values
    written as its devices closed: the replay's own devices write theirs as they close)."""
    commands = source.log.channel("/commands")
    cycles = logread.cycle_rows(commands)
    values = {s.name: commands.column(session.field_name(s.name, s.unit)).astype(float)[cycles]
              for s in source.specs if s.direction == "command"}
    return Playback(commands.column("t_ns").astype(np.int64)[cycles], values, rate_hz, source.path)


def ended_well(report: dict[str, Any]) -> bool:
    """Whether a replay's ``report`` ended as it should: it completed, ran out of logged data at its source's damage
    (``stopped_by_damage``), or stopped as its source had stopped early (``ended_as_source``)."""
    return report["stop_reason"] == "completed" or report["stopped_by_damage"] or report["ended_as_source"]


def replay(path: str, mode: str, out: str | None = None, *, plant_path: str | None = None, assignments: list[str] | None = None,
           overwrite: bool = False, allow_unstable: bool = False) -> tuple[dict[str, Any], Any, Any]:
    """Replay the log at ``path`` in ``mode`` (see module docstring); the replay's log goes to ``out`` (a temporary file if None).

    ``allow_unstable``: replay an unstable ``plant_path`` fit open loop anyway (``replay_plant``).

    Returns the report (plain data), the source log and the replay log (``rig.logread.Log`` both).
    """
    from rig.commands.run import build_experiment  # the CLI's validated construction, shared

    if mode not in MODES:
        raise ConfigError("--mode", f"expected one of {list(MODES)}, got {mode!r}")
    plant, unheld = replay_plant(plant_path, mode, allow_unstable)
    source = Source.read(path)
    topics = replaycompare.compared_topics(source.log, mode)
    empty = [t for t in topics if t not in source.log.channels or not logread.cycle_rows(source.log.channels[t]).any()]
    if empty:
        raise LogError(f"{path}: nothing to replay in {mode} mode: no rows on {', '.join(empty)} (none logged, or none before the damage)")
    cfg, document = replay_rig(source, mode, plant, plant_path, assignments or [])
    stopped_early = source.stopped_early()
    experiment = playback_of(source, cfg.rate_hz) if mode == "open-loop" else build_experiment(source.experiment, cfg)
    record = document["replay"]
    with tempfile.TemporaryDirectory(prefix="rig-replay-") as tmp:
        target = out or str(Path(tmp) / "replay.mcap")
        started = time.perf_counter()
        summary = session.run(cfg, document, experiment, BACKEND_OF[mode], target, source=path, overwrite=overwrite,
                              metadata={"replay": record}, end_s=None if stopped_early is None else stopped_early[1])
        if summary.stop_reason == "interrupted":  # Ctrl-C: the command stops (exit 130), not a replay that regressed
            raise KeyboardInterrupt("interrupted")
        wall_s = time.perf_counter() - started
        replayed = logread.read(target)
    until = replaycompare.intact_until_ns(source.log, topics)
    report: dict[str, Any] = {
        "source": path, "mode": mode, "plant": record["plant"], "overrides": record["overrides"], "experiment": summary.experiment,
        "backend": summary.backend, "log": out, "stop_reason": summary.stop_reason, "stop_detail": summary.stop_detail,
        "cycles": summary.cycles, "duration_s": summary.duration_s, "wall_s": wall_s,
        "speed_x": summary.duration_s / wall_s if wall_s > 0 else float("inf"),
        "source_stop_reason": None if stopped_early is None else stopped_early[0],
        "ended_with_source_s": None if stopped_early is None else stopped_early[1],
        # a replay that stopped as its source did (the same reason, at the same last cycle) reproduced it
        "ended_as_source": stopped_early is not None and summary.stop_reason == stopped_early[0]
                           and replayed.channel("/sensors").rows > 0
                           and int(replayed.channel("/sensors").column("t_ns")[-1]) * 1e-9 == stopped_early[1],
        "damage": source.log.damage, "compared_up_to_s": None if until is None else until * 1e-9,
        # a damaged log's replay that ran out of logged data (devices gone stale at its hole or end) did not fail
        "stopped_by_damage": until is not None and summary.stop_reason != "completed" and summary.duration_s * 1e9 >= until,
        "meaningful": unheld is None, "not_meaningful_because": unheld,
    }
    if mode == "controller":
        errors = replaycompare.command_errors(source.log, replayed, source.specs, until)
        report["max_abs_command_error"] = {name: e["written"] for name, e in errors.items()}
        report["max_abs_requested_error"] = {name: e["requested"] for name, e in errors.items()}
        report["exact"] = all(e["written"] == 0.0 and e["requested"] == 0.0 for e in errors.values())
        report["differing_channels"] = [name for name, e in errors.items() if e["written"] or e["requested"]]
    else:
        channels = replaycompare.sensor_fits(source.log, replayed, source.specs, cfg.rate_hz, until)
        report["channels"] = channels
        report["min_fit_percent"], report["worst_channel"] = replaycompare.min_fit(channels)
    if mode == "closed-loop":
        logged = logmeta.table(source.log, "metrics", "metrics") if logmeta.has(source.log, "metrics", "metrics") else {}
        report["metrics"] = replaycompare.metric_differences(logged, summary.metrics)
    return report, source.log, replayed
