"""Log adapter: the per-level steady states a staircase run recorded (``rig run staircase``) as plateaus.

The staircase experiment settles each level by its own criterion and stores
every level's command, output mean, standard deviation, sample count and
settle time in the log's ``metrics`` metadata; a static map reads those rather
than re-detecting plateaus. Unsettled levels (timed out) are no steady states:
they are returned apart, with their reason.

The levels are read back checked (``rig.logmeta``, ``LoggedLevel``): an edited
record — a level missing a key or listed twice, a settled level without its
mean, a count that is not a whole number, a tail outside its level — is a one-line
``MetadataError`` naming the key (``metrics.levels[3].mean``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from experiments.staircase import StaircaseParams
from identification.logsignals import COMMANDS, SENSORS, experiment_of, field_for
from identification.plateaus import Plateau
from rig import logmeta
from rig.errors import ConfigError, MetadataError
from rig.logread import Log

#: what a settled level must hold (an unsettled one may lack them: null where the run had NaN)
SETTLED = ("mean", "std", "settle_time_s", "t_tail_start_s", "t_stop_s")


@dataclass(frozen=True)
class LoggedLevel:
    """One level of a staircase log's metrics: ``experiments.staircase.LevelResult`` as logged (NaN as null).

    Command [input unit], output mean and std over the settled tail [output unit], times [s from the run's start].
    """

    index: int = field(metadata={"min": 0})
    command: float
    t_start_s: float = field(metadata={"min": 0.0})
    settled: bool
    mean: float | None
    std: float | None = field(metadata={"min": 0.0})
    n: int = field(metadata={"min": 0, "doc": "samples in the tail"})
    settle_time_s: float | None = field(metadata={"min": 0.0})
    t_tail_start_s: float | None = field(metadata={"min": 0.0})
    t_stop_s: float | None = field(metadata={"min": 0.0})

    def validate(self) -> None:
        """A settled level has every statistic, samples, and a tail ``t_start_s ≤ t_tail_start_s < t_stop_s``."""
        if not self.settled:
            return
        for name in SETTLED:
            if getattr(self, name) is None:
                raise ConfigError(name, "is null, but the level is settled")
        if self.n < 1:
            raise ConfigError("n", f"a settled level averages samples, got {self.n}")
        if not self.t_start_s <= self.t_tail_start_s < self.t_stop_s:
            raise ConfigError("t_tail_start_s", f"{self.t_tail_start_s:g} s is not inside the level [t_start_s {self.t_start_s:g}, "
                                                f"t_stop_s {self.t_stop_s:g}) s")

    def plateau(self) -> Plateau:
        """The settled tail as a steady state (source ``staircase``)."""
        return Plateau(self.t_tail_start_s, self.t_stop_s, self.command, self.mean, 0.0, self.std, self.n, "staircase", self.settle_time_s)


def recorded_levels(log: Log) -> tuple[LoggedLevel, ...] | None:
    """The level records of a staircase log's metrics, checked; None for another log, or one without them (cut short
    before its metrics, or a run whose metrics failed: ``{}``)."""
    if experiment_of(log) != "staircase" or not logmeta.has(log, "metrics", "metrics.levels"):
        return None
    levels = logmeta.load(log, "metrics", tuple[LoggedLevel, ...], "metrics.levels")
    for i, level in enumerate(levels):  # the levels done, in order: a level listed twice would be fitted twice
        if level.index != i:
            raise MetadataError(log.path, "metrics", f"metrics.levels[{i}].index", f"is {level.index}, not its place {i}")
    return levels


def staircase_plateaus(log: Log, levels: tuple[LoggedLevel, ...]) -> tuple[list[Plateau], str, str, list[dict[str, Any]]]:
    """Settled levels as plateaus (source ``staircase``), the (input, output) fields, and the unsettled levels."""
    params = logmeta.load(log, "experiment", StaircaseParams, "params")
    ufield, yfield = field_for(log, COMMANDS, params.input), field_for(log, SENSORS, params.output)
    plateaus = [level.plateau() for level in levels if level.settled]
    unsettled = [{"level": lv.index, "command": lv.command, "reason": "did not settle within timeout_s"} for lv in levels if not lv.settled]
    return plateaus, ufield, yfield, unsettled
