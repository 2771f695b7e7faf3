"""``rig plant``: look at a rig's simulated plant — signals, operating point, linearization, Bode plot."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from plants import registry
from plants.base import Plant, StateSpace
from plants.linearize import ctrb_rank, linearize, obsv_rank, transfer_functions
from rig import outputs
from rig.commands import SUMMARIES
from rig.commands._common import add_overwrite_argument, add_rig_arguments, load_rig, print_json


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``plant`` subcommand."""
    parser = subparsers.add_parser("plant", help=SUMMARIES["plant"])
    add_rig_arguments(parser)
    parser.add_argument("--linearize", action="store_true", help="linearize about the plant's operating point")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.add_argument("--bode", metavar="PATH.png", help="save the Bode diagram of every input → output pair")
    add_overwrite_argument(parser)
    parser.set_defaults(func=handler)


def _signals(signals) -> list[dict[str, str]]:
    return [{"name": s.name, "unit": s.unit} for s in signals]


def plant_report(plant: Plant, with_linearization: bool) -> tuple[dict[str, Any], StateSpace | None]:
    """Plain-data description of ``plant`` (and its linearization about ``operating_point()``)."""
    x0, u0 = plant.operating_point()
    report: dict[str, Any] = {
        "model": plant.model,
        "states": _signals(plant.states),
        "inputs": _signals(plant.inputs),
        "outputs": _signals(plant.outputs),
        "operating_point": {
            "x": dict(zip([s.name for s in plant.states], x0.tolist())),
            "u": dict(zip([s.name for s in plant.inputs], u0.tolist())),
            "residual_max": float(np.max(np.abs(plant.f(0.0, x0, u0, plant.params)))) if len(x0) else 0.0,
        },
    }
    if not with_linearization:
        return report, None
    ss = linearize(plant, x0, u0)
    eig = np.linalg.eigvals(ss.A)
    report.update(
        A=ss.A.tolist(),
        B=ss.B.tolist(),
        C=ss.C.tolist(),
        D=ss.D.tolist(),
        eigenvalues=[[float(e.real), float(e.imag)] for e in eig],
        ctrb_rank=ctrb_rank(ss),
        obsv_rank=obsv_rank(ss),
        transfer_functions=[tf.__dict__ for tf in transfer_functions(plant, ss)],
    )
    return report, ss


def bode_plot(plant: Plant, ss: StateSpace, path: str | Path) -> None:
    """Save magnitude [dB] and phase [deg] of every input → output pair of ``ss`` to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    eig = np.abs(np.linalg.eigvals(ss.A))
    nonzero = eig[eig > 1e-9]
    lo = np.log10(nonzero.min() / 10) if nonzero.size else -2.0
    hi = np.log10(nonzero.max() * 10) if nonzero.size else 2.0
    w = np.logspace(lo, hi, 400)
    n = ss.A.shape[0]
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for j, sin in enumerate(plant.inputs):
        resp = np.array([ss.C @ np.linalg.solve(1j * wk * np.eye(n) - ss.A, ss.B[:, j]) + ss.D[:, j] for wk in w])
        for i, sout in enumerate(plant.outputs):
            g = resp[:, i]
            if np.max(np.abs(g)) < 1e-12:
                continue
            ax_m.semilogx(w, 20 * np.log10(np.abs(g)), label=f"{sin.name} → {sout.name}")
            ax_p.semilogx(w, np.degrees(np.unwrap(np.angle(g))))
    ax_m.set_ylabel("magnitude [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("ω [rad/s]")
    ax_m.legend(fontsize="small")
    ax_m.set_title(f"{plant.model}: linearization about the operating point")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _print_text(report: dict[str, Any]) -> None:
    def rows(title: str, signals: list[dict[str, str]]) -> None:
        print(f"{title}: " + ", ".join(f"{s['name']} [{s['unit']}]" for s in signals))

    print(f"model: {report['model']}")
    rows("states", report["states"])
    rows("inputs", report["inputs"])
    rows("outputs", report["outputs"])
    op = report["operating_point"]
    print("operating point: x = " + ", ".join(f"{k}={v:.6g}" for k, v in op["x"].items()))
    print("                 u = " + ", ".join(f"{k}={v:.6g}" for k, v in op["u"].items()))
    print(f"                 max |f(x̄, ū)| = {op['residual_max']:.3g}")
    if "A" not in report:
        return
    with np.printoptions(precision=5, suppress=True, linewidth=160):
        for key in ("A", "B", "C", "D"):
            print(f"{key} =\n{np.array(report[key])}")
    print("eigenvalues: " + ", ".join(f"{re:.6g}{im:+.6g}j" for re, im in report["eigenvalues"]))
    n = len(report["states"])
    print(f"controllability rank: {report['ctrb_rank']} of {n}; observability rank: {report['obsv_rank']} of {n}")
    for tf in report["transfer_functions"]:
        if not any(tf["num"]):
            continue
        print(f"{tf['input']} → {tf['output']}: num = {np.round(tf['num'], 8).tolist()}, den = {np.round(tf['den'], 8).tolist()}")


def handler(args: argparse.Namespace) -> int:
    """Build the rig's plant, print its report and optionally save a Bode plot."""
    if args.bode:
        outputs.check(args.bode, "--bode", args.overwrite, outputs.plot_suffixes())
    rig, _ = load_rig(args)
    plant = registry.build(rig.plant)
    report, ss = plant_report(plant, args.linearize or bool(args.bode))
    if args.bode and ss is not None:  # first: a plot that fails leaves --json its one object, the error's
        outputs.write(args.bode, "--bode", args.overwrite, lambda p: bode_plot(plant, ss, p), outputs.plot_suffixes())
    if args.json:
        print_json(report)
    else:
        _print_text(report)
    return 0
