"""Lockstep simulation speed [× real time]: the helicopter sweep, the gimbal hold, a gimbal batch.

Runs go through the whole runtime (codecs, emulators, world, session,
logging) on the virtual clock; the batch steps ``plants.batch.BatchSimulator``
directly. × real time is simulated seconds per wall second (batch:
member-seconds per wall second).
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from experiments.sweep import SweepExperiment, SweepParams
from plants import kernels, registry
from plants.batch import BatchSimulator
from rig import config, session
from rig.perf.loops import GIMBAL, ROOT, hold

HELICOPTER = ROOT / "rigs" / "helicopter.toml"
BATCH_STEP_S = 1e-3


FIRMWARE_BOARD = ["devices.ioboard.emulator=firmware"]  # the I/O board served by the C firmware (drivers.ioboard.firmware_sim)


def sweep(out: Path, settle_s: float = 150.0, writer: type | None = None, overrides: list[str] = ()) -> session.RunSummary:
    """``rig run sweep`` on the helicopter rig at its 100 Hz: one 0.085-Hz segment after ``settle_s`` [s] of settling.

    ``writer`` replaces the session's ``LogWriter`` (a baseline logger); ``overrides`` are ``--set`` items.
    """
    cfg, doc = config.load(HELICOPTER, list(overrides))
    params = SweepParams(freq_hz=[0.085], amplitude=0.02, offset=0.17, settle_s=settle_s)
    experiment = SweepExperiment(params, registry.build(cfg.plant))
    original = session.LogWriter
    session.LogWriter = writer or original
    try:
        return session.run(cfg, doc, experiment, "lockstep", str(out), overwrite=True)
    finally:
        session.LogWriter = original


def gimbal_hold(out: Path, seconds: float, overrides: list[str] = ()) -> session.RunSummary:
    """The gimbal hold in lockstep at 1 kHz (I/O board + Razor IMU codecs, logging on); ``overrides`` are ``--set`` items."""
    return hold("lockstep", 1000.0, seconds, out, list(overrides))


def gimbal_batch(n: int, seconds: float, rig: Path = GIMBAL, threads: int = 1, open_loop: bool = False) -> float:
    """Member-seconds per wall second of ``n`` gimbals (vehicle mass ±10 %) stepped at 1 kHz from hover,
    the compiled kernel's blocks shared by ``threads`` threads.

    Each 1-ms step sets the input, advances and reads the outputs, as a controller in the loop would; with
    ``open_loop``, one ``advance_to`` covers the whole span (a Monte Carlo run of a planned input: one C call).
    """
    base = registry.build(config.load(rig)[0].plant)
    key = "vehicle_mass_kg"
    plants = [registry.build(config.load(rig, [f"plant.{key}={getattr(base.params, key) * m}"])[0].plant)
              for m in np.linspace(0.9, 1.1, n)]
    x0, u0 = base.operating_point()
    sim = BatchSimulator(plants, BATCH_STEP_S, threads=threads)
    sim.x[:] = x0
    steps = max(1, int(seconds / BATCH_STEP_S))
    t0 = time.perf_counter()
    if open_loop:
        sim.set_input(u0)
        sim.advance_to(steps * BATCH_STEP_S)
        sim.output()
        return n * steps * BATCH_STEP_S / (time.perf_counter() - t0)
    for k in range(steps):
        sim.set_input(u0)
        sim.advance_to((k + 1) * BATCH_STEP_S)
        sim.output()
    return n * steps * BATCH_STEP_S / (time.perf_counter() - t0)


def batch_threads() -> int:
    """The threads a batch gets here: one per CPU this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@contextlib.contextmanager
def busy_neighbour() -> Iterator[None]:
    """Within the block, one CPU-bound process runs beside this one (a shared machine's other work).

    It shows what a batch on every CPU does when one of them is busy: a worker the host holds up must not hold up
    every step (``plants/batch_pool.c``).
    """
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.2)  # past its start-up
        yield
    finally:
        hog.kill()
        hog.wait()


def steps_compiled(rig: Path) -> bool:
    """Whether the plant of ``rig`` is stepped by a compiled kernel (``plants.kernels``).

    The helicopter's piecewise-LTI models are not ``VectorPlant``s: they step by exact ZOH matrices and have no
    kernel, so under ``pure_python()`` they run the same code and their two figures differ by this machine's noise.
    """
    return kernels.kernel_for(registry.build(config.load(rig)[0].plant)) is not None


def pure_python():
    """Within the block, plants run their pure-Python equations (the baseline of the compiled kernels)."""
    return kernels.disabled()
