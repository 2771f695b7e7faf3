"""``rig identify LOG``: FRF with coherence (stepped sine, chirp or multisine, by the logged excitation), fitted transfer function and exports of a sweep log."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from identification import export, plot
from identification.logid import SweepIdentification, identification_report, identify_sweep, parse_order, time_domain_label
from rig import logread, outputs
from rig.commands import SUMMARIES
from rig.commands._common import add_overwrite_argument, print_json
from rig.errors import ConfigError, LogError


def add_order_argument(parser: argparse.ArgumentParser, default: str = "0/2") -> None:
    """``--order NUM/DEN`` (polynomial degrees of the model) or ``auto``."""
    parser.add_argument(
        "--order", default=default, metavar="NUM/DEN",
        help=f"model degrees: numerator/denominator in s, e.g. 0/2 = b/(s²+a1 s+a2); 'auto' selects by BIC (default {default})",
    )


def order_of(args: argparse.Namespace) -> tuple[int, int] | None:
    """The parsed ``--order`` (``ConfigError`` naming the option on bad input)."""
    try:
        return parse_order(args.order)
    except ValueError as exc:
        raise ConfigError("--order", str(exc).removeprefix(f"--order {args.order!r}: ")) from None


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``identify`` subcommand."""
    p = sub.add_parser("identify", help=SUMMARIES["identify"])
    p.add_argument("log", help="MCAP log of `rig run sweep`")
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.add_argument("--plot", metavar="PATH.png", help="draw the Bode plot: measured points shaded by coherence, fitted model")
    add_order_argument(p)
    p.add_argument("--delay", action="store_true", help="fit a pure delay too (default: delay fixed at 0)")
    p.add_argument("--target", choices=("plant", "loop"), default="plant",
                   help="plant: the logged command on the sweep's input → output (default; closed loop: joint input-output "
                        "with the excitation as instrument); loop: the logged excitation → output (reference injection: r → y)")
    p.add_argument("--min-coherence", type=float, default=0.8, help="points below this coherence are not fitted (default 0.8)")
    p.add_argument("--plant-out", metavar="PATH.toml", help="write the model as a [plant] block, with [identification]: unstable or not, scored or not (load with --plant)")
    p.add_argument("--mat", metavar="PATH.mat", help="write the model to MATLAB (num, den, delay_s, standard errors, fit_percent in the time domain "
                                                             "and frf_fit_percent, unstable and its poles)")
    add_overwrite_argument(p)
    p.set_defaults(func=main)


def analyse(path: str, order: tuple[int, int] | None = (0, 2), fit_delay: bool = False, min_coherence: float = 0.8,
            target: str = "plant") -> tuple[dict[str, Any], SweepIdentification, str]:
    """Identify the sweep log at ``path``: the report as plain data, the identification and a plot title."""
    if not 0.0 <= min_coherence <= 1.0:
        raise ConfigError("--min-coherence", f"must be in [0, 1], got {min_coherence}")
    log = logread.read(path)
    try:
        ident = identify_sweep(log, order=order, fit_delay=fit_delay, min_coherence=min_coherence, target=target)
    except LogError as exc:
        if log.damage is None:
            raise
        raise LogError(f"{exc} (the log is damaged: {log.damage}; windows it cut short or holed were left out)") from None
    result = {"log": path, "damage": log.damage, **identification_report(ident)}
    return result, ident, f"{ident.record.input_field} → {ident.record.output_field}"


def bode_writer(ident: SweepIdentification, title: str) -> Callable[[Path], None]:
    """A writer (``rig.outputs.write``) saving the Bode plot of the fitted plant FRF (hold divided out, shaded by
    coherence) and the model at the path it is given, in the format its extension names."""
    order = f"{ident.fit.n_zeros}/{ident.fit.n_poles}"
    label = f"fit {order}, delay {ident.fit.model.delay_s:.3g} s, {time_domain_label(ident.fit_percent, ident.unstable_poles)}"
    return lambda p: plot.bode_plot(ident.frf_plant, ident.fit, p, title=f"{title} (hold divided out)", labels=[label])


