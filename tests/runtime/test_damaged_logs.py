"""Damaged logs: read past a bad chunk, report every damaged range, check metadata, and `rig recover` them."""

from __future__ import annotations

import datetime
import json
import os
import random
from io import BytesIO
from pathlib import Path

import numpy as np
import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import MessageIndex
from mcap.writer import Writer

from rig import logread
from rig.columns import ColumnChannel
from rig.errors import LogError
from rig.logfile import LogWriter, json_schema
from rig.mcapscan import RECORD_HEADER
from tests.conftest import ROOT, run_cli, run_cli_json

REFERENCE = ROOT / "logs" / "helicopter-sweep.mcap"
ROWS = 400
FORMAT_META = {"log_format", "clock"}  # written by the writer process itself: schema version, clock origin


def write_small_log(path: Path) -> None:
    """A log of many small chunks: a column channel, a row channel, metadata before and after."""
    with LogWriter(path, chunk_size=1024) as log:
        log.metadata("rig", {"name": "fuzz", "document": {"rate_hz": 100.0}})
        log.metadata("experiment", {"name": "ramp", "params": {"slope": 0.5}})
        sensors = ColumnChannel(log, "/sensors", "rig.Sensors", {"t_ns": ("integer", "[ns]"), "x_rad": ("number", "[rad]")}, 10)
        events = log.channel("/events", json_schema("rig.Event", {"t_ns": ("integer", "[ns]"), "message": ("string", "text")}))
        for k in range(ROWS):
            sensors.add({"t_ns": k * 10_000_000, "x_rad": np.sin(0.05 * k)})
            if k % 20 == 0:
                log.write(events, k * 10_000_000, {"t_ns": k * 10_000_000, "message": f"event {k}"})
            log.flush()
        sensors.flush()
        log.metadata("summary", {"stop_reason": "completed", "cycles": ROWS})


@pytest.fixture(scope="module")
def small_log(tmp_path_factory) -> tuple[Path, bytes]:
    path = tmp_path_factory.mktemp("logs") / "small.mcap"
    write_small_log(path)
    return path, path.read_bytes()


def messages(log: logread.Log) -> set[tuple[str, int, bytes]]:
    return {(topic, t, data) for topic, ch in log.channels.items() for t, data in ch.raw}


def test_the_small_log_has_many_chunks_and_reads_whole(small_log) -> None:
    path, data = small_log
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.chunk_count >= 10
    log = logread.read(path)
    assert log.finalized and log.damage is None and log.damaged == []
    assert log.channel("/sensors").rows == ROWS and len(log.channel("/events").raw) == ROWS // 20
    assert set(log.metadata) == {"rig", "experiment", "summary"} | FORMAT_META
    assert log.meta("log_format")["schema_version"] == 2 and log.columnar  # finalized and intact: read from the columnar copy
    assert log.meta("summary") == {"stop_reason": "completed", "cycles": ROWS}  # the checksum key is not data


def most_messages_in_a_chunk(data: bytes, summary) -> int:
    """The most messages any one chunk holds (from the message index records after each chunk)."""
    most = 0
    for chunk in summary.chunk_indexes:
        n = 0
        for offset in chunk.message_index_offsets.values():
            _, length = RECORD_HEADER.unpack_from(data, offset)
            n += len(MessageIndex.read(ReadDataStream(BytesIO(data[offset + RECORD_HEADER.size:offset + RECORD_HEADER.size + length]))).records)
        most = max(most, n)
    return most


