"""Host driver against the device emulators — Python (drivers/ioboard/emulator.py) and the C firmware on its simulated
hardware (firmware/build/libioboard-sim.so): handshake, samples, commands, watchdog, the board's own rules, bad bytes."""

from __future__ import annotations

import math
import os
import threading
import time
import tty

import pytest

from drivers.ioboard import channels as board_channels
from drivers.ioboard import codec
from drivers.ioboard.channels import IOBoardChannel
from drivers.ioboard.device import from_rig as device_from_rig
from drivers.ioboard.driver import IOBoard, IOBoardSettings
from drivers.ioboard.emulator import from_rig as emulator_from_rig
from drivers.sim_world import SimWorld
from drivers.transport import LoopbackLink, SerialTransport, wait_readable
from rig import config
from rig.clock import VirtualClock
from rig.errors import ConfigError, DeviceError, NoReplyError
from tests.conftest import HELICOPTER, ROOT, WireTap, firmware_build

# A first-order lag y' = -y + u: at rest it follows the input with gain 1.
LAG = ["plant.model=linear", "plant.num=[1.0]", "plant.den=[1.0, 1.0]"]
GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
E = 2.718281828459045


@pytest.fixture(params=["python", "firmware"])
def kind(request) -> str:
    """Which emulator serves the board (``[devices.ioboard] emulator``); every test using it runs against both."""
    if request.param == "firmware":
        firmware_build()
    return request.param


def lockstep_device(kind: str, rig=HELICOPTER, extra: list[str] | None = None, name: str = "ioboard"):
    settings = ["devices.ioboard.watchdog_ms=50", f"devices.ioboard.emulator={kind}"]
    cfg, _ = config.load(rig, (LAG if rig == HELICOPTER else []) + settings + (extra or []))
    clock = VirtualClock()
    world = SimWorld.from_spec(cfg.plant, 0.001)
    emulator = emulator_from_rig(cfg, name, world, clock.now_s)
    device = device_from_rig(cfg, name, LoopbackLink(emulator, clock), clock.now_ns)
    return cfg, clock, world, emulator, device


def sample(device):
    device.begin_cycle()
    samples = device.poll()
    assert len(samples) == 1 and not device.awaiting()
    return samples[0]


def test_handshake_configures_the_watchdog_and_every_output_the_rig_uses(kind: str) -> None:
    _, _, _, emulator, device = lockstep_device(kind)
    device.open()
    info = device.board.info
    assert (info.protocol_version, info.n_encoders, info.n_outputs) == (2, 3, 8)
    assert emulator.watchdog_s == pytest.approx(0.050)
    configured = [(c.index, c.kind, c.minimum, c.maximum, c.safe) for c in emulator.output_configs if c is not None]
    assert configured == [(0, codec.OutputKind.ANALOG, -6000, 6000, 0), (1, codec.OutputKind.ANALOG, -6000, 6000, 0)]


def test_command_drives_plant_and_sample_reports_calibrated_counts(kind: str) -> None:
    cfg, clock, world, _, device = lockstep_device(kind)
    device.open()
    for k in range(0, 5000):  # 5 s of 1-ms cycles, re-commanding inside the watchdog
        clock.sleep_until_ns(k * 1_000_000)
        device.write({"motor": 1.0})
    clock.sleep_until_ns(5_000_000_000)
    reading = sample(device)
    expected = world.sim.output(noisy=False)[0]
    assert expected == pytest.approx(1.0 - E ** -5.0, abs=1e-3)
    elevation = cfg.channels["elevation"].settings
    assert reading.raw["counts"][0] == elevation.value_to_counts(expected)
    assert reading.values["elevation"] == pytest.approx(elevation.counts_to_value(reading.raw["counts"][0]))
    assert reading.raw["status"] & codec.STATUS_ENABLED and not reading.raw["status"] & codec.STATUS_WATCHDOG
    assert reading.t_device_ns == 5_000_000_000 and reading.t_rx_ns == 5_000_000_000


def test_watchdog_drives_safe_values_at_exactly_its_expiry(kind: str) -> None:
    _, clock, world, emulator, device = lockstep_device(kind)
    device.open()
    device.write({"motor": 2.0})
    clock.sleep_until_ns(40_000_000)
    assert sample(device).raw["status"] & codec.STATUS_WATCHDOG == 0
    clock.sleep_until_ns(200_000_000)  # the expiry at 50 ms runs as a clock event, with nobody asking
    reading = sample(device)
    assert reading.raw["status"] & codec.STATUS_WATCHDOG and not reading.raw["status"] & codec.STATUS_ENABLED
    assert emulator.outputs_raw[:2] == [0, 0]
    assert [(e.level, e.kind) for e in device.events.drain()] == [("warning", "board_watchdog")]  # logged on /events
    # The plant saw 2 V for exactly the 50-ms watchdog, then 0 V: y(0.05) = 2(1 - e^-0.05).
    y_trip = 2.0 * (1.0 - E ** -0.05)
    assert world.sim.output(noisy=False)[0] == pytest.approx(y_trip * E ** -0.15, rel=1e-9)
    device.write({"motor": 1.0})
    assert sample(device).raw["status"] & codec.STATUS_WATCHDOG == 0
    assert [e.kind for e in device.events.drain()] == ["board_watchdog_cleared"]


