"""Delays of a delay-experiment record (``rig run delay``), from the run's buffers or from its log.

Per command → sensor path: the output-error fit with free delay
(``identification.delayfit``) over the excited part of the run (step train and
PRBS); near the delay's bound 0 its interval is a profile's, ``[0, upper]``
where 0 passes. Per measurement pair (a rate sensor such as an IMU gyro against
an angle sensor such as an encoder): the rate integrated over its samples'
arrival times is the angle as that sensor saw it; its lag behind the angle
sensor, interpolated to the same instants, by band-limited cross-correlation
(``identification.delay.xcorr_delay``) is the measurement delay — sample
instant to host arrival. And the rig's own latency per cycle: newest sensor
sample received → last command write returned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import signal
from scipy.integrate import cumulative_trapezoid

from identification.delay import DelayEstimate, xcorr_delay
from identification.frf import require_finite
from identification.delayfit import output_error_delay
from identification.logsignals import COMMANDS, SENSORS, common_times_ns, experiment_of, field_for, pick
from rig import logmeta, schema
from rig.errors import IdentificationError, LogError, MetadataError
from rig.logread import Log


NEW_SAMPLE_S = 0.5e-9  # arrival times (whole ns) that differ by more than this are different samples


@dataclass
class DelayRecord:
    """The excited part of a delay run; times [s from run start], values in their channels' units.

    ``outputs``: sensor name → values at the cycle times ``t``; ``angles`` likewise;
    ``rates``: rate-sensor name → (arrival times, values) of its own samples;
    ``latency_s``: per cycle, newest sample received → last write returned.
    """

    input: str
    order: tuple[int, int]
    pairs: list[tuple[str, str]]  # (rate sensor, angle sensor)
    n_segments: int
    max_delay_s: float
    rate_hz: float
    t: list[float] = field(default_factory=list)
    u: list[float] = field(default_factory=list)
    outputs: dict[str, list[float]] = field(default_factory=dict)
    angles: dict[str, list[float]] = field(default_factory=dict)
    rates: dict[str, tuple[list[float], list[float]]] = field(default_factory=dict)
    latency_s: list[float] = field(default_factory=list)


def _entry(name: str, kind: str, estimate: DelayEstimate, **extra: Any) -> dict[str, Any]:
    return {"name": name, "kind": kind, "delay_s": estimate.delay_s, "ci95_s": list(estimate.ci_s), "std_s": estimate.std_s,
            "method": estimate.method, "interval": estimate.interval, **extra}


def measurement_delay(t_rx: np.ndarray, rate: np.ndarray, t_ref: np.ndarray, angle: np.ndarray, *, n_segments: int, max_delay_s: float) -> DelayEstimate:
    """Delay [s] of a rate sensor's samples (arrival times ``t_rx``) behind the angle sensor sampled at ``t_ref``.

    Raises ``IdentificationError`` when the data cannot give it: fewer than two rate samples during the excitation,
    a NaN or infinite rate or angle, or what ``xcorr_delay`` refuses.
    """
    inside = (t_rx >= t_ref[0]) & (t_rx <= t_ref[-1])
    t_rx, rate = t_rx[inside], rate[inside]
    if len(t_rx) < 2:
        raise IdentificationError("no rate samples during the excitation")
    require_finite("rate sensor", rate)
    require_finite("angle sensor", angle)
    seen = signal.detrend(cumulative_trapezoid(rate, t_rx, initial=0.0))  # the angle as the rate sensor saw it; detrended: bias drift
    truth = signal.detrend(np.interp(t_rx, t_ref, angle))
    return xcorr_delay(truth, seen, 1.0 / float(np.median(np.diff(t_rx))), max_lag_s=max_delay_s, n_segments=n_segments)


def delay_paths(record: DelayRecord) -> dict[str, Any]:
    """``paths`` (each ``name``, ``delay_s``, ``ci95_s`` [lo, hi], ``method`` and ``interval``, how ``ci95_s`` was found
    (``DelayEstimate.interval``) — or ``error``) and ``rig_latency_s`` {p50, p99} [s].

    ``error`` is what the data cannot give (an ``IdentificationError``; for an actuation path also the ``LogError`` of
    a start model without coherent points); any other error — a bug — propagates.
    """
    t, u = np.asarray(record.t), np.asarray(record.u)
    paths: list[dict[str, Any]] = []
    for name, y in record.outputs.items():
        label = f"{record.input} → {name}"
        try:
            estimate, model = output_error_delay(u, np.asarray(y), record.rate_hz, record.order, n_segments=record.n_segments)
            paths.append(_entry(label, "actuation", estimate, model={"num": list(model.num), "den": list(model.den)}))
        except (IdentificationError, LogError) as exc:
            paths.append({"name": label, "kind": "actuation", "delay_s": None, "ci95_s": None, "error": str(exc)})
    for rate, angle in record.pairs:
        label = f"{angle} → {rate}"
        times, values = record.rates.get(rate, ([], []))
        try:
            estimate = measurement_delay(np.asarray(times), np.asarray(values), t, np.asarray(record.angles[angle]),
                                         n_segments=record.n_segments, max_delay_s=record.max_delay_s)
            paths.append(_entry(label, "measurement", estimate, samples=len(times)))
        except IdentificationError as exc:
            paths.append({"name": label, "kind": "measurement", "delay_s": None, "ci95_s": None, "error": str(exc)})
    latency = np.asarray(record.latency_s)
    rig_latency = {"p50": float(np.percentile(latency, 50)), "p99": float(np.percentile(latency, 99)), "cycles": len(latency)} if len(latency) else None
    return {"paths": paths, "rig_latency_s": rig_latency}


def is_delay_log(log: Log) -> bool:
    """True when the log's ``experiment`` metadata names the delay experiment."""
    return experiment_of(log) == "delay"


