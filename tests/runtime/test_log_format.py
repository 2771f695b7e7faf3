"""The log format other tools read: Protobuf per sample, epoch log times, a schema version, the previous format still read."""

from __future__ import annotations

import math
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_protobuf.decoder import DecoderFactory

from rig import config, logread, rerunenv, session
from rig.commands.run import build_experiment
from rig.errors import LogError
from rig.protolog import field_table
from tests.conftest import ROOT, run_cli, run_cli_json

GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
LEGACY = ROOT / "tests" / "runtime" / "data" / "helicopter-sweep-v1.mcap"  # the reference log as rig wrote it before Protobuf


@pytest.fixture(scope="module")
def gimbal_log(tmp_path_factory) -> tuple[Path, int, int]:
    """A 1-s hold on the gimbal (500 Hz loop, Razor IMU at 100 Hz): every kind of channel; (path, before, after) epoch ns."""
    cfg, doc = config.load(GIMBAL_QUAD, ["experiment.hold.duration_s=1.0"])
    out = tmp_path_factory.mktemp("format") / "hold.mcap"
    before = time.time_ns()
    session.run(cfg, doc, build_experiment("hold", cfg), "lockstep", str(out))
    return out, before, time.time_ns()


def _decoded(path: Path) -> dict[str, list]:
    """Every message of every channel, decoded by mcap-protobuf-support (not rig's reader): topic → [(log_time, message)]."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, proto in reader.iter_decoded_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, proto))
    return out


def test_every_channel_decodes_with_an_independent_reader_to_the_values_rig_reads(gimbal_log) -> None:
    path, before, after = gimbal_log
    log = logread.read(path)
    assert log.columnar and log.version == 2 and log.meta("log_format")["schema_version"] == 2
    decoded = _decoded(path)
    assert set(decoded) == set(log.channels)
    with open(path, "rb") as f:
        channels = {c.topic: c for c in make_reader(f).get_summary().channels.values()}
    origin = log.meta("clock")["origin_epoch_ns"]
    assert before <= origin <= after  # wall-clock epoch time of the run's t = 0 (lockstep: the run's virtual t = 0)
    checked = 0
    for topic, messages in decoded.items():
        ours = log.channel(topic)
        assert len(messages) == ours.rows == ours.message_count > 0, topic
        t_ns = ours.times_ns()
        assert [t for t, _ in messages] == (origin + t_ns).tolist(), topic  # log_time = origin + t_ns, per message
        kind = messages[0][1].DESCRIPTOR.full_name
        if kind == "foxglove.Log":
            assert [m.name for _, m in messages] == ours.column("kind").tolist()
            assert [m.message for _, m in messages] == ours.column("message").tolist()
            assert [m.timestamp.ToNanoseconds() for _, m in messages] == (origin + t_ns).tolist()
            assert {m.level for _, m in messages} <= {2, 3, 4}  # INFO, WARNING, ERROR
            checked += 3
        elif kind == "foxglove.FrameTransform":
            for axis in "xyzw":
                np.testing.assert_array_equal([getattr(m.rotation, axis) for _, m in messages], ours.column(f"rotation.{axis}"))
            norms = [math.hypot(m.rotation.x, m.rotation.y, m.rotation.z, m.rotation.w) for _, m in messages]
            np.testing.assert_allclose(norms, 1.0, atol=1e-12)
            checked += 4
        else:  # a rig channel: its field table in the channel metadata maps field numbers to rig names
            table = field_table(channels[topic].metadata)
            for fd in messages[0][1].DESCRIPTOR.fields:
                name, jtype = table[fd.number - 1][:2]
                theirs = [list(getattr(m, fd.name)) if jtype == "array" else getattr(m, fd.name) for _, m in messages]
                mine = ours.column(name)
                if jtype == "array":
                    assert [list(r) for r in mine] == theirs, (topic, name)
                elif jtype == "number":
                    np.testing.assert_array_equal(np.asarray(theirs, float), mine.astype(float), err_msg=f"{topic} {name}")
                else:
                    assert mine.tolist() == theirs, (topic, name)
                checked += 1
    assert checked > 60


def test_attitude_transforms_follow_the_encoders_and_the_imu(gimbal_log) -> None:
    log = logread.read(gimbal_log[0])
    sensors = log.channel("/sensors")
    chain = ["/tf/gimbal/yaw", "/tf/gimbal/yaw/roll", "/tf/gimbal/yaw/roll/pitch"]  # rigs/gimbal-quad.toml joint_order zxy
    for topic, joint, axis in zip(chain, ("yaw", "roll", "pitch"), "zxy"):
        tf = log.channel(topic)
        angle = sensors.column(f"{joint}_rad")
        np.testing.assert_array_equal(tf.times_ns(), sensors.times_ns())
        np.testing.assert_allclose(tf.column(f"rotation.{axis}"), np.sin(angle / 2), atol=1e-15)
        np.testing.assert_allclose(tf.column("rotation.w"), np.cos(angle / 2), atol=1e-15)
    parents = [log.channel(t).column("parent_frame_id")[0] for t in chain]
    assert parents == ["world", "yaw", "roll"]
    imu = log.channel("/tf/imu/accel")  # sensors_calibrated Razor: the tilt its accelerometer sees
    ax, ay, az = (sensors.column(f"imu.accel_{c}_m_s2") for c in "xyz")
    finite = np.isfinite(ax)
    assert imu.rows == int(finite.sum()) < sensors.rows  # no transform before the IMU's first sample
    roll = np.arctan2(-ay[finite], -az[finite])
    pitch = np.arctan2(ax[finite], np.hypot(ay[finite], az[finite]))
    # q = q_y(pitch) q_x(roll): w = cos(p/2) cos(r/2)
    np.testing.assert_allclose(imu.column("rotation.w"), np.cos(pitch / 2) * np.cos(roll / 2), atol=1e-12)


def test_field_units_are_in_the_schema_comments_and_the_channel_metadata(gimbal_log) -> None:
    with open(gimbal_log[0], "rb") as f:
        summary = make_reader(f).get_summary()
    channel = next(c for c in summary.channels.values() if c.topic == "/sensors")
    fds = FileDescriptorSet.FromString(summary.schemas[channel.schema_id].data)
    comments = {loc.path[-1]: loc.leading_comments for loc in fds.file[0].source_code_info.location}
    fields = list(fds.file[0].message_type[0].field)
    yaw = next(i for i, f in enumerate(fields) if f.name == "yaw_rad")
    assert "[rad]" in comments[yaw]
    table = {name: unit for name, _, unit, _ in field_table(channel.metadata)}
    assert table["yaw_rad"] == "rad" and table["imu.gyro_x_rad_s"] == "rad/s" and table["t_ns"] == "ns"
    assert next(f for f in fields if f.json_name == "imu.gyro_x_rad_s").name == "imu_gyro_x_rad_s"


def test_a_bracket_in_a_description_that_is_not_a_unit_gives_no_unit(gimbal_log) -> None:
    """The first bracketed word was taken as the unit: the hold's errors, "wrapped to [−π, π) [rad]", had unit "−π,",
    and /commands' saturated, "clamped by [limits]", had "limits"."""
    with open(gimbal_log[0], "rb") as f:
        channels = {c.topic: c for c in make_reader(f).get_summary().channels.values()}
    hold = {name: unit for name, _, unit, _ in field_table(channels["/experiment/hold"].metadata)}
    commands = {name: unit for name, _, unit, _ in field_table(channels["/commands"].metadata)}
    assert [hold[f"{axis}_error_rad"] for axis in ("roll", "pitch", "yaw")] == ["rad"] * 3
    assert commands["saturated"] == "" and commands["t_ns"] == "ns" and commands["motor1_us"] == "us"


