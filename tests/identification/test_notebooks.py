"""The identification notebooks (jupytext percent files) execute on the logs in logs/ and print their results."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from tests.conftest import HELICOPTER, run_cli_json, set_args

jupytext = pytest.importorskip("jupytext")
nbclient = pytest.importorskip("nbclient")
nbformat = pytest.importorskip("nbformat")

NOTEBOOKS = Path(__file__).resolve().parents[2] / "identification" / "notebooks"
# the helicopter's PID holding b / (s² + a1 s + a2) with a1 = −0.05 (range 1's a1 and a2 otherwise): closed loop
# s³ + 1.03 s² + 0.612 s + 0.108, stable (1.03 · 0.612 > 0.108); a 0.02–0.2 Hz multisine on its command, at 10 Hz
UNSTABLE_PAIR = ["rate_hz=10", "plant.model=linear", "plant.num=[0.1613]", "plant.den=[1.0, -0.05, 0.289]",
                 "experiment.controller=pid", "experiment.offset=0.0", "experiment.amplitude=0.1", "experiment.pid.u_min=-0.5",
                 "experiment.pid.u_max=0.5", "experiment.settle_s=60.0", "experiment.excitation=multisine",
                 "experiment.multisine={period_s=100.0, f_min_hz=0.02, f_max_hz=0.2, periods=2}"]


def _run(name: str, **parameters: object) -> str:
    """Execute notebook ``name``, its ``parameters`` assigned in a cell after the one tagged so (as papermill does)."""
    nb = jupytext.read(NOTEBOOKS / name)
    if parameters:
        at = next(i for i, cell in enumerate(nb.cells) if "parameters" in cell.metadata.get("tags", ()))
        nb.cells.insert(at + 1, nbformat.v4.new_code_cell("\n".join(f"{k} = {v!r}" for k, v in parameters.items())))
    nbclient.NotebookClient(nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    text = []
    for cell in nb.cells:
        for output in cell.get("outputs", []):
            assert output.get("output_type") != "error", output
            text.append(output.get("text", ""))
    return "".join(text)


def _result(text: str, name: str) -> float:
    match = re.search(rf"RESULT {name} (\S+)", text)
    assert match, f"notebook printed no RESULT {name}"
    return float(match.group(1))


def test_sweep_to_model_notebook_recovers_the_natural_frequency():
    text = _run("sweep_to_model.py")
    assert _result(text, "wn_rad_s") == pytest.approx(math.sqrt(0.2890), rel=1e-3)
    assert "σ" in text


def test_sweep_to_model_notebook_on_an_unstable_fit_says_it_was_not_simulated_for_a_score(tmp_path, capsys):
    """Range 1 with its damping reversed, b / (s² − 0.05 s + 0.289) (a pair at +0.025 ± 0.537j rad/s), held by the rig
    file's PID, swept by a multisine: identify keeps the unstable fit with fit_percent None, which the notebook
    formatted as a number (TypeError)."""
    log = tmp_path / "unstable.mcap"
    summary = run_cli_json(capsys, "run", "sweep", "--rig", HELICOPTER, "--backend", "lockstep", "--out", log, *set_args(UNSTABLE_PAIR))
    assert summary["stop_reason"] == "completed"
    text = _run("sweep_to_model.py", LOG=str(log))
    match = re.search(r"fit unstable: pole at \+(\S+)±(\S+)j rad/s, not simulated on the record windows", text)
    assert match, text
    assert float(match.group(1)) == pytest.approx(0.025, rel=0.05) and float(match.group(2)) == pytest.approx(0.5370, rel=0.01)


def test_seed003_workflow_notebook_refits_table_5_1():
    text = _run("seed003_workflow.py")
    assert _result(text, "sinusoid_rmse") == pytest.approx(0.350, abs=0.005)
    assert "identified a1" in text
