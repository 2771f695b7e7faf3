"""Which planned windows of a sweep log are analysed: complete ones only, not those a damaged log holed or cut short."""

from __future__ import annotations

import numpy as np

from experiments.excitation import Chirp, ChirpDescription, ChirpParams
from identification.frf import SineSegment
from identification.sweep_log import MAX_MISSING_FRACTION, SweepRecord
from rig import schema
from tests.conftest import ROOT, run_cli

REFERENCE = ROOT / "logs" / "helicopter-sweep.mcap"
CHIRP = schema.load(ChirpDescription, Chirp(ChirpParams(f_start_hz=0.2, f_stop_hz=5.0, t_rec_s=20.0), 0.3, 40.0, 0.0).describe(), "chirp")
WINDOWS = (SineSegment(0.1, 10.0, 30.0), SineSegment(0.2, 40.0, 60.0), SineSegment(0.3, 70.0, 90.0), SineSegment(0.4, 95.0, 120.0))


def record(keep: np.ndarray) -> SweepRecord:
    """100 s of a 100-Hz log, only the rows ``keep``; the plan's four windows (the last one past the log's end)."""
    t = np.arange(10_001) * 0.01
    t = t[keep(t)]
    return SweepRecord(t=t, u=np.sin(t), y=np.cos(t), input_field="u", output_field="y", windows=WINDOWS)


def test_a_hole_inside_a_window_leaves_that_window_out() -> None:
    holed = record(lambda t: (t < 45.0) | (t > 50.0))  # 5 s of rows lost, inside the 0.2-Hz window
    assert [w.freq_hz for w in holed.complete_windows()] == [0.1, 0.3]
    assert holed.left_out()[WINDOWS[1]] == "rows missing for 5.01 s of its 20 s (more than 1%)"


def test_rows_missing_between_windows_or_a_skipped_tick_leave_every_complete_window_in() -> None:
    between = record(lambda t: (t < 32.0) | (t > 38.0))
    assert [w.freq_hz for w in between.complete_windows()] == [0.1, 0.2, 0.3]
    ticks = record(lambda t: ~np.isin(np.round(t * 100).astype(int), [2000, 4500, 4501]))  # an overrun's skipped ticks
    assert [w.freq_hz for w in ticks.complete_windows()] == [0.1, 0.2, 0.3]


def test_the_limit_is_a_share_of_the_window() -> None:
    limit_s = MAX_MISSING_FRACTION * 20.0  # the 0.2-Hz window is 20 s long
    just_below = record(lambda t: (t < 45.0) | (t > 45.0 + limit_s - 0.025))  # 0.18 s of rows missing
    just_above = record(lambda t: (t < 45.0) | (t > 45.0 + limit_s + 0.015))  # 0.22 s
    assert 0.2 in [w.freq_hz for w in just_below.complete_windows()]
    assert 0.2 not in [w.freq_hz for w in just_above.complete_windows()]


def test_identify_says_the_log_is_damaged_in_its_text_report(tmp_path, capsys) -> None:
    cut = tmp_path / "cut.mcap"
    data = REFERENCE.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.97)])  # the footer and the end of the last window lost
    code, out, err = run_cli(capsys, "identify", cut)
    assert code == 0, err
    assert out.splitlines()[0].startswith("log damaged: ") and "cut short or holed are left out" in out.splitlines()[0]
    assert out.splitlines()[1].startswith("window at 0.12 Hz left out: cut short: it ends at ")
    code, out, _ = run_cli(capsys, "identify", REFERENCE)
    assert code == 0 and not out.startswith("log damaged")


def scattered(every: int) -> np.ndarray:
    """Cycle numbers of one skipped tick in each ``every`` (a loaded host's overruns), through the 0.2-Hz window."""
    return np.arange(4000, 6000, every)


def test_a_windows_scattered_skipped_ticks_leave_it_in_up_to_a_tenth_of_its_cycles() -> None:
    """A stepped-sine window is fitted by least squares on its samples' own times: a tick the loop skipped after an
    overrun costs a sample, not the fit. An emulated sweep on a loaded host (16 skipped ticks in 1 136, 7 of them
    in its 4-s window) had been refused by identify ("no complete recorded window"): each gap counted as 1 % holes."""
    kept = record(lambda t: ~np.isin(np.round(t * 100).astype(int), scattered(50)))  # 2 % of the window's cycles
    assert [w.freq_hz for w in kept.complete_windows()] == [0.1, 0.2, 0.3]
    starved = record(lambda t: ~np.isin(np.round(t * 100).astype(int), scattered(8)))  # 12.5 %: the timing is suspect
    assert [w.freq_hz for w in starved.complete_windows()] == [0.1, 0.3]
    assert [(w.freq_hz, why) for w, why in starved.left_out().items()] == [
        (0.2, "12.5% of its cycles skipped by an overrun loop (more than 10%: a starved host)"), (0.4, "cut short: it ends at 120 s, the log at 100 s")]
    runs = np.concatenate([k + np.arange(5) for k in range(4000, 4150, 25)])  # 6 gaps of 5 ticks (0.3 s): holes, 1 % rule
    assert [w.freq_hz for w in record(lambda t: ~np.isin(np.round(t * 100).astype(int), runs)).complete_windows()] == [0.1, 0.3]


def test_a_welch_window_counts_every_missing_tick_as_a_hole() -> None:
    """A chirp window is analysed by Welch on the samples as a uniform grid: there a skipped tick shifts the rest,
    so the 1 % limit holds for all missing rows."""
    t = np.arange(10_001) * 0.01
    t = t[~np.isin(np.round(t * 100).astype(int), scattered(50))]
    chirp = SweepRecord(t=t, u=np.sin(t), y=np.cos(t), input_field="u", output_field="y", windows=(SineSegment(0.2, 40.0, 60.0),),
                        excitation=CHIRP)
    assert chirp.complete_windows() == []
