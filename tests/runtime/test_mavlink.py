"""MAVLink FC: golden frames, codec round trips and fuzz, the device against its emulator, UDP, and mavsdk as a peer."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from drivers.mavlink_fc import codec
from drivers.mavlink_fc.device import from_rig as device_from_rig
from drivers.mavlink_fc.device import link_streams
from drivers.mavlink_fc.emulator import OUTPUT_TIMEOUT_S
from drivers.mavlink_fc.emulator import from_rig as emulator_from_rig
from drivers.sim_world import SimWorld
from drivers.transport import LoopbackLink, SerialTransport, wait_readable
from drivers.udp import UdpTransport
from plants.rotations import quat_to_matrix
from rig import config, logread
from rig.clock import VirtualClock, WallClock
from rig.errors import ConfigError, DeviceError
from tests.conftest import ROOT, fuzz_examples, run_cli_json, stall_tolerant

RIG = ROOT / "rigs" / "gimbal-quad-mavlink.toml"
QUIET = [f"devices.imu.model.{k}=0.0" for k in ("gyro_noise_density", "gyro_bias_walk", "accel_noise_density", "accel_bias_walk",
                                                 "mag_noise", "vibration_gyro", "vibration_accel")]
# yaw, roll, pitch joints (zxy): a tilted vehicle, still because its CoM is on the pivot (neutral equilibrium)
TILT = ["plant.initial_angles_rad=[0.3, 0.2, -0.1]", "plant.com_offset_m=[0.0, 0.0, 0.0]"]
FC, GCS = (1, 1), (255, codec.GCS_COMPONENT_ID)


# -- codec ------------------------------------------------------------------------------


def test_crc_checks_are_on() -> None:
    assert "MAV_IGNORE_CRC" not in os.environ
    assert not mavlink.MAVLINK_IGNORE_CRC


def _frame_by_hand(msgid: int, seq: int, source: tuple[int, int], payload: bytes, crc_extra: int) -> bytes:
    """A MAVLink 2 frame built from the spec: header, payload without trailing zeros, X.25 CRC over header+payload+extra."""
    payload = payload.rstrip(b"\0") or payload[:1]
    body = struct.pack("<BBBBBB", len(payload), 0, 0, seq, *source) + msgid.to_bytes(3, "little") + payload
    crc = mavlink.x25crc(body + bytes([crc_extra])).crc
    return b"\xfd" + body + struct.pack("<H", crc)


def test_golden_heartbeat_and_highres_imu_frames() -> None:
    fc = codec.MavlinkCodec(*FC)
    fc.mav.seq = 42
    heartbeat = fc.encode(codec.fc_heartbeat())
    assert mavlink.MAVLink_heartbeat_message.crc_extra == 50  # MAVLink common.xml HEARTBEAT
    # custom_mode u32, type, autopilot, base_mode, system_status, mavlink_version
    expected = _frame_by_hand(0, 42, FC, struct.pack("<IBBBBB", 0, 2, 0, 1, 4, 3), 50)
    assert heartbeat == expected == bytes.fromhex("fd0900002a010100000000000000020001040 3c9d9".replace(" ", ""))
    assert fc.mav.seq == 43

    imu = fc.encode(codec.highres_imu(1_234_567, (0.5, -0.25, -9.75), (0.01, 0.02, -0.03), (0.2, 0.0, 0.4)))
    assert mavlink.MAVLink_highres_imu_message.crc_extra == 93
    fields = struct.pack("<Q13fHB", 1_234_567, 0.5, -0.25, -9.75, 0.01, 0.02, -0.03, 0.2, 0.0, 0.4, 0, 0, 0, 0, 0x1FF, 0)
    assert imu == _frame_by_hand(105, 43, FC, fields, 93)


def _decode(data: bytes, source: tuple[int, int] = GCS, key: bytes | None = None) -> tuple[list, codec.LinkStats]:
    peer = codec.MavlinkCodec(*source, key)
    peer.receive_data(data)
    return peer.events(), peer.stats


def test_round_trips_of_every_message_of_the_link() -> None:
    host, fc = codec.MavlinkCodec(*GCS), codec.MavlinkCodec(*FC)
    out = [codec.gcs_heartbeat(), codec.set_message_interval(FC, 105, 10_000, 3),
           codec.actuator_controls(FC, 99, [-1.0, 0.5, 1.0, 0.0])]
    back = [codec.fc_heartbeat(), codec.command_ack(511, mavlink.MAV_RESULT_ACCEPTED, GCS),
            codec.highres_imu(5, (1, 2, 3), (4, 5, 6), (7, 8, 9)), codec.attitude_quaternion(7, (1, 0, 0, 0), (0.1, 0.2, 0.3))]
    for sender, messages, source in ((host, out, GCS), (fc, back, FC)):
        events, stats = _decode(b"".join(sender.encode(m) for m in messages), source=(9, 9))
        assert [e.get_type() for e in events] == [m.get_type() for m in messages]
        for sent, got in zip(messages, events):
            assert (got.get_srcSystem(), got.get_srcComponent()) == source
            for name in sent.get_fieldnames():
                assert getattr(got, name) == pytest.approx(getattr(sent, name), rel=1e-6)
        assert stats.frames == len(messages) and stats.parse_errors == stats.dropped == 0


def test_pulse_widths_map_onto_the_pass_through_range() -> None:
    assert [codec.us_to_control(us) for us in (1000, 1250, 1500, 2000, 900, 2500, math.nan)] == [-1, -0.5, 0, 1, -1, 1, -1]
    assert [codec.control_to_us(c) for c in (-1, 0, 0.5, 1, 3, math.nan)] == [1000, 1500, 1750, 2000, 2000, 1000]


def test_bad_bytes_are_counted_never_raised() -> None:
    fc = codec.MavlinkCodec(*FC)
    frames = [fc.encode(codec.fc_heartbeat()) for _ in range(6)]
    corrupt = bytearray(frames[1])
    corrupt[12] ^= 0x01
    stream = b"junk" + frames[0] + bytes(corrupt) + frames[2] + frames[4] + frames[3] + frames[5]
    events, stats = _decode(stream)
    assert [type(e) for e in events] == [mavlink.MAVLink_heartbeat_message, codec.ParseError] + [mavlink.MAVLink_heartbeat_message] * 4
    assert events[1].kind == "crc" and stats.crc_errors == 1 and stats.parse_errors == 1
    assert stats.skipped_bytes == 4 + len(corrupt)
    # seq 0, (1 corrupt), 2, 4, 3, 5: 1 → 2 skips one, 2 → 4 one, 4 → 3 back, 3 → 5 one
    assert stats.dropped == 3 and stats.out_of_order == 1


def test_a_truncated_frame_costs_only_itself_not_the_frames_after_it() -> None:
    """pymavlink takes a frame's claimed length from the stream, so a frame cut short swallows the start of the next,
    fails its CRC, and the next frame was lost with it (and its tail counted as junk). Every cut of every frame of the
    link is tried; the frames after the cut one must all arrive, in order, and each byte be counted once."""
    fc = codec.MavlinkCodec(*FC)
    messages = [codec.fc_heartbeat(), codec.highres_imu(1, (0, 0, -9.8), (0.1, 0, 0), (0.2, 0, 0.4)),
                codec.attitude_quaternion(2, (1, 0, 0, 0), (0, 0, 0)), codec.command_ack(511, 0, GCS)]
    for victim in messages:
        cut_frame = fc.encode(victim)
        for keep in range(1, len(cut_frame)):
            after = [fc.encode(m) for m in messages]
            events, stats = _decode(cut_frame[:keep] + b"".join(after) + bytes(300))
            arrived = [bytes(e.get_msgbuf()) for e in events if not isinstance(e, (codec.ParseError, mavlink.MAVLink_unknown))]
            assert arrived == after, (victim.get_type(), keep)
            # the cut frame is a bad frame, or stray bytes naming an id outside the dialect (no CRC to check)
            assert stats.parse_errors + stats.unknown_messages >= 1, (victim.get_type(), keep)
            # each byte counted once: the cut frame's bytes and the padding are skipped, the rest are frames
            assert stats.skipped_bytes == keep + 300, (victim.get_type(), keep)


def _event_key(event) -> tuple:
    if isinstance(event, codec.ParseError):
        return ("error", event.kind, event.n_bytes)
    return (event.get_type(), bytes(event.get_msgbuf()))


def _valid_stream() -> st.SearchStrategy[bytes]:
    fc = codec.MavlinkCodec(*FC)
    frames = [fc.encode(m) for m in (codec.fc_heartbeat(), codec.highres_imu(1, (0, 0, -9.8), (0, 0, 0), (0.2, 0, 0.4)),
                                     codec.attitude_quaternion(2, (1, 0, 0, 0), (0, 0, 0)), codec.command_ack(511, 0, GCS))]
    return st.lists(st.one_of(st.sampled_from(frames), st.binary(max_size=12)), max_size=12).map(b"".join)


@settings(max_examples=fuzz_examples(150), deadline=None)
@given(data=st.one_of(st.binary(max_size=400), _valid_stream()), cuts=st.lists(st.integers(0, 400), max_size=8))
def test_any_bytes_give_messages_or_counted_errors_whatever_the_chunking(data: bytes, cuts: list[int]) -> None:
    whole, stats_whole = _decode(data)
    assert all(isinstance(e, (mavlink.MAVLink_message, codec.ParseError)) for e in whole)
    chunked = codec.MavlinkCodec(*GCS)
    edges = [0, *sorted(c for c in cuts if c <= len(data)), len(data)]
    events = []
    for a, b in zip(edges, edges[1:]):
        chunked.receive_data(data[a:b])
        events += chunked.events()
    assert [_event_key(e) for e in events] == [_event_key(e) for e in whole]
    assert chunked.stats == stats_whole
    byte_at_a_time = codec.MavlinkCodec(*GCS)
    for i in range(len(data)):
        byte_at_a_time.receive_data(data[i : i + 1])
    assert [_event_key(e) for e in byte_at_a_time.events()] == [_event_key(e) for e in whole]


def test_signing_key_file_must_be_private_and_signed_links_refuse_unsigned_frames(tmp_path) -> None:
    key_file = tmp_path / "fc.key"
    key_file.write_text(bytes(range(32)).hex() + "\n")
    key_file.chmod(0o644)
    with pytest.raises(ValueError, match="mode 0644: only its owner"):
        codec.load_signing_key(key_file)
    key_file.chmod(0o600)
    key = codec.load_signing_key(key_file)
    signed = codec.MavlinkCodec(*FC, key).encode(codec.fc_heartbeat())
    assert signed[2] & mavlink.MAVLINK_IFLAG_SIGNED
    events, stats = _decode(signed, key=key)
    assert events[0].get_type() == "HEARTBEAT" and stats.signature_errors == 0
    events, stats = _decode(codec.MavlinkCodec(*FC).encode(codec.fc_heartbeat()), key=key)
    assert isinstance(events[0], codec.ParseError) and events[0].kind == "signature" and stats.signature_errors == 1
    clock, _, emulator, device = fc_pair([f"devices.imu.signing_key_file='{key_file}'"])
    device.open()
    run_for(clock, device, 0.2, {"motor1": 1300.0})
    assert emulator.outputs_us[0] == pytest.approx(1300.0) and emulator.codec.stats.signature_errors == 0
    assert device.health.samples > 0 and device.health.extra["signature_errors"] == 0
    key_file.chmod(0o640)
    with pytest.raises(ConfigError, match="signing_key_file: .*only its owner"):
        fc_pair([f"devices.imu.signing_key_file='{key_file}'"])


# -- device against the emulator, lockstep ------------------------------------------------


class Muted:
    """An emulator whose output is lost from ``after_s`` on (an FC that hangs or a cut cable); ``wire`` (if given) gets
    every chunk that crossed the link, as (time [s], sender "host" | "fc", bytes)."""

    def __init__(self, emulator, clock: VirtualClock, after_s: float, wire: list | None = None) -> None:
        self.emulator, self.clock, self.after_s, self.wire = emulator, clock, after_s, wire

    def _gate(self, sender: str, data: bytes) -> bytes:
        data = b"" if self.clock.now_s() >= self.after_s else data
        if data and self.wire is not None:
            self.wire.append((self.clock.now_s(), sender, data))
        return data

    def feed(self, data: bytes) -> bytes:
        self._gate("host", data)
        return self._gate("fc", self.emulator.feed(data))

    def next_event_s(self) -> float | None:
        return self.emulator.next_event_s()

    def emit(self) -> bytes:
        return self._gate("fc", self.emulator.emit())


def fc_pair(extra: list[str] = (), mute_after_s: float | None = None, wire: list | None = None):
    cfg, _ = config.load(RIG, QUIET + TILT + list(extra))
    clock = VirtualClock()
    world = SimWorld.from_spec(cfg.plant, 0.001)
    emulator = emulator_from_rig(cfg, "imu", world, clock.now_s)
    tapped = mute_after_s is not None or wire is not None
    peer = Muted(emulator, clock, math.inf if mute_after_s is None else mute_after_s, wire) if tapped else emulator
    device = device_from_rig(cfg, "imu", LoopbackLink(peer, clock), clock.now_ns)
    return clock, world, emulator, device


def run_for(clock, device, seconds: float, commands: dict[str, float] | None = None, tick_s: float = 0.002):
    samples = []
    start = clock.now_ns()
    for k in range(1, round(seconds / tick_s) + 1):
        clock.sleep_until_ns(start + round(k * tick_s * 1e9))
        device.begin_cycle()
        samples += device.poll()
        if commands is not None:
            device.write(commands)
    return samples


@pytest.mark.parametrize(("imu_hz", "attitude_hz"), [(100.0, 50.0), (250.0, 20.0)])
def test_requested_rates_are_what_arrives(imu_hz: float, attitude_hz: float) -> None:
    clock, _, emulator, device = fc_pair([f"devices.imu.imu_rate_hz={imu_hz}", f"devices.imu.attitude_rate_hz={attitude_hz}"])
    device.open()
    assert emulator.intervals == {105: pytest.approx(1 / imu_hz), 31: pytest.approx(1 / attitude_hz)}
    samples = run_for(clock, device, 2.0)
    window = [s for s in samples if 0.5e9 <= s.t_rx_ns < 1.5e9]
    assert sum("imu.gyro_x" in s.values for s in window) == pytest.approx(imu_hz, abs=1)
    assert sum("imu.q_w" in s.values for s in window) == pytest.approx(attitude_hz, abs=1)
    assert all(set(s.values) in ({f"imu.{q}_{a}" for q in ("gyro", "accel", "mag") for a in "xyz"},
                                 {f"imu.q_{c}" for c in "wxyz"}) for s in samples)
    health = device.health
    assert health.parse_errors == health.crc_errors == health.extra["dropped"] == health.out_of_order == 0
    assert health.extra["heartbeats"] >= 3 and device.awaiting() is False


def test_samples_are_what_poll_delivered_not_what_the_handshake_read() -> None:
    """An FC streams its default telemetry from power-up (the emulator's 50 + 50 Hz, as PX4 and ArduPilot do), so
    open() decodes samples while it waits for the HEARTBEAT and the ACKs; they are never delivered and do not count."""
    clock, _, emulator, device = fc_pair()
    clock.sleep_until_ns(500_000_000)  # the host opens the port 0.5 s after the FC booted: that stream is waiting
    streamed = emulator.sent[codec.MSG_HIGHRES_IMU] + emulator.sent[codec.MSG_ATTITUDE_QUATERNION]
    assert streamed > 40  # what open() will read
    device.open()
    delivered = run_for(clock, device, 1.0)
    imu = sum(s.raw["msgid"] == codec.MSG_HIGHRES_IMU for s in delivered)
    health = device.health
    assert health.samples == len(delivered) and imu == pytest.approx(100, abs=1)  # 1 s at the requested 100 Hz
    assert health.extra["imu_samples"] == imu and health.extra["attitude_samples"] == len(delivered) - imu


def test_imu_and_attitude_are_the_plant_truth_in_si() -> None:
    clock, world, _, device = fc_pair()
    device.open()
    samples = run_for(clock, device, 0.5)
    R = world.plant.attitude(world.state(clock.now_s()))  # still: the same at every sample time
    imu = next(s for s in reversed(samples) if "imu.accel_x" in s.values).values
    accel = np.array([imu[f"imu.accel_{a}"] for a in "xyz"])
    assert accel == pytest.approx(R.T @ np.array([0.0, 0.0, -9.81]), abs=1e-5)  # specific force, float32 on the wire
    assert [imu[f"imu.gyro_{a}"] for a in "xyz"] == pytest.approx([0.0] * 3, abs=1e-9)
    assert [imu[f"imu.mag_{a}"] for a in "xyz"] == pytest.approx(R.T @ np.array([0.27, 0.0, 0.42]), abs=1e-6)  # model field [gauss]
    q = next(s for s in reversed(samples) if "imu.q_w" in s.values).values
    assert quat_to_matrix(np.array([q[f"imu.q_{c}"] for c in "wxyz"])) == pytest.approx(R, abs=1e-6)


def test_gyro_follows_the_moving_plant() -> None:
    clock, world, _, device = fc_pair(["plant.com_offset_m=[0.0, 0.0, 0.02]"])  # pendular: swings back from the tilt
    device.open()
    truth = {0: world.plant.body_rates(world.state(0.0))}
    samples = []
    for k in range(1, 501):
        clock.sleep_until_ns(k * 2_000_000)
        truth[2 * k] = world.plant.body_rates(world.state(clock.now_s()))
        device.begin_cycle()
        samples += device.poll()
    gyro = [(s.t_device_ns // 1_000_000, np.array([s.values[f"imu.gyro_{a}"] for a in "xyz"])) for s in samples if "imu.gyro_x" in s.values]
    assert max(np.abs(g).max() for _, g in gyro) > 0.1  # it moves
    for t_ms, g in gyro:
        assert g == pytest.approx(truth[t_ms], abs=1e-5)


def test_commands_reach_the_plant_and_stop_after_the_output_timeout() -> None:
    clock, world, emulator, device = fc_pair()
    device.open()
    run_for(clock, device, 0.5, {"motor1": 1600.0, "motor2": 1700.0, "motor3": 1800.0, "motor4": 1900.0})
    assert emulator.outputs_us == pytest.approx([1600.0, 1700.0, 1800.0, 1900.0], abs=1e-3)  # float32 controls
    speeds = world.plant.rotor_speeds(world.state(clock.now_s()))
    assert np.all(speeds > 100.0) and np.all(np.diff(speeds) > 0)
    assert device.health.commands == 250
    run_for(clock, device, OUTPUT_TIMEOUT_S + 0.01)  # no writes
    assert emulator.outputs_us == [1000.0] * 4 and emulator.output_timeouts == 1
    device.close()
    assert emulator.outputs_us == [1000.0] * 4


def test_close_drives_the_motors_to_stop() -> None:
    clock, _, emulator, device = fc_pair()
    device.open()
    run_for(clock, device, 0.1, {"motor1": 1500.0})
    assert emulator.outputs_us == [1500.0, 1000.0, 1000.0, 1000.0]
    device.close()
    device.close()
    assert emulator.outputs_us == [1000.0] * 4 and emulator.output_timeouts == 0


def test_heartbeat_loss_is_counted_and_visible() -> None:
    clock, _, _, device = fc_pair(mute_after_s=1.5)
    device.open()
    run_for(clock, device, 3.5)
    assert device.health.extra["heartbeat_losses"] == 0  # heartbeats at 0 and 1 s; lost after 3 s of silence: at 4 s
    assert device.events.drain() == []
    run_for(clock, device, 1.0)
    assert device.health.extra["heartbeat_losses"] == 1 and device.health.extra["heartbeat_lost"] == 1
    run_for(clock, device, 3.0)
    assert device.health.extra["heartbeat_losses"] == 1  # one loss, not one per cycle
    events = device.events.drain()  # the session logs these on /events
    assert [(e.level, e.kind) for e in events] == [("warning", "heartbeat_lost")] and "3.0 s" in events[0].message


def test_open_names_the_device_when_the_fc_is_silent() -> None:
    _, _, _, device = fc_pair(["devices.imu.open_timeout_ms=100"], mute_after_s=0.0)
    with pytest.raises(DeviceError, match=r"^imu: no HEARTBEAT from MAVLink system 1 component 1 within 0.1 s"):
        device.open()


def test_a_reopen_waits_for_a_heartbeat_of_now_not_one_from_before() -> None:
    """The session repeats open() when the port comes back (a replug; a USB-powered FC is then booting): the heartbeat
    of before the unplug proved nothing, and the silent FC was asked for its streams, failing as a missing ACK."""
    clock, _, _, device = fc_pair(["devices.imu.open_timeout_ms=100"], mute_after_s=1.0)
    device.open()
    run_for(clock, device, 1.5)
    with pytest.raises(DeviceError, match=r"^imu: no HEARTBEAT from MAVLink system 1 component 1 within 0.1 s"):
        device.open()


def test_rig_file_rules() -> None:
    with pytest.raises(ConfigError, match=r"devices\.imu\.rate_hz: a MAVLink FC takes imu_rate_hz"):
        config.load(RIG, ["devices.imu.rate_hz=100.0"])
    with pytest.raises(ConfigError, match=r"devices\.imu\.gcs_system_id: must differ"):
        config.load(RIG, ["devices.imu.gcs_system_id=1"])
    cfg, _ = config.load(RIG)
    specs = {s.name: s for s in cfg.device_exports("imu")}
    assert [n for n in specs if n.startswith("motor")] == ["motor1", "motor2", "motor3", "motor4"]
    assert specs["motor1"].unit == "us" and specs["motor1"].safe == 1000.0 and specs["imu.q_w"].group == "imu.q"
    assert specs["imu.accel_z"].unit == "m/s2" and specs["imu.mag_x"].unit == "gauss" and specs["imu.gyro_y"].unit == "rad/s"


def test_streams_its_serial_link_cannot_carry_are_refused_by_key() -> None:
    """Each way, a serial line carries baud / 10 bytes/s (8N1). The FC sends 74-byte HIGHRES_IMU, 44-byte
    ATTITUDE_QUATERNION and 21-byte HEARTBEAT frames, the host a 55-byte SET_ACTUATOR_CONTROL_TARGET each cycle
    (the emulated wire has them: next test). The shipped 921600 baud carries 100 + 50 Hz and 500 Hz."""
    config.load(RIG)
    # 57600 baud, 5760 bytes/s: beside 50 Hz of attitude and the heartbeat, (5760 − 2200 − 21) / 74 = 47.82 Hz of HIGHRES_IMU
    with pytest.raises(ConfigError, match=r": devices\.imu\.imu_rate_hz: 100 Hz × 74-byte HIGHRES_IMU frames \+ 50 Hz × 44-byte "
                                          r"ATTITUDE_QUATERNION frames \+ 1 Hz × 21-byte HEARTBEAT frames need 96210 bit/s, more than "
                                          r"the serial link's 57600 baud: at most 47\.82 Hz \(10 bits per byte, 8N1\)$") as refused:
        config.load(RIG, ["devices.imu.baud=57600"])
    assert "\n" not in str(refused.value)
    config.load(RIG, ["devices.imu.baud=57600", "devices.imu.imu_rate_hz=47.8", "rate_hz=100.0"])  # (the commands: below)
    with pytest.raises(ConfigError, match=r"imu_rate_hz: 47\.9 Hz × 74-byte"):
        config.load(RIG, ["devices.imu.baud=57600", "devices.imu.imu_rate_hz=47.9"])
    # the stream with the larger share is named: (5760 − 20 × 74 − 21) / 44 = 96.8 Hz of attitude
    with pytest.raises(ConfigError, match=r": devices\.imu\.attitude_rate_hz: .* at most 96\.8 Hz"):
        config.load(RIG, ["devices.imu.baud=57600", "devices.imu.imu_rate_hz=20.0", "devices.imu.attitude_rate_hz=200.0"])
    # signed, every frame carries 13 bytes more: (5760 − 50 × 57 − 34) / 87 = 33.06 Hz
    with pytest.raises(ConfigError, match=r"imu_rate_hz: 100 Hz × 87-byte HIGHRES_IMU frames \+ 50 Hz × 57-byte .* at most 33\.06 Hz"):
        config.load(RIG, ["devices.imu.baud=57600", "devices.imu.signing_key_file='fc.key'"])
    # host → FC at 115200 baud (11520 bytes/s): the loop's commands fit (11520 − 21) / 55 = 209.1 Hz; without motors none
    with pytest.raises(ConfigError, match=r": rate_hz: 500 Hz × 55-byte SET_ACTUATOR_CONTROL_TARGET frames \+ 1 Hz × 21-byte "
                                          r"HEARTBEAT frames need 275210 bit/s, more than the serial link's 115200 baud: at most 209\.1 Hz"):
        config.load(RIG, ["devices.imu.baud=115200"])
    config.load(RIG, ["devices.imu.baud=115200", "rate_hz=200.0"])
    # UDP has no baud to fill
    config.load(RIG, ["devices.imu.transport='udp'", "devices.imu.port='udpin:127.0.0.1:14550'", "devices.imu.baud=9600"])


def test_the_link_check_counts_the_frames_the_fc_and_the_host_put_on_the_wire() -> None:
    wire: list = []
    clock, _, _, device = fc_pair(["plant.com_offset_m=[0.0, 0.0, 0.02]"], wire=wire)  # pendular: it swings, rates are live
    device.open()
    run_for(clock, device, 2.0, {"motor1": 1100.0})
    cfg, _ = config.load(RIG)
    for sender, streams in zip(("fc", "host"), link_streams(cfg, "imu")):
        peer = codec.MavlinkCodec(9, 9)
        frames: dict[str, list[int]] = {}
        for t, who, data in wire:
            peer.receive_data(data)
            for message in peer.events():
                if who == sender and 0.5 <= t < 1.5:  # one second of steady traffic, after the handshake
                    frames.setdefault(message.get_type(), []).append(len(message.get_msgbuf()))
        assert {f"{kind} frames": set(sizes) for kind, sizes in frames.items()} == {s.frame: {s.frame_bytes} for s in streams}
        assert {f"{kind} frames": len(sizes) for kind, sizes in frames.items()} == {s.frame: pytest.approx(s.rate_hz, abs=1)
                                                                                    for s in streams}


@pytest.mark.parametrize("backend", ["lockstep", "emulated"])
def test_hold_runs_on_the_fc(capsys, tmp_path, backend) -> None:
    tolerant = stall_tolerant(RIG) if backend == "emulated" else []
    result = run_cli_json(capsys, "run", "hold", "--rig", RIG, "--backend", backend, "--set", "experiment.duration_s=3",
                          *tolerant, "--out", tmp_path / "hold.mcap")
    assert result["stop_reason"] == "completed"
    fc = result["device_stats"]["imu"]
    assert fc["parse_errors"] == fc["crc_errors"] == fc["out_of_order"] == fc["extra"]["dropped"] == 0
    assert fc["extra"]["imu_samples"] > 290 and fc["commands"] == result["cycles"] + 1  # and the loop's end: the safe values
    assert fc["samples"] == len(logread.read(tmp_path / "hold.mcap").channel("/devices/imu/sample").times_ns())  # what it logged
    if backend == "lockstep":  # exact receive times, 100-Hz samples sent at 100 Hz: time_usec alone, to the µs
        assert fc["clock"]["jitter_us"] < 1.0 and fc["clock"]["samples"] == fc["extra"]["imu_samples"]


def test_the_fcs_clock_is_fitted_on_time_usec_alone(capsys, tmp_path) -> None:
    """ATTITUDE_QUATERNION's whole-ms stamp of an estimate of another age went into the same fit: 30-Hz IMU and 50-Hz
    attitude streams gave a jitter of 3 158 µs in lockstep, where the IMU stream alone varies by its samples' age on
    their 100-Hz grid (~545 µs)."""
    result = run_cli_json(capsys, "run", "hold", "--rig", RIG, "--set", "experiment.duration_s=3", "--set", "devices.imu.imu_rate_hz=30",
                          "--set", "devices.imu.attitude_rate_hz=50", "--set", "devices.imu.stale_ms=200", "--out", tmp_path / "hold.mcap")
    fc = result["device_stats"]["imu"]
    assert fc["clock"]["samples"] == fc["extra"]["imu_samples"] and fc["extra"]["attitude_samples"] > 140
    assert 300 < fc["clock"]["jitter_us"] < 800


def test_an_fc_uptime_past_the_uint32_of_time_boot_ms_unwraps_on_the_host() -> None:
    """time_boot_ms wraps after 49.7 days: the emulator raised struct.error, and the host read the attitude's device
    time 4.29e6 s back (with time_usec on, each stream alternation a clock jump)."""
    clock, _, emulator, device = fc_pair()
    emulator.stamp_offset_s = 2**32 / 1e3 - 0.5  # the FC's uptime: 0.5 s before the wrap
    device.open()
    samples = run_for(clock, device, 1.5)
    attitude = [s.t_device_ns for s in samples if s.raw["msgid"] == codec.MSG_ATTITUDE_QUATERNION]
    usec = [s.t_device_ns for s in samples if s.raw["msgid"] == codec.MSG_HIGHRES_IMU]
    assert len(attitude) > 60 and attitude[0] < 2**32 * 1_000_000 < attitude[-1]  # through the wrap
    assert all(0 < b - a < 50_000_000 for a, b in zip(attitude, attitude[1:]))
    assert abs(attitude[-1] - usec[-1]) < 50_000_000 and not any(s.clock for s in samples if s.raw["msgid"] == codec.MSG_ATTITUDE_QUATERNION)


# -- UDP ------------------------------------------------------------------------------------
UDP = ["--set", "devices.imu.transport=udp", "--set", "devices.imu.port=udpin:127.0.0.1:14550"]


def test_hold_runs_on_the_fc_over_udp_against_the_emulated_fc(capsys, tmp_path) -> None:
    result = run_cli_json(capsys, "run", "hold", "--rig", RIG, "--backend", "emulated", "--set", "experiment.duration_s=2",
                          *stall_tolerant(RIG), *UDP, "--out", tmp_path / "hold.mcap")
    assert result["stop_reason"] == "completed"
    fc = result["device_stats"]["imu"]
    assert fc["parse_errors"] == fc["crc_errors"] == fc["extra"]["dropped"] == fc["extra"]["heartbeat_losses"] == 0
    # 100 Hz for 2 s: ~200, fewer only when the emulator process is starved on this shared host (none lost: dropped 0)
    assert fc["extra"]["imu_samples"] > 160 and fc["commands"] == result["cycles"] + 1


@contextlib.contextmanager
def rig_emulate(*args: str) -> Iterator[dict]:
    """``rig emulate --rig RIG ARGS --json`` in its own process: the FC's entry of the address table, while it serves."""
    process = subprocess.Popen([sys.executable, "-m", "rig.cli", "emulate", "--rig", str(RIG), *args, "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        yield json.loads(process.stdout.readline())["devices"]["imu"]
    finally:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()


def test_a_host_that_connects_late_to_rig_emulate_reads_telemetry_of_now() -> None:
    """The emulated FC streams 50 + 50 Hz (~5.9 kB/s) from its start, and nobody reads its pty for 6 s: more than the
    ~22 kB its kernel buffers hold. Then a host opens the port (pyserial discards the tty's input queue, which a
    closed real port never filled): its first HIGHRES_IMU is stamped about now, and 0.5 s bring no burst of old ones."""
    with rig_emulate() as entry:
        started = time.monotonic()  # the world clock started before the address table was printed: its time is later
        time.sleep(6.0)
        host = codec.MavlinkCodec(*GCS)
        stamps = []
        with SerialTransport(entry["address"]) as link:
            opened_s = time.monotonic() - started
            deadline = time.monotonic() + 0.5
            while time.monotonic() < deadline:
                host.receive_data(link.read(0.05))
                stamps += [m.time_usec * 1e-6 for m in host.events() if not isinstance(m, codec.ParseError)
                           and m.get_msgId() == codec.MSG_HIGHRES_IMU]
    assert stamps and stamps[0] > opened_s - 0.2, (opened_s, stamps[:3])  # the model's 30-ms delay, a 20-ms period, slack
    assert len(stamps) == pytest.approx(25, abs=3) and host.stats.parse_errors == host.stats.skipped_bytes == 0


def test_pymavlink_by_hand_reads_the_heartbeat_and_imu_of_rig_emulate_over_udp() -> None:
    with rig_emulate(*UDP) as entry:
        assert entry["transport"] == "udp" and entry["address"].startswith("udpout:127.0.0.1:")
        link = mavutil.mavlink_connection(entry["address"], source_system=255, dialect="common")
        deadline = time.monotonic() + 10.0
        heartbeat = None
        while heartbeat is None and time.monotonic() < deadline:
            link.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            heartbeat = link.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        assert heartbeat is not None and heartbeat.get_srcSystem() == 1 and heartbeat.type == mavlink.MAV_TYPE_QUADROTOR
        link.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, codec.MSG_HIGHRES_IMU, 20_000, 0, 0, 0, 0, 0)
        imu = link.recv_match(type="HIGHRES_IMU", blocking=True, timeout=5.0)
        assert imu is not None and imu.zacc == pytest.approx(-9.81, abs=0.5)  # at rest, level: the accelerometer reads −g
        link.close()




def test_udp_transport_pairs_udpin_and_udpout_on_localhost() -> None:
    with UdpTransport("udpin:127.0.0.1:0") as server:
        port = server.local_address[1]
        server.write(b"nobody yet")
        assert server.dropped_write_datagrams == 1
        with UdpTransport(f"udpout:127.0.0.1:{port}") as client:
            assert client.local_address[0] == "127.0.0.1"
            client.write(b"ping")
            client.write(b"!")
            assert server.read(1.0) + server.read(0.05) == b"ping!"
            server.write(b"pong")
            assert client.read(1.0) == b"pong"
            assert client.read(0) == b""
    with pytest.raises(DeviceError, match="bad UDP address 'udp:1.2.3.4:5'"):
        UdpTransport("udp:1.2.3.4:5")


@contextlib.contextmanager
def fc_over_udp() -> Iterator[tuple[Any, UdpTransport, Any, Callable[[], None]]]:
    """The FC device on ``udpin`` and its emulator behind a ``udpout`` socket to it, on the wall clock:
    (emulator, the device's transport, the device, ``serve`` — which starts the emulator, so the FC talks)."""
    cfg, _ = config.load(RIG, ["devices.imu.transport='udp'", "devices.imu.port='udpin:127.0.0.1:0'"])
    clock = WallClock()
    world = SimWorld.from_spec(cfg.plant, 0.001)
    emulator = emulator_from_rig(cfg, "imu", world, clock.now_s)
    host = UdpTransport(cfg.devices["imu"].port)
    device = device_from_rig(cfg, "imu", host, clock.now_ns)
    fc_link = UdpTransport(f"udpout:127.0.0.1:{host.local_address[1]}")
    stop = threading.Event()
    thread = threading.Thread(target=_serve, args=(emulator, fc_link, clock.now_s, stop), daemon=True)
    try:
        yield emulator, host, device, thread.start
    finally:
        device.close()
        stop.set()
        if thread.is_alive():
            thread.join(timeout=5)
        fc_link.close()


def _exchange_for(device, host: UdpTransport, seconds: float) -> list:
    """Cycles of a 200-Hz-ish loop for ``seconds`` [s] of wall time (motor1 at 1200 µs); the samples."""
    samples = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        wait_readable([host], 0.005)
        device.begin_cycle()
        samples += device.poll()
        device.write({"motor1": 1200.0})
    return samples


def test_device_talks_to_the_emulator_over_udp_on_the_wall_clock() -> None:
    with fc_over_udp() as (emulator, host, device, serve):
        serve()
        device.open()  # the FC speaks first (udpin learns its address from the heartbeat)
        samples = _exchange_for(device, host, 0.5)
        assert sum("imu.gyro_x" in s.values for s in samples) >= 30  # 100 Hz, after the model's 30-ms delay
        assert emulator.outputs_us[0] == pytest.approx(1200.0, abs=1e-3) and device.health.parse_errors == 0


def test_the_datagrams_written_before_the_fc_spoke_over_udp_are_counted_in_its_health() -> None:
    """On ``udpin`` the host learns where to send from the FC's first datagram: two motor commands and the host
    heartbeat of the first cycle, written before, are dropped — and so is the heartbeat ``open()`` sends before it
    has read anything; the device's health counts them as datagrams (none as bytes), and nothing once the FC spoke."""
    with fc_over_udp() as (_, host, device, serve):
        device.write({"motor1": 1200.0})
        device.write({"motor1": 1200.0})
        device.begin_cycle()  # the host heartbeat (1 Hz) is due
        assert (device.health.dropped_write_datagrams, device.health.dropped_write_bytes) == (3, 0)
        serve()
        device.open()
        before = device.health.dropped_write_datagrams
        assert before >= 4 and before == host.dropped_write_datagrams  # one more each 0.25-s retry the FC was not heard
        assert len(_exchange_for(device, host, 0.3)) > 0
        assert device.health.dropped_write_datagrams == before and device.health.dropped_write_bytes == 0


# -- mavsdk as the ground station ---------------------------------------------------------


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(emulator, link: UdpTransport, clock_s, stop: threading.Event) -> None:
    """The emulator behind a UDP socket on the wall clock (what a bench FC on a network does)."""
    while not stop.is_set():
        data = link.read(max(0.0, min(0.005, emulator.next_event_s() - clock_s())))
        if data and (reply := emulator.feed(data)):
            link.write(reply)
        if emulator.next_event_s() <= clock_s() and (out := emulator.emit()):
            link.write(out)


def test_mavsdk_connects_to_the_emulated_fc_and_reads_its_attitude() -> None:
    sdk_module = pytest.importorskip("mavsdk")
    from mavsdk.plugins.telemetry import Telemetry

    port = _free_udp_port()
    try:
        sdk = sdk_module.Mavsdk(sdk_module.Configuration.create_with_component_type(sdk_module.ComponentType.GROUND_STATION))
    except OSError as exc:
        pytest.skip(f"mavsdk's bundled library cannot start here: {exc}")
    result = sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
    if result != sdk_module.ConnectionResult.SUCCESS:
        sdk.destroy()
        pytest.skip(f"mavsdk cannot listen on udpin://127.0.0.1:{port}: {result}")
    cfg, _ = config.load(RIG, TILT)
    world = SimWorld.from_spec(cfg.plant, 0.001)
    t0 = time.monotonic()
    clock_s = lambda: time.monotonic() - t0  # noqa: E731
    emulator = emulator_from_rig(cfg, "imu", world, clock_s)
    link = UdpTransport(f"udpout:127.0.0.1:{port}")
    stop = threading.Event()
    thread = threading.Thread(target=_serve, args=(emulator, link, clock_s, stop), daemon=True)
    thread.start()
    try:
        system = sdk.first_autopilot(5.0)
        assert system is not None, "mavsdk saw no autopilot heartbeat within 5 s"
        assert system.is_connected() and system.get_system_id() == 1
        telemetry = Telemetry(system)
        got = threading.Event()
        quaternions = []
        telemetry.subscribe_attitude_quaternion(lambda q, _: (quaternions.append(q), got.set()))
        assert got.wait(5.0), "no ATTITUDE_QUATERNION reached mavsdk within 5 s"
        q = quaternions[-1]
        R = world.plant.attitude(world.state(clock_s()))  # still (CoM on the pivot): the attitude mavsdk must see
        assert quat_to_matrix(np.array([q.w, q.x, q.y, q.z])) == pytest.approx(R, abs=1e-4)
        telemetry.destroy()
    finally:
        stop.set()
        thread.join(timeout=5)
        sdk.destroy()
        link.close()
    assert emulator.codec.stats.parse_errors == 0
