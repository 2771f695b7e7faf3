"""Lockstep determinism, per-input delays, batch mode against single runs, the ``rig plant`` command."""

import json

import numpy as np
import pytest

from plants.batch import BatchSimulator
from plants.registry import build
from plants.simulate import Simulator
from rig import cli
from rig.config import load


def run(rig, seed, steps=300):
    cfg, _ = load(rig, [f"plant.seed={seed}", "plant.noise_std=0.001"])
    spec = cfg.plant
    plant = build(spec)
    sim = Simulator(plant, step_s=1e-3, delay_s=spec.delay_s, noise_std=spec.noise_std, seed=spec.seed)
    x0, u0 = plant.operating_point()
    sim.x = x0.copy()
    ys = []
    for k in range(steps):
        sim.set_input(u0 * (1 + 0.05 * np.sin(0.05 * k + np.arange(len(u0)))))
        sim.advance_to((k + 1) * 1e-3)
        ys.append(sim.output())
    return np.array(ys)


@pytest.mark.parametrize("rig", ["rigs/gimbal-quad.toml", "rigs/helicopter-3dof.toml"])
def test_lockstep_runs_are_bit_identical_for_the_same_seed(rig):
    a, b, c = run(rig, 7), run(rig, 7), run(rig, 8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_esc_delay_is_applied_per_input():
    cfg, _ = load("rigs/gimbal-quad.toml")
    plant = build(cfg.plant)
    sim = Simulator(plant, 1e-3)
    sim.set_input([1500.0, 0.0, 0.0, 0.0])  # [plant.esc] command = "us": half throttle
    sim.advance_to(0.004)  # ESC delay 4 ms in the rig file
    assert np.all(sim.x[6:10] == 0.0)
    sim.advance_to(0.006)
    assert sim.x[6] > 0 and np.all(sim.x[7:10] == 0.0)


def test_batch_matches_single_runs():
    masses = [1.0, 1.2, 1.5]
    plants = [build(load("rigs/gimbal-quad.toml", [f"plant.vehicle_mass_kg={m}", f"plant.com_offset_m=[0.0, 0.0, {0.004 * m}]"])[0].plant) for m in masses]
    batch = BatchSimulator(plants, 1e-3)
    singles = [Simulator(p, 1e-3) for p in plants]
    x0, u0 = plants[0].operating_point()
    for s in singles:
        s.x = x0.copy()
    batch.x[:] = x0
    u = u0 + np.array([0.01, -0.01, -0.01, 0.01])
    batch.set_input(u)
    for s in singles:
        s.set_input(u)
    batch.advance_to(0.2)
    for s in singles:
        s.advance_to(0.2)
    assert np.allclose(batch.x, np.array([s.x for s in singles]), rtol=1e-10, atol=1e-13)
    assert not np.allclose(batch.x[0], batch.x[2])  # the members really differ


def test_batch_rejects_mixed_structure():
    a = build(load("rigs/gimbal-quad.toml")[0].plant)
    b = build(load("rigs/gimbal-quad.toml", ["plant.esc.command=normalized"])[0].plant)
    with pytest.raises(ValueError, match="structural"):
        BatchSimulator([a, b], 1e-3)


def test_rig_plant_command_json(capsys, tmp_path):
    png = tmp_path / "bode.png"
    code = cli.main(["plant", "--rig", "rigs/quadrotor-sim.toml", "--set", "plant.model=quadrotor_euler", "--set", "plant.input_mode=rotors", "--linearize", "--json", "--bode", str(png)])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("states", "inputs", "outputs", "A", "B", "C", "D", "eigenvalues", "ctrb_rank", "obsv_rank"):
        assert key in data
    assert data["ctrb_rank"] == 12 and data["obsv_rank"] == 12
    assert all(abs(re) < 1e-6 and abs(im) < 1e-6 for re, im in data["eigenvalues"])
    assert data["inputs"][0] == {"name": "motor1", "unit": "rad/s"}
    assert png.stat().st_size > 1000


def test_rig_plant_command_text_and_bad_key(capsys):
    assert cli.main(["plant", "--rig", "rigs/birotor-sim.toml", "--linearize"]) == 0
    out = capsys.readouterr().out
    assert "controllability rank: 8 of 8" in out and "motor1 [N]" in out
    assert cli.main(["plant", "--rig", "rigs/birotor-sim.toml", "--set", "plant.mass_kgg=2"]) == 2
    assert "plant.mass_kgg" in capsys.readouterr().err
