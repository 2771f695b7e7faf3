"""What a pty of the emulator process could not take is reported: its last line as it stops, read by the emulated
backend, per device in the run's summary (``emulator_dropped_bytes``)."""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys

from drivers.ioboard import codec
from rig import config
from rig.backends import _stop_emulator
from tests.conftest import HELICOPTER, ROOT, run_cli, run_cli_json, stall_tolerant

QUAD = ROOT / "rigs" / "gimbal-quad.toml"


def _serve_helicopter() -> tuple[subprocess.Popen, str, int]:
    """The helicopter's emulator process (its I/O board, answering requests only), as the emulated backend starts it;
    (process, address folder, the host's descriptor on the board's pty)."""
    process = subprocess.Popen([sys.executable, "-m", "drivers.emulator_process"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    process.stdin.write(json.dumps({"rig": config.load(HELICOPTER)[1], "faults": []}) + "\n")
    process.stdin.flush()
    table = json.loads(process.stdout.readline())
    return process, table["folder"], os.open(table["devices"]["ioboard"]["address"], os.O_RDWR | os.O_NOCTTY)


def _read_through(host: int, seq: int) -> tuple[bytes, codec.Sample]:
    """Every byte the host reads until the SAMPLE answering ``seq`` is among them (5 s at most); those bytes and it."""
    decoder, read = codec.FrameDecoder(codec.BOARD_MESSAGES), b""
    while True:
        ready, _, _ = select.select([host], [], [], 5.0)
        assert ready, f"no SAMPLE with seq {seq} within 5 s"
        chunk = os.read(host, 65536)
        read += chunk
        decoder.receive_data(chunk)
        while (event := decoder.next_event()) is not None:
            if isinstance(event, codec.Sample) and event.seq == seq:
                return read, event


def _pending(host: int) -> bytes:
    """What the host's pty holds now."""
    read = b""
    while select.select([host], [], [], 0.0)[0]:
        read += os.read(host, 65536)
    return read


def test_a_host_that_reads_each_answer_before_asking_again_loses_nothing() -> None:
    """The board answers each 8-byte REQUEST_SAMPLE with one SAMPLE; read before the next request, each arrives whole."""
    process, folder, host = _serve_helicopter()
    try:
        for seq in range(1, 201):
            os.write(host, codec.encode(codec.RequestSample(), seq))
            read, sample = _read_through(host, seq)
            assert len(read) == len(codec.encode(sample, seq))  # nothing else, nothing lost
    finally:
        os.close(host)
    assert _stop_emulator(process, folder) == {"dropped_bytes": {"ioboard": 0}} and process.returncode == 0


def test_a_host_that_stops_reading_is_told_how_many_bytes_the_pty_dropped() -> None:
    """A host sends 3000 requests without reading (about 100 KB of SAMPLEs, of a fixed size; the pty holds ~22 KB),
    waits, reads what the pty holds, then asks once more and reads through that answer: it has read all that was not
    dropped, so 3001 × the SAMPLE's size − the bytes read is what the emulator dropped, and what it reports."""
    process, folder, host = _serve_helicopter()
    try:
        os.write(host, codec.encode(codec.RequestSample(), 1))
        read, sample = _read_through(host, 1)
        size = len(read)
        assert size == len(codec.encode(sample, 1)) and size > 20  # the SAMPLE of this board, 8 bytes of framing
        requests = 3000
        os.write(host, b"".join(codec.encode(codec.RequestSample(), seq) for seq in range(2, requests + 2)))
        select.select([], [], [], 1.0)  # not reading for a second: every request is answered meanwhile
        held = _pending(host)
        assert 0 < len(held) < 64 * 1024
        os.write(host, codec.encode(codec.RequestSample(), 0xBEEF))
        rest, _ = _read_through(host, 0xBEEF)
    finally:
        os.close(host)
    dropped = (requests + 1) * size - len(held) - len(rest)
    assert dropped > requests * size - 64 * 1024  # most of the answers: the pty holds far less than they fill
    assert _stop_emulator(process, folder) == {"dropped_bytes": {"ioboard": dropped}} and process.returncode == 0


def test_an_emulated_run_reports_per_device_what_its_pty_dropped_in_the_summary_and_the_log(capsys, tmp_path) -> None:
    """The gimbal's IMU streams 36-byte frames at 1 kHz (its link raised to 1 Mbaud to carry them); the host loop
    stalls for 1 s at 0.3 s: ~36 KB the pty (~22 KB) cannot all hold, so the IMU's emulator drops ~14 KB, which the
    summary and ``rig info`` report. The I/O board only answers the loop's requests, none during the stall: 0.
    The stall trips the host watchdog (stop ``loop_stall``); a lockstep run has no pty: null."""
    out = tmp_path / "stall.mcap"
    code, printed, err = run_cli(capsys, "run", "hold", "--rig", QUAD, "--backend", "emulated", "--out", out, *stall_tolerant(QUAD),
                                 "--set", "devices.imu.baud=1000000", "--set", "devices.imu.rate_hz=1000.0",
                                 "--set", "experiment.hold.duration_s=2", "--fault", "loop.stall@0.3:1.0", "--json")
    summary = json.loads(printed)
    assert summary["stop_reason"] == "loop_stall", err
    stats = summary["device_stats"]
    assert 8_000 < stats["imu"]["emulator_dropped_bytes"] < 36_000 and stats["ioboard"]["emulator_dropped_bytes"] == 0
    info = run_cli_json(capsys, "info", out)
    assert {name: info["devices"][name]["emulator_dropped_bytes"] for name in ("imu", "ioboard")} == {
        "imu": stats["imu"]["emulator_dropped_bytes"], "ioboard": 0}
    lockstep = run_cli_json(capsys, "run", "hold", "--rig", QUAD, "--backend", "lockstep", "--out", tmp_path / "l.mcap",
                            "--set", "experiment.hold.duration_s=0.1")
    assert {stats["emulator_dropped_bytes"] for stats in lockstep["device_stats"].values()} == {None}