def test_a_repeated_handshake_forgets_the_watchdog_alarm_of_the_board_before_it(kind: str) -> None:
    # After an unplug the first SAMPLE on the new link may still carry the watchdog bit the board set while it was
    # unreachable; the session then repeats the handshake, and the run must not trip on that stale alarm.
    _, clock, _, _, device = lockstep_device(kind)
    device.open()
    device.write({"motor": 1.0})
    clock.sleep_until_ns(200_000_000)  # past the 50-ms watchdog: no commands reached the board
    assert sample(device).raw["status"] & codec.STATUS_WATCHDOG
    assert [a.kind for a in device.alarms()] == ["board_watchdog"]
    device.open()  # what the session does when the port comes back (``_reopen``)
    assert device.alarms() == []
    assert not sample(device).raw["status"] & codec.STATUS_WATCHDOG and device.alarms() == []


def test_board_clamps_to_its_range_and_reports_it(kind: str) -> None:
    _, _, _, emulator, device = lockstep_device(kind)
    device.open()
    device.board.write_outputs([9000, -9000])
    assert emulator.outputs_raw[:2] == [6000, -6000]
    assert sample(device).raw["status"] & codec.STATUS_OUTPUT_CLAMPED


def test_esc_outputs_are_pulse_widths_and_go_to_1000_us_when_safe(kind: str) -> None:
    cfg, clock, world, emulator, device = lockstep_device(kind, GIMBAL_QUAD)
    device.open()
    assert [c.kind for c in emulator.output_configs[:4]] == [codec.OutputKind.PWM] * 4
    assert [(c.minimum, c.maximum, c.safe) for c in emulator.output_configs[:4]] == [(1000, 2000, 1000)] * 4
    device.write({"motor1": 1500.0, "motor2": 1250.0})  # motor3/4 absent → their safe value
    clock.sleep_until_ns(10_000_000)
    world.advance_to(0.010)  # past the ESC's 4-ms input delay ([plant.esc])
    u = world.sim._u
    assert list(u[:4]) == [1500.0, 1250.0, 1000.0, 1000.0]
    device.close()
    world.advance_to(0.020)
    assert list(world.sim._u[:4]) == [1000.0] * 4 and not emulator.enabled


class Host:
    """Frames straight to an emulator (no driver): the board's own rules, message by message."""

    def __init__(self, emulator) -> None:
        self.emulator = emulator
        self.seq = 0
        self.decoder = codec.FrameDecoder(codec.BOARD_MESSAGES)

    def send(self, message: codec.Message, raw: bytes | None = None) -> codec.Message | None:
        """The board's answer to ``message`` (or to the bytes ``raw``), None if it sends none."""
        self.seq += 1
        self.decoder.receive_data(self.emulator.feed(codec.encode(message, self.seq) if raw is None else raw))
        events = self.decoder.events()
        assert len(events) <= 1 and not any(isinstance(e, codec.FrameError) for e in events), events
        return events[0] if events else None

    def configure(self, index: int, kind: codec.OutputKind, low: int, high: int, safe: int) -> int:
        return self.send(codec.ConfigureOutput(index=index, kind=kind, minimum=low, maximum=high, safe=safe)).code


def test_hello_returns_the_board_to_its_power_up_state(kind: str) -> None:
    _, clock, world, emulator, _ = lockstep_device(kind)
    host = Host(emulator)
    assert host.send(codec.Configure(watchdog_ms=500)).code == codec.ACK_OK
    assert host.configure(0, codec.OutputKind.ANALOG, -6000, 6000, 500) == codec.ACK_OK
    assert host.send(codec.Command(values=(3000,))) is None
    command_seq = host.seq
    host.send(codec.RequestSample(), raw=b"\xa5\x5a\x01\x00\x00\x00\x00\x00")  # bad CRC: one rx error
    assert emulator.outputs_raw[0] == 3000 and emulator.enabled
    clock.sleep_until_ns(10_000_000)
    info = host.send(codec.Hello())
    assert isinstance(info, codec.Info) and info.n_encoders == 3
    assert emulator.outputs_raw == [0] * 8 and not emulator.enabled and emulator.watchdog_s == pytest.approx(0.1)
    assert emulator.output_configs == [None] * 8 and emulator.next_event_s() is None
    world.advance_to(0.011)
    assert world.sim._u[0] == 0.0  # the amplifier input is back at 0 V
    reading = host.send(codec.RequestSample())
    assert (reading.status, reading.last_command_seq, reading.rx_errors) == (0, command_seq, 1)  # kept across HELLO


