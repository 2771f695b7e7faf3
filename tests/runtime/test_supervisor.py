"""The supervisor, envelope and host watchdog with injected time; e-stop from a second terminal, latched."""

from __future__ import annotations

import json
import math
import re
import threading
import time
from pathlib import Path

import pytest

from drivers.device import Alarm
from experiments.base import EXPERIMENTS
from experiments.sweep import SweepExperiment
from rig import config, estop, logread
from rig.config import Limit
from rig.errors import ConfigError
from rig.safety import Envelope
from rig.supervisor import State, StreamPolicy, Supervisor
from rig.watchdog import HostWatchdog, stall_limit_s
from tests.conftest import HELICOPTER, ROOT, run_cli, stall_tolerant
from tests.runtime.test_signals import start, wait_for_rows

LIMITS = {"roll": Limit(-0.26, 0.26, rate_max=2.0), "motor": Limit(0.0, 6.0, slew_max=10.0)}
POLICIES = {"board": StreamPolicy(0.010, 0.020, 0.050), "imu": StreamPolicy(0.030, None, 0.060)}
FRESH = {"board": 0.001, "imu": 0.005}
QUIET: dict[str, list[Alarm]] = {"board": [], "imu": []}


def supervisor(timeout_s: float = 1.0) -> Supervisor:
    return Supervisor(POLICIES, Envelope(LIMITS), timeout_s)


def armed() -> Supervisor:
    sup = supervisor()
    assert sup.step(0.0, FRESH, QUIET, [("roll", 0.0)]).action == "run" and sup.state is State.ARMED
    return sup


def test_arms_on_the_first_cycle_every_check_passes() -> None:
    sup = supervisor()
    decision = sup.step(0.0, FRESH, QUIET, [("roll", 0.1)])
    assert (decision.action, sup.state) == ("run", State.ARMED)
    assert decision.events == (("info", "armed", "armed at 0.000 s: every pre-arm check passed"),)


@pytest.mark.parametrize(
    ("ages", "alarms", "sensors", "failure"),
    [
        ({"board": 0.001, "imu": None}, QUIET, [("roll", 0.0)], "imu: no sample yet"),
        ({"board": 0.015, "imu": 0.005}, QUIET, [("roll", 0.0)], "board: newest sample 15.0 ms old (warn_ms 10)"),
        (FRESH, QUIET, [("roll", 0.3)], "roll = 0.3 outside [-0.26, 0.26]"),
        (FRESH, QUIET, [("roll", math.nan)], "roll = nan outside [-0.26, 0.26]"),
        # every channel outside its limits, not only the first (the README's "naming every failed check")
        (FRESH, QUIET, [("roll", 0.3), ("motor", 7.0)], "roll = 0.3 outside [-0.26, 0.26]; motor = 7 outside [0, 6]"),
        ({"board": 0.001, "imu": None}, QUIET, [("roll", 0.3), ("motor", 7.0)],
         "imu: no sample yet; roll = 0.3 outside [-0.26, 0.26]; motor = 7 outside [0, 6]"),
        (FRESH, {"board": [Alarm("estop", "the hardware emergency stop is pressed")], "imu": []}, [("roll", 0.0)],
         "board: the hardware emergency stop is pressed"),
    ],
)
def test_each_prearm_check_keeps_it_disarmed_and_names_itself_at_the_timeout(ages, alarms, sensors, failure) -> None:
    sup = supervisor(timeout_s=0.5)
    assert sup.step(0.0, ages, alarms, sensors).action == "safe"
    assert sup.step(0.499, ages, alarms, sensors).action == "safe" and sup.state is State.DISARMED
    decision = sup.step(0.5, ages, alarms, sensors)
    assert decision.action == "safe" and sup.state is State.TRIPPED
    assert decision.trip.reason == "prearm_failed" and decision.trip.detail == f"not armed within 0.5 s: {failure}"


