"""Safety envelope: clamp and slew-limit actuator commands; trip on sensors outside their range or rate limits.

Pure logic with no I/O and no clock of its own (times come in as parameters),
so it is unit-tested directly. A tripped envelope stays tripped: the run stops
and outputs go to safe values.

A sensor's rate is measured between the cycles its value changes, over the
time between those changes, so a stream slower than the loop (an IMU at
100 Hz under a 500-Hz loop) is not mistaken for a jump, and a quantized
encoder moving slowly reads its true slow rate. The session times each value
by when it was measured (the device's own clock when its samples carry one,
else their arrival), not by the cycle's scheduled time: a cycle that starts
late reads data newer than its schedule says, and a polled reply's arrival
jitters by a good part of a 1-kHz period.

A rate spans at least the limit's window (``rate_window_ms``, default
``RATE_WINDOW_S``, 5 ms): it is taken from the latest change at least that long
before the new value, not from the change just before it. Times of arrival
bunch: frames that queued while the host or the adapter was held up arrive
in one read, the next a fraction of a millisecond later (an SLCAN encoder on a
loaded host: nothing for 9 ms, then position 75 and, 1.8 ms later by arrival,
69: 6 counts read as 5.1 rad/s where the arm moved at 0.9 rad/s, 17 counts in
28 ms), and one count of a quantized encoder over 0.25 ms is 6 rad/s. Over 5 ms one
count (4096 a turn) is 0.3 rad/s, and that run's rate reads 1.1 rad/s. A
stream of 200 Hz or slower is judged between its samples' changes as
before. The price: a step inside the window is judged with what came before
it, so a trip needs the motion to last; and no rate is judged before the
channel's first change is a window old.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from rig.config import Limit

RATE_WINDOW_S = 0.005  # a rate spans at least this much of its changes unless the limit says otherwise [s]
SPAN_TOLERANCE_S = 1e-6  # a span this much short of the window counts as the window: a 200-Hz stream's 5 ms, in floats


@dataclass(frozen=True)
class Trip:
    """Why the envelope tripped: a value outside [min, max], or a rate above ``rate_max`` (``rate`` set)."""

    channel: str
    value: float
    limit: Limit
    rate: float | None = None

    def message(self) -> str:
        """One human-readable line."""
        if self.rate is not None:
            return f"{self.channel} moving at {self.rate:.6g}/s, beyond rate_max {self.limit.rate_max:g}/s"
        return f"{self.channel} = {self.value:.6g} outside [{self.limit.min:g}, {self.limit.max:g}]"


class Envelope:
    """Limits by channel name (``RigConfig.limits``)."""

    def __init__(self, limits: dict[str, Limit]) -> None:
        self._limits = limits
        self.channels = tuple(limits)  # the channels it checks: the others' values change nothing here
        self.trip: Trip | None = None
        self._window_s = {name: RATE_WINDOW_S if limit.rate_window_ms is None else limit.rate_window_ms / 1000.0
                          for name, limit in limits.items()}
        # channel → its changes (time [s], value), oldest first: the latest one at least a window old, then the newer
        self._changed: dict[str, deque[tuple[float, float]]] = {}

    def clamp(self, channel: str, value: float, safe: float = 0.0, previous: float | None = None, dt_s: float = 0.0) -> tuple[float, bool]:
        """Command within its limits and its slew rate from ``previous`` over ``dt_s`` [s], and whether it was limited.

        NaN means stop → ``safe`` at once (never slew-limited).
        """
        if math.isnan(value):
            return safe, True
        limit = self._limits.get(channel)
        if limit is None:
            return value, False
        clamped = min(limit.max, max(limit.min, value))
        if limit.slew_max is not None and previous is not None:
            step = limit.slew_max * dt_s
            clamped = min(previous + step, max(previous - step, clamped))
        return clamped, clamped != value

    def violations(self, sensors: Iterable[tuple[str, float]]) -> list[str]:
        """Every ``(channel, value)`` outside its [min, max] (NaN included), one line each; no latching."""
        out = []
        for name, value in sensors:
            limit = self._limits.get(name)
            if limit is not None and not limit.min <= value <= limit.max:
                out.append(Trip(name, value, limit).message())
        return out

    def observe(self, t_s: float, sensors: Iterable[tuple[str, float]],
                measured_at: Callable[[str], float] | None = None) -> list[tuple[str, float]]:
        """Record values for the rate checks; returns the rates [unit/s] of the channels that changed, each from the
        latest change at least the channel's window before (none yet when no change is that old; see module docstring).

        A value's time is ``measured_at(channel)`` [s] when given — when its sample was measured, so a cycle
        that starts late (its data newer than its scheduled time) does not inflate the rate — else ``t_s`` [s].
        A time before the channel's latest change (a device clock that restarted) starts its history again.
        """
        rates = []
        for name, value in sensors:
            limit = self._limits.get(name)
            if limit is None or limit.rate_max is None:
                continue
            t = t_s if measured_at is None else measured_at(name)
            changes = self._changed.get(name)
            if changes is None:
                self._changed[name] = deque([(t, value)])
                continue
            if value == changes[-1][1]:
                continue
            if t == changes[-1][0]:  # no time between them: the newer value stands
                changes.pop()
            elif t < changes[-1][0]:  # back in time: a history anew
                changes.clear()
            else:
                since = t - self._window_s[name] + SPAN_TOLERANCE_S
                while len(changes) > 1 and changes[1][0] <= since:
                    changes.popleft()
                t_ref, value_ref = changes[0]
                if t_ref <= since:  # before t: every change kept is
                    rates.append((name, (value - value_ref) / (t - t_ref)))
            changes.append((t, value))
        return rates

    def check(self, sensors: Iterable[tuple[str, float]], t_s: float | None = None,
              measured_at: Callable[[str], float] | None = None) -> Trip | None:
        """Trip (once, and stay tripped) if any ``(channel, value)`` with a limit is outside it (NaN included),
        or, given the time ``t_s`` [s], moves faster than its ``rate_max`` (timed by ``measured_at``, see ``observe``)."""
        if self.trip is None:
            sensors = list(sensors)
            for name, value in sensors:
                limit = self._limits.get(name)
                if limit is not None and not limit.min <= value <= limit.max:
                    self.trip = Trip(name, value, limit)
                    return self.trip
            if t_s is not None:
                for name, rate in self.observe(t_s, sensors, measured_at):
                    limit = self._limits[name]
                    if abs(rate) > limit.rate_max:
                        self.trip = Trip(name, math.nan, limit, rate)
                        break
        return self.trip

    def reset(self) -> None:
        """Clear a trip and the rate history (an explicit re-arm)."""
        self.trip = None
        self._changed.clear()