def delay_record(log: Log) -> DelayRecord:
    """The excited part of a delay log as the run buffered it (the same numbers ``metrics`` had).

    The plan is read back first (``rig.logmeta``): ``params`` through the run's own checks (``DelayParams``),
    ``excited_s`` as a window (two increasing times ≥ 0), the ``run`` record's ``rate_hz`` (> 0) — a ``MetadataError``
    naming the key otherwise; a window that holds no logged cycle is a ``LogError``.
    """
    from experiments.delay import DelayParams  # the run's own checks of its parameters (that module imports this one)

    p = logmeta.load(log, "experiment", DelayParams, "params")
    window = logmeta.load(log, "experiment", tuple[float, float], "excited_s", **schema.WINDOW)
    record = DelayRecord(p.input, p.order, list(zip(p.rate_channels, p.angle_channels)), p.n_segments, p.max_delay_s,
                         logmeta.load(log, "run", float, "rate_hz", gt=0.0))
    experiment = "/experiment/delay"
    times = common_times_ns(log, [COMMANDS, SENSORS, experiment])
    t = times * 1e-9
    logged_hz = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else record.rate_hz
    if not math.isclose(logged_hz, record.rate_hz, rel_tol=0.01):
        raise MetadataError(log.path, "run", "rate_hz", f"{record.rate_hz:g} Hz, but the log's cycles come at {logged_hz:.6g} Hz")
    inside = (t >= window[0] - 1e-9) & (t < window[1] - 1e-9)
    if not inside.any():
        raise LogError(f"{log.path}: no logged cycle inside the excited window excited_s = [{window[0]:g}, {window[1]:g}] s "
                       f"(the log holds {t[0]:g} … {t[-1]:g} s)")
    times = times[inside]
    record.t = (times * 1e-9).tolist()
    record.u = pick(log, COMMANDS, field_for(log, COMMANDS, record.input), times).tolist()
    for name in p.outputs:
        record.outputs[name] = pick(log, SENSORS, field_for(log, SENSORS, name), times).tolist()
    for rate, angle in record.pairs:
        record.angles[angle] = pick(log, SENSORS, field_for(log, SENSORS, angle), times).tolist()
        rx = pick(log, experiment, f"{rate}_rx_s", times)
        values = pick(log, SENSORS, field_for(log, SENSORS, rate), times)
        new = np.flatnonzero(np.isfinite(rx) & np.concatenate([[True], np.abs(np.diff(rx)) > NEW_SAMPLE_S]))
        record.rates[rate] = (rx[new].tolist(), values[new].tolist())
    all_times = common_times_ns(log, [COMMANDS, SENSORS])
    t_all = all_times * 1e-9
    io = (t_all >= window[0] - 1e-9) & (t_all < window[1] - 1e-9)
    tx, rx_any = pick(log, COMMANDS, "t_tx_ns", all_times[io]), pick(log, SENSORS, "t_rx_ns", all_times[io])
    record.latency_s = ((tx - rx_any) * 1e-9).tolist()
    return record
