"""A sweep log's plan is read back through the writer's own types: a hand-edited excitation is one line naming its key.

Short lockstep sweeps of a known linear plant (one per excitation) are the real logs; each case edits one key of the
``experiment`` metadata (sealed again, ``tests.conftest.edited_log``). Before, these failed late — an IndexError or
KeyError traceback from the FRF code, a NaN band passed to Welch, a message naming no key ("could not convert string
to float: 'x'", "selection leaves no frequency point") — or were analysed silently (a negative band, 2.5 periods).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from identification.sweep_log import sweep_record
from rig import logread
from rig.cli import main
from rig.errors import LogError, MetadataError
from tests.conftest import HELICOPTER, edited_log, run_cli, set_args

LINEAR = ["plant.model=linear", "plant.num=[400.0]", "plant.den=[1.0, 8.0, 400.0]", "experiment.offset=0.0",
          "experiment.amplitude=0.3", "experiment.approach_s=0.2", "experiment.settle_s=1.0"]
EXCITATIONS = {
    "stepped": ["experiment.freq_hz=[1.0, 2.0, 3.0, 5.0]"],
    "chirp": ["experiment.excitation=chirp", "experiment.chirp={f_start_hz=0.5, f_stop_hz=10.0, t_rec_s=30.0, t_fade_in_s=1.0, t_fade_out_s=1.0}"],
    "multisine": ["experiment.excitation=multisine", "experiment.multisine={period_s=4.0, f_min_hz=0.5, f_max_hz=10.0, periods=3}"],
}
DELETE = object()


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory) -> dict[str, Path]:
    """One lockstep sweep log per excitation (seconds each)."""
    folder = tmp_path_factory.mktemp("sweeps")
    logs = {}
    for name, sets in EXCITATIONS.items():
        logs[name] = folder / f"{name}.mcap"
        with contextlib.redirect_stdout(io.StringIO()):
            code = main(["run", "sweep", "--rig", str(HELICOPTER), "--backend", "lockstep", "--out", str(logs[name]), *set_args(LINEAR + sets)])
        assert code == 0
    return logs


def setting(key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    """An edit of the ``experiment`` record: ``key`` (dotted; ``[i]`` indexes a list) set to ``value``, or deleted."""
    def edit(meta: dict[str, Any]) -> None:
        *path, last = key.replace("[", ".").replace("]", "").split(".")
        target: Any = meta
        for name in path:
            target = target[int(name) if name.isdigit() else name]
        last_key: Any = int(last) if last.isdigit() else last
        if value is DELETE:
            del target[last_key]
        else:
            target[last_key] = value(target[last_key]) if callable(value) else value
    return edit


CASES = [  # (excitation, key edited, new value, the key named, the message)
    ("chirp", "excitation.type", DELETE, "excitation.type", "missing required key"),
    ("chirp", "excitation.type", "sawtooth", "excitation.type", "expected one of ['stepped', 'chirp', 'multisine'], got 'sawtooth'"),
    ("chirp", "excitation.type", 3, "excitation.type", "expected a string, got 3"),
    ("chirp", "excitation.type", "multisine", "excitation.type", "is 'multisine', but params.excitation is 'chirp'"),
    ("chirp", "excitation", "chirp", "excitation", "expected a table, got 'chirp'"),
    ("chirp", "excitation.window_s", [1.2], "excitation.window_s", "expected 2 items, got 1"),
    ("chirp", "excitation.window_s", [1.2, "x"], "excitation.window_s[1]", "expected a number, got 'x'"),
    ("chirp", "excitation.window_s", "1.2-32.2", "excitation.window_s", "expected a list, got '1.2-32.2'"),
    ("chirp", "excitation.window_s", [32.2, 1.2], "excitation.window_s", "must be increasing, got [32.2, 1.2]"),
    ("chirp", "excitation.window_s", [-5.0, 32.2], "excitation.window_s", "must be >= 0.0, got -5.0"),
    ("chirp", "excitation.window_s", [1.2, 20.0], "excitation.window_s",
     "[1.2, 20] s is not [t_start_s, t_start_s + t_rec_s + tail_s] = [1.2, 32.2] s (one of them edited?)"),
    ("chirp", "excitation.band_hz", DELETE, "excitation.band_hz", "missing required key"),
    ("chirp", "excitation.band_hz", [], "excitation.band_hz", "expected 2 items, got 0"),
    ("chirp", "excitation.band_hz", ["a", 10.0], "excitation.band_hz[0]", "expected a number, got 'a'"),
    ("chirp", "excitation.band_hz", [math.nan, 10.0], "excitation.band_hz[0]", "must be a finite number, got nan"),
    ("chirp", "excitation.band_hz", [0.5, math.inf], "excitation.band_hz[1]", "must be a finite number, got inf"),
    ("chirp", "excitation.band_hz", [10.0, 0.5], "excitation.band_hz", "must be increasing, got [10.0, 0.5]"),
    ("chirp", "excitation.band_hz", [-1.0, 10.0], "excitation.band_hz", "must be > 0.0, got -1.0"),
    ("chirp", "excitation.band_hz", [0.5, 12.0], "excitation.band_hz",
     "[0.5, 12] Hz is not [f_start_hz, f_stop_hz] = [0.5, 10] Hz (one of them edited?)"),
    ("multisine", "excitation.lines_hz", DELETE, "excitation.lines_hz", "missing required key"),
    ("multisine", "excitation.lines_hz", [], "excitation.lines_hz", "must not be empty"),
    ("multisine", "excitation.lines_hz", lambda lines: lines[::-1], "excitation.lines_hz", None),  # must be increasing
    ("multisine", "excitation.lines_hz[3]", 1.1, "excitation.lines_hz[3]", "1.1 Hz is not harmonics[3]/period_s = 1.25 Hz"),
    ("multisine", "excitation.lines_hz[0]", math.nan, "excitation.lines_hz[0]", "must be a finite number, got nan"),
    ("multisine", "excitation.period_s", DELETE, "excitation.period_s", "missing required key"),
    ("multisine", "excitation.period_s", -4.0, "excitation.period_s", "must be > 0.0, got -4.0"),
    ("multisine", "excitation.periods", DELETE, "excitation.periods", "missing required key"),
    ("multisine", "excitation.periods", 2.5, "excitation.periods", "expected an integer, got 2.5"),
    ("multisine", "excitation.periods", 1, "excitation.periods", "must be >= 2, got 1"),
    ("multisine", "excitation.window_s", [4.2, 12.2], "excitation.window_s",
     "[4.2, 12.2] s is not [t_record_s, t_record_s + periods × period_s] = [8.2, 20.2] s (one of them edited?)"),
    ("stepped", "segments", [], "segments", "must not be empty"),
    ("stepped", "segments", "x", "segments", "expected a list, got 'x'"),
    ("stepped", "segments[1].freq_hz", 2.5, "segments", "differs from excitation.segments (both are the stepped plan: edit both or neither)"),
    ("stepped", "segments[0].t_end", 1.0, "segments[0].t_end", "1 s is not after t_record 2.2 s"),
    ("stepped", "excitation.segments[2].freq_hz", 0.0, "excitation.segments[2].freq_hz", "must be > 0.0, got 0.0"),
    ("stepped", "excitation.segments[2].index", 5, "excitation.segments[2].index", "is 5, not its place 2"),
    ("stepped", "excitation.segments[0].t_record", DELETE, "excitation.segments[0].t_record", "missing required key"),
    ("stepped", "params.input", 3, "params.input", "expected a string, got 3"),
    ("stepped", "injection", "motor", "injection", "expected a table, got 'motor'"),
]


@pytest.mark.parametrize(("excitation", "key", "value", "named", "message"), CASES, ids=[f"{c[0]}-{c[1]}-{i}" for i, c in enumerate(CASES)])
def test_a_malformed_excitation_is_one_line_naming_its_key(sweeps, tmp_path, capsys, excitation, key, value, named, message) -> None:
    log = edited_log(sweeps[excitation], tmp_path / "edited.mcap", "experiment", setting(key, value))
    code, out, err = run_cli(capsys, "identify", log)
    prefix = f"rig identify: error: {log}: metadata 'experiment': {named}: "
    assert code == 2 and not out and err.count("\n") == 1 and err.startswith(prefix), err
    if message is not None:
        assert err == prefix + message + "\n"
    else:
        assert err.startswith(prefix + "must be increasing, got [10.0, 9.75")
    with pytest.raises(MetadataError) as raised:  # the same error for Python callers (notebooks), a LogError still
        sweep_record(logread.read(log))
    assert raised.value.key == named and isinstance(raised.value, LogError)


@pytest.mark.parametrize("command", ["delay", "staticmap"])
def test_every_command_that_reads_the_sweep_plan_refuses_it_the_same_way(sweeps, tmp_path, capsys, command) -> None:
    """``rig delay`` and ``rig staticmap`` read the sweep's windows too (an empty band was an IndexError traceback in all three)."""
    log = edited_log(sweeps["chirp"], tmp_path / "edited.mcap", "experiment", setting("excitation.band_hz", []))
    code, out, err = run_cli(capsys, command, log)
    assert code == 2 and not out
    assert err == f"rig {command}: error: {log}: metadata 'experiment': excitation.band_hz: expected 2 items, got 0\n"


