"""Compiled plant kernels (``plants.kernels``) give the Python equations' results within 1e-9, single and batch.

Each comparison runs the same inputs through the compiled path and, inside
``kernels.disabled()``, through the pure-Python lane equations.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from plants import kernels, registry
from plants.batch import BatchSimulator
from plants.simulate import Simulator
from rig import config

RIGS = Path(__file__).resolve().parents[2] / "rigs"


def _plants(rig: str, n: int = 1, extra: list[str] = ()) -> list:
    return [registry.build(config.load(RIGS / rig, [f"plant.vehicle_mass_kg={1.2 * m}", *extra])[0].plant)
            for m in np.linspace(0.9, 1.1, n)]


def _drive(sim, u0: np.ndarray, steps: int, step_s: float) -> np.ndarray:
    """A wobbling input around ``u0``, held over steps; returns the final state."""
    for k in range(steps):
        sim.set_input(u0 * (1 + 0.05 * np.sin(k / 15)))
        sim.advance_to((k + 1) * step_s)
    return np.array(sim.x)


@pytest.mark.parametrize("rig", ["gimbal-quad.toml", "gimbal-birotor.toml"])
def test_compiled_single_run_matches_python(rig):
    def run():
        plant = _plants(rig)[0]
        x0, u0 = plant.operating_point()
        sim = Simulator(plant, 1e-3)
        sim.x = x0 + np.linspace(0.05, 0.15, len(x0))  # off level and off hover: every term works
        assert (sim._kernel is not None) == kernels._enabled
        return _drive(sim, u0, 400, 7e-4)  # advance times off the step grid: pieces of several lengths

    compiled = run()
    with kernels.disabled():
        python = run()
    assert np.max(np.abs(compiled - python)) <= 1e-9 * max(1.0, np.max(np.abs(python)))


def test_compiled_batch_matches_python_batch():
    def run():
        plants = _plants("gimbal-quad.toml", 8)
        x0, u0 = plants[0].operating_point()
        sim = BatchSimulator(plants, 1e-3)
        sim.x[:] = x0 + 0.1
        return _drive(sim, u0, 300, 1e-3)

    compiled = run()
    with kernels.disabled():
        python = run()
    assert len(np.unique(compiled[:, 3])) == 8  # the members really differ
    assert np.max(np.abs(compiled - python)) <= 1e-9 * np.max(np.abs(python))


def test_rhs_of_the_kernel_is_the_plants_f_at_random_points():
    plant = _plants("gimbal-quad.toml")[0]
    other = registry.build(config.load(RIGS / "helicopter-3dof.toml")[0].plant)
    rng = np.random.default_rng(3)
    for p in (plant, other):
        k = kernels.kernel_for(p)
        x0, u0 = p.operating_point()
        for _ in range(5):
            x = x0 + 0.3 * rng.standard_normal(len(x0))
            u = u0 + 0.1 * rng.standard_normal(len(u0))
            assert np.allclose(k.rhs(0.4, x, u, k.params(p)), p.f(0.4, x, u, p.params), rtol=1e-12, atol=1e-12)


def test_a_time_varying_disturbance_keeps_the_python_path():
    """The disturbance torque is NumPy code on t (not lane equations): not traceable, so no kernel, and the reason is kept."""
    plant = _plants("gimbal-quad.toml", extra=["plant.disturbances.torque.amplitude_nm=[0.1, 0.1, 0.15]"])[0]
    assert kernels.kernel_for(plant) is None
    assert "not traceable" in kernels.why_not["gimbal"]
    assert Simulator(plant, 1e-3)._kernel is None