def test_configure_output_is_busy_while_enabled_and_takes_its_safe_value_at_once(kind: str) -> None:
    _, _, world, emulator, _ = lockstep_device(kind, GIMBAL_QUAD)
    host = Host(emulator)
    assert host.configure(0, codec.OutputKind.PWM, 1000, 2000, 1000) == codec.ACK_OK
    assert emulator.outputs_raw[0] == 1000  # at once, before any COMMAND
    host.send(codec.Command(values=(1500,)))
    assert host.configure(1, codec.OutputKind.PWM, 1000, 2000, 1000) == codec.ACK_BUSY
    assert emulator.output_configs[1] is None and emulator.outputs_raw[1] == 0
    host.send(codec.Command(values=(), enable=False))
    assert host.configure(1, codec.OutputKind.PWM, 1000, 2000, 1100) == codec.ACK_OK
    assert emulator.outputs_raw[:2] == [1000, 1100]
    assert host.configure(1, codec.OutputKind.PWM, 1000, 2500, 1100) == codec.ACK_BAD_VALUE  # 2.5 ms does not fit 400 Hz
    world.advance_to(0.010)
    assert list(world.sim._u[:2]) == [1000.0, 1100.0]


def test_a_command_naming_an_unconfigured_output_is_reported_clamped(kind: str) -> None:
    _, _, _, emulator, _ = lockstep_device(kind)
    host = Host(emulator)
    host.configure(0, codec.OutputKind.ANALOG, -6000, 6000, 0)
    host.send(codec.Command(values=(1000,)))
    assert host.send(codec.RequestSample()).status == codec.STATUS_ENABLED
    host.send(codec.Command(values=(1000, 2000)))  # output 1 is not configured: ignored
    assert host.send(codec.RequestSample()).status == codec.STATUS_ENABLED | codec.STATUS_OUTPUT_CLAMPED
    assert emulator.outputs_raw[:2] == [1000, 0]
    host.send(codec.Command(values=(1000, 0, 0)))  # 0 is what an unconfigured line holds: a gap the host fills, exact
    assert host.send(codec.RequestSample()).status == codec.STATUS_ENABLED


def test_servo_channels_convert_radians_to_pulses_and_back() -> None:
    cfg, _ = config.load(ROOT / "rigs" / "gimbal-birotor.toml")
    tilt = cfg.channels["tilt1"].settings
    mid = (tilt.angle_min_rad + tilt.angle_max_rad) / 2
    assert tilt.to_raw(tilt.angle_min_rad) == tilt.pulse_min_us and tilt.to_raw(tilt.angle_max_rad) == tilt.pulse_max_us
    assert tilt.to_raw(mid) == (tilt.pulse_min_us + tilt.pulse_max_us) // 2
    assert tilt.from_raw(tilt.to_raw(0.1)) == pytest.approx(0.1, abs=(tilt.angle_max_rad - tilt.angle_min_rad) / 1000)


@pytest.mark.parametrize("output_kind", ["analog", "pwm", "servo"])
def test_an_infinite_or_huge_command_is_the_wires_end_not_an_overflow(output_kind: str) -> None:
    """A rig without limits on an output passes ±inf through the envelope; ``round(inf)`` raised ``OverflowError``
    from the driver's write (the board clamps the i16 it gets to the output's configured range)."""
    channel = IOBoardChannel(kind=output_kind, index=[0])
    assert [channel.to_raw(v) for v in (math.inf, 1e300, -1e300, -math.inf)] == [32767, 32767, -32768, -32768]
    assert channel.to_raw(channel.from_raw(1500)) == 1500


def test_a_late_reply_is_counted_stale_and_the_current_one_is_used(kind: str) -> None:
    _, _, _, _, device = lockstep_device(kind)
    device.open()
    board = device.board
    board.request()  # its reply sits unread …
    board.request()  # … when the next cycle's request gives it up
    readings = board.receive()
    assert len(readings) == 1 and readings[0].seq == board._seq
    assert (board.stats.stale, board.stats.timeouts, board.stats.samples) == (1, 1, 1)


