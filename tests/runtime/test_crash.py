"""Crash test: SIGKILL the whole process group of an emulated run at a random moment, then ``rig recover`` it.

After the kill (no clean-up of any kind: loop, writer and emulator processes
all die at once) the recovered log must hold every cycle older than 1 s before
the kill, with no gap: the ``/loop/timing`` cycles are consecutive from 0 and
the newest one logged is at most ``MAX_LOSS_S`` older than the kill (its
``log_time`` is wall-clock epoch ns). CI kills a bounded sample (``KILLS``);
``-m slow`` kills 100 times and prints the loss figures.
"""

from __future__ import annotations

import os
import random
import signal
import statistics
import time

import numpy as np
import pytest

from rig import logread
from tests.conftest import run_cli
from tests.runtime.test_signals import start, wait_for_rows

MAX_LOSS_S = 1.0
KILLS = 3


def kill_and_recover(tmp_path, capsys, rng: random.Random, k: int) -> float:
    """One kill at a random moment; returns the seconds of run lost before the kill."""
    run_dir = tmp_path / f"kill{k}"
    run_dir.mkdir()
    process, out = start(run_dir, "emulated")
    wait_for_rows(out, 20, process)
    time.sleep(rng.uniform(0.0, 2.0))
    killed_ns = time.time_ns()
    os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=10)
    fixed = run_dir / "fixed.mcap"
    code, _, err = run_cli(capsys, "recover", out, "--out", fixed)
    assert code == 0, err
    log = logread.read(fixed)
    timing = log.channel("/loop/timing")
    cycles = timing.column("cycle").astype(np.int64)
    assert cycles.size > 0 and np.array_equal(cycles, np.arange(cycles.size)), "a gap in the recovered cycles"
    newest_ns = timing.messages[-1][0]  # log_time: wall-clock epoch ns of the newest cycle recovered
    lost_s = (killed_ns - newest_ns) * 1e-9
    assert lost_s <= MAX_LOSS_S, f"kill {k}: the newest cycle recovered is {lost_s:.3f} s older than the kill"
    return lost_s


def report(losses: list[float]) -> str:
    return (f"{len(losses)} kills: lost before the kill median {statistics.median(losses) * 1e3:.0f} ms, "
            f"max {max(losses) * 1e3:.0f} ms (bound {MAX_LOSS_S * 1e3:.0f} ms)")


def test_sigkill_of_the_process_group_loses_at_most_the_last_second(tmp_path, capsys) -> None:
    rng = random.Random(11)
    losses = [kill_and_recover(tmp_path, capsys, rng, k) for k in range(KILLS)]
    print(report(losses))


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_one_hundred_sigkills(tmp_path, capsys) -> None:
    rng = random.Random(12)
    losses = [kill_and_recover(tmp_path, capsys, rng, k) for k in range(100)]
    with capsys.disabled():
        print("\n" + report(losses))
