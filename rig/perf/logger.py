"""Log throughput through ``rig.logfile.LogWriter`` (as ``rig.session`` uses it) against a naive in-loop writer.

A message is one record (one row of a loop channel, as ``rig.session`` logs
sensors, commands and timing): rig adds it to a column channel
(``rig.columns.ColumnChannel`` over ``rig.logfile.LogWriter``), whose blocks the
writer process encodes; the loop flushes once per cycle. Sustained throughput
counts until ``close`` returns, i.e. until the writer process has encoded,
compressed and fsync'ed everything. The naive baseline JSON-encodes each
record and adds it to an MCAP writer inside the loop, one at a time, like a
simple script; its figure also counts until its file is closed.

``loop_us_per_msg`` is what the real-time loop pays: CPU time of the loop's
process per message while it hands the messages over (rig: ``add``, the
per-cycle ``flush`` and the pickles; naive: the JSON encoding and
``add_message``), without building the records themselves (measured apart
and subtracted) and without the final ``close``. Wall time a blocking rig
writer waits on a full pipe is not CPU and is not counted there.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from mcap.writer import Writer

from rig.columns import ColumnChannel
from rig.logfile import LogWriter, json_schema

RECORD_FIELDS = {
    "t_ns": ("integer", "[ns]"),
    "cycle": ("integer", "cycle number"),
    "x_rad": ("number", "[rad]"),
    "y_rad": ("number", "[rad]"),
    "z_rad": ("number", "[rad]"),
    "ok": ("boolean", "healthy"),
}
SCHEMA = json_schema("bench.Record", RECORD_FIELDS)


def record(k: int) -> dict[str, Any]:
    """The ``k``-th message of the benchmark: a small sensor-like record."""
    return {"t_ns": k * 1000, "cycle": k, "x_rad": 0.001 * k, "y_rad": -0.5, "z_rad": 1.25, "ok": True}


class InLoopWriter:
    """Naive baseline: one JSON message per row, encoded and written inside the loop (LogWriter's call shape)."""

    def __init__(self, path: str | Path, **_: Any) -> None:
        self._file = open(path, "wb")
        self._writer = Writer(self._file)
        self._writer.start()
        self.dropped_messages = 0

    def channel(self, topic: str, schema: dict[str, Any], metadata: dict[str, str] | None = None) -> int:
        sid = self._writer.register_schema(schema.get("title", topic), "jsonschema", json.dumps(schema).encode())
        return self._writer.register_channel(topic, "json", sid)

    def log_channel(self, topic: str) -> int:
        return self.channel(topic, {"title": "rig.Event"})

    def transform_channel(self, topic: str, source: int, recipe: dict[str, Any]) -> int:
        return -1  # the naive logger computes no attitude

    def set_origin(self, epoch_ns: int) -> None:
        pass

    def view(self, options: dict[str, Any]) -> None:
        pass

    def write(self, channel: int, t_ns: int, record: dict[str, Any]) -> None:
        self._writer.add_message(channel, log_time=t_ns, publish_time=t_ns, data=json.dumps({"t_ns": t_ns, **record}).encode())

    def rows(self, channel: int, block: dict[str, Any]) -> None:
        for i in range(len(block["t_ns"])):
            row = {k: (v[i].tolist() if hasattr(v[i], "tolist") else v[i]) for k, v in block.items()}
            self.write(channel, int(row.pop("t_ns")), row)

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        self._writer.add_metadata(name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items()})

    def flush(self) -> None:
        pass

    def commit(self) -> None:
        pass

    def close(self) -> None:
        self._writer.finish()
        self._file.close()


BLOCK_ROWS = 250  # rows per column block: a quarter second at 1 kHz (rig.session.rows_per_block)


def sustained(path: Path, messages: int, per_flush: int = 20, naive: bool = False) -> float:
    """Messages/s logged as fast as the writer takes them, ``per_flush`` per cycle, until closed."""
    return sustained_figures(path, messages, per_flush, naive)["msgs_per_s"]


def record_cost_s(messages: int) -> float:
    """CPU time [s] of building ``messages`` benchmark records (part of neither logger's cost)."""
    c0 = time.process_time()
    for k in range(messages):
        record(k)
    return time.process_time() - c0


def sustained_figures(path: Path, messages: int, per_flush: int = 20, naive: bool = False) -> dict[str, float]:
    """``msgs_per_s`` end to end until closed (``sustained``) and ``loop_us_per_msg``: the loop process's CPU per message."""
    records_s = record_cost_s(min(messages, 20_000)) * messages / min(messages, 20_000)
    t0 = time.perf_counter()
    c0 = time.process_time()
    if naive:
        log = InLoopWriter(path)
        channel = log.channel("/bench", SCHEMA)
        for k in range(messages):
            log.write(channel, k * 1000, record(k))
    else:
        log = LogWriter(path, blocking=True, overwrite=True)
        rows = ColumnChannel(log, "/bench", "bench.Record", RECORD_FIELDS, BLOCK_ROWS)
        for k in range(messages):
            rows.add(record(k))
            if k % per_flush == per_flush - 1:
                log.flush()
        rows.flush()
        log.commit()
    loop_s = time.process_time() - c0 - records_s
    log.close()
    return {"msgs_per_s": messages / (time.perf_counter() - t0), "loop_us_per_msg": max(0.0, loop_s) / messages * 1e6}


def paced(path: Path, rate_msgs_s: float, seconds: float, per_flush: int = 20) -> dict[str, float]:
    """``rate_msgs_s`` messages/s for ``seconds`` on a wall-clock (non-blocking) writer.

    Returns the messages dropped and the share of one core the loop's process
    spent queuing and flushing them (``cpu_fraction``).
    """
    log = LogWriter(path, blocking=False, overwrite=True)
    rows = ColumnChannel(log, "/bench", "bench.Record", RECORD_FIELDS, BLOCK_ROWS)
    log.commit()
    period = per_flush / rate_msgs_s
    cycles = int(seconds / period)
    busy = 0.0
    t0 = time.perf_counter()
    for c in range(cycles):
        c0 = time.process_time()
        for k in range(c * per_flush, (c + 1) * per_flush):
            rows.add(record(k))
        log.flush()
        busy += time.process_time() - c0
        time.sleep(max(0.0, t0 + (c + 1) * period - time.perf_counter()))
    wall = time.perf_counter() - t0
    rows.flush()
    dropped = log.dropped_messages
    log.close()
    return {"messages": cycles * per_flush, "dropped": dropped, "cpu_fraction": busy / wall}
