"""Log adapter: command/measurement pairs of any rig log as aligned arrays.

A rig log has the commands as written in ``/commands`` (``<channel>_<unit>``,
plus ``*_requested`` and ``saturated``) and the calibrated measurements in
``/sensors`` (``<channel>_<unit>``, plus ``t_rx_ns``). This module names the
signal fields of both and aligns a command with a measurement on the cycles
that hold both (by scheduled cycle time ``t_ns``); ``/commands``' last row, the
safe values written as the devices closed (``closing``), is no cycle's and is
left out (``rig.logread.cycle_rows``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig.errors import LogError
from rig.logread import CLOSING, Log, cycle_rows

COMMANDS, SENSORS = "/commands", "/sensors"
_NOT_SIGNALS = {COMMANDS: ("t_ns", "saturated", "t_tx_ns", CLOSING), SENSORS: ("t_ns", "t_rx_ns")}


@dataclass(frozen=True)
class Signals:
    """One input→output path: times ``t`` [s from run start], command ``u`` and measurement ``y`` (their units)."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    input_field: str
    output_field: str

    @property
    def sample_rate_hz(self) -> float:
        """Median sample rate [Hz]."""
        return 1.0 / float(np.median(np.diff(self.t)))


def signal_fields(log: Log, topic: str) -> list[str]:
    """The signal fields of ``/commands`` or ``/sensors`` (not times, flags or requested values)."""
    props = _channel(log, topic).schema.get("properties", {})
    return [n for n in props if n not in _NOT_SIGNALS[topic] and not n.endswith("_requested")]


def field_for(log: Log, topic: str, channel: str) -> str:
    """The field of ``topic`` that holds rig channel ``channel`` (``motor`` → ``motor_V``); exact field names pass."""
    fields = signal_fields(log, topic)
    for name in fields:
        if name == channel or name.startswith(channel + "_"):
            return name
    raise LogError(f"{log.path}: channel {topic} has no field for {channel!r} (fields: {', '.join(fields) or 'none'})")


def experiment_of(log: Log) -> str | None:
    """The experiment a run log's ``experiment`` metadata names (``sweep``, ``staircase``, …), or None."""
    try:
        return log.meta("experiment").get("name")
    except (KeyError, LogError, AttributeError):
        return None


def _channel(log: Log, topic: str):
    try:
        return log.channel(topic)
    except (KeyError, LogError):
        raise LogError(f"{log.path}: no {topic} channel (not a rig run log?)") from None


def _cycle_times_ns(log: Log, topic: str) -> np.ndarray:
    """The cycle times [ns] of ``topic``'s rows that cycles wrote (``cycle_rows``)."""
    ch = _channel(log, topic)
    return ch.times_ns()[cycle_rows(ch)]


def common_times_ns(log: Log, topics: list[str]) -> np.ndarray:
    """Cycle times [ns] present in every one of ``topics``."""
    common = _cycle_times_ns(log, topics[0])
    for topic in topics[1:]:
        times = _cycle_times_ns(log, topic)
        if not np.array_equal(common, times):
            common = np.intersect1d(common, times)
    if len(common) == 0:
        raise LogError(f"{log.path}: no cycle appears in all of {', '.join(topics)}")
    return common


def pick(log: Log, topic: str, name: str, times_ns: np.ndarray) -> np.ndarray:
    """Column ``name`` of ``topic`` at the cycle times ``times_ns`` (which it must contain), from the rows cycles wrote."""
    ch = _channel(log, topic)
    cycles = cycle_rows(ch)
    return ch.column(name)[cycles][np.searchsorted(ch.times_ns()[cycles], times_ns)]


def signals(log: Log, input_field: str, output_field: str) -> Signals:
    """Command field ``input_field`` and sensor field ``output_field`` aligned by cycle time."""
    common = common_times_ns(log, [COMMANDS, SENSORS])
    if len(common) < 4:
        raise LogError(f"{log.path}: only {len(common)} cycles with both a command and a measurement")
    return Signals(
        t=common * 1e-9,
        u=pick(log, COMMANDS, input_field, common).astype(float),
        y=pick(log, SENSORS, output_field, common).astype(float),
        input_field=input_field,
        output_field=output_field,
    )


def paths(log: Log, input: str | None = None, output: str | None = None) -> list[tuple[str, str]]:
    """Input→output field pairs: the named channels, else every command × every measurement."""
    inputs = [field_for(log, COMMANDS, input)] if input else signal_fields(log, COMMANDS)
    outputs = [field_for(log, SENSORS, output)] if output else signal_fields(log, SENSORS)
    if not inputs or not outputs:
        raise LogError(f"{log.path}: no command/measurement pair in /commands and /sensors")
    return [(u, y) for u in inputs for y in outputs]
