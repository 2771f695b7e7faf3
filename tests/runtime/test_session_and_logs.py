"""Runs end safely whatever stops them, and their logs are self-describing and survive damage."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys

import numpy as np
import pytest

from drivers.ioboard import codec
from experiments.sweep import SweepExperiment, SweepParams
from plants import kernels, registry
from rig import config, logread, rerunenv, session
from rig.commands.run import build_experiment, interrupt_on_signals
from rig.errors import ConfigError, LogError
from tests.conftest import HELICOPTER, ROOT, run_cli, run_cli_json

GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"

FAST = ["plant.model=linear", "plant.num=[400.0]", "plant.den=[1.0, 8.0, 400.0]"]
PARAMS = SweepParams(freq_hz=[5.0], amplitude=0.5, periods=2, settle_s=0.5, approach_s=0.1)


class Interrupting(SweepExperiment):
    """A sweep whose operator presses Ctrl-C at ``at_s``."""

    at_s = 0.3

    def step(self, t_s, sensors):
        if t_s >= self.at_s:
            raise KeyboardInterrupt
        return super().step(t_s, sensors)


def run_lockstep(tmp_path, experiment_cls=SweepExperiment, extra=(), params=PARAMS):
    cfg, doc = config.load(HELICOPTER, FAST + list(extra))
    experiment = experiment_cls(params, registry.build(cfg.plant))
    out = tmp_path / "run.mcap"
    captured = {}
    original = session.open_backend

    def spy(*args, **kwargs):
        captured["backend"] = original(*args, **kwargs)
        return captured["backend"]

    session.open_backend = spy
    try:
        summary = session.run(cfg, doc, experiment, "lockstep", str(out))
    finally:
        session.open_backend = original
    return summary, out, captured["backend"]


def test_completed_log_is_self_describing(tmp_path, capsys) -> None:
    summary, out, _ = run_lockstep(tmp_path)
    assert summary.stop_reason == "completed"
    info = run_cli_json(capsys, "info", out)
    topics = {c["topic"]: c for c in info["channels"]}
    joints = ["/tf/helicopter/travel", "/tf/helicopter/travel/elevation", "/tf/helicopter/travel/elevation/pitch"]
    assert set(topics) == {"/sensors", "/commands", "/experiment/sweep", "/loop/timing", "/events", "/devices/ioboard/sample", *joints}
    assert topics["/sensors"]["rate_hz"] == pytest.approx(100.0, rel=1e-6)
    assert topics["/sensors"]["samples"] == summary.cycles
    assert topics["/sensors"]["layout"] == "rows" and topics["/sensors"]["schema"] == "rig.Sensors"
    assert topics["/sensors"]["messages"] == summary.cycles  # one Protobuf message per sample
    assert all(topics[j]["messages"] == summary.cycles and topics[j]["schema"] == "foxglove.FrameTransform" for j in joints)
    assert topics["/events"]["schema"] == "foxglove.Log" and topics["/events"]["samples"] == 4  # start, armed, outputs_safe, stop
    assert "elevation_rad" in topics["/sensors"]["fields"]
    assert info["timing"]["cycles"] == summary.cycles and info["timing"]["overruns"] == 0
    meta = info["metadata"]
    assert meta["rig"]["document"]["plant"]["model"] == "linear"
    assert meta["experiment"]["params"]["freq_hz"] == [5.0]
    assert meta["plant"]["model"] == "linear" and meta["plant"]["params"]["den"] == [1.0, 8.0, 400.0]
    assert meta["software"]["rig"] and meta["summary"]["stop_reason"] == "completed"
    assert meta["software"]["cpu"].startswith(kernels.cpu()[0])  # the CPU kind a replay's last bits depend on
    assert info["finalized"] is True and info["damage"] is None
    assert summary.duration_s == pytest.approx(PARAMS.approach_s * 2 + 0.2 + 0.5 + 0.4, abs=0.011)


def test_ctrl_c_makes_outputs_safe_and_finalizes_the_log(tmp_path) -> None:
    summary, out, backend = run_lockstep(tmp_path, Interrupting)
    assert summary.stop_reason == "interrupted"
    assert summary.cycles == 30  # cycles 0..29 completed; cycle 30 was interrupted
    log = logread.read(out)
    assert log.finalized and log.damage is None
    # cycle 30 read its board sample before the interrupt (samples are logged after a cycle's write): logged too
    assert log.channel("/devices/ioboard/sample").rows == 31 and log.channel("/sensors").rows == 30
    events = [r for _, r in log.channel("/events").messages]
    assert [r["kind"] for r in events] == ["start", "armed", "interrupted", "outputs_safe", "stop"]
    # the log says what the devices were left at: each command channel's safe value, after the interrupt
    assert events[3]["message"].endswith(": motor 0")
    assert log.meta("summary")["stop_reason"] == "interrupted"
    # Closing the backend sent COMMAND with ENABLE clear: the board drives its configured safe values (0 mV).
    board = backend.emulators["ioboard"]
    assert board.outputs_raw[:2] == [0, 0] and not board.enabled
    assert backend.world.sim._u[0] == 0.0


class Signalling(SweepExperiment):
    """A sweep whose process receives ``signum`` at ``at_s`` (``timeout``, ``systemctl stop``, a closed terminal)."""

    at_s = 0.3
    signum = signal.SIGTERM

    def step(self, t_s, sensors):
        if t_s >= self.at_s:
            os.kill(os.getpid(), self.signum)
        return super().step(t_s, sensors)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_make_outputs_safe_and_finalize_like_ctrl_c(tmp_path, signum) -> None:
    experiment_cls = type("Signalled", (Signalling,), {"signum": signum})
    before = signal.getsignal(signum)
    with interrupt_on_signals():  # what `rig run` installs around the session
        summary, out, backend = run_lockstep(tmp_path, experiment_cls)
    assert signal.getsignal(signum) == before  # restored afterwards
    # The signal arrives during cycle 30 (t = 0.3 s): that cycle finishes — its command frame is written
    # whole — and the loop stops at the next boundary, so 31 cycles, each logged in full (and the close's safe values).
    assert summary.stop_reason == "interrupted" and summary.cycles == 31
    log = logread.read(out)
    assert log.finalized and log.damage is None
    assert log.channel("/sensors").rows == log.channel("/commands").rows - 1 == 31
    assert log.channel("/commands").column("motor_V")[-1] == 0.0
    assert [r["kind"] for _, r in log.channel("/events").messages] == ["start", "armed", "interrupted", "outputs_safe", "stop"]
    assert log.meta("summary")["stop_reason"] == "interrupted"
    board = backend.emulators["ioboard"]
    assert board.outputs_raw[:2] == [0, 0] and not board.enabled


def test_envelope_trip_stops_the_run(tmp_path) -> None:
    summary, out, _ = run_lockstep(tmp_path, extra=["limits.elevation.max=0.1"])
    assert summary.stop_reason == "envelope_trip"
    events = logread.read(out).channel("/events").messages
    trip = [r for _, r in events if r["kind"] == "envelope_trip"]
    assert len(trip) == 1 and "elevation" in trip[0]["message"] and "[-1.2, 0.1]" in trip[0]["message"]


def test_a_sweep_whose_amplitude_leaves_the_limits_is_refused_before_anything_opens(tmp_path) -> None:
    with pytest.raises(ConfigError, match=r"^experiment.sweep.amplitude: command range of motor \[.*\] leaves its limits \[-6, 0.25\]$"):
        run_lockstep(tmp_path, extra=["limits.motor.max=0.25"])
    assert not (tmp_path / "run.mcap").exists()


def test_saturated_commands_are_clamped_and_logged(tmp_path) -> None:
    # The hold's plan (1520 µs on every rotor) fits [1000, 1540]; its controller asks for more to reach 0.1 rad roll.
    cfg, doc = config.load(GIMBAL_QUAD, ["experiment.hold.duration_s=1.0", "experiment.hold.reference_rad=[0.1, 0.0, 0.0]",
                                         *(f"limits.motor{i}.max=1540" for i in range(1, 5))])
    experiment = build_experiment("hold", cfg)
    summary = session.run(cfg, doc, experiment, "lockstep", str(tmp_path / "hold.mcap"))
    commands = logread.read(tmp_path / "hold.mcap").channel("/commands")
    applied, requested = commands.column("motor1_us"), commands.column("motor1_us_requested")
    assert applied.max() == pytest.approx(1540.0)
    assert requested.max() > 1560.0
    assert summary.saturated_cycles == int(commands.column("saturated").sum()) > 0


def test_truncated_log_reads_up_to_the_damage(tmp_path, capsys) -> None:
    long_run = SweepParams(freq_hz=[5.0], amplitude=0.5, periods=2, settle_s=30.0, approach_s=0.1)
    _, out, _ = run_lockstep(tmp_path, params=long_run)
    whole = logread.read(out)
    cut = tmp_path / "cut.mcap"
    data = out.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    damaged = logread.read(cut)
    assert not damaged.finalized and damaged.damage
    n_whole = whole.channel("/sensors").rows
    n_cut = damaged.channel("/sensors").rows
    assert 0 < n_cut < n_whole
    cut_angles = damaged.channel("/sensors").column("elevation_rad")
    np.testing.assert_array_equal(cut_angles, whole.channel("/sensors").column("elevation_rad")[:n_cut])
    assert damaged.meta("experiment")["params"]["settle_s"] == 30.0
    info = run_cli_json(capsys, "info", cut)
    assert info["finalized"] is False and info["timing"]["source"] == "recomputed from /loop/timing"


def test_not_a_log_is_a_clear_error(tmp_path) -> None:
    bogus = tmp_path / "bogus.mcap"
    bogus.write_bytes(b"definitely not mcap")
    with pytest.raises(LogError, match="not a readable MCAP log"):
        logread.read(bogus)
    with pytest.raises(LogError, match="no such log file"):
        logread.read(tmp_path / "missing.mcap")


def test_rerun_reads_the_log_without_help(tmp_path) -> None:
    rerun = rerunenv.cli()
    if rerun is None:
        pytest.skip("rerun CLI (rerun-sdk) not installed")
    summary, out, _ = run_lockstep(tmp_path)
    env = rerunenv.quiet_env()  # rerun's analytics off, the user's rerun config untouched
    result = subprocess.run([str(rerun), "mcap", "info", str(out)], capture_output=True, text=True, env=env, timeout=60)
    assert result.returncode == 0, result.stderr
    messages = int(re.search(r"Messages\s+(\d+)", result.stdout).group(1))
    assert messages == sum(len(c.messages) for c in logread.read(out).channels.values())
    check = subprocess.run([str(rerun), "mcap", "check", str(out)], capture_output=True, text=True, env=env, timeout=60)
    assert check.returncode == 0, check.stdout + check.stderr


def test_status_bits_of_the_board_reach_the_log(tmp_path) -> None:
    _, out, _ = run_lockstep(tmp_path)
    status = logread.read(out).channel("/devices/ioboard/sample").column("status")
    assert (status[1:] & codec.STATUS_ENABLED).all()
    assert not (status & codec.STATUS_WATCHDOG).any()


def test_lockstep_logs_in_blocks_of_at_least_250_rows_and_wall_clock_runs_in_quarter_seconds(tmp_path, monkeypatch) -> None:
    """At 100 Hz a quarter second is 25 rows: a lockstep run sends its blocks ten times less often (each costs the
    loop a pickle and a pipe write); what reaches the log is the same rows."""
    assert session.rows_per_block(100.0) == 25 and session.rows_per_block(100.0, virtual=True) == 250
    assert session.rows_per_block(1000.0) == session.rows_per_block(1000.0, virtual=True) == 250
    sizes: list[int] = []
    original = session.LogWriter.rows

    def rows(self, channel, fields, block):
        if channel == 0:  # /sensors, the first channel registered
            sizes.append(len(block))
        return original(self, channel, fields, block)

    monkeypatch.setattr(session.LogWriter, "rows", rows)
    summary, out, _ = run_lockstep(tmp_path, params=SweepParams(freq_hz=[5.0], amplitude=0.5, periods=2, settle_s=5.0))
    assert summary.cycles > 500 and max(sizes) == 250 and sum(sizes) == summary.cycles  # a staggered first block, then 250s, then the rest
    assert logread.read(out).channel("/sensors").rows == summary.cycles


def test_ctrl_c_while_the_devices_open_names_no_log(tmp_path, monkeypatch) -> None:
    """Interrupted before the backend is open, a run writes no log and says so (an existing file stays as it was)."""
    cfg, doc = config.load(HELICOPTER, FAST)
    out = tmp_path / "run.mcap"
    out.write_bytes(b"an earlier run")

    def opening(*args, **kwargs):
        raise KeyboardInterrupt  # Ctrl-C during the handshakes

    monkeypatch.setattr(session, "open_backend", opening)
    summary = session.run(cfg, doc, SweepExperiment(PARAMS, registry.build(cfg.plant)), "lockstep", str(out), overwrite=True)
    assert summary.stop_reason == "interrupted" and summary.log is None and summary.cycles == 0
    assert out.read_bytes() == b"an earlier run" and sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_a_failure_while_the_devices_close_still_finalizes_the_log(tmp_path, monkeypatch) -> None:
    """Closing raised (seen: a fault lasting 1e300 s overflowed the emulator's clock): the log is finalized first,
    with the failure as its stop, and then the error is raised."""
    from rig import backends

    def failing_close(self) -> None:
        raise OverflowError("cannot convert float infinity to integer")

    monkeypatch.setattr(backends.Backend, "close", failing_close)
    with pytest.raises(OverflowError):
        run_lockstep(tmp_path)
    log = logread.read(tmp_path / "run.mcap")
    assert log.finalized and log.damage is None
    assert log.meta("summary")["stop_reason"] == "error" and "closing the devices failed: OverflowError" in log.meta("summary")["stop_detail"]
    assert [r["kind"] for _, r in log.channel("/events").messages][-2:] == ["exception", "stop"]  # no outputs_safe claimed
    assert not log.channel("/commands").column("closing").any()  # nor a close row of safe values


def test_a_device_whose_close_raises_leaves_the_others_closed_and_the_emulators_stopped(tmp_path, monkeypatch) -> None:
    """The first device's close raises (a port that vanished): every other device still closes — its outputs made
    safe — and the emulator process is stopped and waited for; then the error is raised, naming the device. Before,
    the devices after it were left as they were and the emulator process ran on."""
    from rig import backends

    monkeypatch.setenv("TMPDIR", str(tmp_path))  # where the emulator process makes its address folder
    cfg, doc = config.load(GIMBAL_QUAD)
    backend = backends.open_backend("emulated", cfg, doc)
    process, names, closed = backend._process, list(backend.devices), []
    assert len(names) >= 2
    for name, device in backend.devices.items():
        def close(device=device, name=name, original=device.close):
            original()
            closed.append(name)
            if name == names[0]:
                raise OSError(5, "Input/output error")
        monkeypatch.setattr(device, "close", close)
    with pytest.raises(OSError, match="Input/output error") as raised:
        backend.close()
    assert closed == names and backend.devices == {}
    assert process.returncode is not None and list(tmp_path.iterdir()) == []  # stopped, waited for, its folder gone
    assert f"while closing device {names[0]!r}" in raised.value.__notes__


def test_an_ended_emulator_process_is_told_and_its_pty_addresses_go_at_once(tmp_path, monkeypatch) -> None:
    """``Backend.emulator_gone``: None while the emulator process runs (and on a backend without one); once it has
    ended, how it ended, and its folder of pty symlinks is removed then, not at close, so no reopen can follow them to
    a pseudo-terminal the system has given to another program. Closing afterwards still works."""
    from rig import backends

    monkeypatch.setenv("TMPDIR", str(tmp_path))  # where the emulator process makes its address folder
    cfg, doc = config.load(GIMBAL_QUAD)
    with backends.open_backend("lockstep", cfg, doc) as lockstep:
        assert lockstep.emulator_gone() is None
    backend = backends.open_backend("emulated", cfg, doc)
    try:
        folder, = tmp_path.iterdir()
        assert any(p.is_symlink() for p in folder.iterdir())
        assert backend.emulator_gone() is None and folder.exists()
        backend._process.kill()  # it ignores SIGINT and SIGTERM: the host stops it (rig.processes.spawn_shielded)
        backend._process.wait(timeout=10)
        assert backend.emulator_gone() == "was killed by SIGKILL"
        assert not folder.exists()
        assert backend.emulator_gone() == "was killed by SIGKILL"  # asked again: the same answer
    finally:
        backend.close()
    assert list(tmp_path.iterdir()) == []


class FailingToScore(SweepExperiment):
    """A sweep whose scoring has a bug."""

    def metrics(self):
        raise ZeroDivisionError("float division by zero")


def test_a_bug_in_the_experiment_s_metrics_still_finalizes_the_log_with_its_summary(tmp_path) -> None:
    """The run itself completed: its log keeps every row, its summary (no metrics) and the failure as an event, and
    the error is raised after (it was raised out of the run's clean-up, leaving the log without its summary)."""
    with pytest.raises(ZeroDivisionError):
        run_lockstep(tmp_path, FailingToScore)
    log = logread.read(tmp_path / "run.mcap")
    assert log.finalized and log.damage is None
    summary = log.meta("summary")
    assert summary["stop_reason"] == "completed" and summary["metrics"] == {} and summary["cycles"] == len(log.channel("/sensors").messages)
    last = [r for _, r in log.channel("/events").messages][-1]
    assert last["kind"] == "exception" and last["message"] == "the experiment's metrics failed: ZeroDivisionError: float division by zero"


def test_rig_run_json_of_a_run_whose_scoring_failed_says_completed_and_names_the_error(tmp_path, capsys, monkeypatch) -> None:
    """The run completed, its metrics raised (a bug: the traceback follows): ``--json`` still prints its object,
    ``stop_reason`` ``completed`` with no metrics, and ``error`` naming the failure."""
    monkeypatch.setattr(SweepExperiment, "metrics", FailingToScore.metrics)
    out = tmp_path / "run.mcap"
    sets = [arg for a in [*FAST, "experiment.freq_hz=[5.0]", "experiment.settle_s=0.5", "experiment.approach_s=0.1",
                          "experiment.periods=2", "experiment.amplitude=0.5"] for arg in ("--set", a)]
    with pytest.raises(ZeroDivisionError):
        run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--out", out, *sets, "--json")
    summary = json.loads(capsys.readouterr().out)
    assert summary["stop_reason"] == "completed" and summary["metrics"] == {} and summary["log"] == str(out)
    assert summary["error"] == "ZeroDivisionError: float division by zero" and summary["cycles"] > 0
    assert logread.read(out).meta("summary")["cycles"] == summary["cycles"]


class FailingToBind(SweepExperiment):
    """A sweep whose binding to the run fails, after the devices opened and before the first cycle."""

    def bind(self, control):
        raise RuntimeError("cannot bind")


def test_a_run_that_fails_before_its_first_cycle_still_logs_its_outputs_safe(tmp_path) -> None:
    """The devices had opened, so they closed with their safe values: the log says so (it did only once a cycle
    existed) and ends exception, outputs_safe, stop."""
    with pytest.raises(RuntimeError, match="cannot bind"):
        run_lockstep(tmp_path, FailingToBind)
    log = logread.read(tmp_path / "run.mcap")
    assert log.finalized and log.meta("summary")["cycles"] == 0
    events = [r for _, r in log.channel("/events").messages]
    assert [r["kind"] for r in events] == ["exception", "outputs_safe", "stop"]
    assert events[1]["message"].endswith(": motor 0")
    commands = log.channel("/commands")  # its one row: the close's, no cycle's
    assert commands.column("closing").tolist() == [True] and commands.column("motor_V").tolist() == [0.0]


def test_a_completed_run_writes_nothing_on_stderr(tmp_path) -> None:
    """No progress bar when stderr is not a terminal (rich's transient bar left an empty line there)."""
    done = subprocess.run([sys.executable, "-m", "rig.cli", "run", "sweep", "--rig", str(HELICOPTER), "--out", str(tmp_path / "r.mcap"),
                           *sum((["--set", a] for a in FAST), []), "--set", "experiment.freq_hz=[5.0]", "--set", "experiment.settle_s=0.5"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 0 and done.stderr == "" and "completed" in done.stdout


def test_ctrl_c_while_the_emulators_start_ends_and_waits_for_their_process(tmp_path, monkeypatch) -> None:
    """Ctrl-C while the host waits for the emulator process's address table: that process is ended and waited
    for, and its address folder goes (it was left running, re-parented, until it noticed on its own)."""
    from rig import backends

    started = []
    spawn = backends.spawn_shielded

    class Interrupted:
        def __init__(self, stdout):
            self.read = stdout.read  # what the host reads of it as it stops it

        def readline(self):
            raise KeyboardInterrupt

    def spawning(*args, **kwargs):
        process = spawn(*args, **kwargs)
        started.append((process, process.stdout))
        process.stdout = Interrupted(process.stdout)
        return process

    monkeypatch.setattr(backends, "spawn_shielded", spawning)
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # where the emulator process makes its address folder
    cfg, doc = config.load(GIMBAL_QUAD)
    with pytest.raises(KeyboardInterrupt):
        backends.open_backend("emulated", cfg, doc)
    (process, stdout), = started
    assert process.returncode is not None  # waited for: not left behind
    stdout.close()
    assert list(tmp_path.iterdir()) == []
