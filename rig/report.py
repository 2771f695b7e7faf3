"""One HTML page per run, from its log alone: the page a student attaches to a lab report.

``write_report(log, folder)`` writes ``folder/index.html`` and its figures
(PNG shown, SVG linked; ``identification.runplots``): rig and experiment,
parameters, metrics, time histories, the loop-timing histogram and
statistics, health (device counters, warning and error events), and where
the log allows it the Bode plot with the fitted model (a sweep), the static
map with its fit (a log of plateaus), the delay by cross-correlation and the
encoder-vs-IMU attitude comparison. A figure the log cannot give is listed
with the reason instead. The page is self-contained: plain HTML and CSS, no
script, relative image paths.
"""

from __future__ import annotations

import html
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from identification import runplots
from rig import logmeta, logread, outputs
from rig.errors import IdentificationError, LogError, OutputError
from rig.logread import Log

STYLE = """body{font-family:sans-serif;max-width:60rem;margin:2rem auto;padding:0 1rem;color:#222}
table{border-collapse:collapse;margin:.5rem 0 1rem}td,th{border:1px solid #bbb;padding:.2rem .5rem;text-align:left;font-size:.9rem}
th{background:#eee}figure{margin:1rem 0}img{max-width:100%;border:1px solid #ddd}figcaption{font-size:.85rem;color:#555}
.warning{color:#a60}.error{color:#b00}code{font-size:.85rem}"""


def _esc(value: Any) -> str:
    return html.escape(value if isinstance(value, str) else json.dumps(value, ensure_ascii=False))