def test_the_report_draws_no_bode_plot_and_says_which_key(sweeps, tmp_path, capsys) -> None:
    """``rig report`` lists a figure the log cannot give with the reason: the key, not a traceback that stops the page."""
    log = edited_log(sweeps["multisine"], tmp_path / "edited.mcap", "experiment", setting("excitation.lines_hz", []))
    code, out, err = run_cli(capsys, "report", log, "--out", tmp_path / "report", "--json")
    assert code == 0, err
    result = json.loads(out)
    assert "bode" not in result["figures"] and "time-histories" in result["figures"]
    assert result["skipped"]["bode"] == f"{log}: metadata 'experiment': excitation.lines_hz: must not be empty"


def test_the_logs_as_written_and_a_log_from_before_the_excitation_was_logged_still_read(sweeps, tmp_path) -> None:
    """Unedited logs identify as before; without ``excitation`` (older logs) the plan's ``segments`` are the stepped sine,
    checked the same way."""
    for name, path in sweeps.items():
        record = sweep_record(logread.read(path))
        assert record.excitation_type == name and record.excitation.amplitude == 0.3 and len(record.complete_windows()) >= 1
    older = edited_log(sweeps["stepped"], tmp_path / "older.mcap", "experiment", setting("excitation", DELETE))
    record = sweep_record(logread.read(older))
    assert record.excitation_type == "stepped" and [w.freq_hz for w in record.windows] == [1.0, 2.0, 3.0, 5.0]
    overlapping = edited_log(older, tmp_path / "overlapping.mcap", "experiment", setting("segments[1].t_start", 3.0))
    with pytest.raises(MetadataError, match=r"metadata 'experiment': segments\[1\]\.t_start: 3 s is inside segment 0 \(ends 5\.2 s\)$"):
        sweep_record(logread.read(overlapping))
