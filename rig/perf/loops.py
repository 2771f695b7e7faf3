"""Wall-clock loop timing: rig's loop against sleep-paced loops on the same emulated devices, latency, spin cost.

The baselines are what scripts do: ``time.sleep(period)`` after the cycle's
work (seed 002's Raspberry-Pi pattern — the work's duration is never
subtracted, so the schedule drifts and every wake-up delay adds jitter), and
an absolute-deadline ``sleep`` (what a careful script does: sleep until
``t0 + k·period``, no spin).
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from drivers.transport import wait_readable
from experiments.base import experiment_class
from plants import registry
from rig import config, logread, loop, realtime, schema, session
from rig.backends import Backend, open_backend
from rig.clock import WallClock

ROOT = Path(__file__).resolve().parents[2]
GIMBAL = ROOT / "rigs" / "gimbal-quad.toml"
OFF_LEVEL = "plant.initial_angles_rad=[0.1745, 0.1745, 0.1745]"
IDLE_US = 1100.0  # every ESC's command in the baselines [µs]: spinning, far below hover


def percentiles_us(errors_ns: np.ndarray) -> dict[str, float]:
    """p50/p99/p99.9/max [µs] of ``errors_ns`` [ns]."""
    e = np.asarray(errors_ns, dtype=float)
    return {
        "p50_us": float(np.percentile(e, 50)) / 1e3,
        "p99_us": float(np.percentile(e, 99)) / 1e3,
        "p999_us": float(np.percentile(e, 99.9)) / 1e3,
        "max_us": float(e.max()) / 1e3,
    }


def sleep_loop(backend: Backend, rate_hz: float, seconds: float, commands: Mapping[str, float], *, absolute: bool = False) -> np.ndarray:
    """Poll every device (waiting for polled replies), write ``commands``, sleep; each cycle's start [ns since the first].

    ``absolute=False`` sleeps one period after the work; ``absolute=True``
    sleeps until the next deadline ``t0 + k·period``.
    """
    backend.start()
    period = 1.0 / rate_hz
    starts = []
    t0 = time.monotonic()
    for k in range(int(seconds * rate_hz)):
        starts.append((time.monotonic() - t0) * 1e9)
        for device in backend.devices.values():
            device.begin_cycle()
            while not device.poll() and device.awaiting():
                wait_readable([device.transport], 0.05)
            device.write(commands)
        time.sleep(max(0.0, t0 + (k + 1) * period - time.monotonic()) if absolute else period)
    return np.array(starts)


def period_errors_ns(starts_ns: np.ndarray, rate_hz: float) -> np.ndarray:
    """|interval between consecutive cycle starts − the period| [ns]: the period error of any loop, whatever its schedule."""
    return np.abs(np.diff(np.asarray(starts_ns, dtype=float)) - 1e9 / rate_hz)


def schedule_lag_ms(starts_ns: np.ndarray, rate_hz: float) -> float:
    """How far the last cycle started behind ``k · period`` [ms] (a plain-sleep loop's accumulated drift)."""
    starts = np.asarray(starts_ns, dtype=float)
    return float(starts[-1] - (len(starts) - 1) * 1e9 / rate_hz) / 1e6 if len(starts) else 0.0


def gimbal_sleep_loop(rate_hz: float, seconds: float, *, absolute: bool = False) -> np.ndarray:
    """``sleep_loop`` on the gimbal rig's emulated I/O board and IMU."""
    cfg, doc = config.load(GIMBAL, [f"rate_hz={rate_hz}"])
    with open_backend("emulated", cfg, doc) as backend:
        return sleep_loop(backend, rate_hz, seconds, {f"motor{i}": IDLE_US for i in range(1, 5)}, absolute=absolute)


def hold(backend: str, rate_hz: float, seconds: float, out: Path, overrides: list[str] = ()) -> session.RunSummary:
    """``rig run hold`` on the gimbal rig (off level, so the controller works) for ``seconds``, logged to ``out``."""
    cfg, doc = config.load(GIMBAL, [OFF_LEVEL, f"rate_hz={rate_hz}", f"experiment.hold.duration_s={seconds}", *overrides])
    cls = experiment_class("hold")
    experiment = cls(schema.load(cls.params_class, cfg.experiment["hold"], "experiment.hold"), registry.build(cfg.plant))
    return session.run(cfg, doc, experiment, backend, str(out), overwrite=True)


def loop_starts_ns(log_path: Path) -> np.ndarray:
    """Each cycle's actual start [ns since run start] from a run's log (``/loop/timing``: scheduled + start error)."""
    timing = logread.read(log_path).channel("/loop/timing")
    return np.asarray(timing.column("t_ns"), dtype=float) + np.asarray(timing.column("start_error_ns"), dtype=float)


def start_errors_ns(log_path: Path) -> np.ndarray:
    """Per-cycle |actual − scheduled start| [ns] of a run's log (what the deadline loop itself controls)."""
    return np.abs(np.asarray(logread.read(log_path).channel("/loop/timing").column("start_error_ns")))


def latencies_ns(log_path: Path) -> tuple[np.ndarray, float]:
    """Sensor-in → command-out latency [ns] of the cycles of a run's log that received a sample and wrote commands,
    and the fraction of cycles that did not (no sample arrived in time: those act on an older one)."""
    latency = np.asarray(logread.read(log_path).channel("/loop/timing").column("latency_ns"))
    fresh = latency >= 0
    return latency[fresh], 1.0 - float(fresh.mean()) if len(latency) else 0.0


def spin_cost(seconds: float, spin_us: float, rate_hz: float = 1000.0) -> dict[str, float]:
    """An empty loop at ``rate_hz`` with spin budget ``spin_us``: period error p99 [µs] and CPU share of one core."""
    clock = WallClock(round(spin_us * 1e3))
    cpu0, wall0 = time.process_time(), time.perf_counter()
    stats = loop.run(clock, round(1e9 / rate_hz), lambda k, t: True, max_cycles=int(seconds * rate_hz))
    return {"p99_us": stats.start_error_p99_ns / 1e3, "cpu_fraction": (time.process_time() - cpu0) / (time.perf_counter() - wall0)}


def fifo_permitted() -> bool:
    """Whether this process may use SCHED_FIFO (tried at priority 1 and reverted)."""
    return realtime.probe(realtime.RealtimeSettings(fifo_priority=1)).fifo


def default_cpu() -> tuple[int, ...]:
    """The last CPU this process may run on (CPU 0 takes most interrupts)."""
    return (max(os.sched_getaffinity(0)),)
