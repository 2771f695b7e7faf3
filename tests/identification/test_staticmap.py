"""Static-map fits on synthetic data and on seed 003's staircase tables (5.1, 6.1, 6.4, 7.1)."""

import numpy as np
import pytest

from identification import staticmap
from identification.mapfit import MapPoints, distinct_commands, fit_map
from identification.seeddata import seed003
from identification.staticmap import evaluate_fit, fit_polynomial, fit_shifted_power, fit_sinusoid
from rig.errors import IdentificationError, RigError
from tests.conftest import ROOT, run_cli

SEED = seed003()


def test_sinusoid_recovered_noise_free_and_noisy():
    x = np.linspace(-1.0, 0.2, 25)
    y = -3.0 * np.sin(1.7 * x - 0.4)
    fit = fit_sinusoid(x, y)
    assert fit.coef == pytest.approx((-3.0, 1.7, -0.4), abs=1e-8)
    noisy = y + np.random.default_rng(0).normal(0, 0.02, len(x))
    fit_n = fit_sinusoid(x, noisy)
    for got, true, std in zip(fit_n.coef, (-3.0, 1.7, -0.4), fit_n.coef_std):
        assert abs(got - true) < 4 * std
    assert fit_n.rmse == pytest.approx(0.02, rel=0.4)
    np.testing.assert_allclose(fit_n(x) + fit_n.residuals, noisy)


def test_sinusoid_canonical_form():
    """a sin(bx + c) with b < 0 or |c| > π/2 is returned as the equivalent b > 0, c ∈ (−π/2, π/2]."""
    x = np.linspace(0, 3, 30)
    fit = fit_sinusoid(x, 2.0 * np.sin(-1.1 * x + 2.5))
    a, b, c = fit.coef
    assert b > 0 and -np.pi / 2 < c <= np.pi / 2
    np.testing.assert_allclose(fit(x), 2.0 * np.sin(-1.1 * x + 2.5), atol=1e-8)


def test_polynomial_and_shifted_power():
    x = np.linspace(2.2, 3.4, 9)
    assert fit_polynomial(x, 2 * x**2 - x + 1, 2).coef == pytest.approx((2, -1, 1))
    y4 = 0.45 * (x - 2.72) ** 4 + 0.046
    assert fit_shifted_power(x, y4, 4).coef == pytest.approx((0.45, 2.72, 0.046), rel=1e-6)
    y2 = 0.003 * (x + 2.84) ** 2 + 0.021  # vertex far outside the data, as in seed 003's b̄
    assert fit_shifted_power(x, y2, 2).coef == pytest.approx((0.003, -2.84, 0.021), rel=1e-6)


def test_curve_fit_errors():
    """What the points cannot give is an ``IdentificationError``; a bad argument stays a plain ``ValueError``."""
    with pytest.raises(IdentificationError, match="too few"):
        fit_sinusoid([0.0, 1.0, 2.0], [0.0, 1.0, 0.0])
    with pytest.raises(IdentificationError, match="constant"):
        fit_polynomial([1.0, 1.0, 1.0], [0.0, 1.0, 2.0], 1)
    with pytest.raises(IdentificationError, match="finite"):
        fit_polynomial([0.0, 1.0, np.nan], [0.0, 1.0, 2.0], 1)
    with pytest.raises(IdentificationError, match="exactly linear"):
        fit_shifted_power(np.arange(5.0), np.arange(5.0), 2)
    for bad_argument, match in ((lambda: fit_shifted_power(np.arange(5.0), np.arange(5.0), 1), "power"),
                                (lambda: fit_polynomial([1.0, 2.0], [1.0], 0), "equal length")):
        with pytest.raises(ValueError, match=match) as raised:
            bad_argument()
        assert not isinstance(raised.value, RigError)


