"""``rig estop [--rig RIG] [--clear]``: e-stop running rigs from another terminal, or re-arm a latched rig.

See ``rig.estop``: every registered ``rig run`` (of ``--rig``, or all) gets the
e-stop signal — outputs safe within one loop period, the log finalized,
``stop_reason`` ``estop`` — and its rig stays latched (``rig run`` refuses it)
until ``rig estop --clear --rig RIG``.
"""

from __future__ import annotations

import argparse

from rig import config, estop
from rig.commands import SUMMARIES
from rig.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``estop`` subcommand."""
    p = sub.add_parser("estop", help=SUMMARIES["estop"])
    p.add_argument("--rig", help="rig file (default: every running rig)")
    p.add_argument("--clear", action="store_true", help="re-arm: remove the rig's e-stop latch (needs --rig)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig estop``."""
    name = config.rig_name(args.rig) if args.rig else None
    if args.clear:
        if name is None:
            raise ConfigError("--clear", "needs --rig: re-arming is per rig")
        print(f"{name}: re-armed (latch cleared)" if estop.clear(name) else f"{name}: was not latched")
        return 0
    runs = estop.request(name)
    for entry in runs:
        print(f"e-stop sent to rig run pid {entry['pid']} ({entry['rig']})")
    if not runs:
        print("no running rig found" + (f" for {name}" if name else ""))
    if name:
        print(f"{name}: latched until `rig estop --clear --rig {args.rig}`")
    return 0
