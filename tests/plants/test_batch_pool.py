"""The threads that share a batch call's blocks (``plants/batch_pool.c``): correct with concurrent callers and after a
fork, as many workers as asked for, asleep when idle; one call for the steps between two input changes.

Results are compared bit for bit with one thread's: every block is the same
operations on the same members, whoever computes it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from plants import batch
from plants.batch import BatchSimulator
from tests.plants.test_kernels import DISTURBED, _plants, sharing

ROOT = Path(__file__).resolve().parents[2]


def _run(plants: list, threads: int, steps: int = 300, share: str = "always") -> np.ndarray:
    """``steps`` 1-ms steps of a batch of ``plants`` with member-wise inputs, its kernel sharing as ``share`` says."""
    x0, u0 = plants[0].operating_point()
    sim = BatchSimulator(plants, 1e-3, threads=threads)
    sim.x = np.tile(x0, (len(plants), 1)) + np.linspace(0.0, 0.1, len(plants))[:, None]
    with sharing(sim, share):
        for k in range(steps):
            sim.set_input(u0 * (1 + 0.05 * np.sin(k / 15 + np.arange(len(plants))[:, None])))
            sim.advance_to((k + 1) * 1e-3)
    return sim.x.copy()


def test_two_python_threads_stepping_batches_of_one_kernel_at_once_each_get_one_threads_results():
    """ctypes lets go of the GIL during a call, so both callers are in the same library's pool at once: one uses the
    workers (sharing every call), the other steps its batch alone (``caller_lock``); neither sees the other's blocks."""
    plants = _plants("gimbal-quad.toml", 40)
    expected = _run(plants, 1)
    results: dict[int, np.ndarray] = {}
    start = threading.Barrier(2)

    def caller(i: int) -> None:
        start.wait()
        results[i] = _run(plants, 2, steps=600)

    callers = [threading.Thread(target=caller, args=(i,)) for i in range(2)]
    for t in callers:
        t.start()
    for t in callers:
        t.join()
    longer = _run(plants, 1, steps=600, share="measure")
    with pytest.raises(ValueError, match=r"sharing mode must be one of \['measure', 'never', 'always'\], got 'sometimes'"):
        BatchSimulator(plants, 1e-3, threads=2).share("sometimes")
    assert not np.array_equal(longer, expected)  # the 600-step state is not the 300-step one
    assert np.array_equal(results[0], longer) and np.array_equal(results[1], longer)


_CHILD = """
import json, os, sys, time
import numpy as np
sys.path.insert(0, {root!r})
from tests.plants.test_batch_pool import _run
from tests.plants.test_kernels import DISTURBED, _plants, sharing

def tasks():
    return len(os.listdir("/proc/self/task"))

plants = _plants("gimbal-quad.toml", 40)
single = _run(plants, 1)
before = tasks()
measured = _run(plants, 3, share="measure")  # 300 small calls: ~2 ms, within the first epoch, which goes alone
alone = tasks() - before
_run(plants, 3, steps=20000, share="measure")  # ~80 ms of calls here (10 needed): the second epoch shares
shared_later = tasks() - before
threaded = _run(plants, 3)
grown = tasks() - before
cpu0, wall0 = time.process_time(), time.perf_counter()
time.sleep(0.3)
idle_cpu = (time.process_time() - cpu0) / (time.perf_counter() - wall0)
read, write = os.pipe()
pid = os.fork()
if pid == 0:
    alone = tasks()
    again = _run(plants, 2)
    os.write(write, json.dumps({{"alone": alone, "after": tasks(), "same": bool(np.array_equal(again, single))}}).encode())
    os._exit(0)
os.waitpid(pid, 0)
child = json.loads(os.read(read, 1000))
same = bool(np.array_equal(threaded, single) and np.array_equal(measured, single))
print(json.dumps({{"alone": alone, "shared_later": shared_later, "grown": grown, "same": same, "idle_cpu": idle_cpu,
                  "child": child}}))
"""


