"""A MAVLink 2 flight controller as a rig device: IMU stream in (SI), ESC pulse widths out as actuator controls.

``open()`` sends the host's HEARTBEAT until the FC's HEARTBEAT arrives (from
``system_id``/``component_id``), then requests the two streams with
MAV_CMD_SET_MESSAGE_INTERVAL (511), one command at a time, resent with a
rising ``confirmation`` until its COMMAND_ACK (MAVLink command protocol); no
heartbeat, no ACK or a refusal is a ``DeviceError`` naming the device. From
then on the FC streams on its own (``awaiting()`` is always False);
``begin_cycle`` sends the host HEARTBEAT at 1 Hz (by ``clock_ns``) and counts a
heartbeat loss when the FC has been silent for ``HEARTBEAT_LOSS_S``
(``health.extra["heartbeat_losses"]``, ``["heartbeat_lost"]`` while it lasts).

Exported channels, named after the device (the gimbal rig calls it ``imu``):
from HIGHRES_IMU at ``imu_rate_hz``: ``imu.gyro_x|y|z`` [rad/s],
``imu.accel_x|y|z`` [m/s², specific force], ``imu.mag_x|y|z`` [gauss], groups
``imu.gyro``/``imu.accel``/``imu.mag``; from ATTITUDE_QUATERNION at
``attitude_rate_hz``, a separate sample: ``imu.q_w|q_x|q_y|q_z`` (group
``imu.q``, body → NED). Body axes FRD (x forward, y right, z down), as the
rest of the rig. Commands: ``motor1`` … ``motor<motors>`` [µs, 1000–2000, safe
1000], sent every cycle as SET_ACTUATOR_CONTROL_TARGET controls 0 … n−1 (the
mapping and the choice of message: ``drivers.mavlink_fc.codec``). The
command channels are not prefixed: they are the plant's ESC inputs.

Link capacity: when the rig loads, what each end sends a second over a
``serial`` transport (``link_streams``: the frames as the codec encodes them)
must fit ``baud`` / 10 bytes/s, else a one-line ``ConfigError`` names the rate
key of the largest stream (``imu_rate_hz``, ``attitude_rate_hz``, or the loop's
``rate_hz`` for the commands) and the highest rate of it that fits. The check
applies to the configured baud whatever the port: an FC on USB CDC ignores the
baud, but a path does not tell a CDC port from a UART behind a USB bridge (a
``/dev/serial/by-id/…`` name can be either), and a telemetry UART or radio
really is bound by it; an FC on USB that is to stream more is given the baud
of a link that carries it. UDP has no baud and is not checked.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from drivers.device import (ChannelSpec, DeviceHealth, DeviceSample, EventQueue, SerialStream, StreamingDevice, StuckDetector,
                            Unwrap32, check_serial_link, link_write_losses, stale_limit_s)
from drivers.mavlink_fc import codec
from drivers.transport import Transport
from plants.sensors import ImuParams
from pymavlink.dialects.v20 import common as mavlink
from rig.errors import ConfigError, DeviceError, NoReplyError

HEARTBEAT_PERIOD_S = 1.0  # MAVLink heartbeat rate (1 Hz)
HEARTBEAT_LOSS_S = 3.0  # FC silent this long = heartbeat lost (3 missed heartbeats)
RETRY_S = 0.25  # open(): resend our heartbeat / the command this often
SAFE_US = codec.PULSE_MIN_US
AXES = ("x", "y", "z")
RAW_FIELDS = {
    "t_ns": ("integer", "host receive time [ns since run start]"),
    "t_device_ns": ("integer", "FC time since boot [ns] (HIGHRES_IMU time_usec, ATTITUDE_QUATERNION time_boot_ms)"),
    "msgid": ("integer", "105 HIGHRES_IMU | 31 ATTITUDE_QUATERNION"),
    "seq": ("integer", "MAVLink sequence number"),
    "data": ("array", "105: acc x,y,z [m/s²], gyro x,y,z [rad/s], mag x,y,z [gauss]; 31: q w,x,y,z, rates x,y,z [rad/s]"),
}
SAMPLE_COUNTS = {codec.MSG_HIGHRES_IMU: "imu_samples", codec.MSG_ATTITUDE_QUATERNION: "attitude_samples"}  # health.extra key by msgid


@dataclass(frozen=True)
class MavlinkFcSettings:
    """The FC's own ``[devices.NAME]`` keys; ``model`` is the IMU model its emulator uses (simulation only)."""

    system_id: int = field(default=1, metadata={"min": 1, "max": 255, "doc": "the FC's MAVLink system id"})
    component_id: int = field(default=1, metadata={"min": 1, "max": 255, "doc": "the FC's component id (1 = autopilot)"})
    gcs_system_id: int = field(default=255, metadata={"min": 1, "max": 255, "doc": "this host's system id"})
    imu_rate_hz: float = field(default=100.0, metadata={"gt": 0.0, "max": 1000.0, "doc": "HIGHRES_IMU rate requested [Hz]"})
    attitude_rate_hz: float = field(default=50.0, metadata={"gt": 0.0, "max": 1000.0, "doc": "ATTITUDE_QUATERNION rate [Hz]"})
    motors: int = field(default=4, metadata={"min": 0, "max": codec.N_CONTROLS, "doc": "ESC channels motor1..N"})
    open_timeout_ms: float = field(default=2000.0, metadata={"gt": 0.0, "doc": "open(): wait this long per step [ms]"})
    signing_key_file: str = field(default="", metadata={"doc": "MAVLink 2 signing key (64 hex digits, mode 0600); '' = off"})
    model: ImuParams = field(default_factory=ImuParams)

    def validate(self) -> None:
        """The host and the FC need different system ids; the sample rate is ``imu_rate_hz``, not the model's."""
        if self.gcs_system_id == self.system_id:
            raise ConfigError("gcs_system_id", f"must differ from the FC's system_id ({self.system_id})")
        if self.model.rate_hz != ImuParams().rate_hz:
            raise ConfigError("model.rate_hz", "set imu_rate_hz instead (the HIGHRES_IMU rate)")

    def signing_key(self) -> bytes | None:
        """The signing key from ``signing_key_file`` (None if unset); ``ConfigError`` if unreadable or exposed."""
        if not self.signing_key_file:
            return None
        try:
            return codec.load_signing_key(self.signing_key_file)
        except (OSError, ValueError) as exc:
            raise ConfigError("signing_key_file", str(exc)) from None


