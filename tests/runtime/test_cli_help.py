"""``--help`` works for ``rig`` and for every command and sub-command, found by walking the argparse tree."""

from __future__ import annotations

import argparse

import pytest

from rig.cli import build_parser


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


def test_ctrl_c_while_the_commands_load_is_one_line_and_exit_130(monkeypatch, capsys) -> None:
    """The first seconds of every command import its modules (NumPy, SciPy …): a Ctrl-C then is not a traceback."""
    import rig.cli

    def interrupted() -> argparse.ArgumentParser:
        raise KeyboardInterrupt

    monkeypatch.setattr(rig.cli, "build_parser", interrupted)
    assert rig.cli.main(["info", "x.mcap"]) == 130
    assert capsys.readouterr().err == "rig: interrupted\n"


def test_a_reader_that_leaves_early_gets_no_traceback() -> None:
    """``rig identify LOG | head -1``: the pipe closes before rig writes; rig exits 1 with nothing on stderr."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    process = subprocess.Popen([sys.executable, "-m", "rig.cli", "identify", str(root / "logs" / "helicopter-sweep.mcap")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=root)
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
