"""DroneCAN ESCs: codec against golden frames and the dronecan package, fuzzed; device against emulator on the lockstep CAN bus."""

from __future__ import annotations

import binascii
import math
import random

import can
import dronecan
import pytest
from dronecan import uavcan
from dronecan.driver.common import AbstractDriver, CANFrame
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.canbus import LockstepCanBus
from drivers.dronecan_esc import codec
from drivers.dronecan_esc.device import from_rig as device_from_rig
from drivers.dronecan_esc.emulator import from_rig as emulator_from_rig
from drivers.sim_world import SimWorld
from rig import config
from rig.clock import VirtualClock
from rig.errors import ConfigError
from tests.conftest import ROOT, fuzz_examples

GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"


# -- the lockstep backend's CAN bus, with a monitor (candump) and another node's endpoint ---------
class Bus:
    """``drivers.canbus.LockstepCanBus`` plus what the tests look at: ``wire`` (every frame a monitor endpoint
    saw, host frames included) and ``inject`` (frames from some other node on the bus)."""

    def __init__(self, clock: VirtualClock) -> None:
        self.bus = LockstepCanBus(clock)
        self._monitor = self.bus.endpoint()
        self._other = self.bus.endpoint()
        self._seen: list[can.Message] = []

    @property
    def wire(self) -> list[can.Message]:
        self._seen += self._monitor.recv()
        return list(self._seen)

    def inject(self, frames: list[can.Message]) -> None:
        for f in frames:
            self._other.send(f)


# -- rigs ----------------------------------------------------------------------------------------
def esc_rig(channels: dict | None = None, **device_keys):
    """gimbal-quad with its four motors on DroneCAN ESCs (esc_index 0-3) instead of the I/O board's PWM."""
    doc = config.read_document(GIMBAL_QUAD)
    doc["buses"] = {"can0": {"transport": "socketcan", "port": "can0"}}
    doc["devices"]["esc"] = {"protocol": "dronecan_esc", "bus": "can0", "node_id": 10, "rate_hz": 100.0, **device_keys}
    motors = channels if channels is not None else {f"motor{i + 1}": {"index": [i]} for i in range(4)}
    for name in [n for n in doc["channels"] if n.startswith("motor")]:
        del doc["channels"][name]
    for name, keys in motors.items():
        doc["channels"][name] = {"device": "esc", "unit": "us", **keys}
    doc["limits"] = {k: v for k, v in doc["limits"].items() if k in motors or not k.startswith("motor")}
    return config.from_document(doc)


def lockstep(device_rig=None, emulator_rig=None):
    """Device of ``device_rig`` and the ESC emulator of ``emulator_rig`` (default: the same rig) on one hub."""
    device_rig = device_rig or esc_rig()
    clock = VirtualClock()
    hub = Bus(clock)
    world = SimWorld.from_spec(device_rig.plant, 0.001)
    hub.bus.attach(emulator_from_rig(emulator_rig or device_rig, "esc", world, clock.now_s))
    device = device_from_rig(device_rig, "esc", hub.bus.endpoint(), clock.now_ns)
    return clock, hub, world, device


def run(clock, device, commands: dict, until_s: float, loop_hz: float = 500.0, samples: list | None = None) -> None:
    """The loop's cycle at ``loop_hz`` until ``until_s``: begin_cycle, poll, write."""
    period_ns = round(1e9 / loop_hz)
    t = clock.now_ns()
    while t <= round(until_s * 1e9):
        clock.sleep_until_ns(t)
        device.begin_cycle()
        got = device.poll()
        if samples is not None:
            samples += got
        device.write(commands)
        t += period_ns


# -- codec: golden frames, dronecan's own encoder and decoder -------------------------------------
def frames_hex(frames: list[can.Message]) -> list[tuple[int, str]]:
    return [(f.arbitration_id, bytes(f.data).hex()) for f in frames]


