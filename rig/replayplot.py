"""Plot of a replay: measured (logged) against replayed, one panel per channel compared."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from drivers.device import ChannelSpec
from rig.replaydevices import logged_specs
from rig.session import field_name

MAX_PANELS = 12  # a gimbal log has 15 sensor channels; the first dozen varying ones are drawn


def _panels(report: dict[str, Any], source: Any) -> tuple[str, list[ChannelSpec]]:
    specs = logged_specs(source)
    if report["mode"] == "controller":
        return "/commands", [s for s in specs if s.direction == "command"][:MAX_PANELS]
    varying = {c["name"] for c in report["channels"] if c["fit_percent"] is not None}
    return "/sensors", [s for s in specs if s.name in varying][:MAX_PANELS]


def plot(report: dict[str, Any], source: Any, replayed: Any, path: str | Path) -> None:
    """Save the figure to ``path`` (format from its suffix; Agg canvas, no display needed)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    topic, specs = _panels(report, source)
    fig = Figure(figsize=(8, 1.8 * max(1, len(specs)) + 0.6), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(max(1, len(specs)), 1, sharex=True))
    fits = {c["name"]: c["fit_percent"] for c in report.get("channels", [])}
    for ax, spec in zip(axes, specs):
        fname = field_name(spec.name, spec.unit)
        for log, label, style in ((source, "logged", "-"), (replayed, "replayed", "--")):
            channel = log.channel(topic)
            ax.plot(channel.column("t_ns") * 1e-9, channel.column(fname).astype(float), style, lw=1, label=label)
        fit = fits.get(spec.name)
        ax.set_ylabel(f"{spec.name} [{spec.unit}]")
        ax.set_title(spec.name + (f": fit {fit:.2f} %" if fit is not None else ""), fontsize=9, loc="left")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{report['mode']} replay of {Path(report['source']).name} (plant: {report['plant']})", fontsize=10)
    fig.savefig(path)
