"""Where each device of a rig is reached, for the bench backend's checks and for naming a device that fails to open.

A device's port is its own ``[devices.NAME] port``, or that of its ``[buses.X]``. Two links on one serial path
(directly or through a symlink such as ``/dev/serial/by-id/…``) would each take part of the other's bytes: the
bench refuses that before opening anything (``check_distinct``). ``opening_error`` turns a device's handshake error
into one line naming the device, the port it was tried on and whether anything arrived from it.
``latency_timer_warnings`` names the serial links whose USB-serial adapter holds received bytes longer than 1 ms
(an FTDI adapter's latency timer, 16 ms unless set).
"""

from __future__ import annotations

import os
from typing import Any

from rig.errors import ConfigError

PATH_TRANSPORTS = ("serial", "slcan")  # transports whose port is a path to a tty, one opener at a time
USB_SERIAL_SYSFS = "/sys/bus/usb-serial/devices"  # a folder per USB-serial tty (ttyUSB0 …); FTDI's holds latency_timer


def port_key(cfg: Any, name: str) -> str:
    """The rig-file key holding device ``name``'s port: ``devices.NAME.port``, or ``buses.X.port`` for a bus device."""
    bus = cfg.devices[name].bus
    return f"buses.{bus}.port" if bus else f"devices.{name}.port"


def port_of(cfg: Any, key: str) -> str:
    """The port of link ``key``: a ``[buses.X]`` table's name or a device's."""
    return cfg.buses[key].port if key in cfg.buses else cfg.devices[key].port


def tty_links(cfg: Any) -> list[tuple[str, str]]:
    """(rig-file key, port as written) of each device of ``cfg`` whose link is a tty path (a bus's once per device on it)."""
    links = []
    for name in cfg.devices:
        link = cfg.devices[name].bus or name
        transport = cfg.buses[link].transport if link in cfg.buses else cfg.devices[name].transport
        port = port_of(cfg, link)
        if transport in PATH_TRANSPORTS and port and "://" not in port:
            links.append((port_key(cfg, name), port))
    return links


def check_distinct(cfg: Any) -> None:
    """A ``ConfigError`` on the later key when two links of ``cfg`` name one serial path (after symlinks)."""
    seen: dict[str, tuple[str, str]] = {}  # real path → (key, port as written)
    for key, port in tty_links(cfg):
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


def latency_timer_file(port: str) -> str:
    """Where the kernel shows the latency timer of the USB-serial adapter behind tty path ``port`` (symlinks such as
    ``/dev/serial/by-id/…`` followed); only adapters that have one (FTDI's ``ftdi_sio``) have the file."""
    return os.path.join(USB_SERIAL_SYSFS, os.path.basename(os.path.realpath(port)), "latency_timer")


def latency_timer_ms(port: str) -> int | None:
    """How long [ms] the USB-serial adapter behind ``port`` holds received bytes before it sends them on; None for a
    port without such a timer (a CDC-ACM board such as the Arduino Mega's ``ttyACM``, CH340 and CP210x adapters, a pty)."""
    try:
        with open(latency_timer_file(port)) as f:
            return int(f.read().strip())
    except (OSError, ValueError):
        return None


def latency_timer_warnings(cfg: Any) -> list[str]:
    """One line per tty link of ``cfg`` whose adapter's latency timer is above 1 ms, with the command that sets it
    to 1 ms: a sample can reach the host that much late (16 ms, an FTDI adapter's default, is 16 periods at 1 kHz)."""
    warnings = []
    for key, port in dict.fromkeys(tty_links(cfg)):
        timer = latency_timer_ms(port)
        if timer is not None and timer > 1:
            warnings.append(f"{key} {port}: its USB-serial adapter holds received bytes up to {timer} ms (latency_timer; "
                            f"the loop's period is {1e3 / cfg.rate_hz:g} ms): set it to 1 ms with "
                            f"`echo 1 | sudo tee {latency_timer_file(port)}` (README, running on the bench)")
    return warnings
