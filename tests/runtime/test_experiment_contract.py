"""The experiment contract: plans checked against the rig before anything moves; early end, abort, events, prompts."""

from __future__ import annotations

import json
import os
import time

import pytest

from experiments.base import EXPERIMENTS
from experiments.sweep import SweepExperiment, SweepParams
from plants import registry
from rig import config, logread, session
from rig.commands.run import build_experiment
from rig.errors import ConfigError
from rig.plancheck import nyquist_limit_hz
from rig.runcontrol import Control
from tests.conftest import HELICOPTER, ROOT, run_cli, set_args

GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
FAST = ["plant.model=linear", "plant.num=[400.0]", "plant.den=[1.0, 8.0, 400.0]"]
PARAMS = SweepParams(freq_hz=[5.0], amplitude=0.5, periods=2, settle_s=0.5, approach_s=0.1)


def test_nyquist_limit_has_its_margin() -> None:
    assert nyquist_limit_hz(100.0) == pytest.approx(40.0)


@pytest.mark.parametrize(
    ("rig", "assignments", "message"),
    [
        (HELICOPTER, ["experiment.freq_hz=[0.05, 41.0]"],
         "experiment.sweep.freq_hz[1]: 41 Hz is above 40 Hz (0.8 × Nyquist of the 100-Hz loop)"),
        (HELICOPTER, ["experiment.amplitude=7.0"],
         "experiment.sweep.amplitude: command range of motor [-6.8268, 7.1732] leaves its limits [-6, 6]"),
        # the offset itself out of range: it named amplitude, whose span around the offset is checked too
        (HELICOPTER, ["experiment.offset=100.0"], "experiment.sweep.offset: command range of motor [0, 100] leaves its limits [-6, 6]"),
        (GIMBAL_QUAD, ["limits.roll.max=0.05", "experiment.hold.reference_rad=[0.1, 0.0, 0.0]"],
         "experiment.hold.reference_rad: reference range of roll [0.1, 0.1] leaves its limits [-0.2618, 0.05]"),
        (GIMBAL_QUAD, ["limits.motor1.max=1500"],
         "experiment.hold.throttle_us: command range of motor1 [1520, 1520] leaves its limits [1000, 1500]"),
    ],
)
def test_a_plan_that_fails_a_check_is_refused_with_one_line_and_no_log(tmp_path, capsys, rig, assignments, message) -> None:
    out = tmp_path / "never.mcap"
    experiment = "hold" if rig == GIMBAL_QUAD else "sweep"
    code, _, err = run_cli(capsys, "run", experiment, "--rig", rig, "--out", out, *set_args(assignments))
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.strip().endswith(message)
    assert not out.exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        # the gimbal's plant for the helicopter's staircase: it "settled" at 0.0 ± 0.0 after 0.01 s, completed
        (["run", "staircase", "--rig", HELICOPTER, "--plant", GIMBAL_QUAD, "--set", "experiment.levels=[0.2]"],
         "plant.model: 'gimbal' has no input 'motor', a channel the experiment drives (its inputs: motor1, motor2, "
         "motor3, motor4): in simulation it would drive nothing"),
        (["run", "sweep", "--rig", HELICOPTER, "--set", "plant.model=linear", "--set", "plant.output=travel"],
         "plant.model: 'linear' has no output 'elevation', a channel the experiment reads (its outputs: travel): in "
         "simulation it would read 0"),
        # an open-loop replay against it completed with every replayed sensor exactly 0 and a fit of -82 %
        (["replay", ROOT / "logs" / "helicopter-landing.mcap", "--plant", GIMBAL_QUAD],
         "plant.model: 'gimbal' has no input 'motor', a channel the experiment drives (its inputs: motor1, motor2, "
         "motor3, motor4): in simulation it would drive nothing"),
    ],
)
def test_a_simulated_plant_without_a_signal_the_experiment_uses_is_refused(tmp_path, capsys, argv, message) -> None:
    out = tmp_path / "never.mcap"
    code, _, err = run_cli(capsys, *argv, "--out", out)
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.strip().endswith(message), err
    assert not out.exists()


def test_max_duration_caps_the_plan_and_names_the_option(tmp_path, capsys) -> None:
    out = tmp_path / "never.mcap"
    code, _, err = run_cli(capsys, "run", "hold", "--rig", GIMBAL_QUAD, "--out", out, "--max-duration", "10")
    assert code == 2 and err.strip().endswith("experiment.hold.duration_s: plans 20 s, more than --max-duration 10 s")
    for text in ("nan", "abc"):  # not a number: it had said "invalid _positive_seconds value: 'abc'"
        with pytest.raises(SystemExit) as exit_info:
            run_cli(capsys, "run", "hold", "--rig", GIMBAL_QUAD, "--out", out, "--max-duration", text)
        assert exit_info.value.code == 2
        assert f"argument --max-duration: must be a finite number of seconds > 0, got {text!r}" in capsys.readouterr().err
    assert not out.exists()


def test_session_checks_the_plan_itself_for_api_callers(tmp_path) -> None:
    cfg, doc = config.load(HELICOPTER, FAST)
    experiment = SweepExperiment(SweepParams(freq_hz=[45.0], amplitude=0.5, settle_s=0.5), registry.build(cfg.plant))
    with pytest.raises(ConfigError, match=r"^experiment.sweep.freq_hz\[0\]: 45 Hz is above 40 Hz"):
        session.run(cfg, doc, experiment, "lockstep", str(tmp_path / "x.mcap"))
    assert not (tmp_path / "x.mcap").exists()


