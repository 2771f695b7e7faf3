"""rig.interrupts: a Ctrl-C recorded as well as raised, and nothing of it left after the block."""

from __future__ import annotations

import os
import signal
import sys
import weakref

import pytest

from rig import interrupts


class Thing:
    pass


def test_a_ctrl_c_is_raised_and_recorded_and_the_previous_handlers_come_back(monkeypatch) -> None:
    seen: list[type[BaseException]] = []
    monkeypatch.setattr(sys, "unraisablehook", lambda report: seen.append(report.exc_type))
    before = signal.getsignal(signal.SIGINT), sys.unraisablehook
    with interrupts.watched():
        assert not interrupts.requested()
        weakref.finalize(Thing(), lambda: 1 / 0)  # another error lost in a callback still reaches the hook
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
        assert interrupts.requested()
        weakref.finalize(Thing(), os.kill, os.getpid(), signal.SIGINT)  # a lost Ctrl-C does not
    assert seen == [ZeroDivisionError]
    assert (signal.getsignal(signal.SIGINT), sys.unraisablehook) == before and not interrupts.requested()


def test_a_signal_rig_run_takes_counts_for_the_batch_around_it(tmp_path) -> None:
    """`rig demo` plots inside `rig run`'s signal handlers: a Ctrl-C they took, lost in a weakref callback, let the
    demo's Batch publish its files (exit 0). It now counts there too: nothing is published."""
    from rig.commands.run import interrupt_on_signals
    from rig.outputs import Batch

    with interrupts.watched(), interrupt_on_signals():
        with pytest.raises(KeyboardInterrupt):
            with Batch("--out", overwrite=False) as batch:
                batch.write(tmp_path / "plot.png", lambda p: p.write_bytes(b"png"))
                weakref.finalize(Thing(), os.kill, os.getpid(), signal.SIGINT)  # raised in the callback, and lost
    assert list(tmp_path.iterdir()) == []


def test_a_signal_ignored_when_a_command_starts_stays_ignored() -> None:
    """A script's background job, `trap '' INT`, `nohup` (SIGHUP): the handlers replaced SIG_IGN, so a Ctrl-C at the
    terminal stopped a report the script ran in the background."""
    from rig.commands.run import interrupt_on_signals

    previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGHUP)}
    try:
        with interrupts.watched():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        with interrupt_on_signals():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN and signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_IGN
    finally:
        for s, action in previous.items():
            signal.signal(s, action)
