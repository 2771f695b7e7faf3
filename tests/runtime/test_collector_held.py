"""The garbage collector is held off the timed loops: rig's own loop and the emulator process that serves the devices."""

from __future__ import annotations

import gc

from drivers.emulator_process import Emulators, WorldClock, serve_forever
from rig import config
from rig.loop import collector_held
from tests.conftest import ROOT


def test_collector_held_freezes_disables_and_restores() -> None:
    assert gc.isenabled()
    with collector_held() as collect_young:
        assert not gc.isenabled() and gc.get_freeze_count() > 0  # what lived before is never scanned again
        garbage = []
        garbage.append(garbage)  # a cycle only the collector frees
        del garbage
        before = gc.get_count()[0]
        collect_young()
        assert gc.get_count()[0] < before
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_the_emulator_process_serves_with_the_collector_held() -> None:
    """Seen: full collections of 27–64 ms in `rig emulate` made a bench run's devices go stale (limits 50–60 ms)."""
    _, doc = config.load(ROOT / "rigs" / "gimbal-quad.toml")
    clock = WorldClock(started=True)
    emulators = Emulators(doc, 1e-3, clock)
    seen = []

    def keep_running() -> bool:
        seen.append(gc.isenabled())
        return len(seen) < 3

    try:
        serve_forever(emulators, clock, keep_running)
    finally:
        emulators.close()
    assert seen == [False, False, False] and gc.isenabled()
