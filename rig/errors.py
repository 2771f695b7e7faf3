"""The project's exception tree: every error a user can cause has one typed home."""

import os
import socket
import termios


class RigError(Exception):
    """Base class of every error raised on purpose by rig."""


class ConfigError(RigError):
    """A rig file, experiment parameter or ``--set`` override is invalid.

    ``str(error)`` is one line that names the offending key, e.g.
    ``rigs/x.toml: channels.elevation.counts_per_rev: expected int, got 'abc'``.
    """

    def __init__(self, key: str, message: str, source: str | None = None) -> None:
        self.key = key
        self.source = source
        self.message = message
        prefix = f"{source}: " if source else ""
        super().__init__(f"{prefix}{key}: {message}")


class DeviceError(RigError):
    """A device did not answer, answered garbage beyond recovery, or reported a fault."""


class NoReplyError(DeviceError):
    """A device did not answer a request of its handshake within the time it is given (off, or another port or device:
    the bench's error line then says whether any bytes arrived meanwhile, ``rig.ports.opening_error``)."""


class SimulationError(RigError):
    """The simulated plant behind the emulators left floating point (its outputs are not finite): the rig file's
    or ``--set``'s plant parameters, or the commands, drive it past what a float holds."""


class StateError(RigError):
    """The state folder (``$RIG_STATE_DIR``: run registrations, e-stop latches) cannot be read or written."""


class LogError(RigError):
    """A log file is missing, not an MCAP file, or lacks what a command needs."""


class MetadataError(LogError):
    """A log's metadata record holds what its writer never writes: a key missing, a value of the wrong type, not
    finite, out of range or inconsistent with another (a record edited by hand, or written by another tool).

    ``str(error)`` is one line naming the log, the record and the dotted key, e.g.
    ``runs/x.mcap: metadata 'experiment': excitation.window_s: expected 2 items, got 1``
    (``rig.logmeta`` raises it, before any analysis).
    """

    def __init__(self, path: object, record: str, key: str, message: str) -> None:
        self.path = str(path)
        self.record = record
        self.key = key
        self.message = message
        super().__init__(f"{path}: metadata {record!r}: {key}: {message}")


class IdentificationError(RigError, ValueError):
    """The data cannot give what an estimator was asked for: no coherent point, fewer points than the model has
    parameters, no excitation, NaN or infinite samples, a record or window too short for the analysis.

    Raised by the pure estimators (``identification.frf``, ``sinestream``, ``tffit``, ``delay``, ``delayfit``,
    ``staticmap``) and ``delaylog`` in place of a plain ``ValueError``, which it still is for their other callers.
    ``identification.logid`` and ``sweep_log`` (``rig identify``, ``rig delay``) turn this class alone into a one-line
    message naming the log and path, ``delaylog`` (``rig run delay``, ``rig delay`` of its log) into a path's
    ``error``, ``rig.report`` into a figure's reason for not being drawn, ``mapfit`` (``rig staticmap``) into a form
    skipped; any other ``ValueError`` there (a bug, a bad argument) stays a traceback.
    """


class OutputError(RigError):
    """An output file cannot be written where asked: it exists, its folder is missing, or the write failed.

    ``str(error)`` is one line naming the option and the path, e.g.
    ``--out runs/x.mcap: already exists (give --overwrite to replace it)``.
    """

    def __init__(self, option: str, path: object, message: str) -> None:
        self.option = option
        self.path = str(path)
        self.message = message
        super().__init__(f"{option} {path}: {message}")


def os_reason(exc: BaseException) -> str:
    """What the operating system said under ``exc`` (``strerror`` of the first errno in its chain of causes — an
    ``OSError``'s, or the ``(errno, text)`` of a ``termios.error``, which pyserial wraps), for a one-line message;
    libraries that wrap an ``OSError`` tend to repeat the path two or three times."""
    cause: BaseException | None = exc
    while cause is not None:
        if isinstance(code := getattr(cause, "errno", None), int):
            if isinstance(cause, socket.gaierror) and cause.strerror:  # the resolver's EAI_* codes are not errnos
                return cause.strerror
            return os.strerror(code)
        if isinstance(cause, termios.error) and cause.args and isinstance(cause.args[0], int):  # (errno, text)
            return os.strerror(cause.args[0])
        cause = cause.__cause__ or cause.__context__
    return str(exc)