def _flip(data: bytes, bit: int) -> bytes:
    damaged = bytearray(data)
    damaged[bit // 8] ^= 1 << (bit % 8)
    return bytes(damaged)


def test_any_single_bit_flip_reads_without_error_and_loses_at_most_one_chunk_reported(small_log, tmp_path) -> None:
    path, data = small_log
    whole = logread.read(path)
    everything, meta = messages(whole), whole.metadata
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    most_per_chunk = most_messages_in_a_chunk(data, summary)
    rng = random.Random(13)
    bits = sorted(rng.sample(range(len(data) * 8), 600)) + [3, 64 + 5, len(data) * 8 - 3]  # plus magic and footer
    target = tmp_path / "flipped.mcap"
    lost_something = 0
    for bit in bits:
        target.write_bytes(_flip(data, bit))
        log = logread.read(target)  # never raises
        got = messages(log)
        assert got <= everything, f"bit {bit}: a damaged message was accepted"
        assert len(everything - got) <= most_per_chunk, f"bit {bit}: lost {len(everything - got)} messages"
        assert all(log.metadata[name] == meta[name] for name in log.metadata), f"bit {bit}: damaged metadata accepted"
        lost = got != everything or set(log.metadata) != set(meta)
        lost_something += lost
        if lost:
            assert log.damaged and all(0 <= d.start <= d.end <= len(data) for d in log.damaged), f"bit {bit}: loss not reported"
    assert lost_something > 250  # most flips hit chunk data: the test exercised the skipping


def test_a_corrupted_chunk_is_skipped_and_every_later_chunk_read(small_log, tmp_path) -> None:
    path, data = small_log
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    third = chunks[2]
    damaged = bytearray(data)
    middle = third.chunk_start_offset + third.chunk_length // 2
    damaged[middle:middle + 16] = bytes(16)  # zeros over its compressed bytes
    target = tmp_path / "bad-chunk.mcap"
    target.write_bytes(bytes(damaged))
    log = logread.read(target)
    assert [(d.start, d.end) for d in log.damaged] == [(third.chunk_start_offset, third.chunk_start_offset + third.chunk_length)]
    assert log.damaged[0].what.startswith("chunk ")
    whole = logread.read(path)
    rows_lost = [t for t, _ in whole.channel("/sensors").raw if third.message_start_time <= t <= third.message_end_time]
    sensors = log.channel("/sensors").times_ns()
    assert rows_lost and len(sensors) == ROWS - len(rows_lost)  # one message per row
    assert not log.columnar  # damaged: decoded message by message
    assert sensors.max() == (ROWS - 1) * 10_000_000  # every later chunk read
    assert log.finalized and log.meta("summary")["cycles"] == ROWS


def test_a_chunk_whose_damaged_length_reaches_the_end_of_the_file_costs_only_that_chunk(small_log, tmp_path) -> None:
    """A flipped bit in a chunk's length made it end exactly at the end of the file (seen once in the bit-flip test
    above: a +16 384 that landed on it). The end of a finalized file is its closing magic, which no record holds:
    the reader resynchronizes after the chunk instead of taking everything up to the end as that one chunk."""
    path, data = small_log
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    third = chunks[2]
    damaged = bytearray(data)
    RECORD_HEADER.pack_into(damaged, third.chunk_start_offset, 0x06, len(data) - third.chunk_start_offset - RECORD_HEADER.size)
    target = tmp_path / "long-chunk.mcap"
    target.write_bytes(bytes(damaged))
    log = logread.read(target)
    whole = logread.read(path)
    lost = [t for t, _ in whole.channel("/sensors").raw if third.message_start_time <= t <= third.message_end_time]
    assert len(log.channel("/sensors").times_ns()) == ROWS - len(lost)
    assert log.finalized and [d.start for d in log.damaged] == [third.chunk_start_offset]


def test_damaged_metadata_fails_its_checksum(small_log, tmp_path) -> None:
    path, data = small_log
    at = data.index(b"completed") + 3
    target = tmp_path / "bad-meta.mcap"
    target.write_bytes(data[:at] + b"X" + data[at + 1:])
    log = logread.read(target)
    assert "summary" not in log.metadata and set(log.metadata) == {"rig", "experiment"} | FORMAT_META
    assert [d.what for d in log.damaged] == ["metadata 'summary' failed its checksum"]
    assert messages(log) == messages(logread.read(path))


def test_rig_info_lists_each_damaged_range(small_log, tmp_path, capsys) -> None:
    path, data = small_log
    target = tmp_path / "two.mcap"
    damaged = bytearray(data)
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    for chunk in (chunks[1], chunks[5]):
        damaged[chunk.chunk_start_offset + 60] ^= 0xFF
    target.write_bytes(bytes(damaged))
    info = run_cli_json(capsys, "info", target)
    assert [(d["start"], d["end"]) for d in info["damaged"]] == [
        (c.chunk_start_offset, c.chunk_start_offset + c.chunk_length) for c in (chunks[1], chunks[5])]
    code, out, err = run_cli(capsys, "info", target)
    assert code == 0 and out.count("damaged: bytes ") == 2, out


def test_recover_writes_a_finalized_log_with_everything_readable(small_log, tmp_path, capsys) -> None:
    path, data = small_log
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    cut = next(m.offset for m in summary.metadata_indexes if m.name == "summary") + 30
    damaged = bytearray(data[:cut])  # cut short inside the summary metadata: no footer, no summary …
    damaged[summary.chunk_indexes[3].chunk_start_offset + 50] ^= 0x10  # … and one chunk damaged
    source = tmp_path / "damaged.mcap"
    source.write_bytes(bytes(damaged))
    before = logread.read(source)
    assert not before.finalized and [d.end for d in before.damaged][-1] == cut and len(before.damaged) == 2
    fixed = tmp_path / "fixed.mcap"
    report = run_cli_json(capsys, "recover", source, "--out", fixed)
    assert report["messages"] == sum(len(c.raw) for c in before.channels.values()) and report["out"] == str(fixed)
    after = logread.read(fixed)
    assert after.finalized and after.damaged == [] and after.source_damage == [
        f"recovered from {source}, which lost bytes {d.start}–{d.end}: {d.what}" for d in before.damaged] + [
        f"recovered from {source}, which was not finalized: its recording was interrupted"]
    assert after.damage == "; ".join(after.source_damage)
    assert messages(after) == messages(before)
    assert set(after.metadata) == set(before.metadata) | {"recovered"}
    recovered = after.meta("recovered")
    assert recovered["source"] == str(source) and recovered["source_finalized"] is False
    assert [d["start"] for d in recovered["damaged"]] == [d.start for d in before.damaged]
    assert recovered["metadata"] == ["log_format", "rig", "experiment", "clock"]  # summary: in the lost tail
    assert recovered["messages"] == report["messages"]
    with open(fixed, "rb") as f:  # the mcap library's own indexed reader agrees
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == len(messages(before))
        assert sum(1 for _ in reader.iter_messages()) == len(messages(before))
    code, _, err = run_cli(capsys, "recover", source, "--out", fixed)
    assert code == 2 and "already exists" in err


def test_a_recovered_log_recovered_again_keeps_the_first_damage(tmp_path, capsys) -> None:
    """The second pass finds the first copy intact: its own record says damaged [], finalized. A second ``recovered``
    record beside the first hid the source's damage from `rig info` (a log's metadata keeps one record per name);
    now the copy has one, whose ``earlier_recoveries`` hold what the first pass found."""
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(REFERENCE.read_bytes()[:300_000])
    first, second = tmp_path / "first.mcap", tmp_path / "second.mcap"
    damaged = run_cli_json(capsys, "recover", cut, "--out", first)["damaged"]
    assert damaged
    again = run_cli_json(capsys, "recover", first, "--out", second)
    recovered = run_cli_json(capsys, "info", second)["metadata"]["recovered"]
    assert recovered["source"] == str(first) and recovered["damaged"] == [] and recovered["source_finalized"] is True
    # as plain data, as the pass's own fields (they were the record's raw texts: '[{"start": …}]', 'false', '264126')
    (earlier,) = recovered["earlier_recoveries"]
    assert again["earlier_recoveries"] == recovered["earlier_recoveries"]
    assert (earlier["source"], earlier["damaged"], earlier["source_finalized"]) == (str(cut), damaged, False)
    assert earlier["source_bytes"] == 300_000
    assert logread.read(second).source_damage == [f"recovered from {cut}, which lost bytes {d['start']}–{d['end']}: {d['what']}"
                                                  for d in damaged] + [f"recovered from {cut}, which was not finalized: its recording was interrupted"]
    with open(second, "rb") as f:
        assert [m.name for m in make_reader(f).iter_metadata()].count("recovered") == 1


def test_a_copy_recovered_twice_before_its_earlier_passes_were_decoded_still_says_what_they_lost() -> None:
    """Copies recovered again before 25 Dec 2026 kept an earlier pass's record as its raw metadata (JSON texts)."""
    raw = {"source": "/logs/cut.mcap", "damaged": '[{"start": 10, "end": 20, "what": "a cut chunk"}]', "source_finalized": "false"}
    record = {"source": "/logs/first.mcap", "damaged": [], "source_finalized": True, "earlier_recoveries": [raw]}
    assert logread.recovered_losses(record) == ["recovered from /logs/cut.mcap, which lost bytes 10–20: a cut chunk",
                                                "recovered from /logs/cut.mcap, which was not finalized: its recording was interrupted"]


def test_recover_of_the_reference_log_changes_no_message(tmp_path, capsys) -> None:
    fixed = tmp_path / "ref.mcap"
    report = run_cli_json(capsys, "recover", REFERENCE, "--out", fixed)
    assert report["damaged"] == [] and report["source_finalized"] is True
    original, copy = logread.read(REFERENCE), logread.read(fixed)
    assert messages(copy) == messages(original)
    assert {k: v for k, v in copy.metadata.items() if k != "recovered"} == original.metadata


def foreign_log(path: Path) -> None:
    """An MCAP file from another tool: a binary (protobuf-encoded) channel and a JSON channel of lists."""
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="someone else")
        proto = writer.register_schema(name="pkg.Imu", encoding="protobuf", data=b"\x0a\x03abc")
        binary = writer.register_channel(topic="/imu", message_encoding="protobuf", schema_id=proto)
        lists = writer.register_channel(topic="/odd", message_encoding="json", schema_id=0)
        for k in range(20):
            writer.add_message(binary, log_time=k, publish_time=k, data=bytes([0x80 + k, 0xFF, 0x00]))
            writer.add_message(lists, log_time=k, publish_time=k, data=json.dumps([k, k]).encode())
        writer.add_metadata("notes", {"by": "hand"})
        writer.finish()


