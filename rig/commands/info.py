"""``rig info LOG.mcap [--json]``: channels, rates, duration, loop timing, device health and metadata of a log."""

from __future__ import annotations

import argparse
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from rig import logmeta, logread
from rig.commands import SUMMARIES
from rig.commands._common import print_json

TIMING_KEYS = {"cycles", "start_error_p50_ns", "start_error_p99_ns", "start_error_max_ns", "compute_p99_ns", "overruns"}


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``info`` subcommand."""
    p = sub.add_parser("info", help=SUMMARIES["info"])
    p.add_argument("log", help="MCAP log written by rig run")
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.set_defaults(func=main)


def summarize(log: logread.Log) -> dict[str, Any]:
    """Plain-data summary of a log."""
    channels = []
    starts, ends = [], []
    for topic, ch in sorted(log.channels.items()):
        times = ch.times_ns()
        n = len(times)
        cycles = times[logread.cycle_rows(ch)]  # the rate is the cycles' (``/commands``' close row is none of them)
        span = (cycles[-1] - cycles[0]) * 1e-9 if len(cycles) > 1 else 0.0
        if n:
            starts.append(times[0])
            ends.append(times[-1])
        channels.append(
            {
                "topic": topic,
                "schema": ch.schema.get("title", ""),
                "layout": ch.layout,
                "messages": ch.message_count,
                "samples": n,
                "rate_hz": (len(cycles) - 1) / span if span > 0 else 0.0,
                "fields": sorted(ch.schema.get("properties", {})),
            }
        )
    duration = (max(ends) - min(starts)) * 1e-9 if starts else 0.0
    rates = {c["topic"]: c["rate_hz"] for c in channels}
    problems: list[str] = []
    health = logmeta.shown_table(log, "summary", "device_stats", problems, of_tables=True)
    metrics = logmeta.shown_table(log, "summary", "metrics", problems)
    devices = {
        name: {"sample_rate_hz": rates.get(f"/devices/{name}/sample", 0.0), **health.get(name, {})}
        for name in sorted({t.split("/")[2] for t in log.channels if t.startswith("/devices/")} | set(health))
    }
    timing = logread.loop_timing(log)
    return {
        "path": log.path,
        "finalized": log.finalized,
        "damage": log.damage,
        "damaged": [d.as_dict() for d in log.damaged],
        "duration_s": duration,
        "channels": channels,
        "devices": devices,
        "timing": timing,
        "metadata": log.metadata,
        "metrics": metrics,
        "metadata_problems": problems,  # parts of a record left out above because they are not what rig writes
    }


def _device_counters(health: dict[str, Any]) -> list[tuple[str, Any]]:
    """A device's health as ``rig info`` lists it: every counter, those in ``extra`` (the device's own) by their
    names, a nested record (the clock fit) by dotted keys."""
    rows = []
    for key, value in health.items():
        if key == "sample_rate_hz":
            continue
        rows += logmeta.dotted_rows(value, "" if key == "extra" else f"{key}.") if isinstance(value, dict) else [(key, value)]
    return rows


def _shown(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else "none" if value is None else str(value)


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig info``."""
    log = logread.read(args.log)
    info = summarize(log)
    if args.json:
        print_json(info)
        return 0
    console = Console()
    console.print(f"[bold]{escape(info['path'])}[/bold]  duration {info['duration_s']:.3f} s  finalized: {info['finalized']}")
    for damage in log.damaged:
        console.print(f"damaged: {damage}", style="yellow", markup=False)
    for line in log.source_damage:
        console.print(line, style="yellow", markup=False)
    if not info["finalized"]:
        console.print("not finalized (no footer): recording was interrupted; `rig recover` writes a finalized copy", style="yellow")
    table = Table("topic", "schema", "samples", "messages", "rate [Hz]")
    for c in info["channels"]:
        table.add_row(escape(c["topic"]), escape(c["schema"]), str(c["samples"]), str(c["messages"]), f"{c['rate_hz']:.2f}")
    console.print(table)
    t = info["timing"]
    if isinstance(t, dict) and TIMING_KEYS <= set(t):
        console.print(
            f"loop: {t['cycles']} cycles; start error p50 {t['start_error_p50_ns'] / 1e3:.1f} µs, "
            f"p99 {t['start_error_p99_ns'] / 1e3:.1f} µs, max {t['start_error_max_ns'] / 1e3:.1f} µs; "
            f"compute p99 {t['compute_p99_ns'] / 1e3:.1f} µs; overruns {t['overruns']}"
        )
    summary = info["metadata"].get("summary") or {}
    if summary:
        detail = f" ({escape(str(summary['stop_detail']))})" if summary.get("stop_detail") else ""
        console.print(f"stop: [bold]{escape(str(summary.get('stop_reason')))}[/bold]{detail}")
        for key, value in logmeta.dotted_rows(info["metrics"]):
            console.print(f"  {key} = {value:.6g}" if isinstance(value, float) else f"  {key} = {value}", markup=False)
    for problem in info["metadata_problems"]:
        console.print(f"not shown: {problem}", style="yellow", markup=False)
    for name, d in info["devices"].items():
        counters = ", ".join(f"{k} {_shown(v)}" for k, v in _device_counters(d))
        console.print(f"device [bold]{escape(name)}[/bold]: {d['sample_rate_hz']:.2f} Hz; {escape(counters)}")
    meta = info["metadata"]
    for name in sorted(meta):
        keys = ", ".join(sorted(meta[name]))
        console.print(f"metadata [bold]{escape(name)}[/bold]: {escape(keys)}")
    return 0
