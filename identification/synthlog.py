"""Synthetic rig logs for tests and benchmarks: the channels and metadata of a run, from arrays.

Writes what ``rig.session`` writes for the helicopter rig — ``/sensors``,
``/commands``, ``/experiment/<name>`` column blocks and the ``rig``,
``experiment``, ``plant`` and ``run`` metadata — without running the loop, so
a 10-minute 1 kHz record takes seconds to produce.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from experiments.sweep import SweepParams, SweepPlan
from identification.model import TfModel
from identification.validation import simulate
from rig import config
from rig.columns import ColumnChannel
from rig.logfile import LogWriter
from rig.session import BLOCKS_PER_SECOND, MIN_BLOCK_ROWS, field_name

ROOT = Path(__file__).resolve().parents[1]
HELICOPTER = ROOT / "rigs" / "helicopter.toml"
TIME_FIELD = {"t_ns": ("integer", "scheduled cycle time [ns since run start]")}


def write_log(path: Path, t: np.ndarray, u: np.ndarray, y: np.ndarray, *, experiment: dict[str, Any], excitation: dict[str, np.ndarray], rate_hz: float) -> None:
    """A helicopter-rig log: command ``u`` [V] on ``motor``, ``y`` [rad] on ``elevation`` at times ``t`` [s].

    ``experiment`` is the experiment metadata (``name``, ``params``, ...);
    ``excitation`` its per-cycle columns (without ``t_ns``).
    """
    _, document = config.load(HELICOPTER, [f"rate_hz={rate_hz}"])
    rows = max(MIN_BLOCK_ROWS, round(rate_hz / BLOCKS_PER_SECOND))
    t_ns = np.round(np.asarray(t) * 1e9).astype(np.int64)
    with LogWriter(path) as log:
        log.metadata("rig", {"source": str(HELICOPTER), "name": document["name"], "document": document})
        log.metadata("experiment", experiment)
        log.metadata("plant", {"model": "synthetic"})
        log.metadata("run", {"backend": "synthetic", "rate_hz": rate_hz})
        sensors = {field_name(n, "rad"): ("number", f"{n} [rad]") for n in ("elevation", "pitch", "travel")}
        channels = {
            "/sensors": (ColumnChannel(log, "/sensors", "rig.Sensors", TIME_FIELD | {"t_rx_ns": ("integer", "receive time [ns]")} | sensors, rows),
                         {"t_rx_ns": t_ns, "elevation_rad": y, "pitch_rad": np.zeros_like(y), "travel_rad": np.zeros_like(y)}),
            "/commands": (ColumnChannel(log, "/commands", "rig.Commands", TIME_FIELD | {"motor_V": ("number", "motor [V]"), "motor_V_requested": ("number", "motor [V]"), "saturated": ("boolean", "clamped")}, rows),
                          {"motor_V": u, "motor_V_requested": u, "saturated": np.zeros(len(u), dtype=bool)}),
            "/experiment": (ColumnChannel(log, f"/experiment/{experiment['name']}", "rig.Excitation", TIME_FIELD | {k: ("number" if v.dtype.kind == "f" else "integer" if v.dtype.kind == "i" else "string", k) for k, v in excitation.items()}, rows),
                            excitation),
        }
        lists = [(channel, {"t_ns": t_ns.tolist()} | {name: np.asarray(col).tolist() for name, col in columns.items()}) for channel, columns in channels.values()]
        for k in range(len(t_ns)):
            for channel, columns in lists:
                channel.add({name: col[k] for name, col in columns.items()})
            if k % rows == rows - 1:
                log.flush()
        for channel, _ in lists:
            channel.flush()
        log.flush()

def sweep_log(path: Path, model: TfModel, freq_hz: list[float], *, rate_hz: float, amplitude: float, settle_s: float, periods: int, noise_std: float, seed: int = 0) -> SweepPlan:
    """A stepped-sine sweep log of ``model`` (input held per cycle, output read before the cycle's command), as ``rig run sweep`` plans it."""
    params = SweepParams(freq_hz=freq_hz, amplitude=amplitude, offset=0.0, settle_s=settle_s, periods=periods, approach_s=1.0)
    plan = SweepPlan.build(params, None)
    t = np.arange(int(np.ceil(plan.duration_s * rate_hz))) / rate_hz
    values = [plan.value(tk) for tk in t]
    u = np.array([v[0] for v in values])
    y = simulate(model, u, 1.0 / rate_hz) + np.random.default_rng(seed).normal(0.0, noise_std, len(t))
    excitation = {"value": u, "segment": np.array([v[1] for v in values]), "index": np.array([v[2] for v in values]), "freq_hz": np.array([v[3] for v in values])}
    write_log(path, t, u, y, experiment={"name": "sweep", **plan.describe()}, excitation=excitation, rate_hz=rate_hz)
    return plan