def check_outputs(args: argparse.Namespace) -> None:
    """Refuse ``--plot``, ``--plant-out`` and ``--mat`` paths that cannot be written, or that name one file, before any work."""
    outputs.distinct({"--plot": args.plot, "--plant-out": args.plant_out, "--mat": args.mat})
    if args.plot:
        outputs.check(args.plot, "--plot", args.overwrite, outputs.plot_suffixes())
    if args.plant_out:
        outputs.check(args.plant_out, "--plant-out", args.overwrite, (".toml",))
    if args.mat:
        outputs.check(args.mat, "--mat", args.overwrite, (".mat",))


def _units(log_field: str) -> str:
    return log_field.rpartition("_")[2] if "_" in log_field else ""


def write_exports(args: argparse.Namespace, result: dict[str, Any], ident: SweepIdentification) -> None:
    """``--plant-out`` and ``--mat`` files, each with the verdict on the fit (``export.FitVerdict``: an unstable fit
    says so, and that it was not scored); their paths are added to ``result``."""
    rec = ident.record
    verdict = export.FitVerdict.of(ident.unstable_poles, rec.duration_s, ident.fit_percent)
    if args.plant_out:
        names = [f.rpartition("_")[0] or f for f in (rec.input_field, rec.output_field)]
        command = f"fitted by `rig identify {args.log} --order {result['model']['order']}{' --delay' if args.delay else ''}`"
        text = export.plant_file(ident.fit, verdict, command, input=names[0], output=names[1], input_unit=_units(rec.input_field),
                                 output_unit=_units(rec.output_field))
        outputs.write(args.plant_out, "--plant-out", args.overwrite, lambda p: p.write_text(text), (".toml",))
        result["plant_out"] = args.plant_out
    if args.mat:
        outputs.write(args.mat, "--mat", args.overwrite, lambda p: export.save_mat(ident.fit, p, verdict), (".mat",))
        result["mat"] = args.mat


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig identify``."""
    check_outputs(args)
    result, ident, title = analyse(args.log, order_of(args), args.delay, args.min_coherence, args.target)
    if args.plot:
        outputs.write(args.plot, "--plot", args.overwrite, bode_writer(ident, title), outputs.plot_suffixes())
        result["plot"] = args.plot
    write_exports(args, result, ident)
    if args.json:
        print_json(result)
    else:
        print_points(result, title)
        for key in ("plot", "plant_out", "mat"):
            if key in result:
                print(f"{key.replace('_', '-')}: {result[key]}")
    return 0


def print_points(result: dict[str, Any], title: str) -> None:
    """The measured points and the fitted model as a small text report on stdout."""
    bode, model = result["frf"], result["model"]
    if result.get("damage"):
        print(f"log damaged: {result['damage']}; windows it cut short or holed are left out")
    for window in result["windows_left_out"]:
        print(f"window at {window['freq_hz']:g} Hz left out: {window['reason']}")
    print(f"{len(bode['freq_hz'])} Bode points, {title} (as sampled; coherence ≥ {result['min_coherence']} fitted)")
    for f, m, ph, c in zip(bode["freq_hz"], bode["mag_db"], bode["phase_deg"], bode["coherence"]):
        print(f"  {f:10.4g} Hz  {m:8.3f} dB  {ph:8.2f}°  coherence {c:.4f}")
    delay = f"{model['delay_s']:.4g} s (fitted)" if model["delay_fitted"] else "0 (fixed)"
    print(f"model {model['order']}: num {model['num']}  den {model['den']}  delay {delay}")
    print("  " + "  ".join(f"{k} = {v:.5g} ± {model['params_std'][k]:.2g}" for k, v in model["params"].items()))
    unstable = [complex(re, im) for re, im in model["unstable_poles_rad_s"]]
    print(f"  fit {time_domain_label(model['fit_percent'], unstable)}; {model['frf_fit_percent']:.1f} % on the FRF")
    if unstable:
        print("  UNSTABLE model: kept because the loop held the plant, which may itself be unstable; if it is not, fit fewer poles with --order")
