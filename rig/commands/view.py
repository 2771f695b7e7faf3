"""``rig view LOG.mcap [--rrd OUT.rrd]``: a log as a rerun recording, in the entity layout of ``rig run --view``.

With ``--rrd`` the recording is written there; without it, it opens in a
rerun viewer when there is a display, else it is written next to the log
(``LOG.rrd``). rerun's analytics stay off (``rig.rerunenv``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rig import logread, outputs
from rig.commands import SUMMARIES
from rig.commands._common import add_overwrite_argument
from rig.errors import LogError


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``view`` subcommand."""
    p = sub.add_parser("view", help=SUMMARIES["view"])
    p.add_argument("log", help="MCAP log written by rig run")
    p.add_argument("--rrd", metavar="OUT.rrd", help="write the recording here instead of opening a viewer")
    add_overwrite_argument(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig view``."""
    from rig.liveview import has_display, write_log

    log = logread.read(args.log)
    if log.version < 2:
        raise LogError(f"{args.log}: log format version {log.version} (JSON column blocks) has no per-sample messages to view; "
                       "run it again with this rig")
    if log.damage:
        print(f"log damaged: {log.damage}; the recording holds what could be read")
    if args.rrd is None and has_display():
        print(f"{args.log} → {write_log(log, None)}")
        return 0
    option = "--rrd" if args.rrd is not None else "the recording next to LOG,"  # no --rrd was given: do not name it
    target = outputs.write(args.rrd or Path(args.log).with_suffix(".rrd"), option, args.overwrite, lambda p: write_log(log, p),
                           suffixes=(".rrd",))
    print(f"{args.log} → {target}")
    return 0
