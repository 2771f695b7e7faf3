"""The JSON form of I/O board frames, shared by the firmware's test vectors and its codec tool.

``firmware/build/ioboard-codec decode`` prints, per hex frame, the same JSON
object ``decode_line`` builds here, byte for byte (``json.dumps`` with compact
separators, keys in this order), so the C and Python codecs can be compared
with ``diff``:

- a message: ``{"type": NAME, "seq": N, FIELD: VALUE, ...}``, its fields in
  the order of its dataclass (``OutputKind`` by name, ``OutputInfo`` as an
  object, tuples as lists);
- anything else (a malformed frame, skipped or left-over bytes, several
  frames on one line): ``{"events": [...], "skipped_bytes": N,
  "pending_bytes": M}``, each event a message or ``{"error": KIND}``.

``message_from_json`` is the inverse of ``message_json`` (what ``encode`` does).
"""

from __future__ import annotations

import dataclasses
import json
import re
from typing import Any

from drivers.ioboard import codec

ALL_MESSAGES: dict[int, type[codec.Message]] = {**codec.HOST_MESSAGES, **codec.BOARD_MESSAGES}
ACCEPT: dict[str, dict[int, type[codec.Message]]] = {"host": codec.HOST_MESSAGES, "board": codec.BOARD_MESSAGES, "all": ALL_MESSAGES}


def type_name(cls: type[codec.Message]) -> str:
    """PROTOCOL.md's name of a message class: ``ConfigureOutput`` → ``CONFIGURE_OUTPUT``."""
    return re.sub(r"(?<!^)(?=[A-Z])", "_", cls.__name__).upper()


BY_NAME: dict[str, type[codec.Message]] = {type_name(cls): cls for cls in ALL_MESSAGES.values()}


def _plain(value: Any) -> Any:
    if isinstance(value, codec.OutputKind):
        return value.name
    if isinstance(value, codec.OutputInfo):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def message_json(message: codec.Message) -> dict[str, Any]:
    """``message`` (with its ``seq``) as a JSON-ready dict."""
    fields = {f.name: _plain(getattr(message, f.name)) for f in dataclasses.fields(message) if f.name != "seq"}
    return {"type": type_name(type(message)), "seq": message.seq, **fields}


def message_from_json(obj: dict[str, Any]) -> codec.Message:
    """The message a ``message_json`` dict describes (raises ``KeyError``/``ValueError`` on a bad one)."""
    cls = BY_NAME[obj["type"]]
    kwargs: dict[str, Any] = {k: v for k, v in obj.items() if k != "type"}
    if cls is codec.ConfigureOutput:
        kwargs["kind"] = codec.OutputKind[kwargs["kind"]]
    if cls is codec.Info:
        kwargs["outputs"] = tuple(codec.OutputInfo(**o) for o in kwargs["outputs"])
    return cls(**kwargs)


def event_json(event: codec.Message | codec.FrameError) -> dict[str, Any]:
    """A decoder event as JSON: the message, or ``{"error": kind}``."""
    return {"error": event.kind} if isinstance(event, codec.FrameError) else message_json(event)


def decode_line(data: bytes, accept: str = "all") -> dict[str, Any]:
    """What one line of ``ioboard-codec decode --accept ACCEPT`` prints for the frame bytes ``data``."""
    decoder = codec.FrameDecoder(ACCEPT[accept])
    decoder.receive_data(data)
    events = decoder.events()
    pending = decoder.pending_bytes
    if len(events) == 1 and isinstance(events[0], codec.Message) and not decoder.stats.skipped_bytes and not pending:
        return message_json(events[0])
    return {"events": [event_json(e) for e in events], "skipped_bytes": decoder.stats.skipped_bytes, "pending_bytes": pending}


def dumps(obj: dict[str, Any]) -> str:
    """The one-line JSON text both codecs print."""
    return json.dumps(obj, separators=(",", ":"))


def loads(text: str) -> dict[str, Any]:
    """One line of JSON as a dict."""
    return json.loads(text)


def json_type(text: str) -> str | None:
    """The message type a JSON line names (None for an event list)."""
    return loads(text).get("type")
