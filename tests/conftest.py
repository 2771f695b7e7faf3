"""Shared test helpers: paths and in-process CLI invocation."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rig.cli import main

ROOT = Path(__file__).resolve().parents[1]
HELICOPTER = ROOT / "rigs" / "helicopter.toml"


def stall_tolerant(rig: Path) -> list[str]:
    """``--set`` arguments for emulated runs: every device a 0.5-s staleness limit, the host watchdog 0.5 s, the
    I/O board's watchdog 1 s.

    Emulated runs share this 2-core machine with the other test worker: a stall of a few tens of ms is
    possible and says nothing about the runtime (the benchmarks measure timing); a dead device still
    stops the run.
    """
    from rig import config

    devices = config.read_document(rig)["devices"]
    args = ["--set", "safety.loop_stall_ms=500"]
    for name, table in devices.items():
        args += ["--set", f"devices.{name}.stale_ms=500"]
        if table.get("protocol") == "ioboard":
            args += ["--set", f"devices.{name}.watchdog_ms=1000"]
    return args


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
