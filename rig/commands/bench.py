"""``rig bench [--json] [--duration S]``: the runtime's speed figures, each next to a baseline measured in the same run.

1. 1 kHz loop period error — |interval between consecutive cycle starts − 1 ms|, the
   same measure for every loop — of the gimbal hold in emulated mode (p50/p99/p99.9/max,
   overrun fraction), with SCHED_FIFO when permitted and without, against a
   plain ``time.sleep(period)`` loop (and how far it lags its schedule at the end:
   its drift) and an absolute-deadline ``sleep`` loop on the same emulated devices;
   the spin budget's CPU cost;
2. the rig's latency, sensor frame received → command frame written (p50/p99), over
   the cycles in which a sample arrived (and the fraction in which none did);
3. logger throughput [messages/s, until the file is closed] against a naive
   one-message-at-a-time writer, the loop's CPU per message of each [µs],
   and the loop's CPU share and drops at 20 k messages/s;
4. lockstep speed [× real time] of the helicopter sweep, the gimbal hold and a
   gimbal batch of 256, against the pure-Python plant path (the batch also on one
   thread, beside a CPU-bound process, and open loop); and where a lockstep
   cycle of each goes (``rig.perf.cycle``: µs per part against the per-cycle
   budget of the issue's target speed);
5. identification time of a 10-minute 1 kHz sweep log;

and the host they were measured on (``host.*``, ``rig.hostinfo``: the kernel, PREEMPT_RT or not, the frequency
governor of the loop's CPU, the isolated CPUs); last, which of the targets for this class of machine the figures meet
(``targets.*``, ``rig.perf.targets``).

``--duration`` scales every measurement (default 10 s per real-time figure;
the identification log is ``duration`` minutes long, at most 10); ``--only SECTION``
(repeatable, ``SECTIONS``) measures those sections alone, the host always. The figures
are measurements of this machine now, not pass/fail checks.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from rig import config, hostinfo, realtime
from rig.commands import SUMMARIES
from rig.commands._common import check_cpus, check_fifo, print_json, seconds_type
from experiments.hold import HoldExperiment
from experiments.sweep import SweepExperiment
from rig.perf import cycle, identify, lockstep, logger, loops, targets

BATCH = 256
BATCH_DURATION_DIVISOR = 2.0  # a compiled batch runs duration / this simulated seconds (5 000 steps at the default: ~0.15 s)
SAME_PATH = "again (no kernel: exact-ZOH plant; same code)"  # the baseline label of a plant with nothing to compile
LOGGER_RATE = 20_000.0  # messages/s of the paced logger run (the "zero drops at 20 k/s")
FIFO_PRIORITY = 80
TARGET_X = {"gimbal_cycle": (1000.0, 50.0), "helicopter_cycle": (100.0, 500.0)}  # rate [Hz], the lockstep target [×]
SECTIONS = {  # what --only picks: its name, and the groups of figures it measures
    "loop": "the 1-kHz loop with and without FIFO, its sleep baselines, the latency and the spin cost",
    "logger": "the logger's throughput, CPU and drops",
    "lockstep": "lockstep speed of the sweep, the hold and the batch",
    "cycle": "where a lockstep cycle goes, by part",
    "identify": "identification time of a sweep log",
}
REQUEST_LEAD_US = 400.0  # the 1-kHz loop asks the I/O board this early (README, "Request lead"): its pty round trip is 0.2–1 ms


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``bench`` subcommand."""
    p = sub.add_parser("bench", help=SUMMARIES["bench"])
    p.add_argument("--duration", type=seconds_type(MIN_DURATION_S, inclusive=True), default=10.0, metavar="S",
                   help="seconds per real-time measurement; scales the others (default 10)")
    p.add_argument("--json", action="store_true", help="print the figures as one flat JSON object")
    p.add_argument("--cpu", type=int, action="append", default=None, metavar="N",
                   help="pin the measured loops to CPU N (repeatable; default: the last CPU)")
    p.add_argument("--fifo", type=int, default=FIFO_PRIORITY, metavar="PRIO",
                   help=f"SCHED_FIFO priority of the FIFO measurement (default {FIFO_PRIORITY}; 0 = skip it)")
    p.add_argument("--only", action="append", choices=list(SECTIONS), default=None, metavar="SECTION",
                   help="measure this section alone (repeatable; default: all): "
                        + "; ".join(f"{name}: {what}" for name, what in SECTIONS.items()))
    p.set_defaults(func=main)


