"""What of this host shapes a wall-clock loop's timing, as the kernel shows it: its preemption model, the frequency
governor of each CPU the loop may run on, and the CPUs kept from the scheduler (``isolcpus``) and the tick
(``nohz_full``).

``facts(cpus)`` goes into every wall-clock run's log (metadata ``host``), so the timings of two runs can be told
apart by their hosts. ``governor_warnings(cpus)`` names a loop CPU whose governor is not ``performance``: the README's
"running on the bench" advises against it, since a CPU that idles down between cycles wakes late and runs the next
cycle slowly until it ramps up. ``SYSFS`` is where the kernel shows all this.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from typing import Any

SYSFS = "/sys"


def _read(relative: str) -> str | None:
    """The stripped text of ``SYSFS/relative``, or None when the kernel does not show it (a VM without cpufreq)."""
    try:
        with open(os.path.join(SYSFS, relative)) as f:
            return f.read().strip()
    except OSError:
        return None


def governors(cpus: Iterable[int]) -> dict[int, str]:
    """The frequency governor (``performance``, ``powersave``, ``schedutil`` …) of each of ``cpus`` that has one."""
    found = {cpu: _read(f"devices/system/cpu/cpu{cpu}/cpufreq/scaling_governor") for cpu in sorted(cpus)}
    return {cpu: governor for cpu, governor in found.items() if governor}


def facts(cpus: Iterable[int]) -> dict[str, Any]:
    """The kernel (release and version), whether it is PREEMPT_RT, the governors of ``cpus`` (by CPU, as text), and
    the isolated and tickless CPU lists (the kernel's own notation, ``""`` for none)."""
    uname = os.uname()
    return {
        "kernel": f"{uname.release} {uname.version}",
        "preempt_rt": _read("kernel/realtime") == "1" or "PREEMPT_RT" in uname.version,
        "governors": {str(cpu): governor for cpu, governor in governors(cpus).items()},
        "isolated_cpus": _read("devices/system/cpu/isolated") or "",
        "nohz_full_cpus": _read("devices/system/cpu/nohz_full") or "",
    }


def governor_warnings(cpus: Iterable[int]) -> list[str]:
    """One line per CPU of ``cpus`` whose governor is not ``performance``, with the command that sets it."""
    return [f"CPU {cpu} runs the {governor!r} frequency governor: between cycles it may idle down, then wake late and run "
            f"the next cycle slowly; set it with `sudo cpupower -c {cpu} frequency-set -g performance` (README, running on the bench)"
            for cpu, governor in governors(cpus).items() if governor != "performance"]
