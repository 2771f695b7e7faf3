"""Static maps of logs or tables, as plain data: steady-state points → sinusoid and polynomial fits with residuals.

Points come from rig logs (``plateaus``: constant-command plateaus, and the
record windows of sweep logs, averaged; a staircase log's own settled levels,
``staircase_log``) or from a TOML table of steady states
(seed 003's Table 5.1 in ``identification/data/seed003.toml``). The fits are
seed 003's ``a sin(b x + c)`` (5.25) and polynomials; by default the input is
fitted as a function of the output, the seed's ``v̄ = f(θ̄)``.
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from identification.plateaus import Plateau, constant_plateaus, window_means
from identification.seeddata import seed003
from identification.staircase_log import recorded_levels, staircase_plateaus
from identification.staticmap import CurveFit, fit_polynomial, fit_sinusoid
from identification.logsignals import paths, signals
from identification.sweep_log import is_sweep_log, sweep_record
from rig.errors import IdentificationError, LogError
from rig.logread import Log

DISTINCT = 1e-9  # commands closer than this (relative) are one operating point


@dataclass(frozen=True)
class MapPoints:
    """Steady states: ``u`` (input) and ``y`` (output) arrays named ``input``/``output``, and where each came from.

    ``excluded`` lists what was recorded but is no steady state (a staircase level that timed out).
    """

    u: np.ndarray
    y: np.ndarray
    input: str
    output: str
    origin: tuple[dict[str, Any], ...]
    excluded: tuple[dict[str, Any], ...] = ()


def _output_varies(log: Log, ufield: str, yfield: str) -> bool:
    return bool(np.ptp(signals(log, ufield, yfield).y) > 0)


def log_plateaus(log: Log, *, input: str | None = None, output: str | None = None, min_duration_s: float | None = None,
                 tail_fraction: float = 0.5) -> tuple[list[Plateau], str, str, list[dict[str, Any]]]:
    """Steady states of one log, the ``(input, output)`` fields used, and the recorded levels that are none.

    A staircase log gives its own settled levels (its unsettled ones are
    returned apart), also when ``input``/``output`` name its own path.
    Otherwise the path is the sweep's for a sweep log, else the one named, else
    the only command → measurement pair whose measurement moves. Plateaus of
    constant command last at least ``min_duration_s`` [s] (default 20 samples);
    a sweep's complete record windows are added as points.
    """
    named = input is not None or output is not None
    levels = recorded_levels(log)
    if levels is not None:
        staircase = staircase_plateaus(log, levels)
        if not named or _path_of(log, input, output) == staircase[1:3]:  # not its timed-out levels as plateaus
            return staircase
    sweep = is_sweep_log(log) and not named
    if sweep:
        record = sweep_record(log)
        ufield, yfield = record.input_field, record.output_field
    else:
        ufield, yfield = _path_of(log, input, output)
    sig = signals(log, ufield, yfield)
    min_s = 20 / sig.sample_rate_hz if min_duration_s is None else min_duration_s
    found = constant_plateaus(sig.t, sig.u, sig.y, min_duration_s=min_s, tail_fraction=tail_fraction)
    if sweep:
        found += window_means(record.t, record.u, record.y, record.complete_windows())
    return found, ufield, yfield, []


def distinct_commands(points: MapPoints) -> int:
    """Operating points among ``points``: commands apart by more than the spread of either (a sweep window's command
    swings by its amplitude about its offset, and its mean lands within 2e-5 V of it) and by more than ``DISTINCT``
    of the largest |command| (at least 1 unit)."""
    if not len(points.u):
        return 0
    order = np.argsort(points.u)
    u = points.u[order]
    spread = np.array([points.origin[i].get("u_std", 0.0) for i in order])
    floor = DISTINCT * max(1.0, float(np.max(np.abs(u))))
    return 1 + int(np.count_nonzero(np.diff(u) > np.maximum(np.maximum(spread[1:], spread[:-1]), floor)))


def _path_of(log: Log, input: str | None, output: str | None) -> tuple[str, str]:
    """The one command → measurement path of ``log`` that ``input``/``output`` leave whose measurement moves."""
    candidates = [p for p in paths(log, input, output) if _output_varies(log, *p)]
    if len(candidates) != 1:
        names = ", ".join(f"{u} → {y}" for u, y in candidates) or "none whose measurement moves"
        raise LogError(f"{log.path}: pick the path with rig staticmap's --input/--output (candidates: {names})")
    return candidates[0]


def points_from_logs(logs: Sequence[Log], **options: Any) -> MapPoints:
    """Steady states of several logs of the same path (options as ``log_plateaus``)."""
    found: list[tuple[str, Plateau]] = []
    excluded: list[dict[str, Any]] = []
    names: tuple[str, str] | None = None
    seen: set[Path] = set()
    for log in logs:
        if Path(log.path).resolve() in seen:  # its steady states counted twice: every standard error shrank by √2
            raise LogError(f"{log.path}: given twice: its steady states would count as independent data")
        seen.add(Path(log.path).resolve())
        plateaus, ufield, yfield, unsettled = log_plateaus(log, **options)
        excluded += [{"log": str(log.path), **e} for e in unsettled]
        if names is not None and names != (ufield, yfield):
            raise LogError(f"{log.path}: path {ufield} → {yfield} differs from the other logs' {names[0]} → {names[1]}")
        names = (ufield, yfield)
        found += [(str(log.path), p) for p in plateaus]
    if not found or names is None:
        raise LogError(f"{', '.join(str(log.path) for log in logs)}: no steady state found: no plateau of constant command "
                       "long enough and no complete sweep window")
    origin = tuple({"log": path, "source": p.source, "t_start_s": p.t_start_s, "t_stop_s": p.t_stop_s, "samples": p.samples, "u_std": p.u_std, "y_std": p.y_std}
                   | ({"settle_time_s": p.settle_time_s} if p.settle_time_s is not None else {}) for path, p in found)
    return MapPoints(np.array([p.u for _, p in found]), np.array([p.y for _, p in found]), names[0], names[1], origin, tuple(excluded))


def points_from_table(spec: str, columns: tuple[str, str] | None = None) -> MapPoints:
    """Steady states from a TOML table: ``NAME`` in seed 003's data (e.g. ``table_5_1``) or ``PATH.toml:NAME``.

    ``columns`` are the (input, output) keys; default the table's first and
    last arrays (``v``, ``theta`` for Table 5.1).
    """
    path, sep, name = spec.rpartition(":")
    if sep and path.endswith(".toml"):
        try:
            document = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise LogError(f"--table {spec}: cannot read {path} ({exc})") from None
    else:
        document, name = seed003(), spec
    table = document.get(name)
    if not isinstance(table, dict):
        tables = ", ".join(k for k, v in document.items() if isinstance(v, dict))
        raise LogError(f"--table {spec}: no table {name!r} (tables: {tables})")
    arrays = [k for k, v in table.items() if isinstance(v, list)]
    keys = columns or ((arrays[0], arrays[-1]) if len(arrays) >= 2 else None)
    if keys is None or any(k not in arrays for k in keys):
        raise LogError(f"--table {spec}: needs two array columns (has: {', '.join(arrays) or 'none'}; asked: {keys})")
    u, y = (np.asarray(table[k], dtype=float) for k in keys)
    if u.shape != y.shape:
        raise LogError(f"--table {spec}: columns {keys[0]} and {keys[1]} differ in length ({len(u)} vs {len(y)})")
    return MapPoints(u, y, keys[0], keys[1], tuple({"table": spec} for _ in u))


def _fit_entry(fit: CurveFit, degree: int | None) -> dict[str, Any]:
    entry = {"form": fit.form, "coef": list(fit.coef), "coef_std": list(fit.coef_std), "rmse": fit.rmse, "r_squared": fit.r_squared, "residuals": fit.residuals.tolist()}
    return entry | ({"degree": degree} if degree is not None else {})


def fit_map(points: MapPoints, *, x: str = "output", degrees: Sequence[int] = (1, 3)) -> tuple[dict[str, Any], list[CurveFit]]:
    """Fit the sinusoid and each polynomial degree; ``x`` names the independent variable ("output" or "input").

    Returns the report (points, fits with coefficients, standard errors,
    residuals, RMSE, R²) and the fits. Forms with more parameters than
    points are listed under ``skipped``.
    """
    if x not in ("output", "input"):
        raise ValueError(f"x must be 'output' or 'input', got {x!r}")
    xs, ys = (points.y, points.u) if x == "output" else (points.u, points.y)
    xname, yname = (points.output, points.input) if x == "output" else (points.input, points.output)
    attempts = [("sinusoid", None, 3, lambda: fit_sinusoid(xs, ys))] + [
        ("polynomial", d, d + 1, lambda d=d: fit_polynomial(xs, ys, d)) for d in degrees]
    operating_points = distinct_commands(points)
    entries, fits, skipped = [], [], []
    for form, degree, n_par, run in attempts:
        try:
            fit = run()
            if operating_points < n_par:  # a sweep's windows all at its one offset: a cubic through one point, R² 0.9997
                raise IdentificationError(f"{operating_points} operating point{'s' if operating_points != 1 else ''} (distinct "
                                          f"{points.input}) for {n_par} parameters: a map needs as many distinct commands as parameters")
        except IdentificationError as exc:  # what these points cannot give; any other error is a bug: a traceback
            skipped.append({"form": form, "degree": degree, "reason": str(exc)})
            continue
        fits.append(fit)
        entries.append(_fit_entry(fit, degree))
    if not fits:
        sources = sorted({o["log"] for o in points.origin if "log" in o})
        raise LogError(f"{', '.join(sources) + ': ' if sources else ''}{len(xs)} steady states: too few for any fit "
                       f"({'; '.join(s['reason'] for s in skipped)})")
    report = {
        "input": points.input,
        "output": points.output,
        "x": xname,
        "y": yname,
        "points": [{"u": float(u), "y": float(v), **o} for u, v, o in zip(points.u, points.y, points.origin)],
        "fits": entries,
        "skipped": skipped,
        "excluded": list(points.excluded),
    }
    return report, fits


def map_plot(points: MapPoints, fits: list[CurveFit], report: dict[str, Any], path: str | Path | None = None, *, title: str = ""):
    """Steady states with the fitted curves, and the residuals below; returns the ``Figure``, saved to ``path`` if given (format from the suffix)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    xs, ys = (points.y, points.u) if report["x"] == points.output else (points.u, points.y)
    fig = Figure(figsize=(7, 6), constrained_layout=True)
    FigureCanvasAgg(fig)
    ax, ax_res = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax.plot(xs, ys, "o", color="k", label="steady states")
    grid = np.linspace(xs.min(), xs.max(), 300)
    order = np.argsort(xs)
    for fit, entry in zip(fits, report["fits"]):
        label = f"{fit.form}" + (f" deg {entry['degree']}" if "degree" in entry else "") + f", RMSE {fit.rmse:.3g}"
        (line,) = ax.plot(grid, fit(grid), label=label)
        ax_res.plot(xs[order], fit.residuals[order], "o-", color=line.get_color(), ms=3)
    ax.set_ylabel(report["y"])
    ax.legend(fontsize="small")
    ax.grid(True, alpha=0.3)
    ax_res.axhline(0, color="k", lw=0.5)
    ax_res.set_ylabel("residual")
    ax_res.set_xlabel(report["x"])
    ax_res.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    if path is not None:
        fig.savefig(str(path))
    return fig
