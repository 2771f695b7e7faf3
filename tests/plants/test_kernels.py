"""Compiled plant kernels (``plants.kernels``) give the Python equations' results within 1e-9, single and batch.

Each comparison runs the same inputs through the compiled path and, inside
``kernels.disabled()``, through the pure-Python lane equations.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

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


@contextlib.contextmanager
def sharing(sim: BatchSimulator, mode: str) -> Iterator[None]:
    """``sim``'s kernel shares as ``mode`` says within the block (``BatchSimulator.share``), and measures again after it."""
    sim.share(mode)
    try:
        yield
    finally:
        sim.share("measure")


DISTURBED = {  # each switches on mid-run, inside an RK4 step (1.2345 s is off the 1-ms grid)
    "load": ["plant.disturbances.load.mass_kg=0.05", "plant.disturbances.load.position_m=[0.16, 0.1, -0.02]",
             "plant.disturbances.load.attach_s=1.2345"],
    "torque and gust": ["plant.disturbances.torque.amplitude_nm=[0.02, 0.02, 0.03]",
                        "plant.disturbances.torque.omega_rad_s=[0.63, 0.63, 1.1]", "plant.disturbances.torque.start_s=1.2345",
                        "plant.disturbances.gust.std_nm=[0.01, 0.0, 0.005]", "plant.disturbances.gust.components=5"],
}


@pytest.mark.parametrize("kind", list(DISTURBED))
def test_a_time_varying_disturbance_compiles_and_matches_python(kind):
    """The load and torque terms are lane equations on t: the disturbed gimbal has a kernel, and 2 s at 1 kHz across
    the switch-on agree with the pure-Python path; the disturbance really moves the plant."""
    def run(extra: list[str]) -> np.ndarray:
        plant = _plants("gimbal-quad.toml", extra=extra)[0]
        x0, u0 = plant.operating_point()
        sim = Simulator(plant, 1e-3)
        assert (sim._kernel is not None) == kernels._enabled, kernels.why_not
        sim.x = x0 + np.linspace(0.02, 0.06, len(x0))
        return _drive(sim, u0, 2000, 1e-3)

    compiled = run(DISTURBED[kind])
    with kernels.disabled():
        python = run(DISTURBED[kind])
    assert np.max(np.abs(compiled - python)) <= 1e-9 * max(1.0, np.max(np.abs(python)))
    assert np.max(np.abs(compiled[:6] - run([])[:6])) > 1e-3  # joint angles and rates: the disturbance acts


def test_equations_outside_the_lane_ops_keep_the_python_path_and_say_why():
    """A plant whose rhs branches on a state value cannot be traced: no kernel, the reason kept, Python results."""
    from plants.base import Signal, VectorPlant

    class Bang(VectorPlant):
        model = "bang"
        states, inputs, outputs = (Signal("x", "m"),), (Signal("u", "m/s"),), (Signal("x", "m"),)

        def coefficients(self, params):
            return SimpleNamespace(rate=float(params))

        def rhs(self, t, x, u, c):
            return np.array([c.rate if x[0] < u[0] else -c.rate])  # a Python branch on a traced value

        def out(self, t, x, u, c):
            return x[..., :1]

    plant = Bang(2.0)
    sim = Simulator(plant, 1e-3)
    assert sim._kernel is None and "not traceable" in kernels.why_not["bang"]
    sim.set_input(np.array([0.5]))
    sim.advance_to(0.1)
    assert sim.x[0] == pytest.approx(0.2)


