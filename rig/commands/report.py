"""``rig report LOG [--out DIR]``: one HTML page for a run (rig, parameters, metrics, figures, timing, health), from its log alone."""

from __future__ import annotations

import argparse
from pathlib import Path

from rig import logread
from rig.commands import SUMMARIES
from rig.commands._common import print_json


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``report`` subcommand."""
    p = sub.add_parser("report", help=SUMMARIES["report"])
    p.add_argument("log", help="MCAP log of `rig run`")
    p.add_argument("--out", metavar="DIR", help="folder for index.html and the figures (default: LOG without .mcap, + -report)")
    p.add_argument("--overwrite", action="store_true", help="replace the files of a report in DIR (index.html, the figures)")
    p.add_argument("--json", action="store_true", help="print what was written as JSON")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig report``."""
    from rig.report import write_report

    folder = Path(args.out) if args.out else Path(args.log).with_name(Path(args.log).stem + "-report")
    page, drawn, skipped = write_report(logread.read(args.log), folder, args.overwrite)
    if args.json:
        print_json({"page": str(page), "figures": drawn, "skipped": skipped})
    else:
        print(f"{args.log} → {page} ({len(drawn)} figures{'; not drawn: ' + ', '.join(skipped) if skipped else ''})")
    return 0
