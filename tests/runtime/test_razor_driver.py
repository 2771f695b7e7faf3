"""Razor host driver against its emulator: every output mode, SI at the driver's edge, the 30-ms model delay."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.razor import units
from drivers.razor.device import from_rig as device_from_rig
from drivers.razor.emulator import from_rig as emulator_from_rig
from drivers.sim_world import SimWorld
from drivers.transport import LoopbackLink
from rig import config, logread
from rig.clock import VirtualClock
from rig.errors import ConfigError
from tests.conftest import ROOT, run_cli_json

QUAD = ROOT / "rigs" / "gimbal-quad.toml"
QUIET = [f"devices.imu.model.{k}=0.0" for k in ("gyro_noise_density", "gyro_bias_walk", "accel_noise_density", "accel_bias_walk",
                                                 "mag_noise", "vibration_gyro", "vibration_accel")]
# yaw, roll, pitch joints (zxy): a tilted vehicle, still because its CoM is on the pivot (neutral equilibrium)
TILT = ["plant.initial_angles_rad=[0.3, 0.2, -0.1]", "plant.com_offset_m=[0.0, 0.0, 0.0]"]


def imu(output: str, encoding: str, extra: list[str] = ()):
    cfg, _ = config.load(QUAD, QUIET + TILT + [f"devices.imu.output='{output}'", f"devices.imu.encoding='{encoding}'", *extra])
    clock = VirtualClock()
    world = SimWorld.from_spec(cfg.plant, 0.001)
    emulator = emulator_from_rig(cfg, "imu", world, clock.now_s)
    device = device_from_rig(cfg, "imu", LoopbackLink(emulator, clock), clock.now_ns)
    device.open()
    return clock, world, emulator, device


def run_for(clock, device, seconds: float, tick_s: float = 0.002):
    samples = []
    for k in range(1, round(seconds / tick_s) + 1):
        clock.sleep_until_ns(round(k * tick_s * 1e9))
        samples += device.poll()
    return samples


@pytest.mark.parametrize("encoding", ["text", "binary"])
def test_calibrated_sensors_arrive_at_the_device_rate_in_si(encoding: str) -> None:
    clock, world, emulator, device = imu("sensors_calibrated", encoding)
    samples = run_for(clock, device, 1.0)
    # 100 Hz slots at 0, 10, …, 1000 ms; the first three (before the model's 30-ms delay) print nothing.
    assert len(samples) == 98 and device.health.samples == 98 and device.health.parse_errors == 0
    plant = world.plant
    R = plant.attitude(world.state(clock.now_s()))
    accel = np.array([samples[-1].values[f"imu.accel_{a}"] for a in "xyz"])
    gravity = np.array([0.0, 0.0, 9.81])  # [plant] gravity_m_s2
    resolution = 0.005 * 9.80665 / 256 if encoding == "text" else 1e-5  # 2 printed decimals of 1/256 g
    assert accel == pytest.approx(R.T @ -gravity, abs=resolution + 1e-6)
    gyro = np.array([samples[-1].values[f"imu.gyro_{a}"] for a in "xyz"])
    assert gyro == pytest.approx(np.zeros(3), abs=1e-9)  # still


def test_angles_mode_gives_the_on_board_dcm_attitude_in_radians() -> None:
    clock, world, _, device = imu("angles", "text")
    samples = run_for(clock, device, 2.0)
    last = samples[-1].values
    assert set(last) == {"imu.roll", "imu.pitch", "imu.yaw"}
    x = world.state(clock.now_s())
    # joint angles (zxy) are the ZYX Euler angles of the vehicle; the DCM filter converges on them
    assert last["imu.roll"] == pytest.approx(x[1], abs=math.radians(0.5))
    assert last["imu.pitch"] == pytest.approx(x[2], abs=math.radians(0.5))


def test_binary_sensor_frames_carry_float32_firmware_units() -> None:
    clock, _, _, device = imu("sensors_calibrated", "binary")
    sample = run_for(clock, device, 0.2)[-1]
    counts = np.array(sample.raw["a"])
    assert np.linalg.norm(counts) == pytest.approx(256 * 9.81 / 9.80665, rel=1e-4)  # gravity ≈ 256 counts per g
    assert units.accel_to_si(counts) == pytest.approx([sample.values[f"imu.accel_{a}"] for a in "xyz"])


def test_a_plant_without_attitude_cannot_feed_a_razor_or_a_flight_controller() -> None:
    from drivers.mavlink_fc.emulator import MavlinkFcEmulator

    cfg, _ = config.load(QUAD)
    fc, _ = config.load(ROOT / "rigs" / "gimbal-quad-mavlink.toml")
    helicopter, _ = config.load(ROOT / "rigs" / "helicopter.toml")
    world = SimWorld.from_spec(helicopter.plant, 0.01)
    with pytest.raises(ConfigError, match="^plant.model: the razor emulator needs a plant with an attitude .*'helicopter"):
        emulator_from_rig(cfg, "imu", world, lambda: 0.0)
    name = next(n for n, d in fc.devices.items() if d.protocol == "mavlink_fc")
    with pytest.raises(ConfigError, match="^plant.model: the mavlink_fc emulator needs a plant with an attitude"):
        MavlinkFcEmulator(world, fc.devices[name].settings, [], lambda: 0.0)


def test_model_rate_is_refused_in_favour_of_the_device_rate() -> None:
    with pytest.raises(ConfigError, match=r"devices\.imu\.model\.rate_hz: set the device's rate_hz instead"):
        config.load(QUAD, ["devices.imu.model.rate_hz=200.0"])


RAZOR_RIGS = sorted(path for path in (ROOT / "rigs").glob("*.toml")
                    if config.read_document(path)["devices"].get("imu", {}).get("protocol") == "razor")


@pytest.mark.parametrize("rig", RAZOR_RIGS, ids=lambda p: p.name)
def test_a_rate_its_serial_link_cannot_carry_is_refused_by_key(rig) -> None:
    """Binary sensor frames are 36 bytes; 57600 baud on 8N1 carries 5760 bytes/s: 160 Hz at most. The shipped rate loads."""
    shipped, _ = config.load(rig)
    assert shipped.devices["imu"].baud == 57600 and shipped.devices["imu"].rate_hz <= 160.0
    assert config.load(rig, ["devices.imu.rate_hz=160.0"])[0].devices["imu"].rate_hz == 160.0
    for rate in ("161.0", "2000.0", "20000.0"):
        with pytest.raises(ConfigError, match=r"devices\.imu\.rate_hz: .* × 36-byte sensors_calibrated binary frames needs .* "
                                              r"more than the serial link's 57600 baud: at most 160 Hz \(10 bits per byte, 8N1\)"):
            config.load(rig, [f"devices.imu.rate_hz={rate}"])
    # text "both" prints six lines of at least 18 bytes a slot: 53 Hz at most, below the rigs' 100 (codec: it cannot keep 50 Hz
    # at typical values)
    both = ["devices.imu.output='sensors_both'", "devices.imu.encoding='text'"]
    with pytest.raises(ConfigError, match=r"devices\.imu\.rate_hz: 100 Hz × 108-byte sensors_both text slots .* at most 53\.33 Hz"):
        config.load(rig, [*both, "devices.imu.rate_hz=100.0"])
    with pytest.raises(ConfigError, match=r"at most 5\.333 Hz"):
        config.load(rig, [*both, "devices.imu.baud=5760", "devices.imu.rate_hz=6.0"])
    config.load(rig, [*both, "devices.imu.rate_hz=50.0"])


def test_a_delay_off_the_slot_grid_is_printed_exactly_that_late() -> None:
    # 13.7 ms is 1.37 slots of the 100-Hz IMU: each frame leaves its slot k·10 ms exactly 13.7 ms later (not at the next slot).
    clock, _, emulator, device = imu("sensors_calibrated", "binary", ["devices.imu.model.delay_s=0.0137"])
    samples = run_for(clock, device, 0.1, tick_s=0.0001)
    arrivals_ms = np.array([s.t_rx_ns for s in samples]) / 1e6
    assert arrivals_ms == pytest.approx(13.7 + 10.0 * np.arange(len(samples)), abs=1e-6)
    assert len(samples) == 9  # slots 0 … 80 ms are due by 100 ms; the 90-ms one at 103.7 ms


def test_a_razor_reading_zero_specific_force_streams_on_and_the_hold_runs(tmp_path, capsys) -> None:
    """The emulator's on-board DCM steps on every frame: a model reading no specific force (no gravity, no noise,
    no vibration, no bias) stopped the run with a ZeroDivisionError there, even a hold on the encoders."""
    log = tmp_path / "zero-g.mcap"
    zero = [f"devices.imu.model.{k}=0.0" for k in ("gravity_m_s2", "accel_noise_density", "vibration_accel", "accel_bias_walk")]
    summary = run_cli_json(capsys, "run", "hold", "--rig", QUAD, "--backend", "lockstep", "--out", log,
                           "--set", "experiment.hold.duration_s=0.5", *sum((["--set", z] for z in zero), []))
    assert summary["stop_reason"] == "completed"
    sensors = logread.read(log).channel("/sensors")
    accel = np.column_stack([sensors.column(f"imu.accel_{a}_m_s2") for a in "xyz"])
    seen = ~np.isnan(accel).any(axis=1)
    assert seen.sum() > 0.8 * len(accel) and not accel[seen].any()  # frames kept coming, each reading zero
