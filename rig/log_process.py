"""The MCAP writer process: reads batches of log items on stdin, writes one MCAP file.

Started by ``rig.logfile.LogWriter``; never run by hand. Items arrive as
length-prefixed pickles of lists:

- ``("channel", topic, index, spec, metadata)``: a channel; ``spec["kind"]``
  is ``rows`` (a rig channel: ``spec["title"]``, ``spec["fields"]``, one
  Protobuf type built by ``rig.protolog``), ``foxglove.Log`` or
  ``foxglove.FrameTransform`` (``spec["source"]``: the channel whose rows it is
  computed from, ``spec["recipe"]``: ``rig.attitude.Recipe``);
- ``("msg", index, t_ns, record)``: one row; ``("rows", index, fields, rows)``:
  a block of rows, each a tuple of the values of ``fields`` (``t_ns`` among
  them; a bare value when there is one field), made columns here (``columns``:
  numeric fields as arrays) so that the loop process does not;
- ``("origin", epoch_ns)``: the wall-clock time of the run's t = 0 — every
  message's ``log_time`` is ``origin + t_ns`` (the MCAP convention: epoch
  nanoseconds), recorded as the ``clock`` metadata;
- ``("meta", name, data)``; ``("view", options)``: stream to a live viewer
  (``rig.liveview``) too; ``("publish_view", path, overwrite)``: give its
  recording (written under a temporary name) its final name, as the log's.

Each row becomes one Protobuf message; every channel's rows are also kept as
columns and written as attachments (``rig.colstore``) every
``SEGMENT_ROWS`` rows and at the end. The first metadata record,
``log_format``, carries ``SCHEMA_VERSION``. Chunks are small, closed at the
latest ``CHUNK_MAX_AGE_S`` after their first message (a slow log would otherwise
keep a second or more of data in memory), and every chunk that lands is
flushed to the file at once and fsync'ed by a thread of its own (``Syncer``:
the encoding goes on meanwhile; chunks landing during an fsync are synced by
the next one). Rows are encoded and added a block at a time (``Messages``,
``RowType.encode_block``), with the same bytes as one at a time. End of input — a clean close, or the
parent dying, even by SIGKILL — finalizes the file. The file comes as an open
file descriptor (its name may change while it is written:
``LogWriter.commit``); at the end its temporary name is removed if it is still
there, i.e. if the log was never committed. Every metadata record is sealed
with a checksum (``rig.integrity``; the header's library string says so).
SIGINT, SIGTERM and SIGHUP are ignored from the first line on (the parent
spawns this process with them blocked, for the instants before): Ctrl-C,
``timeout``, ``kill -- -PGID`` or a closed SSH session hit the whole process
group, and the host then stops the run and closes the pipe; only end of input
ends this process.
"""

from __future__ import annotations

import signal

if __name__ == "__main__":  # before the imports below, which take a while
    for _signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(_signum, signal.SIG_IGN)

import datetime
import json
import os
import pickle
import struct
import sys
import threading
import time
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

import rig
from rig import attitude, colstore, wellknown
from rig.integrity import SEALED, seal
from rig.protolog import RowType

LENGTH = struct.Struct("<I")
CHUNK_MAX_AGE_S = 0.25  # a chunk is closed (and fsync'ed) at the latest this long after it opened [s]
VIEW_NICENESS = 10  # scheduling priority this process drops to while it also feeds a live view
SCHEMA_VERSION = 2  # 1: JSON column blocks (rig ≤ 0.1 before Protobuf); 2: one Protobuf message per sample
FORMAT = {
    "schema_version": SCHEMA_VERSION,
    "message_encoding": "protobuf: one message per sample; events foxglove.Log, attitude foxglove.FrameTransform",
    "log_time": "wall-clock epoch ns = clock.origin_epoch_ns + t_ns (t_ns: run time, in every rig message)",
    "columns": f"attachments {colstore.PREFIX}<topic>@<first row>+<rows>: {colstore.MEDIA_TYPE}",
}


HEADER = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                   ("log_time", "<u8"), ("publish_time", "<u8")])  # an MCAP message record before its data (31 bytes)
MESSAGE_OPCODE = 0x05
MESSAGE_FIXED = 2 + 4 + 8 + 8  # bytes of a message record's length that are not its data


