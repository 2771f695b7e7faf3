"""The MCAP writer process: reads batches of log items on stdin, writes one MCAP file.

Started by ``rig.logfile.LogWriter``; never run by hand. Items arrive as
length-prefixed pickles of lists: ``("schema", title, schema_json)``,
``("channel", topic, schema_index, metadata)``, ``("msg", channel, t_ns,
record)`` and ``("meta", name, data)``. Chunks are small and every chunk that
lands is flushed and fsync'ed. End of input — a clean close, or the parent
dying, even by SIGKILL — finalizes the file. The file comes as an open file
descriptor (its name may change while it is written: ``LogWriter.commit``);
at the end its temporary name is removed if it is still there, i.e. if the
log was never committed. Every metadata record is sealed with a checksum
(``rig.integrity``; the header's library string says so). SIGINT, SIGTERM and
SIGHUP are ignored from the first line on (the parent spawns this process with
them blocked, for the instants before): Ctrl-C, ``timeout``, ``kill -- -PGID``
or a closed SSH session hit the whole process group, and the host then stops
the run and closes the pipe; only end of input ends this process.
"""

from __future__ import annotations

import signal

if __name__ == "__main__":  # before the imports below, which take a while
    for _signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(_signum, signal.SIG_IGN)

import json
import os
import pickle
import struct
import sys
from pathlib import Path
from typing import BinaryIO

from mcap.writer import CompressionType, Writer

import rig
from rig.integrity import SEALED, seal
from rig.packed import json_default

LENGTH = struct.Struct("<I")


def _read_exact(stream, n: int) -> bytes | None:
    data = stream.read(n)
    return data if data is not None and len(data) == n else None


def write_log(f: BinaryIO, chunk_size: int, stream) -> int:
    """Consume ``stream`` until EOF into the MCAP file ``f``; returns messages written."""
    dumps = json.JSONEncoder(separators=(",", ":"), allow_nan=False, default=json_default).encode
    count = 0
    with f:
        writer = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile="", library=f"rig {rig.__version__}; {SEALED}")
        schemas: list[int] = []
        channels: list[int] = []
        sequence: list[int] = []
        pos = f.tell()
        while (header := _read_exact(stream, LENGTH.size)) is not None:
            body = _read_exact(stream, LENGTH.unpack(header)[0])
            if body is None:
                break
            for item in pickle.loads(body):
                kind = item[0]
                if kind == "msg":
                    _, index, t_ns, record = item
                    writer.add_message(channels[index], log_time=t_ns, publish_time=t_ns, data=dumps(record).encode(), sequence=sequence[index])
                    sequence[index] += 1
                    count += 1
                elif kind == "schema":
                    schemas.append(writer.register_schema(name=item[1], encoding="jsonschema", data=item[2].encode()))
                elif kind == "channel":
                    _, topic, schema_index, metadata = item
                    channels.append(writer.register_channel(topic=topic, message_encoding="json", schema_id=schemas[schema_index], metadata=metadata))
                    sequence.append(0)
                elif kind == "meta":
                    writer.add_metadata(item[1], seal(item[1], item[2]))
            if f.tell() != pos:
                f.flush()
                os.fsync(f.fileno())
                pos = f.tell()
        writer.finish()
        f.flush()
        os.fsync(f.fileno())
    return count


def main() -> None:
    """Entry point: ``python -m rig.log_process FD TEMP_PATH CHUNK_SIZE``."""
    fd, temp, chunk_size = int(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
    try:
        write_log(os.fdopen(fd, "wb"), chunk_size, sys.stdin.buffer)
    finally:
        temp.unlink(missing_ok=True)  # still there: never committed


if __name__ == "__main__":
    main()
