"""The rerun view of a run: `rig view LOG` and `rig run --view` give the same entities, and the recordings verify."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from rig import logread, rerunenv
from tests.conftest import ROOT, run_cli
from tests.runtime.test_log_format import rrd_columns

GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"


def _verify(rrd) -> None:
    rerun = rerunenv.cli()
    if rerun is None:
        pytest.skip("rerun CLI (rerun-sdk) not installed")
    result = subprocess.run([str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, env=rerunenv.quiet_env(), timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.fixture(scope="module")
def viewed_run(tmp_path_factory):
    """A 1-s gimbal hold run with --view and no display: the live recording lands next to the log."""
    folder = tmp_path_factory.mktemp("view")
    out = folder / "hold.mcap"
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("DISPLAY", raising=False)
        mp.delenv("WAYLAND_DISPLAY", raising=False)
        from rig.cli import main

        assert main(["run", "hold", "--rig", str(GIMBAL_QUAD), "--set", "experiment.hold.duration_s=1.0", "--out", str(out), "--view"]) == 0
    return out, out.with_suffix(".rrd")


def test_the_live_view_without_a_display_writes_a_recording_next_to_the_log(viewed_run) -> None:
    out, live = viewed_run
    assert live.exists()
    _verify(live)
    columns = rrd_columns(live)
    log = logread.read(out)
    for entity in ("/sensors/yaw_rad", "/sensors/imu.gyro_x_rad_s", "/commands/motor1_us", "/loop/timing/start_error_ns",
                   "/experiment/hold/roll_ref_rad"):
        assert "Scalars:scalars" in columns[entity], entity
    yaw = [v for batch in columns["/sensors/yaw_rad"]["Scalars:scalars"][1:] for v in batch]
    np.testing.assert_array_equal(yaw, log.channel("/sensors").column("yaw_rad"))
    assert [t for b in columns["/events"]["TextLog:text"][1:] for t in b] == log.channel("/events").column("message").tolist()
    assert "Transform3D:quaternion" in columns["/attitude/gimbal/yaw/roll/pitch"]  # encoders …
    assert "Transform3D:quaternion" in columns["/attitude/imu/accel"]  # … and the IMU, side by side
    assert "Boxes3D:half_sizes" in columns["/attitude/gimbal/yaw/roll/pitch/body"]


def test_rig_view_of_the_log_has_the_live_views_layout(viewed_run, tmp_path, capsys) -> None:
    out, live = viewed_run
    rrd = tmp_path / "after.rrd"
    code, stdout, err = run_cli(capsys, "view", out, "--rrd", rrd)
    assert code == 0 and str(rrd) in stdout, err
    _verify(rrd)
    after, during = rrd_columns(rrd), rrd_columns(live)
    assert {e for e in after if not e.startswith("/__")} == {e for e in during if not e.startswith("/__")}
    code, _, err = run_cli(capsys, "view", out, "--rrd", rrd)
    assert code == 2 and "already exists" in err


def test_rig_view_refuses_the_previous_format_in_one_line(tmp_path, capsys) -> None:
    code, _, err = run_cli(capsys, "view", ROOT / "tests" / "runtime" / "data" / "helicopter-sweep-v1.mcap", "--rrd", tmp_path / "x.rrd")
    assert code == 2 and "version 1" in err and len(err.strip().splitlines()) == 1


def test_rig_view_of_a_cut_log_says_it_is_damaged(tmp_path, capsys) -> None:
    cut = tmp_path / "cut.mcap"
    data = (ROOT / "logs" / "gimbal-hold.mcap").read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    code, stdout, err = run_cli(capsys, "view", cut, "--rrd", tmp_path / "cut.rrd")
    assert code == 0, err
    assert stdout.splitlines()[0] == f"log damaged: {logread.read(cut).damage}; the recording holds what could be read"
    assert (tmp_path / "cut.rrd").stat().st_size > 1000


def rrd_times(path, entity: str, timeline: str) -> list[int]:
    """Every row's ``timeline`` [ns] of ``entity`` in a recording, read with rerun's own Python API."""
    from rerun.chunk import RrdReader

    out: list[int] = []
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        if batch.schema.metadata[b"rerun:entity_path"].decode() == entity and timeline in batch.schema.names:
            out += batch.column(timeline).cast("int64").to_pylist()
    return out


@pytest.mark.parametrize("damaged", [False, True])
def test_rig_views_log_time_is_the_logs_to_the_nanosecond_even_without_its_clock_record(tmp_path, capsys, damaged) -> None:
    """The clock record failing its checksum put every log_time at 1970 (the view took the origin from that record
    alone, the reader has it from the messages too); and epoch ns went through float seconds (~0.3 µs off)."""
    source = ROOT / "logs" / "helicopter-staircase.mcap"
    log = tmp_path / "s.mcap"
    data = bytearray(source.read_bytes())
    if damaged:
        data[data.find(b"origin_utc") + 3] ^= 1
    log.write_bytes(bytes(data))
    assert ("clock" in logread.read(log).metadata) != damaged
    rrd = tmp_path / "s.rrd"
    code, _, err = run_cli(capsys, "view", log, "--rrd", rrd)
    assert code == 0, err
    intact = logread.read(source)
    t_ns = intact.channel("/sensors").column("t_ns").astype(np.int64)
    expected = (intact.meta("clock")["origin_epoch_ns"] + t_ns).tolist()
    assert rrd_times(rrd, "/sensors/elevation_rad", "log_time") == expected
    assert rrd_times(rrd, "/sensors/elevation_rad", "t") == t_ns.tolist()


def test_a_run_that_fails_to_start_leaves_an_earlier_live_recording_as_it_was(tmp_path, capsys, monkeypatch) -> None:
    """The live view saved straight to LOG.rrd before the devices opened: a bench run whose port was missing replaced
    a 4.9-MB recording with a 3-kB stub under --overwrite (the log beside it was kept), and without --overwrite left a
    stub that the next run refused. It now records under a temporary name, published with the log."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out, rrd = tmp_path / "keep.mcap", tmp_path / "keep.rrd"
    out.write_bytes(b"an earlier log")
    rrd.write_bytes(b"an earlier recording")
    code, _, err = run_cli(capsys, "run", "hold", "--rig", GIMBAL_QUAD, "--backend", "bench", "--out", out, "--view", "--overwrite",
                           "--set", f"devices.ioboard.port={tmp_path / 'no-such-port'}")
    assert code == 2 and "cannot open serial port" in err
    assert out.read_bytes() == b"an earlier log" and rrd.read_bytes() == b"an earlier recording"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.mcap", "keep.rrd"]  # no temporary file left


def test_rig_view_without_rrd_does_not_name_rrd_when_the_recording_exists(tmp_path, capsys, monkeypatch) -> None:
    """It refused LOG.rrd as "--rrd …: already exists" though no --rrd was given."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    log = tmp_path / "hold.mcap"
    log.write_bytes((ROOT / "logs" / "gimbal-hold.mcap").read_bytes())
    log.with_suffix(".rrd").write_bytes(b"earlier")
    code, _, err = run_cli(capsys, "view", log)
    assert code == 2 and err.strip() == (f"rig view: error: the recording next to LOG, {log.with_suffix('.rrd')}: already exists "
                                         "(give --overwrite to replace it)")
