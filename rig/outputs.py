"""Output files: refuse to clobber or to guess, then publish atomically.

Every command that writes a file checks its path first (``check``), before any
work, so a bad ``--out`` fails at once rather than after a run, and then writes
through ``write``: into a temporary sibling (``.NAME.XXXXXXXX.tmp.EXT``, same
folder so the rename is atomic; the extension kept so matplotlib and scipy pick
the format from it), published at the final name only when complete. So a
command that fails never leaves a half-written file and never touches an
existing one, and an existing file is replaced only with ``--overwrite``.
Parent folders are never created: a missing one is a typo more often than not.
A file the command reads (``reading``: its log, rig file, ``--plant`` file) is
never an output, ``--overwrite`` or not.

A command that writes several files (``rig report``: a page and its figures;
``rig demo``: a log, a plot and the points) writes them as one ``Batch``: every
file into its temporary first, all published together at the end, so a failed
or interrupted command leaves none of them (a Ctrl-C that a library swallowed included: ``rig.interrupts``).
A command's output folder (``folder``) is created for it if missing and removed
again if the command leaves it empty.

The MCAP log is long-lived and written by another process, so ``rig.logfile``
uses the two halves separately: ``temporary`` when the writer starts,
``publish`` once the run has really started.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from types import TracebackType

from rig import interrupts
from rig.errors import OutputError
from rig.processes import terminating_signals_held

_inputs: dict[str, Path] = {}  # {argument: path} of the files this command reads (``reading``)


def reading(files: dict[str, str | os.PathLike[str] | None]) -> None:
    """Name the files this command reads (``{argument: path}``, None skipped): ``check`` refuses to write over any."""
    _inputs.clear()
    _inputs.update({name: Path(path) for name, path in files.items() if path is not None})


def plot_suffixes() -> tuple[str, ...]:
    """File extensions matplotlib can save a figure as without external tools (``.png``, ``.pdf``, ``.svg`` …)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return tuple(sorted(f".{ext}" for ext in FigureCanvasBase.get_supported_filetypes() if ext != "pgf"))


