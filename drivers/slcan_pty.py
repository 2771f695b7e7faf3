"""A CAN bus in the emulator process: a pseudo-terminal with an SLCAN adapter emulator (``drivers.slcan``) in
front of the bus's node emulators, which python-can's ``slcan`` interface on the host side talks to."""

from __future__ import annotations

import can

from drivers import slcan
from drivers.emulator_ports import Pty


class SlcanPty(Pty):
    """A CAN bus: an SLCAN adapter emulator (``drivers.slcan``) in front of the bus's node emulators."""

    transport = "slcan"

    def __init__(self, address: str) -> None:
        super().__init__(address)
        self._decoder = slcan.SlcanAdapterDecoder()
        self.channel_open = False  # an adapter reports bus traffic only between O (or L) and C

    def host_bytes(self, data: bytes) -> bytes:
        self._decoder.receive_data(data)
        out = b""
        while (event := self._decoder.next_event()) is not None:
            out += slcan.reply_to(event)
            if isinstance(event, slcan.Control) and event.letter in ("O", "L", "C"):
                self.channel_open = event.letter != "C"
            if isinstance(event, can.Message):
                out += b"".join(slcan.encode_frame(f) for emulator in self.emulators for f in emulator.feed(event))
        return out

    def due_output(self, now: float) -> bytes:
        frames = [f for emulator in self.emulators if (t := emulator.next_event_s()) is not None and t <= now for f in emulator.emit()]
        return b"".join(slcan.encode_frame(f) for f in frames) if self.channel_open else b""
