"""Device clock versus host clock: drift [ppm] and offset jitter from each sample's two timestamps.

A device that stamps its samples (the I/O board's µs counter, a flight
controller's ``time_usec``) runs on its own crystal. Every sample carries the
host receive time ``h`` and the device time ``d``; a least-squares line
``d − h = a + b·h`` over the run gives the drift ``b`` (1 ppm = 1 µs of
disagreement per second) and the residual spread the receive-time jitter
(transport latency varying: USB frames, OS scheduling). Running sums keep it
O(1) per sample; times are taken relative to the first sample and the early
pairs' slope out of the later ones, so the sums stay well-conditioned over
hours of a large drift.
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
    """Accumulates (host, device) time pairs [ns]; ``result()`` fits drift and jitter.

    The first ``WARMUP`` pairs are fitted as they are; their slope is then taken out of every pair before it enters
    the running sums (centred, Welford's updates). Raw sums cancel catastrophically once the offset has grown to
    seconds: 4 h at 10 000 ppm is 144 s of drift against µs of jitter.
    """

    WARMUP = 256

    def __init__(self) -> None:
        self._origin: tuple[int, int] | None = None
        self._first: list[tuple[float, float]] = []
        self._base_ppm: float | None = None  # the warm-up's slope, taken out of every later pair
        self._n = 0
        self._mean_x = self._mean_y = self._cxx = self._cxy = self._cyy = 0.0
        self._span_ns = 0

    def add(self, t_host_ns: int, t_device_ns: int) -> None:
        """One sample's receive time and device time [ns]."""
        if self._origin is None:
            self._origin = (t_host_ns, t_device_ns)
        x = (t_host_ns - self._origin[0]) * 1e-9  # s
        y = ((t_device_ns - self._origin[1]) - (t_host_ns - self._origin[0])) * 1e-3  # µs of disagreement
        self._span_ns = max(self._span_ns, t_host_ns - self._origin[0])
        if self._base_ppm is not None:
            self._accumulate(x, y)
            return
        self._first.append((x, y))
        if len(self._first) == self.WARMUP:
            fitted = _line(self._first)
            self._base_ppm = fitted[0] if fitted is not None else 0.0
            for pair in self._first:
                self._accumulate(*pair)
            self._first = []

    def _accumulate(self, x: float, y: float) -> None:
        assert self._base_ppm is not None
        y -= self._base_ppm * x
        self._n += 1
        dx, dy = x - self._mean_x, y - self._mean_y
        self._mean_x += dx / self._n
        self._mean_y += dy / self._n
        self._cxx += dx * (x - self._mean_x)
        self._cxy += dx * (y - self._mean_y)
        self._cyy += dy * (y - self._mean_y)

    def result(self) -> ClockDrift | None:
        """The fit, or None with fewer than 3 samples or no host-time span."""
        if self._base_ppm is None:
            fitted = _line(self._first)
            if fitted is None:
                return None
            slope, residual, n = fitted
        else:
            n = self._n
            if self._cxx <= 0:
                return None
            correction = self._cxy / self._cxx
            slope, residual = self._base_ppm + correction, max(0.0, self._cyy - correction * self._cxy) / n
        span_s = self._span_ns * 1e-9
        return ClockDrift(samples=n, span_s=span_s, drift_ppm=slope, jitter_us=math.sqrt(residual),
                          offset_change_us=slope * span_s)


def _line(pairs: list[tuple[float, float]]) -> tuple[float, float, int] | None:
    """Least-squares slope [µs/s = ppm] of ``pairs`` (x [s], y [µs]), their mean squared residual [µs²] and count; None
    with fewer than 3 pairs or no spread in x."""
    n = len(pairs)
    if n < 3:
        return None
    mean_x = sum(x for x, _ in pairs) / n
    mean_y = sum(y for _, y in pairs) / n
    cxx = sum((x - mean_x) ** 2 for x, _ in pairs)
    if cxx <= 0:
        return None
    slope = sum((x - mean_x) * (y - mean_y) for x, y in pairs) / cxx
    residual = sum((y - mean_y - slope * (x - mean_x)) ** 2 for x, y in pairs) / n
    return slope, residual, n
