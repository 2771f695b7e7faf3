"""Helpers shared by subcommands: rig loading with overrides, JSON output, progress bars."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from rig import config, interrupts, overrides, schema
from rig.errors import ConfigError, RigError

if TYPE_CHECKING:
    from identification.export import FitVerdict

T = TypeVar("T")
#: most time steps (or samples) a command simulates: ~10⁸ bytes per stored signal, seconds to minutes of CPU
MAX_STEPS = 1_000_000


def add_rig_arguments(parser: argparse.ArgumentParser, required: bool = True) -> None:
    """``--rig PATH``, ``--plant PATH.toml`` and repeatable ``--set KEY=VALUE``."""
    parser.add_argument("--rig", required=required, help="rig description (TOML), e.g. rigs/helicopter.toml")
    parser.add_argument(
        "--plant",
        metavar="PATH.toml",
        help="a file whose [plant] table replaces the rig file's (e.g. from `rig identify --plant-out`); --set applies after it",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any rig or experiment value (TOML value), e.g. --set plant.delay_s=0.02; KEY= (nothing after =) "
             "removes KEY, so its default applies",
    )


def seconds_type(minimum: float, *, inclusive: bool = False) -> Callable[[str], float]:
    """An argparse ``type`` for a finite duration [s] above ``minimum`` (or at it, ``inclusive``); anything else is
    refused in words (argparse names a bare ``ValueError`` by the type's function name)."""
    bound = f"{'≥' if inclusive else '>'} {minimum:g}"

    def seconds(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not ((value >= minimum if inclusive else value > minimum) and value < math.inf):
            raise argparse.ArgumentTypeError(f"must be a finite number of seconds {bound}, got {text!r}")
        return value

    return seconds


def add_overwrite_argument(parser: argparse.ArgumentParser) -> None:
    """``--overwrite``: let the command replace files it writes that exist already."""
    parser.add_argument("--overwrite", action="store_true", help="replace output files that exist (default: refuse)")


def load_options(cls: type[T], args: argparse.Namespace) -> T:
    """The options of ``args`` named like the fields of dataclass ``cls``, validated by ``rig.schema``.

    Constraints live in the fields' metadata as for rig files (every number
    finite unless a field says otherwise); a bad value is a one-line
    ``ConfigError`` naming the option (``--t1: must be > 0.0, got -1.0``).
    Options left unset (None) take the field's default.
    """
    data = {f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if getattr(args, f.name, None) is not None}
    try:
        return schema.load(cls, data)
    except ConfigError as exc:
        raise ConfigError("--" + exc.key.replace("_", "-"), exc.message) from None


def check_steps(option: str, span_s: float, step_s: float, what: str = "steps") -> None:
    """``ConfigError`` naming ``option`` if ``span_s`` [s] holds more than ``MAX_STEPS`` steps of ``step_s`` [s]."""
    steps = span_s / step_s
    if not steps <= MAX_STEPS:
        raise ConfigError(option, f"{span_s:g} s in steps of {step_s:g} s is {steps:.3g} {what}; at most {MAX_STEPS}")


def check_fifo(priority: int) -> None:
    """``ConfigError`` naming ``--fifo`` unless ``priority`` is a SCHED_FIFO priority 1..99, or 0 (off)."""
    if not 0 <= priority <= 99:
        raise ConfigError("--fifo", f"SCHED_FIFO priority must be 1..99 (0 = off), got {priority}")


def check_cpus(cpus: tuple[int, ...]) -> None:
    """``ConfigError`` naming ``--cpu`` for a CPU this process may not run on (a typo, or a CPU the machine lacks)."""
    allowed = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    unknown = [cpu for cpu in cpus if allowed is not None and cpu not in allowed]
    if unknown:
        raise ConfigError("--cpu", f"CPU {unknown[0]} is not one this process may run on ({', '.join(map(str, sorted(allowed)))})")


def split_overrides(overrides: list[str], experiment: str | None) -> list[str]:
    """Map ``experiment.KEY=V`` to ``experiment.<experiment>.KEY=V``; rig keys, and ``experiment.<experiment>`` itself
    (the whole table) or its keys, pass through. ``experiment.<other experiment>.KEY``, where KEY is no parameter of
    this experiment's, is refused naming it: it would change nothing this run does."""
    out = []
    own = f"experiment.{experiment}"
    for item in overrides:
        key = item.split("=", 1)[0].strip()
        if "=" in item and experiment and key.startswith("experiment.") and key != own and not key.startswith(f"{own}."):
            # (without "=" it stays as typed: its refusal quotes what the user wrote)
            _refuse_another_experiments_key(key, experiment)
            item = f"{own}.{item[len('experiment.'):]}"
        out.append(item)
    return out


def _refuse_another_experiments_key(key: str, experiment: str) -> None:
    """``ConfigError`` naming ``key`` when it is ``experiment.<another experiment>[.…]`` and not a parameter of ``experiment``."""
    from experiments.base import EXPERIMENTS, experiment_class

    first = key.split(".")[1]
    if first in EXPERIMENTS and experiment in EXPERIMENTS and first not in {
            f.name for f in dataclasses.fields(experiment_class(experiment).params_class)}:
        raise ConfigError(key, f"sets the {first} experiment's parameters, and this run is {experiment}: its own are "
                               f"experiment.KEY or experiment.{experiment}.KEY")


def read_plant_file(path: str) -> tuple[dict[str, Any], "FitVerdict | None"]:
    """The ``[plant]`` table of the TOML file ``path`` and how ``rig identify`` judged that fit (its ``[identification]``
    table as an ``export.FitVerdict``; None for a file without one). ``ConfigError`` naming ``--plant`` otherwise, or
    naming a key that is neither a plant file's nor a rig file's (a rig file is a plant file too)."""
    if Path(path).is_dir():
        raise ConfigError("--plant", "is a folder, not a TOML file", path)
    if not Path(path).is_file():
        raise ConfigError("--plant", "no such file", path)
    document = config.read_document(path)
    table = document.get("plant")
    if not isinstance(table, dict):
        raise ConfigError("--plant", "the file has no [plant] table", path)
    rig_keys = {f.name for f in dataclasses.fields(config.RigConfig)}
    for key in document:
        if key not in rig_keys and key != "identification":  # a typo would drop what it holds (the unstable-fit warning)
            hint = schema.did_you_mean(key, ["identification", *sorted(rig_keys)])
            raise ConfigError(key, f"no table of a plant file (plant, identification) or of a rig file{hint}", path)
    if "identification" not in document:
        return table, None
    from identification.export import FitVerdict

    return table, schema.load(FitVerdict, document["identification"], "identification", path)


def unstable_fit_text(verdict: "FitVerdict") -> str:
    """``an unstable fit that rig identify did not score: its pole at … grows more than e-fold over the …-s record``."""
    return f"an unstable fit that rig identify did not score: its {verdict.unstable_note()}"


def plant_table(path: str) -> dict[str, Any]:
    """The ``[plant]`` table of ``path`` (``read_plant_file``), for a command whose plant a loop may hold (``rig run``,
    ``rig plant``, ``rig emulate``, closed-loop replay): a fit that ``rig identify --plant-out`` kept though unstable
    loads with one line on stderr — identify never scored it, and without a loop that holds it it diverges (``rig run``
    keeps its safety envelope). Open-loop replay, where nothing can hold it, refuses it instead (``rig.replay``)."""
    table, verdict = read_plant_file(path)
    if verdict is not None and verdict.unstable:
        print(f"rig: --plant {path}: {unstable_fit_text(verdict)}; it diverges unless a loop holds it", file=sys.stderr)
    return table


def load_rig(args: argparse.Namespace, experiment: str | None = None) -> tuple[config.RigConfig, dict[str, Any]]:
    """The rig config and effective document for ``args.rig``, its ``[plant]`` replaced by ``args.plant``'s, with ``args.overrides``."""
    assignments = split_overrides(args.overrides, experiment)
    plant_path = getattr(args, "plant", None)
    if not plant_path:
        return config.load(args.rig, assignments)
    document = config.read_document(args.rig)
    document["plant"] = plant_table(plant_path)
    try:  # the file's own [plant] first, so what is wrong in it is named in it (not in the rig file)
        config.from_document(document, args.rig)
    except ConfigError as exc:
        if exc.key == "plant" or exc.key.startswith(("plant.", "plant[")):
            raise ConfigError(exc.key, exc.message, plant_path) from None
        # anything else is the rig file's, and the --set below may mend it: judged with them
    document = overrides.apply(document, assignments)
    return config.from_document(document, args.rig), document


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def print_json(data: Any, one_line: bool = False) -> None:
    """Print strict JSON (non-finite numbers become null) on stdout, indented or ``one_line`` (a JSON-lines stream).

    The object is a command's outcome (``rig emulate``'s stream of lines is printed by itself): the command is settled
    first (``rig.interrupts.settle``), so a signal cannot cut it short or follow it with another."""
    text = json.dumps(_clean(data), indent=None if one_line else 2, allow_nan=False)
    interrupts.settle()
    sys.stdout.write(text + "\n")


def error_text(error: BaseException) -> str:
    """What went wrong, in one line: a ``RigError``'s message (the CLI's line on stderr says it), ``interrupted`` for
    Ctrl-C, else the exception's type and message (the last line of its traceback)."""
    if isinstance(error, KeyboardInterrupt):
        return "interrupted"
    return str(error) if isinstance(error, RigError) else f"{type(error).__name__}: {error}"


def failure_record(args: argparse.Namespace, error: BaseException) -> dict[str, Any]:
    """The one object a ``--json`` command prints when ``error`` stopped it (``rig.cli``), unless its parser sets its
    own ``json_failure`` (``rig run``: the run's summary): ``command`` as typed (``design sigma``) and ``error``. A
    command whose ``--json`` is a stream of one-line objects (``rig emulate``) sets ``json_lines``: this one is a line too."""
    return {"command": args.prog.removeprefix("rig "), "error": error_text(error)}


def progress_bar(enabled: bool) -> Progress | None:
    """A rich progress bar on stderr (None when disabled, or when stderr is not a terminal: a bar nobody watches
    would only leave an empty line in a captured stderr)."""
    if not enabled or not sys.stderr.isatty():
        return None
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:.0f}/{task.total:.0f} s"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    )
