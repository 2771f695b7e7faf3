"""``rig`` command line: discovers subcommands in ``rig.commands``.

Each public module in ``rig/commands/`` (no leading underscore) exposes ``register(subparsers)``, which adds
its parser and sets ``func(args) -> int`` as the handler. Errors the user
caused (``RigError``, and bad arguments) print one line and exit 2; Ctrl-C exits 130; a closed stdout (``| head``) exits 1 quietly.
A command given ``--json`` that fails in its handler prints one JSON object first (``json_failure``), and so does one
whose arguments the parser refuses (``OneLineParser``), so whoever parses its stdout always gets one.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import pkgutil
import signal
import sys
import time
from collections.abc import Callable
from typing import Any, NoReturn

import rig
import rig.commands
from rig import interrupts, outputs
from rig.errors import RigError
from rig.processes import TERMINATING_SIGNALS


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, as every other refusal of ``rig`` (``--help`` shows the usage).

    When the command line asks for ``--json`` (``json_wanted``, set by ``main``), the refusal is also printed on
    stdout as the one JSON object every failing ``--json`` command prints, ``{"command", "error"}``.
    """

    json_wanted = False

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)  # ``--js`` for ``--json`` would escape ``json_wanted``; options are spelt out
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self._refuse(self.prog, message, self._defaults.get("json_refusal"))

    def parse_args(self, args=None, namespace=None):  # type: ignore[override]
        """As argparse's, but arguments no parser took are refused by the (sub-)command that was given them."""
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            self._refuse(getattr(parsed, "prog", self.prog), f"unrecognized arguments: {' '.join(extras)}",
                         getattr(parsed, "json_refusal", None))
        return parsed

    def _refuse(self, prog: str, message: str, record: Callable[[str], dict[str, Any]] | None = None) -> NoReturn:
        """``record``: the parser's ``json_refusal`` default, the keys its command's object always has (``rig run``:
        ``stop_reason``, ``log``, ``metrics``)."""
        if OneLineParser.json_wanted:
            refusal = {**(record(message) if record is not None else {}), "command": prog.removeprefix("rig").strip(), "error": message}
            print(json.dumps(refusal))  # one line: a JSON-lines reader too
        self.exit(2, f"{prog}: error: {message} (see {prog} --help)\n")


def command_modules() -> dict[str, str]:
    """Each command's name (``replay-ci``) and its module's (``replay_ci``): the public modules of ``rig.commands``."""
    return {info.name.replace("_", "-"): info.name for info in pkgutil.iter_modules(rig.commands.__path__)
            if not info.name.startswith("_")}


