"""CANopen encoders: codec against golden frames and the canopen package (same EDS), fuzzed; device against emulator."""

from __future__ import annotations

import math
import threading
import time

import can
import canopen
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.canopen_encoder import codec
from drivers.canopen_encoder.device import from_rig as device_from_rig
from drivers.canopen_encoder.emulator import from_rig as emulator_from_rig
from drivers.sim_world import SimWorld
from rig import config, overrides
from rig.clock import VirtualClock
from rig.errors import ConfigError, DeviceError
from tests.runtime.test_dronecan import GIMBAL_QUAD, Bus
from tests.conftest import fuzz_examples

EDS = str(codec.EDS_PATH)
COUNT = 2 * math.pi / 4096
JOINTS = {"yaw": 1, "roll": 2, "pitch": 3}  # channel → node id


def encoder_rig(devices: dict | None = None, channels: dict | None = None, assignments: list[str] | None = None):
    """gimbal-quad with its three joint encoders on CANopen nodes 1-3 (500 Hz) instead of the I/O board."""
    doc = config.read_document(GIMBAL_QUAD)
    doc["buses"] = {"can0": {"transport": "socketcan", "port": "can0"}}
    for joint, node in JOINTS.items():
        doc["devices"][f"enc_{joint}"] = {"protocol": "canopen_encoder", "bus": "can0", "node_id": node, "rate_hz": 500.0,
                                          **(devices or {}).get(f"enc_{joint}", {})}
        doc["channels"][joint] = {"device": f"enc_{joint}", "unit": "rad", "counts_per_rev": 4096, "sign": 1,
                                  **(channels or {}).get(joint, {})}
    doc["plant"]["initial_angles_rad"] = [0.4, 0.2, -0.25]  # the pendular gimbal swings from here, motors off
    return config.from_document(overrides.apply(doc, assignments or []))


def lockstep(rig=None, emulate: tuple[str, ...] = ("enc_yaw", "enc_roll", "enc_pitch"), name: str = "enc_roll"):
    rig = rig or encoder_rig()
    clock = VirtualClock()
    hub = Bus(clock)
    world = SimWorld.from_spec(rig.plant, 0.001)
    emulators = {d: emulator_from_rig(rig, d, world, clock.now_s) for d in emulate}
    for emulator in emulators.values():
        hub.bus.attach(emulator)
    device = device_from_rig(rig, name, hub.bus.endpoint(), clock.now_ns)
    return clock, hub, world, emulators, device


# -- codec: golden frames, canopen's own PDO/NMT/SDO encoding from the same EDS ------------------
def hexed(frame: can.Message) -> tuple[int, str]:
    return frame.arbitration_id, bytes(frame.data).hex()


def test_golden_frames_derived_from_cia_301() -> None:
    od = codec.load_od(2)
    layout = codec.PdoLayout.from_od(od)
    assert (layout.cob_id, layout.size) == (0x182, 6)
    assert hexed(codec.tpdo(layout, {codec.POSITION: 0x123456, codec.SPEED: -2})) == (0x182, "563412" "00" "feff")
    assert hexed(codec.nmt(codec.NMT_START, 2)) == (0x000, "0102")
    assert hexed(codec.heartbeat(2, codec.PRE_OPERATIONAL)) == (0x702, "7f")
    assert hexed(codec.sdo_upload_request(2, 0x6001, 0)) == (0x602, "40016000" "00000000")
    assert hexed(codec.sdo_upload_reply(2, 0x6001, 0, (4096).to_bytes(4, "little"))) == (0x582, "43016000" "00100000")
    timer = od.get_variable(0x1800, 5)
    assert hexed(codec.sdo_download_request(2, timer, 2)) == (0x602, "2b001805" "02000000")  # 2 bytes: n = 2
    assert hexed(codec.sdo_abort(2, 0x6004, 0, codec.ABORT_READ_ONLY)) == (0x582, "80046000" "02000106")


@pytest.fixture
def virtual_bus(request):
    """A canopen Network and a raw tap on one python-can virtual channel (threads of this process)."""
    channel = f"rig-{request.node.name}"
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.02  # its receive thread's poll period: the 1-s default makes each teardown wait 1 s
    network.connect(interface="virtual", channel=channel)
    tap = can.Bus(interface="virtual", channel=channel)
    yield network, tap, channel
    network.disconnect()
    tap.shutdown()


