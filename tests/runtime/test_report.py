"""`rig report LOG`: one HTML page per run whose every figure exists, decodes, and loads in headless Chromium."""

from __future__ import annotations

import contextlib
import html.parser
import io
import json
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from PIL import Image

from rig import config, logread, session
from rig.cli import main
from rig.commands.run import build_experiment
from tests.conftest import ROOT, run_cli, run_cli_json

REFERENCE = ROOT / "logs" / "helicopter-sweep.mcap"
GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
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
    assert {"time-histories", "loop-timing", "bode", "static-map"} <= set(result["figures"])
    assert len(page.images) == len(result["figures"]) and set(result["skipped"]) == {"delay", "attitude"}  # no IMU; slow sines: no dead time in the lag range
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


def test_a_delay_experiment_report_draws_the_delay(tmp_path, capsys) -> None:
    result = run_cli_json(capsys, "report", ROOT / "logs" / "gimbal-delay.mcap", "--out", tmp_path / "rep")
    assert "delay" in result["figures"] and (tmp_path / "rep" / "delay.png").stat().st_size > 10_000
