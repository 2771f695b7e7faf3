"""The pipe between the loop and the log writer process: its size, and who waits when the writer falls behind.

The writer process is stopped (SIGSTOP) to stand for a writer busy with the previous blocks; the loop's
side runs in a thread so that a write that blocks shows as a thread still running.
"""

from __future__ import annotations

import os
import re
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from rig import logread
from rig.errors import LogError
from rig.logfile import PIPE_BYTES, LogWriter, json_schema

FIELDS = {"t_ns": ("integer", "[ns]"), "x": ("number", "[1]")}
ROWS_PER_BLOCK = 4000  # ≈ 56 KiB of rows per block, pickled


def _pipe_max() -> int:
    try:
        return int(Path("/proc/sys/fs/pipe-max-size").read_text())
    except OSError:
        return 0


def _send_blocks(log: LogWriter, channel: int, blocks: int) -> threading.Thread:
    """``blocks`` row blocks, each flushed, from a thread (started)."""

    def send() -> None:
        for b in range(blocks):
            log.rows(channel, ("t_ns", "x"), [(t, t * 0.5) for t in range(b * ROWS_PER_BLOCK, (b + 1) * ROWS_PER_BLOCK)])
            log.flush()

    thread = threading.Thread(target=send, daemon=True)
    thread.start()
    return thread


def _run_with_writer_stopped(path: Path, blocking: bool, blocks: int) -> tuple[bool, LogWriter]:
    """Whether sending ``blocks`` blocks finished within 5 s while the writer process was stopped."""
    log = LogWriter(path, blocking=blocking)
    channel = log.channel("/rows", json_schema("test.Rows", FIELDS))
    log.flush()
    os.kill(log.pid, signal.SIGSTOP)
    try:
        thread = _send_blocks(log, channel, blocks)
        thread.join(5.0)
        finished = not thread.is_alive()
    finally:
        os.kill(log.pid, signal.SIGCONT)
    thread.join(30.0)
    log.commit()
    log.close()
    return finished, log


def _rows_in(path: Path) -> np.ndarray:
    return np.asarray(logread.read(path).channel("/rows").column("t_ns"))


@pytest.mark.skipif(_pipe_max() < PIPE_BYTES, reason="the system caps pipes below PIPE_BYTES")
def test_the_pipe_to_a_lockstep_writer_is_widened_and_a_wall_clock_one_is_not(tmp_path) -> None:
    lockstep, wall = LogWriter(tmp_path / "lockstep.mcap", blocking=True), LogWriter(tmp_path / "wall.mcap", blocking=False)
    try:
        assert lockstep.pipe_bytes >= PIPE_BYTES > wall.pipe_bytes > 0
    finally:
        lockstep.close()
        wall.close()


@pytest.mark.skipif(_pipe_max() < PIPE_BYTES, reason="the system caps pipes below PIPE_BYTES")
def test_a_lockstep_log_takes_several_blocks_before_it_waits_for_a_busy_writer(tmp_path) -> None:
    """Four 64-KiB blocks fit the widened pipe; a 64-KiB pipe would block on the second. Nothing is lost."""
    finished, log = _run_with_writer_stopped(tmp_path / "lockstep.mcap", blocking=True, blocks=4)
    assert finished, "a blocking write waited for the stopped writer with the pipe not full"
    assert log.dropped_messages == 0
    np.testing.assert_array_equal(_rows_in(tmp_path / "lockstep.mcap"), np.arange(4 * ROWS_PER_BLOCK))


def test_a_wall_clock_log_never_waits_for_a_stopped_writer_and_loses_nothing_below_its_backlog(tmp_path) -> None:
    """Forty blocks (≈ 2.6 MB, beyond any pipe) are queued in the loop's backlog, then all written."""
    finished, log = _run_with_writer_stopped(tmp_path / "wall.mcap", blocking=False, blocks=40)
    assert finished, "a wall-clock flush waited for the writer"
    assert log.dropped_messages == 0
    np.testing.assert_array_equal(_rows_in(tmp_path / "wall.mcap"), np.arange(40 * ROWS_PER_BLOCK))


@pytest.mark.parametrize("landed", [False, True], ids=["nothing-landed", "a-chunk-landed"])
def test_a_dead_writer_is_raised_once_and_says_whether_it_left_anything(tmp_path, landed: bool) -> None:
    """The flush that finds the writer dead raises, saying whether the file holds anything; what comes after
    (the caller making its outputs safe, finalizing) is discarded without a second error, and ``close`` cleans up."""
    out = tmp_path / "dead.mcap"
    log = LogWriter(out)
    log.commit()
    channel = log.channel("/rows", json_schema("test.Rows", FIELDS))
    if landed:
        _send_blocks(log, channel, 1).join(30.0)
        deadline = time.monotonic() + 10
        while out.stat().st_size == 0 and time.monotonic() < deadline:
            time.sleep(0.05)  # the writer lands its chunk at the latest CHUNK_MAX_AGE_S after its first row
    os.kill(log.pid, signal.SIGKILL)
    log._process.wait(timeout=10)  # the pipe's reader is gone
    log.rows(channel, ("t_ns", "x"), [(0, 0.0)])
    left = "what it wrote before is readable; `rig recover`" if landed else "it had written nothing yet, so no file is left"
    with pytest.raises(LogError, match=rf"^log writer for {re.escape(str(out))} died \(killed by SIGKILL\): {re.escape(left)}"):
        log.flush()
    log.rows(channel, ("t_ns", "x"), [(1, 0.5)])
    log.flush()
    log.metadata("summary", {"stop_reason": "error"})
    log.commit()  # a caller that commits again (a `with` block left normally) publishes nothing of a dead writer
    log.close()
    if landed:
        rows = _rows_in(out)
        assert rows.size > 0 and np.array_equal(rows, np.arange(rows.size))
    else:  # an empty file would only stand in the way of the next run to that path
        assert not out.exists() and not log.committed and list(tmp_path.iterdir()) == []
