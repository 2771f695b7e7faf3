"""Serve a rig's device emulators over pseudo-terminals, in real time, on the wall clock.

Run as ``python -m drivers.emulator_process`` (the ``emulated`` backend), it
reads ``{"rig": DOCUMENT, "faults": [...]}`` as one JSON line on stdin, prints one JSON
line ``{"devices": {NAME: {"protocol", "transport", "address"}}, "folder": F}``
once the ptys are open (``F`` holds the addresses: the host removes it if this
process dies first), then serves until its stdin closes (the host is done, or died),
and prints one last JSON line ``{"dropped_bytes": {NAME: N}}`` before it exits: per
device behind a pty, the bytes of output its pty could not take (``drivers.emulator_ports.Pty``; a device
on a shared bus has its bus's count). The host reads it as it stops the process
(``rig.backends``: the run summary's ``device_stats.NAME.emulator_dropped_bytes``).
An address is a stable symlink to the pty (like ``/dev/serial/by-id/…``), so
an ``unplug`` fault (``rig.faults``) can close the pty — the host's reads fail
as on a pulled USB cable — and replug a new one under the same name.
The simulated world's time stands at 0 until the host writes its next line
(the run's loop starts: ``WorldClock``). SIGINT, SIGTERM and SIGHUP are ignored
from the first line on, so a signal to the process group (Ctrl-C, ``timeout``, a
closed SSH session) leaves it answering while the host makes the outputs safe,
and never prints a traceback. ``rig emulate`` calls ``serve_forever`` directly.

One pty per device (or per shared ``[buses.X]``: every emulator on it sees the
host's bytes; a CAN bus is a pty with an SLCAN adapter emulator in front of its
node emulators, for python-can's ``slcan`` interface). Requests are answered as they arrive; what an emulator sends by
itself (an IMU streaming at its rate, a watchdog expiring) is sent at the time
its ``next_event_s`` names. The plant is integrated exactly to the time of
every exchange, and kept near the wall time while idle.
"""

from __future__ import annotations

import signal

if __name__ == "__main__":  # before the imports below, which take a while
    for _signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(_signum, signal.SIG_IGN)

import argparse
import functools
import gc
import glob
import json
import os
import select
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

from drivers import faulty, registry
from drivers.emulator_ports import Port, Pty, UdpPort
from drivers.sim_world import SimWorld
from rig import config
from rig.errors import RigError, SimulationError

IDLE_STEP_S = 0.001  # while idle the plant is integrated up to now at least this often, so a request finds it nearly there


FOLDER_PREFIX = "rig-emulated-"
OWNER_FILE = ".owner-pid"  # in an address folder: the process that serves it (no device name starts with a dot)


def remove_stale_folders(tmp: str) -> None:
    """Remove the address folders under ``tmp`` whose owner process is gone.

    A SIGKILL (of the run's process group, say) takes the emulator process before it can remove its folder. A
    folder without a readable owner file is left alone: it is being made, or an older ``rig`` made it.
    """
    for folder in glob.glob(os.path.join(glob.escape(tmp), FOLDER_PREFIX + "*")):
        try:
            with open(os.path.join(folder, OWNER_FILE)) as owner:
                pid = int(owner.read())
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except (OSError, ValueError):  # no owner file, or a live process of another user
            pass


