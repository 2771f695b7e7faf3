"""``--help`` works for ``rig`` and for every command and sub-command, found by walking the argparse tree."""

from __future__ import annotations

import argparse

import pytest

from rig.cli import build_parser, command_modules
from rig.commands import SUMMARIES
from tests.conftest import ROOT, fresh_interpreter


def _commands(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every command path of ``parser``: () for the top level, then each sub-parser, depth first."""
    paths = [prefix]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                paths += _commands(sub, (*prefix, name))
    return paths


COMMANDS = _commands(build_parser())


def test_the_tree_has_the_commands_and_sub_commands() -> None:
    assert ("run",) in COMMANDS and ("recover",) in COMMANDS and ("design", "sigma") in COMMANDS and ("design", "regulator") in COMMANDS
    assert len(COMMANDS) >= 14


@pytest.mark.parametrize("path", COMMANDS, ids=lambda p: " ".join(p) or "rig")
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help_exits_0_with_a_usage_text(path: tuple[str, ...], flag: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        build_parser().parse_args([*path, flag])
    out, err = capsys.readouterr()
    assert info.value.code == 0, err
    assert out.startswith(f"usage: rig {' '.join(path)}".rstrip()) and len(out.splitlines()) > 3


@pytest.mark.parametrize("command", [p[0] for p in COMMANDS if len(p) == 1])
def test_a_command_line_loads_its_own_command_only(command: str) -> None:
    """``rig NAME …`` registers NAME alone, with the same sub-commands as the full parser; others get the full list."""
    def tree(parser: argparse.ArgumentParser) -> list[tuple[str, ...]]:
        return [p for p in _commands(parser) if p[:1] == (command,)]

    alone = build_parser(command)
    assert [p for p in _commands(alone) if len(p) == 1] == [(command,)]
    assert tree(alone) == tree(build_parser())
    for word in (None, "--help", command.replace("-", "_") if "-" in command else command + "x"):
        assert len([p for p in _commands(build_parser(word)) if len(p) == 1]) == len([p for p in COMMANDS if len(p) == 1])


@pytest.mark.parametrize("rig", [None, "gimbal-quad", "broken"])
def test_rig_estop_starts_without_scipy(tmp_path, rig) -> None:
    """The software e-stop from another terminal acts in a fraction of a second: it does not import every
    command's SciPy first (a fresh interpreter runs it, then lists what it imported). With ``--rig`` it reads the
    rig's name alone: loading the whole rig file then imported every plant class's SciPy (1.2 s here), and a rig file
    with an error elsewhere (``broken``: an unknown plant model) refused the e-stop instead of sending it."""
    args = ["estop"]
    if rig is not None:
        path = ROOT / "rigs" / "gimbal-quad.toml"
        if rig == "broken":
            path = tmp_path / "broken.toml"
            text = (ROOT / "rigs" / "gimbal-quad.toml").read_text(encoding="utf-8")
            path.write_text(text.replace('model = "gimbal"', 'model = "no-such-model"', 1), encoding="utf-8")
            assert "no-such-model" in path.read_text(encoding="utf-8")
        args += ["--rig", str(path)]
    said, modules = fresh_interpreter(f"import rig.cli\nassert rig.cli.main({args!r}) == 0", {"RIG_STATE_DIR": str(tmp_path)})
    name = "" if rig is None else " for gimbal-quad"
    assert said[0] == f"no running rig found{name}"
    if rig is not None:
        assert said[1].startswith("gimbal-quad: latched until `rig estop --clear --rig ")
    assert "rig.commands.estop" in modules and "rig.estop" in modules
    assert [m for m in modules if m.split(".")[0] == "scipy"] == []
    assert [m for m in modules if m.startswith("rig.commands.") and m != "rig.commands.estop"] == []


def test_rig_help_lists_every_command_as_the_full_parser_does_without_importing_one(capsys) -> None:
    """``rig --help`` and a misspelt command show each command's summary (``rig.commands.SUMMARIES``), word for word
    what the parser of every registered command shows, and import none of the commands' modules: a fresh interpreter
    holds no ``rig.commands.NAME`` and no NumPy after them (0.04 s here, against 1.2–1.4 s importing them all)."""
    assert sorted(SUMMARIES) == sorted(command_modules())
    shown = []
    for listing in (False, True):
        with pytest.raises(SystemExit) as stop:
            build_parser(None, listing=listing).parse_args(["--help"])
        shown.append((stop.value.code, capsys.readouterr().out))
    assert shown[0] == shown[1] and shown[0][0] == 0
    assert all(summary.replace("%%", "%")[:30] in " ".join(shown[0][1].split()) for summary in SUMMARIES.values())
    code = ("import rig.cli\n"
            "for argv, expected in ((['--help'], 0), (['nosuch'], 2), ([], 2)):\n"
            "    try:\n        rig.cli.main(argv)\n    except SystemExit as stop:\n        assert stop.code == expected, argv\n"
            "    else:\n        raise AssertionError(argv)")
    said, modules = fresh_interpreter(code)
    assert said[0] == "usage: rig [-h] [--version] COMMAND ..."
    assert [m for m in modules if m.startswith("rig.commands.")] == [] and "numpy" not in modules


def test_ctrl_c_while_the_commands_load_is_one_line_and_exit_130(monkeypatch, capsys) -> None:
    """The first seconds of every command import its modules (NumPy, SciPy …): a Ctrl-C then is not a traceback."""
    import rig.cli

    def interrupted(command: str | None = None, **kwargs: object) -> argparse.ArgumentParser:
        raise KeyboardInterrupt

    monkeypatch.setattr(rig.cli, "build_parser", interrupted)
    assert rig.cli.main(["info", "x.mcap"]) == 130
    assert capsys.readouterr().err == "rig: interrupted\n"


@pytest.mark.parametrize("argv", [["identify", "logs/helicopter-sweep.mcap"], ["run", "sweep", "--help"]], ids=" ".join)
def test_a_reader_that_leaves_early_gets_no_traceback(argv: list[str]) -> None:
    """``rig identify LOG | head -1``: the pipe closes before rig writes; rig exits 1 with nothing on stderr. So for
    a help page, printed while the arguments are parsed (``rig run sweep --help | head``: a BrokenPipeError traceback)."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    process = subprocess.Popen([sys.executable, "-m", "rig.cli", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=root)
    process.stdout.close()  # before rig has written a byte
    _, err = process.communicate(timeout=120)
    assert process.returncode == 1 and err == b""


@pytest.mark.parametrize("path", COMMANDS, ids=lambda p: " ".join(p) or "rig")
def test_a_bad_argument_is_one_line_naming_the_command(path: tuple[str, ...], capsys: pytest.CaptureFixture[str]) -> None:
    """Unknown options and missing required ones are refused in one line, as every other refusal (no usage block)."""
    prog = " ".join(("rig", *path))
    with pytest.raises(SystemExit) as stop:
        build_parser().parse_args([*path, "--no-such-option"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"{prog}: error: ") and err.endswith(f"(see {prog} --help)\n"), err
