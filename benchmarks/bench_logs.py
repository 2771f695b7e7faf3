"""Benchmark of the log format (schema version 2: Protobuf per sample, columnar copy) and of the live view.

Prints, in one run:
- writer: messages/s the writer process sustains (fed as fast as it takes
  them) and its CPU share at 6 channels × 1 kHz paced in real time;
- identify: ``rig identify LOG --json --delay`` on a 10-minute 1 kHz sweep log
  (target < 2 s), and the log read alone;
- live view: period error p99 of an emulated gimbal hold (500 Hz) without and
  with ``--view`` (rerun, into an .rrd: no display here), same machine, same run;
- file size per hour at 1 kHz: the reference sweep as the previous format wrote
  it (tests/runtime/data/helicopter-sweep-v1.mcap) and as this one does
  (logs/helicopter-sweep.mcap), scaled per cycle to 3.6 M cycles, and the
  10-minute log's.

Run: ``.venv/bin/python benchmarks/bench_logs.py`` (a few minutes; the 10-minute log takes most of it).
"""

from __future__ import annotations

import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "identification"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from rig import config, logread, session  # noqa: E402
from rig.columns import ColumnChannel  # noqa: E402
from rig.commands.run import build_experiment  # noqa: E402
from rig.logfile import LogWriter  # noqa: E402

CHANNELS, RATE_HZ, FIELDS = 6, 1000.0, 10
BLOCK = 250  # rows per block at 1 kHz (a quarter second, as rig.session batches)


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _feed(path: Path, seconds: float, paced: bool) -> tuple[int, float, float]:
    """6 channels of t_ns + 10 doubles at 1 kHz for ``seconds`` of run time; (messages, wall s, writer CPU s)."""
    fields = {"t_ns": ("integer", "[ns]")} | {f"x{k}_rad": ("number", "[rad]") for k in range(FIELDS)}
    cpu0 = _children_cpu_s()
    t0 = time.perf_counter()
    with LogWriter(path, blocking=not paced) as log:
        channels = [ColumnChannel(log, f"/c{c}", "rig.Bench", fields, BLOCK) for c in range(CHANNELS)]
        rng = np.random.default_rng(0)
        values = rng.standard_normal(FIELDS)
        for k in range(int(seconds * RATE_HZ)):
            row = {"t_ns": k * 1_000_000} | {f"x{j}_rad": float(values[j]) for j in range(FIELDS)}
            for channel in channels:
                channel.add(row)
            if k % BLOCK == BLOCK - 1:
                log.flush()
                if paced:
                    time.sleep(max(0.0, t0 + (k + 1) / RATE_HZ - time.perf_counter()))
        for channel in channels:
            channel.flush()
        sent = log.dropped_messages
    wall = time.perf_counter() - t0
    return int(seconds * RATE_HZ) * CHANNELS - sent, wall, _children_cpu_s() - cpu0


def writer(tmp: Path) -> None:
    n, wall, cpu = _feed(tmp / "fast.mcap", 20.0, paced=False)
    print(f"writer process, {CHANNELS} channels × (t_ns + {FIELDS} doubles), fed as fast as it takes them:")
    print(f"  {n} messages in {wall:.2f} s wall = {n / wall:,.0f} messages/s (writer CPU {cpu:.2f} s: {n / cpu:,.0f} messages per CPU-s)")
    n, wall, cpu = _feed(tmp / "paced.mcap", 20.0, paced=True)
    print(f"  paced at 1 kHz for {wall:.1f} s ({n} messages): writer CPU {cpu:.2f} s = {100 * cpu / wall:.1f} % of one core")


def identify(tmp: Path) -> Path:
    from bench_identification import TRUE, ten_minute_sweep_log, timed_identify

    path, plan, _, _, t_write = ten_minute_sweep_log(tmp)
    code, t_rig, result = timed_identify(path)
    t0 = time.perf_counter()
    log = logread.read(path)
    log.channel("/sensors").column("elevation_rad")
    t_read = time.perf_counter() - t0
    k = result["model"]["params"]["k"]
    print(f"`rig identify LOG --json --delay`, {plan.duration_s:.0f}-s 1 kHz sweep log ({path.stat().st_size / 1e6:.1f} MB, written in {t_write:.0f} s):")
    print(f"  exit {code} in {t_rig:.3f} s (target < 2 s; k = {k:.4f}, true {TRUE.k}); rig.logread.read + one column {t_read:.3f} s "
          f"(columnar copy: {log.columnar})")
    return path


def live_view(tmp: Path) -> None:
    from tests.conftest import stall_tolerant

    rig = ROOT / "rigs" / "gimbal-quad.toml"
    overrides = ["experiment.hold.duration_s=8.0"] + [a for a in stall_tolerant(rig) if a != "--set"]
    print("emulated gimbal hold, 500 Hz loop, 8 s (devices in emulator processes over ptys):")
    for view in (False, True):
        cfg, doc = config.load(rig, overrides)
        out = tmp / f"hold-view-{view}.mcap"
        s = session.run(cfg, doc, build_experiment("hold", cfg), "emulated", str(out), view=view)
        t = s.timing
        extra = f"; live recording {out.with_suffix('.rrd').stat().st_size / 1e6:.1f} MB" if view else ""
        print(f"  {'with' if view else 'without'} --view: period error p50 {t.start_error_p50_ns / 1e3:7.1f} µs  p99 "
              f"{t.start_error_p99_ns / 1e3:7.1f} µs  max {t.start_error_max_ns / 1e3:7.1f} µs  overruns {t.overruns}  "
              f"dropped log messages {s.dropped_log_messages}{extra}")


def size_per_hour(ten_minutes: Path) -> None:
    old = ROOT / "tests" / "runtime" / "data" / "helicopter-sweep-v1.mcap"
    new = ROOT / "logs" / "helicopter-sweep.mcap"
    print("file size per hour at 1 kHz (bytes per loop cycle × 3.6 M cycles):")
    for name, path in (("previous format (JSON column blocks)", old), ("this format (Protobuf per sample + columns)", new)):
        cycles = logread.read(path).channel("/sensors").rows
        print(f"  reference sweep, {name:44s} {path.stat().st_size / cycles:7.1f} B/cycle → {path.stat().st_size / cycles * 3.6e6 / 1e6:7.0f} MB/h")
    cycles = logread.read(ten_minutes).channel("/sensors").rows
    print(f"  10-minute 1 kHz sweep log (3 channels, no device or attitude channels)  "
          f"{ten_minutes.stat().st_size / cycles:7.1f} B/cycle → {ten_minutes.stat().st_size / cycles * 3.6e6 / 1e6:7.0f} MB/h")


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        writer(tmp)
        live_view(tmp)
        ten = identify(tmp)
        size_per_hour(ten)


if __name__ == "__main__":
    main()