class Emulators:
    """The rig's emulators on one simulated world behind their ptys, in the folder of their addresses.

    The folder is made in the temporary folder, after removing those of emulators that died without removing
    theirs (``remove_stale_folders``).
    """

    def __init__(self, doc: dict, step_s: float, clock_s: Callable[[], float], faults: list[dict] = ()) -> None:
        remove_stale_folders(tempfile.gettempdir())
        self.folder = tempfile.mkdtemp(prefix=FOLDER_PREFIX)
        with open(os.path.join(self.folder, OWNER_FILE), "w") as owner:
            owner.write(str(os.getpid()))
        try:
            self.table, self.buses, self.ptys, self.world, self.by_device = _build(doc, step_s, clock_s, self.folder, faults)
        except BaseException:  # a device that cannot be emulated (firmware not built, a bad document): no folder left
            shutil.rmtree(self.folder, ignore_errors=True)
            raise
        gc.collect()
        gc.freeze()  # what lives now is never scanned again, so a full collection while serving takes ~1 ms, not ~60

    def dropped_bytes(self) -> dict[str, int]:
        """Per device behind a pty, the output bytes its pty could not take so far (``Pty.dropped_bytes``)."""
        return {name: port.dropped_bytes for name, port in self.by_device.items() if isinstance(port, Pty)}

    def close(self) -> None:
        """Close every pty, remove the address folder and let the collector see what it built again."""
        for pty in self.ptys:
            pty.close()
        shutil.rmtree(self.folder, ignore_errors=True)
        gc.unfreeze()


def _build(doc: dict, step_s: float, clock_s: Callable[[], float], folder: str, faults: list[dict]
           ) -> tuple[dict[str, dict[str, str]], dict[str, dict[str, Any]], list[Port], SimWorld, dict[str, Port]]:
    """The address table (per device: ``transport`` — ``serial``, or ``slcan`` for a CAN bus whatever the
    bench uses — and ``address``, a symlink to the pty: python-can's ``slcan`` channel for a CAN bus), the
    same per ``[buses.X]`` (what a bench rig file puts in that table's ``transport`` and ``port``) with the
    ``devices`` on it, the ptys, the world and each device's pty."""
    cfg = config.from_document(doc, "(emulator)")
    world = SimWorld.from_spec(cfg.plant, step_s)
    ptys: dict[str, Port] = {}
    table: dict[str, dict[str, str]] = {}
    buses: dict[str, dict[str, Any]] = {}
    by_device: dict[str, Port] = {}
    for name, device in cfg.devices.items():
        key = f"bus:{device.bus}" if device.bus else name
        is_can = bool(device.bus) and cfg.buses[device.bus].transport in registry.CAN_TRANSPORTS
        address = os.path.join(folder, device.bus or name)
        if key not in ptys:
            if is_can:
                from drivers.slcan_pty import SlcanPty  # python-can: imported for a rig with a CAN bus only

                ptys[key] = SlcanPty(address)
            else:
                ptys[key] = UdpPort() if device.transport == "udp" else Pty(address)
        pty = ptys[key]
        by_device[name] = pty
        factory = registry.resolve(registry.PROTOCOLS[device.protocol].emulator)
        pty.emulators.append(faulty.build(factory, cfg, name, world, clock_s, faults))
        table[name] = {"protocol": device.protocol, "transport": pty.transport, "address": pty.address}
        if device.bus:
            buses.setdefault(device.bus, {"transport": pty.transport, "address": pty.address, "devices": []})["devices"].append(name)
    return table, buses, list(ptys.values()), world, by_device


def _replug(pty: Pty) -> None:
    """The port comes back: a device that restarts on it (``replugged``, e.g. the I/O board's ``emulated_reset_ms``) does."""
    pty.plug()
    for emulator in pty.emulators:
        replugged = getattr(emulator, "replugged", None)
        if replugged is not None:
            replugged()


def fault_schedule(emulators: Emulators, faults: list[dict]) -> list[tuple[float, Callable[[], None]]]:
    """(run time [s], action) of every unplug's start and end, in time order (``rig.faults.Fault.as_dict``; the other
    kinds act inside the emulators, ``drivers.faulty``, or in the host)."""
    actions = []
    for fault in faults:
        if fault["kind"] == "unplug":
            pty = emulators.by_device[fault["device"]]
            actions += [(fault["at_s"], pty.unplug), (fault["at_s"] + fault["duration_s"], functools.partial(_replug, pty))]
    return sorted(actions, key=lambda action: action[0])


