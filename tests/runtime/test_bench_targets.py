"""``rig.perf.targets``: which of the targets for this class of machine a bench run's figures meet."""

from __future__ import annotations

import pytest

from rig.perf import targets

MEETS = {  # a run meeting every target, each figure at or just inside its bound
    "loop.p99_us": 50.0, "loop.p999_us": 999.0, "loop.overrun_fraction": 0.001, "baseline_sleep.p99_us": 1000.0,
    "latency.p99_us": 200.0, "logger.msgs_per_s": 100_000.0, "logger.dropped_at_20k": 0,
    "lockstep.gimbal_x_realtime": 50.0, "lockstep.helicopter_x_realtime": 500.0, "lockstep.gimbal_batch_x_realtime": 10_000.0,
    "identify.seconds": 1.99, "identify.log_s": 600.0,
}


def test_figures_at_their_bounds_meet_every_target():
    out = targets.figures_of(MEETS)
    assert out["targets.checked"] == len(targets.TARGETS) == 11 and out["targets.met"] == 11
    assert all(out[f"targets.{t.name}"] is True for t in targets.TARGETS)


@pytest.mark.parametrize(("key", "value", "missed"), [
    ("loop.p99_us", 50.5, {"loop_p99", "loop_below_sleep"}),  # 1000 / 50.5 < 20× too
    ("loop.p999_us", 1000.5, {"loop_p999"}),
    ("loop.overrun_fraction", 0.0011, {"loop_overruns"}),
    ("baseline_sleep.p99_us", 999.0, {"loop_below_sleep"}),
    ("latency.p99_us", 200.1, {"latency_p99"}),
    ("logger.msgs_per_s", 99_999.0, {"logger_rate"}),
    ("logger.dropped_at_20k", 1, {"logger_drops"}),
    ("lockstep.gimbal_x_realtime", 49.9, {"lockstep_gimbal"}),
    ("lockstep.helicopter_x_realtime", 499.0, {"lockstep_helicopter"}),
    ("lockstep.gimbal_batch_x_realtime", 9_999.0, {"gimbal_batch"}),
    ("identify.seconds", 2.0, {"identify"}),  # "< 2 s": two seconds misses
])
def test_each_figure_past_its_bound_misses_its_target_alone(key, value, missed):
    out = targets.figures_of({**MEETS, key: value})
    assert {t.name for t in targets.TARGETS if out[f"targets.{t.name}"] is False} == missed
    assert out["targets.met"] == 11 - len(missed)


def test_targets_whose_figures_were_not_measured_are_left_out_not_missed():
    only_lockstep = {k: v for k, v in MEETS.items() if k.startswith("lockstep.")}
    assert targets.figures_of(only_lockstep) == {"targets.lockstep_gimbal": True, "targets.lockstep_helicopter": True,
                                                 "targets.gimbal_batch": True, "targets.met": 3, "targets.checked": 3}
    short = targets.figures_of({**MEETS, "identify.log_s": 127.0})  # a short bench's log: not the 10-minute target's
    assert "targets.identify" not in short and short["targets.checked"] == 10
    assert targets.lines({}) == [] and targets.figures_of({}) == {"targets.met": 0, "targets.checked": 0}


def test_the_report_block_names_each_verdict():
    block = targets.lines({**MEETS, "lockstep.gimbal_x_realtime": 9.8})
    assert block[0] == "targets for this machine: 10 of 11 met" and len(block) == 12
    gimbal = next(line for line in block if "gimbal hold" in line)
    assert "lockstep gimbal hold at 1 kHz ≥ 50×" in gimbal and "9.80" in gimbal and gimbal.endswith("MISSED")
    assert next(line for line in block if "p99.9" in line).split()[-1] == "met"
