"""The C firmware serving whole runs: selected per rig (``[devices.ioboard] emulator = "firmware"``), bit-identical to the
Python emulator in lockstep, over ptys in an emulated run; every bench's rig file fits the real board's INFO; and the
firmware's tests again on the library built with the sanitizers."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import numpy as np
import pytest

from drivers.ioboard.device import from_rig as device_from_rig
from drivers.ioboard.emulator import from_rig as emulator_from_rig
from drivers.ioboard import codec, firmware_sim
from drivers.ioboard.firmware_sim import FirmwareBoardEmulator
from drivers.sim_world import SimWorld
from drivers.transport import LoopbackLink
from rig import config, logread
from rig.clock import VirtualClock
from rig.errors import ConfigError
from tests.conftest import HELICOPTER, ROOT, firmware_build, run_cli_json, stall_tolerant

QUAD = ROOT / "rigs" / "gimbal-quad.toml"
BOARD_RIGS = sorted(p for p in (ROOT / "rigs").glob("*.toml") if 'protocol = "ioboard"' in p.read_text())
FIRMWARE = ("--set", "devices.ioboard.emulator=firmware")


@pytest.fixture(autouse=True)
def built() -> None:
    firmware_build()


def firmware_board(rig, *settings: str):
    """(rig, clock, emulator, device) of ``rig``'s I/O board served by the firmware in lockstep."""
    cfg, _ = config.load(rig, ["devices.ioboard.emulator=firmware", *settings])
    clock = VirtualClock()
    world = SimWorld.from_spec(cfg.plant, 0.001)
    emulator = emulator_from_rig(cfg, "ioboard", world, clock.now_s)
    assert isinstance(emulator, FirmwareBoardEmulator)
    return cfg, clock, emulator, device_from_rig(cfg, "ioboard", LoopbackLink(emulator, clock), clock.now_ns)


@pytest.mark.parametrize("rig", BOARD_RIGS, ids=lambda p: p.stem)
def test_every_bench_fits_the_firmware_board_and_configures_every_output(rig) -> None:
    cfg, _, emulator, device = firmware_board(rig)
    device.open()  # a channel the board cannot serve would raise DeviceError here, naming it
    slots = {slot for ch in cfg.channels.values() if ch.device == "ioboard" and ch.settings.kind != "encoder" for slot in ch.settings.index}
    assert {i for i, c in enumerate(emulator.output_configs) if c is not None} == slots
    assert emulator.watchdog_s == pytest.approx(cfg.devices["ioboard"].settings.watchdog_ms / 1000)


def test_boards_in_one_process_keep_their_own_state() -> None:
    """Each emulator is a board of its own in the one library (``sim_select``): two run interleaved, exchange by
    exchange, give what each gives alone — counts, device clock, watchdog."""
    rigs = {"gimbal": (QUAD, "plant.initial_angles_rad=[0.17, -0.1, 0.05]", "devices.ioboard.watchdog_ms=40"),
            "helicopter": (HELICOPTER, "devices.ioboard.watchdog_ms=250")}

    def readings(names: list[str]) -> dict[str, list]:
        boards = {name: firmware_board(*rigs[name])[1:] for name in names}
        for _, _, device in boards.values():
            device.open()
        seen: dict[str, list] = {name: [] for name in names}
        for k in range(1, 40):
            for name, (clock, emulator, device) in boards.items():
                clock.sleep_until_ns(k * 7_000_000)
                device.begin_cycle()
                (sample,) = device.poll()
                seen[name].append((tuple(sample.raw["counts"]), sample.t_device_ns, emulator.watchdog_s))
        return seen

    alone = {name: readings([name])[name] for name in rigs}
    together = readings(list(rigs))
    assert together == alone
    assert alone["gimbal"][-1][0] != alone["helicopter"][-1][0] and alone["gimbal"][0][0] != (0, 0, 0)
    assert (alone["gimbal"][0][2], alone["helicopter"][0][2]) == (0.04, 0.25)


def test_an_error_of_the_plant_under_the_firmware_board_reaches_the_caller() -> None:
    """The board asks the plant for its encoders through a call back from C, which cannot raise through the
    library: the error is raised when the exchange returns, and the board serves the next one."""

    class FailingPort:
        fail = True

        def counts(self, t: float) -> list[int]:
            if self.fail:
                raise RuntimeError(f"the plant failed at {t:.3f} s")
            return [5, 6, 7]

        def drive(self, raw: list[int], t: float) -> None:
            pass

    port, now = FailingPort(), [0.25]
    emulator = FirmwareBoardEmulator(port, lambda: now[0])
    with pytest.raises(RuntimeError, match="the plant failed at 0.250 s"):
        emulator.feed(codec.encode(codec.RequestSample(), 1))
    port.fail = False
    decoder = codec.FrameDecoder(codec.BOARD_MESSAGES)
    decoder.receive_data(emulator.feed(codec.encode(codec.RequestSample(), 2)))
    sample = decoder.next_event()
    assert isinstance(sample, codec.Sample) and sample.seq == 2 and list(sample.counts) == [5, 6, 7]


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


def test_the_firmware_tests_pass_on_the_library_built_with_the_sanitizers(monkeypatch) -> None:
    """Runs use the optimized ``libioboard-sim.so``; here every test of the firmware as an emulator (the driver's tests
    against it, the runs above) runs again in a child process on ``libioboard-sim-asan.so``, with ASan preloaded: a
    memory error or undefined behaviour in the board application or its simulated HAL aborts the child. (A one-byte
    write past the transmit buffer in ``iob_sim_exchange`` failed it: "heap-buffer-overflow host/sim_lib.c"; the
    optimized build passed.)"""
    sanitized = firmware_build() / "libioboard-sim-asan.so"
    monkeypatch.setenv("RIG_IOBOARD_SIM_LIBRARY", str(sanitized))
    assert firmware_sim.library_path() == sanitized  # what the child's emulators load
    asan = subprocess.run(["gcc", "-print-file-name=libasan.so"], capture_output=True, text=True, check=True).stdout.strip()
    env = {**os.environ, "LD_PRELOAD": asan, "ASAN_OPTIONS": "detect_leaks=0"}  # the interpreter's own leaks are not the board's
    child = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "0", "--capture=sys",
                            str(ROOT / "tests" / "firmware" / "test_firmware_runs.py"), str(ROOT / "tests" / "runtime" / "test_ioboard_driver.py"),
                            "-k", "firmware and not sanitizers"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert child.returncode == 0, child.stdout[-3000:] + child.stderr[-3000:]
    passed = re.search(r"(\d+) passed", child.stdout)
    assert passed and int(passed.group(1)) >= 25, child.stdout[-2000:]
