"""Benchmark of the runtime spine: lockstep speed and emulated-mode loop timing.

Prints, in one run:
- lockstep: simulated seconds per wall second and µs per cycle for a helicopter
  sweep, with rig's logging (blocks of rows handed to the writer process, which
  encodes one Protobuf message per row) versus
  a naive logger that JSON-encodes every row as its own MCAP message inside the
  loop (the ratio is the gain);
- emulated: period error p50/p99/max at 100 Hz and 1 kHz through a pty to the
  emulator process, versus a naive ``time.sleep(period)`` loop doing the same
  device I/O (the seed-002 Raspberry-Pi pattern, which drifts and jitters).

Run: ``.venv/bin/python benchmarks/bench_loop.py`` (about a minute).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from experiments.sweep import SweepExperiment, SweepParams
from plants import registry
from rig import config, logfile, session
from rig.backends import open_backend
from rig.perf.lockstep import HELICOPTER as RIG, sweep
from rig.perf.logger import InLoopWriter
from rig.perf.loops import loop_starts_ns, period_errors_ns, schedule_lag_ms, sleep_loop

FAST = ["plant.model=linear", "plant.num=[400.0]", "plant.den=[1.0, 8.0, 400.0]", "limits.elevation.min=-5", "limits.elevation.max=5"]


def lockstep(writer_cls, tmp: Path) -> session.RunSummary:
    return sweep(tmp / f"{writer_cls.__name__}.mcap", writer=writer_cls)


def emulated(rate_hz: float, seconds: float, tmp: Path) -> session.RunSummary:
    cfg, doc = config.load(RIG, FAST + [f"rate_hz={rate_hz}"])
    params = SweepParams(freq_hz=[5.0], amplitude=0.5, settle_s=seconds, approach_s=0.0, periods=1)
    experiment = SweepExperiment(params, registry.build(cfg.plant))
    return session.run(cfg, doc, experiment, "emulated", str(tmp / f"emulated-{rate_hz:g}.mcap"))


def sleep_baseline(rate_hz: float, seconds: float) -> np.ndarray:
    """The sleep-paced baseline on the same emulated helicopter board: its cycles' starts [ns]."""
    cfg, doc = config.load(RIG, FAST + [f"rate_hz={rate_hz}"])
    with open_backend("emulated", cfg, doc) as backend:
        return sleep_loop(backend, rate_hz, seconds, {"motor": 0.1})


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        fast, naive = lockstep(logfile.LogWriter, tmp), lockstep(InLoopWriter, tmp)
        print("lockstep helicopter sweep at 100 Hz")
        for name, s in (("rig logging", fast), ("naive per-row logger", naive)):
            print(f"  {name:22s} {s.cycles} cycles, {s.speed_x:7.1f}× real time, {s.wall_s / s.cycles * 1e6:6.1f} µs/cycle")
        print(f"  speed-up of rig's logging: {fast.speed_x / naive.speed_x:.2f}×")
        for rate, seconds in ((100.0, 10.0), (1000.0, 5.0)):
            s = emulated(rate, seconds, tmp)
            starts = sleep_baseline(rate, seconds)
            base = period_errors_ns(starts, rate)
            ours = period_errors_ns(loop_starts_ns(Path(s.log)), rate)
            t = s.timing
            print(f"emulated {rate:g} Hz, {s.cycles} cycles over a pty to the emulator process")
            print(
                f"  rig loop    period error p50 {np.percentile(ours, 50) / 1e3:8.1f} µs  p99 {np.percentile(ours, 99) / 1e3:8.1f} µs"
                f"  max {ours.max() / 1e3:8.1f} µs  overruns {t.overruns}"
            )
            print(
                f"  naive sleep period error p50 {np.percentile(base, 50) / 1e3:8.1f} µs  p99 {np.percentile(base, 99) / 1e3:8.1f} µs"
                f"  max {base.max() / 1e3:8.1f} µs  (|interval − period|; lags its schedule by {schedule_lag_ms(starts, rate):.0f} ms)"
            )


if __name__ == "__main__":
    main()
