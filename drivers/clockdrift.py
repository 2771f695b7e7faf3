"""Device clock versus host clock: drift [ppm] and offset jitter from each sample's two timestamps.

A device that stamps its samples (the I/O board's µs counter, a flight
controller's ``time_usec``) runs on its own crystal. Every sample carries the
host receive time ``h`` and the device time ``d``; a least-squares line
``d − h = a + b·h`` over the run gives the drift ``b`` (1 ppm = 1 µs of
disagreement per second) and the residual spread the receive-time jitter
(transport latency varying: USB frames, OS scheduling). Running sums keep it
O(1) per sample; times are taken relative to the first sample so the sums
stay well-conditioned for days of nanoseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ClockDrift:
    """Result over ``samples`` pairs spanning ``span_s`` of host time."""

    samples: int
    span_s: float
    drift_ppm: float
    jitter_us: float  # RMS residual of d − h about the fitted line
    offset_change_us: float  # change of d − h over the span, by the fit (drift × span)


class DriftEstimator:
    """Accumulates (host, device) time pairs [ns]; ``result()`` fits drift and jitter."""

    def __init__(self) -> None:
        self._origin: tuple[int, int] | None = None
        self._n = 0
        self._sx = self._sy = self._sxx = self._sxy = self._syy = 0.0
        self._span_ns = 0

    def add(self, t_host_ns: int, t_device_ns: int) -> None:
        """One sample's receive time and device time [ns]."""
        if self._origin is None:
            self._origin = (t_host_ns, t_device_ns)
        x = (t_host_ns - self._origin[0]) * 1e-9  # s
        y = ((t_device_ns - self._origin[1]) - (t_host_ns - self._origin[0])) * 1e-3  # µs of disagreement
        self._n += 1
        self._sx += x
        self._sy += y
        self._sxx += x * x
        self._sxy += x * y
        self._syy += y * y
        self._span_ns = max(self._span_ns, t_host_ns - self._origin[0])

    def result(self) -> ClockDrift | None:
        """The fit, or None with fewer than 3 samples or no host-time span."""
        n = self._n
        if n < 3:
            return None
        var_x = self._sxx - self._sx * self._sx / n
        if var_x <= 0:
            return None
        slope = (self._sxy - self._sx * self._sy / n) / var_x  # µs per s = ppm
        var_y = self._syy - self._sy * self._sy / n
        residual = max(0.0, var_y - slope * (self._sxy - self._sx * self._sy / n))
        span_s = self._span_ns * 1e-9
        return ClockDrift(samples=n, span_s=span_s, drift_ppm=slope, jitter_us=math.sqrt(residual / n),
                          offset_change_us=slope * span_s)
