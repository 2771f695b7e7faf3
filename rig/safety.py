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
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from rig.config import Limit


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
        self._changed: dict[str, tuple[float, float]] = {}  # channel → (time [s], value) of its latest change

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
        """Record values for the rate checks; returns the rates [unit/s] of the channels that changed.

        A value's time is ``measured_at(channel)`` [s] when given — when its sample was measured, so a cycle
        that starts late (its data newer than its scheduled time) does not inflate the rate — else ``t_s`` [s].
        """
        rates = []
        for name, value in sensors:
            limit = self._limits.get(name)
            if limit is None or limit.rate_max is None:
                continue
            t = t_s if measured_at is None else measured_at(name)
            last = self._changed.get(name)
            if last is None or value != last[1]:
                if last is not None and t > last[0]:
                    rates.append((name, (value - last[1]) / (t - last[0])))
                self._changed[name] = (t, value)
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