def _table(rows: list[tuple[Any, ...]], header: tuple[str, ...]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_esc(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _figures(log: Log) -> list[tuple[str, Callable[[], tuple[Any, str]]]]:
    """(name, draw) per figure; ``draw`` returns (figure, caption) or raises saying why the log cannot give it."""
    from identification import plot
    from identification.delaylog import is_delay_log
    from identification.logid import delay_report, identify_sweep, time_domain_label
    from identification.logsignals import signals
    from identification.mapfit import fit_map, map_plot, points_from_logs

    def bode() -> tuple[Any, str]:
        ident = identify_sweep(log)
        label = f"fit {ident.fit.n_zeros}/{ident.fit.n_poles}, {time_domain_label(ident.fit_percent, ident.unstable_poles)}"
        fig = plot.bode_plot(ident.frf_plant, ident.fit, title=f"{ident.record.input_field} → {ident.record.output_field}", labels=[label])
        return fig, f"Bode plot of the plant (hold divided out), points shaded by coherence, with the fitted model: {label}"

    def static_map() -> tuple[Any, str]:
        points = points_from_logs([log])
        report, fits = fit_map(points)
        return map_plot(points, fits, report), f"static map: {len(points.u)} steady states with the fitted curves and their residuals"

    def delay() -> tuple[Any, str]:
        # the path `rig delay` gives a cross-correlation lag for (broadband, coherent, a flat gain): on any other, the
        # correlation peak is not the dead time (a hold's gave -47 ms; a delay-free sweep's 160 ms)
        if is_delay_log(log):  # its own estimators, per path, are its metrics (above), not a broadband correlation
            raise LogError(f"{log.path}: a `rig run delay` log: its delays are the run's metrics (`rig delay LOG` recomputes them)")
        try:
            found = delay_report(log)["paths"]
        except LogError:  # its reasons, path by path, are `rig delay`'s to list
            raise LogError(f"{log.path}: no path with coherent broadband excitation (`rig delay LOG` says why, path by path)") from None
        lagged = [p for p in found if any(e["method"] == "xcorr" for e in p["estimates"])]
        if not lagged:
            raise LogError(f"{log.path}: no broadband path whose gain is flat: a cross-correlation lag would not be its delay "
                           "(`rig delay LOG` fits one)")
        u, y = lagged[0]["input"], lagged[0]["output"]
        fig, est = runplots.delay_plot(signals(log, u, y))
        return fig, f"delay of {y} behind {u}: {est.delay_s * 1e3:.2f} ms, {est.confidence:.0%} interval [{est.ci_s[0] * 1e3:.2f}, {est.ci_s[1] * 1e3:.2f}] ms"

    return [
        ("time-histories", lambda: (runplots.time_histories(log), "measurements, commands and the experiment's record against run time")),
        ("loop-timing", lambda: (runplots.timing_histogram(log), "start error and compute time per cycle")),
        ("bode", bode),
        ("static-map", static_map),
        ("delay", delay),
        ("attitude", lambda: (runplots.attitude_comparison(log), "roll and pitch from the encoders and from the IMU's accelerometer tilt")),
    ]


def _section(title: str, body: str) -> str:
    return f"<h2>{html.escape(title)}</h2>\n{body}\n"


def write_report(log: Log, folder: Path, overwrite: bool = False) -> tuple[Path, list[str], dict[str, str]]:
    """Write ``folder/index.html`` and its figures; returns (page, figures drawn, figures skipped with the reason).

    ``folder`` is created if missing (``rig.outputs.folder``: its parent must exist). Before anything is drawn, every
    file the report may write is checked (``rig.outputs.check``, option ``--out``): without ``overwrite`` an existing
    one is refused (``OutputError``), whether or not this log draws that figure. The files are one ``rig.outputs.Batch``:
    a report that fails or is interrupted leaves none of them (nor a folder it created), and an existing report as it was.
    """
    with outputs.folder(folder, "--out"), outputs.Batch("--out", overwrite) as batch:
        return _write(log, folder, batch)


def _write(log: Log, folder: Path, batch: outputs.Batch) -> tuple[Path, list[str], dict[str, str]]:
    """``write_report``'s work, every file written through ``batch``."""
    page = folder / "index.html"
    candidates = _figures(log)
    if page.exists() and not batch.overwrite:
        raise OutputError("--out", folder, "already holds a report (give --overwrite to replace it)")
    for path in [page, *(folder / f"{name}{suffix}" for name, _ in candidates for suffix in runplots.FORMATS)]:
        outputs.check(path, "--out", batch.overwrite)
    drawn, skipped, figures = [], {}, []
    for name, draw in candidates:
        try:
            fig, caption = draw()
        except (LogError, IdentificationError) as exc:  # what the log cannot give; any other error is a bug: a traceback
            skipped[name] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            for suffix in runplots.FORMATS:  # an earlier report's (--overwrite) would sit beside a page without it
                batch.withdraw(folder / f"{name}{suffix}")
            continue
        png, svg = (batch.write(folder / f"{name}{suffix}", lambda p: runplots.save(fig, p)) for suffix in runplots.FORMATS)
        drawn.append(name)
        figures.append(f'<figure><img src="{png.name}" alt="{html.escape(name)}"><figcaption>{html.escape(caption)} '
                       f'(<a href="{svg.name}">SVG</a>)</figcaption></figure>')
    meta = log.metadata
    rig, experiment, run = meta.get("rig", {}), meta.get("experiment", {}), meta.get("run", {})
    summary, timing = meta.get("summary", {}), logread.loop_timing(log) or {}
    title = f"{experiment.get('name', 'run')} on {rig.get('name', '?')}"
    parts = [f"<h1>{html.escape(title)}</h1>",
             _table([("log", log.path), ("backend", run.get("backend", "")), ("started (UTC)", run.get("started_utc", "")),
                     ("loop rate [Hz]", run.get("rate_hz", "")), ("stop", f"{summary.get('stop_reason', '?')} {summary.get('stop_detail', '')}".strip()),
                     ("cycles", summary.get("cycles", timing.get("cycles", ""))), ("rig file", rig.get("source", "")), ("log format version", log.version),
                     ("damage", log.damage or "none")], ("", ""))]
    parts.append(_section("Parameters", _table(logmeta.dotted_rows(experiment.get("params", {})), ("parameter", "value"))))
    metrics = (meta.get("metrics") or {}).get("metrics", {})
    parts.append(_section("Metrics", _table(logmeta.dotted_rows(metrics), ("metric", "value")) if metrics else "<p>none recorded</p>"))
    parts.append(_section("Figures", "\n".join(figures) + ("".join(f"<p>{html.escape(n)}: not drawn ({html.escape(r)})</p>" for n, r in skipped.items()))))
    timing_rows = [(k, v) for k, v in timing.items() if not isinstance(v, (dict, list))]
    parts.append(_section("Loop timing", _table(timing_rows, ("statistic", "value")) if timing_rows else "<p>no timing statistics</p>"))
    problems: list[str] = []
    health = logmeta.shown_table(log, "summary", "device_stats", problems, of_tables=True)
    rows = [(device, k, v) for device, stats in health.items() for k, v in logmeta.dotted_rows(stats) if v not in (0, None, {}, [])]
    rows += [("", "not shown", problem) for problem in problems]
    events = []
    if "/events" in log.channels:
        events = [(f"{r['t_ns'] * 1e-9:.3f}", r["level"], r["kind"], r["message"]) for _, r in log.channel("/events").messages
                  if r["level"] in ("warning", "error")]
    parts.append(_section("Health", _table(rows, ("device", "counter", "value")) +
                          (_table(events, ("t [s]", "level", "kind", "message")) if events else "<p>no warning or error events</p>")))
    text = (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
            f"<style>{STYLE}</style></head><body>\n" + "\n".join(parts) + "</body></html>\n")
    batch.write(page, lambda p: p.write_text(text, encoding="utf-8"))
    return page, drawn, skipped