MIN_DURATION_S = 0.01  # ten 1-kHz cycles: the least a period-error percentile is computed over


def _stale_tolerant() -> list[str]:
    """Half a second of staleness per device and of host-watchdog limit: a scheduling stall of the shared machine must
    not end a timing run (it is measured, as the period errors it causes)."""
    return [f"devices.{name}.stale_ms=500" for name in config.read_document(loops.GIMBAL)["devices"]] + ["safety.loop_stall_ms=500"]


def measure_loop(tmp: Path, seconds: float, settings: realtime.RealtimeSettings, tag: str) -> tuple[dict[str, Any], Any]:
    """The emulated 1 kHz gimbal hold under ``settings``: period-error figures (and its log path)."""
    out = tmp / f"loop-{tag}.mcap"
    with realtime.using(settings):
        s = loops.hold("emulated", 1000.0, seconds, out, [*_stale_tolerant(), f"request_lead_us={REQUEST_LEAD_US}"])
    t = s.timing
    figures = {
        **loops.percentiles_us(loops.period_errors_ns(loops.loop_starts_ns(out), 1000.0)),
        "start_error_p99_us": float(np.percentile(loops.start_errors_ns(out), 99)) / 1e3,
        "overrun_fraction": t.overruns / max(1, t.cycles),
        "fifo": t.fifo,
        "cycles": t.cycles,
        "stop_reason": s.stop_reason,
    }
    return figures, out


def run_all(duration: float, cpus: tuple[int, ...], fifo_priority: int, say: Callable[[str], None],
            sections: frozenset[str] = frozenset(SECTIONS)) -> dict[str, Any]:
    """The host and every figure of ``sections`` (``SECTIONS``' names), measured in this order in one process; flat
    ``group.name`` keys."""
    out: dict[str, Any] = {}

    def put(group: str, figures: dict[str, Any]) -> None:
        out.update({f"{group}.{k}": v for k, v in figures.items()})

    facts = hostinfo.facts(cpus)
    put("host", {**facts, "governors": ", ".join(f"CPU {cpu} {g}" for cpu, g in facts["governors"].items()) or "none shown"})
    with tempfile.TemporaryDirectory(prefix="rig-bench-") as d:
        tmp = Path(d)
        if "loop" in sections:
            for group, figures in loop_figures(tmp, duration, cpus, fifo_priority, say).items():
                put(group, figures)
        if "logger" in sections:
            say("logger …")
            put("logger", logger_figures(tmp, duration))
        if "lockstep" in sections:
            say("lockstep …")
            put("lockstep", lockstep_figures(tmp, duration))
        if "cycle" in sections:
            say("where a lockstep cycle goes …")
            for group, figures in cycle_figures(tmp, duration).items():
                put(group, figures)
        if "identify" in sections:
            say("identification …")
            minutes = min(10.0, duration)
            log_s = identify.sweep_log_of(tmp / "identify-sweep.mcap", minutes)
            put("identify", {"seconds": identify.identify_seconds(tmp / "identify-sweep.mcap"), "log_s": log_s})
    return out


def loop_figures(tmp: Path, duration: float, cpus: tuple[int, ...], fifo_priority: int,
                 say: Callable[[str], None]) -> dict[str, dict[str, Any]]:
    """By group: the emulated 1-kHz hold's period errors (``loop``, with FIFO when granted; ``loop_nofifo`` then),
    its ``latency``, the two sleep baselines, and the empty loop's CPU with the spin budget and without."""
    out: dict[str, dict[str, Any]] = {}
    base = realtime.RealtimeSettings(cpus=cpus, lock_memory=True)
    fifo = dataclasses.replace(base, fifo_priority=fifo_priority)
    granted = realtime.probe(fifo) if fifo_priority else realtime.Engagement()
    for message in granted.messages:
        say(f"rig bench: {message}")
    say("1 kHz loop, emulated gimbal hold …")
    plain, log = measure_loop(tmp, duration, base, "normal")
    out["loop"] = plain
    if granted.fifo:
        out["loop"], log = measure_loop(tmp, duration, fifo, "fifo")
        out["loop_nofifo"] = plain
    latency, no_sample = loops.latencies_ns(log)
    out["latency"] = {**{k: v for k, v in loops.percentiles_us(latency).items() if k in ("p50_us", "p99_us", "max_us")},
                      "no_sample_fraction": no_sample}
    with realtime.using(fifo if granted.fifo else base):
        say("sleep-paced baselines …")
        for group, absolute in (("baseline_sleep", False), ("baseline_deadline", True)):
            starts = loops.gimbal_sleep_loop(1000.0, duration, absolute=absolute)
            out[group] = {**loops.percentiles_us(loops.period_errors_ns(starts, 1000.0)),
                          "schedule_lag_ms": loops.schedule_lag_ms(starts, 1000.0)}
        spin_us = realtime.current().spin_us
        out["spin"] = {"budget_us": spin_us, **loops.spin_cost(duration / 2, spin_us)}
        out["nospin"] = loops.spin_cost(duration / 2, 0.0)
    return out


