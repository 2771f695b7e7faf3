"""Clocks of a run: wall (monotonic, real sleeping) and virtual (lockstep: an event queue, no waiting).

Both count integer nanoseconds from the start of the run, so every timestamp
in a log comes from one clock.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable

from rig import realtime


class WallClock:
    """Monotonic time since construction; ``sleep_until_ns`` sleeps, then spins the last stretch.

    ``spin_ns`` is the spin budget [ns]: how long before a deadline the OS sleep
    ends and a busy-wait takes over (it absorbs the kernel's wake-up latency at
    the cost of that much CPU per cycle); default ``rig.realtime.current().spin_us``.
    """

    virtual = False

    def __init__(self, spin_ns: int | None = None) -> None:
        self._t0 = time.monotonic_ns()
        self._spin_ns = round(realtime.current().spin_us * 1e3) if spin_ns is None else spin_ns

    def now_ns(self) -> int:
        """Nanoseconds since the clock started (or was ``rebase``d)."""
        return time.monotonic_ns() - self._t0

    def rebase(self) -> None:
        """Make now the clock's zero (the loop's t = 0: device times during the run then share its origin)."""
        self._t0 = time.monotonic_ns()

    def now_s(self) -> float:
        """Seconds since the clock started."""
        return self.now_ns() * 1e-9

    def sleep_until_ns(self, t_ns: int) -> None:
        """Return at (or just after) time ``t_ns``; returns at once if it has passed."""
        remaining = t_ns - self.now_ns()
        if remaining > self._spin_ns:
            time.sleep((remaining - self._spin_ns) * 1e-9)
        while self.now_ns() < t_ns:
            pass


VIRTUAL_BACKENDS = ("lockstep", "replay")  # the backends on a ``VirtualClock``: the log writer may block rather than drop


class VirtualClock:
    """Simulated time with an event queue: ``sleep_until_ns`` runs every event due, in order, then jumps.

    Device emulators ``schedule`` what happens between loop ticks (an IMU
    sample at its own rate, a watchdog expiry); while an event's callback runs,
    ``now_ns`` is that event's time, so the plant is integrated to exactly there.
    """

    virtual = True

    def __init__(self) -> None:
        self._t_ns = 0
        self._queue: list[tuple[int, int, Callable[[], None]]] = []
        self._order = 0

    def now_ns(self) -> int:
        """Current virtual time [ns]."""
        return self._t_ns

    def now_s(self) -> float:
        """Current virtual time [s]."""
        return self._t_ns * 1e-9

    def rebase(self) -> None:
        """Nothing to do: opening devices takes no virtual time, so the loop starts at 0 already."""
        assert self._t_ns == 0, "rebase after virtual time ran"

    def schedule(self, t_ns: int, callback: Callable[[], None]) -> None:
        """Run ``callback()`` at virtual time ``t_ns`` (events at equal times run in scheduling order)."""
        heapq.heappush(self._queue, (max(t_ns, self._t_ns), self._order, callback))
        self._order += 1

    def sleep_until_ns(self, t_ns: int) -> None:
        """Run the events due up to ``t_ns``, then advance virtual time there (never backwards)."""
        queue = self._queue
        while queue and queue[0][0] <= t_ns:
            t_event, _, callback = heapq.heappop(queue)
            self._t_ns = max(self._t_ns, t_event)
            callback()
        if t_ns > self._t_ns:
            self._t_ns = t_ns


Clock = WallClock | VirtualClock
