"""Singularly perturbed inner loop (seed 003 §7.2): structure (7.7), slow limit, O(ε) error, ε* (7.8)."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from controllers.lti import ZohLTI
from controllers.seeds import load
from controllers.singular_perturbation import SingularPerturbationLoop, epsilon_bound, lemma_bound
from plants import registry
from plants.simulate import Simulator

SP = load("seed003")["singular_perturbation"]
RIG = tomllib.loads((Path(__file__).parents[2] / "rigs" / "helicopter.toml").read_text())
A1, A2, B = 0.061824, 0.2890, 0.1613  # range 1, (6.16)
SP_B1 = 0.1613  # lower bound b1 of b(t), (7.5)
R_STEP = 0.08  # r [V]: slow-model steady state 4 r = 0.32 rad, inside the ranges of (6.16)–(6.21)


def _plant(fixed_range: int):
    return registry.build(registry.load_spec(dict(RIG["plant"], fixed_range=fixed_range)))


def _track(eps: float, *, fixed_range: int = 1, exact_rate: bool = False, t_end: float = 20.0, dt: float = 2e-3):
    """Max |θ − θ_slow| [rad] and final θ for a step r = R_STEP from rest."""
    sim = Simulator(_plant(fixed_range), dt)
    slow = ZohLTI(np.array([[0.0, 1.0], [-SP["slow_a2"], -SP["slow_a1"]]]), np.array([[0.0], [1.0]]), np.eye(2))
    loop = SingularPerturbationLoop(epsilon=eps)
    err = 0.0
    for i in range(int(round(t_end / dt))):
        theta = float(sim.x[0])
        err = max(err, abs(theta - slow.x[0]))
        u = loop.step(theta, dt, reference=R_STEP, rate=float(sim.x[1]) if exact_rate else None)
        sim.set_input([u])
        sim.advance_to((i + 1) * dt)
        slow.step(R_STEP, dt)
    return err, float(sim.x[0])


def test_equalizer_is_7_7_and_slow_limit_is_target_model():
    loop = SingularPerturbationLoop(epsilon=1e-4)
    a = loop.closed_loop_matrix(A1, A2, B, exact_rate=True)  # state θ, θ', x2, x3
    assert a[2] == pytest.approx([-0.25, 0.0, -1.0, 0.0])  # x2' = −0.25 ξ1 − x2 + r
    assert a[3] == pytest.approx([0.0, -9.0, 9.0, -10.0])  # x3' = −9 ξ2 + 9 x2 − 10 x3
    ev = np.sort(np.linalg.eigvals(a).real)
    # fast pole −b/ε, equalizer pole −β, and the slow double pole of (λ + 1/2)²
    assert ev[0] == pytest.approx(-B / 1e-4, rel=1e-3)
    assert ev[1] == pytest.approx(-10.0, rel=1e-3)
    assert ev[2:] == pytest.approx([-0.5, -0.5], abs=2e-2)


def test_gauss_filter_bandwidth_decides_stability():
    # Appendix A's ω = 5 rad/s destabilizes the ε = 0.01 loop: the velocity loop crosses over near b/ε = 16 rad/s
    seed_filter = SingularPerturbationLoop(epsilon=SP["epsilon"], derivative_omega=load("seed003")["gauss"]["omega"])
    assert np.linalg.eigvals(seed_filter.closed_loop_matrix(A1, A2, B)).real.max() == pytest.approx(1.874, abs=1e-3)
    # ω = 50 rad/s fails in range 2 as printed (b = 0.3646; the rig's b = k ωn² = 0.1853 holds at -0.507); the default
    # ω = 100 rad/s is stable for ε = 0.01 … 0.05 in every range of the rig's (6.16)–(6.21), not for ε = 0.001
    for rng in RIG["plant"]["ranges"]:
        for eps in (0.01, 0.05):
            a = SingularPerturbationLoop(epsilon=eps).closed_loop_matrix(rng["a1"], rng["a2"], rng["b"])
            assert np.linalg.eigvals(a).real.max() < -0.45
    assert np.linalg.eigvals(SingularPerturbationLoop(epsilon=0.01, derivative_omega=50.0).closed_loop_matrix(
        0.1361, 0.2581, 0.3646)).real.max() == pytest.approx(0.1089, abs=1e-3)
    assert np.linalg.eigvals(SingularPerturbationLoop(epsilon=0.001).closed_loop_matrix(A1, A2, B)).real.max() > 0


def test_epsilon_bound_7_8():
    bound = epsilon_bound(a_bar=(0.25, 1.0), beta=10.0, tau=0.1, K=0.5, b1=SP_B1)
    # (4.9) as printed reproduces M3 = 1.0308 but gives M1 = 16.064 (printed 16.024, a digit typo) and
    # M2 = |ā1 + β − 1/τ − 1| = 0.75 (printed 9.75 = |ā1 − 1/τ|), hence ε* = 0.1022 from the formula.
    assert bound["M3"] == pytest.approx(1.0308, abs=1e-4)
    assert bound["M1"] == pytest.approx(16.0643, abs=1e-4)
    assert bound["M2"] == pytest.approx(0.75)
    assert bound["epsilon"] == pytest.approx(0.10222, abs=1e-5)
    # the printed ε* follows from the printed M2 = 9.75 with our M1 (0.015249, truncated to 0.01524);
    # with the printed M1 it would be 0.015252
    assert lemma_bound(beta=10.0, b1=SP_B1, K=0.5, m1=bound["M1"], m2=9.75, m3=bound["M3"]) == pytest.approx(
        SP["epsilon_bound"], abs=1e-5)
    assert lemma_bound(beta=10.0, b1=SP_B1, K=0.5, m1=16.024, m2=9.75, m3=1.0308) == pytest.approx(0.015252, abs=1e-6)


def test_error_is_order_epsilon_with_exact_rate():
    errs = {eps: _track(eps, exact_rate=True) for eps in (0.001, 0.01, 0.05)}
    e = [errs[k][0] for k in (0.001, 0.01, 0.05)]
    assert e[0] < e[1] < e[2]
    assert e[0] == pytest.approx(0.00228, abs=1e-4)  # 0.7 % of the 0.32 rad step
    assert e[1] == pytest.approx(0.0214, abs=5e-4)
    assert e[2] == pytest.approx(0.0844, abs=1e-3)
    assert e[1] / e[0] == pytest.approx(10.0, rel=0.1)  # linear in ε for small ε
    # derived steady state: ε u_r = x2 and b u_r = a2 θ give θ = 4 r / (1 + 4 ε a2 / b)
    for eps, (_, final) in errs.items():
        assert final == pytest.approx(4 * R_STEP / (1 + 4 * eps * A2 / B), rel=2e-3)


def test_gauss_loop_follows_slow_model_on_switched_refined_plant():
    err_01, final_01 = _track(0.01, fixed_range=0)  # models (6.16)–(6.21) switched on u_r, ξ2 from the Gauss filter
    err_05, _ = _track(0.05, fixed_range=0)
    assert err_01 < 0.02  # tolerance: 6 % of the 0.32 rad step (measured 0.0157)
    assert err_05 > 2 * err_01  # measured 0.0430
    assert final_01 == pytest.approx(4 * R_STEP, rel=0.06)
    # with one fixed range the Gauss-filtered loop is the exact-rate loop to 0.3 %
    assert _track(0.01)[0] == pytest.approx(_track(0.01, exact_rate=True)[0], rel=3e-3)


def test_at_the_rigs_100_hz_loop_rate_the_block_behaves_as_in_continuous_time():
    """rigs/helicopter.toml runs at 100 Hz: the discrete block must not need a faster loop than the bench's."""
    dt_rig = 1.0 / RIG["rate_hz"]
    for eps in (0.01, 0.05):
        fine_err, fine_theta = _track(eps, dt=2e-3)
        rig_err, rig_theta = _track(eps, dt=dt_rig)
        assert rig_err == pytest.approx(fine_err, abs=1e-4)
        assert rig_theta == pytest.approx(fine_theta, abs=1e-4)
