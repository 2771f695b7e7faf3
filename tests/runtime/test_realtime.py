"""Real-time options: what is refused says so in one line, what is granted is restored; the spin budget; latency logged."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from rig import logread, realtime
from rig.clock import WallClock
from tests.conftest import run_cli, run_cli_json, stall_tolerant

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]


def test_refused_fifo_is_one_line_and_the_loop_runs_normally(monkeypatch):
    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    granted = realtime.probe(realtime.RealtimeSettings(fifo_priority=50))
    assert granted.fifo is False
    assert len(granted.messages) == 1 and "SCHED_FIFO priority 50 refused" in granted.messages[0] and "\n" not in granted.messages[0]


def test_pinning_is_granted_then_restored():
    before = os.sched_getaffinity(0)
    cpu = max(before)
    with realtime.engaged(realtime.RealtimeSettings(cpus=(cpu,))) as granted:
        assert granted.cpus == (cpu,) and os.sched_getaffinity(0) == {cpu}
    assert os.sched_getaffinity(0) == before


def test_spin_budget_setting_reaches_the_wall_clock():
    with realtime.using(realtime.RealtimeSettings(spin_us=123.0)):
        assert WallClock()._spin_ns == 123_000
    assert WallClock()._spin_ns == round(realtime.RealtimeSettings().spin_us * 1e3)
    assert WallClock(5)._spin_ns == 5


def test_run_refuses_a_bad_priority(capsys, tmp_path):
    code, _, err = run_cli(capsys, "run", "sweep", "--rig", ROOT / "rigs" / "helicopter.toml", "--out", tmp_path / "a.mcap", "--fifo", "100")
    assert code == 2 and "--fifo" in err


def test_run_and_bench_refuse_the_same_real_time_options_before_any_work(capsys, tmp_path):
    """A priority out of 1..99 and a CPU this process may not use are refused by both (bench printed 'refused …'
    for --fifo 200 and measured anyway; run warned about --cpu 99 and ran); a spin as long as the period, by run."""
    hold = ["run", "hold", "--rig", ROOT / "rigs" / "gimbal-quad.toml", "--backend", "emulated", "--out", tmp_path / "a.mcap"]
    cpu = max(os.sched_getaffinity(0)) + 1
    cases = [
        (["bench", "--duration", "0.05", "--fifo", "200"], "rig bench: error: --fifo: SCHED_FIFO priority must be 1..99 (0 = off), got 200"),
        (["bench", "--duration", "0.05", "--cpu", str(cpu)], f"rig bench: error: --cpu: CPU {cpu} is not one this process may run on"),
        ([*hold, "--cpu", str(cpu)], f"rig run: error: --cpu: CPU {cpu} is not one this process may run on"),
        ([*hold, "--spin-us", "2000"], "rig run: error: --spin-us: 2000 µs is not shorter than the loop period (2000 µs): it would spin all the time"),
    ]
    for argv, message in cases:
        code, out, err = run_cli(capsys, *argv)
        assert code == 2 and err.strip().startswith(message) and "\n" not in err.strip() and out == "", argv
    assert list(tmp_path.iterdir()) == []


def test_the_default_spin_fits_a_fast_loop_and_an_explicit_one_is_checked(capsys, tmp_path):
    """A 5-kHz hold (rate_hz admits 20 kHz) was refused for the default 300-µs spin the user never gave: the default is
    now at most half the period (100 µs here); an explicit spin is checked as before. (The I/O board's link is raised to
    2 Mbaud: 5 kHz of its 30-byte SAMPLEs need 1.5 Mbit/s.)"""
    import argparse

    from rig.commands.run import realtime_settings

    assert realtime_settings(argparse.Namespace(), 200e-6).spin_us == 100.0
    assert realtime_settings(argparse.Namespace(), 1e-3).spin_us == 300.0
    assert realtime_settings(argparse.Namespace(spin_us=150.0), 200e-6).spin_us == 150.0
    summary = run_cli_json(capsys, "run", "hold", "--rig", ROOT / "rigs" / "gimbal-quad.toml", "--out", tmp_path / "fast.mcap",
                           "--set", "rate_hz=5000", "--set", "devices.ioboard.baud=2000000", "--set", "experiment.hold.duration_s=0.05")
    assert summary["stop_reason"] == "completed" and summary["cycles"] == 251


def test_latency_is_logged_every_cycle(capsys, tmp_path):
    """Lockstep: the command is written at the virtual time of the newest sample's receipt or later, within the cycle."""
    out = tmp_path / "hold.mcap"
    run_cli_json(capsys, "run", "hold", "--rig", ROOT / "rigs" / "gimbal-quad.toml", "--out", out, "--set", "experiment.hold.duration_s=0.2")
    timing = logread.read(out).channel("/loop/timing")
    latency = np.asarray(timing.column("latency_ns"))
    assert len(latency) == len(timing.column("cycle")) > 100
    assert np.all(latency >= 0) and np.all(latency < 2_000_000)  # the 500-Hz loop's period [ns]


