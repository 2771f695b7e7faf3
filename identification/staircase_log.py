"""Log adapter: the per-level steady states a staircase run recorded (``rig run staircase``) as plateaus.

The staircase experiment settles each level by its own criterion and stores
every level's command, output mean, standard deviation, sample count and
settle time in the log's ``metrics`` metadata; a static map reads those rather
than re-detecting plateaus. Unsettled levels (timed out) are no steady states:
they are returned apart, with their reason.
"""

from __future__ import annotations

from typing import Any

from identification.logsignals import COMMANDS, SENSORS, experiment_of, field_for
from identification.plateaus import Plateau
from rig.errors import LogError
from rig.logread import Log


def recorded_levels(log: Log) -> list[dict[str, Any]] | None:
    """The level records of a staircase log's metrics, or None (not a staircase log, or no metrics: a log cut short)."""
    if experiment_of(log) != "staircase":
        return None
    try:
        levels = log.meta("metrics")["metrics"]["levels"]
    except (KeyError, LogError, TypeError):
        return None
    return levels if isinstance(levels, list) else None


def staircase_plateaus(log: Log, levels: list[dict[str, Any]]) -> tuple[list[Plateau], str, str, list[dict[str, Any]]]:
    """Settled levels as plateaus (source ``staircase``), the (input, output) fields, and the unsettled levels."""
    params = log.meta("experiment").get("params", {})
    try:
        ufield, yfield = field_for(log, COMMANDS, str(params["input"])), field_for(log, SENSORS, str(params["output"]))
        settled = [lv for lv in levels if lv["settled"]]
        plateaus = [Plateau(float(lv["t_tail_start_s"]), float(lv["t_stop_s"]), float(lv["command"]), float(lv["mean"]), 0.0,
                            float(lv["std"]), int(lv["n"]), "staircase", float(lv["settle_time_s"])) for lv in settled]
    except (KeyError, TypeError, ValueError) as exc:
        raise LogError(f"{log.path}: the staircase metrics are malformed ({type(exc).__name__}: {exc})") from None
    unsettled = [{"level": lv.get("index"), "command": lv.get("command"), "reason": "did not settle within timeout_s"} for lv in levels if not lv.get("settled")]
    return plateaus, ufield, yfield, unsettled
