"""Shared test helpers: paths, in-process CLI invocation, the firmware's host build, hand-edited log copies, a link's
byte counts by cycle."""

from __future__ import annotations

import contextlib
import copy
import fcntl
import functools
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import pytest

from rig.cli import main

ROOT = Path(__file__).resolve().parents[1]
HELICOPTER = ROOT / "rigs" / "helicopter.toml"
FIRMWARE = ROOT / "firmware"


@functools.cache
def firmware_build() -> Path:
    """``make -C firmware`` (a no-op when up to date; ``make test`` ran it already), one test worker at a time; returns firmware/build.

    A failed build fails the test that needs it, with gcc's messages: nothing is skipped.
    """
    lock = Path(tempfile.gettempdir()) / f"rig-firmware-{hashlib.sha1(str(FIRMWARE).encode()).hexdigest()[:12]}.lock"
    with lock.open("w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        result = subprocess.run(["make", "-s", "-C", str(FIRMWARE)], capture_output=True, text=True)
    assert result.returncode == 0, f"make -C firmware failed:\n{result.stdout}{result.stderr}"
    return FIRMWARE / "build"


FUZZ_SCALE = int(os.environ.get("RIG_FUZZ_SCALE", "1"))  # the slow codec soak runs every fuzz test 50× longer


def fuzz_examples(n: int) -> int:
    """Hypothesis examples for a codec fuzz test: ``n`` in CI, ``n × RIG_FUZZ_SCALE`` in a soak."""
    return n * FUZZ_SCALE


@pytest.fixture(autouse=True)
def private_state_dir(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Every test its own ``RIG_STATE_DIR`` (run registrations, e-stop latches): no test sees another's latch."""
    path = tmp_path_factory.mktemp("state")
    monkeypatch.setenv("RIG_STATE_DIR", str(path))
    return path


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
    assert code == 0, err or out  # a run that stopped early prints its summary (stop_reason) on stdout
    return json.loads(out)


def fresh_interpreter(code: str, env: dict[str, str] | None = None) -> tuple[list[str], set[str]]:
    """Run ``code`` in a fresh interpreter in the repository (environment ``os.environ`` plus ``env``); the lines it
    printed and the modules (``sys.modules``) it then holds: what a command imports, seen from outside."""
    script = f"import json as _json, sys as _sys\n{code}\nprint(_json.dumps(sorted(_sys.modules)))\n"
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env={**os.environ, **(env or {})})
    assert done.returncode == 0, done.stderr
    *said, modules = done.stdout.splitlines()
    return said, set(json.loads(modules))


@contextlib.contextmanager
def emulators_served(rig: Path) -> Iterator[dict[str, Any]]:
    """``rig emulate --rig RIG --json`` in a subprocess while the block runs: its first line (``devices``, ``buses``:
    the ports a bench rig file names)."""
    process = subprocess.Popen([sys.executable, "-m", "rig.cli", "emulate", "--rig", str(rig), "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        yield json.loads(process.stdout.readline())
    finally:
        process.terminate()
        process.wait(timeout=10)


def bench_ports(table: dict[str, Any]) -> list[str]:
    """``--set devices.NAME.port=ADDRESS`` for every device of an ``emulators_served`` table."""
    return [arg for name, entry in table["devices"].items() for arg in ("--set", f"devices.{name}.port={entry['address']}")]


def set_args(assignments: Iterable[str]) -> list[str]:
    """``--set A`` for every assignment ``A``."""
    return [arg for assignment in assignments for arg in ("--set", assignment)]


def run_experiment(capsys: pytest.CaptureFixture[str], out: Path, name: str, rig: Path, *sets: str,
                   backend: str = "lockstep") -> dict:
    """``rig run NAME --rig RIG --backend B --out OUT --set …`` (stall-tolerant when emulated); the ``--json`` summary."""
    argv = ["run", name, "--rig", rig, "--backend", backend, "--out", out, *(stall_tolerant(rig) if backend == "emulated" else [])]
    return run_cli_json(capsys, *argv, *set_args(sets))


class WireTap:
    """A byte link in front of ``link`` that counts what the host writes and reads through it, by cycle: each
    ``next_cycle()`` starts a pair [written, read] [bytes] in ``cycles`` (nothing is counted before the first)."""

    def __init__(self, link: Any) -> None:
        self.link = link
        self.cycles: list[list[int]] = []

    def next_cycle(self) -> None:
        """Count from here on in a new cycle's pair."""
        self.cycles.append([0, 0])

    def write(self, data: bytes) -> None:
        if self.cycles:
            self.cycles[-1][0] += len(data)
        self.link.write(data)

    def read(self, timeout_s: float) -> bytes:
        data = self.link.read(timeout_s)
        if self.cycles:
            self.cycles[-1][1] += len(data)
        return data

    def close(self) -> None:
        self.link.close()


def edited_log(source: Path, out: Path, record: str, edit: Callable[[dict[str, Any]], None]) -> Path:
    """A copy at ``out`` of the log ``source`` with its metadata ``record`` decoded, changed in place by ``edit`` and
    sealed again — what a log edited by hand (through rig's own writer, so its checksums hold) reads as.

    Written as ``rig recover`` writes (``write_recovered``: every record, a ``recovered`` record added, no columnar
    copy), so the copy reads through the decoding path; returns ``out``.
    """
    from mcap.records import Metadata

    from rig import logread
    from rig.commands.recover import report, write_recovered
    from rig.integrity import seal

    data = copy.deepcopy(logread.read(source).meta(record))
    edit(data)
    found = logread.scan(source)
    (index,) = [i for i, r in enumerate(found.records) if isinstance(r, Metadata) and r.name == record]
    found.records[index] = Metadata(name=record, metadata=seal(record, {k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items()}))
    write_recovered(found, report(str(source), found), out)
    return out