@dataclass(frozen=True)
class MavlinkFcChannel:
    """The FC exports its channels itself: a ``[channels.X]`` table on it takes no keys but device/description."""


def link_streams(rig: Any, name: str) -> tuple[list[SerialStream], list[SerialStream]]:
    """What FC ``name`` sends (its two streams and its 1-Hz HEARTBEAT) and what its host sends (SET_ACTUATOR_CONTROL_TARGET
    every loop cycle when it drives motors, and its 1-Hz HEARTBEAT), each frame as the codec encodes it (signed when
    a signing key is set). MAVLink 2 trims a payload's trailing zero bytes: HIGHRES_IMU ends in its fields_updated mask
    (never 0 while it reports), so its readings leave its length alone; ATTITUDE_QUATERNION ends in the body rates and
    is counted with live, nonzero ones (only an exactly still vehicle's frame is shorter). The handshake's commands
    are one-off and not counted."""
    settings: MavlinkFcSettings = rig.devices[name].settings
    signed = bool(settings.signing_key_file)
    target = (settings.system_id, settings.component_id)

    def stream(message: codec.Message, rate_hz: float, key: str = "") -> SerialStream:
        return SerialStream(rate_hz, codec.frame_bytes(message, signed), f"{message.get_type()} frames", key)

    heartbeat_hz = 1.0 / HEARTBEAT_PERIOD_S
    fc = [stream(codec.highres_imu(0, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3), settings.imu_rate_hz, f"devices.{name}.imu_rate_hz"),
          stream(codec.attitude_quaternion(0, (1.0, 0.0, 0.0, 0.0), (1.0,) * 3), settings.attitude_rate_hz,
                 f"devices.{name}.attitude_rate_hz"),
          stream(codec.fc_heartbeat(), heartbeat_hz)]
    host = [stream(codec.actuator_controls(target, 0, []), rig.rate_hz, "rate_hz")] if settings.motors else []
    return fc, host + [stream(codec.gcs_heartbeat(), heartbeat_hz)]


