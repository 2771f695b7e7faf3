"""``rig replay LOG [--mode open-loop|closed-loop|controller] [--plant P.toml [--allow-unstable]] [--set …] [--out R.mcap] [--plot P.png] [--json]``.

Replays a log without hardware (``rig.replay``) and prints the verdict: per
sensor channel the NRMSE fit %, largest error and time lag (open and closed
loop), or per command channel the largest difference from the logged commands
(controller). Exit 0 on a completed replay, 1 otherwise. An unstable
``--plant`` fit is refused open loop (exit 2) unless ``--allow-unstable``; then
the report ends with a line saying its fits are not meaningful (JSON:
``meaningful: false``, ``not_meaningful_because``).
"""

from __future__ import annotations

import argparse
from typing import Any

from rig import outputs, replay, replayplot
from rig.commands import SUMMARIES
from rig.commands._common import add_overwrite_argument, print_json


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``replay`` subcommand."""
    p = sub.add_parser("replay", help=SUMMARIES["replay"])
    p.add_argument("log", help="MCAP log of `rig run` (bench or simulation)")
    p.add_argument("--mode", choices=replay.MODES, default="open-loop",
                   help="open-loop: logged commands → plant (default); closed-loop: the experiment on the plant; "
                        "controller: logged sensor samples → today's experiment code")
    p.add_argument("--plant", metavar="PATH.toml", help="a file whose [plant] table replaces the log's (e.g. `rig identify --plant-out`)")
    p.add_argument("--allow-unstable", action="store_true",
                   help="replay a --plant fit that rig identify kept though unstable open loop anyway (refused otherwise: "
                        "nothing holds it and it diverges; the report says its fits are not meaningful)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a rig or experiment value of the logged rig document, e.g. --set plant.delay_s=0.02 (an "
                        "experiment's, as --set experiment.kp=[1,1,1], in --mode closed-loop or controller)")
    p.add_argument("--out", metavar="REPLAY.mcap", help="keep the replay's own log here (default: not kept)")
    p.add_argument("--plot", metavar="PATH.png", help="draw measured vs replayed per channel")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    add_overwrite_argument(p)
    p.set_defaults(func=main)


def channel_verdict(channel: dict[str, Any]) -> str:
    """One sensor channel's fit [%], largest error [its unit] and lag [cycles]; or that none of its rows compared."""
    if channel["max_abs_error"] is None:
        return "no rows compared"
    fit = "constant" if channel["fit_percent"] is None else f"fit {channel['fit_percent']:8.3f} %"
    return f"{fit}  max |error| {channel['max_abs_error']:.4g} {channel['unit']}  lag {channel['lag_cycles']:+d} cycles"


def print_report(report: dict[str, Any]) -> None:
    """The report as a few lines of text."""
    print(f"{report['mode']} replay of {report['source']} ({report['experiment']} on {report['backend']}, plant: {report['plant']}): "
          f"{report['stop_reason']}, {report['cycles']} cycles, {report['speed_x']:.1f}× real time")
    if report["source_stop_reason"] is not None:
        print(f"the source run stopped early ({report['source_stop_reason']}): replayed up to its last cycle, "
              f"{report['ended_with_source_s']:.3f} s" + (", where the replay stopped as it did" if report["ended_as_source"] else ""))
    if report["damage"]:
        print(f"source log damaged: {report['damage']}; compared up to {report['compared_up_to_s']:.3f} s"
              + (" (the replay ran out of logged data there)" if report["stopped_by_damage"] else ""))
    for channel in report.get("channels", []):
        print(f"  {channel['name']:14s} {channel_verdict(channel)}")
    if "min_fit_percent" in report and report["min_fit_percent"] is not None:
        print(f"min fit {report['min_fit_percent']:.3f} % ({report['worst_channel']})")
    for name, error in report.get("max_abs_command_error", {}).items():
        print(f"  {name:14s} max |command − logged| {error:.6g}")
    if "exact" in report:
        print("commands match the log exactly" if report["exact"] else f"commands differ on: {', '.join(report['differing_channels'])}")
    for metric in report.get("metrics", []):
        print(f"  metric {metric['key']}: logged {metric['original']:.6g}, replayed {metric['replayed']:.6g}")
    if report.get("not_meaningful_because"):
        print(f"NOT MEANINGFUL: {report['not_meaningful_because']}")


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig replay``."""
    outputs.distinct({"--out": args.out, "--plot": args.plot})
    if args.out:
        outputs.check(args.out, "--out", args.overwrite, (".mcap",))
    if args.plot:
        outputs.check(args.plot, "--plot", args.overwrite, outputs.plot_suffixes())
    report, source, replayed = replay.replay(args.log, args.mode, args.out, plant_path=args.plant, assignments=args.overrides,
                                             overwrite=args.overwrite, allow_unstable=args.allow_unstable)
    if args.plot:
        outputs.write(args.plot, "--plot", args.overwrite, lambda p: replayplot.plot(report, source, replayed, p), outputs.plot_suffixes())
        report["plot"] = args.plot
    if args.json:
        print_json(report)
    else:
        print_report(report)
    return 0 if replay.ended_well(report) else 1