def test_raw_command_golden_frame_derived_by_hand() -> None:
    # id = 20 << 24 | 1030 << 8 | 10. Payload: four int14, each low byte then high 6 bits, packed MSB first:
    # 0 → 00000000 000000, 4096 → 00000000 010000, 8191 → 11111111 011111, -1 → 11111111 111111;
    # tail 0xC0 = start | end, toggle 0, transfer id 0.
    frames = codec.encode(codec.RawCommand((0, 4096, 8191, -1)), source_node_id=10, transfer_id=0)
    assert frames_hex(frames) == [(0x1404060A, "0000010ff7ffff" + "c0")]
    assert all(f.is_extended_id and f.dlc == len(f.data) for f in frames)


def test_status_and_node_status_golden_frames() -> None:
    status = codec.EscStatus(error_count=3, voltage_v=12.5, current_a=4.25, temperature_k=300.0, rpm=5000,
                             power_rating_pct=50, esc_index=1)
    # u32 3; f16 12.5 = 0x4A40, 4.25 = 0x4440, 300 = 0x5CB0 (little-endian); int18 5000 = 0x01388, uint7 50, uint5 1
    payload = bytes.fromhex("03000000" "404a" "4044" "b05c" "8813" "1904")
    crc = binascii.crc_hqx(payload, dronecan.get_dronecan_data_type(_dsdl(status)).base_crc)  # CRC-16/CCITT from the type's seed
    assert crc == 0xDD54
    stream = crc.to_bytes(2, "little") + payload
    expected = [stream[0:7] + b"\x85", stream[7:14] + b"\x25", stream[14:] + b"\x45"]  # start|5, toggle|5, end|5
    assert frames_hex(codec.encode(status, 21, 5)) == [(0x14040A15, e.hex()) for e in expected]
    node_status = codec.NodeStatus(uptime_s=7, health=codec.HEALTH_WARNING, vendor_status=0x1234)
    # u32 7; health 01, mode 000, sub_mode 000 → 0x40; u16 0x1234; tail start|end|31
    assert frames_hex(codec.encode(node_status, 21, 31)) == [(0x14015515, "07000000403412df")]


def _dsdl(message: codec.Message):
    return {codec.RawCommand: uavcan.equipment.esc.RawCommand, codec.EscStatus: uavcan.equipment.esc.Status,
            codec.NodeStatus: uavcan.protocol.NodeStatus}[type(message)](**_dsdl_fields(message))


def _dsdl_fields(m: codec.Message) -> dict:
    if isinstance(m, codec.RawCommand):
        return {"cmd": list(m.cmd)}
    if isinstance(m, codec.EscStatus):
        return {"error_count": m.error_count, "voltage": m.voltage_v, "current": m.current_a, "temperature": m.temperature_k,
                "rpm": m.rpm, "power_rating_pct": m.power_rating_pct, "esc_index": m.esc_index}
    return {"uptime_sec": m.uptime_s, "health": m.health, "mode": m.mode, "sub_mode": m.sub_mode,
            "vendor_specific_status_code": m.vendor_status}


class CaptureDriver(AbstractDriver):
    """A dronecan driver that records what a ``dronecan.node.Node`` sends and hands it queued frames."""

    def __init__(self) -> None:
        super().__init__()
        self.sent: list[CANFrame] = []
        self.rx: list[CANFrame] = []

    def send_frame(self, frame: CANFrame) -> None:
        self.sent.append(frame)

    def receive(self, timeout=None):
        return self.rx.pop(0) if self.rx else None

    def close(self) -> None:
        pass


MESSAGES = [
    codec.RawCommand((0, 4096, 8191, -1)),
    codec.RawCommand(tuple(range(-8192, 8192, 819))[:20]),
    codec.EscStatus(7, 16.25, -1.5, 310.0, -1200, 99, 19),
    codec.NodeStatus(uptime_s=123456, health=codec.HEALTH_CRITICAL, mode=codec.MODE_MAINTENANCE, sub_mode=5, vendor_status=0xBEEF),
]


