"""Benchmark of the gimbal bench on the multi-device runtime: lockstep speed and emulated loop timing.

Prints, in one run:
- lockstep: the attitude hold (``rig run hold``, I/O board + Razor IMU through
  their full codec paths, logging on) at 1 kHz — simulated seconds per wall
  second and µs per cycle — against the plant alone (the same gimbal plant
  stepped at 1 kHz by ``plants.simulate.Simulator`` with no devices, no
  controller, no log): the ratio is what the runtime costs on top of physics;
- emulated: the hold at 500 Hz against both emulated devices over ptys (the
  board polled every cycle, the IMU streaming at 100 Hz): period error
  p50/p99/max and overruns, versus a naive loop paced by ``time.sleep(period)``
  doing the same device I/O.

Run: ``.venv/bin/python benchmarks/bench_gimbal.py`` (about a minute).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from plants import registry
from plants.simulate import Simulator
from rig import config
from rig.perf.loops import GIMBAL as RIG, OFF_LEVEL, gimbal_sleep_loop, hold as _hold, loop_starts_ns, period_errors_ns, schedule_lag_ms


def hold(backend: str, rate_hz: float, seconds: float, tmp: Path):
    return _hold(backend, rate_hz, seconds, tmp / f"hold-{backend}-{rate_hz:g}.mcap")


def plant_alone(rate_hz: float, seconds: float) -> float:
    """Wall seconds to step the gimbal plant alone for ``seconds`` at ``rate_hz``."""
    cfg, _ = config.load(RIG, [OFF_LEVEL])
    plant = registry.build(cfg.plant)
    _, u = plant.operating_point()
    sim = Simulator(plant, 1.0 / rate_hz)
    n = int(seconds * rate_hz)
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        sim.set_input(u)
        sim.advance_to(k / rate_hz)
    return time.perf_counter() - t0


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        seconds = 10.0
        s = hold("lockstep", 1000.0, seconds, tmp)
        alone = plant_alone(1000.0, seconds)
        print(f"lockstep hold at 1 kHz (ioboard + Razor codecs, logging), {s.cycles} cycles, stop: {s.stop_reason}")
        print(f"  runtime     {s.speed_x:7.2f}× real time, {s.wall_s / s.cycles * 1e6:7.1f} µs/cycle")
        print(f"  plant alone {seconds / alone:7.2f}× real time, {alone / s.cycles * 1e6:7.1f} µs/cycle")
        print(f"  runtime / plant-alone cost per cycle: {s.wall_s / alone:.2f}×")
        e = hold("emulated", 500.0, seconds, tmp)
        starts = gimbal_sleep_loop(500.0, seconds)
        base = period_errors_ns(starts, 500.0)
        ours = period_errors_ns(loop_starts_ns(Path(e.log)), 500.0)
        t = e.timing
        io, imu = e.device_stats["ioboard"], e.device_stats["imu"]
        print(f"emulated hold at 500 Hz, {e.cycles} cycles, stop: {e.stop_reason}; ioboard {io['samples']} samples,"
              f" {io['timeouts']} timeouts; imu {imu['samples']} samples ({imu['samples'] / seconds:.1f}/s), {imu['parse_errors']} parse errors")
        print(f"  rig loop    period error p50 {np.percentile(ours, 50) / 1e3:8.1f} µs  p99 {np.percentile(ours, 99) / 1e3:8.1f} µs"
              f"  max {ours.max() / 1e3:8.1f} µs  overruns {t.overruns}")
        print(f"  naive sleep period error p50 {np.percentile(base, 50) / 1e3:8.1f} µs  p99 {np.percentile(base, 99) / 1e3:8.1f} µs"
              f"  max {base.max() / 1e3:8.1f} µs  (|interval − period|; it lags its schedule by {schedule_lag_ms(starts, 500.0):.0f} ms at the end)")


if __name__ == "__main__":
    main()
