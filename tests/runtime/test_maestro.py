"""The Pololu Maestro: compact-protocol codec (golden bytes, ranges, parse errors, fuzz), device vs emulator, rig runs."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.maestro import codec
from drivers.maestro import device as maestro_device
from drivers.maestro.device import from_rig as device_from_rig
from drivers.maestro.emulator import from_rig as emulator_from_rig
from drivers.sim_world import SimWorld
from drivers.transport import LoopbackLink
from rig import config, logread
from rig.backends import open_backend
from rig.clock import VirtualClock
from rig.errors import ConfigError, DeviceError
from tests.conftest import ROOT, WireTap, fuzz_examples, run_cli, run_cli_json, stall_tolerant

RIG = ROOT / "rigs" / "gimbal-birotor-maestro.toml"
OFF_LEVEL = f"plant.initial_angles_rad=[{math.radians(10)}, {math.radians(10)}, {math.radians(10)}]"

# (command or reply, bytes on the wire) — Set Target and Set Speed as in Pololu's user's guide examples
GOLDEN = [
    (codec.SetTarget(0, 6000), "84 00 70 2e"),  # 1500 µs on channel 0
    (codec.SetTarget(23, codec.MAX_14BIT), "84 17 7f 7f"),
    (codec.SetTarget(5, 0), "84 05 00 00"),  # pulses off
    (codec.SetSpeed(1, 140), "87 01 0c 01"),
    (codec.SetAcceleration(2, 255), "89 02 7f 01"),
    (codec.GetPosition(3), "90 03"),
    (codec.GetMovingState(), "93"),
    (codec.GetErrors(), "a1"),
    (codec.GoHome(), "a2"),
    (codec.Position(0, 6000), "70 17"),
    (codec.Position(1, 0xFFFF), "ff ff"),
    (codec.MovingState(True), "01"),
    (codec.Errors(codec.ERROR_PROTOCOL | 1), "11 00"),
    (codec.Errors(1 << 8), "00 01"),
]
COMMANDS = [m for m, _ in GOLDEN if isinstance(m, codec.Command)]
QUERIES = {codec.Position: codec.GetPosition(0), codec.MovingState: codec.GetMovingState(), codec.Errors: codec.GetErrors()}


def decode_commands(data: bytes, n_channels: int = codec.MAX_CHANNELS) -> tuple[list, codec.DecoderStats]:
    decoder = codec.CommandDecoder(n_channels)
    decoder.receive_data(data)
    return decoder.events(), decoder.stats


# -- codec ------------------------------------------------------------------------------


@pytest.mark.parametrize("message, wire", GOLDEN, ids=[f"{type(m).__name__}-{w}" for m, w in GOLDEN])
def test_golden_bytes(message, wire) -> None:
    assert message.encode() == bytes.fromhex(wire)


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: type(c).__name__)
def test_every_command_round_trips_through_the_maestros_decoder(command) -> None:
    events, stats = decode_commands(command.encode())
    assert events == [command] and stats.decoded == 1 and stats.errors == 0


def test_replies_round_trip_matched_to_the_queries_in_order() -> None:
    decoder = codec.ReplyDecoder()
    for query in (codec.GetPosition(7), codec.GetErrors(), codec.GetMovingState(), codec.GetPosition(2)):
        decoder.expect(query)
    decoder.receive_data(bytes.fromhex("70 17 10 00 00 e8 03"))
    assert decoder.events() == [codec.Position(7, 6000), codec.Errors(0x10), codec.MovingState(False), codec.Position(2, 1000)]
    assert decoder.pending == 0 and decoder.stats.decoded == 4 and codec.Errors(0x111).names() == [
        "serial_signal_error", "serial_protocol_error", "script_program_counter_error"]


@pytest.mark.parametrize(
    "build, field",
    [
        (lambda: codec.SetTarget(24, 6000), "SetTarget.channel"),
        (lambda: codec.SetTarget(0, codec.MAX_14BIT + 1), "SetTarget.target_qus"),
        (lambda: codec.SetTarget(0, -1), "SetTarget.target_qus"),
        (lambda: codec.SetTarget(0, 6000.5), "SetTarget.target_qus"),
        (lambda: codec.SetSpeed(0, 1 << 14), "SetSpeed.speed"),
        (lambda: codec.SetAcceleration(0, 256), "SetAcceleration.acceleration"),
        (lambda: codec.GetPosition(-1), "GetPosition.channel"),
        (lambda: codec.Errors(1 << 16), "Errors.bits"),
    ],
)
def test_encoders_refuse_values_their_fields_cannot_carry(build, field) -> None:
    with pytest.raises(codec.FieldRangeError) as caught:
        build()
    assert caught.value.field == field and isinstance(caught.value, ValueError)


def test_malformed_commands_become_typed_errors_with_counters_and_decoding_resumes() -> None:
    stream = (
        "84 00 70"  # Set Target cut short by …
        " 90 01"  # … a Get Position, which still counts
        " aa 0c 04"  # Pololu-protocol header: unknown command, then two stray data bytes
        " 89 00 7f 7f"  # acceleration 16383 > 255
        " 90 1e"  # channel 30 of 24
        " 84 01 70 2e"
    )
    events, stats = decode_commands(bytes.fromhex(stream))
    kinds = [e.kind if isinstance(e, codec.ParseError) else e for e in events]
    assert kinds == ["interrupted", codec.GetPosition(1), "unknown_command", "stray_data", "stray_data", "bad_value", "bad_value",
                     codec.SetTarget(1, 6000)]
    assert (stats.interrupted, stats.unknown_command, stats.stray_data, stats.bad_value, stats.decoded, stats.errors) == (1, 1, 2, 2, 2, 6)
    events, stats = decode_commands(codec.GetPosition(6).encode(), n_channels=6)  # a Micro Maestro 6 has channels 0–5
    assert [e.kind for e in events] == ["bad_value"] and "channel 6" in events[0].detail


def test_a_truncated_command_costs_only_itself_not_the_commands_after_it() -> None:
    """A command byte has bit 7 set and data bytes do not, so a command cut short on the wire ends at the next command
    byte. Every cut of every command is followed by all the commands and padding: each must arrive, in order, fed in
    one block or byte by byte, with one ``interrupted`` error for the cut command and one ``stray_data`` per pad byte."""
    after = [c.encode() for c in COMMANDS]
    for victim in after:
        for keep in range(1, len(victim)):
            stream = victim[:keep] + b"".join(after) + bytes(30)
            events, stats = decode_commands(stream)
            assert [e.encode() for e in events if isinstance(e, codec.Command)] == after, (victim, keep)
            assert (stats.interrupted, stats.stray_data, stats.errors) == (1, 30, 31), (victim, keep)
            decoder, trickled = codec.CommandDecoder(), []
            for byte in stream:
                decoder.receive_data(bytes([byte]))
                trickled += decoder.events()
            assert trickled == events and decoder.stats == stats, (victim, keep)


def test_reply_bytes_nobody_asked_for_or_out_of_range_are_errors() -> None:
    decoder = codec.ReplyDecoder()
    decoder.receive_data(b"\x05\x06")
    assert [e.kind for e in decoder.events()] == ["unexpected", "unexpected"]
    decoder.expect(codec.GetMovingState())
    decoder.expect(codec.GetPosition(0))
    decoder.receive_data(b"\x02\x70")
    assert [e.kind for e in decoder.events()] == ["bad_value"] and decoder.pending == 1  # half a Position stays buffered
    decoder.reset()
    assert decoder.pending == 0 and decoder.stats.dropped_bytes == 1 and decoder.stats.errors == 3


def chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    return [data[a:b] for a, b in zip([0, *points], [*points, len(data)])]


@settings(max_examples=fuzz_examples(300), deadline=None)
@given(st.binary(max_size=200), st.lists(st.integers(0, 200), max_size=20), st.sampled_from([6, 12, 18, 24]))
def test_fuzz_any_host_bytes_give_commands_or_errors_whatever_the_chunking(data, cuts, n_channels) -> None:
    whole, whole_stats = decode_commands(data, n_channels)
    assert all(isinstance(e, (codec.Command, codec.ParseError)) for e in whole)
    decoder = codec.CommandDecoder(n_channels)
    pieces = []
    for piece in chunks(data, cuts):
        decoder.receive_data(piece)
        pieces += decoder.events()
    bytewise = codec.CommandDecoder(n_channels)
    one_by_one = []
    for b in data:
        bytewise.receive_data(bytes([b]))
        one_by_one += bytewise.events()
    assert pieces == whole == one_by_one and decoder.stats == whole_stats == bytewise.stats


@settings(max_examples=fuzz_examples(300), deadline=None)
@given(st.binary(max_size=60), st.lists(st.sampled_from(list(QUERIES.values())), max_size=20), st.lists(st.integers(0, 60), max_size=10))
def test_fuzz_any_maestro_bytes_give_replies_or_errors_whatever_the_chunking(data, queries, cuts) -> None:
    def run(pieces):
        decoder = codec.ReplyDecoder()
        for q in queries:
            decoder.expect(q)
        events = []
        for piece in pieces:
            decoder.receive_data(piece)
            events += decoder.events()
        return events, decoder.stats

    whole, stats = run([data])
    assert all(isinstance(e, (codec.Position, codec.MovingState, codec.Errors, codec.ParseError)) for e in whole)
    assert run(chunks(data, cuts)) == (whole, stats) == run([bytes([b]) for b in data])


@settings(max_examples=fuzz_examples(200), deadline=None)
@given(st.lists(st.one_of(
    st.builds(codec.SetTarget, st.integers(0, 23), st.integers(0, codec.MAX_14BIT)),
    st.builds(codec.SetSpeed, st.integers(0, 23), st.integers(0, codec.MAX_14BIT)),
    st.builds(codec.SetAcceleration, st.integers(0, 23), st.integers(0, codec.MAX_ACCELERATION)),
    st.builds(codec.GetPosition, st.integers(0, 23)),
    st.sampled_from([codec.GetMovingState(), codec.GetErrors(), codec.GoHome()]),
), max_size=30))
def test_fuzz_any_command_sequence_round_trips(commands) -> None:
    events, stats = decode_commands(codec.encode(*commands))
    assert events == commands and stats.errors == 0


# -- device against emulator, in lockstep -----------------------------------------------


def lockstep(extra: list[str] | None = None):
    cfg, _ = config.load(RIG, extra or [])
    clock = VirtualClock()
    world = SimWorld.from_spec(cfg.plant, 0.001)
    emulator = emulator_from_rig(cfg, "servo", world, clock.now_s)
    device = device_from_rig(cfg, "servo", LoopbackLink(emulator, clock), clock.now_ns)
    inputs = [s.name for s in world.plant.inputs]
    return cfg, clock, world, emulator, device, inputs


def read_back(device):
    device.begin_cycle()
    samples = device.poll()
    assert len(samples) == 1 and not device.awaiting()
    return samples[0]


def test_a_commanded_tilt_reaches_the_plant_input_in_rad_within_a_quarter_microsecond() -> None:
    cfg, clock, world, emulator, device, inputs = lockstep()
    device.open()
    tilt = cfg.channels["tilt1"].settings
    half_qus_rad = 0.5 * (tilt.angle_max_rad - tilt.angle_min_rad) / ((tilt.pulse_max_us - tilt.pulse_min_us) * 4)
    for angle1, angle2 in ((0.3, -0.2), (0.123456, 0.0004), (-0.7854, 0.7854)):
        device.write({"tilt1": angle1, "tilt2": angle2})
        u = world._u
        assert abs(u[inputs.index("tilt1")] - angle1) <= half_qus_rad + 1e-12
        assert abs(u[inputs.index("tilt2")] - angle2) <= half_qus_rad + 1e-12
    assert [emulator.servos[i].target_qus for i in (0, 1)] == [4000, 8000]  # ∓45° → 1000 / 2000 µs
    device.write({"tilt1": 2.0})  # beyond the pulse range: clamped to it; tilt2 absent → its safe value
    assert [emulator.servos[i].target_qus for i in (0, 1)] == [8000, 6000]


def test_get_position_reads_back_what_the_maestro_outputs_and_none_before_the_first_target() -> None:
    _, clock, _, emulator, device, _ = lockstep()
    device.open()
    first = read_back(device)
    assert first.raw["position_qus"] == [0, 0] and all(math.isnan(v) for v in first.values.values())
    device.write({"tilt1": 0.25, "tilt2": -0.1})
    clock.sleep_until_ns(10_000_000)
    device.begin_cycle()  # read back at the rig's 50 Hz: nothing asked 10 ms after the last
    assert not device.awaiting()
    clock.sleep_until_ns(20_000_000)
    sample = read_back(device)
    assert sample.raw["position_qus"] == [emulator.servos[0].position_qus, emulator.servos[1].position_qus]
    assert sample.values["servo.tilt1_position"] == pytest.approx(0.25, abs=2e-4)
    assert sample.values["servo.tilt2_position"] == pytest.approx(-0.1, abs=2e-4)
    assert sample.t_rx_ns == 20_000_000 and sample.raw["errors"] == 0


def test_open_clears_the_errors_and_sets_every_channels_speed_and_acceleration() -> None:
    _, _, _, emulator, device, _ = lockstep(["channels.tilt1.speed=10", "channels.tilt2.acceleration=4"])
    emulator.errors = 1 << 2  # RX buffer full from before the run
    emulator.servos[1].speed = 99  # a speed stored in the Maestro: the rig file overrides it
    device.open()
    assert emulator.errors == 0 and device.health.extra["serial_rx_buffer_full"] == 1
    assert [(s.speed, s.acceleration) for s in emulator.servos[:2]] == [(10, 0), (0, 4)]


def test_a_speed_limit_ramps_the_output_one_servo_frame_at_a_time() -> None:
    _, clock, world, emulator, device, inputs = lockstep(["channels.tilt1.speed=10"])  # 10 × 0.25 µs per 10 ms = 20 qus per frame
    device.open()
    device.write({"tilt1": 0.0})  # from pulses off the first target is taken at once
    assert emulator.servos[0].position_qus == 6000 and emulator.next_event_s() is None
    clock.sleep_until_ns(1_000_000)
    device.write({"tilt1": 0.0785})  # 1550 µs = 6200 qus: 10 frames away
    clock.sleep_until_ns(100_000_000)  # frames at 20, 40, 60, 80, 100 ms ran as clock events
    assert read_back(device).raw["position_qus"][0] == 6100
    assert world._u[inputs.index("tilt1")] == pytest.approx(device._channels["tilt1"].from_qus(6100))
    clock.sleep_until_ns(500_000_000)
    assert read_back(device).raw["position_qus"][0] == 6200 and emulator.next_event_s() is None


def test_moving_state_and_go_home_on_the_emulator() -> None:
    _, _, _, emulator, device, _ = lockstep(["channels.tilt1.speed=1"])
    device.open()
    device.write({"tilt1": 0.0})
    device.write({"tilt1": 0.5})
    assert emulator.feed(codec.GetMovingState().encode()) == b"\x01"
    assert emulator.feed(codec.encode(codec.GoHome(), codec.GetMovingState(), codec.GetPosition(0))) == bytes.fromhex("00 00 00")


def test_a_malformed_command_sets_the_protocol_error_bit_which_one_read_clears() -> None:
    _, clock, _, _, device, _ = lockstep()
    device.open()
    device.transport.write(b"\xaa")  # a byte of the Pololu protocol, which the Maestro here is not spoken to in
    assert read_back(device).raw["errors"] == codec.ERROR_PROTOCOL
    clock.sleep_until_ns(20_000_000)
    assert read_back(device).raw["errors"] == 0
    assert device.health.extra["serial_protocol_error"] == 1 and device.health.parse_errors == 0


def test_close_sends_the_safe_targets_and_releases_the_link() -> None:
    _, _, world, emulator, device, inputs = lockstep(["channels.tilt2.safe=0.1"])
    device.open()
    device.write({"tilt1": 0.4, "tilt2": -0.4})
    device.close()
    device.close()  # idempotent
    assert emulator.servos[0].target_qus == 6000 and world._u[inputs.index("tilt1")] == 0.0
    assert world._u[inputs.index("tilt2")] == pytest.approx(0.1, abs=2e-4) and device.transport.closed


class HeldLink:
    """A link to ``link`` whose replies are held back while ``holding`` (and lost by ``drop()``)."""

    def __init__(self, link) -> None:
        self.link, self.holding, self.closed = link, True, False

    def write(self, data: bytes) -> None:
        self.link.write(data)

    def read(self, timeout_s: float) -> bytes:
        return b"" if self.holding else self.link.read(0)

    def drop(self) -> None:
        self.link.read(0)

    def close(self) -> None:
        self.closed = True

    def fileno(self) -> None:
        return None


def test_late_replies_are_counted_stale_and_a_silent_maestro_is_resynchronized() -> None:
    cfg, clock, _, emulator, _, _ = lockstep(["devices.servo.timeout_ms=50"])
    link = HeldLink(LoopbackLink(emulator, clock))
    device = device_from_rig(cfg, "servo", link, clock.now_ns)
    device.begin_cycle()
    assert device.awaiting() and device.poll() == []
    device.missed()
    assert not device.awaiting() and device.health.timeouts == 1
    clock.sleep_until_ns(20_000_000)
    device.begin_cycle()  # within a reply timeout of the miss: nothing new is asked
    assert not device.awaiting()
    link.holding = False
    assert device.poll() == [] and device.health.stale == 3  # 2 positions + errors
    clock.sleep_until_ns(40_000_000)
    assert len(read_back(device).values) == 2
    link.holding = True  # the Maestro goes silent
    clock.sleep_until_ns(60_000_000)
    device.begin_cycle()
    device.missed()
    link.drop()
    clock.sleep_until_ns(80_000_000)
    device.begin_cycle()
    assert not device.awaiting()
    clock.sleep_until_ns(120_000_000)
    device.begin_cycle()  # more than a reply timeout after the miss: the decoder is reset and asks afresh
    assert device.awaiting() and device.health.extra["resyncs"] == 1


def test_open_fails_naming_the_device_when_the_maestro_does_not_answer(monkeypatch) -> None:
    cfg, clock, _, emulator, _, _ = lockstep()
    monkeypatch.setattr(maestro_device, "OPEN_TIMEOUT_S", 0.05)
    device = device_from_rig(cfg, "servo", HeldLink(LoopbackLink(emulator, clock)), clock.now_ns)
    with pytest.raises(DeviceError, match=r"^servo: Pololu Maestro did not answer Get Errors"):
        device.open()


# -- the serial timeout (lockstep) ------------------------------------------------------

TIMEOUT_50MS = ["devices.servo.serial_timeout_ms=50"]


def ms(t_ms: float) -> int:
    return round(t_ms * 1_000_000)


def pulses(emulator) -> list[int]:
    return [emulator.servos[i].position_qus for i in (0, 1)]


def test_a_silent_host_finds_the_servos_stopped_at_the_serial_timeout_and_bit_5_reported_once() -> None:
    _, clock, _, emulator, device, _ = lockstep(TIMEOUT_50MS)
    device.open()  # Get Errors, Set Speed, Set Acceleration at t = 0
    device.write({"tilt1": 0.3, "tilt2": -0.2})
    sent = pulses(emulator)
    assert all(sent) and emulator.next_event_s() == pytest.approx(0.050)
    clock.sleep_until_ns(ms(50) - 1)
    assert pulses(emulator) == sent and emulator.errors == 0
    clock.sleep_until_ns(ms(50))  # 50 ms after the last command: home = off, no pulses
    assert pulses(emulator) == [0, 0] and emulator.errors == codec.ERROR_TIMEOUT
    assert emulator.next_event_s() is None  # once per silence: nothing more is timed until a command comes
    clock.sleep_until_ns(ms(60))
    assert device.alarms() == [] and device.events.drain() == []
    sample = read_back(device)  # Get Position ×2, Get Errors
    assert sample.raw["position_qus"] == [0, 0] and all(math.isnan(v) for v in sample.values.values())
    assert sample.raw["errors"] == codec.ERROR_TIMEOUT and device.health.extra["serial_timeout"] == 1
    assert [a.kind for a in device.alarms()] == ["board_watchdog"] and "50 ms" in device.alarms()[0].message
    assert [(e.level, e.kind) for e in device.events.drain()] == [("warning", "serial_timeout")]
    device.write({"tilt1": 0.3, "tilt2": -0.2})  # the next Set Target moves them again (from no pulses: at once)
    assert pulses(emulator) == sent
    clock.sleep_until_ns(ms(80))
    sample = read_back(device)  # Get Errors cleared the bit
    assert sample.raw["errors"] == 0 and sample.raw["position_qus"] == sent and device.alarms() == []
    assert device.health.extra["serial_timeout"] == 1 and device.health.extra["serial_protocol_error"] == 0
    clock.sleep_until_ns(ms(130) - 1)  # the read-back at 80 ms was the last command
    assert pulses(emulator) == sent
    clock.sleep_until_ns(ms(130))
    assert pulses(emulator) == [0, 0] and emulator.errors == codec.ERROR_TIMEOUT


def test_a_serial_timeout_before_the_first_open_is_only_counted_one_found_by_a_reopen_is_the_alarm() -> None:
    _, clock, _, emulator, device, _ = lockstep(TIMEOUT_50MS)
    clock.sleep_until_ns(ms(100))  # the Maestro waited for a host: timed out at 50 ms
    device.open()
    assert device.health.extra["serial_timeout"] == 1 and device.alarms() == [] and device.events.drain() == []
    device.write({"tilt1": 0.3})
    clock.sleep_until_ns(ms(200))  # the link was gone (unplugged): timed out at 150 ms
    device.open()  # what the session does on link_back
    assert device.health.extra["serial_timeout"] == 2 and [a.kind for a in device.alarms()] == ["board_watchdog"]
    assert [e.kind for e in device.events.drain()] == ["serial_timeout"]
    clock.sleep_until_ns(ms(220))
    assert read_back(device).raw["errors"] == 0 and device.alarms() == []


def test_commands_or_read_backs_every_20_ms_never_let_the_serial_timeout_fire() -> None:
    _, clock, _, emulator, device, _ = lockstep(TIMEOUT_50MS)
    device.open()
    device.write({"tilt1": 0.3, "tilt2": -0.2})
    sent = pulses(emulator)
    for k in range(1, 101):  # 2 s: Set Target only for the first second, then only Get Position / Get Errors
        clock.sleep_until_ns(ms(20 * k))
        if k <= 50:
            device.write({"tilt1": 0.3, "tilt2": -0.2})
        else:
            assert read_back(device).raw["errors"] == 0
        assert pulses(emulator) == sent and emulator.errors == 0
    clock.sleep_until_ns(ms(2049))  # 49 ms of silence
    assert pulses(emulator) == sent and emulator.errors == 0
    assert device.health.extra["serial_timeout"] == 0 and device.alarms() == []


def test_a_malformed_command_does_not_restart_the_serial_timer_but_is_an_error_that_sends_the_servos_home() -> None:
    _, clock, _, emulator, device, _ = lockstep(TIMEOUT_50MS)
    device.open()
    device.write({"tilt1": 0.3, "tilt2": -0.2})
    clock.sleep_until_ns(ms(30))
    device.transport.write(b"\x84\x00\x70")  # a Set Target cut short …
    device.transport.write(b"\xaa")  # … by a byte of the Pololu protocol: two protocol errors, no valid command
    assert pulses(emulator) == [0, 0] and emulator.errors == codec.ERROR_PROTOCOL  # any error sends them home
    device.write({"tilt1": 0.1})
    assert all(pulses(emulator))
    clock.sleep_until_ns(ms(80) - 1)  # timed from the Set Target at 30 ms, not from the bad bytes
    assert all(pulses(emulator)) and emulator.errors == codec.ERROR_PROTOCOL
    clock.sleep_until_ns(ms(80))
    assert pulses(emulator) == [0, 0] and emulator.errors == codec.ERROR_PROTOCOL | codec.ERROR_TIMEOUT


def test_the_factory_serial_timeout_0_never_fires() -> None:
    cfg, clock, _, emulator, device, _ = lockstep()
    assert cfg.devices["servo"].settings.serial_timeout_ms == 0
    device.open()
    device.write({"tilt1": 0.3, "tilt2": -0.2})
    sent = pulses(emulator)
    assert emulator.next_event_s() is None
    clock.sleep_until_ns(ms(600_000))  # 10 minutes of silence
    assert pulses(emulator) == sent and read_back(device).raw["errors"] == 0 and device.alarms() == []


def test_home_ignore_keeps_a_pulse_and_home_safe_ramps_to_the_safe_angle_on_a_serial_timeout() -> None:
    _, clock, world, emulator, device, inputs = lockstep(
        [*TIMEOUT_50MS, "channels.tilt1.home=ignore", "channels.tilt2.home=safe", "channels.tilt2.safe=0.1",
         "channels.tilt2.speed=10"])  # 10 × 0.25 µs per 10 ms = 20 qus per 20-ms frame
    tilt2 = device._channels["tilt2"]
    home = tilt2.to_qus(0.1)
    assert pulses(emulator) == [0, home]  # power-up: a Go-to channel starts at home
    device.open()
    device.write({"tilt1": 0.3, "tilt2": 0.0})  # tilt2 ramps from home down to 0 rad
    clock.sleep_until_ns(ms(40))
    assert pulses(emulator) == [device._channels["tilt1"].to_qus(0.3), home - 40]
    clock.sleep_until_ns(ms(50))  # timeout: tilt1 ignores it, tilt2's target goes home; frames keep ramping it
    assert emulator.errors == codec.ERROR_TIMEOUT and emulator.servos[1].target_qus == home
    assert pulses(emulator) == [device._channels["tilt1"].to_qus(0.3), home - 40]
    clock.sleep_until_ns(ms(60))
    assert pulses(emulator)[1] == home - 20
    clock.sleep_until_ns(ms(80))
    assert pulses(emulator)[1] == home and world._u[inputs.index("tilt2")] == pytest.approx(0.1, abs=2e-4)
    assert emulator.next_event_s() is None
    assert emulator.feed(codec.encode(codec.SetTarget(0, 7000), codec.GoHome(), codec.GetPosition(0), codec.GetPosition(1))) == (
        codec.Position(0, 7000).encode() + codec.Position(1, home).encode())  # Go Home: Ignore keeps, Go to goes home


def test_the_serial_timeout_fires_over_the_emulator_process_pty_on_the_wall_clock() -> None:
    cfg, doc = config.load(RIG, TIMEOUT_50MS)
    with open_backend("emulated", cfg, doc) as backend:
        device = backend.devices["servo"]
        backend.start()
        device.write({"tilt1": 0.3, "tilt2": -0.2})
        time.sleep(0.3)  # the host is silent for 0.3 s: the Maestro's 50-ms timeout stops its pulses
        device.begin_cycle()
        deadline = time.monotonic() + 5.0
        samples = []
        while not samples and time.monotonic() < deadline:
            samples = device.poll()
            time.sleep(0.002)
        assert samples and samples[0].raw["position_qus"] == [0, 0] and samples[0].raw["errors"] == codec.ERROR_TIMEOUT
        assert device.health.extra["serial_timeout"] == 1 and [a.kind for a in device.alarms()] == ["board_watchdog"]


def test_a_host_stall_longer_than_the_serial_timeout_trips_the_run_as_board_watchdog(capsys, tmp_path) -> None:
    """Emulated run, every other limit relaxed to 0.5 s or more: the host loop stalls 0.35 s at 1.5 s, the Maestro's
    200-ms timeout (longer than the stalls a loaded machine may add) sends its servos home, and the first read-back
    after the stall trips the run, naming the servo."""
    out = tmp_path / "stall.mcap"
    code, stdout, err = run_cli(capsys, "run", "hold", "--rig", RIG, "--backend", "emulated", "--out", out,
                                "--set", "experiment.duration_s=3", "--set", OFF_LEVEL, *stall_tolerant(RIG),
                                "--set", "devices.servo.serial_timeout_ms=200", "--fault", "loop.stall@1.5:0.35", "--json")
    summary = json.loads(stdout)
    assert code == 1 and summary["stop_reason"] == "board_watchdog", err or summary["stop_detail"]
    assert summary["stop_detail"].startswith("servo: the Maestro's serial timeout (200 ms) expired")
    assert 1.85 <= summary["duration_s"] < 2.35  # after the stall (a read-back every 20 ms)
    assert summary["device_stats"]["servo"]["extra"]["serial_timeout"] == 1
    kinds = list(logread.read(out).channel("/events").column("kind"))
    assert kinds.count("serial_timeout") == 1 and kinds.index("serial_timeout") < kinds.index("board_watchdog")


# -- the rig file -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "overrides, key, message",
    [
        (["channels.tilt1.index=24"], "channels.tilt1.index", "must be <= 23"),
        (["devices.servo.n_channels=6", "channels.tilt2.index=6"], "channels.tilt2.index", "beyond the 6"),
        (["channels.tilt2.index=0"], "channels.tilt2.index", "already used by channel 'tilt1'"),
        (["channels.tilt1.safe=0.9"], "channels.tilt1.safe", "must lie in the servo's range"),
        (["channels.tilt1.pulse_max_us=900"], "channels.tilt1.pulse_max_us", "must exceed pulse_min_us"),
        (["channels.tilt1.acceleration=256"], "channels.tilt1.acceleration", "must be <= 255"),
        (["devices.servo.n_channels=8"], "devices.servo.n_channels", "expected one of"),
        (["devices.servo.serial_timeout_ms=55"], "devices.servo.serial_timeout_ms", "must be a multiple of 10 ms"),
        (["devices.servo.serial_timeout_ms=50.0"], "devices.servo.serial_timeout_ms", "expected an integer"),
        (["devices.servo.serial_timeout_ms=-10"], "devices.servo.serial_timeout_ms", "must be >= 0"),
        (["devices.servo.serial_timeout_ms=655360"], "devices.servo.serial_timeout_ms", "must be <= 655350"),
        (["rate_hz=50", "devices.servo.serial_timeout_ms=20"], "devices.servo.serial_timeout_ms",
         "20 ms is not longer than the loop period (20 ms at 50 Hz)"),
        (["channels.tilt1.home='limp'"], "channels.tilt1.home", "expected one of ['off', 'ignore', 'safe']"),
    ],
)
def test_load_time_errors_name_the_key(overrides, key, message) -> None:
    with pytest.raises(ConfigError) as caught:
        config.load(RIG, overrides)
    assert caught.value.key == key and message in caught.value.message


LINK_BYTES_PER_S = 115200 / 10  # the shipped baud, 8N1: start bit, 8 data bits, stop bit


def test_a_loop_rate_whose_set_targets_the_maestros_serial_link_cannot_carry_is_refused_naming_rate_hz() -> None:
    """At 115200 baud the host may send 11520 bytes/s: a Set Target for both tilt servos each loop cycle, beside each
    50-Hz read-back's Get Position for both and Get Errors. The host's end is the heavier (the replies are fewer bytes
    than the queries and targets), and the loop's rate the one named, read-back rate or not."""
    cfg, _ = config.load(RIG)
    assert (cfg.devices["servo"].baud, cfg.devices["servo"].rate_hz, cfg.rate_hz) == (115200, 50.0, 500.0)
    targets = len(codec.encode(codec.SetTarget(0, 0), codec.SetTarget(1, 0)))
    queries = len(codec.encode(codec.GetPosition(0), codec.GetPosition(1), codec.GetErrors()))
    replies = 2 * codec.GetPosition.REPLY_SIZE + codec.GetErrors.REPLY_SIZE
    assert replies < queries + targets
    most_hz = (LINK_BYTES_PER_S - 50.0 * queries) / targets
    with pytest.raises(ConfigError) as refused:
        config.load(RIG, ["rate_hz=2000.0"])
    assert "\n" not in str(refused.value) and refused.value.key == "rate_hz"
    assert refused.value.message == (f"2000 Hz × {targets}-byte Set Target commands (2 channels) + 50 Hz × {queries}-byte read-back queries "
                                     f"(2 Get Position, Get Errors) need {(2000 * targets + 50 * queries) * 10:.0f} bit/s, more than the "
                                     f"serial link's 115200 baud: at most {most_hz:.4g} Hz (10 bits per byte, 8N1)")
    config.load(RIG, [f"rate_hz={most_hz}"])
    with pytest.raises(ConfigError) as refused:
        config.load(RIG, [f"rate_hz={most_hz + 0.01}"])
    assert refused.value.key == "rate_hz"
    # read back every cycle (an own rate equal to the loop's): targets and queries go at the loop's rate together
    most_hz = LINK_BYTES_PER_S / (targets + queries)
    config.load(RIG, [f"devices.servo.rate_hz={most_hz}", f"rate_hz={most_hz}"])
    with pytest.raises(ConfigError) as refused:
        config.load(RIG, [f"devices.servo.rate_hz={most_hz + 0.01}", f"rate_hz={most_hz + 0.01}"])
    assert refused.value.key == "rate_hz" and refused.value.message.endswith(f"at most {most_hz:.4g} Hz (10 bits per byte, 8N1)")


