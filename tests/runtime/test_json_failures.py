"""Every command with ``--json`` prints one JSON object also when it fails (``rig.cli``): whoever parses its stdout
(a CI job, a notebook) always gets an object to parse, with the error the stderr line gives."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from rig import cli, logread
from rig.cli import build_parser
from tests.conftest import ROOT

REFERENCE = ROOT / "logs" / "helicopter-sweep.mcap"


def _json_commands(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every command path of ``parser`` whose parser has a ``--json`` option."""
    paths = [prefix] if any("--json" in action.option_strings for action in parser._actions) else []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                paths += _json_commands(sub, (*prefix, name))
    return paths


def failing(path: tuple[str, ...], missing: Path) -> list[str]:
    """A command line of ``path`` that its handler refuses (a missing file ``missing``, a value out of range)."""
    log, rig = [str(missing.with_suffix(".mcap"))], ["--rig", str(missing.with_suffix(".toml"))]
    lines = {
        ("bench",): ["--cpu", "99"],
        ("delay",): log, ("identify",): log, ("info",): log, ("replay",): log, ("report",): log, ("staticmap",): log,
        ("recover",): [*log, "--out", str(missing.with_name("recovered.mcap"))],
        ("replay-ci",): ["--logs", str(missing)],
        ("plant",): rig, ("emulate",): rig, ("estimators",): rig,
        ("run",): ["sweep", *rig, "--out", str(missing.with_name("run.mcap"))],
        ("design", "sigma"): ["--num", "1", "--den", "1", "1", "--delay", "-1"],
        ("design", "right-inverse"): ["--num", "1", "--den", "1", "1", "--tf", "-1"],
        ("design", "regulator"): ["--omega0", "-1"],
    }
    return [*path, *lines[path]] if path in lines else []


JSON_COMMANDS = _json_commands(build_parser())


def run_cli(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str, str]:
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_every_json_command_has_a_failing_command_line_here(tmp_path) -> None:
    """A new command with ``--json`` is tested below only once it is given one."""
    assert len(JSON_COMMANDS) >= 16
    assert [p for p in JSON_COMMANDS if not failing(p, tmp_path / "absent")] == []


@pytest.mark.parametrize("path", JSON_COMMANDS, ids=" ".join)
def test_a_json_command_that_fails_prints_one_object_with_the_error(path, tmp_path, capsys) -> None:
    code, out, err = run_cli(capsys, [*failing(path, tmp_path / "absent"), "--json"])
    line, command = err.splitlines()[-1], " ".join(path)
    record = json.loads(out)  # one object: json.loads refuses anything after it
    assert code == 2 and err.count("\n") == 1 and line.startswith(f"rig {command}: error: ")  # the whole command, as the JSON's
    assert record["error"] == line.removeprefix(f"rig {command}: error: ")
    if path == ("emulate",):  # its --json is a stream of one-line objects: a reader of lines gets this one whole
        assert out.count("\n") == 1
    if path == ("run",):  # the run's own record (tests/runtime/test_outputs.py)
        assert record["stop_reason"] == "error" and record["log"] is None
    else:
        assert record == {"command": " ".join(path), "error": record["error"]}
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written


def test_without_json_a_failure_prints_nothing_on_stdout(tmp_path, capsys) -> None:
    code, out, err = run_cli(capsys, failing(("replay",), tmp_path / "absent"))
    assert code == 2 and out == "" and err.startswith("rig replay: error: ") and err.count("\n") == 1


def test_ctrl_c_in_a_json_command_prints_an_interrupted_object(capsys, monkeypatch) -> None:
    def reading(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(logread, "read", reading)
    code, out, err = run_cli(capsys, ["info", str(REFERENCE), "--json"])
    assert code == 130 and err == "rig info: interrupted\n"
    assert json.loads(out) == {"command": "info", "error": "interrupted"}


def test_a_bug_in_a_json_command_prints_its_object_and_still_raises(capsys, monkeypatch) -> None:
    """An exception that is not a refusal (a bug) keeps its traceback; the object names its type."""
    def reading(*args, **kwargs):
        return 1 / 0

    monkeypatch.setattr(logread, "read", reading)
    with pytest.raises(ZeroDivisionError):
        cli.main(["info", str(REFERENCE), "--json"])
    assert json.loads(capsys.readouterr().out) == {"command": "info", "error": "ZeroDivisionError: division by zero"}


@pytest.mark.parametrize("path", JSON_COMMANDS, ids=" ".join)
def test_a_json_command_line_the_parser_refuses_prints_one_object_too(path, capsys) -> None:
    """Arguments argparse refuses (a missing one, an unknown option) ended the command before any handler: stderr's
    line and exit 2, nothing on stdout. Now the object comes first, on one line, as for a failing handler."""
    with pytest.raises(SystemExit) as exited:
        cli.main([*path, "--json", "--no-such-option"])
    out, err = capsys.readouterr()
    record, command = json.loads(out), " ".join(path)
    # rig run's object always has stop_reason, log and metrics (the brief's contract), a refused one too
    keys = {"command", "error"} | ({"stop_reason", "stop_detail", "log", "metrics"} if path[0] == "run" else set())
    assert exited.value.code == 2 and out.count("\n") == 1 and set(record) == keys and record["command"] == command
    if path[0] == "run":
        assert (record["stop_reason"], record["log"], record["metrics"], record["stop_detail"]) == ("error", None, {}, record["error"])
    assert err == f"rig {command}: error: {record['error']} (see rig {command} --help)\n"


def test_a_missing_argument_with_json_is_an_object_and_without_json_nothing_on_stdout(capsys) -> None:
    with pytest.raises(SystemExit):
        cli.main(["design", "sigma", "--num", "1", "--den", "0", "--json"])
    out, err = capsys.readouterr()
    assert json.loads(out) == {"command": "design sigma", "error": "the following arguments are required: --delay"}
    assert err == "rig design sigma: error: the following arguments are required: --delay (see rig design sigma --help)\n"
    with pytest.raises(SystemExit):
        cli.main(["design", "sigma", "--num", "1", "--den", "0"])
    assert capsys.readouterr().out == ""


def test_an_abbreviated_option_is_refused_so_json_is_never_missed(capsys) -> None:
    """argparse took ``--js`` for ``--json``, but a refusal looked for the literal ``--json``: ``rig run … --js
    --bogus`` printed nothing on stdout. Options are spelt out now."""
    with pytest.raises(SystemExit) as exited:
        cli.main(["info", str(REFERENCE), "--js"])
    out, err = capsys.readouterr()
    assert exited.value.code == 2 and out == "" and err == "rig info: error: unrecognized arguments: --js (see rig info --help)\n"