@pytest.mark.parametrize("message", MESSAGES, ids=lambda m: type(m).__name__)
def test_frames_are_byte_equal_to_a_dronecan_node_and_it_decodes_ours(message) -> None:
    driver = CaptureDriver()
    node = dronecan.node.Node(driver, node_id=10)
    received = []
    for dsdl_type in (uavcan.equipment.esc.RawCommand, uavcan.equipment.esc.Status, uavcan.protocol.NodeStatus):
        node.add_handler(dsdl_type, lambda event: received.append(event))
    node.broadcast(_dsdl(message), priority=codec.PRIORITY)
    theirs = [(f.id, bytes(f.data).hex()) for f in driver.sent if (f.id >> 8) & 0xFFFF == message.DTID]
    ours = codec.encode(message, 10, 0)
    assert frames_hex(ours) == theirs
    # their decoder on our frames (from another node, 42), and ours on theirs
    driver.rx = [CANFrame(f.arbitration_id, bytes(f.data), True) for f in codec.encode(message, 42, 3)]
    node.spin(0)
    event = next(e for e in received if e.transfer.source_node_id == 42)
    assert dronecan.to_yaml(event.message) == dronecan.to_yaml(_dsdl(message))
    events = codec.Decoder().feed(can.Message(arbitration_id=i, data=bytes.fromhex(d), is_extended_id=True) for i, d in theirs)
    assert events == [codec.Received(message, 10, 0, codec.PRIORITY)]  # its floats are exact in float16
    node.close()


commands = st.builds(codec.RawCommand, st.lists(st.integers(codec.CMD_MIN, codec.CMD_MAX), max_size=codec.MAX_ESCS).map(tuple))


@settings(max_examples=fuzz_examples(60), deadline=None)
@given(message=st.one_of(commands, st.builds(codec.EscStatus, st.integers(0, 2**32 - 1), st.floats(-1e4, 1e4), st.floats(-1e4, 1e4),
                                            st.floats(0, 1e4), st.integers(-(2**17), 2**17 - 1), st.integers(0, 127),
                                            st.integers(0, 31))),
       node=st.integers(1, 127), tid=st.integers(0, 31), priority=st.integers(0, 31))
def test_our_framing_is_dronecans_to_frames_and_our_decoder_gets_back_what_it_decodes(message, node, tid, priority) -> None:
    """The transport layer is this codec's (frames, tails, the transfer CRC through ``binascii``); any message, ids and
    priority give the frames of dronecan's own ``Transfer.to_frames``, and decode to what dronecan decodes."""
    theirs = dronecan.transport.Transfer(payload=_dsdl(message), source_node_id=node, transfer_id=tid,
                                         transfer_priority=priority).to_frames()
    ours = codec.encode(message, node, tid, priority)
    assert frames_hex(ours) == [(f.message_id, bytes(f.bytes).hex()) for f in theirs]
    decoded = dronecan.transport.Transfer()
    decoded.from_frames(theirs)
    events = codec.Decoder().feed(ours)
    assert [type(e) for e in events] == [codec.Received] and events[0].source_node_id == node
    assert dronecan.to_yaml(_dsdl(events[0].message)) == dronecan.to_yaml(decoded.payload)


def test_out_of_range_fields_are_the_callers_error() -> None:
    with pytest.raises(codec.FieldRangeError, match=r"RawCommand\.cmd\[1\] = 8192"):
        codec.RawCommand((0, 8192))
    with pytest.raises(codec.FieldRangeError, match="at most 20 ESCs"):
        codec.RawCommand((0,) * 21)
    with pytest.raises(codec.FieldRangeError, match="source_node_id"):
        codec.encode(codec.NodeStatus(1), source_node_id=128, transfer_id=0)


