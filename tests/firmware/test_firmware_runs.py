"""The C firmware serving whole runs: selected per rig (``[devices.ioboard] emulator = "firmware"``), bit-identical to the
Python emulator in lockstep, over ptys in an emulated run; and every bench's rig file fits the real board's INFO."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.ioboard.device import from_rig as device_from_rig
from drivers.ioboard.emulator import from_rig as emulator_from_rig
from drivers.ioboard.firmware_sim import FirmwareBoardEmulator
from drivers.sim_world import SimWorld
from drivers.transport import LoopbackLink
from rig import config, logread
from rig.clock import VirtualClock
from rig.errors import ConfigError
from tests.conftest import ROOT, firmware_build, run_cli_json, stall_tolerant

QUAD = ROOT / "rigs" / "gimbal-quad.toml"
BOARD_RIGS = sorted(p for p in (ROOT / "rigs").glob("*.toml") if 'protocol = "ioboard"' in p.read_text())
FIRMWARE = ("--set", "devices.ioboard.emulator=firmware")


@pytest.fixture(autouse=True)
def built() -> None:
    firmware_build()


@pytest.mark.parametrize("rig", BOARD_RIGS, ids=lambda p: p.stem)
def test_every_bench_fits_the_firmware_board_and_configures_every_output(rig) -> None:
    cfg, _ = config.load(rig, ["devices.ioboard.emulator=firmware"])
    clock = VirtualClock()
    world = SimWorld.from_spec(cfg.plant, 0.001)
    emulator = emulator_from_rig(cfg, "ioboard", world, clock.now_s)
    assert isinstance(emulator, FirmwareBoardEmulator)
    device = device_from_rig(cfg, "ioboard", LoopbackLink(emulator, clock), clock.now_ns)
    device.open()  # a channel the board cannot serve would raise DeviceError here, naming it
    slots = {slot for ch in cfg.channels.values() if ch.device == "ioboard" and ch.settings.kind != "encoder" for slot in ch.settings.index}
    assert {i for i, c in enumerate(emulator.output_configs) if c is not None} == slots
    assert emulator.watchdog_s == pytest.approx(cfg.devices["ioboard"].settings.watchdog_ms / 1000)


def test_lockstep_hold_is_bit_identical_with_the_python_and_the_firmware_board(capsys, tmp_path) -> None:
    logs = {}
    for kind in ("python", "firmware"):
        logs[kind] = tmp_path / f"{kind}.mcap"
        summary = run_cli_json(capsys, "run", "hold", "--rig", QUAD, "--backend", "lockstep", "--out", logs[kind],
                               "--set", f"devices.ioboard.emulator={kind}", "--set", "experiment.duration_s=2",
                               "--set", "plant.initial_angles_rad=[0.17, 0.17, 0.17]")
        assert summary["stop_reason"] == "completed"
    a, b = logread.read(logs["python"]), logread.read(logs["firmware"])
    for axis in ("roll_rad", "pitch_rad", "yaw_rad"):
        assert np.array_equal(a.channel("/sensors").column(axis), b.channel("/sensors").column(axis)), axis
    counts = b.channel("/devices/ioboard/sample").column("counts")
    assert np.array_equal(a.channel("/devices/ioboard/sample").column("counts"), counts)
    assert np.abs(counts).max() > 100  # the joints moved: ~10° of 4096 counts/rev went through the C decoder


def test_an_emulated_hold_runs_against_the_firmware_over_ptys(capsys, tmp_path) -> None:
    summary = run_cli_json(capsys, "run", "hold", "--rig", QUAD, "--backend", "emulated", "--out", tmp_path / "run.mcap",
                           *FIRMWARE, "--set", "experiment.duration_s=1", *stall_tolerant(QUAD))
    assert summary["stop_reason"] == "completed"
    board = summary["device_stats"]["ioboard"]
    assert board["samples"] > 100 and board["crc_errors"] == board["parse_errors"] == 0


def test_an_unknown_emulator_is_refused_naming_the_key() -> None:
    with pytest.raises(ConfigError) as info:
        config.load(QUAD, ["devices.ioboard.emulator='verilog'"])
    assert "devices.ioboard.emulator" in str(info.value) and "\n" not in str(info.value)