@pytest.mark.parametrize(
    ("assignment", "key", "fragment"),
    [
        ("channels.pitch.index=[0]", "channels.pitch.index", "already used by channel 'elevation'"),
        ("channels.motor.index=[0, 8]", "channels.motor.index", "beyond the protocol's 8 outputs"),
        ("channels.travel.index=[8]", "channels.travel.index", "beyond the protocol's 8 counters"),
        ("channels.motor.unit='rad'", "channels.motor.unit", "is in 'V'"),
        ("channels.travel.index=[0, 1]", "channels.travel.index", "reads one counter"),
    ],
)
def test_slots_are_checked_at_load_time(assignment: str, key: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as info:
        config.load(HELICOPTER, [assignment])
    assert key in str(info.value) and fragment in str(info.value) and "\n" not in str(info.value)


# -- what the board's serial link carries ----------------------------------------------------

LINK_BAUD = 115200
LINK_BYTES_PER_S = LINK_BAUD / 10  # 8N1: start bit, 8 data bits, stop bit


def frame_bytes(message: codec.Message) -> int:
    """Bytes of ``message``'s frame, as the codec builds it."""
    return len(codec.encode(message, 0))


def sample_bytes(n_encoders: int) -> int:
    """Bytes of a SAMPLE frame carrying ``n_encoders`` counts."""
    return frame_bytes(codec.Sample(t_us=0, counts=(0,) * n_encoders, status=0, last_command_seq=0, rx_errors=0))


def cycle_bytes(n_outputs: int) -> int:
    """Bytes the host sends the board a cycle: REQUEST_SAMPLE and a COMMAND naming ``n_outputs`` outputs."""
    return frame_bytes(codec.RequestSample()) + frame_bytes(codec.Command(values=(0,) * n_outputs))


def refusal(rig, assignments: list[str]) -> ConfigError:
    """The ``ConfigError`` loading ``rig`` with ``assignments`` raises (it must be one line)."""
    with pytest.raises(ConfigError) as refused:
        config.load(rig, assignments)
    assert "\n" not in str(refused.value)
    return refused.value


def test_a_loop_rate_whose_frames_the_boards_serial_link_cannot_carry_is_refused_naming_rate_hz() -> None:
    """Each way, 115200 baud carries 11520 bytes/s. The gimbal quad's board answers each 500-Hz cycle with a SAMPLE of
    its 3 encoders and is sent a REQUEST_SAMPLE and a COMMAND of its 4 ESCs: the SAMPLEs are the heavier end, and fit
    11520 / their size cycles a second."""
    sample = sample_bytes(3)
    assert sample == 30 and cycle_bytes(4) < sample  # PROTOCOL.md's worked SAMPLE; the host's end is the lighter
    most_hz = LINK_BYTES_PER_S / sample
    baud = f"devices.ioboard.baud={LINK_BAUD}"
    refused = refusal(GIMBAL_QUAD, [baud])
    assert (refused.key, refused.message) == ("rate_hz", f"500 Hz × {sample}-byte SAMPLE frames (3 encoders) needs {500 * sample * 10} "
                                                         f"bit/s, more than the serial link's {LINK_BAUD} baud: at most {most_hz:.4g} Hz "
                                                         "(10 bits per byte, 8N1)")
    config.load(GIMBAL_QUAD, [baud, f"rate_hz={most_hz}"])
    assert refusal(GIMBAL_QUAD, [baud, f"rate_hz={most_hz + 0.01}"]).key == "rate_hz"


def test_when_the_host_sends_more_a_cycle_its_request_and_command_together_set_the_rate_named() -> None:
    """An output on slot 7 makes every COMMAND name 8 outputs: REQUEST_SAMPLE and COMMAND, both each loop cycle,
    outweigh the SAMPLE, and the loop rate that fits is the link over both frames."""
    sample, host, request = sample_bytes(3), cycle_bytes(8), frame_bytes(codec.RequestSample())
    assert host > sample
    most_hz = LINK_BYTES_PER_S / host
    wide = [f"devices.ioboard.baud={LINK_BAUD}", "channels.motor.index=[0, 7]"]
    refused = refusal(HELICOPTER, [*wide, "rate_hz=1000.0"])
    assert refused.key == "rate_hz" and refused.message.startswith(f"1000 Hz × {request}-byte REQUEST_SAMPLE frames + 1000 Hz × "
                                                                   f"{host - request}-byte COMMAND frames (8 outputs) need ")
    assert refused.message.endswith(f"at most {most_hz:.4g} Hz (10 bits per byte, 8N1)")
    config.load(HELICOPTER, [*wide, f"rate_hz={most_hz}"])
    assert refusal(HELICOPTER, [*wide, f"rate_hz={most_hz + 0.01}"]).key == "rate_hz"


def test_a_board_polled_at_its_own_rate_that_its_link_cannot_carry_is_refused_naming_that_key() -> None:
    """Its requests and SAMPLEs go at ``devices.ioboard.rate_hz`` while the COMMANDs go every cycle of the 400-Hz loop
    (their share fits). Requests go at most once per loop cycle: an own rate equal to the loop's is the loop's, and the
    loop's key then moves it; one above it is refused."""
    sample, request = sample_bytes(3), frame_bytes(codec.RequestSample())
    most_hz = LINK_BYTES_PER_S / sample
    slow = [f"devices.ioboard.baud={LINK_BAUD}", "rate_hz=400.0"]
    assert most_hz * request + 400.0 * (cycle_bytes(4) - request) <= LINK_BYTES_PER_S  # the host's end fits
    refused = refusal(GIMBAL_QUAD, [*slow, f"devices.ioboard.rate_hz={most_hz + 0.01}"])
    assert refused.key == "devices.ioboard.rate_hz" and refused.message.endswith(f"at most {most_hz:.4g} Hz (10 bits per byte, 8N1)")
    config.load(GIMBAL_QUAD, [*slow, f"devices.ioboard.rate_hz={most_hz}"])
    refused = refusal(GIMBAL_QUAD, [*slow, "devices.ioboard.rate_hz=400.0"])
    assert refused.key == "rate_hz" and refused.message.startswith(f"400 Hz × {sample}-byte SAMPLE frames")
    assert refused.message.endswith(f"at most {most_hz:.4g} Hz (10 bits per byte, 8N1)")


@pytest.mark.parametrize("rig, device, request_", [(GIMBAL_QUAD, "ioboard", "REQUEST_SAMPLE"),
                                                   (ROOT / "rigs" / "gimbal-birotor-maestro.toml", "servo", "its read-back queries")])
def test_a_polled_device_asked_for_more_than_the_loops_rate_is_refused(rig, device, request_) -> None:
    """It is polled from ``begin_cycle``, once a cycle at most: a 2-kHz I/O board under the 500-Hz loop delivered 500
    SAMPLEs a second, without a word. Equal to the loop's rate is every cycle, as without a rate."""
    refused = refusal(rig, [f"devices.{device}.rate_hz=500.5"])
    assert (refused.key, refused.message) == (f"devices.{device}.rate_hz", f"500.5 Hz is above the loop's rate_hz 500: the device "
                                                                           f"is sent {request_} at most once a loop cycle (leave "
                                                                           "rate_hz out for every cycle)")
    config.load(rig, [f"devices.{device}.rate_hz=500.0"])


def test_a_board_with_more_counters_than_the_rig_reads_is_refused_at_open_when_its_samples_outgrow_the_link(kind: str) -> None:
    """The rig file's check counts the counters the rig reads (here 1: 100 Hz × 22-byte SAMPLEs fit 25 000 baud); the
    board's INFO says 3, and every SAMPLE carries all three: 30 bytes, 30 000 bit/s."""
    one_encoder = ["channels.pitch=", "channels.travel="]
    _, _, _, _, device = lockstep_device(kind, extra=[*one_encoder, "devices.ioboard.baud=25000"])
    with pytest.raises(DeviceError) as refused:
        device.open()
    assert str(refused.value) == ("the board reports 3 encoder counters, and every SAMPLE carries them all: rate_hz: 100 Hz × "
                                  "30-byte SAMPLE frames (3 encoders) needs 30000 bit/s, more than the serial link's 25000 baud: "
                                  "at most 83.33 Hz (10 bits per byte, 8N1)")
    _, _, _, _, device = lockstep_device(kind, extra=[*one_encoder, "devices.ioboard.baud=30000"])
    device.open()  # 30 000 bit/s: it fits


def test_a_board_on_a_link_without_a_baud_is_not_held_to_one() -> None:
    config.load(GIMBAL_QUAD, ["devices.ioboard.transport='udp'", "devices.ioboard.port='udpin:127.0.0.1:14560'", "devices.ioboard.baud=9600"])
    assert refusal(GIMBAL_QUAD, ["devices.ioboard.baud=9600"]).key == "rate_hz"  # the same baud on serial


def test_the_link_check_counts_the_bytes_the_host_and_the_board_put_on_the_wire(kind: str) -> None:
    """Each cycle of the gimbal quad: REQUEST_SAMPLE and COMMAND from the host, the SAMPLE back, as ``link_streams`` says."""
    cfg, _ = config.load(GIMBAL_QUAD, [f"devices.ioboard.emulator={kind}"])
    clock = VirtualClock()
    tap = WireTap(LoopbackLink(emulator_from_rig(cfg, "ioboard", SimWorld.from_spec(cfg.plant, 0.002), clock.now_s), clock))
    device = device_from_rig(cfg, "ioboard", tap, clock.now_ns)
    device.open()
    for k in range(1, 11):
        clock.sleep_until_ns(k * 2_000_000)
        tap.next_cycle()
        device.begin_cycle()
        assert len(device.poll()) == 1
        device.write({"motor1": 1100.0})
    board, host = board_channels.link_streams(cfg, "ioboard")
    assert {(sent, received) for sent, received in tap.cycles} == {(sum(s.frame_bytes for s in host), sum(s.frame_bytes for s in board))}
    assert {s.rate_hz for s in board + host} == {cfg.rate_hz}


def test_slots_beyond_the_board_are_refused_at_open_naming_the_channel(kind: str) -> None:
    _, _, _, _, device = lockstep_device(kind, extra=["channels.travel.index=[5]"])
    with pytest.raises(DeviceError, match=r"channels\.travel\.index: encoder slot 5 beyond the board's 3 counters"):
        device.open()


def test_an_encoder_count_beyond_32_bits_wraps_like_the_counter_instead_of_crashing() -> None:
    cfg, _ = config.load(HELICOPTER)
    elevation = cfg.channels["elevation"].settings
    big = 2**31 * 2 * 3.141592653589793 / elevation.counts_per_rev  # one count past i32's maximum, as an angle
    assert elevation.value_to_counts(big) == -(2**31)


def serve_pty(handler, stop: threading.Event) -> str:
    """Serve ``handler(bytes) -> bytes`` on a new pty; returns the port path."""
    master, slave = os.openpty()
    tty.setraw(slave)

    def loop() -> None:
        import select

        while not stop.is_set():
            ready, _, _ = select.select([master], [], [], 0.01)
            if ready:
                reply = handler(os.read(master, 4096))
                if reply:
                    os.write(master, reply)
        os.close(master)

    threading.Thread(target=loop, daemon=True).start()
    return os.ttyname(slave)


def test_over_a_pty_garbage_and_corrupt_frames_are_counted_not_fatal(kind: str) -> None:
    cfg, clock, world, emulator, _ = lockstep_device(kind)
    stop = threading.Event()
    corrupt = {"next": True}

    def handler(data: bytes) -> bytes:
        reply = emulator.feed(data)
        if reply and corrupt["next"] and reply[2] == codec.Sample.TYPE:
            corrupt["next"] = False
            damaged = bytearray(reply)
            damaged[8] ^= 0x55
            return b"\x00noise" + bytes(damaged)
        return reply

    port = serve_pty(handler, stop)
    try:
        with SerialTransport(port, 1_000_000) as transport:
            board = IOBoard(transport, IOBoardSettings(), timeout_s=0.2)
            board.open()

            def exchange():
                board.request()
                wait_readable([transport], 0.2)
                readings = board.receive()
                while board.pending and (more := transport.read(0.05)):  # the rest of the reply, if split
                    board._decoder.receive_data(more)
                    readings += board.receive()
                if board.pending:
                    board.give_up()
                return readings

            assert exchange() == []  # the only reply was corrupt: a counted timeout
            assert board.stats.timeouts == 1
            assert board.stats.decoder.crc_errors == 1
            assert board.stats.decoder.skipped_bytes >= 6
            assert len(exchange()) == 1
    finally:
        stop.set()


def test_a_board_in_its_bootloader_gets_hello_again_until_it_answers(kind: str) -> None:
    """Opening the port resets an Arduino Mega (DTR) and its bootloader swallows what comes for ~1 s: HELLO goes
    out every 0.25 s until INFO comes back, within boot_ms; a board that stays mute that long is refused by name."""
    _, _, _, emulator, _ = lockstep_device(kind)
    stop = threading.Event()
    hellos, opened = [], []

    def bootloader_then_board(data: bytes) -> bytes:
        decoder = codec.FrameDecoder(codec.HOST_MESSAGES)
        decoder.receive_data(data)
        hellos.extend(e for e in decoder.events() if isinstance(e, codec.Hello))
        opened.append(opened[0] if opened else time.monotonic())
        return emulator.feed(data) if time.monotonic() - opened[0] > 0.6 else b""

    port = serve_pty(bootloader_then_board, stop)
    try:
        with SerialTransport(port, 1_000_000) as transport:
            board = IOBoard(transport, IOBoardSettings(boot_ms=2500), timeout_s=0.05)
            assert board.open().protocol_version == 2
            assert len(hellos) >= 3  # 0.6 s swallowed: HELLO at 0, 0.25 and 0.5 s went unanswered
            assert board.stats.timeouts == 0  # a board still booting is no fault (bring-up checks timeouts stay 0)
    finally:
        stop.set()


@pytest.mark.parametrize(("answer", "message"), [
    (None, "I/O board did not answer CONFIGURE watchdog_ms=50 within 1 s"),
    (codec.ACK_BAD_VALUE, "I/O board refused watchdog_ms=50: bad value"),
    (codec.ACK_BUSY, "I/O board refused watchdog_ms=50: busy (outputs enabled)"),
])
def test_a_configure_the_board_does_not_ack_is_told_from_one_it_refuses(kind: str, answer: int | None, message: str) -> None:
    """A board that answered HELLO and never ACKed CONFIGURE was said to have "refused watchdog_ms=…: None"; a refusal
    printed the Ack's repr."""
    _, _, _, emulator, _ = lockstep_device(kind)
    stop = threading.Event()

    def board_without_configure(data: bytes) -> bytes:
        decoder = codec.FrameDecoder(codec.HOST_MESSAGES)
        decoder.receive_data(data)
        configures = [e for e in decoder.events() if isinstance(e, codec.Configure)]
        if not configures:
            return emulator.feed(data)
        return b"" if answer is None else codec.encode(codec.Ack(acked_type=codec.Configure.TYPE, code=answer), configures[0].seq)

    port = serve_pty(board_without_configure, stop)
    try:
        with SerialTransport(port, 1_000_000) as transport:
            board = IOBoard(transport, IOBoardSettings(watchdog_ms=50), timeout_s=0.05)
            with pytest.raises(DeviceError) as info:
                board.open()
            assert str(info.value) == message and isinstance(info.value, NoReplyError) == (answer is None)
    finally:
        stop.set()


def test_silent_port_gives_a_clear_device_error() -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        with SerialTransport(os.ttyname(slave)) as transport:
            board = IOBoard(transport, IOBoardSettings(boot_ms=300), timeout_s=0.05)
            with pytest.raises(DeviceError, match="did not answer HELLO within boot_ms 300 "):
                board.open()
    finally:
        os.close(master)


def test_missing_port_is_a_device_error() -> None:
    with pytest.raises(DeviceError, match="cannot open serial port"):
        SerialTransport("/dev/does-not-exist-rig")


def test_analog_servos_on_outputs_6_and_7_leave_gaps_the_board_takes_as_exact(kind: str) -> None:
    """firmware/README.md's advice for analog servos: tilt1/2 on outputs 6 and 7 (50 Hz). COMMAND names outputs
    0…7 in a row, so the host fills the unconfigured 2…5 with 0, which is what their lines hold: OUTPUT_CLAMPED
    stays clear (it was set on every COMMAND), and it still comes on for a real clamp."""
    birotor = ROOT / "rigs" / "gimbal-birotor.toml"
    _, _, _, emulator, device = lockstep_device(kind, birotor, ["channels.tilt1.index=[6]", "channels.tilt2.index=[7]"])
    device.open()
    device.write({"motor1": 1100.0, "motor2": 1100.0, "tilt1": 0.1, "tilt2": -0.1})
    assert sample(device).raw["status"] == codec.STATUS_ENABLED
    assert emulator.outputs_raw[2:6] == [0, 0, 0, 0] and emulator.outputs_raw[6] != 0
    device.write({"motor1": 5000.0})  # beyond the ESC channel's pulse range: clamped by the board
    assert sample(device).raw["status"] == codec.STATUS_ENABLED | codec.STATUS_OUTPUT_CLAMPED


def test_a_sample_info_did_not_announce_and_a_truncated_frame_are_counted_parse_errors(kind: str) -> None:
    """Over a pty: a SAMPLE with fewer counts than INFO's n_encoders (PROTOCOL.md session step 4) is a counted
    payload error, not an IndexError out of poll(); a frame cut short by the next one counts in parse_errors too
    (health left truncated frames out)."""
    cfg, _, _, emulator, _ = lockstep_device(kind)
    stop = threading.Event()
    mode = {"short": False, "cut": False}

    def handler(data: bytes) -> bytes:
        reply = emulator.feed(data)
        decoder = codec.FrameDecoder(codec.BOARD_MESSAGES)
        decoder.receive_data(reply)
        events = decoder.events()
        if len(events) == 1 and isinstance(events[0], codec.Sample):
            sample = events[0]
            if mode["short"]:
                reply = codec.encode(codec.Sample(t_us=sample.t_us, counts=sample.counts[:2], status=sample.status,
                                                  last_command_seq=sample.last_command_seq, rx_errors=sample.rx_errors), sample.seq)
            elif mode["cut"]:  # a frame announcing 60 bytes, cut short by the whole reply
                reply = codec.SYNC + codec.HEADER.pack(codec.Sample.TYPE, 60, sample.seq) + b"cut" + reply
        return reply

    port = serve_pty(handler, stop)
    try:
        with SerialTransport(port, 1_000_000) as transport:
            device = device_from_rig(cfg, "ioboard", transport, time.monotonic_ns)
            device.open()
            board = device.board
            for key in ("short", "cut"):
                mode.update({"short": key == "short", "cut": key == "cut"})
                board.request()
                deadline = time.monotonic() + 1.0
                readings = []
                while not readings and time.monotonic() < deadline:
                    wait_readable([transport], 0.05)
                    readings = board.receive()
                    if key == "short" and board.stats.decoder.payload_errors:
                        break
                assert readings == [] if key == "short" else len(readings) == 1, key
                if board.pending:
                    board.give_up()
            d = board.stats.decoder
            assert (d.payload_errors, d.truncated) == (1, 1)
            assert device.health.parse_errors == 2
    finally:
        stop.set()


def test_the_firmware_emulator_takes_a_burst_as_long_as_a_port_read(kind: str) -> None:
    """Hosts and the emulator process read up to 4096 bytes at once: every frame of such a burst is taken, and every
    request answered (the C board's replies to 4096 bytes of requests would overflow its 4096-byte transmit FIFO in
    one main-loop pass: bursts go to it in passes of PASS_BYTES)."""
    _, _, _, emulator, _ = lockstep_device(kind)
    host = Host(emulator)
    host.configure(0, codec.OutputKind.ANALOG, -6000, 6000, 0)
    burst = b"".join(codec.encode(codec.Command(values=(k,)), 100 + k) for k in range(341)) + b"\x00" * 4
    assert len(burst) == 4096  # 341 twelve-byte COMMANDs and 4 bytes of noise
    emulator.feed(burst)
    assert emulator.outputs_raw[0] == 340 and host.send(codec.RequestSample()).last_command_seq == 100 + 340
    requests = b"".join(codec.encode(codec.RequestSample(), k) for k in range(512))
    assert len(requests) == 4096  # 512 eight-byte REQUEST_SAMPLEs: 15 kB of SAMPLEs back
    host.decoder.receive_data(emulator.feed(requests))
    assert [m.seq for m in host.decoder.events() if isinstance(m, codec.Sample)] == list(range(512))


def test_an_emulated_board_that_restarts_on_replug_is_mute_in_its_bootloader_then_counts_from_0() -> None:
    """``emulated_reset_ms``: when its port comes back the board restarts (a Mega's DTR reset), swallows what comes
    for that long, then answers from power-up with its clock and encoder counts begun again at 0, which the host
    reads as a restart (``device_restarted``)."""
    _, clock, _, emulator, device = lockstep_device("python", rig=GIMBAL_QUAD, extra=[
        "devices.ioboard.emulated_reset_ms=800", "plant.initial_angles_rad=[0.1745, 0.1745, 0.1745]"])
    device.open()
    device.write({})  # a COMMAND (every output safe) the board remembers applying
    clock.sleep_until_ns(1_000_000_000)
    before = sample(device)
    assert before.raw["counts"][0] == 114 and before.raw["last_command_seq"] > 0  # yaw off level (unpowered, it stays)
    emulator.replugged()
    clock.sleep_until_ns(1_700_000_000)
    device.begin_cycle()
    assert device.poll() == [] and device.awaiting()  # the bootloader swallowed the request
    device.missed()
    clock.sleep_until_ns(1_900_000_000)
    device.open()  # HELLO → INFO from power-up, outputs configured again
    after = sample(device)
    assert after.raw["counts"][0] == 0 and after.t_device_ns == pytest.approx(0.1e9, abs=1e6)  # 1.9 s − the 1.8-s boot
    assert after.raw["last_command_seq"] == 0  # its RAM is new (HELLO alone keeps it)
    assert [a.kind for a in device.alarms()] == ["device_restarted"]


def test_the_firmware_emulator_refuses_a_reset_or_a_crystal_error_it_does_not_model() -> None:
    """A crystal error was dropped in silence: 500 ppm asked, a drift of 0.0 reported."""
    with pytest.raises(ConfigError, match=r"devices.ioboard.emulated_reset_ms: the firmware emulator does not restart"):
        lockstep_device("firmware", extra=["devices.ioboard.emulated_reset_ms=800"])
    with pytest.raises(ConfigError, match=r"devices.ioboard.emulated_clock_ppm: the firmware emulator's clock has no crystal error"):
        lockstep_device("firmware", extra=["devices.ioboard.emulated_clock_ppm=500"])


def test_a_frame_cut_short_costs_the_board_only_itself_not_the_commands_after_it(kind: str) -> None:
    """A host frame cut short on the wire (a USB glitch, the host killed mid-write), then three COMMANDs: every cut of
    every host frame, fed byte by byte and in one block. Each COMMAND drives the output the moment its last byte
    arrives, none before, and the cut frame costs the board only the rx_errors the Python decoder counts for it."""
    _, _, _, emulator, _ = lockstep_device(kind)
    host = Host(emulator)
    assert host.configure(0, codec.OutputKind.ANALOG, -6000, 6000, 0) == codec.ACK_OK
    victims = [codec.Command(values=(1200, 1350, 1500, 1620)), codec.Command(values=(), enable=False),
               codec.Command(values=(-32768, 32767) * 4), codec.RequestSample(), codec.Configure(watchdog_ms=250),
               codec.Hello(), codec.ConfigureOutput(index=0, kind=codec.OutputKind.PWM, minimum=1000, maximum=2000, safe=1000)]
    errors = 0
    runs = 0
    for victim in victims:
        cut_frame = codec.encode(victim, 7)
        for keep in range(1, len(cut_frame)):
            for byte_by_byte in (True, False):
                runs += 1
                values = [10 * runs + k for k in range(3)]
                commands = [codec.encode(codec.Command(values=(v,)), 100 + k) for k, v in enumerate(values)]
                stream = cut_frame[:keep] + b"".join(commands) + bytes(20)
                ends = [keep + 12 * (k + 1) for k in range(3)]
                decoder = codec.FrameDecoder(codec.HOST_MESSAGES)
                decoder.receive_data(stream)
                assert len(decoder.events()) - decoder.stats.errors == 3
                errors += decoder.stats.errors
                if byte_by_byte:
                    before = emulator.outputs_raw[0]
                    for fed in range(1, len(stream) + 1):
                        assert emulator.feed(stream[fed - 1 : fed]) == b""
                        applied = [v for v, end in zip(values, ends) if end <= fed]
                        assert emulator.outputs_raw[0] == (applied[-1] if applied else before), (victim, keep, fed)
                else:
                    assert emulator.feed(stream) == b"" and emulator.outputs_raw[0] == values[-1], (victim, keep)
                reading = host.send(codec.RequestSample())
                assert (reading.last_command_seq, reading.rx_errors, reading.status) == (102, errors, codec.STATUS_ENABLED), (victim, keep)
    assert emulator.rx_errors == errors > 0
