"""`make replay-ci` inside `make test`: every reference log replays as its logs/*.expect.toml says; regressions are caught."""

from __future__ import annotations

import json
from pathlib import Path

from tests.conftest import run_cli, run_cli_json

LOGS = Path(__file__).resolve().parents[2] / "logs"


def test_every_reference_log_replays_as_expected(capsys):
    """The code path of `make replay-ci` (`rig replay-ci --logs logs`)."""
    result = run_cli_json(capsys, "replay-ci", "--logs", LOGS)
    failures = [r for r in result["results"] if r["failures"]]
    assert result["passed"] and not failures, failures
    assert len(result["results"]) >= len(list(LOGS.glob("*.expect.toml"))) >= 9


def test_a_regression_fails_naming_the_channel(capsys, tmp_path):
    (tmp_path / "staircase.expect.toml").write_text(f'''log = "{LOGS / 'helicopter-staircase.mcap'}"
[[replay]]
mode = "controller"
set = ["experiment.levels=[0.2, 0.31]"]
max_abs_command_error = 0.0
[[replay]]
mode = "closed-loop"
set = ["plant.fixed_range=6"]
min_fit_percent = 99.9
[replay.metric_tolerance]
"levels.0.mean" = 1e-9
''')
    code, out, _ = run_cli(capsys, "replay-ci", "--logs", tmp_path)
    assert code == 1 and "0/2 replays passed" in out
    assert "motor: command differs from the log by" in out
    assert "elevation: fit" in out and "metric levels.0.mean: logged" in out


def test_a_replay_that_cannot_run_fails_alone_and_the_others_still_run(capsys, tmp_path):
    """One expectations file names a log that is gone, another refuses its ``set``: each is one failure saying why,
    and the good replay between them still runs and passes; ``--json`` lists all three, exit 1."""
    (tmp_path / "a-gone.expect.toml").write_text('log = "no-such.mcap"\n[[replay]]\nmode = "controller"\n')
    (tmp_path / "b-good.expect.toml").write_text(f'''log = "{LOGS / 'helicopter-staircase.mcap'}"
[[replay]]
mode = "controller"
max_abs_command_error = 1e-9
[[replay]]
mode = "open-loop"
set = ["plant.bogus=1"]
''')
    code, out, err = run_cli(capsys, "replay-ci", "--logs", tmp_path, "--json")
    result = json.loads(out)
    assert code == 1 and not result["passed"] and err == ""
    gone, good, refused = result["results"]
    assert gone["failures"] == [f"error: {tmp_path / 'no-such.mcap'}: no such log file"]
    assert good["failures"] == [] and good["speed_x"] > 1
    assert len(refused["failures"]) == 1 and "plant.bogus" in refused["failures"][0] and refused["failures"][0].startswith("error: ")


def test_an_expectations_file_that_is_not_toml_is_one_line_naming_it(capsys, tmp_path):
    """A hand-edited ``*.expect.toml`` with a syntax error raised tomllib's TOMLDecodeError as a traceback."""
    broken = tmp_path / "broken.expect.toml"
    broken.write_text("x = = 1\n")
    code, out, err = run_cli(capsys, "replay-ci", "--logs", tmp_path)
    assert code == 2 and not out and err.startswith(f"rig replay-ci: error: {broken}: (syntax): ") and err.count("\n") == 1


def test_an_expectation_no_replay_can_meet_is_refused_naming_it(capsys, tmp_path):
    """A fit is at most 100 % and an error at least 0: ``min_fit_percent = 150`` and ``max_abs_command_error = -1`` had
    run and reported a regression on every replay."""
    for key, value, message in (("min_fit_percent", 150.0, "must be <= 100.0, got 150.0"),
                                ("max_abs_command_error", -1.0, "must be >= 0.0, got -1.0")):
        (tmp_path / "x.expect.toml").write_text(f'log = "x.mcap"\n[[replay]]\nmode = "open-loop"\n{key} = {value}\n')
        code, _, err = run_cli(capsys, "replay-ci", "--logs", tmp_path)
        assert code == 2 and err == f"rig replay-ci: error: {tmp_path / 'x.expect.toml'}: replay[0].{key}: {message}\n"
    code, _, err = run_cli(capsys, "replay-ci", "--logs", tmp_path / "missing")
    assert code == 2 and err == f"rig replay-ci: error: --logs: {tmp_path / 'missing'}: no such folder\n"
