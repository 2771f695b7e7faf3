"""What of the host shapes a wall-clock run's timing goes into its log (metadata ``host``), and a bench run names a
loop CPU whose frequency governor is not ``performance``, on stderr and as a ``cpu_governor`` warning.

The kernel's ``/sys`` (``rig.hostinfo.SYSFS``) is a folder of the test's where a case needs values this VM does not
have (it shows no cpufreq); the ports are real ptys served by ``rig emulate``.
"""

from __future__ import annotations

import json
import os

from rig import hostinfo, logread
from tests.conftest import ROOT, bench_ports, emulators_served, run_cli, stall_tolerant

GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"


def fake_sysfs(root, governors: dict[int, str], isolated: str = "", realtime: str | None = None) -> None:
    """``root`` as the kernel's ``/sys`` with a ``scaling_governor`` per CPU of ``governors``."""
    cpu = root / "devices" / "system" / "cpu"
    for n, governor in governors.items():
        (cpu / f"cpu{n}" / "cpufreq").mkdir(parents=True)
        (cpu / f"cpu{n}" / "cpufreq" / "scaling_governor").write_text(governor + "\n")
    cpu.mkdir(parents=True, exist_ok=True)
    (cpu / "isolated").write_text(isolated + "\n")
    if realtime is not None:
        (root / "kernel").mkdir()
        (root / "kernel" / "realtime").write_text(realtime + "\n")


def test_the_facts_and_the_cpus_not_at_performance(tmp_path, monkeypatch) -> None:
    fake_sysfs(tmp_path, {0: "performance", 1: "powersave", 2: "schedutil"}, isolated="1-2", realtime="1")
    monkeypatch.setattr(hostinfo, "SYSFS", str(tmp_path))
    uname = os.uname()
    assert hostinfo.facts([1, 0]) == {"kernel": f"{uname.release} {uname.version}", "preempt_rt": True,
                                      "governors": {"0": "performance", "1": "powersave"},
                                      "isolated_cpus": "1-2", "nohz_full_cpus": ""}
    assert hostinfo.governor_warnings([0, 1, 2, 3]) == [  # CPU 3 shows no governor: nothing to say of it
        f"CPU {n} runs the '{g}' frequency governor: between cycles it may idle down, then wake late and run the next "
        f"cycle slowly; set it with `sudo cpupower -c {n} frequency-set -g performance` (README, running on the bench)"
        for n, g in ((1, "powersave"), (2, "schedutil"))]
    assert hostinfo.governor_warnings([0]) == []


def test_a_kernel_that_shows_none_of_it_gives_no_governor_and_no_warning(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(hostinfo, "SYSFS", str(tmp_path / "absent"))
    facts = hostinfo.facts([0, 1])
    assert facts["governors"] == {} and facts["isolated_cpus"] == "" and facts["preempt_rt"] == ("PREEMPT_RT" in os.uname().version)
    assert hostinfo.governor_warnings([0, 1]) == []


def test_a_bench_run_names_a_powersave_loop_cpu_and_logs_the_host(tmp_path, capsys, monkeypatch) -> None:
    """The loop pinned to CPU 1, whose governor is ``powersave`` (CPU 0's, ``performance``, is not the loop's)."""
    fake_sysfs(tmp_path / "sys", {0: "performance", 1: "powersave"})
    monkeypatch.setattr(hostinfo, "SYSFS", str(tmp_path / "sys"))
    out = tmp_path / "bench.mcap"
    with emulators_served(GIMBAL_QUAD) as table:
        code, stdout, err = run_cli(capsys, "run", "hold", "--rig", GIMBAL_QUAD, "--backend", "bench", "--out", out, "--json",
                                    "--cpu", "1", "--set", "experiment.hold.duration_s=0.5", *stall_tolerant(GIMBAL_QUAD),
                                    *bench_ports(table))
    assert code == 0 and json.loads(stdout)["stop_reason"] == "completed", err
    said = [line.removeprefix("rig: ") for line in err.splitlines() if "frequency governor" in line]
    assert said == hostinfo.governor_warnings([1]) and len(said) == 1
    log = logread.read(out)
    warnings = [r["message"] for _, r in log.channel("/events").messages if r["kind"] == "cpu_governor"]
    assert warnings == said
    host = log.metadata["host"]
    assert host["governors"] == {"1": "powersave"} and host["kernel"].startswith(os.uname().release)


def test_an_emulated_run_logs_the_host_and_warns_of_nothing(tmp_path, capsys, monkeypatch) -> None:
    """Emulated: the host is logged (it shapes the timing too), but governors are a bench matter (no line, no event)."""
    fake_sysfs(tmp_path / "sys", {0: "powersave", 1: "powersave"})
    monkeypatch.setattr(hostinfo, "SYSFS", str(tmp_path / "sys"))
    out = tmp_path / "emulated.mcap"
    code, stdout, err = run_cli(capsys, "run", "hold", "--rig", GIMBAL_QUAD, "--backend", "emulated", "--out", out, "--json",
                                "--set", "experiment.hold.duration_s=0.3", *stall_tolerant(GIMBAL_QUAD))
    assert code == 0, err
    log = logread.read(out)
    assert "frequency governor" not in err and not [r for _, r in log.channel("/events").messages if r["kind"] == "cpu_governor"]
    host = log.metadata["host"]
    assert host["governors"] == {str(cpu): "powersave" for cpu in sorted(os.sched_getaffinity(0)) if cpu in (0, 1)}
