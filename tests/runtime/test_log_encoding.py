"""The writer process's block encoding gives the very bytes of the one-message-at-a-time path.

``RowType.encode_block`` (NumPy, straight to the wire format) against the
protobuf library's ``SerializeToString`` of each row; ``log_process.Messages``
(records built a block at a time, written into the open chunk at once)
against ``mcap``'s ``Writer.add_message`` of each message; and a whole log
written by ``write_log`` both ways.
"""

from __future__ import annotations

import io
import math
import pickle
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.writer import CompressionType, Writer

from rig import colstore, log_process
from rig.log_process import LENGTH, Messages, write_log
from rig.protolog import RowType, varint

EDGE_FLOATS = [0.0, -0.0, math.nan, -math.nan, math.inf, -math.inf, 5e-324, -5e-324, 1.7976931348623157e308, 1.0, -0.5,
               struct.unpack("<d", struct.pack("<Q", 0x7FF0000000000001))[0]]  # a signalling NaN payload
EDGE_INTS = [0, 1, -1, 127, 128, -128, 16383, 16384, 2**31, -(2**31), 2**62, 2**63 - 1, -(2**63)]
FIELDS = {"t_ns": ("integer", "[ns]"), "x": ("number", "[rad]"), "k": ("integer", "count"), "ok": ("boolean", "flag")}
# 20 fields: numbers 16 and up take two-byte tags
WIDE = {f"f{i}": (("number", "integer", "boolean")[i % 3], "") for i in range(20)}


def reference(rtype: RowType, block: dict, n: int) -> list[bytes]:
    """Each row through a protobuf message object, as ``RowType.encode`` did before block encoding."""
    listed = {k: (v.tolist() if isinstance(v, np.ndarray) else list(v)) for k, v in block.items()}
    return [rtype.encode({k: v[i] for k, v in listed.items()}) for i in range(n)]


def check(rtype: RowType, block: dict, n: int) -> None:
    data, lengths = rtype.encode_block(block, n)
    expected = reference(rtype, block, n)
    assert lengths.tolist() == [len(m) for m in expected]
    assert data.tobytes() == b"".join(expected)
    for m in expected:  # and each message parses back
        rtype.cls.FromString(m)


def test_varint_matches_the_wire_format() -> None:
    assert [varint(v) for v in (0, 1, 127, 128, 300, 2**64 - 1)] == [
        b"\x00", b"\x01", b"\x7f", b"\x80\x01", b"\xac\x02", b"\xff" * 9 + b"\x01"]


def test_edge_values_encode_as_the_protobuf_library_does() -> None:
    rtype = RowType("/t", "rig.T", FIELDS)
    n = len(EDGE_FLOATS) * len(EDGE_INTS)
    x = np.repeat(np.array(EDGE_FLOATS), len(EDGE_INTS))
    k = np.tile(np.array(EDGE_INTS, dtype=np.int64), len(EDGE_FLOATS))
    block = {"t_ns": k[::-1].copy(), "x": x, "k": k, "ok": np.arange(n) % 2 == 0}
    check(rtype, block, n)
    zeros = {"t_ns": np.zeros(3, dtype=np.int64), "x": np.zeros(3), "k": np.zeros(3, dtype=np.int64), "ok": np.zeros(3, bool)}
    data, lengths = rtype.encode_block(zeros, 3)
    assert lengths.tolist() == [0, 0, 0] and data.size == 0  # proto3 writes no field at its zero value
    check(rtype, zeros, 3)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_random_rows_encode_as_the_protobuf_library_does(data) -> None:
    rtype = RowType("/w", "rig.Wide", WIDE)
    n = data.draw(st.integers(1, 40))
    floats = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from(EDGE_FLOATS)
    ints = st.integers(-(2**63), 2**63 - 1) | st.sampled_from(EDGE_INTS)
    block = {}
    for name, (jtype, _) in WIDE.items():
        if data.draw(st.booleans(), label=f"{name} left out") and name != "f0":
            continue  # a missing column: its default (NaN, 0, False)
        values = data.draw(st.lists({"number": floats, "integer": ints, "boolean": st.booleans()}[jtype], min_size=n, max_size=n))
        as_list = data.draw(st.booleans(), label=f"{name} as a list")  # a "msg" item's columns are lists
        block[name] = values if as_list else np.array(values, dtype={"number": float, "integer": np.int64, "boolean": bool}[jtype])
    check(rtype, block, n)


