"""The Razor 9DoF IMU (Razor AHRS firmware v1.4.2) as a rig device: a streaming sensor, SI at the driver's edge.

``open()`` follows the firmware's reference host procedure: streaming off,
output mode set (``output``, ``encoding``), error lines off, ``#s<token>`` sent
until the ``#SYNCH<token>`` reply arrives (the board may reset when the port
opens), then streaming on. From then on the IMU pushes frames at its own rate
(``rate_hz`` of the device table: the firmware's compiled output interval,
50 Hz stock); ``poll()`` decodes what arrived. Exported channels, named after
the device (``imu``): in the sensor modes ``imu.accel_x|y|z`` [m/s², specific
force], ``imu.gyro_x|y|z`` [rad/s], ``imu.mag_x|y|z`` [calibrated units], in
groups ``imu.accel``, ``imu.gyro``, ``imu.mag``; in angles mode ``imu.roll``,
``imu.pitch``, ``imu.yaw`` [rad] (group ``imu.euler``). Body axes: x forward,
y right, z down (NED, the seeds' convention).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from drivers.device import (ChannelSpec, DeviceHealth, DeviceSample, EventQueue, StreamingDevice, StuckDetector, check_serial_stream,
                            link_write_losses, stale_limit_s)
from drivers.razor import codec, firmware, units
from drivers.transport import Transport
from plants.sensors import ImuParams
from rig.errors import ConfigError, DeviceError, NoReplyError

SYNCH_TOKEN = b"01"
SYNCH_RETRY_S = 0.2  # the reference host resends #s every 200 ms
# The firmware's frames carry no checksum: a sample beyond what its sensors can measure (ITG-3200 ±2000 °/s,
# ADXL345 ±16 g; HMC5883L ±8 gauss — calibrated, the field is of order 1) is damage, dropped and counted, and
# RESYNC_AFTER of them in a row mean the binary stream lost its frame alignment: the host asks for a new #SYNCH.
GYRO_LIMIT_RAD_S = math.radians(2000.0) * 1.1
ACCEL_LIMIT_M_S2 = 16 * units.STANDARD_GRAVITY * 1.1
MAG_LIMIT = 100.0
RESYNC_AFTER = 3
AXES = ("x", "y", "z")
RAW_FIELDS = {
    "t_ns": ("integer", "host receive time [ns since run start]"),
    "kind": ("string", "angles | sensors"),
    "a": ("array", "angles: yaw, pitch, roll [deg]; sensors: accel x, y, z [firmware counts, 256 = 1 g]"),
    "m": ("array", "sensors: magnetometer x, y, z [calibrated units] (empty for angles)"),
    "g": ("array", "sensors: gyro x, y, z [counts of 0.06957 °/s] (empty for angles)"),
}


@dataclass(frozen=True)
class RazorSettings:
    """The Razor's own ``[devices.NAME]`` keys; ``model`` is the sensor model its emulator uses (simulation only)."""

    output: codec.Format = "sensors_calibrated"
    encoding: codec.Encoding = "binary"
    open_timeout_ms: float = field(default=2000.0, metadata={
        "gt": 0.0, "doc": "open(): how long to ask for #SYNCH before giving up [ms]; allow for a board that opening its port resets"})
    model: ImuParams = field(default_factory=ImuParams)

    def validate(self) -> None:
        """The sample rate is the device's ``rate_hz``, not the model's."""
        if self.model.rate_hz != ImuParams().rate_hz:
            raise ConfigError("model.rate_hz", "set the device's rate_hz instead (the firmware's output rate)")


@dataclass(frozen=True)
class RazorChannel:
    """A Razor exports its channels itself: a ``[channels.X]`` table on it takes no keys but device/description."""


def sample_rate_hz(rig: Any, name: str) -> float:
    """The output rate [Hz] of Razor ``name``: the device's ``rate_hz``, else the stock firmware's 50 Hz."""
    return rig.devices[name].rate_hz or 1.0 / codec.OUTPUT_INTERVAL_S