# -- decoder: errors typed and counted, chunking and interleaving invariant ----------------------
def frame(cid: int, data: bytes, extended: bool = True) -> can.Message:
    return can.Message(arbitration_id=cid, data=data, is_extended_id=extended)


def test_each_fault_is_one_typed_error_and_one_counter() -> None:
    status = codec.encode(codec.EscStatus(1, 12.0, 1.0, 300.0, 100, 10, 2), 21, 4)
    corrupt = frame(status[1].arbitration_id, bytes([status[1].data[0] ^ 1]) + bytes(status[1].data[1:]))
    flipped = frame(status[1].arbitration_id, bytes(status[1].data[:-1]) + bytes([status[1].data[-1] ^ codec.TOGGLE]))
    cases = [
        ([status[0], corrupt, status[2]], "crc"),
        ([status[0], flipped, status[2]], "toggle"),
        ([status[1]], "bad_tail"),  # continuation without a start
        ([frame(status[0].arbitration_id, b"")], "bad_frame"),
        ([frame(codec.can_id(1036, 21), b"\x01\x02\xc0")], "unknown_type"),  # esc.StatusExtended: not ours
        ([frame(codec.can_id(codec.NodeStatus.DTID, 21), b"\x07\x00\x00\xc0")], "payload"),  # NodeStatus is 7 bytes
        ([frame(codec.can_id(codec.RawCommand.DTID, 10), b"\x00\x00\x00\xc0")], "payload"),  # 3 bytes: not whole int14s
    ]
    for frames, kind in cases:
        decoder = codec.Decoder()
        events = decoder.feed(frames)
        assert [e.kind for e in events] == [kind], (kind, events)
        assert getattr(decoder.stats, kind) == 1 and decoder.stats.transfers == 0
    assert codec.Decoder().feed([frame(0x182, b"\x01\x02")]) == []  # standard frames (CANopen) are not ours


def test_a_transfer_id_jump_counts_out_of_order() -> None:
    publisher, decoder = codec.Publisher(21), codec.Decoder()
    frames = [publisher.frames(codec.NodeStatus(k)) for k in range(4)]
    decoder.feed(frames[0] + frames[1] + frames[3])  # transfer 2 lost
    assert decoder.stats.out_of_order == 1 and decoder.stats.transfers == 3


def split_transfer(message: codec.Message, node: int, tid: int, sizes: list[int]) -> list[can.Message]:
    """The transfer of ``message`` cut into frames of payload sizes ``sizes`` (1-7, repeated) instead of 7 each."""
    canonical = codec.encode(message, node, tid)
    stream = b"".join(bytes(f.data[:-1]) for f in canonical)
    chunks, i = [], 0
    while i < len(stream):  # the sizes, repeated
        size = sizes[len(chunks) % len(sizes)]
        chunks.append(stream[i:i + size])
        i += size
    tails = [(codec.START if k == 0 else 0) | (codec.END if k == len(chunks) - 1 else 0) | (codec.TOGGLE if k % 2 else 0) | tid
             for k in range(len(chunks))]
    return [frame(canonical[0].arbitration_id, chunk + bytes([tail])) for chunk, tail in zip(chunks, tails)]


statuses = st.builds(codec.EscStatus, st.integers(0, 2**32 - 1), st.sampled_from([0.0, 11.5, 16.75]),
                     st.sampled_from([-2.0, 0.5, 30.25]), st.sampled_from([273.0, 350.5]), st.integers(-(2**17), 2**17 - 1),
                     st.integers(0, 127), st.integers(0, 19))


