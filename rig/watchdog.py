"""Host-side watchdog: a thread that makes the outputs safe when the loop stops cycling.

The loop ``kick``s it once per cycle. If no kick comes for ``limit_s``
(default max(3 loop periods, 10 ms)) — a stall in a device driver, the
garbage collector, the OS not scheduling the loop — the thread calls
``on_stall`` (the session writes every output's safe value, under the lock
that serializes device writes) once, and ``fired`` tells the loop to stop.
The board-side command watchdog remains the last line: a host that dies
entirely cannot run this thread either.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator

MIN_LIMIT_S = 0.010


def stall_limit_s(period_s: float, loop_stall_ms: float | None) -> float:
    """The watchdog's limit [s]: ``loop_stall_ms`` if set, else max(3 periods, 10 ms)."""
    return loop_stall_ms / 1000.0 if loop_stall_ms is not None else max(3.0 * period_s, MIN_LIMIT_S)


class HostWatchdog:
    """See module docstring; ``now_s`` is a monotonic wall clock [s]."""

    def __init__(self, limit_s: float, on_stall: Callable[[float], None], now_s: Callable[[], float] = time.monotonic) -> None:
        self.limit_s = limit_s
        self._on_stall = on_stall
        self._now_s = now_s
        self._last_kick = now_s()
        self._stop = threading.Event()
        self.fired = False
        self.stalled_for_s = 0.0  # how long the loop had been silent when it fired [s]
        self._paused = False
        self._thread = threading.Thread(target=self._watch, daemon=True, name="host-watchdog")

    def start(self) -> None:
        """Start watching (from now)."""
        self._last_kick = self._now_s()
        self._thread.start()

    def kick(self) -> None:
        """The loop completed a cycle."""
        self._last_kick = self._now_s()

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """Within the block the loop knowingly blocks in a bounded exchange, every output made safe before it
        (``rig.session``: a device's handshake after its port came back): no stall is counted; watching resumes
        from the block's end."""
        self._paused = True
        try:
            yield
        finally:
            self._last_kick = self._now_s()
            self._paused = False

    def _watch(self) -> None:
        poll_s = self.limit_s / 4.0
        while not self._stop.wait(poll_s):
            silent = self._now_s() - self._last_kick
            if silent > self.limit_s and not self._paused:
                self.fired, self.stalled_for_s = True, silent
                self._on_stall(silent)
                return

    def stop(self) -> None:
        """Stop watching (idempotent)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
