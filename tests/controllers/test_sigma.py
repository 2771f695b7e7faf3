"""σ-stability design (seed 002 ch. 4) checked against the independent quasi-polynomial root finder."""

import numpy as np
import pytest

from controllers.quasipolynomial import QuasiPolynomial, count_roots_right_of, rightmost_roots
from controllers.seeds import load
from controllers.sigma_stability import (DelayedPDPlant, algorithm1_sigma_max, check_gains, chebyshev_centre,
                                         crossing_curve, double_integrator_sigma_max, sigma_region, vertex)

SEED = load("seed002")
SERVO = SEED["servo"]
TAU_X, TAU_T = SEED["delays"]["tau_x_s"], SEED["delays"]["tau_theta_s"]


def test_root_finder_matches_polynomial_roots_without_delay_term():
    qp = QuasiPolynomial((1.0, 3.0, 2.0), (0.0,), 0.1)  # (s + 1)(s + 2)
    assert rightmost_roots(qp, count=1)[0] == pytest.approx(-1.0, abs=1e-10)
    assert count_roots_right_of(QuasiPolynomial((1.0, -3.0, 2.0), (0.0,), 0.1), 0.0) == 2


@pytest.mark.parametrize("p", [(1.0, 0.0), (1.0, 0.0, 4.0)], ids=["s", "s^2+4"])
def test_a_root_exactly_on_the_line_is_refused_by_name(p):
    # s = 0 and s = ±2j fall on the ω grid: Δ is exactly 0 there (once a 0/0 that slipped past the check as NaN)
    with pytest.raises(ValueError, match="a root lies"):
        count_roots_right_of(QuasiPolynomial(p, (0.0,), 0.1), 0.0)


def test_closed_form_equals_algorithm1_double_integrator():
    tau = TAU_T
    closed = double_integrator_sigma_max(tau)
    assert closed.sigma_max == pytest.approx(19.5262, abs=1e-4)
    alg = algorithm1_sigma_max(DelayedPDPlant((1.0,), (1.0,), tau))
    assert alg.sigma_max == pytest.approx(closed.sigma_max, rel=1e-4)
    assert alg.k == pytest.approx([closed.kp, closed.kd], rel=5e-3)
    # the closed-form gains put the rightmost root (a triple root) at −σ_max
    assert check_gains(DelayedPDPlant((1.0,), (1.0,), tau), closed.kp, closed.kd).decay_rate == pytest.approx(
        closed.sigma_max, rel=1e-4)


def test_vertex_is_limit_of_crossing_curve():
    plant = DelayedPDPlant(tuple(SERVO["num"]), tuple(SERVO["den"]), TAU_X)
    k = crossing_curve(plant, 2.0, np.array([1e-4]))[:, 0]
    assert k == pytest.approx(vertex(plant, 2.0), rel=1e-6)


def test_table_5_3_theta_gains_recomputed():
    plant = DelayedPDPlant((1.0,), (1.0,), TAU_T)
    printed = SEED["table_5_3"]["theta"]
    # σ = 0 row: (25.62, 26.41) is our Chebyshev centre of R_0 and is stable
    centre = chebyshev_centre(sigma_region(plant, 0.0).boundary)
    assert centre.k == pytest.approx(printed["sigma0"], abs=0.02)
    assert check_gains(plant, *printed["sigma0"]).rightmost_root.real == pytest.approx(-1.0074, abs=1e-3)
    # σ_max row: printed (123.9, 17.31) for σ = 19.5, but its rightmost root is at Re s = −17.613,
    # i.e. it is NOT 19.5-stable; Prop. 4.7 gives (87.914, 15.372) with decay 19.526.
    wrong = check_gains(plant, *printed["sigma_max"])
    assert wrong.rightmost_root.real == pytest.approx(-17.613, abs=1e-3)
    assert wrong.decay_rate < printed["sigma_max_printed"]


def test_table_5_3_x_gains_recomputed():
    plant = DelayedPDPlant(tuple(SERVO["num"]), tuple(SERVO["den"]), TAU_X)
    printed = SEED["table_5_3"]["x"]
    centre = chebyshev_centre(sigma_region(plant, 0.0).boundary)
    assert centre.k == pytest.approx(printed["sigma0"], abs=0.02)
    assert check_gains(plant, *printed["sigma0"]).rightmost_root.real == pytest.approx(-0.92205, abs=1e-4)
    # σ_max row: printed (7.127, 4.148) for σ = 4.043; its rightmost roots are −3.6174 ± 4.3789j,
    # so the printed pair is only 3.617-stable (table inconsistent with its own equations).
    wrong = check_gains(plant, *printed["sigma_max"])
    assert wrong.rightmost_root.real == pytest.approx(-3.6174, abs=1e-3)


def test_sigma_max_x_subsystem():
    plant = DelayedPDPlant(tuple(SERVO["num"]), tuple(SERVO["den"]), TAU_X)
    alg = algorithm1_sigma_max(plant)
    # Table 5.2 prints 4.0476; shrinking the region gives 4.049 and the direct maximum of the
    # decay rate (slow test below) is 4.0504 — the printed value is 0.07 % low.
    assert alg.sigma_max == pytest.approx(4.0476, rel=2e-3)
    assert check_gains(plant, *alg.k).decay_rate >= alg.sigma_max * (1 - 1e-9)


@pytest.mark.slow
def test_sigma_max_x_direct_optimum():
    from controllers.sigma_stability import direct_sigma_max

    plant = DelayedPDPlant(tuple(SERVO["num"]), tuple(SERVO["den"]), TAU_X)
    s, _ = direct_sigma_max(plant, np.array([6.68, 3.93]))
    assert s == pytest.approx(4.0504, abs=2e-4)
