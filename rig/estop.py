"""E-stop from a second terminal (``rig estop``), latched until an explicit re-arm.

Every ``rig run`` on a real-time backend (bench, emulated) registers itself in
the state folder (``$RIG_STATE_DIR``, default ``~/.local/state/rig``):
``runs/PID.json`` names its rig. ``rig estop`` sends each registered run
SIGUSR1 — its handler asks the loop to stop at the next cycle boundary, so the
outputs are safe within one period and the log is finalized — and writes the
latch ``estop/RIG.json``. While a rig's latch exists, ``rig run`` refuses to
start on it; ``rig estop --clear --rig RIG`` is the explicit re-arm. A
hardware e-stop seen on the I/O board trips the run the same way (the
supervisor) and latches too. A run registers once its modules and rig file
have loaded (~0.6 s after it starts): ``rig estop`` without ``--rig`` also
notes when it was sent (``all.json``), and a run that registers after an
e-stop sent since it started latches its rig and stops before opening anything
(``missed``).
"""

from __future__ import annotations

import datetime
import json
import os
import signal
import time
from pathlib import Path
from typing import Any

from rig.errors import StateError, os_reason

ESTOP_SIGNAL = signal.SIGUSR1


def state_dir() -> Path:
    """The state folder (created on demand)."""
    root = os.environ.get("RIG_STATE_DIR") or os.path.join(os.path.expanduser("~"), ".local", "state", "rig")
    return Path(root)


def _state_error(verb: str, path: Path, exc: OSError) -> StateError:
    root = state_dir()
    return StateError(f"state folder {root} (RIG_STATE_DIR): cannot {verb} {path.relative_to(root)}: {os_reason(exc)}")


def _write_json(path: Path, data: dict[str, Any]) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        staging = path.with_suffix(".tmp")
        staging.write_text(json.dumps(data))
        os.replace(staging, path)
    except OSError as exc:
        raise _state_error("write", path, exc) from exc


def register_run(rig: str) -> Path:
    """Record this process as running rig ``rig``; returns the file to remove at the end."""
    path = state_dir() / "runs" / f"{os.getpid()}.json"
    _write_json(path, {"pid": os.getpid(), "rig": rig})
    return path


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def running(rig: str | None = None) -> list[dict[str, Any]]:
    """The registered runs still alive (of ``rig``, or all); stale registrations are removed."""
    found = []
    for path in sorted((state_dir() / "runs").glob("*.json")):
        try:
            entry = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if not _alive(int(entry["pid"])):
            path.unlink(missing_ok=True)
        elif rig is None or entry["rig"] == rig:
            found.append(entry)
    return found


def latch(rig: str, reason: str) -> None:
    """Latch rig ``rig`` as e-stopped (``reason``: who or what)."""
    now = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    _write_json(state_dir() / "estop" / f"{rig}.json", {"rig": rig, "since": now, "reason": reason})


def latched(rig: str) -> dict[str, Any] | None:
    """The latch of rig ``rig`` (``since``, ``reason``) or None. A latch file that does not parse still latches (its
    ``since`` unknown): only ``clear`` re-arms; a folder that cannot be read is a ``StateError``."""
    path = state_dir() / "estop" / f"{rig}.json"
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise _state_error("read", path, exc) from exc
    try:
        latch = json.loads(text)
        if isinstance(latch, dict) and isinstance(latch.get("since"), str) and isinstance(latch.get("reason"), str):
            return latch
    except ValueError:
        pass
    return {"rig": rig, "since": "(unknown)", "reason": f"a latch file that does not parse: {path}"}


def clear(rig: str) -> bool:
    """Remove rig ``rig``'s latch (the explicit re-arm); whether there was one."""
    path = state_dir() / "estop" / f"{rig}.json"
    try:
        path.unlink()
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise _state_error("remove", path, exc) from exc
    return True


def missed(rig: str, started_s: float) -> dict[str, Any] | None:
    """The latch of rig ``rig`` if an e-stop of every rig was sent at or after ``started_s`` [s, epoch] (a run that
    started then and registered after it: the e-stop could not reach it), latching it first; else None. A record
    that is not ``request``'s is a ``StateError``: whether it came too late cannot be told, so no run starts."""
    path = state_dir() / "all.json"
    try:
        sent = json.loads(path.read_text())["at_s"]
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise _state_error("read", path, exc) from exc
    except (ValueError, KeyError, TypeError):
        sent = None
    if not isinstance(sent, (int, float)) or isinstance(sent, bool):
        raise StateError(f"state folder {state_dir()} (RIG_STATE_DIR): all.json is not the record `rig estop` writes; "
                         "remove it (or send `rig estop` again) to start a run")
    if sent < started_s:
        return None
    latch(rig, "rig estop (sent while this run was starting)")
    return latched(rig)


def request(rig: str | None) -> list[dict[str, Any]]:
    """E-stop every registered run (of ``rig``, or all) and latch their rigs; returns the runs signalled. Without
    ``rig`` it also notes when (``missed``: a run still starting registers later)."""
    if rig is None:
        _write_json(state_dir() / "all.json", {"at_s": time.time()})
    runs = running(rig)
    for entry in runs:
        try:
            os.kill(int(entry["pid"]), ESTOP_SIGNAL)
        except ProcessLookupError:
            continue
    for name in {entry["rig"] for entry in runs} | ({rig} if rig else set()):
        latch(name, "rig estop")
    return runs
