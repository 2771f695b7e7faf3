"""`rig report LOG`: one HTML page per run whose every figure exists, decodes, and loads in headless Chromium."""

from __future__ import annotations

import contextlib
import html.parser
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import weakref
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from identification import delay
from identification.synthlog import write_log
from rig import config, logread, session
from rig.cli import main
from rig.commands.run import build_experiment
from rig.errors import LogError, RigError
from rig.report import write_report
from tests.conftest import ROOT, run_cli, run_cli_json

REFERENCE = ROOT / "logs" / "helicopter-sweep.mcap"
GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
HOLD = ROOT / "logs" / "gimbal-hold.mcap"
CHECK_PAGE = """<!DOCTYPE html><html><body><pre id="out">pending</pre><iframe id="f" src="index.html"></iframe><script>
document.getElementById("f").addEventListener("load", () => {
  const imgs = Array.from(document.getElementById("f").contentDocument.images);
  const broken = imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.getAttribute("src"));
  document.getElementById("out").textContent = "IMAGES " + imgs.length + " BROKEN " + broken.join(",") + " END";
});
</script></body></html>"""


class _Page(html.parser.HTMLParser):
    """The <img> sources, <a> targets and table cells of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[str] = []
        self.links: list[str] = []
        self.cells: list[str] = []
        self._in_cell = False

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "img":
            self.images.append(attrs["src"])
        elif tag == "a":
            self.links.append(attrs["href"])
        self._in_cell = tag == "td"

    def handle_data(self, data):
        if self._in_cell:
            self.cells.append(data)


def _parse(page: Path) -> _Page:
    parser = _Page()
    parser.feed(page.read_text(encoding="utf-8"))
    return parser


@pytest.fixture(scope="module")
def sweep_report(tmp_path_factory) -> tuple[Path, dict]:
    folder = tmp_path_factory.mktemp("report") / "sweep"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["report", str(REFERENCE), "--out", str(folder), "--json"]) == 0
    return folder, json.loads(buf.getvalue())


def test_the_report_holds_the_metrics_and_every_figure_decodes(sweep_report) -> None:
    folder, result = sweep_report
    page = _parse(folder / "index.html")
    assert {"time-histories", "loop-timing", "bode"} <= set(result["figures"])
    # no IMU; slow sines: no dead time in the lag range; one operating point (every window at the sweep's offset): no
    # static map (it drew a cubic through it)
    assert len(page.images) == len(result["figures"]) and set(result["skipped"]) == {"delay", "attitude", "static-map"}
    for src in page.images:
        with Image.open(folder / src) as image:
            image.verify()
            assert image.format == "PNG" and image.size[0] > 400
    svgs = [folder / href for href in page.links if href.endswith(".svg")]
    assert len(svgs) == len(page.images) and all(ET.parse(s).getroot().tag.endswith("svg") for s in svgs)
    metrics = logread.read(REFERENCE).meta("metrics")["metrics"]
    assert "completed_frequencies" in page.cells and str(metrics["completed_frequencies"]) in page.cells
    assert any(c.startswith("start_error_p99_ns") for c in page.cells)


@pytest.mark.skipif(shutil.which("chromium") is None, reason="no chromium binary (Debian: apt-get install chromium)")
def test_the_report_renders_in_headless_chromium_with_every_image(sweep_report, tmp_path) -> None:
    folder, result = sweep_report
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    (copy / "check.html").write_text(CHECK_PAGE)

    def render() -> str:
        dom = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--allow-file-access-from-files",
                              "--virtual-time-budget=10000", "--dump-dom", (copy / "check.html").as_uri()],
                             capture_output=True, text=True, timeout=120).stdout
        return dom[dom.index("IMAGES "):dom.index(" END")]

    assert render() == f"IMAGES {len(result['figures'])} BROKEN "
    (copy / "bode.png").unlink()  # the check sees a missing image
    assert render() == f"IMAGES {len(result['figures'])} BROKEN bode.png"


def test_a_gimbal_report_compares_the_encoders_with_the_imu(tmp_path, capsys) -> None:
    cfg, doc = config.load(GIMBAL_QUAD, ["experiment.hold.duration_s=1.0"])
    out = tmp_path / "hold.mcap"
    session.run(cfg, doc, build_experiment("hold", cfg), "lockstep", str(out))
    result = run_cli_json(capsys, "report", out)
    assert "attitude" in result["figures"] and Path(result["page"]) == tmp_path / "hold-report" / "index.html"
    code, _, err = run_cli(capsys, "report", out)
    assert code == 2 and "already holds a report" in err


def test_the_report_of_a_log_cut_before_its_summary_has_the_timing_from_its_rows(tmp_path, capsys) -> None:
    """``rig info`` recomputed the loop statistics from ``/loop/timing`` when the record was lost; the report said
    "no timing statistics" and left its cycle count empty."""
    cut = tmp_path / "cut.mcap"
    cut.write_bytes((ROOT / "logs" / "helicopter-staircase.mcap").read_bytes()[:50_000])
    log = logread.read(cut)
    assert "timing" not in log.metadata and "summary" not in log.metadata
    rows = log.channel("/loop/timing")
    page = Path(run_cli_json(capsys, "report", cut)["page"])
    cells = _parse(page).cells
    assert "no timing statistics" not in page.read_text(encoding="utf-8")
    assert cells[cells.index("cycles") + 1] == str(rows.rows)
    p99 = float(np.percentile(rows.column("start_error_ns").astype(float), 99))
    assert float(cells[cells.index("start_error_p99_ns") + 1]) == pytest.approx(p99, rel=1e-3)


def test_a_report_over_an_earlier_one_takes_away_the_figures_it_does_not_draw(tmp_path, capsys) -> None:
    """--overwrite replaced the files it drew and left the others: a hold's report over a sweep's kept the sweep's
    bode.png and bode.svg in the folder, which its page does not show."""
    folder = tmp_path / "rep"
    sweep = run_cli_json(capsys, "report", REFERENCE, "--out", folder)
    assert "bode" in sweep["figures"]
    hold = run_cli_json(capsys, "report", HOLD, "--out", folder, "--overwrite")
    assert "bode" not in hold["figures"]
    assert sorted(p.name for p in folder.iterdir()) == sorted(["index.html"] + [f"{n}{s}" for n in hold["figures"] for s in (".png", ".svg")])


def test_the_delay_figure_is_drawn_for_a_flat_broadband_path_alone(tmp_path, capsys) -> None:
    """A PRBS whose elevation is the command 3 samples late (a gain and a delay): the figure, at 30 ms (3 samples at
    100 Hz). It was drawn on the first command → measurement path of any log: 2.00 ms, [2.00, 2.00] ms, of
    a yaw that never moves in the gimbal's delay log; -47 ms on a hold; 160 ms on a delay-free sweep."""
    _prbs_log(tmp_path / "prbs.mcap")
    result = run_cli_json(capsys, "report", tmp_path / "prbs.mcap", "--out", tmp_path / "rep")
    assert "delay" in result["figures"] and (tmp_path / "rep" / "delay.png").stat().st_size > 10_000
    assert "delay of elevation_rad behind motor_V: 30.00 ms" in (tmp_path / "rep" / "index.html").read_text()
    for log in (ROOT / "logs" / "gimbal-delay.mcap", HOLD, REFERENCE):
        result = run_cli_json(capsys, "report", log, "--out", tmp_path / log.stem)
        assert "delay" not in result["figures"] and "delay" in result["skipped"], log