def test_latency_counts_only_cycles_that_received_a_sample(capsys, tmp_path):
    """A cycle with no new sample (the I/O board silent; the 100-Hz IMU between frames) logs -1, not the age of an old one."""
    out = tmp_path / "hold.mcap"
    run_cli_json(capsys, "run", "hold", "--rig", ROOT / "rigs" / "gimbal-quad.toml", "--out", out, "--set", "experiment.hold.duration_s=0.4",
                 "--set", "devices.ioboard.stale_ms=200", "--fault", "ioboard.dropout@0.2:0.05")
    timing = logread.read(out).channel("/loop/timing")
    t_s = np.asarray(timing.column("t_ns")) * 1e-9
    latency = np.asarray(timing.column("latency_ns"))
    silent = (t_s > 0.201) & (t_s < 0.249)
    assert np.all(latency[~silent & (t_s < 0.19)] >= 0)
    assert 0.8 * silent.sum() <= np.sum(latency[silent] == -1) < silent.sum()  # only the IMU's frames arrive then


def test_prepare_runs_the_lead_before_each_cycle_on_a_wall_clock():
    """``prepare(k)`` comes between cycle k−1 and cycle k, at least ``lead_ns`` before cycle k's start; never on a virtual clock."""
    from rig.clock import VirtualClock, WallClock
    from rig.loop import run

    events: list[tuple[str, int, int]] = []
    clock = WallClock(0)
    run(clock, 2_000_000, lambda k, t: events.append(("cycle", k, clock.now_ns())) or True, max_cycles=20,
        prepare=lambda k: events.append(("prepare", k, clock.now_ns())), lead_ns=500_000)
    # cycle 0's lead would fall before the start: it has none (its cycle sends its own requests)
    assert [(kind, k) for kind, k, _ in events] == [("cycle", 0)] + [(kind, k) for k in range(1, 20) for kind in ("prepare", "cycle")]
    leads = [c[2] - p[2] for p, c in zip(events[1::2], events[2::2])]
    assert np.median(leads) >= 250_000  # it slept to the cycle's own deadline after preparing it (loose: a shared machine)
    virtual: list[str] = []
    run(VirtualClock(), 2_000_000, lambda k, t: virtual.append("cycle") or True, max_cycles=5,
        prepare=lambda k: virtual.append("prepare"), lead_ns=500_000)
    assert virtual == ["cycle"] * 5


def test_request_lead_must_be_shorter_than_a_period(capsys, tmp_path):
    code, _, err = run_cli(capsys, "run", "hold", "--rig", ROOT / "rigs" / "gimbal-quad.toml", "--out", tmp_path / "a.mcap",
                           "--set", "request_lead_us=2000")
    assert code == 2 and "request_lead_us" in err and not (tmp_path / "a.mcap").exists()


def test_emulated_hold_with_a_request_lead_runs_on_prepared_requests(capsys, tmp_path):
    """With the I/O board asked 1.2 ms ahead of each 2-ms cycle (``prepare``), the run completes on the replies to
    those early requests: nearly every cycle gets its SAMPLE (the cycle itself sends none then), and the board
    latched each one about the lead earlier before the host read it than without a lead (board time vs host
    time: the offset between the two clocks cancels in the comparison)."""
    rig = ROOT / "rigs" / "gimbal-quad.toml"
    attempts = []
    # a pair on a host busy with the other test worker can have its replies read a cycle late, or miss some (seen:
    # 221 SAMPLEs in 284 cycles): each attempt is judged whole, and one of three must pass
    for attempt in range(3):
        waits, counts = {}, []
        for lead in (0, 1200):
            out = tmp_path / f"lead{lead}-{attempt}.mcap"
            summary = run_cli_json(capsys, "run", "hold", "--rig", rig, "--backend", "emulated", "--out", out, *stall_tolerant(rig),
                                   "--set", "experiment.hold.duration_s=1", "--set", f"request_lead_us={lead}")
            assert summary["stop_reason"] == "completed"
            board = summary["device_stats"]["ioboard"]
            counts.append(board["samples"] >= 0.9 * summary["cycles"] and board["timeouts"] <= 0.1 * summary["cycles"])
            samples = logread.read(out).channel("/devices/ioboard/sample")
            waits[lead] = np.median(np.asarray(samples.column("t_ns")) - np.asarray(samples.column("t_device_ns")))
        attempts.append((all(counts), waits[1200] - waits[0]))  # ns: the replies waited for the cycle, ~1 ms longer
        if attempts[-1][0] and attempts[-1][1] > 600_000:
            break
    assert any(complete and difference > 600_000 for complete, difference in attempts), attempts


