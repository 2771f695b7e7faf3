"""``rig`` command line: discovers subcommands in ``rig.commands``.

Each public module in ``rig/commands/`` (no leading underscore) exposes ``register(subparsers)``, which adds
its parser and sets ``func(args) -> int`` as the handler. Errors the user
caused (``RigError``) print one line and exit 2; Ctrl-C exits 130; a closed stdout (``| head``) exits 1 quietly.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys

import rig
import rig.commands
from rig import outputs
from rig.errors import RigError


def build_parser() -> argparse.ArgumentParser:
    """The full parser, with every discovered subcommand registered."""
    parser = argparse.ArgumentParser(prog="rig", description="Hardware-in-the-loop test-rig runtime.")
    parser.add_argument("--version", action="version", version=f"rig {rig.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for info in sorted(pkgutil.iter_modules(rig.commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"rig.commands.{info.name}")
        module.register(sub)
    return parser


def inputs_of(args: argparse.Namespace) -> dict[str, str | None]:
    """The files a parsed command reads, by argument: ``LOG`` (one or more), ``--rig``, ``--plant``."""
    logs = getattr(args, "logs", None)  # staticmap's LOGs (replay-ci's --logs is a folder, written into by nothing)
    logs = logs if isinstance(logs, list) and logs else [getattr(args, "log", None)]
    files = {"LOG" if len(logs) == 1 else f"LOG {k + 1}": log for k, log in enumerate(logs)}
    return {**files, "--rig": getattr(args, "rig", None), "--plant": getattr(args, "plant", None)}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``rig`` console script."""
    try:
        parser = build_parser()  # imports every command's modules (NumPy, SciPy …): seconds in which Ctrl-C may come
    except KeyboardInterrupt:
        print("rig: interrupted", file=sys.stderr)
        return 130
    args = parser.parse_args(argv)
    outputs.reading(inputs_of(args))
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a reader that left early (``rig info LOG | head``) shows here, not as noise at exit
        return code
    except RigError as exc:
        print(f"rig {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"rig {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing more to say, and nobody to say it to
        return 1  # as Python itself on a closed pipe


if __name__ == "__main__":
    sys.exit(main())
