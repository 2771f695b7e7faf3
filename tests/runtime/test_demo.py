"""`rig demo` (what `make demo` runs) writes the log, the plot and the points, and says where."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from rig import logread
from tests.conftest import run_cli


def test_demo_writes_log_plot_and_points(tmp_path, capsys) -> None:
    # A short plan so the test stays quick; `make demo` runs the rig file's full sweep.
    code, out, err = run_cli(
        capsys, "demo", "--out", tmp_path,
        "--set", "rate_hz=10", "--set", "experiment.freq_hz=[0.07, 0.085, 0.1]", "--set", "experiment.settle_s=150",
    )
    assert code == 0, err
    log, plot, points = tmp_path / "demo-sweep.mcap", tmp_path / "demo-bode.png", tmp_path / "demo-bode.json"
    for path in (log, plot, points):
        assert f"{path}" in out
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    frf = json.loads(points.read_text())["frf"]
    assert frf["freq_hz"] == [0.07, 0.085, 0.1]
    # Range 1 (6.16) near its resonance: |G(j2π·0.085)| = 0.1613/|0.289 − ω² + j0.061824ω| = 13.72 dB.
    assert abs(frf["mag_db"][1] - 13.72) < 0.2
    assert logread.read(log).finalized


def test_demo_refuses_to_replace_an_earlier_demo_before_running(tmp_path, capsys) -> None:
    plot = tmp_path / "demo-bode.png"
    plot.write_bytes(b"earlier")
    code, out, err = run_cli(capsys, "demo", "--out", tmp_path)
    assert code == 2 and out == ""
    assert err.strip() == f"rig demo: error: --out {plot}: already exists (give --overwrite to replace it)"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo-bode.png"] and plot.read_bytes() == b"earlier"
    code, _, err = run_cli(capsys, "demo", "--out", tmp_path / "no" / "such")
    assert code == 2 and "does not exist (it is not created for you)" in err and not (tmp_path / "no").exists()


def test_the_next_steps_name_the_rig_the_shell_would_run(monkeypatch, tmp_path) -> None:
    """``make demo`` installs into .venv, not onto PATH: the hint says ``.venv/bin/rig`` then (``rig`` once it is on PATH)."""
    from rig.commands.demo import invocation

    script = Path(sys.executable).parent / "rig"
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PATH", str(tmp_path))
    assert invocation() == os.path.relpath(script)
    monkeypatch.setenv("PATH", str(script.parent))
    assert invocation() == "rig"
