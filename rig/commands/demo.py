"""``rig demo --out DIR``: the main job on the shipped helicopter rig, in lockstep simulation.

Runs the stepped-sine sweep of ``rigs/helicopter.toml`` (range 1 of seed 003's
refined elevation models) on the lockstep backend, computes the measured Bode
points and a fitted second-order model, and writes the log, a Bode plot and
the points and model as JSON into ``DIR``. ``DIR`` is created if missing (its
parent must exist; removed again if the demo fails before writing into it); files already in it are replaced only
with ``--overwrite``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

from rig import outputs
from rig.commands import identify, run
from rig.errors import ConfigError
from rig.plancheck import DEFAULT_MAX_DURATION_S

DEFAULT_RIG = Path(__file__).resolve().parents[2] / "rigs" / "helicopter.toml"


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    p = sub.add_parser("demo", help="sweep the simulated helicopter, identify its Bode points, plot them")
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


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig demo``."""
    if not Path(args.rig).exists():
        raise ConfigError("--rig", f"no rig file at {args.rig}")
    with outputs.folder(args.out, "--out") as out:  # a demo that failed before writing anything leaves no folder behind
        return _sweep_and_identify(args, out)


def _sweep_and_identify(args: argparse.Namespace, out: Path) -> int:
    """The demo's run, identification and files in the folder ``out``; the exit code."""
    log, plot, points = out / "demo-sweep.mcap", out / "demo-bode.png", out / "demo-bode.json"
    for path in (log, plot, points):
        outputs.check(path, "--out", args.overwrite)
    code = run.main(argparse.Namespace(experiment="sweep", rig=args.rig, overrides=args.overrides, backend="lockstep",
                                       out=str(log), overwrite=args.overwrite, json=False, view=False,
                                       max_duration=DEFAULT_MAX_DURATION_S, fault=[]))
    if code != 0:
        return code
    result, ident, title = identify.analyse(str(log))
    identify.bode_plot(ident, str(plot), title, args.overwrite)
    outputs.write(points, "--out", args.overwrite, lambda p: p.write_text(json.dumps(result, indent=2)))
    identify.print_points(result, title)
    print(f"log:   {log}\nplot:  {plot}\npoints: {points}")
    rig = invocation()
    print(f"next:  {rig} info {log}   |   {rig} identify {log} --json")
    return 0