def build_parser(command: str | None = None, *, listing: bool = False) -> argparse.ArgumentParser:
    """The parser of ``rig``, its subcommands registered (``OneLineParser``s too): every discovered one, or ``command``'s.

    ``command`` (the first word of the command line): when a module of ``rig.commands`` is named after it
    (``replay-ci`` → ``replay_ci``), only that module is imported and registered, so a command loads its own
    dependencies only (``rig estop`` in 0.2–0.3 s instead of the 2.1–2.8 s of importing every command's SciPy);
    otherwise (``rig --help``, a misspelt command) every command is, or, with ``listing``, every command is given a
    parser with its summary alone (``rig.commands.SUMMARIES``), importing none: all that such a command line shows.
    """
    parser = OneLineParser(prog="rig", description="Hardware-in-the-loop test-rig runtime.")
    parser.add_argument("--version", action="version", version=f"rig {rig.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    modules = command_modules()
    if command in modules:
        importlib.import_module(f"rig.commands.{modules[command]}").register(sub)
    elif listing:
        for word in sorted(modules):
            sub.add_parser(word, help=rig.commands.SUMMARIES[word])
    else:
        for word in sorted(modules):
            importlib.import_module(f"rig.commands.{modules[word]}").register(sub)
    _name_each(parser)
    return parser


def _name_each(parser: argparse.ArgumentParser) -> None:
    """Every (sub-)parser puts its ``prog`` in the arguments it parses (``args.prog``: the command that was run)."""
    parser.set_defaults(prog=parser.prog)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _name_each(sub)


def inputs_of(args: argparse.Namespace) -> dict[str, str | None]:
    """The files a parsed command reads, by argument: ``LOG`` (one or more), ``--rig``, ``--plant``."""
    logs = getattr(args, "logs", None)  # staticmap's LOGs (replay-ci's --logs is a folder, written into by nothing)
    logs = logs if isinstance(logs, list) and logs else [getattr(args, "log", None)]
    files = {"LOG" if len(logs) == 1 else f"LOG {k + 1}": log for k, log in enumerate(logs)}
    return {**files, "--rig": getattr(args, "rig", None), "--plant": getattr(args, "plant", None)}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``rig`` console script."""
    started_s = time.time()  # ``rig run``: an e-stop sent from here on stops it (``rig.estop.missed``)
    argv = sys.argv[1:] if argv is None else argv
    OneLineParser.json_wanted = "--json" in argv
    command = argv[0] if argv and not argv[0].startswith("-") else None
    # a Ctrl-C (or SIGTERM, SIGHUP) swallowed on its way still stops a command that writes files; from here on, also
    # while the command's modules load
    with contextlib.ExitStack() as watching:
        try:
            # a signal may come as soon as its handler is set, while ``watched`` still sets the others
            watching.enter_context(interrupts.watched())
            # imports the command's modules (NumPy, SciPy …): up to seconds in which Ctrl-C may come
            parser = build_parser(command, listing=True)
        except KeyboardInterrupt:
            if OneLineParser.json_wanted:
                print(json.dumps({**rig.commands.never_began(command or "", "interrupted"), "command": command,
                                  "error": "interrupted"}))
            print("rig: interrupted", file=sys.stderr)
            return 130
        try:
            args = parser.parse_args(argv)  # ``--help`` prints here (``rig run sweep --help | head``)
        except BrokenPipeError:
            return _reader_gone()
        args.started_s = started_s
        outputs.reading(inputs_of(args))
        try:
            return _dispatch(args)
        finally:
            outputs.reading({})  # this command's inputs guard nothing after it (a caller in the same process)


def _dispatch(args: argparse.Namespace) -> int:
    """Run the command's handler; its errors as one line and an exit code."""
    try:
        code = _handle(args)
        sys.stdout.flush()  # a reader that left early (``rig info LOG | head``) shows here, not as noise at exit
        return code
    except RigError as exc:  # named as the parser names its refusals: the whole command (``rig design sigma``)
        print(f"{args.prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{args.prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return _reader_gone()


def _reader_gone() -> int:
    """Exit code of a command whose reader closed stdout early: nothing more to say, and nobody to say it to."""
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the interpreter's own flush at exit fails no more
    return 1  # as Python itself on a closed pipe


def _handle(args: argparse.Namespace) -> int:
    """The handler's exit code. With ``--json``, an error it raises is printed as one JSON object first: the
    record of the parser's ``json_failure`` (``rig run``: the run's summary), by default ``failure_record``."""
    try:
        return int(args.func(args) or 0)
    except (Exception, KeyboardInterrupt) as exc:
        if getattr(args, "json", False) is True and not isinstance(exc, BrokenPipeError):
            # not imported at the top, so `rig --help` and `rig estop` load no NumPy or rich; a --json command has
            from rig.commands._common import failure_record, print_json

            print_json(getattr(args, "json_failure", failure_record)(args, exc), one_line=getattr(args, "json_lines", False))
        raise


def entry() -> NoReturn:
    """The ``rig`` console script: ``main``'s exit code. ``main`` watches the terminating signals itself
    (``rig.interrupts.watched``); once it has returned they are ignored, so one that comes as the interpreter shuts
    down (Python then puts back the default actions of the handlers it set) does not kill a command that has said its
    outcome: a SIGTERM there had made a completed run's exit -15. Nothing is set before ``main``: a handler there
    would swallow a signal that comes before ``watched`` is in place. A signal ignored as ``rig`` starts stays ignored."""
    code = main()
    for signum in TERMINATING_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
    sys.exit(code)


if __name__ == "__main__":
    entry()
