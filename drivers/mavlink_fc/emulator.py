"""Device emulator of a MAVLink 2 flight controller: the FC's side of the codec, backed by the simulated plant.

A well-behaved FC peer: HEARTBEAT at 1 Hz (a quadrotor, generic autopilot,
system active), and at once to every new peer it hears from (as an FC on UDP
starts talking once it learns its partner; it also lets a host open a pty
whose first bytes were flushed, and a lockstep host whose clock stands still
during ``open()``). COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL is answered with
COMMAND_ACK ACCEPTED for HIGHRES_IMU and ATTITUDE_QUATERNION (interval µs; −1
off; 0 = default; at most 1 kHz), DENIED for other messages; any other command
is UNSUPPORTED. Until asked, both stream at ``DEFAULT_RATE_HZ``.

HIGHRES_IMU carries the newest sample of ``plants.sensors.Imu`` (noise, bias
drift, vibration, the model's ``delay_s``) running at the device's
``imu_rate_hz``, magnetometer in the model's field units taken as gauss;
ATTITUDE_QUATERNION the plant's true attitude (and body rates) as the FC's
estimator would report it, delayed by the same ``delay_s`` (the newest truth
it held ``delay_s`` before the send: it keeps the truth at the stream times,
so the attitude is up to one stream interval older still). Both carry the
time their content describes (``time_usec`` the IMU sample's, ``time_boot_ms``
the attitude's, in whole ms and wrapping as the uint32 does; PX4's
``timestamp_sample``): what each is older than its send differs, as an FC's
streams do, so the host fits the clock on ``time_usec`` alone.
SET_ACTUATOR_CONTROL_TARGET group 0 addressed to this FC sets the plant inputs ``motor1`` … (µs, ``codec.control_to_us``); without a
command for ``OUTPUT_TIMEOUT_S`` every motor drops to 1000 µs (stop). Time
comes from the clock it is given (virtual in lockstep, the world clock in
emulated mode or a UDP bench thread).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from drivers.mavlink_fc import codec
from drivers.mavlink_fc.device import MavlinkFcSettings
from drivers import sim_world
from drivers.sim_world import SimWorld
from plants.rotations import euler_zyx_to_quat, matrix_to_euler_zyx
from plants.sensors import DelayLine, Imu
from pymavlink.dialects.v20 import common as mavlink
from rig.errors import ConfigError

DEFAULT_RATE_HZ = {codec.MSG_HIGHRES_IMU: 50.0, codec.MSG_ATTITUDE_QUATERNION: 50.0}  # our choice: an FC's "normal" stream
MIN_INTERVAL_S = 0.001  # fastest stream the emulated FC accepts (1 kHz)
HEARTBEAT_PERIOD_S = 1.0
OUTPUT_TIMEOUT_S = 0.5  # no actuator command this long → motors stop
CLOCK_RESOLUTION_S = 1e-9  # event times travel as integer ns: an event "at" due may read 1 ns early


class MavlinkFcEmulator:
    """The FC: ``feed(host bytes) -> replies``; heartbeats, streams and the output timeout via ``next_event_s``/``emit``."""

    def __init__(self, world: SimWorld, settings: MavlinkFcSettings, motor_inputs: list[int | None],
                 clock_s: Callable[[], float]) -> None:
        sim_world.require_vehicle(world, "mavlink_fc")
        self._world = world
        self._clock_s = clock_s
        self._motor_inputs = motor_inputs
        self.ids = (settings.system_id, settings.component_id)
        self.stamp_offset_s = 0.0  # added to its timestamps only (a clock jump; drivers.faulty)
        self.codec = codec.MavlinkCodec(*self.ids, settings.signing_key())
        self._imu = Imu(dataclasses.replace(settings.model, rate_hz=settings.imu_rate_hz))
        self._truth = DelayLine(settings.model.delay_s)
        self.intervals: dict[int, float | None] = {k: 1.0 / rate for k, rate in DEFAULT_RATE_HZ.items()}  # [s]; None = off
        now = clock_s()
        self._due: dict[int, float] = {codec.MSG_HEARTBEAT: now, **{k: now for k in self.intervals}}
        self._peers: set[tuple[int, int]] = set()
        self._last_command_s: float | None = None
        self.outputs_us = [codec.PULSE_MIN_US] * len(motor_inputs)
        self.sent = {k: 0 for k in self._due}
        self.output_timeouts = 0

    # -- host bytes -----------------------------------------------------------------
    def feed(self, data: bytes) -> bytes:
        """Handle host bytes received now; return the FC's immediate answers."""
        now = self._clock_s()
        self._expire(now)
        self.codec.receive_data(data)
        out = bytearray()
        for message in self.codec.events():
            if isinstance(message, codec.ParseError) or isinstance(message, mavlink.MAVLink_unknown):
                continue
            source = (message.get_srcSystem(), message.get_srcComponent())
            if source not in self._peers:
                self._peers.add(source)
                out += self._heartbeat(now)
            kind = message.get_msgId()
            if kind == mavlink.MAVLINK_MSG_ID_COMMAND_LONG and self._addressed(message):
                out += self.codec.encode(codec.command_ack(message.command, self._command(message, now), source))
            elif kind == mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET and self._addressed(message) and message.group_mlx == 0:
                self._apply([codec.control_to_us(c) for c in message.controls[: len(self._motor_inputs)]], now)
                self._last_command_s = now
        return bytes(out)

    def _addressed(self, message: Any) -> bool:
        return message.target_system in (0, self.ids[0]) and message.target_component in (0, self.ids[1])

    def _command(self, message: Any, now: float) -> int:
        """Apply one COMMAND_LONG; the MAV_RESULT to acknowledge it with."""
        if message.command != mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return mavlink.MAV_RESULT_UNSUPPORTED
        message_id, interval = message.param1, message.param2
        if not (math.isfinite(message_id) and math.isfinite(interval)) or int(message_id) not in self.intervals:
            return mavlink.MAV_RESULT_DENIED
        message_id = int(message_id)
        if interval < 0:
            self.intervals[message_id] = None
        else:
            self.intervals[message_id] = 1.0 / DEFAULT_RATE_HZ[message_id] if interval == 0 else max(MIN_INTERVAL_S, interval / 1e6)
            self._due[message_id] = now
        return mavlink.MAV_RESULT_ACCEPTED

    # -- self-timed output ----------------------------------------------------------
    def next_event_s(self) -> float | None:
        """The next heartbeat, stream message or output timeout."""
        times = [self._due[codec.MSG_HEARTBEAT]]
        times += [self._due[k] for k, interval in self.intervals.items() if interval is not None]
        if self._last_command_s is not None:
            times.append(self._last_command_s + OUTPUT_TIMEOUT_S)
        return min(times)

    def emit(self) -> bytes:
        """Whatever is due now: heartbeat, HIGHRES_IMU, ATTITUDE_QUATERNION; the output timeout."""
        now = self._clock_s()
        self._expire(now)
        out = bytearray()
        if self._due[codec.MSG_HEARTBEAT] <= now + CLOCK_RESOLUTION_S:
            out += self._heartbeat(now)
        for kind, interval in self.intervals.items():
            if interval is not None and self._due[kind] <= now + CLOCK_RESOLUTION_S:
                self._due[kind] = _next_time(self._due[kind], interval, now)
                out += self._stream(kind, now)
        return bytes(out)

    def _heartbeat(self, now: float) -> bytes:
        self._due[codec.MSG_HEARTBEAT] = now + HEARTBEAT_PERIOD_S
        self.sent[codec.MSG_HEARTBEAT] += 1
        return self.codec.encode(codec.fc_heartbeat())

    def _stream(self, kind: int, t: float) -> bytes:
        R, rates, speeds = sim_world.vehicle(self._world, t)
        sample = self._imu.update(t, R, rates, rotor_speeds=speeds)
        self._truth.push(t, (t, R, rates))
        if kind == codec.MSG_HIGHRES_IMU:
            if sample is None:
                return b""
            message = codec.highres_imu(round((sample.t + self.stamp_offset_s) * 1e6), sample.accel, sample.gyro, sample.mag)
        else:
            truth = self._truth.read(t)
            if truth is None:
                return b""
            t_seen, R_seen, rates_seen = truth  # stamped with the time it describes, as HIGHRES_IMU is
            boot_ms = round((t_seen + self.stamp_offset_s) * 1e3) & 0xFFFFFFFF  # uint32: wraps after 49.7 days
            message = codec.attitude_quaternion(boot_ms, euler_zyx_to_quat(*matrix_to_euler_zyx(R_seen)), rates_seen)
        self.sent[kind] += 1
        return self.codec.encode(message)

    # -- outputs --------------------------------------------------------------------
    def _expire(self, now: float) -> None:
        if self._last_command_s is None:
            return
        due = self._last_command_s + OUTPUT_TIMEOUT_S
        if now >= due - CLOCK_RESOLUTION_S:
            self._apply([codec.PULSE_MIN_US] * len(self._motor_inputs), due)
            self._last_command_s = None
            self.output_timeouts += 1

    def _apply(self, pulses_us: list[float], t: float) -> None:
        self._world.advance_to(t)
        self.outputs_us[: len(pulses_us)] = pulses_us
        self._world.set_inputs({index: value for index, value in zip(self._motor_inputs, pulses_us) if index is not None}, t)


def _next_time(due: float, period: float, now: float) -> float:
    """The slot after ``due`` [s]; slots already past ``now`` are skipped."""
    nxt = due + period
    return nxt if nxt > now + CLOCK_RESOLUTION_S else now + period


def motor_inputs(rig: Any, name: str, world: SimWorld) -> list[int | None]:
    """Plant input index of each exported motor channel (None: no input of that name); other units refused."""
    inputs = {s.name: (i, s.unit) for i, s in enumerate(world.plant.inputs)}
    indices: list[int | None] = []
    for spec in rig.device_exports(name):
        if spec.direction != "command":
            continue
        index, unit = inputs.get(spec.name, (None, "us"))
        if unit != "us":
            raise ConfigError(f"devices.{name}.motors", f"{spec.name} drives plant input {spec.name!r} in {unit!r}, not 'us' (set plant.esc.command = 'us')")
        indices.append(index)
    return indices


def from_rig(rig: Any, name: str, world: SimWorld, clock_s: Callable[[], float]) -> MavlinkFcEmulator:
    """The emulator of FC ``name`` of ``rig`` on ``world``."""
    return MavlinkFcEmulator(world, rig.devices[name].settings, motor_inputs(rig, name, world), clock_s)