def test_a_maestro_on_a_link_without_a_baud_is_not_held_to_one() -> None:
    config.load(RIG, ["devices.servo.transport='udp'", "devices.servo.port='udpin:127.0.0.1:14561'", "devices.servo.baud=300"])
    with pytest.raises(ConfigError, match=r"rate_hz: .* more than the serial link's 300 baud"):  # the same baud on serial
        config.load(RIG, ["devices.servo.baud=300"])


def test_the_link_check_counts_the_bytes_the_host_and_the_maestro_put_on_the_wire() -> None:
    """Each cycle the host sends both Set Targets; every tenth (50 Hz of a 500-Hz loop) also the read-back's queries,
    which the Maestro answers."""
    cfg, clock, _, _, device, _ = lockstep()
    device.open()
    device.transport = tap = WireTap(device.transport)
    loop_hz, cycles = cfg.rate_hz, 50
    for k in range(1, cycles + 1):
        clock.sleep_until_ns(round(k * 1e9 / loop_hz))
        tap.next_cycle()
        device.begin_cycle()
        device.poll()
        device.write({"tilt1": 0.1, "tilt2": -0.1})
    replies, (targets, queries) = maestro_device.link_streams(cfg, "servo")
    each_cycle, with_read_back = (targets.frame_bytes, 0), (targets.frame_bytes + queries.frame_bytes, replies[0].frame_bytes)
    assert {tuple(pair) for pair in tap.cycles} == {each_cycle, with_read_back}
    assert (targets.rate_hz, queries.rate_hz) == (loop_hz, replies[0].rate_hz) == (loop_hz, 50.0)
    assert [tuple(pair) for pair in tap.cycles].count(with_read_back) == pytest.approx(cycles * queries.rate_hz / loop_hz, abs=1)


