"""Crash test: SIGKILL the whole process group of an emulated run at a random moment, then ``rig recover`` it.

After the kill (no clean-up of any kind: loop, writer and emulator processes
all die at once) the recovered log must hold every cycle older than 1 s before
the kill, with no gap: the ``/loop/timing`` cycles are consecutive from 0 and
the newest one logged is at most ``MAX_LOSS_S`` older than the kill (its
``log_time`` is wall-clock epoch ns). CI kills a bounded sample (``KILLS``);
``-m slow`` kills 100 times and prints the loss figures. The log writer killed alone stops the run with one
error and the same bound on what its log loses.
"""

from __future__ import annotations

import json
import os
import random
import signal
import statistics
import time

import numpy as np
import pytest

from experiments.hold import HoldExperiment
from rig import backends, config, logfile, logread, session
from rig.commands.run import build_experiment
from rig.errors import LogError
from tests.conftest import ROOT, run_cli, stall_tolerant
from tests.runtime.test_signals import start, wait_for_rows

MAX_LOSS_S = 1.0
KILLS = 3


def kill_and_recover(tmp_path, capsys, rng: random.Random, k: int) -> float:
    """One kill at a random moment; returns the seconds of run lost before the kill."""
    run_dir = tmp_path / f"kill{k}"
    run_dir.mkdir()
    # the SIGKILL takes the emulator process too, before it can remove its address folder: let it be the test's
    process, out = start(run_dir, "emulated", env={**os.environ, "TMPDIR": str(run_dir)})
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


def kill_the_writer_at(monkeypatch, t_kill_s: float) -> list[bool]:
    """From now on the first hold to reach ``t_kill_s`` [s] of run time SIGKILLs its run's log writer process
    (the writer alone) first; the list returned gets one entry each time a backend closes."""
    writers: list[logfile.LogWriter] = []
    original = logfile.LogWriter.__init__

    def keep(self, *args, **kwargs) -> None:
        original(self, *args, **kwargs)
        writers.append(self)

    step = HoldExperiment.step

    def step_then_kill(self, t_s, sensors):
        if t_s >= t_kill_s and writers[-1]._process.poll() is None:
            writers[-1]._process.kill()
            writers[-1]._process.wait()
        return step(self, t_s, sensors)

    closed: list[bool] = []
    close = backends.Backend.close

    def close_and_note(self) -> None:
        closed.append(True)
        close(self)

    monkeypatch.setattr(logfile.LogWriter, "__init__", keep)
    monkeypatch.setattr(HoldExperiment, "step", step_then_kill)
    monkeypatch.setattr(backends.Backend, "close", close_and_note)
    return closed


def test_a_log_writer_killed_mid_run_stops_the_run_with_outputs_safe_and_its_log_readable(tmp_path, monkeypatch) -> None:
    """The writer process alone is SIGKILLed at 1.5 s of a 2.5-s emulated hold: the next flush finds the pipe
    broken, the run stops with one error naming the signal and `rig recover`, the devices were closed (outputs
    safe), and the log holds the cycles before the kill, less at most ``MAX_LOSS_S`` (the writer lands a chunk at
    the latest ``CHUNK_MAX_AGE_S`` after its first message), with no gap."""
    closed = kill_the_writer_at(monkeypatch, 1.5)
    rig = ROOT / "rigs" / "gimbal-quad.toml"
    # stall-tolerant, as the --json twin below: a run a loaded host stalled stopped before 1.5 s, and nothing was killed
    cfg, doc = config.load(rig, ["experiment.hold.duration_s=2.5", *stall_tolerant(rig)[1::2]])
    out = tmp_path / "killed-writer.mcap"
    with pytest.raises(LogError) as caught:
        session.run(cfg, doc, build_experiment("hold", cfg), "emulated", str(out))
    message = str(caught.value)
    assert message.startswith(f"log writer for {out} died (killed by SIGKILL)") and "`rig recover`" in message
    assert closed == [True]
    summary = session.summary_of(caught.value)
    assert summary.stop_reason == "error" and summary.stop_detail == f"LogError: {message}" and summary.log == str(out)
    log = logread.read(out)
    t = np.asarray(log.channel("/loop/timing").column("t_ns")) * 1e-9
    assert not log.finalized and 1.5 - MAX_LOSS_S <= t[-1] < 1.5 + 1e-9 and t[0] == 0.0
    assert np.all(np.diff(log.channel("/loop/timing").column("cycle")) == 1)
    assert summary.cycles >= t.size  # the summary counts every cycle run, the log lost the last ones