def logger_figures(tmp: Path, duration: float) -> dict[str, Any]:
    """Sustained messages/s and the loop's CPU per message, ours and the naive writer's; CPU share and drops at
    ``LOGGER_RATE``."""
    n = max(2_000, int(50_000 * duration))
    ours = logger.sustained_figures(tmp / "log-rig.mcap", n)
    naive = logger.sustained_figures(tmp / "log-naive.mcap", max(1_000, n // 10), naive=True)
    paced = logger.paced(tmp / "log-paced.mcap", LOGGER_RATE, duration / 2)
    return {"msgs_per_s": ours["msgs_per_s"], "baseline_msgs_per_s": naive["msgs_per_s"],
            "loop_us_per_msg": ours["loop_us_per_msg"], "baseline_loop_us_per_msg": naive["loop_us_per_msg"],
            "cpu_fraction": paced["cpu_fraction"], "dropped_at_20k": paced["dropped"]}


def lockstep_figures(tmp: Path, duration: float) -> dict[str, float]:
    """× real time of the three lockstep figures, compiled plants and the pure-Python path; the sweep and the hold with
    the I/O board served by the C firmware (``*_firmware_x_realtime``); the compiled batch on
    every CPU this process may use (``gimbal_batch_threads``), on one, on every CPU beside a busy process, and open
    loop (one advance over the span)."""
    settle = 15.0 * duration
    threads = lockstep.batch_threads()
    figures = {}
    for suffix, context in (("", contextlib.nullcontext), ("_baseline", lockstep.pure_python)):
        with context():
            figures[f"helicopter{suffix}_x_realtime"] = lockstep.sweep(tmp / f"sweep{suffix}.mcap", settle).speed_x
            figures[f"gimbal{suffix}_x_realtime"] = lockstep.gimbal_hold(tmp / f"hold{suffix}.mcap", duration / (5 if suffix else 1)).speed_x
            batch_s = duration / (100 if suffix else BATCH_DURATION_DIVISOR)
            figures[f"gimbal_batch{suffix}_x_realtime"] = lockstep.gimbal_batch(BATCH, batch_s, threads=1 if suffix else threads)
    figures["helicopter_firmware_x_realtime"] = lockstep.sweep(tmp / "sweep-firmware.mcap", settle, overrides=lockstep.FIRMWARE_BOARD).speed_x
    figures["gimbal_firmware_x_realtime"] = lockstep.gimbal_hold(tmp / "hold-firmware.mcap", duration, lockstep.FIRMWARE_BOARD).speed_x
    figures["gimbal_batch_threads"] = threads
    figures["gimbal_batch_1thread_x_realtime"] = (figures["gimbal_batch_x_realtime"] if threads == 1
                                                  else lockstep.gimbal_batch(BATCH, duration / BATCH_DURATION_DIVISOR))
    figures["gimbal_batch_open_loop_x_realtime"] = lockstep.gimbal_batch(BATCH, duration / BATCH_DURATION_DIVISOR, threads=threads,
                                                                     open_loop=True)
    with lockstep.busy_neighbour():
        figures["gimbal_batch_busy_x_realtime"] = lockstep.gimbal_batch(BATCH, duration / BATCH_DURATION_DIVISOR, threads=threads)
    figures["helicopter_plant_compiled"] = lockstep.steps_compiled(lockstep.HELICOPTER)
    figures["gimbal_plant_compiled"] = lockstep.steps_compiled(loops.GIMBAL)
    return figures


def cycle_figures(tmp: Path, duration: float) -> dict[str, dict[str, float]]:
    """Per group (``gimbal_cycle``, ``helicopter_cycle``): µs per cycle of each part, the budget [µs] of the target speed.

    The hold runs at least 0.2 s: the supervisor keeps its first cycles disarmed (no experiment step) until the 100-Hz IMU
    has reported.
    """
    runs = {
        "gimbal_cycle": (lambda: lockstep.gimbal_hold(tmp / "hold-parts.mcap", max(0.2, duration / 5)), HoldExperiment),
        "helicopter_cycle": (lambda: lockstep.sweep(tmp / "sweep-parts.mcap", 3.0 * duration), SweepExperiment),
    }
    out = {}
    for group, (run, experiment) in runs.items():
        rate_hz, target_x = TARGET_X[group]
        parts = cycle.measure(run, experiment)
        out[group] = {**{f"{name}_us": us for name, us in parts.parts_us.items()}, "instrumented_us": parts.instrumented_us,
                      "calls_per_cycle": parts.calls_per_cycle, "timer_ns_per_call": parts.timer_ns_per_call,
                      "budget_us": 1e6 / (rate_hz * target_x), "target_x": target_x}
    return out


def parts_lines(groups: dict[str, dict[str, Any]]) -> list[str]:
    """One line per ``*_cycle`` group of ``groups`` (figures by group, then name): its parts, largest first, after
    the budget of its target."""
    lines = []
    for group, what in (("gimbal_cycle", "gimbal hold 1 kHz"), ("helicopter_cycle", "helicopter sweep 100 Hz")):
        g = groups.get(group)
        if g is None:
            continue
        parts = {name[:-3]: us for name, us in g.items() if name.endswith("_us") and name not in ("budget_us", "instrumented_us")}
        timers_us = g["calls_per_cycle"] * g["timer_ns_per_call"] / 1e3
        label = f"  a {what} cycle, µs by part"
        budget = f"{g['target_x']:.0f}× needs ≤ {g['budget_us']:.0f} in all"
        body = "  ".join(f"{name} {us:.1f}" for name, us in sorted(parts.items(), key=lambda kv: -kv[1]))
        lines.append(f"{label:46s} {budget}: {g['instrumented_us']:.0f} timed (the timers ≈ {timers_us:.0f} of it) = {body}")
    return lines


ROWS = [
    ("host", "kernel {host.kernel}, PREEMPT_RT: {preempt_rt}, loop CPU governors: {host.governors}"),
    ("1 kHz loop period error |interval − 1 ms| (emulated gimbal hold)", None),
    ("  rig loop{fifo}", "p50 {loop.p50_us:8.1f} µs  p99 {loop.p99_us:8.1f} µs  p99.9 {loop.p999_us:8.1f} µs  max {loop.max_us:8.1f} µs  overruns {pct_overrun:.3f} %"),
    ("  rig loop, no FIFO", "p50 {loop_nofifo.p50_us:8.1f} µs  p99 {loop_nofifo.p99_us:8.1f} µs  p99.9 {loop_nofifo.p999_us:8.1f} µs  max {loop_nofifo.max_us:8.1f} µs"),
    ("  plain sleep(period)", "p50 {baseline_sleep.p50_us:8.1f} µs  p99 {baseline_sleep.p99_us:8.1f} µs  p99.9 {baseline_sleep.p999_us:8.1f} µs"
                              "  lags its schedule by {baseline_sleep.schedule_lag_ms:.0f} ms at the end"),
    ("  absolute-deadline sleep", "p50 {baseline_deadline.p50_us:8.1f} µs  p99 {baseline_deadline.p99_us:8.1f} µs  p99.9 {baseline_deadline.p999_us:8.1f} µs"),
    ("  rig p99 lower than plain sleep by", "{ratio_sleep:.0f}×;  than the deadline sleep by {ratio_deadline:.0f}×"),
    ("  spin budget {spin.budget_us:g} µs", "empty-loop p99 {spin.p99_us:7.1f} µs at {spin.cpu_fraction:.0%} of a core; no spin: p99 {nospin.p99_us:7.1f} µs at {nospin.cpu_fraction:.0%}"),
    ("latency sensor in → command out", "p50 {latency.p50_us:8.1f} µs  p99 {latency.p99_us:8.1f} µs   "
                                        "cycles without a new sample {latency.no_sample_fraction:.2%}"),
    ("logger (until the file is closed)", "{logger.msgs_per_s:10,.0f} msg/s   naive in-loop writer {logger.baseline_msgs_per_s:10,.0f} msg/s;"
               "  at 20 k/s: {logger.cpu_fraction:.1%} of a core, {logger.dropped_at_20k} dropped"),
    ("  loop's CPU per message", "{logger.loop_us_per_msg:8.2f} µs   naive in-loop writer {logger.baseline_loop_us_per_msg:8.2f} µs"),
    ("lockstep helicopter sweep 100 Hz", "{lockstep.helicopter_x_realtime:9.1f}× real time   {helicopter_baseline} {lockstep.helicopter_baseline_x_realtime:9.1f}×"
                                         "   C firmware board {lockstep.helicopter_firmware_x_realtime:.1f}×"),
    ("lockstep gimbal hold 1 kHz", "{lockstep.gimbal_x_realtime:9.1f}× real time   {gimbal_baseline} {lockstep.gimbal_baseline_x_realtime:9.1f}×"
                                   "   C firmware board {lockstep.gimbal_firmware_x_realtime:.1f}×"),
    (f"lockstep gimbal batch of {BATCH}", "{lockstep.gimbal_batch_x_realtime:9.0f}× member-s/s on {lockstep.gimbal_batch_threads} threads"
                                          " (one thread {lockstep.gimbal_batch_1thread_x_realtime:.0f}×;"
                                          " beside a busy process {lockstep.gimbal_batch_busy_x_realtime:.0f}×;"
                                          " open loop, one advance {lockstep.gimbal_batch_open_loop_x_realtime:.0f}×)"
                                          "   pure-Python plants {lockstep.gimbal_batch_baseline_x_realtime:9.0f}×"),
    ("identification of a {identify.log_s:.0f}-s 1 kHz sweep log", "{identify.seconds:.2f} s"),
]


def report(figures: dict[str, Any]) -> list[str]:
    """Human-readable lines of ``figures`` (rows whose figures were not measured are left out)."""
    groups: dict[str, dict[str, Any]] = {}
    for key, value in figures.items():
        group, name = key.split(".", 1)
        groups.setdefault(group, {})[name] = value
    values: dict[str, Any] = {group: SimpleNamespace(**fields) for group, fields in groups.items()}
    values["fifo"] = " (SCHED_FIFO)" if figures.get("loop.fifo") else " (normal scheduler)"
    values["preempt_rt"] = "yes" if figures.get("host.preempt_rt") else "no"
    for rig in ("helicopter", "gimbal"):
        values[f"{rig}_baseline"] = "pure-Python plants" if figures.get(f"lockstep.{rig}_plant_compiled", True) else SAME_PATH
    if "loop.p99_us" in figures:
        values["pct_overrun"] = 100 * figures["loop.overrun_fraction"]
        values["ratio_sleep"] = targets.below_baseline(figures, "baseline_sleep")
        values["ratio_deadline"] = targets.below_baseline(figures, "baseline_deadline")
    lines: list[str] = []
    header = None  # a row without figures heads the rows under it: printed before the first of them that is
    for label, text in ROWS:
        if text is None:
            header = label
            continue
        try:
            line = f"{label.format_map(values):46s} {text.format_map(values)}"
        except (KeyError, AttributeError):
            continue
        if header is not None and label.startswith("  "):
            lines.append(header)
        header = None
        lines.append(line)
        if label.startswith("lockstep gimbal batch"):
            lines += parts_lines(groups)
    if "lockstep.gimbal_batch_x_realtime" not in figures:  # --only cycle: the parts stand alone, before identification
        at = next((i for i, line in enumerate(lines) if line.startswith("identification")), len(lines))
        lines[at:at] = parts_lines(groups)
    return lines + targets.lines(figures)


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig bench``."""
    check_fifo(args.fifo)
    cpus = tuple(args.cpu) if args.cpu else loops.default_cpu()
    check_cpus(cpus)
    sections = frozenset(args.only or SECTIONS)
    figures = run_all(args.duration, cpus, args.fifo, lambda line: print(line, file=sys.stderr), sections)
    figures.update(targets.figures_of(figures))
    if args.json:
        print_json(figures)
    else:
        print("\n".join(report(figures)))
    return 0