@settings(max_examples=fuzz_examples(60), deadline=None)
@given(status=statuses, other=statuses, sizes=st.lists(st.integers(1, 7), min_size=1, max_size=16), seed=st.integers(0, 2**16))
def test_any_split_and_interleaving_of_multiframe_transfers_gives_the_same_events(status, other, sizes, seed) -> None:
    a = split_transfer(status, 21, 3, sizes)
    b = codec.encode(other, 22, 9)
    expected = codec.Decoder().feed(codec.encode(status, 21, 3) + b)
    # interleave a and b at random, keeping each node's frame order
    rng, merged, ia, ib = random.Random(seed), [], 0, 0
    while ia < len(a) or ib < len(b):
        if ib >= len(b) or (ia < len(a) and rng.random() < 0.5):
            merged.append(a[ia]); ia += 1
        else:
            merged.append(b[ib]); ib += 1
    decoder = codec.Decoder()
    batches, i = [], 0
    while i < len(merged):  # fed in random batches
        n = rng.randint(1, 4)
        batches.append(merged[i:i + n]); i += n
    events = [e for batch in batches for e in decoder.feed(batch)]
    assert sorted(events, key=lambda e: e.source_node_id) == sorted(expected, key=lambda e: e.source_node_id)


@settings(max_examples=fuzz_examples(300), deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2**29 - 1), st.binary(max_size=9), st.booleans()), max_size=30))
def test_random_frames_give_events_or_typed_errors_never_exceptions(raw) -> None:
    decoder = codec.Decoder()
    events = decoder.feed(frame(cid if ext else cid & 0x7FF, data[:8], ext) for cid, data, ext in raw)
    assert all(isinstance(e, (codec.Received, codec.FrameError)) for e in events)
    s = decoder.stats
    errors = [e for e in events if isinstance(e, codec.FrameError)]
    assert len(errors) == s.bad_frame + s.bad_tail + s.toggle + s.crc + s.unknown_type + s.payload
    assert len(events) - len(errors) == s.transfers


# -- device against the emulator ------------------------------------------------------------------
def test_commands_reach_the_plant_inputs_as_pulse_widths() -> None:
    clock, hub, world, device = lockstep()
    device.open()
    device.write({"motor1": 1500.0, "motor2": 1250.0, "motor3": float("nan")})  # motor3 NaN, motor4 absent → safe
    sent = [f for f in hub.wire if (f.arbitration_id >> 8) & 0xFFFF == codec.RawCommand.DTID]
    assert codec.Decoder().feed(sent)[0].message == codec.RawCommand((4096, 2048, 0, 0))
    assert sent[0].arbitration_id & 0x7F == 10
    clock.sleep_until_ns(10_000_000)
    world.advance_to(0.010)  # past the ESC's 4-ms input delay ([plant.esc])
    assert list(world.sim._u[:4]) == pytest.approx([1500.0, 1250.0, 1000.0, 1000.0], abs=1000 / 8191)
    device.close()
    world.advance_to(0.020)
    assert list(world.sim._u[:4]) == [1000.0] * 4


def test_status_rpm_tracks_the_plants_rotor_speed() -> None:
    clock, hub, world, device = lockstep()
    device.open()
    samples: list = []
    run(clock, device, {f"motor{i}": 1500.0 for i in range(1, 5)}, until_s=1.0, samples=samples)
    assert 395 <= len(samples) <= 404 and device.health.samples == len(samples)  # 4 ESCs × 100 Hz × 1 s
    last = {s.raw["esc_index"]: s for s in samples}  # each ESC's newest
    assert sorted(last) == [0, 1, 2, 3]
    received = sorted(s.t_rx_ns for s in last.values())
    assert len(set(received)) == 4 and received[-1] - received[0] < 10_000_000  # each node at its own phase of the period
    speeds = world.plant.rotor_speeds(world.state(1.0))  # steady (ESC lag 0.05 s): what it was up to 7.5 ms before
    assert min(speeds) > 300.0  # spun up
    for index, sample in last.items():
        speed = sample.values[f"esc.motor{index + 1}_speed"]
        assert speed == pytest.approx(speeds[index], abs=2 * math.pi / 60)  # one rpm
        assert sample.raw["node_id"] == 20 + index and sample.raw["rpm"] == round(speeds[index] * 60 / (2 * math.pi))
        assert sample.values[f"esc.motor{index + 1}_voltage"] == 12.0
    health = device.health
    assert (health.parse_errors, health.crc_errors, health.out_of_order, health.stale, health.timeouts) == (0, 0, 0, 0, 0)
    node_status = [f for f in hub.wire if (f.arbitration_id >> 8) & 0xFFFF == codec.NodeStatus.DTID and f.arbitration_id & 0x7F == 10]
    assert len(node_status) == 2  # the rig's own, at 0 s and 1 s