def test_a_foreign_mcap_is_summarized_and_refused_in_one_line(tmp_path, capsys) -> None:
    path = tmp_path / "foreign.mcap"
    foreign_log(path)
    info = run_cli_json(capsys, "info", path)
    assert {c["topic"]: c["messages"] for c in info["channels"]} == {"/imu": 20, "/odd": 20}
    for command in (["identify", path], ["delay", path], ["staticmap", path]):
        code, _, err = run_cli(capsys, *command)
        assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, (command, err)
    with pytest.raises(LogError, match=r"channel /imu: message 0 does not decode as 'pkg.Imu'"):
        _ = logread.read(path).channel("/imu").messages
    with pytest.raises(LogError, match=r"channel /odd: message 0 is a JSON list, not an object"):
        _ = logread.read(path).channel("/odd").messages


def test_folders_and_non_logs_are_one_line_errors(tmp_path, capsys) -> None:
    for path, fragment in ((tmp_path, "is a folder, not a log file"), (REFERENCE.with_suffix(".nope"), "no such log file")):
        code, _, err = run_cli(capsys, "info", path)
        assert code == 2 and err.strip() == f"rig info: error: {path}: {fragment}"
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(bytes(range(256)) * 40)
    code, _, err = run_cli(capsys, "info", junk)
    assert code == 2 and "not a readable MCAP log" in err and len(err.strip().splitlines()) == 1


