"""A Ctrl-C (or SIGTERM, SIGHUP) that no library can swallow.

Python raises ``KeyboardInterrupt`` in whatever code runs when SIGINT comes.
In a weakref callback or a ``__del__`` (matplotlib's transform tree has both,
and ``rig report`` runs through them thousands of times) the exception is
printed as "Exception ignored" and dropped: the command ran on, published its
files and exited 0, about one Ctrl-C in fifteen. ``watched`` installs a SIGINT
handler that records the request as well as raising it; ``rig.outputs.Batch``
asks ``requested`` before it publishes, so an interrupted command leaves
nothing, however the interrupt was lost on its way. The "Exception ignored"
traceback of such a lost interrupt is not printed: the command's one line
(``rig report: interrupted``) says it.

Once a command's outcome is decided — its files published (``Batch``), its run
over (``rig run``), its ``--json`` object being printed — it is ``settle``d: a
signal from then on changes nothing, so the object on stdout is whole and the
exit code is the outcome's (a Ctrl-C amid the printing had cut the summary short,
glued an ``interrupted`` object to it, and exited 130 for a run that completed).
The ``rig`` console script (``rig.cli.entry``) keeps that true until the
process has exited.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from types import FrameType
from typing import Any

from rig.processes import TERMINATING_SIGNALS

_requested = False
_settled = False
_watching = False  # within ``watched``: the command line's, where ``settle`` means something


def record() -> None:
    """A Ctrl-C came: ours (``watched``), or a terminating signal another handler took (``rig run``'s, around
    ``rig demo``'s run and plots); a ``Batch`` after it publishes nothing."""
    global _requested
    _requested = True


def requested() -> bool:
    """Whether a Ctrl-C came within the ``watched`` block, raised or not."""
    return _requested


def settle() -> None:
    """The command's outcome is decided: within ``watched``, a terminating signal from now on is not raised (nor
    recorded), until ``watched`` ends. Outside it (``rig.session.run`` or a ``Batch`` called from a notebook) nothing:
    a later run in the same process stays interruptible."""
    global _settled
    _settled = _watching


def settled() -> bool:
    """Whether the command's outcome is decided (``settle``): a handler of its own then lets a signal pass too."""
    return _settled


def _on_signal(signum: int, frame: FrameType | None) -> None:
    if _settled:
        return
    record()
    raise KeyboardInterrupt


@contextlib.contextmanager
def watched() -> Iterator[None]:
    """Within the block a SIGINT, SIGTERM or SIGHUP (``TERMINATING_SIGNALS``: Ctrl-C, ``timeout``, ``kill``, a closed
    terminal) is recorded (``requested``) and raised as ``KeyboardInterrupt``, so a command stops as interrupted and
    leaves no temporary file; the previous handlers are restored after it. Outside the main thread, where no handler
    can be set, it does nothing; a signal ignored as it begins (a background job of a script, ``trap '' INT``,
    ``nohup``: that signal is not for us) stays ignored."""
    global _requested, _settled, _watching
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, _on_signal) for signum in TERMINATING_SIGNALS
                if signal.getsignal(signum) not in (signal.SIG_IGN, None)}  # None: a handler set from C, left alone
    hook = sys.unraisablehook

    def unraisable(report: Any) -> None:
        if not (report.exc_type is KeyboardInterrupt and _requested):
            hook(report)

    _requested, _settled, _watching, sys.unraisablehook = False, False, True, unraisable
    try:
        yield
    finally:
        for signum, action in previous.items():
            signal.signal(signum, action)
        _requested, _settled, _watching, sys.unraisablehook = False, False, False, hook
