"""Output files: nothing existing is replaced without --overwrite, a failed command touches nothing, no folder is invented."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig import liveview, logread, outputs
from rig.cli import build_parser
from rig.commands import run as run_command
from rig.errors import LogError, OutputError
from rig.logfile import LogWriter
from tests.conftest import HELICOPTER, ROOT, run_cli

REFERENCE = ROOT / "logs" / "helicopter-sweep.mcap"
FAST = ["--set", "plant.model=linear", "--set", "plant.num=[400.0]", "--set", "plant.den=[1.0, 8.0, 400.0]",
        "--set", "experiment.freq_hz=[5.0]", "--set", "experiment.offset=0", "--set", "experiment.amplitude=0.5",
        "--set", "experiment.settle_s=0.5", "--set", "experiment.approach_s=0.1"]
OUTPUT_OPTIONS = {"--out", "--plot", "--plant-out", "--mat", "--bode"}


def run(capsys, out, *extra):
    return run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--out", out, *FAST, *extra)


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_out_pointing_at_the_rig_file_is_refused_and_the_rig_file_kept(tmp_path, capsys) -> None:
    rig = tmp_path / "rig.toml"
    rig.write_bytes(HELICOPTER.read_bytes())
    for overwrite in ([], ["--overwrite"]):
        code, _, err = run_cli(capsys, "run", "sweep", "--rig", rig, "--out", rig, *FAST, *overwrite)
        assert code == 2
        assert one_line(err) == f"rig run: error: --out {rig}: is the file --rig reads; give the output its own name"
    assert rig.read_bytes() == HELICOPTER.read_bytes()


def test_no_output_replaces_a_file_the_command_reads_even_with_overwrite(tmp_path, capsys) -> None:
    """The log, the --rig and the --plant file a command reads, named as its output (also through a hard link)."""
    log, rig, plant = tmp_path / "in.mcap", tmp_path / "rig.toml", tmp_path / "plant.toml"
    log.write_bytes(REFERENCE.read_bytes())
    rig.write_bytes(HELICOPTER.read_bytes())
    plant.write_text("[plant]\nmodel = 'linear'\nnum = [1.0]\nden = [1.0, 1.0]\ninput = 'motor'\noutput = 'elevation'\n")
    os.link(log, tmp_path / "same.mcap")
    cases = [
        (["recover", log, "--out", log], "--out", log, "LOG"),
        (["recover", log, "--out", tmp_path / "same.mcap"], "--out", tmp_path / "same.mcap", "LOG"),
        (["replay", log, "--mode", "open-loop", "--out", log], "--out", log, "LOG"),
        (["replay", log, "--plant", plant, "--out", plant], "--out", plant, "--plant"),
        (["view", log, "--rrd", log], "--rrd", log, "LOG"),
        (["plant", "--rig", rig, "--bode", rig], "--bode", rig, "--rig"),
    ]
    for argv, option, path, read in cases:
        code, _, err = run_cli(capsys, *argv, "--overwrite")
        assert code == 2 and one_line(err).endswith(f"{option} {path}: is the file {read} reads; give the output its own name"), argv
    assert log.read_bytes() == REFERENCE.read_bytes() and rig.read_bytes() == HELICOPTER.read_bytes() and "linear" in plant.read_text()


def test_a_log_output_must_be_named_mcap(tmp_path, capsys) -> None:
    for argv in (["run", "sweep", "--rig", HELICOPTER, *FAST], ["recover", REFERENCE], ["replay", REFERENCE, "--mode", "open-loop"]):
        code, _, err = run_cli(capsys, *argv, "--out", tmp_path / "log.toml")
        assert code == 2 and one_line(err).endswith(f"--out {tmp_path / 'log.toml'}: unknown file type ('.toml'); use one of .mcap"), argv
    assert list(tmp_path.iterdir()) == []


def test_a_can_bus_that_cannot_open_is_one_line_naming_the_bus(tmp_path, capsys) -> None:
    rig = ROOT / "rigs" / "gimbal-quad-dronecan.toml"
    code, _, err = run_cli(capsys, "run", "hold", "--rig", rig, "--backend", "bench", "--out", tmp_path / "a.mcap",
                           "--set", "buses.can0.transport=slcan", "--set", f"buses.can0.port={tmp_path / 'no-adapter'}")
    assert code == 2 and one_line(err) == f"rig run: error: buses.can0: cannot open CAN bus slcan:{tmp_path / 'no-adapter'}: No such file or directory"
    code, _, err = run_cli(capsys, "run", "hold", "--rig", rig, "--backend", "bench", "--out", tmp_path / "a.mcap")
    # Here SocketCAN is missing from the kernel (a bench without can0 up says "No such device" instead).
    assert code == 2 and one_line(err).startswith("rig run: error: buses.can0: cannot open CAN bus socketcan:can0: ")
    assert not (tmp_path / "a.mcap").exists()


def test_a_run_that_fails_to_start_never_touches_the_existing_log(tmp_path, capsys) -> None:
    good = tmp_path / "good.mcap"
    good.write_bytes(REFERENCE.read_bytes())
    # The bench backend opens the rig file's real port, absent here: the run never starts.
    code, _, err = run(capsys, good, "--backend", "bench", "--set", "devices.ioboard.port=/dev/rig-test-no-such-port", "--overwrite")
    # One line naming the device, the port once and the OS's reason (pyserial's own message says the path three times).
    assert code == 2 and one_line(err) == ("rig run: error: ioboard: cannot open serial port '/dev/rig-test-no-such-port':"
                                           " No such file or directory")
    assert good.read_bytes() == REFERENCE.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.mcap"]  # no temporary left behind


@pytest.mark.parametrize("case", ["the log exists", "the port is absent"])
def test_a_run_that_fails_before_its_first_cycle_still_prints_one_json_object(tmp_path, capsys, case) -> None:
    """``--json`` gives a CI consumer one object whatever happens: ``stop_reason`` ``error``, ``"log": null``, the
    reason in ``stop_detail``; the one line on stderr and exit 2 as without ``--json``."""
    good = tmp_path / "good.mcap"
    good.write_bytes(REFERENCE.read_bytes())
    extra = ["--backend", "bench", "--set", "devices.ioboard.port=/dev/rig-test-no-such-port", "--overwrite"] if case == "the port is absent" else []
    code, out, err = run(capsys, good, *extra, "--json")
    line = one_line(err)
    summary = json.loads(out)
    assert code == 2 and summary["stop_reason"] == "error" and summary["log"] is None
    assert summary["error"] == line.removeprefix("rig run: error: ")
    assert summary["experiment"] == "sweep" and summary["backend"] == ("bench" if extra else "lockstep")
    if extra:  # the session's summary: the device that failed, no cycle run, so no metrics (the run never began)
        assert summary["stop_detail"] == "DeviceError: " + line.removeprefix("rig run: error: ") and summary["cycles"] == 0
        assert summary["metrics"] == {}
        assert "cannot open serial port '/dev/rig-test-no-such-port'" in line
    else:  # before the run: what the CLI says, no more
        assert line == f"rig run: error: {summary['stop_detail']}" and f"--out {good}" in line and summary["metrics"] == {}
    assert good.read_bytes() == REFERENCE.read_bytes()


def test_ctrl_c_while_the_rig_file_loads_prints_the_interrupted_json_object(tmp_path, capsys, monkeypatch) -> None:
    def loading(*args, **kwargs):
        raise KeyboardInterrupt  # Ctrl-C before the run began: nothing opened, nothing written

    monkeypatch.setattr(run_command, "load_rig", loading)
    code, out, err = run(capsys, tmp_path / "run.mcap", "--json")
    summary = json.loads(out)
    assert code == 130 and one_line(err) == "rig run: interrupted"
    assert summary["stop_reason"] == "interrupted" and summary["log"] is None and summary["metrics"] == {} and "error" not in summary
    assert list(tmp_path.iterdir()) == []


def test_overwrite_replaces_an_existing_log_once_the_run_started(tmp_path, capsys) -> None:
    out = tmp_path / "run.mcap"
    out.write_bytes(b"an old log")
    code, _, err = run(capsys, out, "--overwrite")
    assert code == 0, err
    log = logread.read(out)
    assert log.finalized and log.meta("summary")["stop_reason"] == "completed"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


@pytest.mark.parametrize(
    ("where", "message"),
    [
        ("missing/run.mcap", "folder {tmp}/missing does not exist (it is not created for you)"),
        ("file.txt/run.mcap", "{tmp}/file.txt is a file, not a folder"),
        ("folder", "is a folder; give a file name"),
    ],
)
def test_bad_output_paths_fail_first_with_one_line(tmp_path, capsys, where: str, message: str) -> None:
    (tmp_path / "file.txt").write_text("x")
    (tmp_path / "folder").mkdir()
    out = tmp_path / where
    code, _, err = run(capsys, out)
    assert code == 2
    assert one_line(err) == f"rig run: error: --out {out}: {message.format(tmp=tmp_path)}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt", "folder"]  # no folder created


@pytest.mark.parametrize("overwrite", [False, True])
def test_a_dangling_symlink_at_the_output_is_one_line_and_left_alone(tmp_path, capsys, overwrite: bool) -> None:
    """``samefile`` stat'ed the link's missing target: a FileNotFoundError traceback and exit 1 from every command."""
    out = tmp_path / "dangling.mcap"
    out.symlink_to(tmp_path / "nowhere.mcap")
    code, _, err = run(capsys, out, *(["--overwrite"] if overwrite else []))
    reason = "exists and is not a regular file; not replacing it" if overwrite else "already exists (give --overwrite to replace it)"
    assert code == 2 and one_line(err) == f"rig run: error: --out {out}: {reason}"
    assert out.is_symlink() and not (tmp_path / "nowhere.mcap").exists()


def test_an_existing_output_of_the_wrong_type_is_refused_for_its_type_first(tmp_path, capsys) -> None:
    """It was refused as existing ("give --overwrite"), and with --overwrite then for its type."""
    out = tmp_path / "notes.txt"
    out.write_text("x")
    code, _, err = run(capsys, out)
    assert code == 2 and one_line(err) == f"rig run: error: --out {out}: unknown file type ('.txt'); use one of .mcap"


def test_identify_exports_respect_existing_files_and_fail_before_writing(tmp_path, capsys) -> None:
    plot, plant, mat = tmp_path / "b.png", tmp_path / "p.toml", tmp_path / "m.mat"
    plant.write_text("precious")
    code, _, err = run_cli(capsys, "identify", REFERENCE, "--plot", plot, "--plant-out", plant, "--mat", mat)
    assert code == 2 and one_line(err).endswith(f"--plant-out {plant}: already exists (give --overwrite to replace it)")
    assert not plot.exists() and not mat.exists() and plant.read_text() == "precious"  # checked before any work
    code, _, err = run_cli(capsys, "identify", REFERENCE, "--plot", plot, "--plant-out", plant, "--mat", mat, "--overwrite")
    assert code == 0, err
    assert plant.read_text().startswith("# fitted by") and plot.stat().st_size > 10_000 and mat.stat().st_size > 100
    code, _, err = run_cli(capsys, "identify", REFERENCE, "--mat", tmp_path / "m.txt")
    assert code == 2 and "unknown file type ('.txt'); use one of .mat" in one_line(err)


@pytest.mark.parametrize("name", ["bode.xyz", "bode"])
def test_a_plot_with_an_unknown_extension_is_one_line(tmp_path, capsys, name: str) -> None:
    code, _, err = run_cli(capsys, "identify", REFERENCE, "--plot", tmp_path / name)
    line = one_line(err)
    assert code == 2 and f"--plot {tmp_path / name}: unknown file type" in line and ".png" in line and ".pdf" in line
    assert list(tmp_path.iterdir()) == []


def _parsers(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()):
    yield prefix, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*prefix, name))


def test_every_command_that_writes_a_file_has_overwrite() -> None:
    writers = []
    for path, parser in _parsers(build_parser()):
        options = {s for a in parser._actions for s in a.option_strings}
        if options & OUTPUT_OPTIONS:
            writers.append(" ".join(path))
            assert "--overwrite" in options, path
    assert {"run", "identify", "staticmap", "plant", "estimators", "demo", "recover", "design sigma"} <= set(writers)


def test_write_is_atomic_and_a_failed_writer_leaves_the_old_file(tmp_path) -> None:
    target = tmp_path / "x.json"
    target.write_text("old")

    def fails(path: Path) -> None:
        path.write_text("half")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        outputs.write(target, "--x", True, fails)
    assert target.read_text() == "old" and sorted(tmp_path.iterdir()) == [target]
    outputs.write(target, "--x", True, lambda p: p.write_text("new"))
    assert target.read_text() == "new" and sorted(tmp_path.iterdir()) == [target]
    with pytest.raises(OutputError, match="already exists"):
        outputs.write(target, "--x", False, lambda p: p.write_text("newer"))


def test_publish_never_replaces_a_file_that_appeared_meanwhile(tmp_path) -> None:
    target = outputs.check(tmp_path / "late.mcap", "--out")
    temp = outputs.temporary(target, "--out")
    temp.write_text("mine")
    target.write_text("someone else's")
    with pytest.raises(OutputError, match="already exists"):
        outputs.publish(temp, target, "--out", overwrite=False)
    assert target.read_text() == "someone else's" and temp.read_text() == "mine"


def test_a_batch_is_published_whole_or_not_at_all(tmp_path) -> None:
    """Two files of one batch: the second's name is taken by someone else before the batch ends, so its publish is
    refused and the first, already published, is taken back; a batch left by an exception publishes nothing."""
    first, second = tmp_path / "a.png", tmp_path / "b.png"
    with pytest.raises(OutputError, match="already exists"):
        with outputs.Batch("--out", False) as batch:
            batch.write(first, lambda p: p.write_text("a"))
            batch.write(second, lambda p: p.write_text("b"))
            second.write_text("someone else's")
    assert sorted(tmp_path.iterdir()) == [second] and second.read_text() == "someone else's"
    with pytest.raises(KeyboardInterrupt):
        with outputs.Batch("--out", True) as batch:
            batch.write(first, lambda p: p.write_text("a"))
            batch.write(second, lambda p: p.write_text("b"))
            raise KeyboardInterrupt
    assert sorted(tmp_path.iterdir()) == [second] and second.read_text() == "someone else's"


def test_special_files_are_never_replaced(tmp_path) -> None:
    with pytest.raises(OutputError, match="not a regular file"):
        outputs.check(os.devnull, "--out", overwrite=True)


SCRIPT = """
import os, signal, sys
from rig.logfile import LogWriter
log = LogWriter(sys.argv[1])
log.metadata("rig", {"name": "x"})
ch = log.channel("/t", {"title": "T", "type": "object", "properties": {"i": {"type": "integer"}}})
for i in range(100):
    log.write(ch, i, {"i": i})