def _prbs_log(path: Path, nan_output: bool = False) -> logread.Log:
    """A 20-s PRBS log (100 Hz) whose elevation is the command 3 samples late, or NaN throughout (values the log lacks)."""
    u = np.repeat(np.random.default_rng(5).choice([-0.5, 0.5], 1000), 2)
    y = np.full_like(u, np.nan) if nan_output else np.roll(u, 3)
    write_log(path, np.arange(len(u)) / 100.0, u, y, experiment={"name": "prbs"}, excitation={"value": u}, rate_hz=100.0)
    return logread.read(path)


def test_a_measurement_of_nan_skips_the_delay_figure_saying_so(tmp_path) -> None:
    """The cross-correlation of an all-NaN elevation gave an estimate (−2.36 ms, a zero-width interval): the figure was
    drawn with it. It is not drawn, and the page says why."""
    _, drawn, skipped = write_report(_prbs_log(tmp_path / "nan.mcap", nan_output=True), tmp_path / "rep")
    assert drawn == ["time-histories"] and "delay" in skipped
    assert skipped["delay"].endswith("no path with coherent broadband excitation (`rig delay LOG` says why, path by path)")


@pytest.mark.parametrize(("params", "row"), [({"gains": {"kp": 2.5}, "n": 3}, "<td>gains.kp</td><td>2.5</td>"),
                                             ("fast", "<td></td><td>fast</td>")], ids=["nested", "not-a-table"])
def test_the_parameters_table_shows_nested_parameters_by_dotted_keys_and_a_hand_edited_value_as_it_is(tmp_path, params, row) -> None:
    """A log's experiment parameters are rows by dotted key; parameters that are no table (a log edited by hand)
    are one row with the value, not a crash of the report."""
    u = np.zeros(200)
    write_log(tmp_path / "p.mcap", np.arange(200) / 100.0, u, u, experiment={"name": "prbs", "params": params},
              excitation={"value": u}, rate_hz=100.0)
    write_report(logread.read(tmp_path / "p.mcap"), tmp_path / "rep")
    page = (tmp_path / "rep" / "index.html").read_text()
    assert row in page


@pytest.mark.parametrize("bug", [ValueError("bug"), KeyError("bug")])
def test_a_bug_under_a_figure_is_a_traceback_not_a_figure_not_drawn(tmp_path, monkeypatch, bug) -> None:
    """The figure loop caught every ValueError and KeyError: a bug inside the cross-correlation read as the reason the
    log could not give the delay figure. Only what the log cannot give (``LogError``, ``IdentificationError``) is."""
    log = _prbs_log(tmp_path / "prbs.mcap")
    assert "delay" in write_report(log, tmp_path / "first")[1]

    def broken(*args, **kwargs):
        raise bug

    monkeypatch.setattr(delay, "_peak_lag", broken)
    with pytest.raises(type(bug), match="bug") as raised:
        write_report(log, tmp_path / "rep")
    assert not isinstance(raised.value, RigError) and not (tmp_path / "rep").exists()


