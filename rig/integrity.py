"""Checksums of MCAP metadata records, which carry no CRC of their own.

Chunks have a CRC of their uncompressed bytes and the summary section one in
the footer, but a metadata record (``rig``, ``experiment``, ``summary`` …) sits
between chunks unprotected: a flipped bit there used to go unnoticed. So each
metadata record rig writes carries one more key, ``sha256``: the SHA-256 (hex)
of canonical JSON ``[name, {key: value, ...}]`` of the record's name and every
other key/value pair (keys sorted, no spaces, ASCII escapes). A reader
recomputes it; a mismatch means the record was damaged. A damaged key name
would make a record look unsealed, so a file that promises checksums — its
MCAP header's ``library`` contains ``SEALED`` — must have one on every metadata
record. Records of other files (other writers, rig logs older than the
checksum) are read unverified.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping

CHECKSUM_KEY = "sha256"
SEALED = "metadata-sha256"  # in the header's library string: every metadata record carries a checksum


def digest(name: str, data: Mapping[str, str]) -> str:
    """Hex SHA-256 of metadata ``name`` with ``data`` (its checksum key, if any, left out)."""
    body = {k: v for k, v in data.items() if k != CHECKSUM_KEY}
    canonical = json.dumps([name, body], sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode("ascii")).hexdigest()


def seal(name: str, data: Mapping[str, str]) -> dict[str, str]:
    """``data`` with its checksum added, ready to write as metadata record ``name``."""
    return {**{k: v for k, v in data.items() if k != CHECKSUM_KEY}, CHECKSUM_KEY: digest(name, data)}


def verify(name: str, data: Mapping[str, str]) -> bool | None:
    """True if the record's checksum matches, False if it does not, None if it carries none."""
    if CHECKSUM_KEY not in data:
        return None
    return data[CHECKSUM_KEY] == digest(name, data)
