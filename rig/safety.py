"""Safety envelope: clamp actuator commands to their limits, trip on sensors outside theirs.

Pure logic with no I/O and no clock of its own, so it is unit-tested directly.
A tripped envelope stays tripped: the run stops and outputs go to safe values.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from rig.config import Limit


@dataclass(frozen=True)
class Trip:
    """Why the envelope tripped."""

    channel: str
    value: float
    limit: Limit

    def message(self) -> str:
        """One human-readable line."""
        return f"{self.channel} = {self.value:.6g} outside [{self.limit.min:g}, {self.limit.max:g}]"


class Envelope:
    """Limits by channel name (``RigConfig.limits``)."""

    def __init__(self, limits: dict[str, Limit]) -> None:
        self._limits = limits
        self.trip: Trip | None = None

    def clamp(self, channel: str, value: float, safe: float = 0.0) -> tuple[float, bool]:
        """Command within its limits, and whether it was saturated. NaN means stop → ``safe``."""
        if math.isnan(value):
            return safe, True
        limit = self._limits.get(channel)
        if limit is None:
            return value, False
        clamped = min(limit.max, max(limit.min, value))
        return clamped, clamped != value

    def check(self, sensors: Iterable[tuple[str, float]]) -> Trip | None:
        """Trip (once, and stay tripped) if any ``(channel, value)`` with a limit is outside it (NaN included)."""
        if self.trip is None:
            for name, value in sensors:
                limit = self._limits.get(name)
                if limit is not None and not limit.min <= value <= limit.max:
                    self.trip = Trip(name, value, limit)
                    break
        return self.trip