class Talking(SweepExperiment):
    """A sweep that logs an event and a re-plan, then ends early (``finish``) or aborts at ``at_s``."""

    at_s = 0.3
    ending = "finish"

    def step(self, t_s, sensors):
        commands, record = super().step(t_s, sensors)
        if t_s == 0.1:
            self.control.event("info", "note", "a tenth of a second in")
            self.control.replan({"freq_hz": [5.0], "why": "test"})
        if t_s >= self.at_s:
            getattr(self.control, self.ending)(f"{self.ending} at {t_s:g} s")
        return commands, record


def run_talking(tmp_path, ending: str):
    cfg, doc = config.load(HELICOPTER, FAST)
    experiment = Talking(PARAMS, registry.build(cfg.plant))
    experiment.ending = ending
    out = tmp_path / f"{ending}.mcap"
    return session.run(cfg, doc, experiment, "lockstep", str(out)), logread.read(out)


def test_an_experiment_can_end_early_and_its_events_are_logged_at_their_times(tmp_path) -> None:
    summary, log = run_talking(tmp_path, "finish")
    assert (summary.stop_reason, summary.stop_detail, summary.cycles) == ("completed", "finish at 0.3 s", 31)
    events = {record["kind"]: record for _, record in log.channel("/events").messages}
    assert events["note"]["t_ns"] == 100_000_000 and events["note"]["message"] == "a tenth of a second in"
    assert events["replan"]["message"] == '{"freq_hz": [5.0], "why": "test"}'
    assert events["finish"]["t_ns"] == 300_000_000
    assert log.meta("metrics")["metrics"]["recorded_s"] == summary.metrics["recorded_s"]
    checked = log.meta("experiment")["checked_plan"]
    assert checked["frequencies"] == [{"key": "experiment.sweep.freq_hz[0]", "hz": 5.0}]
    assert checked["excitation"]["injection"] == "actuator"


def test_an_abort_writes_safe_values_on_its_cycle_and_stops_as_aborted(tmp_path) -> None:
    summary, log = run_talking(tmp_path, "abort")
    assert (summary.stop_reason, summary.stop_detail) == ("aborted", "abort at 0.3 s")
    commands = log.channel("/commands")
    motor = commands.column("motor_V")[logread.cycle_rows(commands)]
    assert len(motor) == 31 and motor[-1] == 0.0 and motor[-2] != 0.0


def test_cli_exit_code_and_json_of_an_aborted_run(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setitem(EXPERIMENTS, "sweep", "tests.runtime.test_experiment_contract:AbortingAt")
    out = tmp_path / "a.mcap"
    code, stdout, _ = run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--out", out, *sum((["--set", a] for a in FAST), []), "--json")
    summary = json.loads(stdout)
    assert code == 1 and summary["stop_reason"] == "aborted" and summary["log"] == str(out) and "recorded_s" in summary["metrics"]


class AbortingAt(Talking):
    """``Talking`` that aborts (used through the registry by the CLI test)."""

    ending = "abort"


def test_prompt_in_simulation_is_confirmed_at_once_and_logged() -> None:
    control = Control("lockstep", 100.0, lambda: 1.25)
    prompt = control.prompt("hang the load now")
    assert prompt.confirmed and prompt.t_confirmed_s == 1.25
    assert [e[2] for e in control.events] == ["operator_prompt", "operator_confirmed"]


def test_prompt_on_the_bench_waits_for_the_operator_and_logs_when_they_confirmed() -> None:
    read, write = os.pipe()
    now = [2.0]
    with os.fdopen(read, "r") as operator:
        control = Control("bench", 100.0, lambda: now[0], operator=operator)
        prompt = control.prompt("hang the load now")
        time.sleep(0.05)
        assert not prompt.confirmed  # the loop goes on meanwhile
        now[0] = 7.5
        os.write(write, b"\n")
        deadline = time.monotonic() + 5.0
        while not prompt.confirmed and time.monotonic() < deadline:
            time.sleep(0.005)
        os.close(write)
    assert prompt.confirmed and prompt.t_confirmed_s == 7.5
    assert [(e[0], e[2]) for e in control.events] == [(2.0, "operator_prompt"), (7.5, "operator_confirmed")]


def test_closed_operator_input_aborts_the_run() -> None:
    read, write = os.pipe()
    os.close(write)
    with os.fdopen(read, "r") as operator:
        control = Control("bench", 100.0, lambda: 3.0, operator=operator)
        prompt = control.prompt("hang the load now")
        deadline = time.monotonic() + 5.0
        while control.stop is None and time.monotonic() < deadline:
            time.sleep(0.005)
    assert not prompt.confirmed and control.stop == ("aborted", "operator input closed before confirming 'hang the load now'")


def test_build_experiment_checks_channels_and_plan_together() -> None:
    cfg, _ = config.load(GIMBAL_QUAD, ["experiment.hold.duration_s=1e7"])
    with pytest.raises(ConfigError, match="more than --max-duration"):
        build_experiment("hold", cfg)
