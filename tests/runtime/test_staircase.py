"""The staircase static map end to end: settling by the criterion, the plant's own static map back, refusals."""

from __future__ import annotations

import math

import pytest

from plants import registry
from rig import config, logread
from tests.conftest import HELICOPTER, run_cli, run_cli_json, set_args, stall_tolerant

COUNT_RAD = 2 * math.pi / 2048  # one elevation encoder count (rigs/helicopter.toml, seed 003 ch. 4)


def model_equilibrium(u: float) -> float:
    """θ̄ = b u / a2 of the range model that u falls in: the static map of the rig's plant from its equations (6.16)–(6.21)."""
    cfg, _ = config.load(HELICOPTER)
    plant = registry.build(cfg.plant)
    r = plant.params.ranges[plant.range_index(u, 0.0)]
    return r.b * u / r.a2


def test_staircase_and_staticmap_give_back_the_range_models_static_map(tmp_path, capsys) -> None:
    levels = [0.175, 0.23, 0.28, 0.34, 0.39, 0.45]  # one level in each of the six ranges
    log = tmp_path / "stairs.mcap"
    summary = run_cli_json(capsys, "run", "staircase", "--rig", HELICOPTER, "--backend", "lockstep", "--out", log,
                           "--set", "rate_hz=20", "--set", f"experiment.levels={levels}")
    assert summary["stop_reason"] == "completed" and "all 6 levels done (6 settled)" in summary["stop_detail"]
    planned_s = 2 * 10.0 + 6 * 300.0
    assert summary["duration_s"] < planned_s / 2  # ended early: each level as soon as it settled
    metrics = summary["metrics"]
    assert [lv["command"] for lv in metrics["levels"]] == levels and metrics["unsettled_levels"] == 0
    for lv in metrics["levels"]:
        # The settled mean is the model's equilibrium to within one encoder count (the count floor and what is
        # left of the lightly damped swing inside the 5-mrad tolerance).
        assert lv["mean"] == pytest.approx(model_equilibrium(lv["command"]), abs=COUNT_RAD)
        assert lv["n"] == 15.0 * 20 + 1 and lv["std"] < 0.005  # the 15-s window at 20 Hz
        assert 0 <= lv["settle_time_s"] < 300.0
    # rig staticmap reads the recorded levels (not re-detected plateaus): the same numbers, with their settle times.
    report = run_cli_json(capsys, "staticmap", log)
    assert (report["input"], report["output"]) == ("motor_V", "elevation_rad") and report["excluded"] == []
    assert [p["u"] for p in report["points"]] == levels
    assert [p["y"] for p in report["points"]] == [lv["mean"] for lv in metrics["levels"]]
    assert [p["settle_time_s"] for p in report["points"]] == [lv["settle_time_s"] for lv in metrics["levels"]]
    assert {p["source"] for p in report["points"]} == {"staircase"}
    # The events say when each level settled.
    events = [m for _, m in logread.read(log).channel("/events").messages]
    assert sum(e["kind"] == "level_settled" for e in events) == 6


def test_a_level_that_settles_on_its_first_window_holds_a_whole_window(tmp_path, capsys) -> None:
    """The first sample of a level is a cycle after its command switched, so a level settled as early as it could
    was accepted on one sample less than window_s (150 samples over 14.9 s at 10 Hz, where every other level had 151
    over 15 s). A second level at the first one's command is still from its first sample on."""
    log = tmp_path / "stairs.mcap"
    metrics = run_cli_json(capsys, "run", "staircase", "--rig", HELICOPTER, "--out", log, "--set", "rate_hz=10",
                           "--set", "experiment.levels=[0.3, 0.3]")["metrics"]
    first, second = metrics["levels"]
    assert first["settled"] and second["settled"] and [first["n"], second["n"]] == [151, 151]
    assert second["settle_time_s"] == pytest.approx(0.1)  # its first sample: one cycle in
    assert [round(lv["t_stop_s"] - lv["t_tail_start_s"], 6) for lv in (first, second)] == [15.0, 15.0]


@pytest.mark.parametrize("assignments", [["rate_hz=30"], ["experiment.window_s=15.005"]], ids=["30 Hz", "window 15.005 s"])
def test_a_window_that_is_not_a_whole_number_of_periods_settles(tmp_path, capsys, assignments) -> None:
    """The review: with the window's span measured on the samples held, a window of no whole number of periods (30 Hz:
    450 periods of 33 333 333 ns are 14.99999985 s) never filled, and a still output timed out unsettled."""
    metrics = run_cli_json(capsys, "run", "staircase", "--rig", HELICOPTER, "--out", tmp_path / "s.mcap",
                           "--set", "experiment.levels=[0.3]", *set_args(assignments))["metrics"]
    (level,) = metrics["levels"]
    assert level["settled"] and level["t_stop_s"] < 150.0 and level["t_stop_s"] - level["t_tail_start_s"] == pytest.approx(15.0, abs=0.034)