def test_a_damaged_summary_offset_in_the_footer_is_reported_inside_the_file(small_log, tmp_path, capsys) -> None:
    path, data = small_log
    footer = len(data) - 8 - RECORD_HEADER.size - 20  # the footer record before the closing magic
    assert data[footer] == 0x02
    damaged = bytearray(data)
    damaged[footer + RECORD_HEADER.size + 5] ^= 0xFF  # a high byte of summary_start: far past the end of the file
    target = tmp_path / "footer.mcap"
    target.write_bytes(bytes(damaged))
    log = logread.read(target)
    assert messages(log) == messages(logread.read(path)) and log.finalized  # nothing is lost: only the summary is unused
    [damage] = log.damaged
    assert (damage.start, damage.end) == (footer, footer + RECORD_HEADER.size + 20)
    assert damage.what.startswith("footer gives the summary an offset (") and "past the footer itself" in damage.what


def test_a_pipe_is_refused_in_one_line_instead_of_read_forever(tmp_path, capsys) -> None:
    fifo = tmp_path / "fifo.mcap"
    os.mkfifo(fifo)
    code, _, err = run_cli(capsys, "info", fifo)
    assert code == 2 and err.strip() == f"rig info: error: {fifo}: is not a regular file (a pipe or a device?), not a log file"


