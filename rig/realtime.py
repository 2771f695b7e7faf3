"""Real-time options of a wall-clock loop: SCHED_FIFO, CPU pinning, ``mlockall``, the spin budget.

``configure(settings)`` sets them for the process; ``rig.loop.run`` engages
them on its own thread for the duration of a wall-clock loop (``engaged``),
after the backend and the log writer have spawned their processes, so those
keep the normal scheduler and every CPU. FIFO is requested with
``SCHED_RESET_ON_FORK`` (a child started during the loop is never real-time).
What the kernel refuses is reported in one line per option (``Engagement.messages``)
and the loop runs anyway with what was granted. ``probe`` tries them at once
and reverts, so ``rig run`` can say up front what will not be honoured.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
from collections.abc import Iterator
from dataclasses import dataclass, field

MCL_CURRENT, MCL_FUTURE = 1, 2  # <sys/mman.h>


@dataclass(frozen=True)
class RealtimeSettings:
    """What a wall-clock loop asks for; the defaults ask for nothing beyond the spin budget."""

    fifo_priority: int = field(default=0, metadata={"min": 0, "max": 99, "doc": "SCHED_FIFO priority 1..99 (0 = normal scheduler)"})
    cpus: tuple[int, ...] = field(default=(), metadata={"doc": "CPUs the loop thread is pinned to (empty = all)"})
    lock_memory: bool = field(default=False, metadata={"doc": "mlockall(MCL_CURRENT | MCL_FUTURE): no page faults in the loop"})
    spin_us: float = field(default=300.0, metadata={"min": 0.0, "doc": "busy-wait before each deadline [µs] (rig.clock.WallClock)"})


@dataclass
class Engagement:
    """What was granted: ``fifo`` (SCHED_FIFO in effect), ``cpus`` pinned to, ``memory_locked``; refusals in ``messages``."""

    fifo: bool = False
    cpus: tuple[int, ...] = ()
    memory_locked: bool = False
    messages: list[str] = field(default_factory=list)


_current = RealtimeSettings()


def configure(settings: RealtimeSettings) -> None:
    """Use ``settings`` for every wall-clock loop of this process from now on."""
    global _current
    _current = settings


def current() -> RealtimeSettings:
    """The settings wall-clock loops engage."""
    return _current


@contextlib.contextmanager
def using(settings: RealtimeSettings) -> Iterator[None]:
    """``configure(settings)`` within the block, then the previous settings again."""
    previous = _current
    configure(settings)
    try:
        yield
    finally:
        configure(previous)


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)


@contextlib.contextmanager
def engaged(settings: RealtimeSettings | None = None) -> Iterator[Engagement]:
    """Apply ``settings`` (default: ``current()``) to the calling thread within the block, then restore."""
    s = settings if settings is not None else _current
    out = Engagement()
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    affinity = os.sched_getaffinity(0)
    libc = None
    try:
        if s.cpus:
            try:
                os.sched_setaffinity(0, set(s.cpus))
                out.cpus = tuple(sorted(os.sched_getaffinity(0)))
            except OSError as exc:
                out.messages.append(f"CPU pinning to {list(s.cpus)} refused ({exc.strerror}); the loop may migrate between CPUs")
        if s.lock_memory:
            libc = _libc()
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
                out.memory_locked = True
            else:
                err = os.strerror(ctypes.get_errno())
                out.messages.append(f"mlockall refused ({err}): raise `ulimit -l` or grant CAP_IPC_LOCK; page faults may stall the loop")
        if s.fifo_priority:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(s.fifo_priority))
                out.fifo = True
            except OSError as exc:
                out.messages.append(
                    f"SCHED_FIFO priority {s.fifo_priority} refused ({exc.strerror}): run as root, grant CAP_SYS_NICE "
                    "or set `rtprio` in /etc/security/limits.conf; the loop runs on the normal scheduler"
                )
        yield out
    finally:
        if out.fifo:
            os.sched_setscheduler(0, policy, param)
        if out.memory_locked and libc is not None:
            libc.munlockall()
        if out.cpus:
            os.sched_setaffinity(0, affinity)


HELPER_NICENESS = -10  # device emulators ahead of ordinary processes (they stand in for hardware, which answers in bounded time)


def place_helpers(emulator_pid: int | None, writer_pid: int | None, settings: RealtimeSettings | None = None) -> list[str]:
    """Where a pinned loop's helper processes run; what was refused, one line each.

    The device emulators (standing in for hardware that has processors of its
    own) get the CPUs the loop does not use, niced to ``HELPER_NICENESS``. The
    log writer runs there too — except when emulators hold them and the loop is
    SCHED_FIFO (asked for and granted), which preempts the writer at once: then it shares the loop's
    CPUs, using the time the loop sleeps, rather than delaying the emulated
    devices' replies. Nothing moves unless the loop is pinned (``cpus``).
    """
    s = settings if settings is not None else _current
    if not s.cpus:
        return []
    others = set(os.sched_getaffinity(0)) - set(s.cpus)
    if not others:
        return []
    messages = []
    fifo = bool(s.fifo_priority) and probe(RealtimeSettings(fifo_priority=s.fifo_priority)).fifo  # asked for and granted
    writer_cpus = set(s.cpus) if emulator_pid is not None and fifo else others
    for pid, cpus, what in ((emulator_pid, others, "device emulators"), (writer_pid, writer_cpus, "log writer")):
        if pid is None:
            continue
        try:
            os.sched_setaffinity(pid, cpus)
        except OSError as exc:
            messages.append(f"placing the {what} (pid {pid}) on CPUs {sorted(cpus)} refused ({exc.strerror})")
    if emulator_pid is not None:
        try:
            os.setpriority(os.PRIO_PROCESS, emulator_pid, HELPER_NICENESS)
        except OSError as exc:
            messages.append(f"niceness {HELPER_NICENESS} for the device emulators refused ({exc.strerror}): grant CAP_SYS_NICE; "
                            "they compete with ordinary processes")
    return messages


def probe(settings: RealtimeSettings | None = None) -> Engagement:
    """Try the settings now and revert at once: what a loop would be granted."""
    with engaged(settings) as granted:
        return granted
