"""``rig recover LOG --out FIXED.mcap``: rewrite a damaged or unfinalized log as a finalized one.

Everything the damage-tolerant read (``rig.mcapscan``) finds intact — schemas,
channels, messages and metadata, in their original order — is written to a new
MCAP file with a summary and indexes, so every MCAP tool reads it; a
``recovered`` metadata record says from what file, which byte ranges were
damaged (and why) and what was kept (and, for a log recovered before, what the earlier passes
said: ``earlier_recoveries``). The source is never modified; ``--out`` follows
the usual output rules (refused if it exists unless ``--overwrite``, written
atomically).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from mcap.records import Message
from mcap.writer import CompressionType, Writer

from rig import logread, outputs
from rig.commands import SUMMARIES
from rig.commands._common import add_overwrite_argument, print_json
from rig.integrity import seal
from rig.mcapscan import Scan

CHUNK_BYTES = 64 * 1024  # as rig's own logs


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``recover`` subcommand."""
    p = sub.add_parser("recover", help=SUMMARIES["recover"])
    p.add_argument("log", help="the damaged MCAP log (left untouched)")
    p.add_argument("--out", required=True, metavar="FIXED.mcap", help="the finalized copy to write")
    add_overwrite_argument(p)
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=main)


def report(source: str, found: Scan) -> dict[str, Any]:
    """What the recovery keeps and what it lost, as plain data (also the ``recovered`` metadata)."""
    return {
        "source": source,
        "source_bytes": found.size,
        "source_finalized": found.finalized,
        "damaged": [d.as_dict() for d in found.damage],
        "channels": len(found.channels),
        "messages": len(found.messages),
        "metadata": [m.name for m in found.metadata],
        # a recovered log recovered again: what the earlier passes found (the source's first damage) is kept here, in
        # the one ``recovered`` record of the copy (a second record hid the first from `rig info`: damaged [], finalized)
        "earlier_recoveries": [logread.decode_metadata(m.metadata) for m in found.metadata if m.name == "recovered"],
    }


def write_recovered(found: Scan, info: dict[str, Any], path: Path) -> None:
    """Write every intact record of ``found`` and the ``recovered`` metadata as a finalized MCAP file at ``path``."""
    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        header = found.header
        writer.start(profile=header.profile if header else "", library=header.library if header else "rig recover")
        schema_ids = {old: writer.register_schema(name=s.name, encoding=s.encoding, data=s.data) for old, s in found.schemas.items()}
        channel_ids = {
            old: writer.register_channel(topic=c.topic, message_encoding=c.message_encoding, schema_id=schema_ids.get(c.schema_id, 0),
                                         metadata=c.metadata)
            for old, c in found.channels.items()
        }
        for record in found.records:
            if isinstance(record, Message):
                writer.add_message(channel_ids[record.channel_id], log_time=record.log_time, publish_time=record.publish_time,
                                   data=record.data, sequence=record.sequence)
            elif record.name != "recovered":  # an earlier pass's record: in this one's ``earlier_recoveries``
                writer.add_metadata(record.name, record.metadata)
        writer.add_metadata("recovered", seal("recovered", {k: v if isinstance(v, str) else json.dumps(v) for k, v in info.items()}))
        writer.finish()


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig recover``."""
    outputs.check(args.out, "--out", args.overwrite, (".mcap",))
    found = logread.scan(args.log)
    info = report(args.log, found)
    outputs.write(args.out, "--out", args.overwrite, lambda p: write_recovered(found, info, p), (".mcap",))
    info["out"] = args.out
    if args.json:
        print_json(info)
        return 0
    print(f"{args.log}: {info['messages']} messages on {info['channels']} channels, metadata {', '.join(info['metadata']) or 'none'}")
    for damage in found.damage:
        print(f"  damaged: {damage}")
    if not found.finalized:
        print("  was not finalized (no footer)")
    print(f"→ {args.out} (finalized)")
    return 0
