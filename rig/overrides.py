"""``--set key=value`` overrides applied to a rig document before validation.

Values are parsed as TOML values (``[1, 0.4]``, ``2.0``, ``true``, ``"text"``);
anything that is not valid TOML is taken as a bare string, so
``--set plant.model=linear`` works without quotes. Nothing after the ``=``
(``--set devices.ioboard.stale_ms=``) removes the key, so its default applies
(``""`` is the empty string); a key the document does not hold is refused.
"""

from __future__ import annotations

import copy
import tomllib
from typing import Any

from rig.errors import ConfigError


def parse_value(text: str) -> Any:
    """Parse one override value as a TOML value, falling back to a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


REMOVE = object()  # parse_assignment's value of ``KEY=``: remove KEY


def parse_assignment(item: str) -> tuple[list[str], Any]:
    """Split ``a.b.c=value`` into its key path and parsed value (``REMOVE`` for nothing after the ``=``)."""
    key, sep, value = item.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")) or not key.isprintable():
        # quoted as typed, unless it holds a line break or another control character: the refusal stays one line
        raise ConfigError(item if item.isprintable() else repr(item), "expected --set KEY=VALUE with a dotted KEY", "--set")
    value = value.strip()
    return key.split("."), parse_value(value) if value else REMOVE


def apply(document: dict[str, Any], assignments: list[str]) -> dict[str, Any]:
    """Return a copy of ``document`` with every ``key=value`` assignment applied."""
    result = copy.deepcopy(document)
    for item in assignments:
        path, value = parse_assignment(item)
        if value is REMOVE:
            _remove(result, path)
            continue
        node = result
        for i, part in enumerate(path[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(".".join(path[: i + 1]), "is a value, not a table; cannot set a key inside it", "--set")
            node = child
        node[path[-1]] = value
    return result


def _remove(document: dict[str, Any], path: list[str]) -> None:
    """Delete the key at ``path`` of ``document``; ``ConfigError`` naming it when the document does not hold it (a
    misspelt key would otherwise change nothing without a word)."""
    node: Any = document
    for part in path[:-1]:
        node = node.get(part) if isinstance(node, dict) else None
    key = ".".join(path)
    if not isinstance(node, dict) or path[-1] not in node:
        raise ConfigError(key, "is not in the rig document: nothing to remove (a key of the rig file that it leaves out has its default already)", "--set")
    del node[path[-1]]