def test_the_previous_format_still_reads(capsys) -> None:
    log = logread.read(LEGACY)
    assert log.version == 1 and not log.columnar and log.finalized and log.damage is None
    sensors = log.channel("/sensors")
    assert sensors.rows == len(sensors.column("elevation_rad")) == len(sensors.times_ns()) > 1000
    assert sensors.times_ns()[0] == 0  # run-relative, as that format had it
    assert [r["kind"] for _, r in log.channel("/events").messages][0] == "start"
    result = run_cli_json(capsys, "identify", LEGACY)
    assert result["model"]["params"]["k"] > 0


def test_a_log_of_a_newer_format_is_refused_in_one_line(tmp_path, capsys) -> None:
    path = tmp_path / "future.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="rig 9")
        writer.add_metadata("log_format", {"schema_version": "3"})
        writer.finish()
    with pytest.raises(LogError, match=r"log format version 3 is newer than this rig reads \(versions 1–2\)"):
        logread.read(path)
    code, _, err = run_cli(capsys, "info", path)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "version 3" in err


def _rerun(*args: str) -> subprocess.CompletedProcess:
    rerun = rerunenv.cli()
    if rerun is None:
        pytest.skip("rerun CLI (rerun-sdk) not installed")
    return subprocess.run([str(rerun), *args], capture_output=True, text=True, env=rerunenv.quiet_env(), timeout=120)