def exports(rig: Any, name: str) -> list[ChannelSpec]:
    """The FC's sensor and ESC channels (see module docstring); ``rate_hz`` of the device table is refused, and so are
    streams its serial link cannot carry either way (``link_streams``, ``drivers.device.check_serial_link``)."""
    config = rig.devices[name]
    if config.rate_hz is not None:
        raise ConfigError(f"devices.{name}.rate_hz", "a MAVLink FC takes imu_rate_hz and attitude_rate_hz instead")
    for streams in link_streams(rig, name):
        check_serial_link(rig, name, streams)
    specs = []
    for quantity, unit, what in (("gyro", "rad/s", "body rate"), ("accel", "m/s2", "specific force"), ("mag", "gauss", "magnetic field")):
        specs += [ChannelSpec(f"{name}.{quantity}_{a}", "sensor", unit, group=f"{name}.{quantity}",
                              description=f"HIGHRES_IMU {what}, body {a} (FRD)") for a in AXES]
    specs += [ChannelSpec(f"{name}.q_{c}", "sensor", "1", group=f"{name}.q", description=f"ATTITUDE_QUATERNION {c}, body → NED")
              for c in "wxyz"]
    specs += [ChannelSpec(f"motor{k + 1}", "command", "us", safe=SAFE_US, description=f"ESC pulse width → actuator control {k}")
              for k in range(config.settings.motors)]
    return specs


