"""Where each device of a rig is reached, for the bench backend's checks and for naming a device that fails to open.

A device's port is its own ``[devices.NAME] port``, or that of its ``[buses.X]``. Two links on one serial path
(directly or through a symlink such as ``/dev/serial/by-id/…``) would each take part of the other's bytes: the
bench refuses that before opening anything (``check_distinct``). ``opening_error`` turns a device's handshake error
into one line naming the device, the port it was tried on and whether anything arrived from it.
"""

from __future__ import annotations

import os
from typing import Any

from rig.errors import ConfigError

PATH_TRANSPORTS = ("serial", "slcan")  # transports whose port is a path to a tty, one opener at a time


def port_key(cfg: Any, name: str) -> str:
    """The rig-file key holding device ``name``'s port: ``devices.NAME.port``, or ``buses.X.port`` for a bus device."""
    bus = cfg.devices[name].bus
    return f"buses.{bus}.port" if bus else f"devices.{name}.port"


def port_of(cfg: Any, key: str) -> str:
    """The port of link ``key``: a ``[buses.X]`` table's name or a device's."""
    return cfg.buses[key].port if key in cfg.buses else cfg.devices[key].port


def check_distinct(cfg: Any) -> None:
    """A ``ConfigError`` on the later key when two links of ``cfg`` name one serial path (after symlinks)."""
    seen: dict[str, tuple[str, str]] = {}  # real path → (key, port as written)
    for name in cfg.devices:
        key = port_key(cfg, name)
        link = cfg.devices[name].bus or name
        transport = cfg.buses[link].transport if link in cfg.buses else cfg.devices[name].transport
        port = port_of(cfg, link)
        if transport not in PATH_TRANSPORTS or not port or "://" in port:
            continue
        real = os.path.realpath(port)
        first = seen.setdefault(real, (key, port))
        if first[0] != key:
            also = f" ({first[1]})" if first[1] != port else ""
            raise ConfigError(key, f"{port} is the port of {first[0]}{also}; give each device its own port")


def opening_error(name: str, port: str | None, message: str, received: int | None = None) -> str:
    """``NAME on PORT: REASON`` for device ``name``'s handshake error ``message`` (a leading ``NAME: `` not repeated),
    with what arrived meanwhile when its byte link counts that (``received`` [bytes]; None: it does not, a CAN link):
    nothing (a device not powered, or not on this port) or bytes that held no reply (another device, the wrong baud)."""
    reason = message.removeprefix(f"{name}: ")
    if received == 0:
        reason += "; nothing arrived from the port meanwhile (not powered, or another port?)"
    elif received is not None:
        reason += f"; {received} bytes arrived meanwhile, none of them its reply (another device, or the wrong baud?)"
    return f"{name} on {port}: {reason}" if port else f"{name}: {reason}"
