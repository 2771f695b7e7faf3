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

import json
import tempfile
from pathlib import Path

import numpy as np
from mcap.writer import Writer

from naive import naive_sleep_loop  # benchmarks/naive.py (the script folder is on sys.path)

from experiments.sweep import SweepExperiment, SweepParams
from plants import registry
from rig import config, logfile, session
from rig.backends import open_backend

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "rigs" / "helicopter.toml"
FAST = ["plant.model=linear", "plant.num=[400.0]", "plant.den=[1.0, 8.0, 400.0]", "limits.elevation.min=-5", "limits.elevation.max=5"]


class InLoopWriter:
    """Naive baseline: one JSON message per row, encoded and written inside the loop, like a simple script."""

    def __init__(self, path, **_):
        self._file = open(path, "wb")
        self._writer = Writer(self._file)
        self._writer.start()
        self.dropped_messages = 0

    def channel(self, topic, schema, metadata=None):
        sid = self._writer.register_schema(schema.get("title", topic), "jsonschema", json.dumps(schema).encode())
        return self._writer.register_channel(topic, "json", sid)

    def log_channel(self, topic):
        return self.channel(topic, {"title": "rig.Event"})

    def transform_channel(self, topic, source, recipe):
        return -1  # the naive logger computes no attitude

    def set_origin(self, epoch_ns):
        pass

    def write(self, channel, t_ns, record):
        self._writer.add_message(channel, log_time=t_ns, publish_time=t_ns, data=json.dumps({"t_ns": t_ns, **record}).encode())

    def rows(self, channel, block):
        for i in range(len(block["t_ns"])):
            row = {k: (v[i].tolist() if hasattr(v[i], "tolist") else v[i]) for k, v in block.items()}
            self.write(channel, int(row.pop("t_ns")), row)

    def metadata(self, name, data):
        self._writer.add_metadata(name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items()})

    def flush(self):
        pass

    def commit(self):
        pass

    def close(self):
        self._writer.finish()
        self._file.close()


def lockstep(writer_cls, tmp: Path) -> session.RunSummary:
    cfg, doc = config.load(RIG)
    params = SweepParams(freq_hz=[0.085], amplitude=0.02, offset=0.17, settle_s=150.0)
    experiment = SweepExperiment(params, registry.build(cfg.plant))
    original = session.LogWriter
    session.LogWriter = writer_cls
    try:
        return session.run(cfg, doc, experiment, "lockstep", str(tmp / f"{writer_cls.__name__}.mcap"))
    finally:
        session.LogWriter = original


def emulated(rate_hz: float, seconds: float, tmp: Path) -> session.RunSummary:
    cfg, doc = config.load(RIG, FAST + [f"rate_hz={rate_hz}"])
    params = SweepParams(freq_hz=[5.0], amplitude=0.5, settle_s=seconds, approach_s=0.0, periods=1)
    experiment = SweepExperiment(params, registry.build(cfg.plant))
    return session.run(cfg, doc, experiment, "emulated", str(tmp / f"emulated-{rate_hz:g}.mcap"))


def sleep_baseline(rate_hz: float, seconds: float) -> np.ndarray:
    """The sleep-paced baseline on the same emulated helicopter board."""
    cfg, doc = config.load(RIG, FAST + [f"rate_hz={rate_hz}"])
    with open_backend("emulated", cfg, doc) as backend:
        return naive_sleep_loop(backend, rate_hz, seconds, {"motor": 0.1})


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
            base = sleep_baseline(rate, seconds)
            t = s.timing
            print(f"emulated {rate:g} Hz, {s.cycles} cycles over a pty to the emulator process")
            print(
                f"  rig loop    period error p50 {t.start_error_p50_ns / 1e3:8.1f} µs  p99 {t.start_error_p99_ns / 1e3:8.1f} µs"
                f"  max {t.start_error_max_ns / 1e3:8.1f} µs  overruns {t.overruns}"
            )
            print(
                f"  naive sleep period error p50 {np.percentile(base, 50) / 1e3:8.1f} µs  p99 {np.percentile(base, 99) / 1e3:8.1f} µs"
                f"  max {base.max() / 1e3:8.1f} µs  (drift accumulates)"
            )


if __name__ == "__main__":
    main()