def test_a_lost_log_format_record_still_reads_as_the_current_format(small_log, tmp_path) -> None:
    path, data = small_log
    at = data.index(b"schema_version") + 3  # inside the log_format metadata record
    target = tmp_path / "no-format.mcap"
    target.write_bytes(data[:at] + b"X" + data[at + 1:])
    log = logread.read(target)
    assert "log_format" not in log.metadata and log.damaged  # the record is gone, and that is reported …
    assert log.version == logread.read(path).version == 2  # … but its Protobuf channels say which format it is
    assert messages(log) == messages(logread.read(path))


@pytest.mark.parametrize("clock_intact", [True, False])
def test_a_damaged_chunk_says_when_its_messages_were_logged_in_the_runs_time(tmp_path, clock_intact) -> None:
    """It said "messages logged 1797356451.021–1797356457.721 s": epoch seconds (version-1 logs counted from the run's
    start). Now seconds of the run, or UTC times when the clock record is lost too."""
    staircase = ROOT / "logs" / "helicopter-staircase.mcap"
    data = bytearray(staircase.read_bytes())
    with open(staircase, "rb") as f:
        summary = make_reader(f).get_summary()
    chunk = summary.chunk_indexes[2]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF
    if not clock_intact:
        data[data.find(b"origin_utc") + 3] ^= 1
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    (damage,) = [d for d in logread.read(path).damaged if d.what.startswith("chunk")]
    origin = logread.read(staircase).meta("clock")["origin_epoch_ns"]
    start, end = chunk.message_start_time, chunk.message_end_time
    if clock_intact:
        assert damage.what.endswith(f" (messages logged {(start - origin) * 1e-9:.3f}–{(end - origin) * 1e-9:.3f} s into the run)")
    else:
        utc = [datetime.datetime.fromtimestamp(t * 1e-9, datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] for t in (start, end)]
        assert damage.what.endswith(f" (messages logged {utc[0]}–{utc[1]} UTC)")


@pytest.mark.parametrize(("record", "opcode"), [("header", 0x90), ("header", 0x05), ("header", 0x09), ("header", 0x0C),
                                                ("attachment", 0x90)])
def test_a_header_or_attachment_whose_opcode_reads_as_a_private_record_is_damage_reported_and_read(tmp_path, record, opcode) -> None:
    """An opcode flipped into 0x80–0xff made the record a private one, skipped in silence: no damage reported, and a
    lost header also dropped the rule that each metadata record carry its checksum. The review: one flipped bit of the
    header's opcode to a chunk's (0x05), an attachment's (0x09) or a metadata record's (0x0c) lost it too."""
    staircase = ROOT / "logs" / "helicopter-staircase.mcap"
    with open(staircase, "rb") as f:
        summary = make_reader(f).get_summary()
    offset = 8 if record == "header" else summary.attachment_indexes[0].offset
    data = bytearray(staircase.read_bytes())
    data[offset] = opcode
    path = tmp_path / "flipped.mcap"
    path.write_bytes(bytes(data))
    log, intact = logread.read(path), logread.read(staircase)
    assert [(d.start, d.end) for d in log.damaged] == [(offset, offset + 1)]
    assert log.damaged[0].what == (f"record opcode 0x{opcode:02x} damaged; its content is an intact "
                                   f"{'header' if record == 'header' else 'attachment ' + repr(summary.attachment_indexes[0].name)}, read")
    assert log.metadata == intact.metadata and messages(log) == messages(intact)
    if record == "header":  # still sealed: a metadata record without its checksum is damage
        unsealed = bytearray(data)
        at = unsealed.find(b"sha256", unsealed.find(b"origin_utc"))  # the clock record's checksum key
        unsealed[at:at + 6] = b"sha257"
        path.write_bytes(bytes(unsealed))
        assert [d.what for d in logread.read(path).damaged][1] == "metadata 'clock' has no checksum, unlike every record of this file (key damaged?)"