log.flush()
if sys.argv[2] == "commit":
    log.commit()
os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.parametrize("commit", [True, False], ids=["committed", "never-committed"])
def test_a_killed_writer_leaves_a_finalized_log_only_if_committed(tmp_path, commit: bool) -> None:
    out = tmp_path / "k.mcap"
    process = subprocess.run([sys.executable, "-c", SCRIPT, str(out), "commit" if commit else "no"], timeout=60)
    assert process.returncode == -signal.SIGKILL
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not _done(tmp_path, out, commit):
        time.sleep(0.05)  # the orphaned writer process finishes by itself
    if commit:
        log = logread.read(out)
        assert log.finalized and log.damage is None and log.channel("/t").rows == 100
    assert sorted(p.name for p in tmp_path.iterdir()) == (["k.mcap"] if commit else [])


def _done(folder: Path, out: Path, commit: bool) -> bool:
    """The writer finished: the committed log is finalized, or the uncommitted one is gone."""
    if not commit:
        return not any(folder.iterdir())
    try:
        return logread.read(out).finalized and len(list(folder.iterdir())) == 1
    except LogError:
        return False


def test_a_log_writer_left_by_an_exception_removes_its_file(tmp_path) -> None:
    out = tmp_path / "e.mcap"
    with pytest.raises(ValueError):
        with LogWriter(out) as log:
            log.metadata("rig", {"name": "x"})
            raise ValueError("setup failed")
    assert list(tmp_path.iterdir()) == []


