"""``rig estimators``: compare the complementary, DCM and vector-Kalman attitude estimators (seed 002 Table 5.5).

Simulates the gimbal bench of ``--rig`` (its ``[plant]`` must be the gimbal)
following a prescribed motion profile with the motors running, samples its IMU
through ``plants.sensors`` (``[experiment.imu]``, motor-vibration noise scaling
with rotor speed), runs the three estimators on the samples and reports, per
axis, the error variance [deg²] and the maximum error [deg] against the true
attitude — see ``controllers.estimators.bench`` for the truth source. Scenario
and tuning: ``--set experiment.estimators.KEY=V`` (``amplitude_rad``,
``rotor_modulation``, ``skip_s``, ``complementary_time_constant_s``, ``dcm_kp``,
``dcm_ki``); IMU: ``--set experiment.imu.KEY=V`` (any ``ImuParams`` field).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from rig import outputs
from rig.commands import SUMMARIES
from rig.commands._common import add_overwrite_argument, add_rig_arguments, check_steps, load_rig, print_json
from rig.errors import ConfigError, RigError

AXES = ("roll", "pitch", "yaw")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``estimators`` subcommand."""
    parser = subparsers.add_parser("estimators", help=SUMMARIES["estimators"])
    add_rig_arguments(parser)
    parser.add_argument("--seconds", type=float, default=120.0, help="simulated time [s] (default 120)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument("--plot", metavar="PATH.png", help="plot the estimation errors")
    add_overwrite_argument(parser)
    parser.set_defaults(func=handler)


def comparison(args: argparse.Namespace) -> tuple[dict[str, Any], Any, dict[str, np.ndarray]]:
    """Report (plain data), the IMU record and the estimates for the parsed ``args``."""
    from controllers.estimators import compare_estimates
    from controllers.estimators.bench import (EstimatorBenchParams, default_estimators, run_estimators,
                                              simulate_bench_imu)
    from controllers.seeds import load
    from plants import registry
    from plants.sensors import ImuParams
    from rig import schema

    if not 0 < args.seconds < math.inf:
        raise ConfigError("--seconds", f"must be a finite number > 0, got {args.seconds}")
    cfg, _ = load_rig(args)
    if cfg.plant.model != "gimbal":
        raise RigError(f"{args.rig}: plant.model is {cfg.plant.model!r}; rig estimators needs the gimbal bench")
    imu = schema.load(ImuParams, cfg.experiment.get("imu", {}), "experiment.imu", args.rig)
    params = schema.load(EstimatorBenchParams, cfg.experiment.get("estimators", {}), "experiment.estimators", args.rig)
    if params.skip_s >= args.seconds:
        raise RigError(f"--seconds must exceed experiment.estimators.skip_s ({params.skip_s} s)")
    check_steps("--seconds", args.seconds, 1.0 / imu.rate_hz, f"IMU samples at {imu.rate_hz:g} Hz")
    plant = registry.build(cfg.plant)
    record = simulate_bench_imu(plant, imu, params, args.seconds)
    estimators = default_estimators(imu, params, plant.hover_speed_rad_s(), plant.geo.n, args.seconds)
    estimates = run_estimators(record, estimators)
    scores = compare_estimates(record.truth, estimates, skip=int(round(params.skip_s / record.dt)))
    deg = np.degrees(1.0)
    report: dict[str, Any] = {"axes": list(AXES)}
    for name, score in scores.items():
        report[name] = {"variance_deg2": (score.variance * deg**2).tolist(), "max_error_deg": (score.max_abs * deg).tolist(),
                        "mean_error_deg": (score.mean * deg).tolist()}
    report["ratio_complementary_over_kalman"] = (scores["complementary"].variance / scores["kalman"].variance).tolist()
    report["best_per_axis"] = [min(scores, key=lambda n: scores[n].variance[i]) for i in range(3)]
    printed = load("seed002")["estimation"]
    report["seed_002_table_5_5_deg2"] = {"complementary": printed["variance_complementary"],
                                         "kalman": printed["variance_kalman"]}
    report["scenario"] = {"seconds": args.seconds, "samples": int(record.t.size), "imu_rate_hz": imu.rate_hz,
                          "amplitude_rad": params.amplitude_rad, "rotor_speed_rad_s": plant.hover_speed_rad_s(),
                          "skip_s": params.skip_s}
    return report, record, estimates


def _plot(record: Any, estimates: dict[str, np.ndarray], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for i, ax in enumerate(axes):
        for name, est in estimates.items():
            err = (est[:, i] - record.truth[:, i] + np.pi) % (2 * np.pi) - np.pi
            ax.plot(record.t, np.degrees(err), lw=0.7, label=name)
        ax.set_ylabel(f"{AXES[i]} error [deg]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def handler(args: argparse.Namespace) -> int:
    """Run the comparison and print the table or JSON."""
    if args.plot:
        outputs.check(args.plot, "--plot", args.overwrite, outputs.plot_suffixes())
    report, record, estimates = comparison(args)
    if args.plot:
        outputs.write(args.plot, "--plot", args.overwrite, lambda p: _plot(record, estimates, p), outputs.plot_suffixes())
    if args.json:
        print_json(report)
        return 0
    seed = report["seed_002_table_5_5_deg2"]
    print(f"{report['scenario']['samples']} IMU samples at {report['scenario']['imu_rate_hz']:g} Hz, "
          f"rotors at {report['scenario']['rotor_speed_rad_s']:.0f} rad/s")
    print(f"{'estimator':<14}" + "".join(f"{a + ' var':>12}{a + ' max':>11}" for a in AXES) + "   (deg², deg)")
    for name in ("complementary", "dcm", "kalman"):
        row = report[name]
        print(f"{name:<14}" + "".join(f"{v:12.4g}{m:11.3g}" for v, m in zip(row["variance_deg2"], row["max_error_deg"])))
    ratio = report["ratio_complementary_over_kalman"]
    seed_ratio = [c / k for c, k in zip(seed["complementary"], seed["kalman"])]
    print("complementary/kalman variance: " + ", ".join(f"{a} {r:.3g}×" for a, r in zip(AXES, ratio))
          + "  (seed 002 Table 5.5: " + ", ".join(f"{r:.3g}×" for r in seed_ratio) + ")")
    print("best per axis: " + ", ".join(f"{a} {b}" for a, b in zip(AXES, report["best_per_axis"])))
    return 0