def test_other_columns_go_row_by_row_with_the_same_result() -> None:
    strings = RowType("/s", "rig.S", {"t_ns": ("integer", ""), "text": ("string", ""), "v": ("array", ""), "x": ("number", "")})
    check(strings, {"t_ns": [1, 2, 3], "text": ["", "é", None], "v": [[], [1.0, -0.0], None], "x": [None, 2.0, math.nan]}, 3)
    rtype = RowType("/t", "rig.T", FIELDS)
    check(rtype, {"t_ns": [5, None], "x": [None, 1.5], "k": [7, -7], "ok": [True, None]}, 2)
    check(rtype, {"t_ns": np.array([1, 2], dtype=np.uint64), "x": np.array([1, 2], dtype=np.int32), "ok": [1, 0]}, 2)
    with pytest.raises(TypeError):  # a bool in an integer field: refused, as one row at a time refuses it
        rtype.encode_block({"t_ns": [1, 2], "k": [True, False]}, 2)
    with pytest.raises(TypeError):  # a float in an integer field stops the writer, as one row at a time does
        rtype.encode_block({"t_ns": [1.5]}, 1)
    with pytest.raises((TypeError, ValueError)):
        rtype.encode_block({"t_ns": np.array([2**64 - 1], dtype=np.uint64)}, 1)  # does not fit an int64


def one_by_one(writer: Writer, cid: int, log_times: np.ndarray, sequence: int, data: np.ndarray, lengths: np.ndarray) -> None:
    raw, offsets = data.tobytes(), np.concatenate([[0], np.cumsum(lengths)]).tolist()
    for i, t in enumerate(log_times.tolist()):
        writer.add_message(cid, log_time=t, publish_time=t, data=raw[offsets[i]:offsets[i + 1]], sequence=sequence + i)


@pytest.mark.parametrize("chunk_size", [1, 100, 1000, 64 * 1024])
def test_block_writes_give_the_file_add_message_gives(chunk_size: int) -> None:
    files = []
    for bulk in (True, False):
        out = io.BytesIO()
        writer = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile="", library="test")
        sid = writer.register_schema("s", "protobuf", b"x" * 3000)  # the open chunk starts past a small limit
        cids = [writer.register_channel(f"/c{i}", "protobuf", sid) for i in range(3)]
        messages = Messages(writer)
        assert messages.bulk
        sequences = [0, 0, 2**32 - 40]
        for b in range(30):
            rng_b = np.random.default_rng(b)
            c = int(rng_b.integers(3))
            n = int(rng_b.integers(0, 60))
            lengths = rng_b.integers(0, 200, n)
            data = rng_b.integers(0, 256, int(lengths.sum()), dtype=np.uint8)
            log_times = 1_700_000_000_000_000_000 + rng_b.integers(0, 10**9, n)  # out of order, too
            if n and c == 2 and sequences[2] + n > 2**32:
                n = 0
            (messages.add if bulk else lambda *a: one_by_one(writer, *a))(cids[c], log_times[:n], sequences[c], data, lengths[:n])
            sequences[c] += n
            if b % 11 == 10:
                writer.flush()
        writer.add_attachment(create_time=1, log_time=2, name="a", media_type="m", data=b"0123456789")
        writer.finish()
        files.append(out.getvalue())
    assert files[0] == files[1]