def test_workers_are_started_as_asked_sleep_when_idle_and_a_forked_child_makes_its_own():
    """In a fresh interpreter: a short batch that lets the kernel choose starts no worker (its first 10-ms epoch goes
    alone), a longer one starts two for three threads (its second epoch shares), and sharing every call keeps them.
    0.3 s after the batch the process uses almost no CPU (the workers spin 0.2 ms, then sleep: spinning on would be
    200 % of a core). A child forked afterwards has none of its parent's workers, starts its own (``pthread_atfork``),
    and gets one thread's results."""
    out = subprocess.run([sys.executable, "-c", _CHILD.format(root=str(ROOT))], capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.splitlines()[-1])
    assert got["alone"] == 0 and got["shared_later"] == 2 and got["grown"] == 2
    assert got["same"]
    assert got["idle_cpu"] < 0.1
    assert got["child"]["same"]
    assert got["child"]["after"] - got["child"]["alone"] == 1  # threads=2: one worker of its own



def test_one_advance_over_many_steps_is_the_step_by_step_run_bit_for_bit():
    """A disturbed gimbal batch (its torque and gust terms depend on t) with a 2.5-ms input delay and 40 commands
    given up front for every 50 ms: a long advance is split where each takes effect and runs each stretch in one C
    call. Advancing 1 ms at a time, 370 ms at a time or 2 s at once, on one thread or three, gives the same states
    bit for bit."""
    plants = _plants("gimbal-quad.toml", 13, DISTURBED["torque and gust"])
    x0, u0 = plants[0].operating_point()

    def run(chunk_steps: int, threads: int) -> np.ndarray:
        sim = BatchSimulator(plants, 1e-3, delay_s=2.5e-3, threads=threads)
        sim.x = np.tile(x0, (13, 1)) + np.linspace(0.0, 0.1, 13)[:, None]
        for k in range(40):
            sim.set_input(u0 * (1 + 0.05 * np.sin(k / 3 + np.arange(13)[:, None])), t=k * 0.05)
        with sharing(sim, "always"):
            for step in range(chunk_steps, 2000 + chunk_steps, chunk_steps):
                sim.advance_to(min(step, 2000) * 1e-3)
        return sim.x.copy()

    stepwise = run(1, 1)
    assert np.isfinite(stepwise).all() and len(np.unique(stepwise[:, 3])) == 13
    for chunk_steps, threads in ((1, 3), (370, 1), (370, 3), (2000, 1), (2000, 3)):
        assert np.array_equal(run(chunk_steps, threads), stepwise), (chunk_steps, threads)



def test_a_long_advance_is_cut_into_calls_of_bounded_work_that_python_can_interrupt_between(monkeypatch):
    """``CALL_WORK`` member RK4 steps per kernel call at most: 13 members and a work bound of 1 300 make calls of at
    most 100 steps. 2 s at 1 kHz, the command taking effect after the ESCs' 4-ms delay: one call of 4 steps, then
    one of 1 996, or 20 of at most 100 (Ctrl-C is seen between two), with the same states bit for bit."""
    plants = _plants("gimbal-quad.toml", 13)
    x0, u0 = plants[0].operating_point()

    def run() -> tuple[np.ndarray, list[int]]:
        sim = BatchSimulator(plants, 1e-3, threads=2)
        sim.x = np.tile(x0, (13, 1)) + np.linspace(0.0, 0.1, 13)[:, None]
        sim.set_input(u0)
        kernel = sim._kernel
        kernel_call, spans = kernel.batch_args, []

        def counted(at: int, k0: int, steps: int) -> None:
            spans.append(steps)
            kernel_call(at, k0, steps)

        kernel.batch_args = counted
        try:
            sim.advance_to(2.0)
        finally:
            kernel.batch_args = kernel_call
        return sim.x.copy(), spans

    whole, calls = run()
    assert calls == [4, 1996]
    monkeypatch.setattr(batch, "CALL_WORK", 1300)
    cut, calls = run()
    assert calls == [4] + [100] * 19 + [96]
    assert np.array_equal(cut, whole)