def check(path: str | os.PathLike[str], option: str, overwrite: bool = False, suffixes: Iterable[str] | None = None) -> Path:
    """``path`` as a ``Path`` if a file may be written there, else a one-line ``OutputError`` naming ``option``.

    Refused: a folder; a path whose folder is missing, is a file or is not writable; a file the
    command reads (``reading``); an existing file unless ``overwrite`` (and even
    then anything but a regular file, such as a device); with ``suffixes``, a name
    ending otherwise (case-insensitive).
    """
    target = Path(path)
    if target.is_dir():
        raise OutputError(option, target, "is a folder; give a file name")
    parent = target.parent
    if not parent.exists():
        raise OutputError(option, target, f"folder {parent} does not exist (it is not created for you)")
    if not parent.is_dir():
        raise OutputError(option, target, f"{parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK, effective_ids=os.access in os.supports_effective_ids):
        raise OutputError(option, target, f"folder {parent} is not writable by this user")  # its temporary goes there too
    read = next((name for name, source in _inputs.items()  # a dangling link exists() not: samefile cannot stat it
                 if target.exists() and source.exists() and os.path.samefile(target, source)), None)
    if read is not None:
        raise OutputError(option, target, f"is the file {read} reads; give the output its own name")
    if suffixes is not None:  # before the existence: an existing file of the wrong type is not one to --overwrite
        allowed = tuple(suffixes)
        if target.suffix.lower() not in allowed:
            got = f"'{target.suffix}'" if target.suffix else "no extension"
            raise OutputError(option, target, f"unknown file type ({got}); use one of {', '.join(allowed)}")
    if target.exists() or target.is_symlink():
        if not overwrite:
            raise OutputError(option, target, "already exists (give --overwrite to replace it)")
        if not target.is_file():
            raise OutputError(option, target, "exists and is not a regular file; not replacing it")
    return target


def distinct(paths: dict[str, str | os.PathLike[str] | None]) -> None:
    """A one-line ``OutputError`` if two options (``{option: path or None}``) name the same file, before any work."""
    seen: dict[Path, str] = {}
    for option, path in paths.items():
        if path is None:
            continue
        key = Path(path).resolve()
        if key in seen:
            raise OutputError(option, path, f"is also {seen[key]}'s file; give each output its own name")
        seen[key] = option


def temporary(target: Path, option: str) -> Path:
    """Create and return an empty, unique sibling of ``target`` to write into (mode from the umask)."""
    while True:
        temp = target.with_name(f".{target.stem}.{secrets.token_hex(4)}.tmp{target.suffix}")
        try:
            os.close(os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return temp
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputError(option, target, f"cannot write in its folder ({exc.strerror or exc})") from None


def publish(temp: Path, target: Path, option: str, overwrite: bool) -> None:
    """Give the complete file ``temp`` its final name ``target`` in one step.

    Without ``overwrite`` an existing ``target`` is never replaced, even one that
    appeared since ``check`` (a hard link fails if the name is taken); on a file
    system without hard links the check and the rename are two steps.
    """
    check(target, option, overwrite)
    if overwrite:
        os.replace(temp, target)
    else:
        try:
            os.link(temp, target)
        except FileExistsError:
            raise OutputError(option, target, "already exists (give --overwrite to replace it)") from None
        except OSError:  # no hard links here (FAT, some network mounts)
            os.replace(temp, target)
        else:
            os.unlink(temp)
    _sync_folder(target.parent)


def _sync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (best effort: not every file system can fsync a folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write(path: str | os.PathLike[str], option: str, overwrite: bool, writer: Callable[[Path], None],
          suffixes: Iterable[str] | None = None) -> Path:
    """Run ``writer(temp_path)``, then publish the file at ``path``; returns the final path.

    ``writer`` writes the whole file at the path it is given (any format that
    takes a file name). If it raises, nothing is left behind and an existing
    ``path`` is untouched; an ``OSError`` becomes a one-line ``OutputError``.
    """
    with Batch(option, overwrite) as batch:
        return batch.write(path, writer, suffixes)


class Batch:
    """Files one command writes together, all or none (``with Batch(option, overwrite) as batch``).

    ``batch.write`` checks each path and writes it into a temporary sibling (``batch.stage`` hands the temporary to
    the caller, to fill by other means: ``rig demo``'s log, written by the run's log process); a ``with`` block that ends normally
    publishes them all, in the order written. One that ends by an exception (Ctrl-C included), or a publish that
    fails, removes every temporary and every file published so far: none of the batch's files is left, and an
    existing file is untouched (unless ``overwrite`` and already replaced when publishing failed).
    """

    def __init__(self, option: str, overwrite: bool) -> None:
        self.option = option
        self.overwrite = overwrite
        self._staged: list[tuple[Path, Path]] = []  # (temporary, target)
        self._withdrawn: list[Path] = []  # files of an earlier batch that this one replaces by their absence

    def __enter__(self) -> "Batch":
        return self

    def stage(self, path: str | os.PathLike[str], suffixes: Iterable[str] | None = None) -> Path:
        """Check ``path`` and return its temporary (empty) for the caller to fill by any means, another process
        included; what it holds when the batch ends appears at ``path``."""
        target = check(path, self.option, self.overwrite, suffixes)
        temp = temporary(target, self.option)
        self._staged.append((temp, target))
        return temp

    def write(self, path: str | os.PathLike[str], writer: Callable[[Path], None], suffixes: Iterable[str] | None = None) -> Path:
        """Check ``path`` and run ``writer(temp_path)`` (see ``write``); the file appears at ``path`` when the batch ends."""
        temp = self.stage(path, suffixes)
        target = Path(path)
        try:
            writer(temp)
            with open(temp, "rb+") as f:
                os.fsync(f.fileno())
        except OSError as exc:
            raise OutputError(self.option, target, f"cannot write ({exc.strerror or exc})") from None
        return target

    def withdraw(self, path: str | os.PathLike[str]) -> None:
        """Remove the existing file ``path`` when the batch publishes (an earlier report's figure that this one does
        not draw), checked as ``write`` checks it; a batch that fails leaves it as it was."""
        target = check(path, self.option, self.overwrite)
        if target.exists():
            self._withdrawn.append(target)

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        """Publish every file, or remove them all; a Ctrl-C or SIGTERM meanwhile waits until that is done. A Ctrl-C
        that a library swallowed on its way (``rig.interrupts``) removes them all too, and is raised again."""
        published: list[Path] = []
        complete = False
        interrupted = kind is None and interrupts.requested()
        with terminating_signals_held():
            try:
                if kind is None and not interrupted:
                    for temp, target in self._staged:
                        try:
                            publish(temp, target, self.option, self.overwrite)
                        except OSError as error:
                            raise OutputError(self.option, target, f"cannot write ({error.strerror or error})") from None
                        published.append(target)
                    for target in self._withdrawn:
                        target.unlink(missing_ok=True)
                    complete = True
                    interrupts.settle()  # published: a signal held meanwhile, or a later one, changes nothing
            finally:
                for path in [temp for temp, _ in self._staged] + ([] if complete else published):
                    path.unlink(missing_ok=True)
        if interrupted:
            raise KeyboardInterrupt


@contextlib.contextmanager
def folder(path: str | os.PathLike[str], option: str) -> Iterator[Path]:
    """The output folder ``path`` of a command, for the ``with`` block: created if missing (its parent is not); a
    folder it created is removed again if the block leaves it empty (a command that failed before writing into it,
    or whose ``Batch`` took back what it wrote). A one-line ``OutputError`` naming ``option`` if ``path`` is a file
    or its parent folder is missing."""
    out = Path(path)
    if not out.parent.is_dir():
        raise OutputError(option, out, f"folder {out.parent} does not exist (it is not created for you)")
    if out.exists() and not out.is_dir():
        raise OutputError(option, out, "is a file, not a folder")
    created = not out.exists()
    out.mkdir(exist_ok=True)
    try:
        yield out
    finally:
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
