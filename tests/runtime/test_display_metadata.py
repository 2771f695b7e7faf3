"""``rig info`` and ``rig report`` show a log whose summary record was edited into what rig never writes: the bad part
is left out and named in one line, the rest shown (they raised AttributeError / TypeError tracebacks before)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from rig.cli import main
from tests.conftest import ROOT, edited_log

SOURCE = ROOT / "logs" / "gimbal-hold.mcap"  # a finalized reference log: imu and ioboard in its device_stats


def _edited(tmp_path: Path, key: str, value: Any) -> Path:
    def edit(summary: dict[str, Any]) -> None:
        summary[key] = value

    return edited_log(SOURCE, tmp_path / "edited.mcap", "summary", edit)


def _info(capsys, log: Path, *extra: str) -> str:
    assert main(["info", str(log), *extra]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    return out


def _bare(text: str) -> str:
    """``text`` without whitespace: rich wraps a long word (a path) anywhere at the console's width."""
    return "".join(text.split())


@pytest.mark.parametrize("stats, key, shown", [
    ("oops", "device_stats", "expected a table, got 'oops'"),
    ([1, 2], "device_stats", "expected a table, got [1, 2]"),
    ({"ioboard": "bad", "imu": {"samples": 7, "parse_errors": 0}}, "device_stats.ioboard", "expected a table, got 'bad'"),
])
def test_rig_info_leaves_out_a_device_stats_that_is_not_a_table_and_says_so(tmp_path, capsys, stats, key, shown) -> None:
    log = _edited(tmp_path, "device_stats", stats)
    text = _bare(_info(capsys, log))
    assert _bare(f"not shown: {log}: metadata 'summary': {key}: {shown}") in text
    assert "stop:completed" in text and "roll.rms_error_rad" in text  # the rest of the summary is shown
    if isinstance(stats, dict):
        assert "deviceimu:" in text and "samples7,parse_errors0" in text  # the good device keeps its counters
    info = json.loads(_info(capsys, log, "--json"))
    assert info["metadata_problems"] == [f"{log}: metadata 'summary': {key}: {shown}"]
    assert "ioboard" not in info["devices"] or set(info["devices"]["ioboard"]) == {"sample_rate_hz"}


def test_rig_info_leaves_out_metrics_that_are_not_a_table(tmp_path, capsys) -> None:
    log = _edited(tmp_path, "metrics", "oops")
    text = _bare(_info(capsys, log))
    assert _bare(f"not shown: {log}: metadata 'summary': metrics: expected a table, got 'oops'") in text
    assert "deviceioboard:" in text and "samples" in text


def test_rig_report_renders_a_page_with_the_bad_device_stats_named_in_its_health_table(tmp_path, capsys) -> None:
    log = _edited(tmp_path, "device_stats", {"ioboard": 5, "imu": {"parse_errors": 3}})
    out = tmp_path / "page"
    assert main(["report", str(log), "--out", str(out)]) == 0
    assert capsys.readouterr().err == ""
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "<td>imu</td><td>parse_errors</td><td>3</td>" in page
    assert "not shown</td><td>" in page and "device_stats.ioboard: expected a table, got 5" in page