@pytest.mark.parametrize(("position", "speed"), [(0, 0), (0x123456, -2), (0xFFFFFF, 32767), (7, -32768)])
def test_tpdo_is_byte_equal_to_a_canopen_local_node_with_the_same_eds(virtual_bus, position, speed) -> None:
    network, tap, _ = virtual_bus
    local = canopen.LocalNode(2, EDS)
    network.add_node(local)
    local.tpdo.read(from_od=True)
    pdo = local.tpdo[1]
    pdo["Position value"].raw = position
    pdo["Speed value.Speed value channel 1"].raw = speed
    pdo.transmit()
    theirs = tap.recv(1.0)
    ours = codec.tpdo(codec.PdoLayout.from_od(codec.load_od(2)), {codec.POSITION: position, codec.SPEED: speed})
    assert hexed(ours) == hexed(theirs)
    assert codec.HostDecoder(2, codec.PdoLayout.from_od(codec.load_od(2))).feed([theirs]) == [codec.Tpdo(position, speed)]


def test_a_canopen_remote_node_drives_and_reads_our_emulated_node(virtual_bus) -> None:
    network, tap, channel = virtual_bus
    rig = encoder_rig()
    clock = VirtualClock()
    world = SimWorld.from_spec(rig.plant, 0.001)
    emulator = emulator_from_rig(rig, "enc_roll", world, clock.now_s)
    stop = threading.Event()
    wire: list[can.Message] = []

    bus = can.Bus(interface="virtual", channel=channel)  # joined before canopen sends its first request

    def serve() -> None:  # the emulated node on the virtual bus; also records what canopen sends
        while not stop.is_set():
            if (frame := bus.recv(0.01)) is not None:
                wire.append(frame)
                for reply in emulator.feed(frame):
                    bus.send(reply)
        bus.shutdown()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        remote = canopen.RemoteNode(2, EDS)
        network.add_node(remote)
        assert remote.sdo[0x6001].raw == 4096 and remote.sdo[0x6002].raw == 1 << 24
        remote.sdo[0x1800][5].raw = 2
        assert emulator.values[(0x1800, 5)] == 2
        od = codec.load_od(2)
        assert [hexed(f) for f in wire[:3]] == [hexed(codec.sdo_upload_request(2, 0x6001, 0)), hexed(codec.sdo_upload_request(2, 0x6002, 0)),
                                                hexed(codec.sdo_download_request(2, od.get_variable(0x1800, 5), 2))]
        with pytest.raises(canopen.SdoAbortedError) as info:
            remote.sdo[0x6004].raw = 1  # read-only
        assert info.value.code == codec.ABORT_READ_ONLY
        remote.nmt.state = "OPERATIONAL"
        deadline = time.monotonic() + 1.0
        while emulator.state != codec.OPERATIONAL and time.monotonic() < deadline:
            time.sleep(0.001)
        assert hexed(wire[-1]) == hexed(codec.nmt(codec.NMT_START, 2))
        # our heartbeat and TPDO1, read by canopen
        remote.tpdo.read(from_od=True)
        remote.tpdo.subscribe()
        clock.sleep_until_ns(100_000_000)
        for frame in emulator.emit():  # heartbeat (operational) and TPDO1, both due at 100 ms
            tap.send(frame)
        assert remote.nmt.wait_for_heartbeat(1.0) == "OPERATIONAL"
        remote.tpdo[1].wait_for_reception(1.0)
        y = world.outputs(0.1)[1]
        assert remote.tpdo[1]["Position value"].raw == rig.channels["roll"].settings.angle_to_counts(y, 1 << 24)
    finally:
        stop.set()
        thread.join(1.0)


# -- decoders: random frames, batching ----------------------------------------------------------
frames_strategy = st.lists(st.tuples(st.integers(0, 0x7FF), st.binary(max_size=8), st.booleans()), max_size=40)


@settings(max_examples=fuzz_examples(300), deadline=None)
@given(frames_strategy, st.integers(1, 5))
def test_random_frames_give_events_or_typed_errors_in_any_batches(raw, batch) -> None:
    frames = [can.Message(arbitration_id=cid, data=data, is_extended_id=False, is_remote_frame=rtr and not data) for cid, data, rtr in raw]
    layout = codec.PdoLayout.from_od(codec.load_od(2))
    for make in (lambda: codec.HostDecoder(2, layout), lambda: codec.NodeDecoder(2)):
        whole, batched = make(), make()
        events = whole.feed(frames)
        assert events == [e for i in range(0, len(frames), batch) for e in batched.feed(frames[i:i + batch])]
        errors = [e for e in events if isinstance(e, codec.ParseError)]
        assert len(errors) == whole.stats.parse_errors and len(events) - len(errors) == whole.stats.events