def test_a_map_fit_skips_a_form_its_points_cannot_give_and_a_bug_is_a_traceback(monkeypatch):
    """Four steady states: the cubic (four parameters) is skipped with its reason, the sinusoid and the line fitted.
    A ``ValueError`` out of a fit's code is a bug: it propagates (it was a form "skipped" with the bug as reason)."""
    u = np.array([0.1, 0.2, 0.3, 0.4])
    points = MapPoints(u=u, y=np.sin(2.0 * u), input="motor_v", output="elevation_rad", origin=({"source": "table"},) * 4)
    report, fits = fit_map(points, degrees=(1, 3))
    assert [(s["form"], s["degree"]) for s in report["skipped"]] == [("polynomial", 3)]
    assert "4 points are too few for 4 parameters" in report["skipped"][0]["reason"]
    assert [f.form for f in fits] == ["sinusoid", "polynomial"]

    def bug(*args, **kwargs):
        raise ValueError("operands could not be broadcast together")

    monkeypatch.setattr(staticmap, "_refine", bug)
    with pytest.raises(ValueError, match="broadcast"):
        fit_map(points, degrees=(1,))


def test_table_5_1_refit_versus_printed_5_25():
    """Seed 003 Table 5.1 (v = f(θ)) against the printed (5.25) −3.4155 sin(0.8179 θ − 0.3001).

    Disagreement noted: the printed fit does not reproduce the table. On all 20
    points it has RMSE ≈ 0.68 V; the least-squares refit of the same form has
    a ≈ −3.42, b ≈ 2.03, c ≈ −0.19 and RMSE ≈ 0.35 V (half). The table's first
    six points (v ≤ 0.8 V, θ ≈ 0.04–0.05 rad, not monotonic) look like the arm
    resting on its stop; on the 14 lifted points the refit reaches ≈ 0.08 V
    while the printed curve stays at ≈ 0.54 V. The refit's b differs from the
    printed 0.8179 by many standard errors; the printed a (−3.4155) is close to ours.
    """
    t = SEED["table_5_1"]
    theta, v = np.array(t["theta"]), np.array(t["v"])
    e = SEED["eq_5_25"]
    printed = evaluate_fit("sinusoid", (e["a"], e["b"], e["c"]), theta, v)
    refit = fit_sinusoid(theta, v)
    assert printed.rmse == pytest.approx(0.681, abs=0.005)
    assert refit.rmse == pytest.approx(0.350, abs=0.005)
    assert refit.coef[0] == pytest.approx(e["a"], abs=0.05)
    assert abs(refit.coef[1] - e["b"]) > 4 * refit.coef_std[1]
    lifted = v >= 0.8
    refit_lifted = fit_sinusoid(theta[lifted], v[lifted])
    printed_lifted = evaluate_fit("sinusoid", (e["a"], e["b"], e["c"]), theta[lifted], v[lifted])
    assert refit_lifted.rmse < 0.1 < 0.5 < printed_lifted.rmse
    # polynomials of the static map: each degree fits better than the printed sinusoid
    rmses = [fit_polynomial(theta, v, d).rmse for d in (1, 2, 3)]
    assert rmses == sorted(rmses, reverse=True)
    assert rmses[2] < refit.rmse < printed.rmse


@pytest.mark.parametrize(
    ("table", "eq", "x_key"),
    [("table_6_1", "eq_6_5", "u"), ("table_6_4", "eq_6_15", "u_r")],
)
def test_steady_state_lines_6_5_and_6_15(table, eq, x_key):
    """The printed lines v = slope (u + shift) + offset agree with our refit within its standard errors.

    (6.5): refit slope 4.257 ± 0.152, intercept 1.298 ± 0.050 vs printed 4.2395, 1.3030.
    (6.15): refit slope 2.539 ± 0.102, intercept 1.657 ± 0.039 vs printed 2.5559, 1.6573.
    (The printed shift and offset are not separately identifiable: only slope·shift + offset is.)
    """
    t, e = SEED[table], SEED[eq]
    line = fit_polynomial(t[x_key], t["v"], 1)
    intercept = e["slope"] * e["shift"] + e["offset"]
    assert abs(line.coef[0] - e["slope"]) < line.coef_std[0]
    assert abs(line.coef[1] - intercept) < line.coef_std[1]
    printed = evaluate_fit("polynomial", (e["slope"], intercept), t[x_key], t["v"])
    assert line.rmse <= printed.rmse < 1.02 * line.rmse