def test_a_pinned_loops_helpers_are_placed_off_its_cpus(tmp_path):
    """Loop pinned to the last CPU: the device emulators run on the others (niced to -10 where permitted); the log
    writer too, unless the loop is SCHED_FIFO next to emulators — then it takes the loop's idle time on its CPU."""
    from rig import config
    from rig.backends import open_backend
    from rig.logfile import LogWriter

    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        pytest.skip("needs two CPUs")
    loop_cpu, others = {cpus[-1]}, set(cpus[:-1])
    cfg, doc = config.load(ROOT / "rigs" / "gimbal-quad.toml")
    for fifo, writer_cpus in ((0, others), (80, loop_cpu)):
        settings = realtime.RealtimeSettings(cpus=(cpus[-1],), fifo_priority=fifo)
        log = LogWriter(tmp_path / f"placed-{fifo}.mcap")
        with open_backend("emulated", cfg, doc) as backend:
            refused = realtime.place_helpers(backend.emulator_pid, log.pid, settings)
            assert all("niceness" in m for m in refused)  # CPU placement of one's own children is always permitted
            assert os.sched_getaffinity(backend.emulator_pid) == others
            if os.geteuid() == 0:  # lowering a niceness needs CAP_SYS_NICE
                assert not refused and os.getpriority(os.PRIO_PROCESS, backend.emulator_pid) == realtime.HELPER_NICENESS
            assert os.sched_getaffinity(log.pid) == writer_cpus
        log.close()
    unpinned = LogWriter(tmp_path / "unpinned.mcap")
    assert realtime.place_helpers(None, unpinned.pid, realtime.RealtimeSettings(fifo_priority=80)) == []
    assert os.sched_getaffinity(unpinned.pid) == set(cpus)  # no CPUs asked for: nothing moves
    unpinned.close()


def test_a_loop_that_skips_ticks_still_ends_at_its_last_tick():
    """An overrun skips the ticks it missed; the loop still ends at ``end_ns``, never past it, and ``ticks`` counts
    the schedule it spanned — also when the overrun runs over the end itself (only the ticks up to it count). The
    slow cycle is the first at or after ``slow_from_ns`` (the shared machine may skip a tick of its own)."""
    from rig.loop import run

    period = 2_000_000
    for slow_from_ns in (6_000_000, 18_000_000):
        starts: list[int] = []
        slow: list[int] = []

        def cycle(k, t_ns):
            starts.append(t_ns)
            if t_ns >= slow_from_ns and not slow:
                slow.append(t_ns)
                time.sleep(0.007)  # 3.5 periods: the next three ticks are missed
            return True

        stats = run(WallClock(0), period, cycle, end_ns=20_000_000)
        assert max(starts) <= 20_000_000 and all(t % period == 0 for t in starts)
        assert stats.ticks == 11 == stats.cycles + stats.skipped_ticks
        if not slow:  # the host stalled the loop past every tick from slow_from_ns (CI, once): all of them skipped
            assert max(starts) < slow_from_ns and stats.skipped_ticks >= (20_000_000 - slow_from_ns) // period + 1
            continue
        assert stats.skipped_ticks >= 3 or slow[0] >= 16_000_000  # (an overrun at the end skips only what is left)
        if slow[0] >= 16_000_000:
            assert starts[-1] == slow[0]  # its overrun reached past the end: it was the last cycle


def test_a_loops_wall_time_runs_from_its_start_not_from_the_collection_before_it(monkeypatch):
    """``wall_s`` (and so a run's ``speed_x``) times the loop from its t = 0: the full collection before it (~20 ms
    in a gimbal run, a tenth of a short lockstep run's wall time) is start-up, as the imports are."""
    import gc

    from rig import loop
    from rig.clock import VirtualClock

    collect = gc.collect

    def slow_collect(*generation: int) -> int:
        if not generation:  # the full collection before the loop
            time.sleep(0.2)
        return collect(*generation)

    monkeypatch.setattr(loop.gc, "collect", slow_collect)
    stats = loop.run(VirtualClock(), 1_000_000, lambda k, t_ns: True, max_cycles=10)
    assert stats.cycles == 10 and stats.wall_s < 0.2


