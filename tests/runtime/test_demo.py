"""`rig demo` (what `make demo` runs) writes the log, the plot and the points, and says where; all or none."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig import logread
from rig.commands import identify
from rig.errors import LogError
from tests.conftest import ROOT, run_cli

# A short plan so the tests stay quick (`make demo` runs the rig file's full sweep): three frequencies, or one, too
# few for the three parameters of the 0/2 model, so the identification fails after the sweep has written its log.
SHORT = ("--set", "rate_hz=10", "--set", "experiment.settle_s=150")
THREE = (*SHORT, "--set", "experiment.freq_hz=[0.07, 0.085, 0.1]")
ONE = (*SHORT, "--set", "experiment.freq_hz=[0.085]")


def files(folder: Path) -> dict[str, bytes]:
    """Every file in ``folder`` (hidden ones included) by name, with its content."""
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def test_demo_writes_log_plot_and_points(tmp_path, capsys) -> None:
    code, out, err = run_cli(capsys, "demo", "--out", tmp_path, *THREE)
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


def test_a_demo_whose_identification_fails_leaves_nothing_and_keeps_an_earlier_demo(tmp_path, capsys) -> None:
    """The identification of a one-frequency sweep fails after its log is written: the log goes too (and the folder
    the demo made), so the rerun needs no --overwrite; over an earlier demo with --overwrite, every file of it stays."""
    folder = tmp_path / "demo"
    code, _, err = run_cli(capsys, "demo", "--out", folder, *ONE)
    assert code == 2 and "too few for 3 parameters" in err
    assert f"{folder / 'demo-sweep.mcap'} (not kept): " in err and ".tmp" not in err  # not the temporary it read
    assert list(tmp_path.iterdir()) == []
    code, _, err = run_cli(capsys, "demo", "--out", folder, *THREE)
    assert code == 0, err
    before = files(folder)
    code, _, err = run_cli(capsys, "demo", "--out", folder, "--overwrite", *ONE)
    assert code == 2 and "too few for 3 parameters" in err
    assert files(folder) == before and sorted(before) == ["demo-bode.json", "demo-bode.png", "demo-sweep.mcap"]


def test_ctrl_c_during_the_sweep_leaves_nothing(tmp_path) -> None:
    """Ctrl-C to a real ``rig demo`` process group once its sweep has logged rows: the run stops (exit 130), and its
    finalized log goes with the folder the demo made."""
    folder = tmp_path / "demo"
    process = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", "demo", "--out", str(folder), *THREE, "--set", "rate_hz=100",
         "--set", "experiment.settle_s=3600"],  # these two --set come later, so they win: 3 h of plan, minutes in lockstep
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and process.poll() is None and not _logging(folder):
        time.sleep(0.2)
    if process.poll() is not None:
        raise AssertionError(f"the demo ended before its sweep logged a row: {process.communicate()}")
    os.killpg(process.pid, signal.SIGINT)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stdout + stderr
    assert list(tmp_path.iterdir()) == []
    assert "sweep on lockstep: interrupted" in stdout and "not kept" in stdout


def _logging(folder: Path) -> bool:
    """Whether a log in ``folder`` (under any name, a temporary too) has sensor rows yet."""
    for path in folder.glob("*.mcap") if folder.is_dir() else ():
        try:
            if logread.read(path).channel("/sensors").rows > 0:
                return True
        except (LogError, OSError):  # only its header on disk so far, or renamed meanwhile
            continue
    return False


@pytest.fixture
def sigterm_guard():
    """SIGTERM raises ``AssertionError`` in this process unless the code under test handles it (no dead test worker)."""
    def unhandled(signum: int, frame: object) -> None:
        raise AssertionError("SIGTERM reached the test: the demo did not handle it")

    previous = signal.signal(signal.SIGTERM, unhandled)
    yield
    signal.signal(signal.SIGTERM, previous)


def test_sigterm_during_the_identification_leaves_nothing(tmp_path, capsys, monkeypatch, sigterm_guard) -> None:
    """SIGTERM (``timeout``, ``systemctl stop``) arrives once the sweep is over and its log written, as the
    identification starts: the demo stops as on Ctrl-C (exit 130) and leaves none of its files, nor its folder."""
    identify_sweep = identify.identify_sweep

    def terminated(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        return identify_sweep(*args, **kwargs)

    monkeypatch.setattr(identify, "identify_sweep", terminated)
    code, _, err = run_cli(capsys, "demo", "--out", tmp_path / "demo", *THREE)
    assert code == 130 and "rig demo: interrupted" in err
    assert list(tmp_path.iterdir()) == []


def test_sigterm_as_the_sweep_closes_stops_the_demo_once_closed(tmp_path, capsys, monkeypatch, sigterm_guard) -> None:
    """The run's closing is shielded (``rig.loop.StopRequest``): the sweep closes its devices and log, then the demo
    stops as on Ctrl-C and leaves none of its files."""
    from rig import backends

    close = backends.Backend.close

    def terminated(self):
        os.kill(os.getpid(), signal.SIGTERM)
        return close(self)

    monkeypatch.setattr(backends.Backend, "close", terminated)
    code, _, err = run_cli(capsys, "demo", "--out", tmp_path / "demo", *ONE)
    assert code == 130 and "rig demo: interrupted" in err
    assert list(tmp_path.iterdir()) == []