def rrd_columns(path: Path) -> dict[str, dict[str, list]]:
    """entity path → component column → the Arrow type (first) and every row's values, read with rerun's own Python API."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        entity = out.setdefault(str(batch.schema.metadata[b"rerun:entity_path"].decode()), {})
        for name in (n for n in batch.schema.names if ":" in n):  # components, not the time columns
            column = entity.setdefault(name, [batch.schema.field(name).type])
            column.extend(batch.column(name).to_pylist())
    return out


def test_a_log_of_a_run_that_failed_before_its_first_cycle_reads(tmp_path, capsys, monkeypatch) -> None:
    """The devices opened, then the experiment failed as it bound, before the first cycle: the finalized log has no
    cycle's rows on any rig channel (``/commands`` has the one of the devices' close), yet its columns read (empty),
    `rig info` lists 0 samples, `rig replay` says in one
    line there is nothing to replay, and `rig report` writes its page with every figure listed as not drawn."""
    cfg, doc = config.load(GIMBAL_QUAD, [])
    experiment = build_experiment("hold", cfg)

    def failing_bind(control) -> None:
        raise RuntimeError("failed before the first cycle")

    monkeypatch.setattr(experiment, "bind", failing_bind)
    out = tmp_path / "no-cycles.mcap"
    with pytest.raises(RuntimeError, match="before the first cycle"):
        session.run(cfg, doc, experiment, "lockstep", str(out))
    log = logread.read(out)
    assert log.finalized and log.damage is None and log.columnar  # read from its columnar copy
    assert {len(ch.times_ns()) for topic, ch in log.channels.items() if topic not in ("/events", "/commands")} == {0}
    assert log.channel("/commands").column("closing").tolist() == [True]
    assert log.channel("/sensors").column("imu.accel_x_m_s2").dtype == np.float64  # empty, of its field's type
    samples = {c["topic"]: c["samples"] for c in run_cli_json(capsys, "info", out)["channels"]}
    assert samples.pop("/events") == 3 and samples.pop("/commands") == 1  # the exception, outputs_safe and the stop; the close
    assert set(samples.values()) == {0}
    code, _, err = run_cli(capsys, "replay", out)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "nothing to replay" in err
    report = run_cli_json(capsys, "report", out, "--out", tmp_path / "report")
    assert report["figures"] == [] and (tmp_path / "report" / "index.html").exists()
    assert "no cycles" in report["skipped"]["time-histories"] and "no cycles" in report["skipped"]["loop-timing"]


def test_rerun_converts_the_log_to_typed_fields_text_logs_and_transforms(gimbal_log, tmp_path) -> None:
    path = gimbal_log[0]
    rrd = tmp_path / "hold.rrd"
    converted = _rerun("mcap", "convert", str(path), "-o", str(rrd))
    assert converted.returncode == 0, converted.stderr
    assert _rerun("rrd", "verify", str(rrd)).returncode == 0
    log = logread.read(path)
    columns = rrd_columns(rrd)
    sensors = columns["/sensors"]["rig.Sensors:message"]
    struct = sensors[0].value_type
    assert str(struct.field("yaw_rad").type) == "double" and str(struct.field("t_ns").type) == "int64"  # typed, not McapMessage:data
    rows = sorted((r for batch in sensors[1:] for r in batch), key=lambda r: r["t_ns"])
    np.testing.assert_array_equal([r["yaw_rad"] for r in rows], log.channel("/sensors").column("yaw_rad"))
    assert [r["imu_gyro_x_rad_s"] for r in rows][-1] == log.channel("/sensors").column("imu.gyro_x_rad_s")[-1]
    texts = [t for batch in columns["/events"]["TextLog:text"][1:] for t in batch]
    assert texts == log.channel("/events").column("message").tolist()
    assert "Transform3D:quaternion" in columns["/tf/gimbal/yaw"]


@pytest.mark.parametrize("layout, log_of", [("gimbal", "gimbal"), ("helicopter", "reference")])
def test_the_foxglove_layouts_plot_fields_a_fresh_log_has(layout, log_of, gimbal_log) -> None:
    import json

    path = gimbal_log[0] if log_of == "gimbal" else ROOT / "logs" / "helicopter-sweep.mcap"
    config = json.loads((ROOT / "foxglove" / f"{layout}.json").read_text())["configById"]
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    fields = {}  # topic → the Protobuf field names Foxglove's message paths use
    for channel in summary.channels.values():
        fds = FileDescriptorSet.FromString(summary.schemas[channel.schema_id].data)
        message = next(m for f in fds.file for m in f.message_type if f"{f.package}.{m.name}" == summary.schemas[channel.schema_id].name)
        fields[channel.topic] = {fd.name for fd in message.field}
    paths = [p["value"] for panel in config.values() for p in panel.get("paths", [])]
    assert len(paths) >= 8
    for value in paths:
        topic, _, field = value.rpartition(".")
        assert field in fields[topic], value
    assert next(p for k, p in config.items() if k.startswith("RosOut!"))["topicToRender"] == "/events"


def test_rig_info_prints_bracketed_text_of_the_log_as_it_is(tmp_path, capsys, monkeypatch) -> None:
    """rich took "[run]" in a path and "[safety]" in a stop detail for markup and dropped them."""
    from tests.conftest import edited_log

    monkeypatch.setenv("COLUMNS", "1000")  # rich wraps at the terminal's width, inside a long path too

    folder = tmp_path / "[run]"
    folder.mkdir()
    detail = "no cycle for 41.0 ms: a busy machine stalls a loop too: [safety] loop_stall_ms sets the limit"
    log = edited_log(ROOT / "logs" / "helicopter-staircase.mcap", folder / "s.mcap", "summary",
                     lambda summary: summary.update(stop_reason="loop_stall", stop_detail=detail))
    code, out, _ = run_cli(capsys, "info", log)
    assert code == 0 and out.startswith(f"{log}  duration") and f"stop: loop_stall ({detail})" in out
