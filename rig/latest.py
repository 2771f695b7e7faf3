"""The latest value of every sensor channel, with its age: what an experiment sees each cycle.

Devices deliver samples at their own rates; the store keeps, per exported
sensor channel, the newest value and the host time it arrived, and marks the
channels that changed this cycle. ``SensorView`` is the read-only face handed
to experiments: a mapping ``view[name] -> float`` plus ``age_s``, ``updated``
and ``vector(group)`` (the components of an exported vector group, in export
order). Channels with no sample yet read NaN.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import numpy as np

from drivers.device import ChannelSpec, DeviceSample


class LatestValues(Mapping[str, float]):
    """Store and view of the newest sensor values; ``now_ns`` is set by the runtime each cycle."""

    def __init__(self, specs: list[ChannelSpec]) -> None:
        self._names = [s.name for s in specs if s.direction == "sensor"]
        self._values: dict[str, float] = {n: math.nan for n in self._names}
        self._t_rx: dict[str, int | None] = {n: None for n in self._names}
        self._t_measured: dict[str, float] = {}  # [s], see measured_at_s
        self._updated: set[str] = set()
        self._groups: dict[str, list[str]] = {}
        for s in specs:
            if s.direction == "sensor" and s.group:
                self._groups.setdefault(s.group, []).append(s.name)
        self.now_ns = 0

    # -- runtime side ---------------------------------------------------------------
    def begin_cycle(self, now_ns: int) -> None:
        """A new cycle at ``now_ns``: nothing is ``updated`` yet."""
        self.now_ns = now_ns
        self._updated.clear()

    def update(self, sample: DeviceSample) -> None:
        """Take the values of one sample (unknown channel names are ignored)."""
        measured_s = (sample.t_rx_ns if sample.t_device_ns is None else sample.t_device_ns) * 1e-9
        for name, value in sample.values.items():
            if name in self._values:
                self._values[name] = value
                self._t_rx[name] = sample.t_rx_ns
                self._t_measured[name] = measured_s
                self._updated.add(name)

    def copy_into(self, row: dict[str, Any], fields: Mapping[str, str]) -> None:
        """``row[field] = `` the latest value of its channel, for every ``channel → field`` of ``fields`` (the log's sensor row)."""
        values = self._values
        for channel, fname in fields.items():
            row[fname] = values[channel]

    def measured_at_s(self, name: str) -> float:
        """When channel ``name``'s latest value was measured [s]: on its device's clock when its samples carry one
        (``t_device_ns``: a board latches its counters on a request), else when it arrived (NaN before the first).
        Only differences of one channel's times mean anything; the envelope's rate checks use them."""
        return self._t_measured.get(name, math.nan)

    # -- experiment side (SensorView) -------------------------------------------------
    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def received(self, names: Iterable[str] | None = None) -> Iterator[tuple[str, float]]:
        """``(name, value)`` of every channel (of ``names``, default all) that has had at least one sample."""
        t_rx = self._t_rx
        return ((n, self._values[n]) for n in (self._names if names is None else names) if t_rx.get(n) is not None)

    def age_s(self, name: str) -> float:
        """Seconds since channel ``name`` last received a sample (inf before the first)."""
        t = self._t_rx[name]
        return math.inf if t is None else (self.now_ns - t) * 1e-9

    def updated(self, name: str) -> bool:
        """Whether a new sample of ``name`` arrived this cycle."""
        return name in self._updated

    def vector(self, group: str) -> np.ndarray:
        """The components of vector group ``group`` (e.g. ``imu.gyro`` → x, y, z) as an array."""
        try:
            names = self._groups[group]
        except KeyError:
            raise KeyError(f"no vector group {group!r} (groups: {', '.join(self._groups) or 'none'})") from None
        return np.array([self._values[n] for n in names])
