"""Serve a rig's device emulators over pseudo-terminals, in their own process, on the wall clock.

Run as ``python -m drivers.emulator_process``, reading the effective rig
document as one JSON line on stdin. It prints one JSON line
``{"ports": {device: path}}`` once the ptys are open, then serves until its
stdin closes (the host is done, or died). SIGINT, SIGTERM and SIGHUP are
ignored from the first line on, so a signal to the process group (Ctrl-C,
``timeout``, a closed SSH session) leaves it answering while the host makes
the outputs safe, and never prints a traceback. The plant steps on a fine grid
(``--step-ms``) and advances to the wall time of each host request.
"""

from __future__ import annotations

import signal

if __name__ == "__main__":  # before the imports below, which take a while
    for _signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(_signum, signal.SIG_IGN)

import argparse
import json
import os
import select
import sys
import time
import tty

from drivers import registry
from drivers.sim_world import SimWorld
from rig import config


def serve(doc: dict, step_s: float, control_fd: int) -> None:
    """Open one pty per device and answer the host until ``control_fd`` reaches EOF."""
    cfg = config.from_document(doc, "(emulator)")
    t0 = time.monotonic()

    def clock_s() -> float:
        return time.monotonic() - t0

    world = SimWorld.from_spec(cfg.plant, step_s)
    endpoints: dict[int, object] = {}
    ports: dict[str, str] = {}
    for name, device in cfg.devices.items():
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        emulator = registry.resolve(registry.PROTOCOLS[device.protocol].emulator)(cfg, name, world, clock_s)
        endpoints[master] = emulator
        ports[name] = os.ttyname(slave)
    print(json.dumps({"ports": ports}), flush=True)
    running = True
    while running:
        ready, _, _ = select.select([*endpoints, control_fd], [], [], 0.001)
        for fd in ready:
            if fd == control_fd:
                running = bool(os.read(control_fd, 4096))
                continue
            try:
                data = os.read(fd, 4096)
            except BlockingIOError:
                continue
            reply = endpoints[fd].feed(data)
            if reply:
                os.write(fd, reply)
        for emulator in endpoints.values():
            emulator.poll()


def main() -> None:
    """Entry point: rig document JSON on stdin."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--step-ms", type=float, default=1.0, help="plant integration step [ms]")
    args = parser.parse_args()
    stdin = sys.stdin.buffer
    line = stdin.readline()
    if not line:
        return  # the host went away before sending the rig (e.g. Ctrl-C while starting): exit quietly
    try:
        serve(json.loads(line), args.step_ms / 1000.0, stdin.fileno())
    except BrokenPipeError:  # ... or before reading the ports: exit quietly (stdout to /dev/null for the final flush)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


if __name__ == "__main__":
    main()
