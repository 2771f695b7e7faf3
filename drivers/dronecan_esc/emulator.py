"""The DroneCAN ESC nodes of a rig, emulated: RawCommand → plant inputs; Status and NodeStatus at their rates.

One emulator serves every ESC of the rig's ESC device (the rig has one device
for all of them); inside it each ESC is its own node, id ``esc_node_id_base +
esc_index``, with its own transfer ids. A RawCommand (from any node) sets, for
each ESC whose index it carries, the plant input named like the ESC's channel:
the pulse width [µs] the command stands for (plant input unit ``us``, i.e.
``[plant.esc] command = "us"``: the plant sees what it would from a PWM ESC)
or the throttle fraction cmd/8191 (unit ``1``, normalized); negative commands
stop the motor (no reverse). An ESC that has had no RawCommand for
``command_timeout_ms`` stops its motor at exactly that expiry until the next
command: the DSDL sets no timeout; ArduPilot's AP_Periph ESC firmware zeroes
its outputs after ``ESC_CMD_TIMO``, default 200 ms, which is our default.

Every 1/``rate_hz`` each ESC broadcasts its Status, node k of n at phase k/n
of the period (nodes boot at their own instants, so their telemetry timers are
not in step; four Status transfers in one 2-ms host cycle cost it ~1 ms to decode
through ``dronecan``): ``rpm`` from the plant's
rotor speed (``plant.rotor_speeds(x)``, rad/s, the rotor with the index of
the ESC's plant input — the multirotor plants list ``motor1..n`` first; 0 for
a plant without rotors) and a deliberately simple electrical model, our
estimates: voltage 12.0 V (a 3S pack, constant), current 20 A · throttle³
(propeller power ∝ speed³; 20 A at full throttle), temperature 300 K,
error_count 0, power_rating_pct = 100 · throttle³. Each node broadcasts its
NodeStatus once per second (uptime, health OK, mode operational).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from drivers.dronecan_esc import codec
from drivers.dronecan_esc.device import DEFAULT_RATE_HZ, EscChannel, EscSettings, esc_channels
from drivers.emulation import next_period_s
from drivers.sim_world import SimWorld
from rig.errors import ConfigError

VOLTAGE_V = 12.0  # est.: 3S LiPo under load
FULL_CURRENT_A = 20.0  # est.: at full throttle
TEMPERATURE_K = 300.0
NODE_STATUS_PERIOD_S = 1.0
CLOCK_RESOLUTION_S = 1e-9  # event times travel as integer ns: an event "at" its time may read 1 ns early


@dataclass(frozen=True)
class EscBinding:
    """One emulated ESC: its channel, node id, the plant input it drives (index, unit) or None."""

    name: str
    channel: EscChannel
    node_id: int
    plant_input: tuple[int, str] | None


class _EscNode:
    """An ESC node's state: its publisher (transfer ids), the throttle it runs, its last command time [s]."""

    def __init__(self, binding: EscBinding, first_status_s: float) -> None:
        self.binding = binding
        self.publisher = codec.Publisher(binding.node_id)
        self.throttle = 0.0
        self.last_command_s: float | None = None
        self.next_status_s = first_status_s