def exports(rig: Any, name: str) -> list[ChannelSpec]:
    """The channels of device ``name`` for its configured output mode (see module docstring).

    Checks that its output slots fit its serial link at its rate (``ConfigError`` naming ``rate_hz``).
    """
    settings: RazorSettings = rig.devices[name].settings
    mode = codec.OutputMode(settings.output, settings.encoding)
    frame = f"{mode.format} text slots (their shortest)" if mode.encoding == "text" else f"{mode.format} binary frames"
    check_serial_stream(rig, name, "rate_hz", sample_rate_hz(rig, name), mode.min_slot_bytes, frame)
    if settings.output == "angles":
        return [ChannelSpec(f"{name}.{a}", "sensor", "rad", group=f"{name}.euler", description=f"Razor on-board DCM {a} (ZYX)")
                for a in ("roll", "pitch", "yaw")]
    specs = []
    for quantity, unit, what in (("accel", "m/s2", "specific force"), ("gyro", "rad/s", "body rate"), ("mag", "1", "magnetic field, calibrated units")):
        specs += [ChannelSpec(f"{name}.{quantity}_{a}", "sensor", unit, group=f"{name}.{quantity}", description=f"{what}, body {a} (x fwd, y right, z down)")
                  for a in AXES]
    return specs


class RazorDevice(StreamingDevice):
    """A streaming Razor IMU behind ``transport``; ``clock_ns`` stamps receive times."""

    raw_title = "rig.RazorSample"
    raw_fields = RAW_FIELDS

    def __init__(self, name: str, transport: Transport, settings: RazorSettings, *, rate_hz: float, stale_s: float,
                 clock_ns: Callable[[], int], specs: list[ChannelSpec]) -> None:
        self.name = name
        self.events = EventQueue()
        self.transport = transport
        self.rate_hz = rate_hz
        self.stale_s = stale_s
        self._clock_ns = clock_ns
        self._specs = specs
        self._mode = codec.OutputMode(settings.output, settings.encoding)
        self._open_timeout_s = settings.open_timeout_ms / 1000.0
        self._decoder = codec.RazorDecoder(self._mode)
        self._closed = False
        self.implausible = 0  # samples dropped as beyond the sensors' ranges (or not finite)
        self._stuck = StuckDetector()
        self.resyncs = 0
        self._implausible_run = 0

    def exports(self) -> list[ChannelSpec]:
        """The IMU's channels in its output mode."""
        return self._specs

    @property
    def health(self) -> DeviceHealth:
        """Decoder counters as the runtime's health record, with what the transport dropped of its writes."""
        s = self._decoder.stats
        return DeviceHealth(samples=s.frames - self.implausible, parse_errors=s.parse_errors + self.implausible,
                            skipped_bytes=s.skipped_bytes, **link_write_losses(self.transport),
                            extra={"error_lines": s.error_lines, "ovf_fields": s.ovf_fields, "implausible": self.implausible,
                                   "resyncs": self.resyncs})

    def open(self) -> None:
        """Configure the output mode and synchronize on ``#SYNCH`` (``DeviceError`` if the IMU never answers)."""
        self.transport.write(firmware.encode_command(
            firmware.SetStreaming(False), firmware.SetErrorOutput(False), firmware.SetOutputMode(self._mode.format, self._mode.encoding)
        ))
        deadline = time.monotonic() + self._open_timeout_s
        while time.monotonic() < deadline:
            self._decoder.expect_synch(SYNCH_TOKEN)
            self.transport.write(firmware.encode_command(firmware.RequestSynch(SYNCH_TOKEN)))
            retry = time.monotonic() + SYNCH_RETRY_S
            while time.monotonic() < retry:
                self._decoder.receive_data(self.transport.read(max(0.0, retry - time.monotonic())))
                if any(isinstance(e, codec.Synch) and e.token == SYNCH_TOKEN for e in self._decoder.events()):
                    self.transport.write(firmware.encode_command(firmware.SetStreaming(True)))
                    return
        raise NoReplyError(f"{self.name}: Razor IMU did not answer #s{SYNCH_TOKEN.decode()} within open_timeout_ms "
                           f"{self._open_timeout_s * 1e3:g} (wrong port or firmware?)")

    def poll(self) -> list[DeviceSample]:
        """The frames that arrived since the last poll, in SI."""
        data = self.transport.read(0)
        if data:
            self._decoder.receive_data(data)
        samples = []
        for event in self._decoder.events():
            if isinstance(event, codec.Sensors) and (event.calibrated or self._mode.format == "sensors_raw"):
                sample = self._sensors(event)
            elif isinstance(event, codec.Angles):
                sample = self._angles(event)
            else:
                continue
            if sample is not None:
                samples.append(sample)
        return samples

    def _implausible(self) -> None:
        """Count a damaged sample; after ``RESYNC_AFTER`` in a row re-align the binary stream on a new #SYNCH."""
        self.implausible += 1
        self._implausible_run += 1
        if self._implausible_run >= RESYNC_AFTER and self._mode.encoding == "binary":
            self._implausible_run = 0
            self.resyncs += 1
            self._decoder.expect_synch(SYNCH_TOKEN)
            self.transport.write(firmware.encode_command(firmware.RequestSynch(SYNCH_TOKEN)))
            self.events.report("warning", "resync", f"{RESYNC_AFTER} implausible samples in a row: frame alignment lost, "
                                                    "asked the IMU for a new #SYNCH")

    def _sensors(self, event: codec.Sensors) -> DeviceSample | None:
        t = self._clock_ns()
        accel, gyro = units.accel_to_si(event.accel), units.gyro_to_si(event.gyro)
        if not (all(math.isfinite(v) and abs(v) <= GYRO_LIMIT_RAD_S for v in gyro)
                and all(math.isfinite(v) and abs(v) <= ACCEL_LIMIT_M_S2 for v in accel)
                and all(math.isfinite(v) and abs(v) <= MAG_LIMIT for v in event.mag)):
            self._implausible()
            return None
        self._implausible_run = 0
        if self._stuck.update(tuple(gyro) + tuple(accel)):
            self.events.report("warning", "sensor_stuck", f"{self._stuck.repeats} identical gyro and accelerometer readings in a row")
        values = {}
        for quantity, vector in (("accel", accel), ("gyro", gyro), ("mag", event.mag)):
            for axis, value in zip(AXES, vector):
                values[f"{self.name}.{quantity}_{axis}"] = float(value)
        raw = {"t_ns": t, "kind": "sensors", "a": list(event.accel), "m": list(event.mag), "g": list(event.gyro)}
        return DeviceSample(t, None, values, raw)

    def _angles(self, event: codec.Angles) -> DeviceSample | None:
        t = self._clock_ns()
        if not all(math.isfinite(v) and abs(v) <= 360.0 for v in (event.roll_deg, event.pitch_deg, event.yaw_deg)):
            self._implausible()
            return None
        self._implausible_run = 0
        values = {f"{self.name}.roll": math.radians(event.roll_deg), f"{self.name}.pitch": math.radians(event.pitch_deg),
                  f"{self.name}.yaw": math.radians(event.yaw_deg)}
        raw = {"t_ns": t, "kind": "angles", "a": [event.yaw_deg, event.pitch_deg, event.roll_deg], "m": [], "g": []}
        return DeviceSample(t, None, values, raw)

    def close(self) -> None:
        """Streaming off, port released (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.transport.write(firmware.encode_command(firmware.SetStreaming(False)))
        except DeviceError:
            pass
        self.transport.close()


def from_rig(rig: Any, name: str, transport: Transport, clock_ns: Callable[[], int]) -> RazorDevice:
    """The Razor ``name`` of ``rig`` over ``transport``."""
    config = rig.devices[name]
    rate = sample_rate_hz(rig, name)
    stale_s = stale_limit_s(rate, rig.rate_hz, config.timeout_ms, config.stale_ms)
    return RazorDevice(name, transport, config.settings, rate_hz=rate, stale_s=stale_s, clock_ns=clock_ns, specs=exports(rig, name))