def test_the_batch_blocks_tanh_from_expm1_is_within_a_few_ulp_of_libm():
    """``TANH_FROM_EXPM1`` against ``math.tanh`` from 1e-300 to 100 in magnitude, both signs, ±0, ±inf, NaN, in a
    vectorized loop as the block calls it: at most 4 ulp measured here (glibc 2.36); 8 allowed for other libmvecs."""
    if not kernels._isa()[2]:
        pytest.skip("no vector math on this machine: the block calls libm's tanh")
    code = "#include <math.h>\n" + kernels._DECLARE_SIMD + kernels.TANH_FROM_EXPM1 + (
        "void many(long n, const double *z, double *out) {\n"
        "    _Pragma(\"omp simd\") for (long i = 0; i < n; i++) out[i] = tanh_expm1(z[i]);\n}\n")
    try:
        lib = ctypes.CDLL(str(kernels._build(code, kernels._flags(True))))
    except OSError as exc:
        pytest.skip(f"no libmvec to link: {exc}")
    rng = np.random.default_rng(1)
    z = np.concatenate([np.where(rng.random(100_000) < 0.5, -1.0, 1.0) * 10 ** rng.uniform(-300, 2, 100_000),
                        np.linspace(-25, 25, 100_001), [0.0, -0.0, 5e-324, -5e-324, 19.06, 400.0, math.inf, -math.inf]])
    out = np.empty_like(z)
    lib.many(ctypes.c_long(len(z)), ctypes.c_void_p(z.ctypes.data), ctypes.c_void_p(out.ctypes.data))
    ref = np.array([math.tanh(v) for v in z])
    assert np.max(np.abs(out - ref) / np.spacing(np.abs(ref))) <= 8.0
    assert np.array_equal(np.signbit(out), np.signbit(ref))  # −0 stays −0
    z, out = np.array([math.nan]), np.zeros(1)
    lib.many(ctypes.c_long(1), ctypes.c_void_p(z.ctypes.data), ctypes.c_void_p(out.ctypes.data))
    assert math.isnan(out[0])


@pytest.mark.parametrize("vector_trig", [True, False])
def test_batch_kernel_matches_the_python_single_simulator(vector_trig):
    """Six differing gimbals, 1 s at 1 kHz off hover: the compiled batch (vector or scalar trig) against pure-Python ``Simulator`` runs."""
    plants = _plants("gimbal-quad.toml", 6)
    x0, u0 = plants[0].operating_point()
    start = x0 + np.linspace(0.05, 0.15, len(x0))
    kernels._loaded.clear()
    was, kernels._vector_trig = kernels._vector_trig, vector_trig
    try:
        batch = BatchSimulator(plants, 1e-3)
    finally:
        kernels._vector_trig = was
        kernels._loaded.clear()
    assert batch._kernel is not None and batch._kernel.vector_trig == (vector_trig and kernels._isa()[2])
    batch.x = np.tile(start, (6, 1))
    compiled = _drive(batch, u0, 1000, 1e-3)
    with kernels.disabled():
        python = []
        for p in plants:
            sim = Simulator(p, 1e-3)
            sim.x = start.copy()
            python.append(_drive(sim, u0, 1000, 1e-3))
    python = np.array(python)
    assert len(np.unique(compiled[:, 3])) == 6
    assert np.max(np.abs(compiled - python)) <= 1e-9 * np.max(np.abs(python))


@pytest.mark.parametrize("vector_trig", [True, False])
def test_the_build_flags_change_no_value_against_a_strict_ieee_build(vector_trig):
    """``-fno-trapping-math`` only gives up exception flags: the kernel built with ``_FLAGS`` steps, single and batch,
    bit for bit as the same source built keeping trapping math, at states that put joints past their stops (clip
    and where both ways), spin the rotors backwards, and carry NaN and ±inf; with a load and a torque switching on."""
    plant = _plants("gimbal-quad.toml", extra=["plant.outer.limit_rad=0.3", "plant.inner.limit_rad=0.2", "plant.bar.limit_rad=0.25",
                                               "plant.outer.coulomb_nm=0.01", *DISTURBED["load"], *DISTURBED["torque and gust"]])[0]
    code, n_params, used = kernels.source(plant, vector_trig)
    strict = [f for f in kernels._flags(vector_trig) if f != "-fno-trapping-math"]
    assert len(strict) == len(kernels._flags(vector_trig)) - 1
    built = [kernels.Kernel(ctypes.CDLL(str(kernels._build(code, flags))), len(plant.states), len(plant.inputs), n_params, used,
                            kernels._isa()[0], vector_trig) for flags in (kernels._flags(vector_trig), strict)]
    rng = np.random.default_rng(7)
    x0, u0 = plant.operating_point()
    x = x0 + rng.normal(0.0, 0.6, (21, len(x0)))
    x[:, 6:] *= rng.choice([-1.0, 1.0], (21, len(x0) - 6))
    x[0, 0], x[1, 3], x[2, 4], x[3, 3] = np.nan, np.inf, -np.inf, -0.0
    u = u0 + rng.normal(0.0, 80.0, (21, len(u0)))
    u[4, 1] = np.nan
    p = np.tile(built[0].params(plant), (21, 1))
    results = []
    for k in built:
        batch = x.copy()
        k.rk4_batch(1.2, 1e-3, 100, batch, u.copy(), k.pack(p))  # 1.2 s → 1.3 s: across both switch-ons
        single = x.copy()
        for row, inputs in zip(single, u):
            k.rk4(1.2, 1e-3, 100, row, inputs.copy(), p[0].copy())
        results.append(np.concatenate([batch, single]))
    assert np.isnan(results[1]).any() and np.isfinite(results[1]).sum() > results[1].size // 2
    assert np.array_equal(results[0].view(np.int64), results[1].view(np.int64))  # NaN payloads and ±0 included


