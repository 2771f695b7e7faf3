"""Child processes of a run (log writer, device emulators) that a signal to the process group cannot kill.

``timeout``, ``systemctl stop``, ``kill -- -PGID``, a closed SSH session and
Ctrl-C signal the whole process group. The host turns the first of them into
a clean stop (``rig.commands.run``); its children must live on until the host
is done with them, so they ignore these signals from their first line. The
gap before that line runs — the child interpreter starting up — is closed by
spawning them with the signals blocked: the blocked mask survives exec and the
signal stays pending until the child has set it to ignored. The same block
(``terminating_signals_held``) lets the host finish a clean-up that a second
Ctrl-C must not cut short (``rig.outputs.Batch``).
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
from collections.abc import Iterator, Sequence
from typing import Any

TERMINATING_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextlib.contextmanager
def terminating_signals_held() -> Iterator[None]:
    """Within the block ``TERMINATING_SIGNALS`` are blocked: one that comes waits, pending, and is delivered (a
    Ctrl-C raised) when the block ends. For a child's start, and for a clean-up that must run to its end
    (``rig.outputs.Batch``: a second Ctrl-C amid it left temporaries behind)."""
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, TERMINATING_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def spawn_shielded(argv: Sequence[str], **popen: Any) -> subprocess.Popen:
    """``subprocess.Popen(argv, **popen)`` with ``TERMINATING_SIGNALS`` blocked while the child starts."""
    with terminating_signals_held():
        return subprocess.Popen(argv, **popen)


def end_at_end_of_input(process: subprocess.Popen, timeout_s: float = 5.0) -> None:
    """End a child that exits at end of input on its stdin: close it, wait up to ``timeout_s`` [s], kill it if it
    has not exited by then, and wait for it. A child that died first (its stdin a broken pipe) is only waited for."""
    try:
        process.stdin.close()
    except OSError:  # it died with our last bytes unread
        pass
    try:
        process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