def test_esc_nodes_that_fall_behind_together_keep_their_own_phases() -> None:
    """The emulator process stalls 77 ms: its four nodes (5 ms apart in a 20-ms period) are all late at once. Each
    skips to its own next slot (``next_period_s``); re-phased to the same "now" they would line up for good."""
    from drivers.emulation import next_period_s

    period, late_now = 0.02, 1.0371
    scheduled = [0.96 + k * period / 4 for k in range(4)]
    assert [next_period_s(t, period, late_now) for t in scheduled] == pytest.approx([1.04, 1.045, 1.05, 1.055])
    assert len({next_period_s(t, period, late_now) for t in scheduled}) == 4 and all(
        next_period_s(t, period, late_now) > late_now for t in scheduled)
    assert next_period_s(0.96, period, 0.961) == pytest.approx(0.98)  # on time: one period on


def test_an_esc_without_commands_stops_at_its_timeout() -> None:
    clock, _, world, device = lockstep()
    device.open()
    run(clock, device, {"motor1": 1800.0}, until_s=0.1)  # last command at 100 ms
    clock.sleep_until_ns(299_000_000)
    world.advance_to(0.299)
    assert world.sim._u[0] == pytest.approx(1800.0, abs=0.2)
    clock.sleep_until_ns(301_000_000)  # 200 ms (AP_Periph ESC_CMD_TIMO default) after the last command
    world.advance_to(0.305)  # the plant sees its inputs 4 ms late ([plant.esc] delay_s)
    assert world.sim._u[0] == 1000.0


def test_a_silent_esc_node_is_detected_stale_and_named() -> None:
    rig = esc_rig()
    three = esc_rig({f"motor{i + 1}": {"index": [i]} for i in range(3)})  # the bus has no ESC 3
    clock, _, _, device = lockstep(rig, three)
    device.open()
    run(clock, device, {}, until_s=0.2)
    assert device.stale_s == pytest.approx(0.05)  # 5 Status periods
    assert device.health.stale == 1 and [a.message for a in device.alarms()] == ["motor4 (ESC 3) silent for more than stale_ms 50"]
    assert device.health.samples > 0  # the other three keep the device itself fresh


def test_foreign_traffic_is_counted_not_fatal() -> None:
    clock, hub, _, device = lockstep()
    device.open()
    hub.inject(codec.Publisher(20).frames(codec.NodeStatus(5, health=codec.HEALTH_ERROR)))
    hub.inject(codec.Publisher(99).frames(codec.RawCommand((100,))))
    status = codec.encode(codec.EscStatus(0, 12.0, 0.0, 300.0, 0, 0, 2), 22, 0)
    hub.inject([status[0], frame(status[1].arbitration_id, b"\xff" * 7 + bytes(status[1].data[-1:])), status[2]])
    hub.inject([frame(codec.can_id(1036, 20), b"\x00\xc0")])
    assert device.poll() == []
    health = device.health
    assert health.crc_errors == 1
    assert health.extra == {"unknown_type": 1, "node_error": 1, "foreign_commands": 1, "bus_error_frames": 0, "send_errors": 0, "bus_malformed_lines": 0, "bus_adapter_refusals": 0}


