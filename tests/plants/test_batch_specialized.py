"""Batch kernels specialized on shared coefficients, the finite-value tape rules and the batch's held input.

The specialized kernel bakes the coefficients every member shares into the
C source as literals; these tests check it against the generic kernel and the
pure-Python equations, that a coefficient which differs between members is
read per member, and when ``HeldInput`` applies each command.
"""

from __future__ import annotations

import math

from pathlib import Path

import numpy as np
import pytest

from plants import kernels, registry
from plants.batch import BatchSimulator, HeldInput
from plants.simulate import Simulator
from plants.trace import Tape, leaves
from rig import config

RIGS = Path(__file__).resolve().parents[2] / "rigs"


def _plant(rig: str = "gimbal-quad.toml", sets: list[str] = ()):
    return registry.build(config.load(RIGS / rig, list(sets))[0].plant)


def _run(sim, u0: np.ndarray, steps: int, per_member: bool = False) -> np.ndarray:
    """1-kHz steps with a wobbling input (one row, or a different row per member); the final state."""
    n = len(sim.x)
    for k in range(steps):
        wobble = 1 + 0.05 * np.sin(k / 15 + (np.arange(n)[:, None] if per_member else 0.0))
        sim.set_input(u0 * wobble)
        sim.advance_to((k + 1) * 1e-3)
    return np.array(sim.x)


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    return float(np.max(np.abs(a - b))) <= 1e-9 * max(1.0, float(np.max(np.abs(b))))


def test_specialized_kernel_agrees_with_the_generic_one_over_one_second():
    plants = [_plant(sets=[f"plant.vehicle_mass_kg={1.2 * m}"]) for m in np.linspace(0.9, 1.1, 5)]
    x0, u0 = plants[0].operating_point()
    runs = []
    for specialize in (True, False):
        sim = BatchSimulator(plants, 1e-3, specialize=specialize)
        assert sim._kernel is not None
        sim.x = np.tile(x0 + np.linspace(0.05, 0.15, len(x0)), (5, 1))
        runs.append(_run(sim, u0, 1000, per_member=True))
    special, generic = runs
    assert len(np.unique(special[:, 3])) == 5
    assert _close(special, generic)


def test_a_member_varying_coefficient_is_read_per_member_never_baked_in():
    """Members differ in the stop stiffness only (mass shared): that coefficient is not shared and the kernel reads it."""
    plants = [_plant(sets=[f"plant.stop_stiffness_nm_rad={k}"]) for k in (30.0, 50.0, 80.0)]
    rows = np.array([leaves(p.c) for p in plants])
    varying = [int(k) for k in np.flatnonzero((rows != rows[0]).any(axis=0))]
    assert varying
    x0, u0 = plants[0].operating_point()
    start = x0.copy()
    start[1:3] = 0.45  # beyond the 0.35-rad stops: the stiffness acts
    sim = BatchSimulator(plants, 1e-3)
    assert not set(varying) & set(sim.shared) and len(sim.shared) == rows.shape[1] - len(varying)
    assert set(varying) <= set(sim._kernel.used)
    sim.x = np.tile(start, (3, 1))
    compiled = _run(sim, u0, 300)
    with kernels.disabled():
        python = []
        for p in plants:
            one = Simulator(p, 1e-3)
            one.x = start.copy()
            python.append(_run(one, u0, 300))
    python = np.array(python)
    assert len(np.unique(compiled[:, 1])) == 3  # the stiffness made a difference
    assert _close(compiled, python)


def test_identical_members_share_every_coefficient_and_match_the_python_simulator():
    plants = [_plant() for _ in range(3)]
    x0, u0 = plants[0].operating_point()
    start = x0 + np.linspace(0.05, 0.15, len(x0))
    sim = BatchSimulator(plants, 1e-3)
    assert len(sim.shared) == len(leaves(plants[0].c)) and sim._kernel.used == []
    sim.x = np.tile(start, (3, 1))
    compiled = _run(sim, u0, 1000)
    with kernels.disabled():
        one = Simulator(plants[0], 1e-3)
        one.x = start.copy()
        python = _run(one, u0, 1000)
    assert np.array_equal(compiled[0], compiled[2])
    assert _close(compiled, np.tile(python, (3, 1)))


