"""Log adapter: a stepped-sine sweep log → aligned arrays, its recorded windows and their FRF.

Reads what ``rig run sweep`` wrote — the plan in the ``experiment`` metadata,
the command as written in
``/commands`` and the measurement in ``/sensors`` — and estimates one FRF
point per frequency over its ``record`` window (already settled by the plan)
with ``identification.frf.stepped_sine_frf``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from identification.frf import Frf, SineSegment, hold_response, stepped_sine_frf
from identification.logsignals import COMMANDS, SENSORS, experiment_of, field_for, signals
from rig.errors import LogError
from rig.logread import Log

@dataclass(frozen=True)
class SweepRecord:
    """Aligned per-cycle arrays of a sweep log (times in s from run start) and its plan's record windows."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    input_field: str
    output_field: str
    windows: tuple[SineSegment, ...]

    @property
    def sample_period_s(self) -> float:
        """Median cycle period [s]."""
        return float(np.median(np.diff(self.t)))

    def complete_windows(self) -> list[SineSegment]:
        """The record windows (frequency [Hz], start, stop [s]) that the log holds completely.

        A window cut short (a run that stopped early, a truncated log) is left
        out rather than demodulated over a fraction of its periods.
        """
        if len(self.t) < 2:
            return []
        last = self.t[-1] + 1.5 * self.sample_period_s
        return [w for w in self.windows if w.t_stop_s <= last and w.t_start_s >= self.t[0]]


def is_sweep_log(log: Log) -> bool:
    """True when the log's ``experiment`` metadata names the sweep experiment."""
    return experiment_of(log) == "sweep"


def sweep_record(log: Log) -> SweepRecord:
    """Align command and measurement of a sweep log by cycle time; the record windows come from the plan."""
    if not is_sweep_log(log):
        raise LogError(f"{log.path}: not a sweep log (its experiment metadata does not name 'sweep'); run `rig run sweep`")
    meta = log.meta("experiment")
    try:
        input_channel, output_channel = str(meta["params"]["input"]), str(meta["params"]["output"])
        windows = tuple(SineSegment(float(s["freq_hz"]), float(s["t_record"]), float(s["t_end"])) for s in meta["segments"])
    except KeyError as exc:
        raise LogError(f"{log.path}: the experiment metadata lacks the sweep's {exc.args[0]!r} (not written by `rig run sweep`?)") from None
    except (TypeError, ValueError) as exc:
        raise LogError(f"{log.path}: the experiment metadata does not hold a sweep plan ({exc})") from None
    sig = signals(log, field_for(log, COMMANDS, input_channel), field_for(log, SENSORS, output_channel))
    return SweepRecord(
        t=sig.t,
        u=sig.u,
        y=sig.y,
        input_field=sig.input_field,
        output_field=sig.output_field,
        windows=windows,
    )


def sweep_frf(record: SweepRecord) -> tuple[Frf, Frf]:
    """FRFs with coherence over the complete record windows: as sampled (hold lag included) and of the plant.

    The plant FRF has the command's zero-order hold divided out (the
    continuous plant, for fitting). Raises ``LogError`` when no window is complete.
    """
    windows = record.complete_windows()
    if not windows:
        raise LogError(f"no complete recorded window in this sweep log ({len(record.windows)} planned, log ends at {record.t[-1]:.4g} s)")
    try:
        sampled = stepped_sine_frf(record.t, record.u, record.y, windows, input_hold="none")
    except ValueError as exc:
        raise LogError(f"sweep log: {exc}") from None
    hold = hold_response(sampled.freq_hz, record.sample_period_s)
    plant = Frf(sampled.freq_hz, sampled.h / hold, sampled.coherence, sampled.h_std / np.abs(hold), sampled.method)
    return sampled, plant
