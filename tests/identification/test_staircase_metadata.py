"""A staircase log's recorded levels are read back checked: an edited level is one line naming its key.

The log is a short lockstep staircase of a unit-gain linear plant (five settled levels); each case edits its ``metrics``
record (sealed again, ``tests.conftest.edited_log``). Before, a settled level of ``"yes"``, 2.5 samples, a NaN mean,
a negative spread or a tail outside its level went into the fit; ``levels`` not a list fell back to plateau detection
without a word; a malformed level named no key.
"""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path
from typing import Any

import pytest

from identification.staircase_log import recorded_levels
from rig import logread
from rig.cli import main
from tests.conftest import HELICOPTER, edited_log, run_cli, run_cli_json, set_args

STAIRCASE = ["plant.model=linear", "plant.num=[400.0]", "plant.den=[1.0, 8.0, 400.0]", "experiment.levels=[0.1, 0.2, 0.3, 0.4, 0.5]",
             "experiment.window_s=1.0", "experiment.tolerance=0.01", "experiment.timeout_s=10", "experiment.approach_s=1"]


@pytest.fixture(scope="module")
def stairs(tmp_path_factory) -> Path:
    log = tmp_path_factory.mktemp("stairs") / "stairs.mcap"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["run", "staircase", "--rig", str(HELICOPTER), "--backend", "lockstep", "--out", str(log), *set_args(STAIRCASE)]) == 0
    return log


def level(i: int, **changes: Any):
    """An edit of the ``metrics`` record: level ``i`` with ``changes``."""
    return lambda meta: meta["metrics"]["levels"][i].update(changes)


@pytest.mark.parametrize(("edit", "key", "message"), [
    (level(1, settled="yes"), "metrics.levels[1].settled", "expected true or false, got 'yes'"),
    (level(1, n=2.5), "metrics.levels[1].n", "expected an integer, got 2.5"),
    (level(1, n=0), "metrics.levels[1].n", "a settled level averages samples, got 0"),
    (level(1, mean=None), "metrics.levels[1].mean", "is null, but the level is settled"),
    (level(1, mean=math.nan), "metrics.levels[1].mean", "must be a finite number, got nan"),
    (level(1, mean="0.2"), "metrics.levels[1].mean", "expected a number, got '0.2'"),
    (level(1, std=-1.0), "metrics.levels[1].std", "must be >= 0.0, got -1.0"),
    (level(1, t_tail_start_s=30.0), "metrics.levels[1].t_tail_start_s", "30 s is not inside the level [t_start_s 2.01, t_stop_s 3.7) s"),
    (level(2, index=1), "metrics.levels[2].index", "is 1, not its place 2"),
    (lambda meta: meta["metrics"]["levels"][1].pop("command"), "metrics.levels[1].command", "missing required key"),
    (lambda meta: meta["metrics"]["levels"].append("zz"), "metrics.levels[5]", "expected a table, got 'zz'"),
    (lambda meta: meta["metrics"].update(levels="x"), "metrics.levels", "expected a list, got 'x'"),
    (lambda meta: meta.update(metrics="x"), "metrics", "expected a table, got 'x'"),
])
def test_an_edited_level_is_one_line_naming_its_key(stairs, tmp_path, capsys, edit, key, message) -> None:
    log = edited_log(stairs, tmp_path / "edited.mcap", "metrics", edit)
    code, out, err = run_cli(capsys, "staticmap", log)
    assert code == 2 and not out and err == f"rig staticmap: error: {log}: metadata 'metrics': {key}: {message}\n"


def test_the_levels_as_logged_are_the_map_and_unsettled_or_missing_ones_are_not_refused(stairs, tmp_path, capsys) -> None:
    """The log as written reads; an unsettled level may lack its statistics (null); a run whose metrics failed (``{}``)
    is re-detected from its plateaus, as before."""
    report = run_cli_json(capsys, "staticmap", stairs)
    assert [p["u"] for p in report["points"]] == [0.1, 0.2, 0.3, 0.4, 0.5] and {p["source"] for p in report["points"]} == {"staircase"}
    unsettled = edited_log(stairs, tmp_path / "unsettled.mcap", "metrics",
                           level(4, settled=False, mean=None, std=None, settle_time_s=None, t_tail_start_s=None))
    report = run_cli_json(capsys, "staticmap", unsettled)
    assert len(report["points"]) == 4 and report["excluded"] == [{"log": str(unsettled), "level": 4, "command": 0.5,
                                                                 "reason": "did not settle within timeout_s"}]
    failed = edited_log(stairs, tmp_path / "failed.mcap", "metrics", lambda meta: meta.update(metrics={}))
    assert recorded_levels(logread.read(failed)) is None
    assert {p["source"] for p in run_cli_json(capsys, "staticmap", failed)["points"]} == {"constant"}