def test_the_rig_file_moves_only_the_tilt_servos_to_the_maestro() -> None:
    maestro, _ = config.load(RIG)
    original, _ = config.load(ROOT / "rigs" / "gimbal-birotor.toml")
    assert {n: c.device for n, c in maestro.channels.items() if c.device == "servo"} == {"tilt1": "servo", "tilt2": "servo"}
    assert set(maestro.channels) == set(original.channels) and maestro.limits == original.limits and maestro.plant == original.plant
    assert maestro.experiment == original.experiment and set(maestro.devices) == set(original.devices) | {"servo"}
    assert [(s.name, s.safe) for s in maestro.exports() if s.direction == "command"] == [
        (s.name, s.safe) for s in original.exports() if s.direction == "command"]


@pytest.mark.parametrize("backend", ["lockstep", "emulated"])
def test_hold_runs_with_the_tilt_servos_on_the_maestro(capsys, tmp_path, backend) -> None:
    out = tmp_path / f"hold-{backend}.mcap"
    relaxed = stall_tolerant(RIG) if backend == "emulated" else []  # this test is about the bytes, not the timing
    summary = run_cli_json(capsys, "run", "hold", "--rig", RIG, "--backend", backend, "--out", out,
                           "--set", "experiment.duration_s=3", "--set", OFF_LEVEL, *relaxed)
    assert summary["stop_reason"] == "completed"
    servo = summary["device_stats"]["servo"]
    assert servo["extra"]["serial_protocol_error"] == 0  # the Maestro never saw a malformed command
    # The compact protocol's replies are unframed: after a host stall longer than the resync timeout a
    # late reply's bytes are counted as stray (parse errors) instead of being misread. In lockstep there
    # are none; over ptys on a loaded machine a few (6 in 150 read-backs seen with the suite twice over).
    assert servo["parse_errors"] == 0 if backend == "lockstep" else servo["parse_errors"] <= 0.1 * servo["samples"]
    assert servo["samples"] >= 0.8 * 3 * 50 and servo["commands"] == summary["cycles"] + 1  # and the loop's end: the safe values
    log = logread.read(out)
    commands = log.channel("/commands").column("tilt1_rad")
    assert np.abs(commands).max() > 0.01  # pitch and yaw were held through the tilt servos
    positions = np.concatenate([log.channel("/sensors").column(f"servo.tilt{i}_position_rad") for i in (1, 2)])
    assert np.all(np.abs(positions[np.isfinite(positions)]) <= 0.5 + 1e-3)  # replies stayed aligned: within the limits
    if backend == "lockstep":
        assert servo["timeouts"] == 0
        # Each read-back (every 10th cycle, before that cycle's write) reports the previous cycle's command.
        readback = log.channel("/sensors").column("servo.tilt1_position_rad")
        k = np.arange(10, len(readback), 10)
        assert np.abs(readback[k] - commands[k - 1]).max() < 2e-4
