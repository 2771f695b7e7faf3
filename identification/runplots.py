"""Plots of one run from its log: time histories, loop timing, delay by cross-correlation, attitude estimates compared.

Each function draws one figure from a ``rig.logread.Log`` (matplotlib, Agg
canvas: no display needed, pyplot's state untouched) and returns it; the
caller saves it (``save``, once per format: PNG and SVG side by side). The Bode plot and the
static map with its fit are drawn by ``identification.plot.bode_plot`` and
``identification.mapfit.map_plot``. A log without what a plot needs raises
``LogError`` naming what is missing, or ``rig.errors.IdentificationError`` for data
the delay cannot be estimated from (a record too short, no excitation, NaN samples).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

from identification.delay import default_max_lag_s, xcorr_delay
from identification.logsignals import COMMANDS, SENSORS, Signals, signal_fields
from rig.attitude import tilt
from rig.errors import LogError
from rig.logread import Log, cycle_rows

FORMATS = (".png", ".svg")


def _figure(height: float = 6.0) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, height), constrained_layout=True)
    FigureCanvasAgg(fig)
    return fig


def save(fig: Any, path: Path) -> None:
    """``fig`` as the file ``path``, in the format its extension names (one of ``FORMATS``), at 110 dpi."""
    fig.savefig(str(path), dpi=110)


def _with_rows(log: Log, topic: str) -> Any:
    """Channel ``topic`` of ``log``; ``LogError`` if it has no rows (a run that failed before its first cycle)."""
    channel = log.channel(topic)
    if not channel.rows:
        raise LogError(f"{log.path}: no rows on {topic} (the run logged no cycles)")
    return channel


def time_histories(log: Log) -> Any:
    """Every signal of ``/sensors``, ``/commands`` and the experiment's numeric record fields against run time [s]:
    ``/commands`` through its last row, the safe values written as the devices closed (a log without cycles has no
    panel)."""
    panels = [(SENSORS, signal_fields(log, SENSORS)), (COMMANDS, signal_fields(log, COMMANDS))]
    experiment = next((t for t in log.channels if t.startswith("/experiment/")), None)
    if experiment is not None:
        ch = log.channel(experiment)
        numeric = [n for n, p in ch.schema.get("properties", {}).items() if p.get("type") == "number" and n != "t_ns"]
        panels.append((experiment, numeric[:8]))
    panels = [(topic, names) for topic, names in panels if names and cycle_rows(log.channel(topic)).any()]
    if not panels:
        raise LogError(f"{log.path}: no rows on {SENSORS}, {COMMANDS} or the experiment's record (the run logged no cycles)")
    fig = _figure(2.4 * len(panels) + 0.6)
    axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True))
    for ax, (topic, names) in zip(axes, panels):
        ch = log.channel(topic)
        t = ch.times_ns() * 1e-9
        for name in names:
            ax.plot(t, ch.column(name).astype(float), lw=0.8, label=name)
        ax.set_title(topic, fontsize="small", loc="left")
        ax.legend(fontsize="x-small", ncol=3, loc="upper right")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("run time [s]")
    return fig


def timing_histogram(log: Log) -> Any:
    """Histograms of the loop's start error (actual − scheduled start) and compute time per cycle [µs], with p50/p99 marked."""
    ch = _with_rows(log, "/loop/timing")
    fig = _figure(3.6)
    for ax, (name, what) in zip(fig.subplots(1, 2), (("start_error_ns", "start error"), ("compute_ns", "compute time"))):
        us = ch.column(name).astype(float) * 1e-3
        ax.hist(us, bins=60, color="0.35")
        for q, style in ((50, "--"), (99, "-")):
            ax.axvline(np.percentile(us, q), color="C3", ls=style, label=f"p{q} {np.percentile(us, q):.1f} µs")
        ax.set_xlabel(f"{what} [µs]")
        ax.set_ylabel("cycles")
        ax.set_yscale("log")
        ax.legend(fontsize="small")
    return fig


def delay_plot(sig: Signals, max_lag_s: float | None = None) -> tuple[Any, Any]:
    """Normalised cross-correlation of command and measurement against lag [s], with the sub-sample delay estimate and its interval."""
    fs = sig.sample_rate_hz
    estimate = xcorr_delay(sig.u, sig.y, fs, max_lag_s=max_lag_s)
    u, y = sig.u - sig.u.mean(), sig.y - sig.y.mean()
    corr = signal.correlate(y, u, mode="full") / (np.linalg.norm(u) * np.linalg.norm(y) or 1.0)
    lags = signal.correlation_lags(len(y), len(u), mode="full") / fs
    span = max_lag_s if max_lag_s is not None else default_max_lag_s(len(u), fs)
    keep = np.abs(lags) <= span
    fig = _figure(3.6)
    ax = fig.subplots()
    ax.plot(lags[keep], corr[keep], lw=0.9, color="0.2")
    ax.axvline(estimate.delay_s, color="C3", label=f"delay {estimate.delay_s * 1e3:.2f} ms")
    ax.axvspan(*estimate.ci_s, color="C3", alpha=0.2, label=f"{estimate.confidence:.0%} interval")
    ax.set_xlabel(f"lag of {sig.output_field} behind {sig.input_field} [s]")
    ax.set_ylabel("normalised cross-correlation")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    return fig, estimate


def attitude_comparison(log: Log, imu: str = "imu") -> Any:
    """Roll and pitch [deg] from the encoders and from the IMU's accelerometer tilt, and their difference."""
    sensors = _with_rows(log, SENSORS)
    names = [f"{imu}.accel_{c}_m_s2" for c in "xyz"]
    if not all(n in sensors.schema.get("properties", {}) for n in names + ["roll_rad", "pitch_rad"]):
        raise LogError(f"{log.path}: no encoder roll/pitch and {imu} accelerometer on /sensors to compare")
    t = sensors.times_ns() * 1e-9
    roll_imu, pitch_imu = tilt(*(sensors.column(n).astype(float) for n in names))
    fig = _figure(5.0)
    axes = fig.subplots(2, 1, sharex=True)
    for ax, axis, imu_angle in zip(axes, ("roll", "pitch"), (roll_imu, pitch_imu)):
        enc = np.degrees(sensors.column(f"{axis}_rad").astype(float))
        ax.plot(t, enc, lw=0.9, label="encoders")
        ax.plot(t, np.degrees(imu_angle), lw=0.9, label=f"{imu} accelerometer tilt")
        ax.plot(t, np.degrees(imu_angle) - enc, lw=0.7, color="0.5", label="difference")
        ax.set_ylabel(f"{axis} [deg]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="x-small", loc="upper right")
    axes[-1].set_xlabel("run time [s]")
    return fig