@pytest.fixture
def no_display(monkeypatch):
    """No X or Wayland display: ``rig run --view`` records into OUT.rrd."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


def test_the_live_recording_is_an_output_like_any_other(tmp_path, capsys, no_display) -> None:
    out, rrd = tmp_path / "run.mcap", tmp_path / "run.rrd"
    rrd.write_text("precious")
    code, _, err = run(capsys, out, "--view")
    assert code == 2 and one_line(err) == f"rig run: error: --view {rrd}: already exists (give --overwrite to replace it)"
    assert rrd.read_text() == "precious" and not out.exists()  # refused before the run
    code, printed, err = run(capsys, out, "--view", "--overwrite")
    assert code == 0, err
    assert rrd.read_bytes()[:4] == b"RRF2" and logread.read(out).finalized
    assert f"live recording → {rrd}" in printed.splitlines()  # where it went, as rig view says


def test_a_live_recording_that_would_be_the_log_or_a_folder_is_refused(tmp_path, capsys, no_display) -> None:
    same = tmp_path / "run.rrd"
    code, _, err = run(capsys, same, "--view")  # the CLI's --out must end in .mcap
    assert code == 2 and one_line(err) == f"rig run: error: --out {same}: unknown file type ('.rrd'); use one of .mcap"
    with pytest.raises(OutputError, match=r"would be the log itself \(--out ends in \.rrd\); give --out a \.mcap name"):
        liveview.live_recording(same)  # what session.run checks for any caller
    (tmp_path / "folder.rrd").mkdir()
    code, _, err = run(capsys, tmp_path / "folder.mcap", "--view")
    assert code == 2 and one_line(err).endswith(f"--view {tmp_path / 'folder.rrd'}: is a folder; give a file name")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder.rrd"] and not any((tmp_path / "folder.rrd").iterdir())


def test_a_report_never_replaces_a_figure_in_its_folder_without_overwrite(tmp_path, capsys) -> None:
    folder = tmp_path / "rep"
    folder.mkdir()
    figure = folder / "loop-timing.svg"  # a file a report writes, in a folder that holds no report
    figure.write_text("precious")
    code, _, err = run_cli(capsys, "report", REFERENCE, "--out", folder)
    assert code == 2 and one_line(err).endswith(f"--out {figure}: already exists (give --overwrite to replace it)")
    assert sorted(p.name for p in folder.iterdir()) == ["loop-timing.svg"] and figure.read_text() == "precious"


def test_two_outputs_of_one_command_may_not_share_a_file(tmp_path, capsys) -> None:
    same = tmp_path / "model.toml"
    code, _, err = run_cli(capsys, "identify", REFERENCE, "--plant-out", same, "--plot", same)
    assert code == 2 and one_line(err).endswith(f"--plant-out {same}: is also --plot's file; give each output its own name")
    code, _, err = run_cli(capsys, "replay", REFERENCE, "--mode", "open-loop", "--out", tmp_path / "r.png", "--plot", tmp_path / "." / "r.png")
    assert code == 2 and "is also --out's file" in one_line(err)
    code, _, err = run_cli(capsys, "identify", REFERENCE, "--plant-out", tmp_path / "model.txt")
    assert code == 2 and "unknown file type ('.txt'); use one of .toml" in one_line(err)
    assert list(tmp_path.iterdir()) == []


def test_a_demo_that_fails_before_writing_leaves_no_folder(tmp_path, capsys) -> None:
    out = tmp_path / "demo"
    code, _, err = run_cli(capsys, "demo", "--out", out, "--set", "nosuch.key=1")
    assert code == 2 and "nosuch" in one_line(err)
    assert list(tmp_path.iterdir()) == []
    out.mkdir()  # a folder that was there stays
    code, _, _ = run_cli(capsys, "demo", "--out", out, "--set", "nosuch.key=1")
    assert code == 2 and out.is_dir()


CTRL_C_AMID_CLEAN_UP = """
import os, signal, sys
from pathlib import Path
from rig import outputs