def serve_forever(emulators: Emulators, clock_s: WorldClock, keep_running: Callable[[], bool],
                  control_fd: int | None = None, faults: list[tuple[float, Callable[[], None]]] = ()) -> None:
    """Answer hosts and emit device output on time until ``keep_running()`` is false or ``control_fd`` hits EOF.

    A line on ``control_fd`` starts the world clock (the host's loop begins).
    Between exchanges the plant is integrated up to the wall time every
    ``IDLE_STEP_S``, so answering a request costs only the last fraction of a
    millisecond of integration. ``faults`` run at their run times.
    """
    ptys, world = emulators.ptys, emulators.world
    pending = list(faults)
    while keep_running():
        while pending and clock_s.started and clock_s() >= pending[0][0]:
            pending.pop(0)[1]()
        by_fd = {p.master: p for p in ptys if p.plugged}
        watched = [*by_fd, *([control_fd] if control_fd is not None else [])]
        due = [t for p in ptys for e in p.emulators if (t := e.next_event_s()) is not None]
        due += [pending[0][0]] if pending and clock_s.started else []
        wait = IDLE_STEP_S if not due else min(IDLE_STEP_S, max(0.0, min(due) - clock_s()))
        ready, _, _ = select.select(watched, [], [], wait)
        if not ready:
            world.advance_to(clock_s())
        for fd in ready:
            if fd == control_fd:
                if not os.read(control_fd, 4096):
                    return
                clock_s.start()
                continue
            pty = by_fd[fd]
            data = pty.receive()
            if data:
                pty.send(pty.host_bytes(data))
        now = clock_s()
        for pty in ptys:
            output = pty.due_output(now)  # an unplugged device's output is lost
            if pty.plugged:
                pty.send(output)


class WorldClock:
    """The simulated world's time [s] on the wall clock: 0 until ``start()``, then seconds since.

    The emulated backend starts it when the run's loop starts, so the plant is
    in its initial state at the experiment's t = 0 however long the devices
    took to open; ``rig emulate`` starts it at once.
    """

    def __init__(self, started: bool = False) -> None:
        self._t0: float | None = time.monotonic() if started else None

    def start(self) -> None:
        """Let time run from now (idempotent)."""
        if self._t0 is None:
            self._t0 = time.monotonic()

    @property
    def started(self) -> bool:
        return self._t0 is not None

    def __call__(self) -> float:
        return 0.0 if self._t0 is None else time.monotonic() - self._t0


def main() -> None:
    """Entry point: rig document JSON on stdin."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--step-ms", type=float, default=1.0, help="longest plant integration sub-step [ms]")
    args = parser.parse_args()
    stdin = sys.stdin.buffer
    line = stdin.readline()
    if not line.endswith(b"\n"):
        return  # the host left before it had sent the whole rig
    clock_s = WorldClock()
    request = json.loads(line)
    try:
        emulators = Emulators(request["rig"], args.step_ms / 1000.0, clock_s, request.get("faults", []))
    except RigError as exc:  # the host says it in one line (rig.backends); a traceback here would be a second voice
        print(json.dumps({"error": str(exc)}), flush=True)
        sys.exit(1)
    try:
        print(json.dumps({"devices": emulators.table, "folder": emulators.folder}), flush=True)
        serve_forever(emulators, clock_s, lambda: True, stdin.fileno(), fault_schedule(emulators, request.get("faults", [])))
        print(json.dumps({"dropped_bytes": emulators.dropped_bytes()}), flush=True)
    except BrokenPipeError:  # the host left while we started, or without reading our statistics: exit quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except SimulationError as exc:  # the plant left floating point: the host stops the run with this line (rig.backends)
        print(json.dumps({"error": str(exc)}), flush=True)
        sys.exit(1)
    finally:
        emulators.close()


if __name__ == "__main__":
    main()
