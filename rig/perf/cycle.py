"""Where a lockstep cycle's time goes: exclusive wall time of each part of the per-cycle path [µs per cycle].

``measure(run)`` replaces, while ``run()`` executes, the methods that make up
each part (``PARTS``) with timed wrappers, and restores them afterwards. Time
is charged to the innermost part running: a driver's write excludes the
emulator it feeds through the lockstep link, and the emulator excludes the
world it advances. What the session's cycle does outside every part is
``session``; what the loop does outside the cycle (pacing, the timing row) is
``loop``. The account runs from the first cycle to the loop's end. The timers
cost ``timer_ns_per_call`` per wrapped call (measured on an empty function,
reported apart), so ``instrumented_us`` is a little above a clean run's cycle
time.

This is the account behind "what bounds lockstep speed": the per-cycle budget
of ``1e6 / (rate_hz · target)`` µs (20 µs for 50× at 1 kHz) against the parts.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from drivers.ioboard.device import IOBoardDevice
from drivers.ioboard.driver import IOBoard
from drivers.ioboard.emulator import IOBoardEmulator
from drivers.ioboard.firmware_sim import FirmwareBoardEmulator
from drivers.razor.device import RazorDevice
from drivers.razor.emulator import RazorEmulator
from drivers.sim_world import SimWorld
from rig import loop, session
from rig.columns import ColumnChannel
from rig.logfile import LogWriter
from rig.safety import Envelope
from rig.supervisor import Supervisor

CYCLE = (session._Cycle, "__call__")  # the root: what it does outside the parts below is "session"
PARTS: dict[str, list[tuple[type, str]]] = {
    "ioboard_driver": [(IOBoardDevice, "begin_cycle"), (IOBoardDevice, "poll"), (IOBoardDevice, "write"), (IOBoard, "_send"),
                       (IOBoard, "receive")],
    "ioboard_emulator": [(IOBoardEmulator, "feed"), (IOBoardEmulator, "emit"), (FirmwareBoardEmulator, "feed"), (FirmwareBoardEmulator, "emit")],
    "imu_driver": [(RazorDevice, "poll")],
    "imu_emulator": [(RazorEmulator, "feed"), (RazorEmulator, "emit")],
    "world": [(SimWorld, "advance_to"), (SimWorld, "set_input"), (SimWorld, "set_inputs"), (SimWorld, "outputs"), (SimWorld, "state")],
    "safety": [(Supervisor, "step"), (Envelope, "clamp")],
    "logging": [(ColumnChannel, "add"), (LogWriter, "flush")],
}


@dataclass(frozen=True)
class CycleParts:
    """Per-cycle exclusive time [µs] of each part of a lockstep run (``measure``)."""

    cycles: int
    parts_us: dict[str, float]  # PARTS' names that ran, "experiment", "session", "loop"; they add up to instrumented_us
    calls_per_cycle: float  # wrapped calls per cycle
    timer_ns_per_call: float  # what one wrapped call costs the timers [ns]
    instrumented_us: float  # the instrumented loop's wall time per cycle, first cycle to loop end


class _Ledger:
    """Exclusive time per part: the part on top of the stack is charged until a wrapped call enters or leaves.

    Nothing is charged before ``start`` or after ``stop``; between them the bottom of the stack is the
    part that owns the time outside every wrapped call.
    """

    def __init__(self) -> None:
        self.ns: dict[str, int] = {}
        self.calls = 0
        self._stack: list[str] = []
        self._mark = [0]

    def start(self, part: str) -> None:
        """Charge ``part`` from now on for the time outside every wrapped call (no-op once started)."""
        if not self._stack:
            self.ns.setdefault(part, 0)
            self._stack.append(part)
            self._mark[0] = time.perf_counter_ns()

    def stop(self) -> None:
        """Charge what is running up to now, then stop charging."""
        if self._stack:
            self.ns[self._stack[-1]] += time.perf_counter_ns() - self._mark[0]
            self._stack.clear()

    def timed(self, part: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` charging its own time (less that of the wrapped calls it makes) to ``part`` while started."""
        clock, stack, mark, ns = time.perf_counter_ns, self._stack, self._mark, self.ns
        ns.setdefault(part, 0)

        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            if not stack:
                return fn(*args, **kwargs)
            now = clock()
            ns[stack[-1]] += now - mark[0]
            stack.append(part)
            self.calls += 1
            mark[0] = now
            try:
                return fn(*args, **kwargs)
            finally:
                now = clock()
                ns[stack.pop()] += now - mark[0]
                mark[0] = now

        return wrapper


def timer_cost_ns(calls: int = 20000) -> float:
    """What one wrapped call adds [ns]: an empty function timed bare and through the ledger (min of 5 rounds)."""

    def empty() -> None:
        return None

    ledger = _Ledger()
    wrapped = ledger.timed("empty", empty)
    ledger.start("outside")
    best = []
    for fn in (empty, wrapped):
        rounds = []
        for _ in range(5):
            t0 = time.perf_counter_ns()
            for _ in range(calls):
                fn()
            rounds.append(time.perf_counter_ns() - t0)
        best.append(min(rounds))
    return max(0.0, (best[1] - best[0]) / calls)


def measure(run: Callable[[], session.RunSummary], experiment_class: type) -> CycleParts:
    """Run ``run()`` (a lockstep ``session.run`` of an ``experiment_class`` experiment) with every part timed.

    The account runs from the first cycle's start to the loop's end (``rig.loop``'s ``_run`` returning):
    the handshakes before and the closing after are left out.
    """
    ledger = _Ledger()
    targets = [(part, owner, name) for part, methods in PARTS.items() for owner, name in methods]
    targets += [("experiment", experiment_class, "step")]
    originals = [(owner, name, owner.__dict__[name]) for _, owner, name in [*targets, ("session", *CYCLE)]]
    original_run = loop._run
    for part, owner, name in targets:
        setattr(owner, name, ledger.timed(part, owner.__dict__[name]))
    timed_cycle = ledger.timed("session", CYCLE[0].__dict__[CYCLE[1]])

    def cycle(*args: Any) -> Any:
        ledger.start("loop")
        return timed_cycle(*args)

    def loop_run(*args: Any) -> Any:
        try:
            return original_run(*args)
        finally:
            ledger.stop()

    setattr(*CYCLE, cycle)
    loop._run = loop_run
    try:
        summary = run()
    finally:
        loop._run = original_run
        for owner, name, original in originals:
            setattr(owner, name, original)
    cycles = max(1, summary.cycles)
    total_ns = sum(ledger.ns.values())
    return CycleParts(cycles=summary.cycles, parts_us={part: ns / cycles / 1e3 for part, ns in ledger.ns.items() if ns},
                      calls_per_cycle=ledger.calls / cycles, timer_ns_per_call=timer_cost_ns(),
                      instrumented_us=total_ns / cycles / 1e3)