def test_per_member_inputs_on_the_specialized_kernel_match_the_python_batch():
    """(N, m) commands (u_stride NU) alternating with one-row commands (u_stride 0)."""
    plants = [_plant(sets=[f"plant.vehicle_mass_kg={1.2 * m}"]) for m in np.linspace(0.9, 1.1, 6)]
    x0, u0 = plants[0].operating_point()

    def run():
        sim = BatchSimulator(plants, 1e-3)
        sim.x[:] = x0 + 0.1
        for k in range(400):
            u = u0 * (1 + 0.05 * np.sin(k / 15 + np.arange(6)[:, None])) if k % 50 < 25 else u0 * (1 + 0.01 * k / 400)
            sim.set_input(u)
            sim.advance_to((k + 1) * 1e-3)
        return np.array(sim.x)

    compiled = run()
    with kernels.disabled():
        python = run()
    assert _close(compiled, python)


@pytest.mark.parametrize("delays", [[0.004] * 4, [0.0, 0.0021, 0.004, 0.004]])
def test_held_input_applies_each_command_at_the_first_step_after_its_delay(delays):
    """A command at t [s] reaches input i at step ceil((t + delay_i) / step); a row holds for every member."""
    n, m, step = 3, 4, 1e-3
    held = HeldInput(n, m, step, np.array(delays))
    row = np.array([1.0, 2.0, 3.0, 4.0])
    members = np.arange(12.0).reshape(n, m) + 10.0
    first = [math.ceil(d / step - 1e-9) for d in delays]  # the row, commanded at t = 0
    second = [math.ceil((0.0013 + d) / step - 1e-9) for d in delays]  # per member, between steps 1 and 2
    seen = []
    for k in range(8):
        if k == 0:
            held.command(row, 0.0, 0)
            row[...] = 99.0  # the caller's array is not held
        if k == 1:
            held.command(members, 0.0013, 1)
        held.at(k)
        seen.append(np.array(held.value))
    for k, value in enumerate(seen):
        for i in range(m):
            expected = members[:, i] if k >= second[i] else (np.full(n, i + 1.0) if k >= first[i] else np.zeros(n))
            assert np.array_equal(value[:, i], expected), (k, i)


def test_the_finite_rules_fold_zeros_only_when_asked():
    exact, finite = Tape(), Tape(finite=True)
    for tape in (exact, finite):
        a = tape.add("x", 0.0)
        b = tape.add("x", 1.0)
        tape.products = (a * 0.0, a + 0.0, 0.0 - a, a - a, 0.0 / b, a * 0.0 + b)
    assert all(hasattr(r, "index") for r in exact.products)  # all kept: exact for every input
    zero, plus, minus, diff, quotient, sum_ = finite.products
    assert zero == 0.0 and diff == 0.0 and quotient == 0.0
    assert plus.index == 0 and sum_.index == 1 and finite.nodes[minus.index] == ("neg", (0,))


def test_a_batch_refuses_settings_and_times_it_cannot_simulate():
    """As ``Simulator`` (one check): a negative delay was taken; a NaN step or time raised "cannot convert float NaN
    to integer" (exploratory testing)."""
    plant = _plant()
    with pytest.raises(ValueError, match="^delay_s must be a finite number >= 0, got -1.0$"):
        BatchSimulator([plant], 1e-3, delay_s=-1.0)
    with pytest.raises(ValueError, match="^step_s must be a finite number > 0, got nan$"):
        BatchSimulator([plant], math.nan)
    with pytest.raises(ValueError, match=r"^advance_to needs a finite time \[s\], got nan$"):
        BatchSimulator([plant], 1e-3).advance_to(math.nan)