def test_malformed_frames_for_the_node_are_typed_and_frames_of_others_ignored() -> None:
    decoder = codec.HostDecoder(2, codec.PdoLayout.from_od(codec.load_od(2)))
    frames = [(0x182, b"\x01\x02\x03"), (0x282, b"\x00" * 8), (0x702, b"\x42"), (0x702, b""), (0x582, b"\x00" * 8),
              (0x183, b"\x00" * 6), (0x703, b"\x05"), (0x080, b""), (0x000, b"\x01\x02")]
    events = decoder.feed(can.Message(arbitration_id=c, data=d, is_extended_id=False) for c, d in frames)
    assert [e.kind for e in events] == ["dlc", "unknown_cob", "bad_value", "dlc", "bad_value"]
    assert decoder.feed([can.Message(arbitration_id=0x182, data=b"\x00" * 6, is_extended_id=True)]) == []  # DroneCAN's


# -- device against emulator ----------------------------------------------------------------------
def test_open_configures_the_node_and_angles_match_the_plant_to_one_count() -> None:
    clock, _, world, emulators, device = lockstep()
    device.open()
    node = emulators["enc_roll"]
    assert node.state == codec.OPERATIONAL and node.values[(0x1800, 5)] == 2  # 500 Hz
    assert emulators["enc_yaw"].state == codec.PRE_OPERATIONAL  # NMT start went to node 2 only
    checked, previous = 0, None
    for k in range(501):  # 1 s of 2-ms loop cycles; the node sends its first TPDO1 as it starts, at 0
        t_ns = k * 2_000_000
        clock.sleep_until_ns(t_ns)
        for sample in device.poll():
            assert sample.t_rx_ns == t_ns
            y = world.outputs(t_ns * 1e-9)[1]
            assert abs(sample.values["roll"] - y) <= COUNT
            if previous is not None:
                assert sample.values["enc_roll.speed"] == pytest.approx((sample.raw["position"] - previous) / 0.002 * COUNT)
            previous = sample.raw["position"]
            checked += 1
    assert checked == 501 and device.health.samples == 501
    assert abs(world.outputs(1.0)[1] - 0.2) > 0.01  # the joint swung from its initial 0.2 rad
    assert device.health.parse_errors == 0 and device.health.stale == 0 and device.health.extra == {"bus_error_frames": 0, "send_errors": 0, "bus_malformed_lines": 0, "bus_adapter_refusals": 0}


def test_negative_angles_and_sign_come_back_through_the_wrapping_position() -> None:
    rig = encoder_rig(channels={"roll": {"sign": -1, "offset": 0.05}}, assignments=["plant.initial_angles_rad=[0.0, -0.3, 0.0]"])
    clock, _, world, _, device = lockstep(rig)
    device.open()
    clock.sleep_until_ns(2_000_000)
    *_, sample = device.poll()
    assert sample.values["roll"] == pytest.approx(world.outputs(0.002)[1], abs=COUNT)
    assert sample.raw["position"] == round(-(-0.3 - 0.05) / COUNT)  # sign −1: a positive count for a negative angle


def test_a_silent_node_fails_open_naming_device_and_node() -> None:
    _, _, _, _, device = lockstep(emulate=("enc_yaw",))
    with pytest.raises(DeviceError, match=r"enc_roll: CANopen node 2 did not answer SDO 0x6001\.0 within 50 ms"):
        device.open()


def test_a_resolution_other_than_the_channels_fails_open() -> None:
    _, _, _, _, device = lockstep(encoder_rig(channels={"roll": {"counts_per_rev": 2048}}))
    with pytest.raises(DeviceError, match=r"channels\.roll\.counts_per_rev: 2048, but encoder node 2 measures 4096"):
        device.open()