def test_a_batch_shared_among_threads_gives_one_threads_results_bit_for_bit():
    """Thirteen members (one full block and a short one at W = 8; six and a short at W = 2), member-wise inputs,
    300 steps: each thread steps its own blocks, so every member's state is the one-thread run's exactly."""
    plants = _plants("gimbal-quad.toml", 13)
    x0, u0 = plants[0].operating_point()
    runs = {}
    for threads in (1, 2, 3):
        sim = BatchSimulator(plants, 1e-3, threads=threads)
        assert sim.threads == threads
        sim.x = np.tile(x0, (13, 1)) + np.linspace(0.0, 0.1, 13)[:, None]
        with sharing(sim, "always"):  # every call shared (measuring, 300 small calls would all go alone)
            for k in range(300):
                sim.set_input(u0 * (1 + 0.05 * np.sin(k / 15 + np.arange(13)[:, None])))  # (N, m): every member its own
                sim.advance_to((k + 1) * 1e-3)
        runs[threads] = sim.x.copy()
    assert len(np.unique(runs[1][:, 3])) == 13  # the members really differ
    assert np.array_equal(runs[2], runs[1]) and np.array_equal(runs[3], runs[1])
    with pytest.raises(ValueError, match="threads must be a whole number ≥ 1, got 0"):
        BatchSimulator(plants, 1e-3, threads=0)


def test_batch_x_is_a_new_array_after_each_advance_for_its_holders():
    plants = _plants("gimbal-quad.toml", 3)
    x0, u0 = plants[0].operating_point()
    sim = BatchSimulator(plants, 1e-3)
    sim.x[:] = x0 + 0.1
    sim.set_input(u0)
    held = []
    for k in range(6):
        sim.advance_to((k + 1) * 1e-3)
        held.append((sim.x, sim.x.copy()))
    for array, value in held:  # nothing a caller kept was overwritten
        assert np.array_equal(array, value)
    sim.x = np.tile(x0, (3, 1))  # an assigned state is the start of the next step
    sim.advance_to(7e-3)
    assert np.allclose(sim.x, x0, atol=1e-3) and not np.array_equal(sim.x, held[-1][1])


def test_the_tape_keeps_each_operation_once_and_drops_only_exact_identities():
    from plants.trace import TRACE, Tape

    tape = Tape()
    a, b = tape.add("x", 0.0), tape.add("x", 1.0)
    s1, s2 = TRACE.sin(a), TRACE.sin(a)
    assert s1.index == s2.index
    assert (a * b).index == (b * a).index  # commutative: one product
    assert (a * 1.0) is not a and (a * 1.0).index == a.index and (a - 0.0).index == a.index and (-(-a)).index == a.index
    assert (a + 0.0).index != a.index and (a - (-0.0)).index != a.index  # −0 + 0 is +0: kept
    assert (a * 0.0).index != (a * -0.0).index  # 0.0 and −0.0 are different constants
    out = [s1 * b + s2 * b, (b * s1) * (a * b)]
    src = kernels._c_rhs(tape, out, kernels._live(tape, out))
    assert src.count("sin(") == 1 and src.count(" * ") == 3  # sin(a)·b once, a·b once, the final product


def test_kernel_library_is_cached_by_source_and_flags(tmp_path, monkeypatch):
    monkeypatch.setenv("RIG_KERNEL_CACHE", str(tmp_path))
    code = "double one(void) { return 1.0; }\n"
    a = kernels._build(code, kernels._flags(False))
    assert kernels._build(code, kernels._flags(False)) == a
    assert kernels._build(code, [*kernels._flags(False), "-g0"]) != a
