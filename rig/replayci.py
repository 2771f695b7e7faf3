"""Replay CI: replay every reference log as its expectations file says and list each regression.

``logs/NAME.expect.toml`` names its log and one ``[[replay]]`` table per
replay to run::

    log = "gimbal-hold.mcap"
    [[replay]]
    mode = "controller"
    max_abs_command_error = 0.0          # every command channel, written and requested
    [[replay]]
    mode = "open-loop"
    plant = "../rigs/gimbal-quad.toml"   # optional: a [plant] file, relative to this file
    set = ["plant.noise_std=0"]          # optional --set assignments
    min_fit_percent = 99.9               # every sensor channel that has a fit
    [replay.metric_tolerance]            # closed loop: |replayed − logged| per metric key (dotted)
    "pitch.rms_error_rad" = 1e-9

A replay must also complete. ``run`` returns one result per replay with the
failures found (empty: passed) and the replay's speed; a replay that raises a ``RigError`` (its log unreadable or
missing, its ``set`` refused) is one failure, ``error: …``, and the other replays still run.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rig import schema
from rig.errors import ConfigError, RigError
from rig.replay import MODES, ended_well, replay


@dataclass(frozen=True)
class Expectation:
    """One ``[[replay]]`` table (see module docstring)."""

    mode: str = field(metadata={"choices": MODES})
    plant: str = ""
    set: list[str] = field(default_factory=list)
    min_fit_percent: float | None = field(default=None, metadata={"min": 0.0, "max": 100.0})  # a fit is at most 100 %
    max_abs_command_error: float | None = field(default=None, metadata={"min": 0.0})  # an error is at least 0
    metric_tolerance: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Result:
    """The outcome of one replay of a reference log."""

    log: str
    mode: str
    plant: str
    failures: list[str]
    min_fit_percent: float | None
    speed_x: float

    def as_dict(self) -> dict[str, Any]:
        """Plain data (JSON)."""
        return dict(self.__dict__)


def load(path: Path) -> tuple[Path, list[Expectation]]:
    """The log and the expectations of ``path`` (``ConfigError`` naming the key on a bad file)."""
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:  # a hand-edited expectations file: one line, as a rig file's syntax error
        raise ConfigError("(syntax)", str(exc), str(path)) from None
    if "log" not in doc or not isinstance(doc.get("replay"), list):
        raise ConfigError("log", "an expectations file needs log = \"NAME.mcap\" and [[replay]] tables", str(path))
    return path.parent / doc["log"], [schema.load(Expectation, table, f"replay[{i}]", str(path)) for i, table in enumerate(doc["replay"])]


def check(log: Path, expect: Expectation, base: Path) -> Result:
    """Replay ``log`` as ``expect`` says; ``base`` is the folder relative plant paths start from."""
    plant = str(base / expect.plant) if expect.plant else None
    try:
        report, _, _ = replay(str(log), expect.mode, plant_path=plant, assignments=list(expect.set))
    except RigError as exc:  # the log unreadable or gone, the replay's rig refused, a device failed: this replay fails
        return Result(str(log), expect.mode, expect.plant or "log", [f"error: {exc}"], None, 0.0)
    failures = []
    if not ended_well(report):
        failures.append(f"stopped: {report['stop_reason']} ({report['stop_detail']})")
    if expect.min_fit_percent is not None:
        for channel in report["channels"]:
            if channel["fit_percent"] is not None and not channel["fit_percent"] >= expect.min_fit_percent:
                failures.append(f"{channel['name']}: fit {channel['fit_percent']:.3f} % < {expect.min_fit_percent:g} %")
    if expect.max_abs_command_error is not None:
        for name, error in report["max_abs_command_error"].items():
            requested = report["max_abs_requested_error"][name]
            if not max(error, requested) <= expect.max_abs_command_error:
                failures.append(f"{name}: command differs from the log by {max(error, requested):.6g} > {expect.max_abs_command_error:g}")
    if expect.metric_tolerance:
        metrics = {m["key"]: m for m in report.get("metrics", [])}
        for key, tolerance in expect.metric_tolerance.items():
            metric = metrics.get(key)
            if metric is None:
                failures.append(f"metric {key}: not in both the log and the replay")
            elif metric["abs_diff"] is None or not metric["abs_diff"] <= tolerance:
                failures.append(f"metric {key}: logged {metric['original']:.6g}, replayed {metric['replayed']:.6g} (tolerance {tolerance:g})")
    return Result(str(log), expect.mode, expect.plant or "log", failures, report.get("min_fit_percent"), report["speed_x"])


def run(folder: str | Path) -> list[Result]:
    """Every replay every ``*.expect.toml`` in ``folder`` asks for, in file-name order."""
    if not Path(folder).is_dir():
        raise ConfigError("--logs", f"{folder}: no such folder")
    files = sorted(Path(folder).glob("*.expect.toml"))
    if not files:
        raise ConfigError("--logs", f"no *.expect.toml in {folder}")
    results = []
    for path in files:
        log, expectations = load(path)
        results += [check(log, expect, path.parent) for expect in expectations]
    return results