def test_lost_pdos_and_heartbeats_are_counted_once_per_silence() -> None:
    clock, hub, _, _, device = lockstep()
    device.open()
    clock.sleep_until_ns(100_000_000)
    device.poll()
    od = codec.load_od(2)
    hub.inject([codec.sdo_download_request(2, od.get_variable(0x1017, 0), 0)])  # another master: heartbeat off …
    hub.inject([codec.nmt(codec.NMT_STOP, 2)])  # … and the node stopped: no PDOs either
    for k in range(51, 300):
        clock.sleep_until_ns(k * 2_000_000)
        device.poll()
    health = device.health
    assert health.stale == 1 and health.extra == {"bus_error_frames": 0, "send_errors": 0, "bus_malformed_lines": 0, "bus_adapter_refusals": 0, "heartbeat_lost": 1}  # stale after 10 ms, lost after 3 × 100 ms


def test_a_rebooted_node_is_configured_and_started_again() -> None:
    clock, hub, _, emulators, device = lockstep()
    device.open()
    clock.sleep_until_ns(20_000_000)
    device.poll()
    hub.inject([codec.nmt(codec.NMT_RESET_NODE, 2)])  # e.g. a power glitch
    assert emulators["enc_roll"].state == codec.PRE_OPERATIONAL and emulators["enc_roll"].values[(0x1800, 5)] == 10
    device.poll()  # sees the boot-up message
    assert emulators["enc_roll"].state == codec.OPERATIONAL and emulators["enc_roll"].values[(0x1800, 5)] == 2
    clock.sleep_until_ns(40_000_000)
    assert len(device.poll()) == 11 and device.health.extra == {"bus_error_frames": 0, "send_errors": 0, "bus_malformed_lines": 0, "bus_adapter_refusals": 0, "boot_ups": 1}  # at 20 ms (started), then every 2 ms


def test_malformed_frames_on_the_bus_are_counted_not_fatal() -> None:
    clock, hub, _, _, device = lockstep()
    device.open()
    hub.inject([can.Message(arbitration_id=0x182, data=b"\x01", is_extended_id=False),
                can.Message(arbitration_id=0x282, data=b"\x00" * 8, is_extended_id=False),
                can.Message(arbitration_id=0x082, data=b"\x10\x81\x01\x00\x00\x00\x00\x00", is_extended_id=False)])
    assert device.poll() == []
    assert device.health.parse_errors == 2 and device.health.extra == {"bus_error_frames": 0, "send_errors": 0, "bus_malformed_lines": 0, "bus_adapter_refusals": 0, "emergencies": 1}


@pytest.mark.parametrize(
    ("devices", "channels", "key", "fragment"),
    [
        ({"enc_roll": {"node_id": 0}}, None, "devices.enc_roll.node_id", ""),
        ({"enc_roll": {"node_id": 128}}, None, "devices.enc_roll.node_id", ""),
        ({"enc_pitch": {"node_id": 2}}, None, "devices.enc_pitch.node_id", "node 2 on bus 'can0' is already device 'enc_roll'"),
        ({"enc_roll": {"rate_hz": 300.0}}, None, "devices.enc_roll.rate_hz", "not a whole number of ms"),
        (None, {"pitch": {"device": "enc_roll"}}, "devices.enc_roll", "exactly one channel, got 2"),
        (None, {"roll": {"unit": "deg"}}, "channels.roll.unit", "is in 'rad'"),
    ],
)
def test_load_time_errors_name_the_key(devices, channels, key, fragment) -> None:
    with pytest.raises(ConfigError) as info:
        encoder_rig(devices, channels)
    assert key in str(info.value) and fragment in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(("index", "sub", "code"), [(0x6001, 1, codec.ABORT_NO_SUBINDEX), (0x1017, 3, codec.ABORT_NO_SUBINDEX),
                                                     (0x1800, 200, codec.ABORT_NO_SUBINDEX), (0x2100, 0, codec.ABORT_NO_OBJECT)])
def test_an_sdo_naming_a_sub_index_the_object_lacks_is_aborted_and_changes_nothing(index, sub, code) -> None:
    """CiA 301: 0x06090011 for a sub-index a plain object does not have (canopen's ``get_variable`` returns the
    plain object for any sub-index: the upload raised ``KeyError``, the download said OK and changed nothing)."""
    _, _, _, emulators, _ = lockstep()
    node = emulators["enc_roll"]
    before = dict(node.values)
    requests = [codec.sdo_upload_request(2, index, sub),
                can.Message(arbitration_id=0x602, is_extended_id=False, data=bytes([0x2B, index & 0xFF, index >> 8, sub, 50, 0, 0, 0]))]
    for request in requests:
        assert [hexed(r) for r in node.feed(request) if r.arbitration_id == 0x582] == [hexed(codec.sdo_abort(2, index, sub, code))]
    assert node.values == before
