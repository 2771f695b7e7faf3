"""Device emulator of the Razor 9DoF IMU: the firmware's side of the codec, fed by the plant library's IMU model.

At every sample slot (the device's ``rate_hz``) it samples the simulated
vehicle — attitude, body rates and rotor speeds from the plant's state —
through ``plants.sensors.Imu`` (noise, bias drift, motor vibration) and prints
that sample's frame exactly the model's ``delay_s`` later (the seed's 30 ms;
any delay, not rounded to the slot grid), in the output mode the host selected
(``drivers.razor.firmware.RazorFirmwareState``). In angles mode the on-board
attitude comes from a DCM filter over those samples, as the firmware's own AHRS
does. Commands are answered at once (``#SYNCH`` replies). Until the first
delayed sample is due (the first ``delay_s``) it prints nothing.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from controllers.estimators import DCMFilter
from drivers.razor import firmware, units
from drivers.razor.device import RazorSettings, sample_rate_hz
from drivers import sim_world
from drivers.sim_world import SimWorld
from plants.sensors import Imu, ImuSample

SAME_INSTANT_S = 1e-9  # events this close are one (the clocks' resolution: a slot and a print time may differ by rounding)
MAG_UNITS_PER_FIELD = 100.0  # calibrated magnetometer units per model field unit (the firmware's ±100 calibration)


class RazorEmulator:
    """The IMU: ``feed(host bytes) -> replies``; frames at ``next_event_s`` via ``emit``."""

    def __init__(self, world: SimWorld, settings: RazorSettings, rate_hz: float, clock_s: Callable[[], float]) -> None:
        sim_world.require_vehicle(world, "razor")
        self._world = world
        self._clock_s = clock_s
        self._period = 1.0 / rate_hz
        self._imu = Imu(dataclasses.replace(settings.model, rate_hz=rate_hz, delay_s=0.0))  # the delay is applied here, exactly
        self._delay_s = settings.model.delay_s
        self._due: collections.deque[tuple[float, ImuSample]] = collections.deque()  # (print time [s], sample)
        self._dcm = DCMFilter()
        self.state = firmware.RazorFirmwareState()
        self._next_slot = clock_s()
        self._euler = np.zeros(3)  # on-board DCM estimate (φ, θ, ψ) [rad]
        self.frames = 0

    def feed(self, data: bytes) -> bytes:
        """Apply host commands; return what the firmware prints at once."""
        self.state.receive_data(data)
        return self.state.data_to_send()

    def next_event_s(self) -> float | None:
        """The next 1/rate sample slot, or the next sample's print time (``delay_s`` after its slot) if earlier."""
        return min(self._next_slot, self._due[0][0]) if self._due else self._next_slot

    def emit(self) -> bytes:
        """Sample the model if a slot is due; print the frame of every sample whose delay has passed."""
        now = self.next_event_s()
        if self._next_slot <= now + SAME_INSTANT_S:
            slot = self._next_slot
            self._next_slot = slot + self._period
            sample = self._sample(slot)
            if sample is not None:
                self._due.append((slot + self._delay_s, sample))
        out = b""
        while self._due and self._due[0][0] <= now + SAME_INSTANT_S:
            out += self._frame(self._due.popleft()[1])
        return out

    def _frame(self, sample: ImuSample) -> bytes:
        """The on-board DCM steps on ``sample``; its frame if streaming (or ``#f`` was asked)."""
        self._euler = self._dcm.step((sample.gyro, sample.accel, sample.mag), self._period)
        if not self.state.output_slot():
            return b""
        self.frames += 1
        mode = self.state.mode
        if mode.format == "angles":
            roll, pitch, yaw = (math.degrees(float(a)) for a in self._euler)
            return firmware.encode_angles(yaw, pitch, roll, mode.encoding)
        accel = tuple(units.accel_from_si(sample.accel))
        gyro = tuple(units.gyro_from_si(sample.gyro))
        mag = tuple(np.asarray(sample.mag) * MAG_UNITS_PER_FIELD)
        which = "raw" if mode.format == "sensors_raw" else "calibrated"
        frame = firmware.encode_sensors(accel, mag, gyro, which, mode.encoding)
        if mode.format == "sensors_both":
            frame = firmware.encode_sensors(accel, mag, gyro, "raw", mode.encoding) + frame
        return frame

    def _sample(self, t: float) -> ImuSample | None:
        R, rates, speeds = sim_world.vehicle(self._world, t)
        return self._imu.update(t, R, rates, rotor_speeds=speeds)


def from_rig(rig: Any, name: str, world: SimWorld, clock_s: Callable[[], float]) -> RazorEmulator:
    """The emulator of Razor ``name`` of ``rig`` on ``world``."""
    return RazorEmulator(world, rig.devices[name].settings, sample_rate_hz(rig, name), clock_s)