def test_a_level_that_does_not_settle_in_time_is_recorded_unsettled_and_left_out_of_the_map(tmp_path, capsys) -> None:
    # Range 1 decays as e^(−a1 t/2), a1 = 0.061824 (6.16): 60 s after the step to 0.175 V (≈ 0.098 rad) the swing is
    # still ≈ 0.098 · e^(−1.85) = 0.015 rad (range ≈ 0.03 > 0.01); by 180 s it is 0.4 mrad, inside one count.
    log = tmp_path / "unsettled.mcap"
    summary = run_cli_json(capsys, "run", "staircase", "--rig", HELICOPTER, "--backend", "lockstep", "--out", log,
                           "--set", "rate_hz=20", "--set", "experiment.levels=[0.175, 0.175, 0.175]", "--set", "experiment.approach_s=0",
                           "--set", "experiment.timeout_s=60", "--set", "experiment.tolerance=0.01")
    levels = summary["metrics"]["levels"]
    assert levels[0]["settled"] is False and levels[0]["settle_time_s"] is None
    assert levels[0]["t_stop_s"] == pytest.approx(60.0)
    assert levels[-1]["settled"] is True
    events = [m for _, m in logread.read(log).channel("/events").messages]
    warnings = [e for e in events if e["kind"] == "level_unsettled"]
    assert warnings and warnings[0]["level"] == "warning" and "level 0 (0.175)" in warnings[0]["message"]
    report = run_cli_json(capsys, "staticmap", log, "--degree", "0")
    assert {"level": 0, "command": 0.175, "reason": "did not settle within timeout_s"} in [
        {k: e[k] for k in ("level", "command", "reason")} for e in report["excluded"]]
    assert len(report["points"]) == sum(lv["settled"] for lv in levels)
    # naming the staircase's own path is the same map: its timed-out level was fitted as a plateau (3 points, not 2)
    named = run_cli_json(capsys, "staticmap", log, "--degree", "0", "--input", "motor_V", "--output", "elevation_rad")
    assert named["points"] == report["points"] and named["excluded"] == report["excluded"]


@pytest.mark.parametrize(
    ("assignments", "message"),
    [
        (["experiment.levels=[0.2, 7.0]"], "experiment.staircase.levels[1]: command range of motor [0, 7] leaves its limits [-6, 6]"),
        (["experiment.levels=[]"], "experiment.staircase.levels: is empty"),
        (["experiment.start=0.1", "experiment.stop=0.3", "experiment.step=0.05"],
         "experiment.staircase.levels: give either levels = [...] or start, stop and step (not both, not neither)"),
        (["experiment.timeout_s=10"],
         "experiment.staircase.timeout_s: 10 s is shorter than the settling window window_s = 15 s: no level could settle"),
        (["experiment.timeout_s=2000"], "experiment.staircase.timeout_s: plans 28020 s, more than --max-duration 14400 s"),
    ],
)
def test_a_staircase_plan_that_fails_a_check_is_refused_naming_the_parameter(tmp_path, capsys, assignments, message) -> None:
    out = tmp_path / "never.mcap"
    code, _, err = run_cli(capsys, "run", "staircase", "--rig", HELICOPTER, "--out", out, *set_args(assignments))
    assert code == 2 and err.strip().endswith(message)
    assert not out.exists()


def test_a_grid_of_levels_steps_towards_stop_and_a_wrong_sign_is_refused(capsys, tmp_path) -> None:
    from experiments.staircase import StaircaseParams, level_list
    from rig.errors import ConfigError

    assert level_list(StaircaseParams(start=0.3, stop=0.2, step=-0.05)) == pytest.approx([0.3, 0.25, 0.2])
    with pytest.raises(ConfigError, match=r"experiment.staircase.step: 0.05 does not lead from start 0.3 to stop 0.2"):
        level_list(StaircaseParams(start=0.3, stop=0.2, step=0.05))
    with pytest.raises(ConfigError, match=r"experiment.staircase.stop: start, stop and step go together"):
        level_list(StaircaseParams(start=0.3, step=0.05))
    with pytest.raises(ConfigError, match=r"^experiment.staircase.step: gives 1001 levels \(at most 1000\)$"):
        level_list(StaircaseParams(start=0.0, stop=1000.0, step=1.0))
    # stop − start overflows to inf: it had raised OverflowError (a traceback) before the count was checked
    with pytest.raises(ConfigError, match=r"^experiment.staircase.step: gives inf levels \(at most 1000\)$"):
        level_list(StaircaseParams(start=-1e308, stop=1e308, step=1.0))


def test_staircase_runs_in_emulated_mode(tmp_path, capsys) -> None:
    # A loose tolerance settles each level after one 0.5-s window: 2 levels in ≈ 2 s of real time.
    log = tmp_path / "emulated.mcap"
    summary = run_cli_json(capsys, "run", "staircase", "--rig", HELICOPTER, "--backend", "emulated", "--out", log,
                           "--set", "experiment.levels=[0.2, 0.3]", "--set", "experiment.window_s=0.5", "--set", "experiment.tolerance=1.0",
                           "--set", "experiment.timeout_s=2", "--set", "experiment.approach_s=0.2", *stall_tolerant(HELICOPTER))
    assert summary["stop_reason"] == "completed" and summary["metrics"]["settled_levels"] == 2
    assert summary["duration_s"] < 3.0
    report = run_cli_json(capsys, "staticmap", log, "--degree", "0")
    assert [p["u"] for p in report["points"]] == [0.2, 0.3]
