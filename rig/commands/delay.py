"""``rig delay LOG``: pure delay per input→output path with 95 % intervals (model fit, phase slope, cross-correlation),
each line saying how its interval was found (batch means, Student t, a profile; one-sided at the bound 0)."""

from __future__ import annotations

import argparse

from identification.delaylog import delay_paths, delay_record, is_delay_log
from identification.logid import delay_report, grouped_reasons
from rig import logread
from rig.commands import SUMMARIES
from rig.commands._common import print_json
from rig.commands.identify import add_order_argument, order_of
from rig.errors import ConfigError, LogError

#: how each 95 % interval was found (``DelayEstimate.interval``), in words; a one-sided one reaches down to the bound 0,
#: read as "no delay above its upper end shows"
INTERVALS = {"batch-means": "batch means", "student-t": "Student t", "profile": "profile", "one-sided-profile": "one-sided profile"}


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``delay`` subcommand."""
    p = sub.add_parser("delay", help=SUMMARIES["delay"])
    p.add_argument("log", help="MCAP log (a delay or sweep run, or any log with a command and a measurement)")
    p.add_argument("--json", action="store_true", help="print as JSON")
    add_order_argument(p)
    p.add_argument("--input", help="command channel (default: the sweep's, else every command)")
    p.add_argument("--output", help="measurement channel (default: the sweep's, else every measurement)")
    p.add_argument("--min-coherence", type=float, default=0.8, help="coherence below which FRF points are dropped (default 0.8)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig delay``."""
    if not 0.0 <= args.min_coherence <= 1.0:
        raise ConfigError("--min-coherence", f"must be in [0, 1], got {args.min_coherence}")
    log = logread.read(args.log)
    if is_delay_log(log) and args.input is None and args.output is None:
        return _delay_experiment(log, args.json)
    report = delay_report(log, order=order_of(args), min_coherence=args.min_coherence, input=args.input, output=args.output)
    if args.json:
        print_json(report)
        return 0
    for path in report["paths"]:
        print(f"{path['input']} → {path['output']} ({path['frf']} FRF):")
        for e in path["estimates"]:
            lo, hi = e["ci95_s"]
            print(f"  {e['method']:12s} {e['delay_s'] * 1e3:9.3f} ms   95 % [{lo * 1e3:.3f}, {hi * 1e3:.3f}] ms ({INTERVALS[e['interval']]})")
    for s in report["skipped"]:
        print(f"{s['input']} → {s['output']}: skipped ({s['reason']})")
    return 0


def _delay_experiment(log: logread.Log, as_json: bool) -> int:
    """A ``rig run delay`` log: its paths recomputed from the log (the run's own estimators and record)."""
    report = {"log": str(log.path), **delay_paths(delay_record(log))}
    if all(path["delay_s"] is None for path in report["paths"]):  # as a broadband log with no path left: an error
        reasons = grouped_reasons([(path["name"], path["error"]) for path in report["paths"]])
        raise LogError(f"{log.path}: no path of this delay run gives an estimate ({reasons})")
    if as_json:
        print_json(report)
        return 0
    for path in report["paths"]:
        if path["delay_s"] is None:
            print(f"{path['name']} ({path['kind']}): no estimate ({path['error']})")
            continue
        lo, hi = path["ci95_s"]
        print(f"{path['name']} ({path['kind']}, {path['method']}): {path['delay_s'] * 1e3:.3f} ms   95 % [{lo * 1e3:.3f}, {hi * 1e3:.3f}] ms "
              f"({INTERVALS[path['interval']]})")
    latency = report["rig_latency_s"]
    if latency is not None:
        print(f"rig latency (sample received → command written): p50 {latency['p50'] * 1e3:.3f} ms, p99 {latency['p99'] * 1e3:.3f} ms")
    return 0