def test_a_plan_that_ends_before_the_run_armed_is_a_prearm_failure_not_a_completed_run(tmp_path, capsys) -> None:
    """Shorter than the 1-s pre-arm timeout, a run whose checks never passed ended ``completed``, exit 0, metrics
    null: its experiment never ran. Now ``prearm_failed`` names the checks that were failing when the plan ended."""
    sup = supervisor(timeout_s=1.0)
    assert sup.step(0.0, FRESH, QUIET, [("roll", 0.3)]).action == "safe"
    trip = sup.unarmed_end(0.5)
    assert (trip.reason, trip.detail) == ("prearm_failed", "the plan ended at 0.500 s before the run armed: roll = 0.3 outside [-0.26, 0.26]")
    assert armed().unarmed_end(0.5) is None
    summary = json.loads(run_cli(capsys, "run", "hold", "--rig", ROOT_GIMBAL, "--out", tmp_path / "x.mcap", "--json",
                                 "--set", "experiment.duration_s=0.5", "--set", "plant.noise_std=5.0")[1])  # encoders read far out
    assert summary["stop_reason"] == "prearm_failed" and summary["stop_detail"].startswith("the plan ended at 0.500 s before the run armed: roll = ")
    events = [r for _, r in logread.read(tmp_path / "x.mcap").channel("/events").messages]
    assert not any(e["kind"] == "armed" for e in events) and any(e["kind"] == "prearm_failed" for e in events)


def test_a_late_stream_arms_once_it_arrives() -> None:
    sup = supervisor()
    assert sup.step(0.0, {"board": 0.001, "imu": None}, QUIET, []).action == "safe"
    assert sup.step(0.03, FRESH, QUIET, []).action == "run" and sup.state is State.ARMED


def test_stream_actions_are_ordered_warn_then_hold_then_disarm() -> None:
    sup = armed()
    warn = sup.step(0.1, {"board": 0.011, "imu": 0.005}, QUIET, [])
    assert warn.action == "run" and [e[1] for e in warn.events] == ["stream_late"]
    assert sup.step(0.102, {"board": 0.013, "imu": 0.005}, QUIET, []).events == ()  # one event per episode
    assert sup.step(0.11, {"board": 0.021, "imu": 0.005}, QUIET, []).action == "hold"
    assert sup.step(0.12, {"board": 0.001, "imu": 0.005}, QUIET, []).action == "run"  # fresh again: running
    assert [e[1] for e in sup.step(0.13, {"board": 0.012, "imu": 0.005}, QUIET, []).events] == ["stream_late"]  # new episode
    tripped = sup.step(0.2, {"board": 0.051, "imu": 0.005}, QUIET, [])
    assert tripped.action == "safe" and tripped.trip.reason == "device_stale"
    assert tripped.trip.detail == "board: no sample for 51.0 ms (stale_ms 50)"


def test_a_stream_without_hold_goes_from_warning_to_disarm() -> None:
    sup = armed()
    assert sup.step(0.1, {"board": 0.001, "imu": 0.059}, QUIET, []).action == "run"
    assert sup.step(0.2, {"board": 0.001, "imu": 0.061}, QUIET, []).trip.reason == "device_stale"


@pytest.mark.parametrize(("kind", "reason"), [("estop", "estop"), ("board_watchdog", "board_watchdog"), ("stream_silent", "device_stale")])
def test_an_alarm_trips_an_armed_run_with_its_reason(kind, reason) -> None:
    sup = armed()
    decision = sup.step(0.5, FRESH, {"board": [Alarm(kind, "it happened")], "imu": []}, [])
    assert decision.trip.reason == reason and decision.trip.detail == "board: it happened"


def test_a_trip_is_latched_until_an_explicit_rearm_which_runs_the_prearm_checks_again() -> None:
    sup = armed()
    assert sup.step(0.1, FRESH, QUIET, [("roll", 0.5)]).trip.reason == "envelope_trip"
    for t in (0.2, 5.0, 100.0):  # everything healthy again: still tripped
        assert sup.step(t, FRESH, QUIET, [("roll", 0.0)]).action == "safe" and sup.state is State.TRIPPED
    sup.rearm(100.0)
    assert sup.state is State.DISARMED and sup.trip is None
    assert sup.step(100.01, FRESH, QUIET, [("roll", 0.0)]).action == "run" and sup.state is State.ARMED