def test_table_7_1_is_close_to_linear_with_a_kink():
    """Table 7.1 (r → θ): a line fits with RMSE ≈ 0.02 rad; the residuals show the step between r = 0.281 and 0.300
    (θ jumps 0.070 rad for 0.019 V) and the dip at r = 0.412 (θ falls while r rises), both visible in the printed table."""
    t = SEED["table_7_1"]
    r, theta = np.array(t["r"]), np.array(t["theta"])
    line = fit_polynomial(r, theta, 1)
    assert line.coef[0] == pytest.approx(1.45, abs=0.05)
    assert line.rmse < 0.025
    assert np.any(np.diff(theta) < 0)  # the non-monotonic point at r = 0.412


def test_commands_within_their_own_swing_are_one_operating_point():
    """Sweep windows at one 0.1732-V offset: their means differ by up to 1.7e-5 V, inside the ±0.018-V swing of each,
    so they are one operating point; constant levels (no swing) are apart when they differ at all."""
    windows = MapPoints(u=np.array([0.1732, 0.17319984, 0.17321654]), y=np.zeros(3), input="motor_V", output="elevation_rad",
                        origin=({"u_std": 0.0177},) * 3)
    assert distinct_commands(windows) == 1
    levels = MapPoints(u=np.array([0.2, 0.25, 0.25, 0.3]), y=np.zeros(4), input="motor_V", output="elevation_rad",
                       origin=({"u_std": 0.0},) * 4)
    assert distinct_commands(levels) == 3


def test_a_map_of_one_operating_point_is_refused(capsys):
    """The reference sweep's six windows, all at its one offset: `rig staticmap` printed a cubic with R² 0.9997 and
    coefficients of 1e7 ± 4e-5, exit 0 (and a sinusoid, and a line). Now no form is fitted, in one line."""
    code, out, err = run_cli(capsys, "staticmap", ROOT / "logs" / "helicopter-sweep.mcap")
    assert code == 2 and not out and err.count("\n") == 1
    assert "1 operating point (distinct motor_V) for 2 parameters: a map needs as many distinct commands as parameters" in err


def test_a_log_given_twice_is_refused(capsys):
    """Its steady states counted twice (28 for 14), every standard error √2 too small, without a word."""
    log = ROOT / "logs" / "helicopter-staircase.mcap"
    code, out, err = run_cli(capsys, "staticmap", log, ROOT / "logs" / ".." / "logs" / "helicopter-staircase.mcap")
    assert code == 2 and not out and err.strip().endswith("helicopter-staircase.mcap: given twice: its steady states would count "
                                                          "as independent data")


def test_a_coefficient_the_points_barely_determine_has_a_large_standard_error():
    """The default staircase's 14 settled levels (θ [rad] → u [V], from `rig run staircase --rig rigs/helicopter.toml`):
    over them b·θ ≪ 1, so only a·b is determined, not a or b alone. Their standard errors came from pinv(JᵀJ) (its
    condition ~1e18), which drops the direction the points cannot see: a = 38.058 ± 1.9e-06, b ± 0.0038. Through the
    SVD, every direction kept, each exceeds its value."""
    theta = np.array([0.097414, 0.10008, 0.111681, 0.313817, 0.338937, 0.19143, 0.206396, 0.221384, 0.22309, 0.251119,
                      0.310373, 0.406248, 0.443107, 0.479959])
    u = np.array([0.175, 0.18, 0.2, 0.222, 0.24, 0.26, 0.28, 0.3, 0.32, 0.36, 0.4, 0.44, 0.48, 0.52])
    fit = fit_sinusoid(theta, u)
    a, b = fit.coef[0], fit.coef[1]
    assert fit.coef_std[0] > abs(a) and fit.coef_std[1] > abs(b)
    assert a * b == pytest.approx(0.7735, rel=0.01)  # what the points do determine: the slope near θ = 0
