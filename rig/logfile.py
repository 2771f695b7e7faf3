"""MCAP log writer kept off the control loop: records go to a writer process through a pipe.

The loop only appends ``(channel, t_ns, record)`` (or a block of rows,
``rig.columns``) to a list; ``flush()`` (once per cycle) pickles the
batch onto a pipe to ``rig.log_process``, which builds the columns, does the Protobuf encoding
(one message per sample), the columnar copy, the MCAP chunking, compression
and fsync on another core — no GIL shared with the loop. Message log times
are wall-clock epoch nanoseconds: ``origin + t_ns``, the origin being the
epoch time of the run's t = 0 (``set_origin``; by default when the writer was
made). On a wall clock the pipe is non-blocking: what
does not fit waits in a bounded backlog, and beyond it messages are dropped
and counted (``dropped_messages``) rather than stalling the loop. On a virtual
clock writes block, so a lockstep run is never faster than its log; there the
pipe is widened to ``PIPE_BYTES`` where the system allows, so a burst of
column blocks does not block the loop while the writer works through the
previous one. (A wall-clock log keeps the default pipe: its backlog absorbs
bursts already, and with the wide pipe the emulated 1-kHz hold did worse —
latency p99 518–597 µs against 428–443 µs, in three pairs of 5-s runs.)
The writer process finalizes the file when the pipe closes — on ``close()``,
or when this process dies, even by SIGKILL.

The file is written under a temporary name next to the final one
(``rig.outputs.temporary``) and published at the final name by ``commit()``,
which the session calls once the run has really started (the backend opened
its devices). A log never committed — the run failed to start, or was killed
before — is removed, so a failed start never touches an existing file; one
committed is finalized at its final name whatever happens next. The writer
process gets the open file itself, not its name, so the rename can happen at
any moment.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from rig import outputs, wellknown
from rig.errors import LogError
from rig.log_process import LENGTH
from rig.processes import spawn_shielded

MAX_BACKLOG_BYTES = 64 * 1024 * 1024
PIPE_BYTES = 1024 * 1024  # the pipe to the writer: room for several column blocks (Linux's default is 64 KiB)


def json_schema(title: str, fields: dict[str, tuple[str, str]]) -> dict[str, Any]:
    """A JSON Schema object: ``fields`` maps name → (JSON type, description with unit)."""
    return {
        "title": title,
        "type": "object",
        "properties": {name: {"type": jtype, "description": desc} for name, (jtype, desc) in fields.items()},
    }


def _pipe_size(fd: int) -> int:
    """The capacity [bytes] of the pipe ``fd``, 0 where it cannot be read (not Linux)."""
    getter = getattr(fcntl, "F_GETPIPE_SZ", None)
    return 0 if getter is None else fcntl.fcntl(fd, getter)


def _widen_pipe(fd: int) -> int:
    """Grow the pipe ``fd`` to ``PIPE_BYTES`` where the system allows (Linux; up to ``/proc/sys/fs/pipe-max-size``
    unprivileged); its capacity [bytes] after.

    A column block (~40 KiB for a 1-kHz gimbal's sensor rows) no longer fills a 64-KiB pipe while the writer encodes the previous one, so a
    lockstep run's blocking writes stop waiting for it (measured: 24–38 µs per 1-kHz cycle before, ~1 after).
    """
    setter = getattr(fcntl, "F_SETPIPE_SZ", None)
    if setter is not None:
        try:
            fcntl.fcntl(fd, setter, PIPE_BYTES)
        except OSError:
            pass  # above the system's limit: the pipe keeps its size
    return _pipe_size(fd)


class LogWriter:
    """One MCAP file. Register channels, then ``write`` + ``flush`` from the loop; ``commit`` once started; ``close`` at the end.

    As a context manager, a block left normally commits the log; one left by
    an exception leaves it uncommitted, so it is removed.

    ``path`` must be writable (``rig.outputs.check``: its folder exists, and it
    does not exist unless ``overwrite``), else ``OutputError``.

    A writer process that dies is raised once, as ``LogError`` from the ``flush`` that found it; later
    flushes discard what they are given and ``close`` only cleans up, so a
    caller finishing its run (outputs safe, its summary) is not stopped a second time by the same death.
    """

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = 64 * 1024, blocking: bool = True,
                 overwrite: bool = False) -> None:
        self.path = os.fspath(path)
        self._target = outputs.check(self.path, "log", overwrite)
        self._overwrite = overwrite
        self._temp = outputs.temporary(self._target, "log")
        self.committed = False
        try:
            self._process = self._spawn(chunk_size)
        except BaseException:
            self._temp.unlink(missing_ok=True)
            raise
        assert self._process.stdin is not None
        self._fd = self._process.stdin.fileno()
        self.pipe_bytes = _widen_pipe(self._fd) if blocking else _pipe_size(self._fd)  # the pipe's capacity [bytes]
        self._blocking = blocking
        os.set_blocking(self._fd, blocking)
        self._pending: list[tuple[Any, ...]] = []
        self._views: list[tuple[Path, Path]] = []  # (temporary, final) name of each live recording to a file
        self._backlog = bytearray()
        self._channels = 0
        self.dropped_messages = 0
        self._closed = False
        self._died = False  # the writer process died, and that was raised
        self.origin_ns = time.time_ns()
        self._origin_sent = False

    @property
    def pid(self) -> int:
        """The writer process."""
        return self._process.pid

    def _spawn(self, chunk_size: int) -> subprocess.Popen:
        """Start the writer process on the open temporary file."""
        fd = os.open(self._temp, os.O_WRONLY)
        try:
            return spawn_shielded(
                [sys.executable, "-m", "rig.log_process", str(fd), str(self._temp), str(chunk_size)],
                stdin=subprocess.PIPE,
                stderr=subprocess.PIPE,
                pass_fds=(fd,),
            )
        finally:
            os.close(fd)

    def _register(self, topic: str, spec: dict[str, Any], metadata: dict[str, str] | None) -> int:
        self._pending.append(("channel", topic, self._channels, spec, metadata or {}))
        self._channels += 1
        return self._channels - 1

    def channel(self, topic: str, schema: dict[str, Any], metadata: dict[str, str] | None = None) -> int:
        """Register a rig channel described by a JSON Schema (``json_schema``: title, typed fields with units); returns its id.

        Its messages are Protobuf, one message type built from the fields (``rig.protolog``), with ``t_ns``
        (the run time) always among them; a record with a field the schema lacks stops the writer (``LogError``).
        """
        fields = {"t_ns": ("integer", "[ns since run start]")}  # in every message, even where the schema leaves it out
        fields |= {name: (prop.get("type", "string"), prop.get("description", "")) for name, prop in schema.get("properties", {}).items()}
        return self._register(topic, {"kind": "rows", "title": schema.get("title", topic), "fields": fields}, metadata)

    def log_channel(self, topic: str) -> int:
        """Register an event channel (``foxglove.Log``); ``write`` records ``{level, kind, message}`` to it."""
        return self._register(topic, {"kind": wellknown.LOG}, None)

    def transform_channel(self, topic: str, source: int, recipe: dict[str, Any]) -> int:
        """Register a ``foxglove.FrameTransform`` channel computed from the rows of channel ``source`` (``rig.attitude.Recipe``)."""
        return self._register(topic, {"kind": wellknown.TRANSFORM, "source": source, "recipe": recipe}, None)

    def set_origin(self, epoch_ns: int) -> None:
        """The wall-clock time [epoch ns] of the run's t = 0; call before the first message (``RuntimeError`` after)."""
        if self._origin_sent:
            raise RuntimeError("set_origin after the first message")
        self.origin_ns = epoch_ns

    def _message_time(self) -> None:
        if not self._origin_sent:
            self._pending.append(("origin", self.origin_ns))
            self._origin_sent = True

    def write(self, channel: int, t_ns: int, record: dict[str, Any]) -> None:
        """Queue one message (no encoding here); ``t_ns`` is its run time."""
        self._message_time()
        self._pending.append(("msg", channel, t_ns, record))

    def rows(self, channel: int, fields: tuple[str, ...], rows: list[Any]) -> None:
        """Queue a block of rows: each a tuple of the values of ``fields`` (``t_ns`` among them), in that order, or the
        bare value when ``fields`` is one field."""
        self._message_time()
        self._pending.append(("rows", channel, fields, rows))

    def view(self, options: dict[str, Any]) -> None:
        """Stream everything also to a live viewer (``rig.liveview``), from the writer process. A recording to a file
        (``options["rrd"]``) is written under a temporary name, published when the log is (``commit``): a run that
        fails to start leaves an earlier recording as it was; a temporary one left unpublished is removed at ``close``."""
        if options.get("rrd") is not None:
            target = Path(options["rrd"])
            temp = outputs.temporary(target, "--view")
            self._views.append((temp, target))
            options = {**options, "rrd": str(temp)}
        self._pending.append(("view", options))

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        """Queue a metadata record; values that are not strings are stored as JSON."""
        self._pending.append(("meta", name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items()}))

    def flush(self) -> None:
        """Hand the queued items to the writer process (never blocks on a wall-clock run)."""
        if not self._pending:
            return
        items, self._pending = self._pending, []
        if self._died:
            return
        if len(self._backlog) > MAX_BACKLOG_BYTES:
            kept = [item for item in items if item[0] not in ("msg", "rows")]
            self.dropped_messages += sum(len(i[3]) if i[0] == "rows" else 1 for i in items if i[0] in ("msg", "rows"))
            if not kept:
                return
            items = kept
        body = pickle.dumps(items, protocol=pickle.HIGHEST_PROTOCOL)
        self._backlog += LENGTH.pack(len(body))
        self._backlog += body
        self._drain()

    def _drain(self) -> None:
        while self._backlog:
            try:
                n = os.write(self._fd, self._backlog)
            except BlockingIOError:
                return
            except OSError as exc:
                if exc.errno == errno.EPIPE:
                    self._backlog.clear()
                    self._died = True
                    why = self._stderr()  # waits for the process: it writes nothing more
                    raise LogError(f"log writer for {self.path} died ({why}): {self._settle_what_is_left()}") from None
                raise
            del self._backlog[:n]

    def _settle_what_is_left(self) -> str:
        """What a dead writer left at the log's path, in words: readable chunks, or nothing (it lands a chunk at the
        latest ``CHUNK_MAX_AGE_S`` after its first message). An empty file at the path is removed and the log
        counts as not committed, so a run to the same path needs no ``--overwrite`` for a file that never held a byte."""
        path = self._target if self.committed else self._temp
        if path.exists() and path.stat().st_size > 0:
            return "what it wrote before is readable; `rig recover` writes a finalized copy"
        if self.committed:
            self._target.unlink(missing_ok=True)
            self.committed = False
        return "it had written nothing yet, so no file is left at that path"

    def _stderr(self) -> str:
        """Why the writer process ended: its last line on stderr, else the signal that killed it or its exit code."""
        code = self._process.wait(timeout=10)
        err = self._process.stderr.read().decode(errors="replace").strip() if self._process.stderr else ""
        if err:
            return err.splitlines()[-1]
        return f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"

    def commit(self) -> None:
        """Publish the log at its final path (call once the run has really started; idempotent; nothing once the
        writer has died: what it left is where it is).

        Raises ``OutputError`` if the path was taken meanwhile (without ``overwrite``).
        """
        if not self.committed and not self._died:
            outputs.publish(self._temp, self._target, "log", self._overwrite)
            self.committed = True
            for _, target in self._views:  # the writer process renames it: it may not have opened it yet
                self._pending.append(("publish_view", str(target), self._overwrite))

    def close(self) -> None:
        """Send everything, let the writer finalize the file, and wait for it (idempotent).

        A log never committed is removed (the writer process does it at end of input).
        """
        if self._closed:
            return
        self._closed = True
        try:
            self.flush()
            os.set_blocking(self._fd, True)
            self._drain()
        finally:
            self._process.stdin.close()
            code = self._process.wait(timeout=120)
            for temp in [self._temp] + [temp for temp, _ in self._views]:  # published ones no longer have that name
                temp.unlink(missing_ok=True)
        if code != 0 and not self._died:
            raise LogError(f"log writer for {self.path} failed: {self._stderr()}")

    def __enter__(self) -> "LogWriter":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        """Leaving the block normally commits the log (if not yet) and closes it; an exception only closes it."""
        try:
            if exc_type is None:
                self.commit()
        finally:
            self.close()
