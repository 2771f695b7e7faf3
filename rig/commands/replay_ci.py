"""``rig replay-ci [--logs DIR] [--json]``: replay every reference log as its ``*.expect.toml`` says (``rig.replayci``).

Prints one line per replay (passed or the regressions, and its speed × real
time); exit 0 when all pass, 1 on any regression.
"""

from __future__ import annotations

import argparse

from rig import replayci
from rig.commands import SUMMARIES
from rig.commands._common import print_json


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``replay-ci`` subcommand."""
    p = sub.add_parser("replay-ci", help=SUMMARIES["replay-ci"])
    p.add_argument("--logs", default="logs", help="folder of logs and their *.expect.toml (default logs)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig replay-ci``."""
    results = replayci.run(args.logs)
    failed = [r for r in results if r.failures]
    if args.json:
        print_json({"passed": not failed, "results": [r.as_dict() for r in results]})
    else:
        for r in results:
            verdict = "ok" if not r.failures else "REGRESSION: " + "; ".join(r.failures)
            print(f"{r.log} {r.mode} (plant {r.plant}): {verdict}  [{r.speed_x:.0f}× real time]")
        print(f"{len(results) - len(failed)}/{len(results)} replays passed")
    return 1 if failed else 0
