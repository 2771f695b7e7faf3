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