@pytest.mark.parametrize(
    ("channels", "device_keys", "key", "fragment"),
    [
        ({"motor1": {"index": [20]}}, {}, "channels.motor1.index", "beyond RawCommand's 20 ESCs (0-19)"),
        ({"motor1": {"index": [0]}, "motor2": {"index": [0]}}, {}, "channels.motor2.index", "already used by channel 'motor1'"),
        ({"motor1": {"index": [0, 1]}}, {}, "channels.motor1.index", "drives one ESC"),
        ({"motor1": {"index": [0], "unit": "rad"}}, {}, "channels.motor1.unit", "is in 'us'"),
        (None, {"node_id": 0}, "devices.esc.node_id", ""),
        (None, {"node_id": 128}, "devices.esc.node_id", ""),
    ],
)
def test_load_time_errors_name_the_key(channels, device_keys, key, fragment) -> None:
    with pytest.raises(ConfigError) as info:
        esc_rig(channels, **device_keys)
    assert key in str(info.value) and fragment in str(info.value) and "\n" not in str(info.value)


def test_exports_name_the_command_and_telemetry_channels() -> None:
    rig = esc_rig({"motor1": {"index": [0]}})
    specs = {s.name: s for s in rig.device_exports("esc")}
    assert (specs["motor1"].direction, specs["motor1"].unit, specs["motor1"].safe) == ("command", "us", 1000.0)
    assert {n: s.unit for n, s in specs.items() if s.direction == "sensor"} == {
        "esc.motor1_speed": "rad/s", "esc.motor1_voltage": "V", "esc.motor1_current": "A",
        "esc.motor1_temperature": "K", "esc.motor1_error_count": "1"}


def test_one_silent_esc_on_a_live_bus_stops_the_run_naming_it(tmp_path, monkeypatch) -> None:
    from drivers.dronecan_esc import emulator as esc_emulator
    from rig import session
    from rig.commands.run import build_experiment

    rig_path = ROOT / "rigs" / "gimbal-quad-dronecan.toml"
    cfg, doc = config.load(rig_path, ["experiment.hold.duration_s=1.0"])
    emulated = config.read_document(rig_path)
    del emulated["channels"]["motor4"], emulated["limits"]["motor4"]  # the bus has no ESC 3: its node never talks
    three = config.from_document(emulated)
    original = esc_emulator.from_rig
    monkeypatch.setattr(esc_emulator, "from_rig", lambda rig, name, world, clock_s: original(three, name, world, clock_s))
    summary = session.run(cfg, doc, build_experiment("hold", cfg), "lockstep", str(tmp_path / "silent.mcap"))
    assert summary.stop_reason == "device_stale"
    assert summary.stop_detail == "esc: motor4 (ESC 3) silent for more than stale_ms 100"
    assert 0.09 <= summary.duration_s <= 0.12  # the other three ESCs kept the device itself fresh until then


def test_a_bus_off_costs_the_escs_their_commands_counted_by_the_esc_alone_and_listed_by_rig_info(tmp_path, capsys) -> None:
    """50 ms bus-off in a 500-Hz lockstep hold: the ESC device loses exactly its 25 RawCommands; the encoders on the
    same bus, which sent nothing then, lose none (a bus-wide sum would give them 25 each); `rig info` lists it."""
    import json

    from rig.cli import main

    log = tmp_path / "bus-off.mcap"
    assert main(["run", "hold", "--rig", str(ROOT / "rigs" / "gimbal-quad-dronecan.toml"), "--out", str(log), "--json",
                 "--set", "experiment.hold.duration_s=1", "--fault", "can0.bus_off@0.2:0.05"]) == 0
    stats = json.loads(capsys.readouterr().out)["device_stats"]
    assert stats["esc"]["extra"]["send_errors"] == 25
    assert [stats[name]["extra"]["send_errors"] for name in ("enc_yaw", "enc_roll", "enc_pitch")] == [0, 0, 0]
    assert main(["info", str(log)]) == 0
    text = " ".join(capsys.readouterr().out.split())
    esc_line = next(part for part in text.split("device ") if part.startswith("esc:"))
    assert "send_errors 25," in esc_line and "bus_error_frames 0," in esc_line
