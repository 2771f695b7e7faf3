"""``rig demo --out DIR``: the main job on the shipped helicopter rig, in lockstep simulation.

Runs the stepped-sine sweep of ``rigs/helicopter.toml`` (range 1 of seed 003's
refined elevation models) on the lockstep backend, computes the measured Bode
points and a fitted second-order model, and writes the log, a Bode plot and
the points and model as JSON into ``DIR``, all or none: the three files are one
``rig.outputs.Batch``, so a demo that fails or is stopped (an error, a sweep that
does not complete, Ctrl-C, SIGTERM or SIGHUP at any point) leaves none of them,
and the files of an earlier demo as they were. ``DIR`` is created if missing (its
parent must exist; removed again if the demo leaves it empty); files already in
it are replaced only with ``--overwrite``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

from rig import interrupts, outputs
from rig.commands import SUMMARIES, identify, run
from rig.errors import ConfigError, LogError
from rig.plancheck import DEFAULT_MAX_DURATION_S
from rig.session import RunSummary

DEFAULT_RIG = Path(__file__).resolve().parents[2] / "rigs" / "helicopter.toml"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    p = sub.add_parser("demo", help=SUMMARIES["demo"])
    p.add_argument("--out", default="out", help="output folder (default: out; created, but not its parent)")
    p.add_argument("--overwrite", action="store_true", help="replace the files of an earlier demo in --out")
    p.add_argument("--rig", default=str(DEFAULT_RIG), help="rig file (default: the shipped helicopter)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="override a rig/experiment value")
    p.set_defaults(func=main)


def invocation() -> str:
    """How to call this ``rig`` from here: ``rig`` if that is what the shell finds, else its path (``.venv/bin/rig``)."""
    script = Path(sys.executable).parent / "rig"
    found = shutil.which("rig")
    if found is not None and Path(found).resolve() == script.resolve():
        return "rig"
    return os.path.relpath(script) if script.exists() else "rig"


class _SweepStopped(Exception):
    """The demo's sweep stopped before its plan's end; ``code`` is the exit code ``rig run`` gives such a run."""

    def __init__(self, code: int) -> None:
        super().__init__(f"the sweep stopped (exit {code})")
        self.code = code


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig demo``."""
    if not Path(args.rig).exists():
        raise ConfigError("--rig", f"no rig file at {args.rig}")
    with run.interrupt_on_signals(), outputs.folder(args.out, "--out") as out:
        log, plot, points = out / "demo-sweep.mcap", out / "demo-bode.png", out / "demo-bode.json"
        for path in (log, plot, points):
            outputs.check(path, "--out", args.overwrite)  # before the sweep, not after it
        try:
            with outputs.Batch("--out", args.overwrite) as batch:
                summary, result, title = _sweep_and_identify(args, batch, log, plot, points)
        except _SweepStopped as stopped:
            return stopped.code
    run.print_summary(summary, str(log))
    identify.print_points(result, title)
    print(f"log:   {log}\nplot:  {plot}\npoints: {points}")
    rig = invocation()
    print(f"next:  {rig} info {log}   |   {rig} identify {log} --json")
    return 0


def _sweep_and_identify(args: argparse.Namespace, batch: outputs.Batch, log: Path, plot: Path,
                        points: Path) -> tuple[RunSummary, dict[str, Any], str]:
    """The demo's sweep, identification and its three files, written into ``batch``; the sweep's summary, the points
    and model, and the plot's title. ``_SweepStopped`` (its summary printed) if the sweep did not complete."""
    staged = batch.stage(log)
    summary = run.execute(argparse.Namespace(experiment="sweep", rig=args.rig, overrides=args.overrides, backend="lockstep",
                                             out=str(staged), overwrite=True,  # the temporary is the batch's, to fill
                                             json=False, view=False, max_duration=DEFAULT_MAX_DURATION_S, fault=[]),
                          final=False)  # the identification follows: a Ctrl-C still stops the demo
    if summary.stop_reason != "completed":
        run.print_summary(summary, "not kept (a demo that stops keeps none of its files)")
        raise _SweepStopped(run.exit_code(summary))
    if interrupts.requested():  # a Ctrl-C as the sweep closed (which nothing cuts short): the demo stops now
        raise KeyboardInterrupt
    try:
        result, ident, title = identify.analyse(str(staged))
    except LogError as exc:  # it names the file it read, the batch's temporary, removed as the demo stops
        raise LogError(str(exc).replace(str(staged), f"{log} (not kept)")) from None
    result["log"] = str(log)  # where it is published, not its temporary
    batch.write(plot, identify.bode_writer(ident, title))
    batch.write(points, lambda p: p.write_text(json.dumps(result, indent=2)))
    return summary, result, title
