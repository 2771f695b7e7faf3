"""``rig bench --json``: one run yields every figure of the issue under its exact key, with the right type.

Values are not asserted: speed is measured by ``rig bench`` and ``benchmarks/``,
never tested, on this shared machine.
"""

from __future__ import annotations

import math
import os

import pytest

from rig.cli import main
from rig import hostinfo
from rig.commands import bench
from rig.perf import loops, targets
from tests.conftest import run_cli_json

NUMBERS = [
    "loop.p50_us", "loop.p99_us", "loop.p999_us", "loop.max_us", "loop.overrun_fraction",
    "baseline_sleep.p99_us", "baseline_deadline.p99_us", "latency.p50_us", "latency.p99_us",
    "logger.msgs_per_s", "logger.baseline_msgs_per_s", "logger.cpu_fraction",
    "logger.loop_us_per_msg", "logger.baseline_loop_us_per_msg",
    "lockstep.helicopter_x_realtime", "lockstep.gimbal_x_realtime", "lockstep.gimbal_batch_x_realtime",
    "lockstep.helicopter_baseline_x_realtime", "lockstep.gimbal_baseline_x_realtime",
    "lockstep.gimbal_batch_baseline_x_realtime", "lockstep.gimbal_batch_1thread_x_realtime",
    "lockstep.gimbal_batch_busy_x_realtime", "lockstep.gimbal_batch_open_loop_x_realtime",
    "lockstep.helicopter_firmware_x_realtime", "lockstep.gimbal_firmware_x_realtime", "identify.seconds",
]


def test_bench_json_has_every_figure(capsys):
    out = run_cli_json(capsys, "bench", "--duration", "0.05", "--fifo", "0")
    for key in NUMBERS:
        assert isinstance(out[key], float) and math.isfinite(out[key]) and out[key] >= 0, key
    assert out["loop.fifo"] is False  # --fifo 0: the FIFO measurement is skipped
    # the host the figures were measured on (rig.hostinfo, of the loop's CPU)
    assert out["host.kernel"] == f"{os.uname().release} {os.uname().version}" and isinstance(out["host.preempt_rt"], bool)
    assert out["host.governors"] == (", ".join(f"CPU {c} {g}" for c, g in hostinfo.governors(loops.default_cpu()).items())
                                     or "none shown")
    assert 0 <= out["loop.overrun_fraction"] <= 1 and 0 <= out["logger.cpu_fraction"]
    assert out["loop.p50_us"] <= out["loop.p99_us"] <= out["loop.p999_us"] <= out["loop.max_us"]
    assert out["latency.p50_us"] <= out["latency.p99_us"]
    assert 0 <= out["latency.no_sample_fraction"] <= 1
    assert out["loop.cycles"] >= 1
    assert out["lockstep.gimbal_batch_threads"] == bench.lockstep.batch_threads() >= 1
    # where a lockstep cycle goes, against the per-cycle budget of the targets (50× at 1 kHz, 500× at 100 Hz)
    assert out["gimbal_cycle.budget_us"] == pytest.approx(20.0) and out["helicopter_cycle.budget_us"] == pytest.approx(20.0)
    for group in ("gimbal_cycle", "helicopter_cycle"):
        for part in ("ioboard_driver", "ioboard_emulator", "world", "experiment", "session", "logging"):
            assert out[f"{group}.{part}_us"] > 0, (group, part)
    assert out["gimbal_cycle.imu_driver_us"] > 0 and "helicopter_cycle.imu_driver_us" not in out  # the helicopter has no IMU
    report = bench.report(out)
    assert report[0].startswith("host ") and out["host.kernel"] in report[0] and out["host.governors"] in report[0]
    lines = [line for line in report if "µs by part" in line]
    assert len(lines) == 2 and "50× needs ≤ 20" in lines[0] and "500× needs ≤ 20" in lines[1]
    # the helicopter's LTI plant has no kernel: its "baseline" times the same code, and the report says so
    assert out["lockstep.helicopter_plant_compiled"] is False and out["lockstep.gimbal_plant_compiled"] is True
    helicopter = next(line for line in report if line.startswith("lockstep helicopter"))
    gimbal = next(line for line in report if line.startswith("lockstep gimbal hold"))
    assert bench.SAME_PATH in helicopter and "pure-Python" not in helicopter
    assert "pure-Python plants" in gimbal and bench.SAME_PATH not in gimbal
    assert "C firmware board" in helicopter and "C firmware board" in gimbal
    # the targets' verdicts on this run's own figures; a 3-s identification log is not the 10-minute target's
    judged = targets.verdicts(out)
    assert out["targets.checked"] == len(judged) == len(targets.TARGETS) - 1 and "targets.identify" not in out
    assert all(out[f"targets.{name}"] is met for name, (_, met) in judged.items())
    assert out["targets.lockstep_gimbal"] is (out["lockstep.gimbal_x_realtime"] >= 50)
    assert report[-len(judged) - 1] == f"targets for this machine: {out['targets.met']} of {len(judged)} met"


def test_bench_refuses_a_duration_too_short_to_measure(capsys):
    with pytest.raises(SystemExit) as exited:
        main(["bench", "--duration", "0.001"])
    assert exited.value.code == 2 and "--duration: must be a finite number of seconds ≥ 0.01" in capsys.readouterr().err


def test_bench_only_measures_the_sections_asked_for_and_the_host(capsys):
    out = run_cli_json(capsys, "bench", "--duration", "0.05", "--fifo", "0", "--only", "cycle", "--only", "identify")
    groups = {key.split(".", 1)[0] for key in out}
    assert groups == {"host", "gimbal_cycle", "helicopter_cycle", "identify", "targets"}, groups
    assert out["targets.checked"] == 0  # no target is set on the parts, and a 3-s log is not the 10-minute one
    assert out["identify.seconds"] > 0 and out["gimbal_cycle.budget_us"] == pytest.approx(20.0)
    report = bench.report(out)
    # no loop figures: neither the loop's header nor its p99 ratio (which would read 0×); the parts stand alone
    assert report[0].startswith("host ") and not any("loop period error" in line or "lower than" in line for line in report)
    assert len(report) == 4 and report[1].startswith("  a gimbal hold 1 kHz cycle, µs by part")
    assert report[2].startswith("  a helicopter sweep 100 Hz cycle, µs by part") and report[3].startswith("identification of a")


def test_bench_only_refuses_a_section_it_does_not_have(capsys):
    with pytest.raises(SystemExit) as exited:
        main(["bench", "--only", "lockstp"])
    err = capsys.readouterr().err
    assert exited.value.code == 2 and "--only: invalid choice: 'lockstp'" in err and "'lockstep'" in err