def test_rig_run_json_prints_the_summary_of_a_run_its_log_writer_died_in(tmp_path, capsys, monkeypatch) -> None:
    """``rig run --json`` whose writer is killed at 1.5 s of a 2.5-s emulated hold (500 Hz): one line on stderr
    and exit 2 as for any error, and on stdout the run's one summary object: ``stop_reason`` ``error`` with the
    writer's death, the log (readable up to the kill), the cycles run and the hold's metrics."""
    closed = kill_the_writer_at(monkeypatch, 1.5)
    out = tmp_path / "killed-writer.mcap"
    rig = ROOT / "rigs" / "gimbal-quad.toml"
    code, stdout, err = run_cli(capsys, "run", "hold", "--rig", rig, "--backend", "emulated", "--out", out,
                                *stall_tolerant(rig), "--set", "experiment.hold.duration_s=2.5", "--json")
    summary = json.loads(stdout)
    assert code == 2 and err.strip() == f"rig run: error: {summary['error']}"
    assert summary["stop_detail"] == f"LogError: {summary['error']}"
    assert summary["stop_detail"].startswith(f"LogError: log writer for {out} died (killed by SIGKILL): what it wrote")
    assert summary["stop_reason"] == "error" and summary["log"] == str(out) and closed == [True]
    assert 1.5 <= summary["duration_s"] < 2.5 and summary["cycles"] > 500  # cycles: the ticks less those a busy host skipped
    assert summary["metrics"]["roll"]["rms_error_rad"] < 0.05  # the hold held until the kill (NaN: never engaged)
    t = logread.read(out).channel("/loop/timing").column("t_ns") * 1e-9
    assert 1.5 - MAX_LOSS_S <= t[-1] < 1.5 + 1e-9


def test_a_log_writer_killed_before_it_wrote_a_byte_leaves_no_file_and_the_path_free(tmp_path, capsys, monkeypatch) -> None:
    """The writer process is stopped (SIGSTOP) as it starts, so it writes nothing, and SIGKILLed as the log is
    published at ``--out``: the run's next flush finds it dead, no empty file is left (``"log": null``), and the next
    run to the same path needs no ``--overwrite``."""
    start, commit = logfile.LogWriter.__init__, logfile.LogWriter.commit

    def start_stopped(self, *args, **kwargs) -> None:
        start(self, *args, **kwargs)
        os.kill(self.pid, signal.SIGSTOP)

    def commit_then_kill(self) -> None:
        commit(self)
        self._process.kill()
        self._process.wait()

    monkeypatch.setattr(logfile.LogWriter, "__init__", start_stopped)
    monkeypatch.setattr(logfile.LogWriter, "commit", commit_then_kill)
    out = tmp_path / "never-written.mcap"
    line = ["run", "hold", "--rig", ROOT / "rigs" / "gimbal-quad.toml", "--out", out, "--set", "experiment.hold.duration_s=0.5", "--json"]
    code, stdout, err = run_cli(capsys, *line)
    summary = json.loads(stdout)
    assert code == 2 and summary["stop_reason"] == "error" and summary["log"] is None
    assert summary["error"].endswith("died (killed by SIGKILL): it had written nothing yet, so no file is left at that path")
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    code, stdout, err = run_cli(capsys, *line)
    assert code == 0 and json.loads(stdout)["log"] == str(out) and logread.read(out).finalized, err
