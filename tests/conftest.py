"""Shared test helpers: paths and in-process CLI invocation."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rig.cli import main

ROOT = Path(__file__).resolve().parents[1]
HELICOPTER = ROOT / "rigs" / "helicopter.toml"


def stall_tolerant(rig: Path) -> list[str]:
    """``--set`` arguments giving every device of ``rig`` a 0.5-s staleness limit, for emulated runs.

    Emulated runs share this 2-core machine with the other test worker: a stall of a few tens of ms is
    possible and says nothing about the runtime (the benchmarks measure timing); a dead device still
    stops the run.
    """
    from rig import config

    return [arg for name in config.read_document(rig)["devices"] for arg in ("--set", f"devices.{name}.stale_ms=500")]


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """Run ``rig ARGV`` in-process; returns (exit code, stdout, stderr)."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def run_cli_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    """Run ``rig ARGV --json`` in-process and parse its stdout (asserts exit 0)."""
    code, out, err = run_cli(capsys, *argv, "--json")
    assert code == 0, err
    return json.loads(out)


def run_experiment(capsys: pytest.CaptureFixture[str], out: Path, name: str, rig: Path, *sets: str,
                   backend: str = "lockstep") -> dict:
    """``rig run NAME --rig RIG --backend B --out OUT --set …`` (stall-tolerant when emulated); the ``--json`` summary."""
    argv = ["run", name, "--rig", rig, "--backend", backend, "--out", out, *(stall_tolerant(rig) if backend == "emulated" else [])]
    for assignment in sets:
        argv += ["--set", assignment]
    return run_cli_json(capsys, *argv)
