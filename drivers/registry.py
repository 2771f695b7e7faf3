"""Device protocols and transports by name, imported lazily (python-can style).

Each protocol names its settings class (its own ``[devices.NAME]`` keys), its
channel class (its own keys in the ``[channels.X]`` tables of its channels:
hardware slot, calibration), its ``exports(rig, name)`` function (the channel
descriptions the device will export, derived from the rig file), its rig-device
factory ``from_rig(rig, name, transport, clock_ns)`` (see ``drivers.device``)
and its emulator factory ``from_rig(rig, name, world, clock_s)`` (see
``drivers.emulation``). Each transport names the factory that opens it on the
bench from ``(port, baud)``; the CAN and MAVLink transports plug in here.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ProtocolEntry:
    """Where a protocol's pieces live: ``module:attribute`` strings."""

    settings: str
    channel: str
    exports: str
    device: str
    emulator: str
    bus_load: str = ""  # CAN protocols: ``bus_load(rig, name)``, the least [bit/s] the device and its host send (``drivers.canload``)


PROTOCOLS: dict[str, ProtocolEntry] = {
    "ioboard": ProtocolEntry(
        settings="drivers.ioboard.driver:IOBoardSettings",
        channel="drivers.ioboard.channels:IOBoardChannel",
        exports="drivers.ioboard.channels:exports",
        device="drivers.ioboard.device:from_rig",
        emulator="drivers.ioboard.emulator:from_rig",
    ),
    "razor": ProtocolEntry(
        settings="drivers.razor.device:RazorSettings",
        channel="drivers.razor.device:RazorChannel",
        exports="drivers.razor.device:exports",
        device="drivers.razor.device:from_rig",
        emulator="drivers.razor.emulator:from_rig",
    ),
    "dronecan_esc": ProtocolEntry(
        settings="drivers.dronecan_esc.device:EscSettings",
        channel="drivers.dronecan_esc.device:EscChannel",
        exports="drivers.dronecan_esc.device:exports",
        device="drivers.dronecan_esc.device:from_rig",
        emulator="drivers.dronecan_esc.emulator:from_rig",
        bus_load="drivers.dronecan_esc.device:bus_load",
    ),
    "canopen_encoder": ProtocolEntry(
        settings="drivers.canopen_encoder.device:EncoderSettings",
        channel="drivers.canopen_encoder.device:EncoderChannel",
        exports="drivers.canopen_encoder.device:exports",
        device="drivers.canopen_encoder.device:from_rig",
        emulator="drivers.canopen_encoder.emulator:from_rig",
        bus_load="drivers.canopen_encoder.device:bus_load",
    ),
    "mavlink_fc": ProtocolEntry(
        settings="drivers.mavlink_fc.device:MavlinkFcSettings",
        channel="drivers.mavlink_fc.device:MavlinkFcChannel",
        exports="drivers.mavlink_fc.device:exports",
        device="drivers.mavlink_fc.device:from_rig",
        emulator="drivers.mavlink_fc.emulator:from_rig",
    ),
    "maestro": ProtocolEntry(
        settings="drivers.maestro.device:MaestroSettings",
        channel="drivers.maestro.device:MaestroChannel",
        exports="drivers.maestro.device:exports",
        device="drivers.maestro.device:from_rig",
        emulator="drivers.maestro.emulator:from_rig",
    ),
}

#: transport kind → factory ``(port, rate) -> link``: a byte ``Transport`` (rate = baud) or, for CAN, a
#: ``drivers.canbus.SharedBus`` (rate = bitrate) whose ``endpoint()`` each device on the bus gets
TRANSPORTS: dict[str, str] = {
    "serial": "drivers.transport:SerialTransport",
    "udp": "drivers.udp:UdpTransport",
    "socketcan": "drivers.canbus:open_socketcan",
    "slcan": "drivers.canbus:open_slcan",
    "virtual": "drivers.canbus:open_virtual",
}
CAN_TRANSPORTS = ("socketcan", "slcan", "virtual")  # transports whose links carry frames, not bytes


def resolve(path: str) -> Any:
    """Import ``module:attribute``."""
    module_name, attr = path.split(":")
    return getattr(importlib.import_module(module_name), attr)


def settings_class(protocol: str) -> type:
    """The dataclass holding a protocol's own device keys (e.g. ``watchdog_ms``)."""
    return resolve(PROTOCOLS[protocol].settings)


def channel_class(protocol: str) -> type:
    """The dataclass holding a protocol's own channel keys (e.g. ``index``, ``counts_per_rev``)."""
    return resolve(PROTOCOLS[protocol].channel)


def exports(rig: Any, device: str) -> list:
    """The ``ChannelSpec`` list device ``device`` of ``rig`` will export."""
    return resolve(PROTOCOLS[rig.devices[device].protocol].exports)(rig, device)


def bus_loads(rig: Any) -> dict[str, float]:
    """The least load [bit/s] each device of ``rig`` whose protocol has one puts on its CAN bus, by device."""
    return {name: resolve(PROTOCOLS[d.protocol].bus_load)(rig, name) for name, d in rig.devices.items()
            if d.bus and PROTOCOLS[d.protocol].bus_load}


def open_transport(kind: str, port: str, rate: int) -> Any:
    """Open a link of ``kind`` on ``port`` (``rate``: baud, or CAN bitrate)."""
    return resolve(TRANSPORTS[kind])(port, rate)