class EscBusEmulator:
    """Every ESC node of the bus (see module docstring): ``feed(frame)``, ``next_event_s``/``emit``."""

    def __init__(self, world: SimWorld, bindings: list[EscBinding], settings: EscSettings, rate_hz: float,
                 clock_s: Callable[[], float]) -> None:
        self._world = world
        self._clock_s = clock_s
        self._period_s = 1.0 / rate_hz
        now = clock_s()
        self._nodes = [_EscNode(b, now + self._period_s * (1 + k / len(bindings))) for k, b in enumerate(bindings)]
        self._decoder = codec.Decoder()
        self._timeout_s = settings.command_timeout_ms / 1000.0
        self._rotor_speeds = getattr(world.plant, "rotor_speeds", None)
        self._t0 = now
        self._next_node_status_s = now

    def feed(self, frame: can.Message) -> list[can.Message]:
        """A frame seen on the bus now: RawCommands drive the motors; nothing is answered."""
        now = self._clock_s()
        self._expire(now)
        for event in self._decoder.feed([frame]):
            if isinstance(event, codec.Received) and isinstance(event.message, codec.RawCommand):
                self._command(event.message.cmd, now)
        return []

    def next_event_s(self) -> float | None:
        """The next Status round, NodeStatus round or command timeout, whichever comes first."""
        times = [n.next_status_s for n in self._nodes] + [self._next_node_status_s]
        times += [n.last_command_s + self._timeout_s for n in self._nodes if n.last_command_s is not None]
        return min(times)

    def emit(self) -> list[can.Message]:
        """The frames due now: the Status of each ESC whose time it is, and/or every NodeStatus (a timeout sends
        nothing)."""
        now = self._clock_s()
        self._expire(now)
        frames: list[can.Message] = []
        due = [node for node in self._nodes if now >= node.next_status_s - CLOCK_RESOLUTION_S]
        if due:
            speeds = self._speeds(now)
            for node in due:
                node.next_status_s = next_period_s(node.next_status_s, self._period_s, now)
                frames += node.publisher.frames(self._status(node, speeds))
        if now >= self._next_node_status_s - CLOCK_RESOLUTION_S:
            self._next_node_status_s = next_period_s(self._next_node_status_s, NODE_STATUS_PERIOD_S, now)
            uptime = int(now - self._t0)
            for node in self._nodes:
                frames += node.publisher.frames(codec.NodeStatus(uptime_s=uptime))
        return frames

    def _command(self, cmd: tuple[int, ...], now: float) -> None:
        for node in self._nodes:
            index = node.binding.channel.esc_index
            if index < len(cmd):
                self._apply(node, max(0, cmd[index]) / codec.CMD_MAX, now)
                node.last_command_s = now

    def _expire(self, now: float) -> None:
        for node in self._nodes:
            if node.last_command_s is not None and now >= node.last_command_s + self._timeout_s - CLOCK_RESOLUTION_S:
                self._apply(node, 0.0, node.last_command_s + self._timeout_s)
                node.last_command_s = None

    def _apply(self, node: _EscNode, throttle: float, t: float) -> None:
        node.throttle = throttle
        target = node.binding.plant_input
        if target is None:
            return
        index, unit = target
        value = node.binding.channel.to_pulse_us(round(throttle * codec.CMD_MAX)) if unit == "us" else throttle
        self._world.advance_to(t)
        self._world.set_input(index, value, t)

    def _speeds(self, now: float) -> list[float]:
        if self._rotor_speeds is None:
            return []
        return [float(s) for s in self._rotor_speeds(self._world.state(now))]

    def _status(self, node: _EscNode, speeds: list[float]) -> codec.EscStatus:
        target = node.binding.plant_input
        speed = speeds[target[0]] if target is not None and target[0] < len(speeds) else 0.0
        rpm = max(-(1 << 17), min((1 << 17) - 1, round(speed * 60.0 / (2.0 * math.pi))))
        load = node.throttle ** 3
        return codec.EscStatus(error_count=0, voltage_v=VOLTAGE_V, current_a=FULL_CURRENT_A * load, temperature_k=TEMPERATURE_K,
                               rpm=rpm, power_rating_pct=round(100 * load), esc_index=node.binding.channel.esc_index)


def bindings(rig: Any, device_name: str, world: SimWorld) -> list[EscBinding]:
    """Each ESC channel of the device bound to the plant input of its name (``ConfigError`` on a unit mismatch)."""
    settings: EscSettings = rig.devices[device_name].settings
    inputs = {s.name: (i, s.unit) for i, s in enumerate(world.plant.inputs)}
    result = []
    for name, channel in esc_channels(rig, device_name).items():
        target = inputs.get(name)
        if target is not None and target[1] not in ("us", "1"):
            raise ConfigError(f"channels.{name}.device", f"drives plant input {name!r} in {target[1]!r}; an ESC gives 'us' or '1'")
        result.append(EscBinding(name, channel, settings.esc_node_id_base + channel.esc_index, target))
    return result


def from_rig(rig: Any, device_name: str, world: SimWorld, clock_s: Callable[[], float]) -> EscBusEmulator:
    """The ESC nodes of device ``device_name`` of ``rig``, bound to ``world`` by channel names."""
    config = rig.devices[device_name]
    return EscBusEmulator(world, bindings(rig, device_name, world), config.settings, config.rate_hz or DEFAULT_RATE_HZ, clock_s)
