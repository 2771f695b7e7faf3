"""The least load [bit/s] a rig's devices put on each CAN bus, against its bitrate.

Each CAN protocol says what its device and its host send a second (``bus_load(rig, name)`` in
``drivers.registry``); this module counts a frame's bits without stuff bits — the fewest a
frame can take — so a bus whose load exceeds its bitrate is impossible, not merely busy, and is
refused when the rig file loads (a lockstep run would otherwise carry it at any rate).
"""

from __future__ import annotations

from typing import Any

from rig.errors import ConfigError

# start of frame 1, identifier 11 (+ SRR, IDE and 18 more bits for 29), RTR 1, control 6, CRC 16, ACK 2,
# end of frame 7, interframe space 3: the bits of a classic frame besides its data
FRAME_OVERHEAD_BITS = {False: 47, True: 67}


def frame_bits(data_bytes: int, extended: bool) -> int:
    """Bits of one classic CAN frame with ``data_bytes`` of data (no stuff bits; 29-bit identifier if ``extended``)."""
    return FRAME_OVERHEAD_BITS[extended] + 8 * data_bytes


def frames_bits(frames: list[Any]) -> int:
    """Bits of python-can frames (``can.Message``) sent one after another."""
    return sum(frame_bits(len(f.data), f.is_extended_id) for f in frames)


def check_buses(rig: Any, loads: dict[str, float]) -> None:
    """``ConfigError`` naming ``buses.BUS.bitrate`` for a bus whose devices' ``loads`` [bit/s, by device] exceed it."""
    for bus, config in rig.buses.items():
        mine = {name: load for name, load in loads.items() if rig.devices[name].bus == bus}
        total = sum(mine.values())
        if total > config.bitrate:
            parts = ", ".join(f"{name} {load / 1e3:.0f} kbit/s" for name, load in sorted(mine.items(), key=lambda kv: -kv[1]))
            raise ConfigError(f"buses.{bus}.bitrate", f"its devices put at least {total / 1e3:.0f} kbit/s on it ({parts}), "
                                                      f"more than its {config.bitrate} bit/s: lower their rate_hz or the loop's")
