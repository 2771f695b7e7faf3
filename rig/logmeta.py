"""Typed reading of a log's metadata: a part of a record → the type that describes it, checked by ``rig.schema``.

A run writes its plan into the log's metadata (``experiment``: parameters,
windows, the excitation; ``run``: the loop rate; ``metrics``). A command that
analyses the log reads the parts it uses back through the dataclass (or plain
type) that describes them, before any numbers are touched: a record edited by
hand or written by another tool — a key missing, a value of the wrong type,
not finite, out of range, inconsistent — is a ``MetadataError`` naming the
log, the record and the dotted key
(``runs/x.mcap: metadata 'experiment': excitation.window_s: expected 2 items, got 1``),
never an exception deep in an estimator.

Only the part asked for is read: a record holds more than one reader needs (the
experiment's name, its checked plan, …), and that is the writer's business.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, TypeVar

from rig import schema
from rig.errors import ConfigError, MetadataError

if TYPE_CHECKING:
    from rig.logread import Log

T = TypeVar("T")


def _walk(log: Log, record: str, key: str) -> tuple[bool, Any]:
    """``(True, value)`` at the dotted ``key`` of metadata ``record``, or ``(False, the first step that is missing)``;
    ``MetadataError`` if a step on the way is not a table."""
    data: Any = log.meta(record)
    path = ""
    for name in key.split("."):
        if not isinstance(data, Mapping):
            raise MetadataError(log.path, record, path, f"expected a table, got {schema.shown(data)}")
        path = f"{path}.{name}" if path else name
        if name not in data:
            return False, path
        data = data[name]
    return True, data


def has(log: Log, record: str, key: str) -> bool:
    """Whether ``log`` has metadata ``record`` and it holds the dotted ``key`` (``MetadataError`` if a step on the
    way to it is not a table: a malformed record is refused, not taken for one without the key)."""
    return record in log.metadata and _walk(log, record, key)[0]


def part(log: Log, record: str, key: str) -> Any:
    """The value at the dotted ``key`` of metadata ``record`` of ``log`` (``LogError`` if the record is missing;
    ``MetadataError`` naming the key if it, or a table on the way to it, is)."""
    found, value = _walk(log, record, key)
    if not found:
        raise MetadataError(log.path, record, value, "missing required key")
    return value


def table(log: Log, record: str, key: str) -> Mapping[str, Any]:
    """``part``, which must be a table (its values are not checked: free-form data such as an experiment's metrics)."""
    value = part(log, record, key)
    if not isinstance(value, Mapping):
        raise MetadataError(log.path, record, key, f"expected a table, got {schema.shown(value)}")
    return value


def load(log: Log, record: str, tp: type[T] | Any, key: str, **constraints: Any) -> T:
    """The part at ``key`` of metadata ``record`` as ``tp`` (a dataclass — its field constraints and ``validate`` —
    or a plain type such as ``tuple[float, float]``), meeting ``constraints`` (``rig.schema`` field metadata:
    ``min``, ``gt``, ``each``, ``increasing``, …); ``MetadataError`` naming the dotted key otherwise."""
    data = part(log, record, key)
    try:
        value = schema.load(tp, data, key)
        schema.check(constraints, value, key)
    except ConfigError as exc:
        raise MetadataError(log.path, record, exc.key, exc.message) from None
    return value


def refuse(log: Log, record: str, error: ConfigError, key: str = "") -> MetadataError:
    """``error`` (a check of a part already loaded, its key relative to ``key``) as the ``MetadataError`` of ``record``."""
    return MetadataError(log.path, record, f"{key}.{error.key}" if key else error.key, error.message)


def shown_table(log: Log, record: str, key: str, problems: list[str], *, of_tables: bool = False) -> dict[str, Any]:
    """For a display of the log (``rig info``, ``rig report``): the table at ``key`` of ``record``, ``{}`` if either is
    absent; with ``of_tables``, only its entries that are tables themselves (a device's counters). What is not a table
    is left out and its ``MetadataError`` line appended to ``problems``: one bad record must not hide the rest."""
    try:
        if not has(log, record, key):
            return {}
        found = dict(table(log, record, key))
    except MetadataError as exc:
        problems.append(str(exc))
        return {}
    if not of_tables:
        return found
    kept = {}
    for name, entry in found.items():
        if isinstance(entry, Mapping):
            kept[str(name)] = dict(entry)
        else:
            problems.append(str(MetadataError(log.path, record, f"{key}.{name}", f"expected a table, got {schema.shown(entry)}")))
    return kept


def dotted_rows(record: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """A nested record (metrics, parameters, device health) as ``(dotted.key, value)`` rows, in its order, for
    display (``rig info``, ``rig report``); an empty table gives no row, a value that is no table (a hand-edited
    log's) one row under ``prefix``."""
    if not isinstance(record, Mapping):
        return [(prefix.rstrip("."), record)]
    rows = []
    for key, value in record.items():
        if isinstance(value, Mapping):
            rows += dotted_rows(value, f"{prefix}{key}.")
        else:
            rows.append((f"{prefix}{key}", value))
    return rows
