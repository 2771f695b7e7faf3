"""``rig.processes.end_at_end_of_input``: how the emulator process and the firmware simulator are ended."""

from __future__ import annotations

import subprocess
import sys
import time

from rig.processes import end_at_end_of_input


def _child(code: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE)


def test_a_child_that_exits_at_end_of_input_is_waited_for_not_killed() -> None:
    child = _child("import sys; sys.stdin.read(); sys.exit(3)")
    end_at_end_of_input(child, timeout_s=30.0)
    assert child.returncode == 3  # its own exit, not a kill's -9


def test_a_child_that_ignores_end_of_input_is_killed_after_the_timeout() -> None:
    child = _child("import time; time.sleep(60)")
    started = time.monotonic()
    end_at_end_of_input(child, timeout_s=0.5)
    assert child.returncode == -9 and 0.5 <= time.monotonic() - started < 30


def test_a_child_that_died_first_is_only_waited_for() -> None:
    child = _child("import os; os._exit(5)")
    child.wait()
    child.stdin.write(b"x")  # buffered: the close flushes it into a pipe nobody reads (BrokenPipeError)
    end_at_end_of_input(child, timeout_s=30.0)
    assert child.returncode == 5