class MavlinkFcDevice(StreamingDevice):
    """A streaming MAVLink FC behind ``transport``; ``clock_ns`` stamps receive times and times the heartbeats."""

    raw_title = "rig.MavlinkFcSample"
    raw_fields = RAW_FIELDS

    def __init__(self, name: str, transport: Transport, settings: MavlinkFcSettings, *, stale_s: float,
                 clock_ns: Callable[[], int], specs: list[ChannelSpec]) -> None:
        self.name = name
        self.events = EventQueue()
        self.transport = transport
        self.settings = settings
        self.rate_hz = settings.imu_rate_hz + settings.attitude_rate_hz  # samples per second, both kinds
        self.stale_s = stale_s
        self._clock_ns = clock_ns
        self._specs = specs
        self._target = (settings.system_id, settings.component_id)
        self._motors = [spec.name for spec in specs if spec.direction == "command"]
        key = settings.signing_key()
        self.codec = codec.MavlinkCodec(settings.gcs_system_id, codec.GCS_COMPONENT_ID, key,
                                        timestamp_file=settings.signing_key_file + ".timestamp" if key is not None else None)
        self._next_heartbeat_ns = 0
        self._last_fc_heartbeat_ns: int | None = None
        self._acks: deque[Any] = deque(maxlen=16)  # recent COMMAND_ACKs (open() waits on them)
        self._counts = {"imu_samples": 0, "attitude_samples": 0, "heartbeats": 0, "heartbeat_losses": 0, "heartbeat_lost": 0,
                        "non_finite": 0}
        self._stuck = StuckDetector()
        self._boot_ms = Unwrap32()  # ATTITUDE_QUATERNION's time_boot_ms wraps after 49.7 days of FC uptime
        self._commands = 0
        self._closed = False

    def exports(self) -> list[ChannelSpec]:
        """Sensor channels of both streams and the ESC command channels."""
        return self._specs

    @property
    def health(self) -> DeviceHealth:
        """Codec and link counters as the runtime's health record (with what the transport dropped of its writes)."""
        s = self.codec.stats
        extra = {**self._counts, "dropped": s.dropped, "signature_errors": s.signature_errors, "unknown_messages": s.unknown_messages}
        return DeviceHealth(samples=self._counts["imu_samples"] + self._counts["attitude_samples"], commands=self._commands,
                            parse_errors=s.parse_errors + self._counts["non_finite"], crc_errors=s.crc_errors, out_of_order=s.out_of_order,
                            skipped_bytes=s.skipped_bytes, **link_write_losses(self.transport), extra=extra)

    # -- handshake ------------------------------------------------------------------
    def open(self) -> None:
        """Wait for a HEARTBEAT of the FC's that arrives now (one from before a reopen, as after a replug, does not
        count: the FC may be booting), then request both streams (see module docstring)."""
        timeout_s = self.settings.open_timeout_ms / 1000.0
        heard = self._counts["heartbeats"]
        if not self._exchange(lambda _: self._send(codec.gcs_heartbeat()), lambda: self._counts["heartbeats"] > heard, timeout_s):
            raise NoReplyError(f"{self.name}: no HEARTBEAT from MAVLink system {self._target[0]} component {self._target[1]} "
                              f"within {timeout_s:g} s (wrong port, baud or ids?)")
        for message_id, rate in ((codec.MSG_HIGHRES_IMU, self.settings.imu_rate_hz),
                                 (codec.MSG_ATTITUDE_QUATERNION, self.settings.attitude_rate_hz)):
            self._request_interval(message_id, rate, timeout_s)
        self._next_heartbeat_ns = self._clock_ns() + round(HEARTBEAT_PERIOD_S * 1e9)

    def _request_interval(self, message_id: int, rate_hz: float, timeout_s: float) -> None:
        self._acks.clear()
        name = mavlink.mavlink_map[message_id].msgname

        def send(attempt: int) -> None:
            self._send(codec.set_message_interval(self._target, message_id, codec.interval_us(rate_hz), min(attempt, 255)))

        def acked() -> bool:
            return any(a.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL for a in self._acks)

        if not self._exchange(send, acked, timeout_s):
            raise NoReplyError(f"{self.name}: no COMMAND_ACK to SET_MESSAGE_INTERVAL({name}) within {timeout_s:g} s")
        result = next(a.result for a in self._acks if a.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            reason = getattr(mavlink.enums["MAV_RESULT"].get(result), "name", result)
            raise DeviceError(f"{self.name}: FC refused SET_MESSAGE_INTERVAL({name}, {rate_hz:g} Hz): {reason}")

    def _exchange(self, send: Callable[[int], None], done: Callable[[], bool], timeout_s: float) -> bool:
        """``send(attempt)`` every ``RETRY_S`` while polling, until ``done()`` or ``timeout_s`` [s] of wall time."""
        deadline = time.monotonic() + timeout_s
        attempt = 0
        while time.monotonic() < deadline:
            send(attempt)
            attempt += 1
            retry = min(deadline, time.monotonic() + RETRY_S)
            while time.monotonic() < retry:
                self._receive(self.transport.read(max(0.0, retry - time.monotonic())))
                if done():
                    return True
        return False

    # -- cycle ----------------------------------------------------------------------
    def begin_cycle(self) -> None:
        """Host HEARTBEAT when due (1 Hz); count a heartbeat loss once the FC has been silent ``HEARTBEAT_LOSS_S``."""
        now = self._clock_ns()
        if now >= self._next_heartbeat_ns:
            self._send(codec.gcs_heartbeat())
            self._next_heartbeat_ns = max(self._next_heartbeat_ns + round(HEARTBEAT_PERIOD_S * 1e9), now)
        last = self._last_fc_heartbeat_ns
        if last is not None and not self._counts["heartbeat_lost"] and now - last > HEARTBEAT_LOSS_S * 1e9:
            self._counts["heartbeat_losses"] += 1
            self._counts["heartbeat_lost"] = 1
            self.events.report("warning", "heartbeat_lost", f"no HEARTBEAT from the flight controller for {(now - last) / 1e9:.1f} s")

    def poll(self) -> list[DeviceSample]:
        """The HIGHRES_IMU and ATTITUDE_QUATERNION samples that arrived since the last poll, oldest first.

        Only these are counted in ``health.samples`` (``imu_samples``, ``attitude_samples``): what ``open()`` decodes
        while it waits for the heartbeat and the ACKs is handshake traffic, never delivered to the run.
        """
        samples = self._receive(self.transport.read(0))
        for sample in samples:
            self._counts[SAMPLE_COUNTS[sample.raw["msgid"]]] += 1
        return samples

    def _receive(self, data: bytes) -> list[DeviceSample]:
        """Decode ``data``: the finite samples from the FC (heartbeats, ACKs and faults are noted, not returned)."""
        if data:
            self.codec.receive_data(data)
        samples = []
        for message in self.codec.events():
            if isinstance(message, codec.ParseError) or (message.get_srcSystem(), message.get_srcComponent()) != self._target:
                continue
            kind = message.get_msgId()
            if kind in (codec.MSG_HIGHRES_IMU, codec.MSG_ATTITUDE_QUATERNION):
                sample = (self._imu if kind == codec.MSG_HIGHRES_IMU else self._attitude)(message)
                if all(math.isfinite(v) for v in sample.values.values()):
                    samples.append(sample)
                    if kind == codec.MSG_HIGHRES_IMU and self._stuck.update((sample.t_device_ns, *sample.values.values())):
                        self.events.report("warning", "sensor_stuck", f"the same HIGHRES_IMU (time_usec and readings) {self._stuck.repeats} times in a row")
                else:  # a well-formed frame carrying NaN or infinity: a sensor fault, never a measurement
                    self._counts["non_finite"] += 1
            elif kind == codec.MSG_HEARTBEAT and message.type != mavlink.MAV_TYPE_GCS:
                self._last_fc_heartbeat_ns = self._clock_ns()
                self._counts["heartbeats"] += 1
                if self._counts["heartbeat_lost"]:
                    self.events.report("info", "heartbeat_back", "the flight controller's HEARTBEAT is back")
                self._counts["heartbeat_lost"] = 0
            elif kind == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
                self._acks.append(message)
        return samples

    def _imu(self, m: Any) -> DeviceSample:
        t = self._clock_ns()
        data = [m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro, m.xmag, m.ymag, m.zmag]
        values = {f"{self.name}.{quantity}_{axis}": float(data[3 * k + i])
                  for k, quantity in enumerate(("accel", "gyro", "mag")) for i, axis in enumerate(AXES)}
        return DeviceSample(t, m.time_usec * 1000, values, self._raw(t, m.time_usec * 1000, m, data))

    def _attitude(self, m: Any) -> DeviceSample:
        t = self._clock_ns()
        data = [m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed, m.yawspeed]
        values = {f"{self.name}.q_{c}": float(v) for c, v in zip("wxyz", data)}
        boot_ms = self._boot_ms.unwrap(m.time_boot_ms)
        return DeviceSample(t, boot_ms * 1_000_000, values, self._raw(t, boot_ms * 1_000_000, m, data), clock=False)

    @staticmethod
    def _raw(t: int, t_device: int, m: Any, data: list[float]) -> dict[str, Any]:
        return {"t_ns": t, "t_device_ns": t_device, "msgid": m.get_msgId(), "seq": m.get_seq(), "data": [float(v) for v in data]}

    def write(self, commands: Mapping[str, float]) -> None:
        """One SET_ACTUATOR_CONTROL_TARGET with every motor (a motor absent from ``commands`` → 1000 µs, stop)."""
        if not self._motors:
            return
        self._send_controls([commands.get(name, SAFE_US) for name in self._motors])
        self._commands += 1

    def _send_controls(self, pulses_us: list[float]) -> None:
        controls = [codec.us_to_control(p) for p in pulses_us]
        self._send(codec.actuator_controls(self._target, self._clock_ns() // 1000, controls))

    def _send(self, message: Any) -> None:
        self.transport.write(self.codec.encode(message))

    def close(self) -> None:
        """Motors to 1000 µs (stop), transport released (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._motors:
                self._send_controls([SAFE_US] * len(self._motors))
        except DeviceError:
            pass
        self.codec.save_timestamp()
        self.transport.close()


def from_rig(rig: Any, name: str, transport: Transport, clock_ns: Callable[[], int]) -> MavlinkFcDevice:
    """The FC ``name`` of ``rig`` over ``transport``."""
    config = rig.devices[name]
    settings: MavlinkFcSettings = config.settings
    stale_s = stale_limit_s(settings.imu_rate_hz, rig.rate_hz, config.timeout_ms, config.stale_ms)
    return MavlinkFcDevice(name, transport, settings, stale_s=stale_s, clock_ns=clock_ns, specs=exports(rig, name))
