"""Row batching in the loop process: per-cycle records of one log channel gathered into blocks.

The loop appends a row per cycle (``add``: the record's fields as one tuple);
every ``rows_per_block`` rows (the first block may be shorter, so that channels
of one loop end their blocks in different cycles) the block — the rows as they
are, with the channel's field names — goes to the log writer process in one item
(``LogWriter.rows``), which turns it into columns, writes one Protobuf message
per row and keeps the columnar copy (``rig.log_process``). Batching keeps the
loop's share of logging to appending one tuple per row and one pickle per block
(the columns are built in the writer: in the loop a 250-row block of 15 fields
cost 170–300 µs of one cycle, its pickle of tuples ~70 µs in the flush after the
cycle); a crash of the loop process loses at most the open block.
"""

from __future__ import annotations

import operator
from typing import Any

from rig.logfile import LogWriter, json_schema


class ColumnChannel:
    """One rig channel written in blocks: ``add`` a row per cycle, a block is sent every ``rows_per_block`` rows."""

    def __init__(self, log: LogWriter, topic: str, title: str, fields: dict[str, tuple[str, str]], rows_per_block: int,
                 first_block_rows: int | None = None) -> None:
        if "t_ns" not in fields:
            raise ValueError(f"{topic}: a column channel needs a t_ns field")
        self.topic = topic
        self.fields = tuple(fields)
        self._row_of = operator.itemgetter(*self.fields)  # one C call per row: a tuple (the bare value for one field)
        self._log = log
        self.id = log.channel(topic, json_schema(title, fields))
        self._rows_per_block = rows_per_block
        self._rows: list[Any] = []
        self._block_rows = first_block_rows or rows_per_block  # a shorter first block staggers channels' block ends

    def add(self, record: dict[str, Any]) -> None:
        """Append one row; ``record`` must have every field (KeyError names the missing one)."""
        rows = self._rows
        rows.append(self._row_of(record))
        if len(rows) >= self._block_rows:
            self.flush()

    def flush(self) -> None:
        """Send the open block, if any rows are in it."""
        if self._rows:
            self._log.rows(self.id, self.fields, self._rows)
            self._rows = []
            self._block_rows = self._rows_per_block
