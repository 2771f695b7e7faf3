"""``rig.perf.cycle``: the exclusive-time account of a lockstep cycle's parts.

The ledger is checked against a clock that moves only when the test says (its account is then exact: a
wall-clock spin once let a busy machine add a millisecond); ``measure`` on a short gimbal hold in lockstep.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from experiments.hold import HoldExperiment
from rig.perf import cycle, lockstep


class _StepClock:
    """A ``time.perf_counter_ns`` that moves only by ``spend``: every part's account is exact."""

    def __init__(self) -> None:
        self.now_ns = 0

    def __call__(self) -> int:
        return self.now_ns

    def spend(self, ms: float) -> None:
        self.now_ns += round(ms * 1e6)


def test_the_ledger_charges_each_part_its_own_time_and_nothing_outside_start_and_stop(monkeypatch) -> None:
    clock = _StepClock()
    monkeypatch.setattr(cycle.time, "perf_counter_ns", clock)
    ledger = cycle._Ledger()
    inner = ledger.timed("inner", lambda: clock.spend(20.0))

    def outer_body() -> None:
        clock.spend(10.0)
        inner()
        clock.spend(10.0)

    outer = ledger.timed("outer", outer_body)
    inner()  # before start: not charged
    ledger.start("base")
    clock.spend(5.0)
    outer()
    ledger.stop()
    outer()  # after stop: not charged
    assert {part: ns / 1e6 for part, ns in ledger.ns.items()} == {"inner": 20.0, "outer": 20.0, "base": 5.0}
    assert ledger.calls == 2  # the two calls made while started


def test_a_gimbal_cycle_is_accounted_part_by_part_and_every_method_is_restored(tmp_path: Path) -> None:
    targets = [(owner, name) for methods in cycle.PARTS.values() for owner, name in methods] + [cycle.CYCLE, (HoldExperiment, "step")]
    before = [owner.__dict__[name] for owner, name in targets]
    parts = cycle.measure(lambda: lockstep.gimbal_hold(tmp_path / "hold.mcap", 0.2), HoldExperiment)
    assert [owner.__dict__[name] for owner, name in targets] == before
    assert parts.cycles == 201  # t = 0, 1 ms, …, 200 ms
    assert set(parts.parts_us) == {*cycle.PARTS, "experiment", "session", "loop"}  # the Razor streams at 100 Hz: 20 samples
    assert all(us > 0 for us in parts.parts_us.values())
    assert parts.instrumented_us == pytest.approx(sum(parts.parts_us.values()))
    assert parts.calls_per_cycle > 10  # request, reply, command, experiment, supervisor, rows …
    assert parts.timer_ns_per_call > 0


def test_methods_are_restored_when_the_run_fails(tmp_path: Path) -> None:
    before = cycle.CYCLE[0].__dict__[cycle.CYCLE[1]]

    def failing() -> None:
        raise RuntimeError("the run failed")

    with pytest.raises(RuntimeError, match="the run failed"):
        cycle.measure(failing, HoldExperiment)
    assert cycle.CYCLE[0].__dict__[cycle.CYCLE[1]] is before
