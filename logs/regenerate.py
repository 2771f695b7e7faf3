"""Regenerate the reference logs in logs/ — deliberately, never from a test.

    .venv/bin/python logs/regenerate.py [NAME ...]      (or: make logs)

Every log is written by the project's own runtime (``rig run … --backend
lockstep``), so the logs follow whatever the log format is today; run this
after a change to the log format or to an experiment, then check the diff of
``rig replay-ci`` (``logs/*.expect.toml`` hold what each replay must give).
The "bench-like" variants add what a bench has and the nominal model lacks:
measurement noise, coarser encoders, a transport delay, a plant that differs
from the nominal one. Runs are short and rates low: a few MB in all.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HELI, GIMBAL = "rigs/helicopter.toml", "rigs/gimbal-quad.toml"
SHORT_SWEEP = ["rate_hz=10", "experiment.freq_hz=[0.06, 0.085, 0.12]", "experiment.periods=2"]

#: name → (experiment, rig, --set assignments, what it is)
LOGS: dict[str, tuple[str, str, list[str], str]] = {
    "helicopter-sweep": ("sweep", HELI, ["rate_hz=10", "plant.noise_std=0.001", "plant.seed=3"],
                         "stepped-sine sweep of seed 003's range-1 model (6.16), 6 frequencies, 1 mrad noise"),
    "helicopter-staircase": ("staircase", HELI, ["rate_hz=20", "experiment.levels=[0.2, 0.3]", "experiment.window_s=2.0",
                                                 "experiment.tolerance=0.01", "experiment.timeout_s=40", "experiment.approach_s=1.0"],
                             "two staircase levels (seed 003 Table 6.1 range), short windows"),
    "helicopter-landing": ("landing", HELI, ["rate_hz=50", "experiment.target_rad=0.3", "experiment.t_final_s=10.0",
                                             "experiment.settle_s=2.0", "experiment.fit_half_window_s=1.0"],
                           "right-inversion landing (seed 003 ch. 8) to 0.3 rad in 10 s"),
    "gimbal-hold": ("hold", GIMBAL, ["experiment.duration_s=2.0"], "PID attitude hold at level, 2 s at 500 Hz"),
    "gimbal-delay": ("delay", GIMBAL, ["experiment.steps=2", "experiment.prbs_order=6", "experiment.prbs_periods=1",
                                       "experiment.approach_s=0.5", "experiment.settle_s=0.5"],
                     "motor1+2 → pitch delay experiment (steps and PRBS), shortened"),
    "gimbal-disturbance": ("disturbance", GIMBAL, ["experiment.load_at_s=1.0", "plant.disturbances.load.attach_s=1.0",
                                                   "plant.disturbances.load.mass_kg=0.02", "experiment.hold.duration_s=3.0",
                                                   "experiment.residual_window_s=1.0"],
                           "hold with a 20-g load attached at 1 s (seed 002 ch. 5), 3 s"),
    # bench-like variants
    "helicopter-sweep-bench": ("sweep", HELI, [*SHORT_SWEEP, "plant.noise_std=0.002", "plant.seed=5",
                                               "channels.elevation.counts_per_rev=512", "plant.delay_s=0.05"],
                               "short sweep with 2 mrad noise, 512-count encoder, 50 ms delay"),
    "helicopter-sweep-mismatched": ("sweep", HELI, [*SHORT_SWEEP, "plant.model=linear", "plant.num=[0.18]",
                                                    "plant.den=[1.0, 0.08, 0.32]"],
                                    "short sweep of a plant unlike the nominal (6.16)–(6.21): 0.18 / (s² + 0.08 s + 0.32)"),
    "gimbal-hold-bench": ("hold", GIMBAL, ["experiment.duration_s=2.0", "plant.noise_std=0.001", "plant.seed=4",
                                           "channels.pitch.counts_per_rev=1024", "plant.delay_s=0.004"],
                          "hold with 1 mrad noise, a 1024-count pitch encoder and a 4 ms delay"),
}


def command(name: str) -> list[str]:
    """The ``rig run`` argv that writes ``logs/NAME.mcap``."""
    experiment, rig, assignments, _ = LOGS[name]
    argv = [sys.executable, "-m", "rig.cli", "run", experiment, "--rig", rig, "--backend", "lockstep",
            "--out", f"logs/{name}.mcap", "--overwrite"]
    for assignment in assignments:
        argv += ["--set", assignment]
    return argv


def main(names: list[str]) -> int:
    """Regenerate ``names`` (all if empty), saying what each is."""
    for name in names or list(LOGS):
        argv = command(name)
        print(f"regenerating logs/{name}.mcap ({LOGS[name][3]}):\n  {' '.join(argv[1:])}", flush=True)
        result = subprocess.run(argv, cwd=ROOT, stdout=subprocess.DEVNULL)
        if result.returncode != 0:
            print(f"  failed (exit {result.returncode})", file=sys.stderr)
            return result.returncode
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