def test_disarm_makes_outputs_safe_until_armed_again() -> None:
    sup = armed()
    sup.disarm(1.0)
    assert sup.step(1.0, {"board": 0.001, "imu": None}, QUIET, []).action == "safe"
    assert sup.step(1.01, FRESH, QUIET, []).action == "run"


def test_rate_limit_trips_on_a_fast_motion_but_not_on_a_slow_stream_changing_every_fifth_cycle() -> None:
    env = Envelope(LIMITS)
    for k in range(50):  # 1.5 rad/s seen as a new sample every 5 cycles of 2 ms (7.5 rad/s if taken per cycle)
        assert env.check([("roll", 0.015 * (k // 5))], k * 0.002) is None
    assert env.check([("roll", 0.0)], 1.0) is None  # back at 0 after 0.91 s still: -0.15 rad/s
    trips = [env.check([("roll", 0.005 * k)], 1.0 + 0.002 * k) for k in range(1, 7)]  # 2.5 rad/s from 1.0 s on
    # each rate spans the latest change at least 5 ms before: the one at 0.09 s until 1.005 s, then 1.0 s's
    assert trips[:2] == [None] * 2, [t.message() for t in trips if t]
    assert trips[2] is not None and trips[2].message() == "roll moving at 2.5/s, beyond rate_max 2/s"  # 0.015 rad in 6 ms
    assert trips[5] is trips[2]  # latched


def test_a_rate_spans_the_window_so_bunched_arrivals_and_a_count_over_them_do_not_trip() -> None:
    """The run that tripped (an SLCAN encoder, a loaded host, the arm moving at ~1 rad/s, 4096 counts a turn, timed by
    arrival): nothing came for 9 ms, then position 75 at 201.07 ms and 69 at 202.88 ms (queued frames): 6 counts over
    1.8 ms read as 5.1 rad/s against rate_max 5. Over the 5-ms window the rate is the arm's."""
    count = 2 * math.pi / 4096
    changes = [(0.177832435, 84), (0.182130896, 83), (0.187716367, 79), (0.192069800, 77), (0.201071776, 75), (0.202877640, 69)]
    windowed = Envelope({"pitch": Limit(-1.0, 1.0, rate_max=5.0)})
    between_changes = Envelope({"pitch": Limit(-1.0, 1.0, rate_max=5.0, rate_window_ms=0.0)})
    trips = []
    for t, position in changes:
        assert windowed.check([("pitch", position * count)], t) is None
        trips.append(between_changes.check([("pitch", position * count)], t))
    assert trips[:-1] == [None] * 5 and trips[-1].rate == pytest.approx(-6 * count / (0.202877640 - 0.201071776))  # 5.1
    (name, rate), = windowed.observe(0.2045, [("pitch", 68 * count)])  # from 192.07 ms's change, the latest 5 ms old
    assert name == "pitch" and rate == pytest.approx(-9 * count / (0.2045 - 0.192069800))  # 1.1 rad/s


def test_no_rate_is_judged_until_a_change_is_a_window_old_and_a_clock_that_steps_back_starts_again() -> None:
    env = Envelope({"roll": Limit(-1.0, 1.0, rate_max=2.0, rate_window_ms=20.0)})
    assert env.observe(0.0, [("roll", 0.0)]) == []
    assert env.observe(0.005, [("roll", 0.1)]) == [] and env.observe(0.019, [("roll", 0.2)]) == []  # 5 ms, 19 ms: too soon
    assert env.observe(0.021, [("roll", 0.3)]) == [("roll", pytest.approx(0.3 / 0.021))]
    assert env.observe(0.010, [("roll", 0.4)]) == []  # back in time (a device clock restarted): no span to judge
    assert env.observe(0.025, [("roll", 0.5)]) == [] and env.observe(0.030, [("roll", 0.6)]) == [("roll", pytest.approx(10.0))]  # 20 ms in floats


def test_slew_limit_steps_the_command_and_nan_goes_safe_at_once() -> None:
    env = Envelope(LIMITS)
    assert env.clamp("motor", 5.0, 0.0, previous=0.0, dt_s=0.01) == (0.1, True)  # 10 V/s × 10 ms
    assert env.clamp("motor", 0.15, 0.0, previous=0.1, dt_s=0.01) == (0.15, False)
    assert env.clamp("motor", math.nan, 0.0, previous=3.0, dt_s=0.01) == (0.0, True)
    assert env.clamp("motor", 9.0, 0.0, previous=5.99, dt_s=1.0) == (6.0, True)  # the range still binds


ROOT_GIMBAL = HELICOPTER.parent / "gimbal-quad.toml"


def test_stream_policy_defaults_and_rig_file_ordering() -> None:
    assert StreamPolicy.for_device(0.06, None, None) == StreamPolicy(0.03, None, 0.06)
    assert StreamPolicy.for_device(0.06, 10.0, 40.0) == StreamPolicy(0.01, 0.04, 0.06)
    # a hold and no warn_ms: the warning comes at half the hold's age (half the staleness, 100 ms, came after a 30-ms hold)
    assert StreamPolicy.for_device(0.2, None, 30.0) == StreamPolicy(0.015, 0.03, 0.2)
    with pytest.raises(ConfigError, match=r"devices\.imu\.hold_ms: must be below stale_ms \(60\)"):
        config.load(ROOT_GIMBAL, ["devices.imu.hold_ms=60"])
    with pytest.raises(ConfigError, match=r"limits\.roll\.rate_max: must be > 0.0"):
        config.load(ROOT_GIMBAL, ["limits.roll.rate_max=-1"])


def test_host_watchdog_fires_once_after_its_limit_with_injected_time() -> None:
    now = [0.0]
    fired = []
    done = threading.Event()
    dog = HostWatchdog(0.02, lambda silent: (fired.append(silent), done.set()), now_s=lambda: now[0])
    dog.start()
    for k in range(1, 20):  # cycling: kicked every 2 ms of injected time
        now[0] = k * 0.002
        dog.kick()
        time.sleep(0.002)
    assert not dog.fired
    now[0] = 0.038 + 0.025  # then silent for 25 ms
    assert done.wait(2.0)
    dog.stop()
    assert dog.fired and fired == [pytest.approx(0.025)]
    assert stall_limit_s(0.002, None) == 0.010 and stall_limit_s(0.01, None) == pytest.approx(0.03) and stall_limit_s(0.002, 50.0) == 0.05


def test_latch_and_clear(private_state_dir) -> None:
    assert estop.latched("x") is None
    estop.latch("x", "rig estop")
    assert estop.latched("x")["reason"] == "rig estop"
    assert estop.clear("x") and not estop.clear("x")


def test_rig_estop_from_another_terminal_stops_the_run_safely_and_latches_the_rig(tmp_path, capsys) -> None:
    process, out = start(tmp_path, "emulated")
    wait_for_rows(out, 100, process)
    code, printed, _ = run_cli(capsys, "estop", "--rig", HELICOPTER)
    assert code == 0 and f"e-stop sent to rig run pid {process.pid}" in printed
    stdout, stderr = process.communicate(timeout=30)
    summary = json.loads(stdout)
    assert process.returncode == 1 and summary["stop_reason"] == "estop" and summary["stop_detail"].startswith("rig estop at t = ")
    log = logread.read(out)
    assert log.finalized
    events = [r for _, r in log.channel("/events").messages]
    assert [e["kind"] for e in events][-3:] == ["estop", "outputs_safe", "stop"]
    commands = log.channel("/commands")
    t_last = commands.times_ns()[-1]
    assert events[-3]["t_ns"] - t_last <= 3 * 10_000_000  # stopped at the next cycle boundary (100-Hz loop) …
    assert events[-2]["t_ns"] >= events[-3]["t_ns"]  # … then the outputs were made safe
    refused = tmp_path / "refused.mcap"
    code, _, err = run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--backend", "emulated", "--out", refused)
    assert code == 2 and "helicopter-3dof is e-stopped since" in err and "`rig estop --clear --rig" in err and not refused.exists()
    code, printed, _ = run_cli(capsys, "estop", "--clear", "--rig", HELICOPTER)
    assert code == 0 and printed.strip() == "helicopter-3dof: re-armed (latch cleared)"
    assert estop.latched("helicopter-3dof") is None


GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
SHORT_HOLD = ("hold", "--rig", GIMBAL_QUAD, "--backend", "emulated", "--set", "experiment.hold.duration_s=0.5")


def test_a_state_folder_that_cannot_be_written_refuses_a_real_time_run_in_one_line(tmp_path, capsys, monkeypatch) -> None:
    """A run ``rig estop`` could not reach must not start; it died with a ``NotADirectoryError`` traceback. ``rig estop``
    itself says so in one line too (after signalling the runs it found)."""
    plain = tmp_path / "plain"
    plain.write_text("")
    monkeypatch.setenv("RIG_STATE_DIR", str(plain / "state"))
    out = tmp_path / "x.mcap"
    code, _, err = run_cli(capsys, "run", *SHORT_HOLD, "--out", out)
    assert code == 2 and re.fullmatch(rf"rig run: error: state folder {re.escape(str(plain / 'state'))} \(RIG_STATE_DIR\): "
                                      r"cannot write runs/\d+\.json: Not a directory", err.strip()) and not out.exists()
    code, _, err = run_cli(capsys, "estop", "--rig", GIMBAL_QUAD)
    assert code == 2 and err.strip().startswith(f"rig estop: error: state folder {plain / 'state'} (RIG_STATE_DIR): cannot")


def test_a_latch_file_that_does_not_parse_still_holds_the_rig(private_state_dir, capsys, tmp_path) -> None:
    """A damaged latch was read as no latch: the e-stopped rig ran again without its re-arm."""
    estop.latch("gimbal-quad", "rig estop")
    (private_state_dir / "estop" / "gimbal-quad.json").write_text('{"rig": "gimbal-qu')
    out = tmp_path / "x.mcap"
    code, _, err = run_cli(capsys, "run", *SHORT_HOLD, "--out", out)
    assert code == 2 and "gimbal-quad is e-stopped since (unknown)" in err and "a latch file that does not parse" in err
    assert not out.exists()
    assert estop.clear("gimbal-quad") and estop.latched("gimbal-quad") is None


def test_estop_clear_needs_a_rig(capsys) -> None:
    code, _, err = run_cli(capsys, "estop", "--clear")
    assert code == 2 and err.strip() == "rig estop: error: --clear: needs --rig: re-arming is per rig"


class Stalling(SweepExperiment):
    """A sweep whose step blocks for 1 s once, at 1 s (a stuck driver call, a page fault storm …)."""

    stalled = False

    def step(self, t_s, sensors):
        if t_s >= 1.0 and not self.stalled:
            self.stalled = True
            time.sleep(1.0)
        return super().step(t_s, sensors)


def _stalled_sweep(tmp_path, capsys, monkeypatch, *extra: str) -> tuple[int, dict, Path]:
    """The emulated helicopter sweep whose step stalls 1 s at 1 s (``Stalling``), host watchdog at 200 ms: exit code,
    summary, log."""
    monkeypatch.setitem(EXPERIMENTS, "sweep", "tests.runtime.test_supervisor:Stalling")
    out = tmp_path / "stall.mcap"
    code, stdout, _ = run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--backend", "emulated", "--out", out, "--json",
                              *stall_tolerant(HELICOPTER), "--set", "safety.loop_stall_ms=200", *extra,
                              "--set", "experiment.settle_s=1.0", "--set", "experiment.freq_hz=[1.0]", "--set", "experiment.approach_s=0.5")
    return code, json.loads(stdout), out


def test_a_stalled_loop_gets_safe_outputs_from_the_host_watchdog(tmp_path, capsys, monkeypatch) -> None:
    code, summary, out = _stalled_sweep(tmp_path, capsys, monkeypatch, "--set", "devices.ioboard.watchdog_ms=2000")
    assert code == 1 and summary["stop_reason"] == "loop_stall" and summary["stop_detail"].endswith(
        "(limit 200 ms; a busy machine stalls a loop too: [safety] loop_stall_ms sets the limit)")
    stall = [r for _, r in logread.read(out).channel("/events").messages if r["kind"] == "loop_stall"]
    assert len(stall) == 1 and stall[0]["message"].endswith("outputs made safe by the host watchdog")
    assert 1.0 + 0.2 <= stall[0]["t_ns"] * 1e-9 < 1.0 + 0.9  # detected after its limit (+ its 50-ms poll), mid-stall
    _assert_the_stalled_cycle_wrote_safe_values(out)


def _assert_the_stalled_cycle_wrote_safe_values(out) -> None:
    """The cycle that resumed after the watchdog fired wrote the safe values, not what it computed before."""
    log = logread.read(out)
    [motor] = [s for s in log.meta("channels")["specs"] if s["direction"] == "command"]
    commands = log.channel("/commands")
    cycles = logread.cycle_rows(commands)
    assert commands.column("motor_V")[cycles][-1] == motor["safe"] != commands.column("motor_V_requested")[cycles][-1]


def test_a_stall_longer_than_the_board_watchdog_stops_as_the_stall_it_was(tmp_path, capsys, monkeypatch) -> None:
    """The board's own watchdog (100 ms) trips during the 1-s stall, but the stop names its cause: the stalled loop."""
    code, summary, out = _stalled_sweep(tmp_path, capsys, monkeypatch)
    assert code == 1 and summary["stop_reason"] == "loop_stall", summary["stop_reason"]
    _assert_the_stalled_cycle_wrote_safe_values(out)


def test_a_late_cycle_does_not_inflate_a_rate_timed_by_when_its_samples_were_measured() -> None:
    """Seen in a loaded full suite: a 10-ms cycle that started 22 ms late read the arm 32 ms after the previous
    cycle had; over the scheduled 10 ms its true 7 rad/s read as 22 rad/s and tripped the run (rate_max 20).
    Timed by when each value was measured (``LatestValues.measured_at_s``), the rate is the true one."""
    limits = {"elevation": Limit(-1.0, 1.0, rate_max=20.0)}
    measured: dict[str, float] = {}
    by_measurement, by_schedule = Envelope(limits), Envelope(limits)
    trips = []
    for k in range(6):  # cycle 5 starts 22 ms late; every sample is latched 0.3 ms after its cycle starts
        t_cycle = 0.010 * k
        measured["elevation"] = t_cycle + (0.022 if k == 5 else 0.0) + 0.0003
        value = 7.0 * measured["elevation"]
        assert by_measurement.check([("elevation", value)], t_cycle, measured.__getitem__) is None
        trips.append(by_schedule.check([("elevation", value)], t_cycle))
    assert trips[:5] == [None] * 5 and trips[5].rate == pytest.approx(7.0 * 0.032 / 0.010)  # the false trip, by schedule
    measured["elevation"] += 0.010  # the next sample, 10 ms later, 0.25 rad on: a real 25 rad/s still trips
    trip = by_measurement.check([("elevation", value + 0.25)], 0.06, measured.__getitem__)
    assert trip is not None and trip.rate == pytest.approx(25.0)


def test_the_supervisor_times_rates_by_measured_at_when_given() -> None:
    """0.1 rad between cycles 10 ms apart whose samples were measured 100 ms apart: 10 rad/s by schedule, which
    trips roll's 2 rad/s, and 1 rad/s by measurement, which does not."""
    for by_measurement, reason in ((False, "envelope_trip"), (True, None)):
        sup = armed()
        now = {"roll": 1.0}
        at = now.__getitem__ if by_measurement else None
        assert sup.step(1.0, FRESH, QUIET, [("roll", 0.05)], at).trip is None  # a change (0.05 rad/s since arming)
        now["roll"] = 1.1
        decision = sup.step(1.01, FRESH, QUIET, [("roll", 0.15)], at)
        assert (decision.trip.reason if decision.trip else None) == reason


def test_values_are_timed_by_their_device_clock_when_samples_carry_one_else_by_arrival() -> None:
    from drivers.device import ChannelSpec, DeviceSample
    from rig.latest import LatestValues

    latest = LatestValues([ChannelSpec("roll", "sensor", "rad"), ChannelSpec("gyro_x", "sensor", "rad/s")])
    assert math.isnan(latest.measured_at_s("roll"))
    latest.update(DeviceSample(t_rx_ns=5_000_900_000, t_device_ns=7_000_000_000, values={"roll": 0.1}, raw={}))
    latest.update(DeviceSample(t_rx_ns=5_003_000_000, t_device_ns=None, values={"gyro_x": 0.2}, raw={}))
    assert latest.measured_at_s("roll") == pytest.approx(7.0) and latest.measured_at_s("gyro_x") == pytest.approx(5.003)
    assert latest.age_s("roll") == pytest.approx((latest.now_ns - 5_000_900_000) * 1e-9)  # ages stay on the host's clock


def test_an_estop_sent_while_a_run_is_still_starting_stops_it_before_it_opens_anything(tmp_path, capsys) -> None:
    """A run registers once its modules have loaded (~0.6 s): ``rig estop`` before that had found no run, latched
    nothing, and the run then ran to completion. Now the e-stop of every rig is noted, and the run, registering
    after it, latches its rig and stops before opening a device."""
    import os
    import signal
    import subprocess

    from tests.runtime.test_signals import RIG, _catches

    out = tmp_path / "never.mcap"
    process = subprocess.Popen([str(RIG), "run", *SHORT_HOLD, "--out", str(out), "--json"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, env=os.environ.copy())
    deadline = time.monotonic() + 30
    while not _catches(process.pid, signal.SIGTERM) and time.monotonic() < deadline:  # its main() has begun
        time.sleep(0.001)
    code, printed, _ = run_cli(capsys, "estop")
    assert code == 0 and printed.strip() == "no running rig found"  # it is still loading: not registered yet
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 2 and json.loads(stdout)["log"] is None, stderr
    assert stderr.strip().startswith("rig run: error: --rig: gimbal-quad is e-stopped since ") and stderr.strip().endswith(
        "(rig estop (sent while this run was starting)); `rig estop --clear --rig " + str(GIMBAL_QUAD) + "` re-arms it")
    assert not out.exists() and estop.latched("gimbal-quad") is not None and estop.running() == []
    # a run started after the e-stop (its latch cleared) is not stopped by it
    run_cli(capsys, "estop", "--clear", "--rig", GIMBAL_QUAD)
    code, _, err = run_cli(capsys, "run", *SHORT_HOLD, "--out", out, *stall_tolerant(GIMBAL_QUAD))
    assert code == 0, err


def test_an_estop_record_that_is_not_rig_estops_refuses_a_run_in_one_line(tmp_path, capsys, private_state_dir) -> None:
    (private_state_dir / "all.json").write_text("{not json")
    out = tmp_path / "x.mcap"
    code, _, err = run_cli(capsys, "run", *SHORT_HOLD, "--out", out)
    assert code == 2 and err.strip() == (f"rig run: error: state folder {private_state_dir} (RIG_STATE_DIR): all.json is not "
                                         "the record `rig estop` writes; remove it (or send `rig estop` again) to start a run")
    assert not out.exists() and estop.running() == []
