"""What a ``rig.schema`` dataclass accepts, as text: each dotted key with its type, bounds, default and doc.

``rig run NAME --help`` lists the experiment's parameters this way, from the
same dataclass and field metadata ``schema.load`` checks them against, so the
listing cannot drift from what the loader accepts.
"""

from __future__ import annotations

import dataclasses
import json
import textwrap
import types
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

_BOUNDS = (("gt", "> {}"), ("min", ">= {}"), ("max", "<= {}"))


@dataclass(frozen=True)
class KeyDoc:
    """One settable key of a schema dataclass."""

    key: str  # dotted, from the dataclass's own prefix (``chirp.f0_hz``; ``[]`` marks a list of tables' items)
    kind: str  # ``number > 0``, ``"stepped" | "chirp"``, ``table``, …
    default: str  # ``required``, or the default as TOML-like text
    doc: str  # the field's ``doc`` metadata (with its unit), or ""


def keys(cls: type, prefix: str = "") -> Iterator[KeyDoc]:
    """Every key of dataclass ``cls`` under ``prefix``, depth first; a nested table's keys follow its own line."""
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        key = f"{prefix}.{f.name}" if prefix else f.name
        tp = hints[f.name]
        optional = type(None) in get_args(tp) if get_origin(tp) in (Union, types.UnionType) else False
        kind = " or ".join(_kind(m) for m in _members(tp))
        bounds = [text.format(_value(f.metadata[name])) for name, text in _BOUNDS if name in f.metadata]
        if "choices" in f.metadata:
            bounds.append("one of " + " | ".join(_value(c) for c in f.metadata["choices"]))
        if bounds:
            kind += (", each " if f.metadata.get("each") else " ") + " and ".join(bounds)
        if f.metadata.get("nonempty"):
            kind += ", not empty"
        if f.metadata.get("increasing"):
            kind += ", each item above the one before"
        if f.metadata.get("channel"):
            kind += f", {'each ' if _is_list(tp) else ''}a {f.metadata['channel']} channel of the rig"
        kind += ", or none" if optional else ""
        yield KeyDoc(key, kind, _default(f), str(f.metadata.get("doc", "")))
        table = _table_of(tp)
        if table is not None:
            yield from keys(table, key + ("[]" if _is_list(tp) else ""))


def render(cls: type, prefix: str, values: Mapping[str, Any] | None = None, width: int = 100) -> str:
    """The keys of ``cls`` as an indented listing, each ``prefix.KEY`` line followed by its wrapped description;
    ``values`` (the table a rig file gives ``prefix``) adds what it sets each key to."""
    lines = []
    for doc in keys(cls):
        lines.append(f"  {prefix}.{doc.key}")
        text = f"{doc.kind}; {doc.default}"
        found = _lookup(values or {}, doc.key)
        if found is not _ABSENT and not isinstance(found, dict):
            text += f"; this rig: {_value(found)}"
        text += f" — {doc.doc}" if doc.doc else ""
        lines += textwrap.wrap(text, width, initial_indent="      ", subsequent_indent="      ")
    return "\n".join(lines)


_ABSENT = object()


def _lookup(values: Mapping[str, Any], key: str) -> Any:
    """The value at dotted ``key`` in nested ``values`` (``_ABSENT`` if not there; list items are not looked into)."""
    node: Any = values
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return _ABSENT
        node = node[part]
    return node


def _members(tp: Any) -> list[Any]:
    """The non-None members of a union (``[tp]`` for any other type)."""
    if get_origin(tp) in (Union, types.UnionType):
        return [a for a in get_args(tp) if a is not type(None)]
    return [tp]


def _is_list(tp: Any) -> bool:
    return any(get_origin(m) in (list, tuple) for m in _members(tp))


def _table_of(tp: Any) -> type | None:
    """The dataclass a field holds (itself, optional, or as the items of a list), if any."""
    for member in _members(tp):
        inner = get_args(member)[0] if get_origin(member) in (list, tuple) and get_args(member) else member
        if dataclasses.is_dataclass(inner):
            return inner
    return None


def _kind(tp: Any) -> str:
    """``tp`` in the words of a TOML value."""
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return "table"
    if origin in (Union, types.UnionType):
        members = " or ".join(_kind(m) for m in _members(tp))
        return members + (" or none" if type(None) in get_args(tp) else "")
    if origin is Literal:
        return " | ".join(_value(c) for c in get_args(tp))
    if origin in (list, tuple):
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            return "[" + ", ".join(_kind(a) for a in args) + "]"
        return f"list of {_plural(_kind(args[0]) if args else 'any')}"
    if origin is dict:
        args = get_args(tp)
        return f"table of {_plural(_kind(args[1]) if args else 'any')}"
    return {float: "number", int: "integer", bool: "true | false", str: "string"}.get(tp, "any")


def _plural(kind: str) -> str:
    return kind + "s" if kind in ("number", "integer", "string", "table") else kind


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "required"
    if dataclasses.is_dataclass(value):
        return "default: the defaults below"
    return "default: unset" if value is None else f"default {_value(value)}"


def _value(value: Any) -> str:
    """A default, bound or choice as it would be written in TOML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_value(v)}" for k, v in value.items()) + "}"
    return json.dumps(value) if isinstance(value, str) else str(value)