folder, unlink, interrupted = Path(sys.argv[1]), Path.unlink, []

def unlink_and_ctrl_c(self, missing_ok=False):
    unlink(self, missing_ok=missing_ok)
    if not interrupted:
        interrupted.append(self)
        os.kill(os.getpid(), signal.SIGINT)  # the operator presses Ctrl-C again

with outputs.Batch("--out", overwrite=False) as batch:
    for name in ("a.png", "b.png", "c.png"):
        batch.write(folder / name, lambda p: p.write_bytes(b"figure"))
    Path.unlink = unlink_and_ctrl_c
    raise RuntimeError("the report failed")  # the batch takes back what it wrote
"""


def test_a_ctrl_c_amid_a_batch_s_clean_up_waits_until_every_temporary_is_gone(tmp_path) -> None:
    """A batch that failed removes its temporaries; a second Ctrl-C that comes while it does (here: at the first
    removal) is held until they are all gone, then raised. Before, it stopped the clean-up there, leaving the other
    temporaries (hidden files) beside the outputs. In a process of its own, as a command runs: its main thread takes
    the signal (a test worker's thread may not)."""
    done = subprocess.run([sys.executable, "-c", CTRL_C_AMID_CLEAN_UP, str(tmp_path)], capture_output=True, text=True,
                          cwd=ROOT, timeout=60)
    assert done.returncode != 0 and done.stderr.rstrip().endswith("KeyboardInterrupt")
    assert sorted(tmp_path.iterdir()) == []


def test_a_bode_plot_that_fails_leaves_plant_json_one_object(tmp_path, capsys, monkeypatch) -> None:
    """The report was printed before the plot was written: a Ctrl-C (or a target that appeared) during the write
    printed a second object, the error's, after it."""
    from rig.commands import plant

    def interrupted(*_: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(plant, "bode_plot", interrupted)
    code, out, _ = run_cli(capsys, "plant", "--rig", HELICOPTER, "--bode", tmp_path / "bode.png", "--json")
    decoder, objects, at = json.JSONDecoder(), [], 0
    while out[at:].strip():
        obj, end = decoder.raw_decode(out[at:].lstrip())
        objects.append(obj)
        at = len(out) - len(out[at:].lstrip()) + end
    assert code == 130 and objects == [{"command": "plant", "error": "interrupted"}]
    assert list(tmp_path.iterdir()) == []
