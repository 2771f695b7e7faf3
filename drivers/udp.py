"""A byte transport over one UDP socket, addressed like pymavlink: ``udpin:HOST:PORT`` or ``udpout:HOST:PORT``.

- ``udpin:HOST:PORT`` — listen on HOST:PORT; send to whoever sent the latest
  datagram (writes before anyone has spoken are dropped and counted, one per
  write, in ``dropped_write_datagrams``, which the device's health reports: a
  MAVLink peer such as PX4 SITL talks first, to its GCS port 14550).
- ``udpout:HOST:PORT`` — send to HOST:PORT from an ephemeral local port (on
  127.0.0.1 when HOST is a loopback address) and read what comes back to it.

Datagram boundaries are not kept: ``read`` returns the bytes of every
datagram waiting, concatenated, which a framed protocol such as MAVLink
re-cuts. The Transport API (``drivers.transport``): ``read(timeout_s)`` waits
up to ``timeout_s`` for the first datagram (0: no wait), ``fileno`` is the
socket, ``close`` is idempotent. ``baud`` is accepted for the registry's
``(port, baud)`` signature and ignored. Tests use 127.0.0.1 only.
"""

from __future__ import annotations

import ipaddress
import select
import socket

from rig.errors import DeviceError, os_reason

MAX_DATAGRAM = 65535


def parse_address(address: str) -> tuple[str, str, int]:
    """``udpin:HOST:PORT`` / ``udpout:HOST:PORT`` → (mode, host, port); ``DeviceError`` otherwise."""
    mode, _, rest = address.partition(":")
    host, _, port = rest.rpartition(":")
    if mode not in ("udpin", "udpout") or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise DeviceError(f"bad UDP address {address!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
    return mode, host, int(port)


class UdpTransport:
    """One UDP endpoint (see module docstring)."""

    def __init__(self, port: str, baud: int = 0) -> None:
        self.mode, host, number = parse_address(port)
        self.port = port
        self.dropped_write_datagrams = 0  # writes dropped before the peer spoke (udpin)
        self.bytes_read = 0  # every byte received so far (a failed handshake says whether anything arrived)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            target = (socket.gethostbyname(host), number)
            if self.mode == "udpin":
                self._sock.bind(target)
                self._peer: tuple[str, int] | None = None
            else:
                self._sock.bind(("127.0.0.1" if ipaddress.ip_address(target[0]).is_loopback else "0.0.0.0", 0))
                self._peer = target
        except OSError as exc:
            self._sock.close()
            raise DeviceError(f"cannot open UDP endpoint {port!r}: {os_reason(exc)}") from None
        self._sock.setblocking(False)

    @property
    def local_address(self) -> tuple[str, int]:
        """The (host, port) this socket is bound to."""
        return self._sock.getsockname()

    def write(self, data: bytes) -> None:
        if self._sock.fileno() < 0:
            raise DeviceError(f"write on closed UDP endpoint {self.port}")
        if self._peer is None:
            self.dropped_write_datagrams += 1
            return
        try:
            self._sock.sendto(data, self._peer)
        except OSError as exc:
            raise DeviceError(f"UDP send to {self._peer[0]}:{self._peer[1]} failed: {exc}") from None

    def read(self, timeout_s: float) -> bytes:
        if self._sock.fileno() < 0:
            raise DeviceError(f"read on closed UDP endpoint {self.port}")
        if timeout_s > 0:
            select.select([self._sock], [], [], timeout_s)
        chunks = []
        while True:
            try:
                data, sender = self._sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on the next call: nobody listens yet
                break
            chunks.append(data)
            if self.mode == "udpin":
                self._peer = sender
        data = b"".join(chunks)
        self.bytes_read += len(data)
        return data

    def close(self) -> None:
        self._sock.close()

    def fileno(self) -> int | None:
        fd = self._sock.fileno()
        return fd if fd >= 0 else None

    def __enter__(self) -> "UdpTransport":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