@dataclass
class Spy:
    """The figure files a report saved (its temporaries) and what its last figure, the attitude, raises when drawn."""

    saved: list[Path] = field(default_factory=list)
    failure: BaseException = field(default_factory=KeyboardInterrupt)


@pytest.fixture
def spy(monkeypatch) -> Spy:
    """A ``Spy`` on ``identification.runplots``: every save recorded, the attitude figure failing as the spy says."""
    from identification import runplots

    found = Spy()
    save = runplots.save

    def recording_save(fig, path: Path) -> None:
        save(fig, path)
        found.saved.append(path)

    def failing_attitude(log):
        raise found.failure

    monkeypatch.setattr(runplots, "save", recording_save)
    monkeypatch.setattr(runplots, "attitude_comparison", failing_attitude)
    return found


def test_an_interrupted_report_leaves_nothing_and_a_rerun_writes_it(tmp_path, capsys, spy) -> None:
    """Ctrl-C while the last figure draws: the figures saved before it are gone, and so is the folder it created;
    the rerun that was refused before (its figures already existed) writes the report."""
    folder = tmp_path / "rep"
    code, _, err = run_cli(capsys, "report", HOLD, "--out", folder)
    assert code == 130 and "interrupted" in err
    # 2 figures, PNG and SVG each (the hold's closed loop gives no delay figure: its correlation peak said -47 ms)
    assert len(spy.saved) == 4 and not any(p.exists() for p in spy.saved)
    assert list(tmp_path.iterdir()) == []
    spy.failure = LogError("no attitude today")  # the figure is skipped, as for a log without an IMU
    result = run_cli_json(capsys, "report", HOLD, "--out", folder)
    assert result["figures"] == ["time-histories", "loop-timing"]
    assert sorted(p.name for p in folder.iterdir()) == sorted(["index.html"] + [f"{n}{s}" for n in result["figures"] for s in (".png", ".svg")])


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_a_sigterm_or_sighup_stops_the_report_as_interrupted_and_leaves_nothing(tmp_path, signum) -> None:
    """Only SIGINT was turned into an interruption: ``timeout``'s SIGTERM or a closed terminal's SIGHUP killed the
    report mid-write and left its temporary figure files (``.time-histories.*.tmp.png``) behind."""
    folder = tmp_path / "rep"
    code = f"""
import os, signal, sys
from identification import runplots
def attitude_comparison(log):
    os.kill(os.getpid(), {int(signum)})
    raise AssertionError("ran on after the signal")
runplots.attitude_comparison = attitude_comparison
from rig.cli import main
sys.exit(main(["report", {str(HOLD)!r}, "--out", {str(folder)!r}]))
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 130 and done.stderr.strip().splitlines()[-1] == "rig report: interrupted", done.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_ctrl_c_that_a_library_swallowed_still_stops_the_report(tmp_path, capsys, spy, monkeypatch) -> None:
    """A real SIGINT whose ``KeyboardInterrupt`` lands in a weakref callback, as matplotlib's transforms have: Python
    prints "Exception ignored" and drops it. The report ran on to exit 0 with its files (1 Ctrl-C in ~15 at the
    terminal); now it stops as interrupted and leaves nothing."""
    from identification import runplots

    class Transform:
        pass

    steps: list[str] = []

    def swallowing_attitude(log):
        weakref.finalize(Transform(), lambda: (os.kill(os.getpid(), signal.SIGINT), steps.append("callback ran on")))
        steps.append("figure ran on")  # the interrupt did not come out of the callback
        raise LogError("no attitude today")  # skipped, as for a log without an IMU: the report goes on

    monkeypatch.setattr(runplots, "attitude_comparison", swallowing_attitude)
    code, out, err = run_cli(capsys, "report", HOLD, "--out", tmp_path / "rep")
    assert steps == ["figure ran on"]  # raised in the callback (which stopped), swallowed there
    assert code == 130 and err == "rig report: interrupted\n" and not out  # no "Exception ignored" traceback either
    assert len(spy.saved) == 4 and list(tmp_path.iterdir()) == []


def test_a_failed_report_over_an_earlier_one_leaves_it_as_it_was(tmp_path, capsys, spy) -> None:
    """A report that fails midway with --overwrite into a folder holding an earlier report and a file of the user's:
    every file is as it was (none replaced, none added, no temporary left) and the folder stays."""
    folder = tmp_path / "rep"
    folder.mkdir()
    (folder / "notes.txt").write_text("mine")
    spy.failure = LogError("no attitude")
    run_cli_json(capsys, "report", HOLD, "--out", folder)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    spy.saved.clear()
    spy.failure = RuntimeError("disk on fire")
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_report(logread.read(HOLD), folder, overwrite=True)
    assert len(spy.saved) == 4 and {p.name: p.read_bytes() for p in folder.iterdir()} == before