def stream_of(blocks: int) -> bytes:
    """A writer process's input: a rig channel of row blocks, an event channel, metadata."""
    spec = {"kind": "rows", "title": "rig.Sensors", "fields": {**FIELDS, "text": ("string", "")}}
    items: list[list] = [[("channel", "/sensors", 0, {"kind": "rows", "title": "rig.T", "fields": FIELDS}, {"a": "b"}),
                          ("channel", "/text", 1, spec, {}), ("channel", "/events", 2, {"kind": "foxglove.Log"}, {}),
                          ("origin", 1_700_000_000_000_000_000)]]
    rng = np.random.default_rng(1)
    for b in range(blocks):
        n = 250
        t = np.arange(b * n, (b + 1) * n, dtype=np.int64) * 1000
        columns = {"t_ns": t.tolist(), "x": rng.normal(size=n).tolist(), "k": rng.integers(-5, 5, n).tolist(), "ok": (rng.random(n) < 0.5).tolist()}
        batch = [("rows", 0, tuple(columns), list(zip(*columns.values()))),
                 ("msg", 1, int(t[0]), {"x": 1.0, "k": -3, "text": f"row {b}"}),
                 ("msg", 2, int(t[1]), {"level": "info", "kind": "note", "message": f"block {b}"})]
        if b == 3:
            batch.append(("meta", "rig", {"name": "test"}))
        items.append(batch)
    out = bytearray()
    for batch in items:
        body = pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL)
        out += LENGTH.pack(len(body)) + body
    return bytes(out)


def test_a_whole_log_is_the_same_written_a_block_or_a_message_at_a_time(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(log_process.time, "time_ns", lambda: 1_800_000_000_000_000_000)  # attachment create times
    monkeypatch.setattr(log_process.time, "monotonic", lambda: 0.0)  # no chunk closed by its age
    monkeypatch.setattr(log_process.colstore, "SEGMENT_ROWS", 3000)  # attachments on the way, too
    stream = stream_of(40)
    written = []
    calls = []
    monkeypatch.setattr(Writer, "add_message", lambda self, *a, _add=Writer.add_message, **k: calls.append(1) or _add(self, *a, **k))
    for bulk in (True, False):
        if not bulk:
            monkeypatch.setattr(Messages, "fits", lambda self, *a: False)  # every message through Writer.add_message
        path = tmp_path / f"{bulk}.mcap"
        assert write_log(open(path, "wb"), 4096, io.BytesIO(stream)) == 40 * 252
        written.append(path.read_bytes())
        assert len(calls) == (0 if bulk else 40 * 252)
    assert written[0] == written[1]


def test_a_block_of_rows_becomes_columns_of_each_field_s_type_in_the_writer() -> None:
    """The loop sends rows as tuples (``rig.columns``); the writer makes numeric fields arrays of their dtype — a
    missing number NaN — and keeps what does not convert (a missing integer, text) as a list, values in row order."""
    types = {"t_ns": "integer", "x": "number", "k": "integer", "ok": "boolean", "text": "string"}
    rows = [(0, 0.5, 3, True, "a"), (10, None, None, False, "b")]
    block = log_process.columns(("t_ns", "x", "k", "ok", "text"), rows, types)
    assert block["t_ns"].dtype == np.int64 and block["t_ns"].tolist() == [0, 10]
    assert block["x"].dtype == np.float64 and block["x"][0] == 0.5 and math.isnan(block["x"][1])
    assert block["k"] == [3, None] and block["text"] == ["a", "b"]
    assert block["ok"].dtype == np.bool_ and block["ok"].tolist() == [True, False]
    single = log_process.columns(("t_ns",), [5, 6], types)  # one field: each row is the bare value
    assert single["t_ns"].tolist() == [5, 6]


@pytest.mark.parametrize("name", ["file", "allow_pickle", "args", "x"])
def test_a_column_segment_keeps_a_field_whatever_its_name(name) -> None:
    """A field is a channel name the rig file chose (``[channels.file]``). ``np.savez(buf, **arrays)`` had raised a
    ``TypeError`` for a field named ``file`` and silently dropped one named ``allow_pickle`` (its own arguments)."""
    fields = {name: "number", "t_ns": "integer", "v": "array"}
    buffer = colstore.ColumnBuffer(fields)
    buffer.append({name: [1.5, 2.5], "t_ns": [0, 10], "v": [[1.0, 2.0], [3.0, 4.0]]}, 2)
    joined = colstore.join([colstore.unpack(colstore.pack(buffer.take()[1]))], fields)
    assert joined[name].tolist() == [1.5, 2.5] and joined["t_ns"].tolist() == [0, 10]
    assert joined["v"].tolist() == [[1.0, 2.0], [3.0, 4.0]]
