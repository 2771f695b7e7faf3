"""``rig emulate --rig RIG.toml [--json]``: serve a rig's device emulators in real time until Ctrl-C.

Opens one pseudo-terminal per device (the same emulators the ``emulated``
backend uses, streaming at their own rates from one simulated plant), prints
per device (and per ``[buses.X]`` table, for the devices on a CAN bus) what a bench rig file would put
in its port field, then serves
until Ctrl-C, SIGTERM or SIGHUP — so drivers and third-party tools can be tried by hand.
As it stops it says what output no one read was dropped, per device (as a tty
drops it; ``--json``: a last line ``{"dropped_bytes": {NAME: N}}``).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from typing import Any

from drivers.emulator_process import Emulators, WorldClock, serve_forever
from rig.commands import SUMMARIES
from rig.commands._common import add_rig_arguments, load_rig
from rig.errors import ConfigError
from rig.processes import TERMINATING_SIGNALS

STEP_S = 0.001  # longest plant integration sub-step [s]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``emulate`` subcommand."""
    p = sub.add_parser("emulate", help=SUMMARIES["emulate"])
    add_rig_arguments(p)
    p.add_argument("--json", action="store_true", help='print {"devices": {NAME: {protocol, transport, address}}, '
                   '"buses": {BUS: {transport, address, devices}}} on one line, and {"dropped_bytes": {NAME: N}} as it stops '
                   '(a failure: {"command", "error"} on one line)')
    p.set_defaults(func=main, json_lines=True)


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig emulate``. Ctrl-C, SIGTERM and SIGHUP stop it from the start: once the emulators are built
    (at once, if one came while they were), their ports are closed and their address folder removed."""
    running = True

    def stop(*_: object) -> None:
        nonlocal running
        running = False

    # a signal ignored as rig started stays ignored (``nohup``); none raises, so none can come between the ports'
    # opening and the ``finally`` that closes them
    previous = {signum: signal.signal(signum, stop) for signum in TERMINATING_SIGNALS
                if signal.getsignal(signum) is not signal.SIG_IGN}
    try:
        cfg, document = load_rig(args)
        if not cfg.devices:  # nothing to serve: it would wait for a stop, serving nothing
            raise ConfigError("--rig", f"{args.rig} has no [devices.NAME]: nothing to emulate (a plant-only rig is for "
                                       "rig plant and the simulations)")
        clock_s = WorldClock(started=True)
        emulators = Emulators(document, STEP_S, clock_s)
    except BaseException:
        _restore(previous)
        raise
    try:
        if args.json:
            print(json.dumps({"devices": emulators.table, "buses": emulators.buses}), flush=True)
        else:
            for name, entry in emulators.table.items():
                print(f"{name}: {entry['protocol']} over {entry['transport']} at {entry['address']}", flush=True)
            for bus, entry in emulators.buses.items():
                print(f"buses.{bus}: {entry['transport']} at {entry['address']} ({', '.join(entry['devices'])})", flush=True)
            print("serving; Ctrl-C to stop", flush=True)
        serve_forever(emulators, clock_s, lambda: running)
    finally:
        dropped = emulators.dropped_bytes()
        emulators.close()
        _restore(previous)
    if args.json:
        print(json.dumps({"dropped_bytes": dropped}), flush=True)
    lost = ", ".join(f"{name} {n} bytes" for name, n in dropped.items() if n)
    print("rig emulate: stopped; its ports are closed" + (f" (output no one read, dropped: {lost})" if lost else ""), file=sys.stderr)
    return 0


def _restore(previous: dict[int, Any]) -> None:
    """The signal handlers as they were before ``main``."""
    for signum, action in previous.items():
        signal.signal(signum, action)