class _MessageIndex(MessageIndex):
    """A chunk's message index of one channel, packed in one go: ``records`` holds (log time, offset) pairs
    (what ``ChunkBuilder.add_message`` appends) and (k, 2) uint64 arrays of k of them (``Messages``), in order."""

    def write(self, stream) -> None:
        pairs = np.concatenate([np.asarray(r, dtype=np.uint64).reshape(-1, 2) for r in self.records]) if self.records else np.zeros((0, 2))
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(pairs) * 16)
        stream.write(pairs.astype("<u8").tobytes())
        stream.finish_record()


class Messages:
    """Adds messages to an MCAP ``Writer`` a block at a time: the records built with NumPy, written into the open chunk at once.

    The file is the same, byte for byte, as ``Writer.add_message`` of each
    message in turn gives (tested): same records, chunks closed after the same
    messages (the first to take the chunk past ``chunk_size``), same message
    indexes and statistics. It works on the writer's own state (``mcap`` 1.x
    keeps it in name-mangled attributes); if those are not there, or a value
    would not fit its field, it adds the messages one by one.
    """

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        state = ("_Writer__chunk_builder", "_Writer__statistics", "_Writer__chunk_size", "_Writer__finalize_chunk")
        builder = getattr(writer, "_Writer__chunk_builder", None)
        self.bulk = all(hasattr(writer, a) for a in state) and all(
            hasattr(builder, a) for a in ("record_writer", "message_indices", "num_messages", "message_start_time", "message_end_time"))

    def add(self, channel_id: int, log_times: np.ndarray, sequence: int, data: np.ndarray, lengths: np.ndarray) -> None:
        """Messages of ``channel_id``: message ``i`` has ``log_times[i]`` (= publish time), sequence ``sequence + i``,
        and the next ``lengths[i]`` bytes of ``data`` (uint8) as its data."""
        n = len(lengths)
        if n == 0:
            return
        if not self.fits(channel_id, log_times, sequence, n):
            return self._one_by_one(channel_id, log_times, sequence, data, lengths)
        sizes = lengths + HEADER.itemsize
        ends = np.cumsum(sizes)
        starts = ends - sizes
        records = np.empty(int(ends[-1]), dtype=np.uint8)
        records[(starts[:, None] + np.arange(HEADER.itemsize)).ravel()] = self._headers(channel_id, log_times, sequence, lengths).ravel()
        data_starts = np.cumsum(lengths) - lengths
        records[np.repeat(starts + HEADER.itemsize - data_starts, lengths) + np.arange(int(lengths.sum()))] = data[:int(lengths.sum())]
        self._write(channel_id, log_times, records, starts, ends)

    def add_rows(self, channel_id: int, log_times: np.ndarray, sequence: int, rtype: RowType, block: dict[str, Any]) -> bool:
        """The rows of ``block`` (columns) as messages of ``rtype``, encoded a block at a time (``RowType.block_matrix``)
        straight behind their record headers; False (nothing added) if they cannot be."""
        n = len(log_times)
        if not self.fits(channel_id, log_times, sequence, n):
            return False
        encoded = rtype.block_matrix(block, n, prefix=HEADER.itemsize)
        if encoded is None:
            return False
        matrix, keep, lengths = encoded
        matrix[:, :HEADER.itemsize] = self._headers(channel_id, log_times, sequence, lengths)
        ends = np.cumsum(lengths + HEADER.itemsize)
        self._write(channel_id, log_times, matrix[keep], ends - (lengths + HEADER.itemsize), ends)
        return True

    def fits(self, channel_id: int, log_times: np.ndarray, sequence: int, n: int) -> bool:
        """Whether a block can be written at once: the writer's state is there and every value fits its field."""
        return self.bulk and n > 0 and int(log_times.min()) >= 0 and sequence + n <= 1 << 32 and 0 <= channel_id < 1 << 16

    @staticmethod
    def _headers(channel_id: int, log_times: np.ndarray, sequence: int, lengths: np.ndarray) -> np.ndarray:
        """The record headers, (n, 31) uint8."""
        n = len(lengths)
        header = np.empty(n, dtype=HEADER)
        header["opcode"] = MESSAGE_OPCODE
        header["length"] = lengths + MESSAGE_FIXED
        header["channel"] = channel_id
        header["sequence"] = np.arange(sequence, sequence + n, dtype=np.uint64)
        header["log_time"] = log_times
        header["publish_time"] = log_times
        return header.view(np.uint8).reshape(n, HEADER.itemsize)

    def _write(self, channel_id: int, log_times: np.ndarray, records: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> None:
        w = self.writer
        stats = w._Writer__statistics
        lo, hi = int(log_times.min()), int(log_times.max())
        stats.message_start_time = lo if stats.message_count == 0 else min(lo, stats.message_start_time)
        stats.message_end_time = max(hi, stats.message_end_time)
        stats.channel_message_counts[channel_id] += len(starts)
        stats.message_count += len(starts)
        limit = w._Writer__chunk_size
        first, n = 0, len(starts)
        while first < n:
            builder = w._Writer__chunk_builder
            count = builder.record_writer.count
            # add_message closes the chunk after the first message that ends past the limit
            past = first + int(np.searchsorted(ends[first:], limit - count + starts[first], side="right"))
            stop = min(past + 1, n)
            times = log_times[first:stop]
            lo, hi = int(times.min()), int(times.max())
            builder.message_start_time = lo if builder.num_messages == 0 else min(lo, builder.message_start_time)
            builder.message_end_time = max(hi, builder.message_end_time)
            index = builder.message_indices.get(channel_id)
            if not index:
                index = builder.message_indices[channel_id] = _MessageIndex(channel_id=channel_id, records=[])
            pairs = np.empty((stop - first, 2), dtype=np.uint64)
            pairs[:, 0] = times
            pairs[:, 1] = starts[first:stop] - starts[first] + count
            index.records.append(pairs)
            builder.num_messages += stop - first
            builder.record_writer.write(records[int(starts[first]):int(ends[stop - 1])].data)
            if past < n:
                w._Writer__finalize_chunk()
            first = stop

    def _one_by_one(self, channel_id: int, log_times: np.ndarray, sequence: int, data: np.ndarray, lengths: np.ndarray) -> None:
        raw = data.tobytes()
        offsets = np.concatenate([[0], np.cumsum(lengths)]).tolist()
        for i, t in enumerate(log_times.tolist()):
            self.writer.add_message(channel_id, log_time=t, publish_time=t, data=raw[offsets[i]:offsets[i + 1]], sequence=sequence + i)


def _read_exact(stream, n: int) -> bytes | None:
    data = stream.read(n)
    return data if data is not None and len(data) == n else None


def _json_values(data: dict[str, Any]) -> dict[str, str]:
    return {k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items()}


def columns(fields: tuple[str, ...], rows: list[Any], types: dict[str, str]) -> dict[str, Any]:
    """The block ``rows`` (tuples of the values of ``fields``; bare values for one field) as columns: a numeric field
    (``types[name]``, its JSON type) as an array of its dtype (a None in a number field → NaN), others — and a
    numeric one that does not convert (a None in an integer field, a string) — as lists. A field the channel lacks
    stays a list (``rows`` then refuses it)."""
    block = {}
    for name, values in zip(fields, [rows] if len(fields) == 1 else zip(*rows)):
        dtype = colstore.DTYPES.get(types.get(name, "string"))
        array = None if dtype is None else _array(values, dtype)
        block[name] = list(values) if array is None else array
    return block


def _array(values: Any, dtype: type) -> np.ndarray | None:
    try:
        return np.asarray(values, dtype=dtype)
    except (TypeError, ValueError):
        return None


class _Channel:
    """One channel of the file: its encoder, sequence counter and columnar copy."""

    def __init__(self, writer: Writer, topic: str, index: int, spec: dict[str, Any], metadata: dict[str, str], schemas: dict) -> None:
        self.topic = topic
        self.index = index
        self.kind = spec["kind"]
        self.spec = spec
        if self.kind == "rows":
            self.type = RowType(topic, spec["title"], spec["fields"])
            name, data = self.type.full_name, self.type.schema
            metadata = {**metadata, **self.type.metadata()}
            fields = {n: jtype for n, (jtype, _) in self.type.fields.items()}
        else:
            name, data = wellknown.schema(self.kind)
            fields = wellknown.FIELDS[self.kind]
        key = (name, data)
        if key not in schemas:
            schemas[key] = writer.register_schema(name=name, encoding="protobuf", data=data)
        self.id = writer.register_channel(topic=topic, message_encoding="protobuf", schema_id=schemas[key], metadata=metadata)
        self.columns = colstore.ColumnBuffer(fields)
        self.sequence = 0


class LogProcess:
    """The state of one file being written: channels by index, derived transforms, the clock origin."""

    def __init__(self, f: BinaryIO, chunk_size: int) -> None:
        self.f = f
        self.writer = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library=f"rig {rig.__version__}; {SEALED}")
        self.writer.add_metadata("log_format", seal("log_format", _json_values(FORMAT)))
        self.messages = Messages(self.writer)
        self.channels: list[_Channel] = []
        self.schemas: dict = {}
        self.derived: dict[int, list[_Channel]] = {}  # source index → transform channels computed from its rows
        self.origin_ns: int | None = None
        self.count = 0
        self.view = None

    def handle(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        if kind == "rows":
            _, index, fields, rows = item
            channel = self.channels[index]
            self.rows(channel, columns(fields, rows, channel.columns.fields))
        elif kind == "msg":
            _, index, t_ns, record = item
            self.rows(self.channels[index], {k: [v] for k, v in {**record, "t_ns": t_ns}.items()})
        elif kind == "channel":
            _, topic, index, spec, metadata = item
            assert index == len(self.channels)
            channel = _Channel(self.writer, topic, index, spec, metadata, self.schemas)
            self.channels.append(channel)
            if channel.kind == wellknown.TRANSFORM:
                self.derived.setdefault(spec["source"], []).append(channel)
            self.viewing("channel", channel.topic, channel.kind, channel.columns.fields)
        elif kind == "origin":
            self.origin_ns = item[1]
            utc = datetime.datetime.fromtimestamp(item[1] / 1e9, datetime.timezone.utc).isoformat()
            self.writer.add_metadata("clock", seal("clock", _json_values({"origin_epoch_ns": item[1], "origin_utc": utc})))
            self.viewing("origin", item[1])
        elif kind == "meta":
            self.writer.add_metadata(item[1], seal(item[1], item[2]))
        elif kind == "view":
            self.start_view(item[1])
        elif kind == "publish_view":
            self.viewing("publish", Path(item[1]), item[2])

    def start_view(self, options: dict[str, Any]) -> None:
        """Open the live view (``rig.liveview``) and tell it the channels so far; a failure only ends the viewing."""
        try:
            from rig.liveview import LiveView  # only when asked: rerun takes a while to import

            os.nice(VIEW_NICENESS)  # the viewer's threads must not take a core from the control loop
            self.view = LiveView(options)
        except Exception as exc:  # no viewer, no rerun: the log goes on regardless
            print(f"rig: live view off: {type(exc).__name__}: {exc}", file=sys.stderr)
            return
        for channel in self.channels:
            self.viewing("channel", channel.topic, channel.kind, channel.columns.fields)
        if self.origin_ns is not None:
            self.viewing("origin", self.origin_ns)

    def viewing(self, method: str, *args: Any) -> None:
        """Call the live view, if any; if it fails, stop viewing (one line on stderr) and keep logging."""
        if self.view is None:
            return
        try:
            getattr(self.view, method)(*args)
        except Exception as exc:
            print(f"rig: live view stopped: {type(exc).__name__}: {exc}", file=sys.stderr)
            self.view = None

    def rows(self, channel: _Channel, block: dict[str, Any]) -> None:
        """Write the rows of ``block`` as messages, keep them as columns, and derive transforms from them."""
        if self.origin_ns is None:
            self.handle(("origin", time.time_ns()))
        t_ns = np.asarray(block["t_ns"], dtype=np.int64)
        n = len(t_ns)
        if n == 0:
            return
        log_times = t_ns + self.origin_ns
        if channel.kind == "rows":
            unknown = set(block) - set(channel.type.fields)
            if unknown:
                raise ValueError(f"{channel.topic}: fields {sorted(unknown)} are not in the channel's schema")
            if self.messages.add_rows(channel.id, log_times, channel.sequence, channel.type, block):
                data = lengths = None
            else:
                data, lengths = channel.type.encode_block(block, n)
        else:
            if channel.kind == wellknown.LOG:
                times = log_times.tolist()
                messages = [wellknown.encode_log(times[i], {k: v[i] for k, v in block.items()}) for i in range(n)]
            else:
                parent, child = channel.spec["recipe"]["parent"], channel.spec["recipe"]["child"]
                q = np.column_stack([block[f"rotation.{a}"] for a in ("x", "y", "z", "w")]).tolist()
                messages = [wellknown.encode_transform(t, parent, child, q[i]) for i, t in enumerate(log_times.tolist())]
            data = np.frombuffer(b"".join(messages), dtype=np.uint8)
            lengths = np.fromiter(map(len, messages), dtype=np.int64, count=n)
        if lengths is not None:
            self.messages.add(channel.id, log_times, channel.sequence, data, lengths)
        channel.sequence += n
        self.count += n
        channel.columns.append(block, n)
        if channel.columns.rows >= colstore.SEGMENT_ROWS:
            self.segment(channel)
        self.viewing("rows", channel.topic, block)
        for target in self.derived.get(channel.index, ()):
            self.transform(target, t_ns, block)

    def transform(self, target: _Channel, t_ns: np.ndarray, block: dict[str, Any]) -> None:
        recipe = target.spec["recipe"]
        keep, q = attitude.quaternions(recipe, block)
        m = len(q)
        if m:
            self.rows(target, {"t_ns": t_ns[keep], "parent_frame_id": [recipe["parent"]] * m, "child_frame_id": [recipe["child"]] * m,
                               "translation.x": np.zeros(m), "translation.y": np.zeros(m), "translation.z": np.zeros(m),
                               **{f"rotation.{a}": q[:, k] for k, a in enumerate(("x", "y", "z", "w"))}})

    def segment(self, channel: _Channel) -> None:
        """Write the buffered columns of ``channel`` as one attachment."""
        if channel.columns.rows == 0:
            return
        first, arrays = channel.columns.take()
        t0 = (self.origin_ns or 0) + int(arrays["t_ns"][0])
        name = colstore.attachment_name(channel.topic, first, len(arrays["t_ns"]))
        self.writer.add_attachment(create_time=time.time_ns(), log_time=t0, name=name,
                                   media_type=colstore.MEDIA_TYPE, data=colstore.pack(arrays))

    def finish(self) -> None:
        for channel in self.channels:
            self.segment(channel)
        self.viewing("close")
        self.writer.finish()


class Syncer:
    """fsync's a file on a thread of its own whenever asked (``request``), so writing goes on during the fsync."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.wanted = threading.Event()
        self.stopping = False
        self.error: OSError | None = None
        self.thread = threading.Thread(target=self._run, name="fsync", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while True:
            self.wanted.wait()
            self.wanted.clear()
            if self.stopping:
                return
            try:
                os.fsync(self.fd)
            except OSError as exc:
                self.error = exc
                return

    def request(self) -> None:
        """fsync what has been written so far, soon (raises the error of an earlier fsync that failed)."""
        if self.error is not None:
            raise self.error
        self.wanted.set()

    def stop(self) -> None:
        """Wait for the fsync under way, if any, and end the thread (raises if an fsync failed)."""
        self.stopping = True
        self.wanted.set()
        self.thread.join()
        if self.error is not None:
            raise self.error


def write_log(f: BinaryIO, chunk_size: int, stream) -> int:
    """Consume ``stream`` until EOF into the MCAP file ``f``; returns messages written."""
    with f:
        log = LogProcess(f, chunk_size)
        syncer = Syncer(f.fileno())
        try:
            pos = f.tell()
            chunk_opened: float | None = None
            while (header := _read_exact(stream, LENGTH.size)) is not None:
                body = _read_exact(stream, LENGTH.unpack(header)[0])
                if body is None:
                    break
                for item in pickle.loads(body):
                    log.handle(item)
                now = time.monotonic()
                chunk_opened = now if chunk_opened is None else chunk_opened
                if now - chunk_opened >= CHUNK_MAX_AGE_S:
                    log.writer.flush()  # closes the open chunk: at most this much of the log is ever only in memory
                    chunk_opened = None
                if f.tell() != pos:
                    f.flush()
                    syncer.request()
                    pos = f.tell()
            log.finish()
            f.flush()
        finally:
            syncer.stop()  # before the file closes
        os.fsync(f.fileno())
    return log.count


def main() -> None:
    """Entry point: ``python -m rig.log_process FD TEMP_PATH CHUNK_SIZE``."""
    fd, temp, chunk_size = int(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
    try:
        write_log(os.fdopen(fd, "wb"), chunk_size, sys.stdin.buffer)
    finally:
        temp.unlink(missing_ok=True)  # still there: never committed


if __name__ == "__main__":
    main()
