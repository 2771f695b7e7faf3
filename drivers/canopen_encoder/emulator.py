"""A CANopen encoder node, emulated (CiA 301 NMT/heartbeat/SDO, CiA 406 objects from ``encoder.eds``), reading the plant.

It boots as CiA 301 says: the boot-up message at start, then pre-operational
(heartbeats every 0x1017 ms and SDO, no PDOs); NMT start → operational:
TPDO1 at once, then every 0x1800.5 ms, with the position value of the plant output named
like the encoder's channel (the gimbal's yaw, roll, pitch [rad]) as measuring
units — the host calibration inverted, with the node's own 0x6001 resolution,
wrapped into 0x6002 — and the speed value [units/s] as the position change
since the previous TPDO1 (a real encoder also differentiates its position);
NMT stop → stopped (heartbeats only); pre-operational, reset node (boot-up
again, dictionary back to its defaults) and reset communication likewise. The
SDO server answers expedited uploads and downloads of every object in the
dictionary and aborts anything else with the CiA 301 code.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import can
from canopen.objectdictionary import ODVariable

from drivers.canopen_encoder import codec
from drivers.canopen_encoder.device import EncoderChannel, encoder_channel
from drivers.emulation import next_period_s
from drivers.sim_world import SimWorld, counted

CLOCK_RESOLUTION_S = 1e-9  # event times travel as integer ns: an event "at" its time may read 1 ns early
INT16 = (-0x8000, 0x7FFF)


class EncoderEmulator:
    """One encoder node: ``feed(frame)`` answers NMT and SDO, ``next_event_s``/``emit`` send heartbeats and TPDO1."""

    def __init__(self, world: SimWorld, output: int | None, channel: EncoderChannel, node_id: int, clock_s: Callable[[], float]) -> None:
        self._world = world
        self._output = output
        self._channel = channel
        self.node_id = node_id
        self._clock_s = clock_s
        self._od = codec.load_od(node_id)
        self._layout = codec.PdoLayout.from_od(self._od)
        self._decoder = codec.NodeDecoder(node_id)
        self._boot(clock_s())

    def _boot(self, now: float) -> None:
        """Power-on or reset: dictionary defaults, pre-operational, boot-up message pending (sent at ``emit`` or ``feed``)."""
        self.values: dict[tuple[int, int], int] = {}
        for obj in self._od.values():
            for variable in [obj] if isinstance(obj, ODVariable) else obj.values():
                self.values[(variable.index, variable.subindex)] = variable.default
        self.state = codec.PRE_OPERATIONAL
        self._boot_pending = True
        self._next_heartbeat_s = now
        self._next_tpdo_s: float | None = None
        self._last_position: tuple[float, int] | None = None

    def _boot_up(self, now: float) -> can.Message:
        """The pending boot-up message; heartbeats follow every 0x1017 ms from now."""
        self._boot_pending = False
        self._next_heartbeat_s = now + self._heartbeat_s
        return codec.heartbeat(self.node_id, codec.BOOT_UP)

    @property
    def _heartbeat_s(self) -> float:
        return self.values[(codec.HEARTBEAT_TIME, 0)] / 1000.0

    @property
    def _event_timer_s(self) -> float:
        return self.values[(codec.TPDO1_COMMUNICATION, codec.EVENT_TIMER_SUB)] / 1000.0

    def feed(self, frame: can.Message) -> list[can.Message]:
        """A frame on the bus now: NMT commands change state; SDO requests are answered at once."""
        now = self._clock_s()
        replies = []
        if self._boot_pending:  # it finished booting before it could hear this frame
            replies.append(self._boot_up(now))
        for event in self._decoder.feed([frame]):
            if isinstance(event, codec.NmtCommand):
                replies += self._nmt(event.command, now)
            elif isinstance(event, codec.SdoRequest) and self.state != codec.STOPPED:
                replies.append(self._sdo(event))
        return replies

    def _nmt(self, command: int, now: float) -> list[can.Message]:
        if command in (codec.NMT_RESET_NODE, codec.NMT_RESET_COMMUNICATION):
            self._boot(now)
            return [self._boot_up(now)]
        self.state = {codec.NMT_START: codec.OPERATIONAL, codec.NMT_STOP: codec.STOPPED,
                      codec.NMT_PRE_OPERATIONAL: codec.PRE_OPERATIONAL}[command]
        operational = self.state == codec.OPERATIONAL
        if operational and self._next_tpdo_s is None:
            self._next_tpdo_s = now  # the first TPDO1 at once (CiA 301 leaves it open; many stacks do)
        elif not operational:
            self._next_tpdo_s, self._last_position = None, None
        return []

    def _sdo(self, request: codec.SdoRequest) -> can.Message:
        index, sub = request.index, request.subindex
        variable = self._od.get_variable(index, sub)
        if variable is None or variable.subindex != sub:  # canopen gives a plain object for any sub-index
            code = codec.ABORT_NO_OBJECT if index not in self._od else codec.ABORT_NO_SUBINDEX
            return codec.sdo_abort(self.node_id, index, sub, code)
        if request.specifier == codec.SDO_UPLOAD:
            return codec.sdo_upload_reply(self.node_id, index, sub, variable.encode_raw(self.values[(index, sub)]))
        if request.specifier != codec.SDO_DOWNLOAD or not request.expedited:
            return codec.sdo_abort(self.node_id, index, sub, codec.ABORT_COMMAND)
        if not variable.writable:
            return codec.sdo_abort(self.node_id, index, sub, codec.ABORT_READ_ONLY)
        if len(request.data) != len(variable) // 8:
            return codec.sdo_abort(self.node_id, index, sub, codec.ABORT_LENGTH)
        self.values[(index, sub)] = variable.decode_raw(request.data)
        if (index, sub) == (codec.TPDO1_COMMUNICATION, codec.EVENT_TIMER_SUB) and self._next_tpdo_s is not None:
            self._next_tpdo_s = self._clock_s() + self._event_timer_s
        return codec.sdo_download_reply(self.node_id, index, sub)

    def next_event_s(self) -> float | None:
        """The next heartbeat (if 0x1017 > 0) or TPDO1 (operational, event timer > 0)."""
        times = []
        if self._boot_pending or self._heartbeat_s > 0:
            times.append(self._next_heartbeat_s)
        if self._next_tpdo_s is not None and self._event_timer_s > 0:
            times.append(self._next_tpdo_s)
        return min(times, default=None)

    def emit(self) -> list[can.Message]:
        """The heartbeat (or boot-up message) and/or TPDO1 due now."""
        now = self._clock_s()
        frames = []
        if self._boot_pending:
            frames.append(self._boot_up(now))
        elif self._heartbeat_s > 0 and now >= self._next_heartbeat_s - CLOCK_RESOLUTION_S:
            frames.append(codec.heartbeat(self.node_id, self.state))
            self._next_heartbeat_s = next_period_s(self._next_heartbeat_s, self._heartbeat_s, now)
        if self._next_tpdo_s is not None and self._event_timer_s > 0 and now >= self._next_tpdo_s - CLOCK_RESOLUTION_S:
            frames.append(codec.tpdo(self._layout, self._reading(now)))
            self._next_tpdo_s = next_period_s(self._next_tpdo_s, self._event_timer_s, now)
        return frames

    def _reading(self, now: float) -> dict[int, int]:
        """Position value [units] and speed value [units/s] of the plant's angle now."""
        total = self.values[(codec.TOTAL_RANGE, 0)]
        sensor = dataclasses.replace(self._channel, counts_per_rev=self.values[(codec.UNITS_PER_REVOLUTION, 0)])
        position = counted(self._world, now, lambda y: sensor.angle_to_counts(y[self._output] if self._output is not None
                                                                               else sensor.offset, total))
        speed = 0
        if self._last_position is not None and now > self._last_position[0]:
            step = (position - self._last_position[1] + total // 2) % total - total // 2
            speed = max(INT16[0], min(INT16[1], round(step / (now - self._last_position[0]))))
        self._last_position = (now, position)
        return {codec.POSITION: position, codec.SPEED: speed}


def from_rig(rig: Any, device_name: str, world: SimWorld, clock_s: Callable[[], float]) -> EncoderEmulator:
    """The encoder node of device ``device_name``, reading the plant output named like its channel (none: a constant)."""
    channel, calibration = encoder_channel(rig, device_name)
    outputs = {s.name: i for i, s in enumerate(world.plant.outputs)}
    return EncoderEmulator(world, outputs.get(channel), calibration, rig.devices[device_name].settings.node_id, clock_s)