def test_a_loop_given_its_ticks_runs_those_alone_counts_the_others_skipped_and_every_tick_after_them():
    """A replay's loop runs its source's logged cycles: ticks 0, 1, 5, 6 of a 1-ms schedule (3 skipped), and not
    past the plan's end (tick 9, of end_ns = 8 ms, is not run). A plan longer than its ticks runs every tick after the
    last (its replay devices go stale there): it ended with the log, and a replay planning more than was logged said
    completed."""
    from rig import loop
    from rig.clock import VirtualClock

    seen: list[int] = []
    stats = loop.run(VirtualClock(), 1_000_000, lambda k, t_ns: seen.append(t_ns) is None, end_ns=8_000_000,
                     ticks=[0, 1, 5, 6, 9])
    assert seen == [0, 1_000_000, 5_000_000, 6_000_000]
    assert (stats.cycles, stats.skipped_ticks, stats.ticks) == (4, 3, 7)
    seen.clear()
    stats = loop.run(VirtualClock(), 1_000_000, lambda k, t_ns: seen.append(t_ns) is None, end_ns=5_000_000, ticks=[0, 2])
    assert seen == [0, 2_000_000, 3_000_000, 4_000_000, 5_000_000] and stats.skipped_ticks == 1


def test_an_emulated_run_that_stalls_ends_on_its_plan_and_reports_the_time_it_spanned(capsys, tmp_path):
    """A 0.1-s host stall at 0.5 s of a 1-s hold (limits raised so it trips nothing): the ~50 ticks it cost are
    skipped, not appended, so the last cycle is still at 1.0 s and the run's duration is 1.002 s (501 ticks)."""
    rig = ROOT / "rigs" / "gimbal-quad.toml"
    out = tmp_path / "stall.mcap"
    summary = run_cli_json(capsys, "run", "hold", "--rig", rig, "--backend", "emulated", "--out", out, *stall_tolerant(rig),
                           "--set", "experiment.hold.duration_s=1", "--fault", "loop.stall@0.5:0.1")
    assert summary["stop_reason"] == "completed"
    timing = summary["timing"]
    assert timing["skipped_ticks"] >= 45 and timing["ticks"] == 501 == summary["cycles"] + timing["skipped_ticks"]
    assert summary["duration_s"] == pytest.approx(501 / 500.0)
    t_ns = np.asarray(logread.read(out).channel("/loop/timing").column("t_ns"))
    assert t_ns[-1] <= 1_000_000_000 and len(t_ns) == summary["cycles"]


class SlowToUnlock:
    """libc whose ``mlockall`` is granted (nothing locked) and whose ``munlockall`` takes ``release_s`` (~25 ms here)."""

    def __init__(self, release_s: float) -> None:
        self.release_s = release_s
        self.released_at: float | None = None

    def mlockall(self, _flags: int) -> int:
        return 0

    def munlockall(self) -> int:
        time.sleep(self.release_s)
        self.released_at = time.monotonic()
        return 0


def test_releasing_mlockall_after_the_loop_is_not_a_loop_stall(tmp_path, capsys, monkeypatch) -> None:
    """``munlockall`` at the loop's end ran while the host watchdog still watched: every ``--mlock`` run logged
    "loop_stall: no loop cycle for 26 ms" after its last cycle. The watchdog stops as the loop ends, before the
    real-time settings are released (here a release longer than the 500-ms limit)."""
    libc = SlowToUnlock(0.7)
    monkeypatch.setattr(realtime, "_libc", lambda: libc)
    out = tmp_path / "mlock.mcap"
    summary = run_cli_json(capsys, "run", "hold", "--rig", ROOT / "rigs" / "gimbal-quad.toml", "--backend", "emulated", "--out", out,
                           "--set", "experiment.hold.duration_s=0.5", *stall_tolerant(ROOT / "rigs" / "gimbal-quad.toml"), "--mlock")
    events = [r for _, r in logread.read(out).channel("/events").messages]
    assert summary["stop_reason"] == "completed" and libc.released_at is not None
    assert "loop_stall" not in [e["kind"] for e in events]
    assert logread.read(out).meta("timing")["memory_locked"] is True


def test_the_collector_restored_after_the_loop_is_not_a_loop_stall(tmp_path, capsys, monkeypatch) -> None:
    """The garbage collector was unfrozen and re-enabled (and the loop's timing summed up) while the host watchdog
    still watched: completed emulated gimbal runs on a loaded host logged "loop_stall: no loop cycle for 12 ms" after
    their last cycle (a README audit). The watchdog now stops first (here an unfreeze longer than the 500-ms limit)."""
    import gc

    from rig import loop

    unfreeze = gc.unfreeze

    def slow_unfreeze() -> None:
        time.sleep(0.7)
        unfreeze()

    monkeypatch.setattr(loop.gc, "unfreeze", slow_unfreeze)
    out = tmp_path / "gc.mcap"
    summary = run_cli_json(capsys, "run", "hold", "--rig", ROOT / "rigs" / "gimbal-quad.toml", "--backend", "emulated", "--out", out,
                           "--set", "experiment.hold.duration_s=1.5", *stall_tolerant(ROOT / "rigs" / "gimbal-quad.toml"))
    events = [r for _, r in logread.read(out).channel("/events").messages]
    assert summary["stop_reason"] == "completed"
    assert "loop_stall" not in [e["kind"] for e in events]
