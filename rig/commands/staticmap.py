"""``rig staticmap LOG... | --table NAME``: steady-state points and seed 003's sinusoid and polynomial fits of a static map."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from identification.mapfit import fit_map, map_plot, points_from_logs, points_from_table
from rig import logread, outputs
from rig.commands import SUMMARIES
from rig.commands._common import add_overwrite_argument, print_json
from rig.errors import ConfigError

MAX_DEGREE = 20  # beyond this a polynomial map is noise fitting (and numerically meaningless)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``staticmap`` subcommand."""
    p = sub.add_parser("staticmap", help=SUMMARIES["staticmap"])
    p.add_argument("logs", nargs="*", metavar="LOG", help="MCAP logs of one command → measurement path (plateaus or sweeps at several operating points)")
    p.add_argument("--table", metavar="NAME", help="a table of steady states instead of logs: NAME in seed 003's data (e.g. table_5_1) or PATH.toml:NAME")
    p.add_argument("--columns", metavar="IN,OUT", help="the table's input and output keys (default: its first and last arrays)")
    p.add_argument("--input", help="command channel of the logs (default: the sweep's, or the only one)")
    p.add_argument("--output", help="measurement channel of the logs (default: the sweep's, or the only one that moves)")
    p.add_argument("--x", choices=("output", "input"), default="output", help="independent variable of the fits (default output: the seed's v = f(θ))")
    p.add_argument("--degree", type=int, action="append", help="polynomial degree to fit (repeatable; default 1 and 3)")
    p.add_argument("--min-plateau-s", type=float, help="shortest plateau of constant command [s] (default 20 samples)")
    p.add_argument("--tail", type=float, default=0.5, help="fraction of each plateau averaged, at its end (default 0.5)")
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.add_argument("--plot", metavar="PATH.png", help="draw the points, the fits and their residuals")
    add_overwrite_argument(p)
    p.set_defaults(func=main)


def _columns(text: str | None) -> tuple[str, str] | None:
    if text is None:
        return None
    parts = [c.strip() for c in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise ConfigError("--columns", f"expected IN,OUT (two keys), got {text!r}")
    return parts[0], parts[1]


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig staticmap``."""
    if bool(args.logs) == bool(args.table):
        raise ConfigError("LOG/--table", "give either logs or --table NAME, not both and not neither")
    if args.plot:
        outputs.check(args.plot, "--plot", args.overwrite, outputs.plot_suffixes())
    if args.table:
        points = points_from_table(args.table, _columns(args.columns))
    else:
        if not 0 < args.tail <= 1:
            raise ConfigError("--tail", f"must be in (0, 1], got {args.tail}")
        if args.min_plateau_s is not None and not 0 < args.min_plateau_s < math.inf:
            raise ConfigError("--min-plateau-s", f"must be a finite number > 0, got {args.min_plateau_s}")
        logs = [logread.read(path) for path in args.logs]
        points = points_from_logs(logs, input=args.input, output=args.output, min_duration_s=args.min_plateau_s, tail_fraction=args.tail)
    degrees = args.degree or [1, 3]
    if any(not 0 <= d <= MAX_DEGREE for d in degrees):
        raise ConfigError("--degree", f"degrees must be in [0, {MAX_DEGREE}], got {degrees}")
    report, fits = fit_map(points, x=args.x, degrees=degrees)
    if args.plot:
        title = args.table or ", ".join(Path(p).name for p in args.logs)
        outputs.write(args.plot, "--plot", args.overwrite, lambda p: map_plot(points, fits, report, p, title=title), outputs.plot_suffixes())
        report["plot"] = args.plot
    if args.json:
        print_json(report)
        return 0
    print(f"{len(points.u)} steady states, {report['input']} → {report['output']}; fits of {report['y']} over {report['x']}:")
    for entry in report["fits"]:
        name = entry["form"] + (f" (degree {entry['degree']})" if "degree" in entry else " a sin(b x + c)")
        coef = ", ".join(f"{c:.5g} ± {s:.2g}" for c, s in zip(entry["coef"], entry["coef_std"]))
        print(f"  {name}: [{coef}]  RMSE {entry['rmse']:.4g}  R² {entry['r_squared']:.4f}")
    for s in report["skipped"]:
        print(f"  {s['form']}: skipped ({s['reason']})")
    if args.plot:
        print(f"plot: {args.plot}")
    return 0
