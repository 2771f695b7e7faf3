"""The disturbance-load test (seed 002 ch. 5) and seed 000's torque profile on the gimbal quad, end to end."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.base import experiment_class
from experiments.disturbance import DisturbanceParams, quantum, sine_fit
from plants import registry
from rig import config, logread, schema
from rig.errors import ConfigError
from rig.runcontrol import Control
from tests.conftest import ROOT, run_cli, run_experiment

QUAD = ROOT / "rigs" / "gimbal-quad.toml"
LOAD = "plant.disturbances.load.mass_kg=0.02"
OMEGA = math.pi / 5  # seed 000: A_p = 0.1 sin(πt/5), A_q = 0.1 cos(πt/5), A_r = 0.15 cos(πt/5)
TORQUE = ["experiment.disturbance.kind=torque", "plant.disturbances.torque.amplitude_nm=[0.02, 0.02, 0.03]",
          "plant.disturbances.torque.start_s=2.0", "experiment.disturbance.load_at_s=2.0",
          "experiment.disturbance.hold.duration_s=22", "experiment.disturbance.residual_window_s=15"]


def run(capsys, tmp_path, *sets, backend="lockstep"):
    out = tmp_path / f"disturbance-{backend}.mcap"
    return run_experiment(capsys, out, "disturbance", QUAD, *sets, backend=backend), out


def test_the_load_test_recovers_in_finite_time_and_the_log_shows_it(capsys, tmp_path):
    summary, out = run(capsys, tmp_path, LOAD)
    m = summary["metrics"]
    assert summary["stop_reason"] == "completed" and m["kind"] == "load" and m["load_time_s"] == pytest.approx(5.0)
    for axis in ("roll", "pitch"):  # the load on arm 1 (x = y = 0.159 m) tips roll and pitch
        a = m[axis]
        assert a["peak_deviation_rad"] > 3 * a["band_rad"], axis
        assert 0.0 < a["recovery_time_s"] < 10.0, axis
        assert a["rms_error_after_rad"] > a["rms_error_before_rad"], axis
        assert a["residual_amplitude_rad"] < a["band_rad"], axis
    # Pitch's gains are scaled by its 7× smaller inertia, so the same load torque tips it further.
    assert m["pitch"]["peak_deviation_rad"] > 3 * m["roll"]["peak_deviation_rad"]
    log = logread.read(out)
    record = log.channel("/experiment/disturbance")
    t = record.times_ns() * 1e-9
    assert np.all(record.column("disturbed") == (t >= 5.0 - 1e-9))
    error = np.abs(record.column("pitch_error_rad"))
    recovered = 5.0 + m["pitch"]["recovery_time_s"]
    band = m["pitch"]["band_rad"]
    assert np.all(error[t >= recovered - 1e-9] <= band) and error[t < recovered - 1e-9][-1] > band
    assert band == max(3.0 * m["pitch"]["rms_error_before_rad"], 0.0035)
    kinds = list(log.channel("/events").column("kind"))
    assert "operator_prompt" in kinds and "operator_confirmed" in kinds


def _closed_loop_amplitude(axis: int, inertia: float, amplitude: float) -> float:
    """|e| for a torque sine of ``amplitude`` at ω through J s² + kd s + kp + ki/s (the rig's hold gains)."""
    cfg, _ = config.load(QUAD)
    hold = cfg.experiment["disturbance"]["hold"]
    s = 1j * OMEGA
    return amplitude / abs(inertia * s**2 + hold["kd"][axis] * s + hold["kp"][axis] + hold["ki"][axis] / s)


def test_the_torque_profile_leaves_a_residual_at_seed_000s_frequency(capsys, tmp_path):
    summary, out = run(capsys, tmp_path, *TORQUE)
    m = summary["metrics"]
    assert summary["stop_reason"] == "completed" and m["kind"] == "torque"
    for axis in ("roll", "pitch", "yaw"):
        assert m[axis]["residual_frequency_hz"] == pytest.approx(OMEGA / (2 * math.pi), abs=0.002), axis  # 0.1 Hz
    # The amplitude is the PID loop's disturbance response at π/5 rad/s (joint inertias at level, the rig's comment):
    # pitch 0.02 N·m / |J s² + kd s + kp + ki/s| = 0.0598 rad; roll 0.00855 rad (ring coupling and pendulum ignored).
    assert m["pitch"]["residual_amplitude_rad"] == pytest.approx(_closed_loop_amplitude(1, 0.00923, 0.02), rel=0.03)
    assert m["roll"]["residual_amplitude_rad"] == pytest.approx(_closed_loop_amplitude(0, 0.06463, 0.02), rel=0.10)
    assert m["pitch"]["recovery_time_s"] is None  # a persistent 0.06-rad oscillation never enters a 3.5-mrad band
    # nor does yaw's 5.5 mrad one: it passes through the band, and its last pass before the end counted as recovered
    assert m["yaw"]["residual_amplitude_rad"] > m["yaw"]["band_rad"] and m["yaw"]["recovery_time_s"] is None
    # the residual is the fit over the last residual_window_s (15 s) of cycles, (t − 15 s, t]: 7500 at 500 Hz (the
    # closed window had one more)
    record = logread.read(out).channel("/experiment/disturbance")
    t = record.times_ns() * 1e-9
    last = t > t[-1] - 15.0 + 1e-9
    assert last.sum() == 7500
    for axis in ("roll", "pitch", "yaw"):
        fitted = sine_fit(t[last], record.column(f"{axis}_error_rad")[last])
        assert (m[axis]["residual_amplitude_rad"], m[axis]["residual_frequency_hz"]) == pytest.approx(fitted, rel=1e-12), axis


def test_sine_fit_finds_frequency_and_amplitude():
    t = np.arange(0.0, 15.0, 0.002)
    amplitude, frequency = sine_fit(t, 0.3 + 0.05 * np.sin(2 * np.pi * 0.1 * t + 1.0))
    assert (amplitude, frequency) == pytest.approx((0.05, 0.1), rel=1e-6)


def test_sine_fit_reports_no_frequency_where_the_window_holds_no_oscillation():
    """A 5-s encoder error stepping between three counts (±1.5 mrad), and a slow drift: unbounded, the fit went to
    1/(16 × 5 s) with two huge cancelling terms, an "amplitude" of 0.45 rad (300 × the data's range), or returned the
    FFT's starting bin as the frequency. The amplitude now stays within the data's swing; a drift with no period in
    the window has no frequency (NaN), not the slowest one the fit could reach."""
    t = np.arange(0.0, 5.0, 0.002)
    counts = np.round(np.random.default_rng(3).normal(0.0, 0.6, len(t))).clip(-1, 1) * 0.0015
    amplitude, frequency = sine_fit(t, counts)
    assert amplitude <= np.ptp(counts) / 2 and math.isnan(frequency)  # white noise on the counts: its best sine is sub-count
    for drift in (0.01 * t, np.exp(-t)):  # a ramp, a decay: the best sine is the slowest the window holds
        amplitude, frequency = sine_fit(t, drift)
        assert amplitude <= np.ptp(drift) / 2 and math.isnan(frequency)


def test_the_flicker_of_one_count_is_no_oscillation_and_a_one_count_limit_cycle_is_one():
    """The default load run's roll error over its last 5 s: 0 with three short blips to −1 count; a sine of a fifth
    of a count at 0.88 Hz was reported as its residual oscillation. A square wave between two counts at 1.3 Hz (a
    limit cycle of the hold) keeps its frequency."""
    t = np.arange(0.0, 5.0, 0.002)
    count = 2 * np.pi / 4096
    blips = -count * ((np.abs(t - 0.95) < 0.10) | (np.abs(t - 2.13) < 0.13) | (np.abs(t - 2.44) < 0.015))
    amplitude, frequency = sine_fit(t, blips)
    assert 2 * amplitude < count and math.isnan(frequency)
    amplitude, frequency = sine_fit(t, -count * (np.sin(2 * np.pi * 1.3 * t) > 0))
    assert frequency == pytest.approx(1.3, rel=0.01) and amplitude == pytest.approx(2 / np.pi * count, rel=0.05)


def test_a_counts_flicker_seen_through_the_euler_conversion_is_no_oscillation_either():
    """The gimbal's yaw error is an Euler angle of the three joints' counts: one count reads −1.539 or −1.534 mrad,
    none 0 or −5 µrad, so the smallest step between its values was 4.7 µrad, and the README's load run reported a
    ±0.27-mrad "residual oscillation" at 1.41 Hz, a third of a count (exploratory testing). Levels that close are one."""
    t = np.arange(0.0, 5.0, 0.002)
    count = 2 * np.pi / 4096
    rng = np.random.default_rng(5)
    which = rng.choice(4, len(t), p=[0.80, 0.08, 0.08, 0.04])
    y = np.array([0.0, -5e-6, -count, -count - 5e-6])[which]
    assert np.min(np.diff(np.unique(y))) == pytest.approx(5e-6) and quantum(y) == pytest.approx(count - 5e-6)
    amplitude, frequency = sine_fit(t, y)
    assert 2 * amplitude < count and math.isnan(frequency)


def test_only_a_record_of_narrow_levels_is_quantized():
    t = np.arange(0.0, 5.0, 0.002)
    count = 2 * np.pi / 4096
    assert quantum(np.round(3 * np.sin(t)) * count) == pytest.approx(count)  # an encoder's counts
    assert quantum(1e-3 * np.sin(t)) == 0.0  # an estimator's continuous angle
    assert quantum(np.r_[1e-3 * np.sin(t), 0.05]) == 0.0  # and one outlier: two levels, one as wide as the swing
    assert quantum(np.zeros(10)) == 0.0


@pytest.mark.parametrize(
    ("assignments", "message"),
    [
        ([LOAD, "experiment.disturbance.load_at_s=12"],
         "experiment.disturbance.load_at_s: 12 s + residual_window_s 5 s is beyond the run's hold.duration_s 15 s"),
        ([], "experiment.disturbance.load_mass_kg: plans 0.02 kg but the simulated plant carries 0 kg "
             "(set plant.disturbances.load.mass_kg to match)"),
        ([LOAD, "plant.disturbances.load.attach_s=4"],
         "experiment.disturbance.load_at_s: plans the load at 5 s but the simulated plant attaches it at 4 s "
         "(plant.disturbances.load.attach_s)"),
        (["experiment.disturbance.kind=torque"], "experiment.disturbance.kind: torque, but plant.disturbances.torque.amplitude_nm is zero"),
        (TORQUE[:2], "experiment.disturbance.load_at_s: plans the torque from 5 s but the simulated plant starts it at 0 s "
                     "(plant.disturbances.torque.start_s)"),
        ([*TORQUE, LOAD], "experiment.disturbance.kind: torque, but the simulated plant also has the other disturbance on"),
        ([LOAD, "limits.motor1.max=1500"],
         "experiment.disturbance.hold.throttle_us: command range of motor1 [1520, 1520] leaves its limits [1000, 1500]"),
        ([LOAD, "experiment.disturbance.hold.throttle_us=2500"],
         "experiment.disturbance.hold.throttle_us: throttle_us 2500 must lie strictly inside the ESC's working range"),
    ],
)
def test_a_bad_disturbance_plan_is_refused_with_one_line_and_no_log(tmp_path, capsys, assignments, message):
    out = tmp_path / "never.mcap"
    code, _, err = run_cli(capsys, "run", "disturbance", "--rig", QUAD, "--out", out, *sum((["--set", a] for a in assignments), []))
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.strip().endswith(message)
    assert not out.exists()


def test_the_torque_profile_is_refused_on_the_bench():
    cfg, _ = config.load(QUAD, TORQUE)
    params = schema.load(DisturbanceParams, cfg.experiment["disturbance"], "experiment.disturbance")
    experiment = experiment_class("disturbance")(params, registry.build(cfg.plant))
    experiment.bind(Control("lockstep", cfg.rate_hz, lambda: 0.0))
    with pytest.raises(ConfigError, match=r"^experiment.disturbance.kind: torque profiles are simulated only"):
        experiment.bind(Control("bench", cfg.rate_hz, lambda: 0.0))


def test_a_short_load_test_runs_in_emulated_mode(capsys, tmp_path):
    summary, _ = run(capsys, tmp_path, "plant.disturbances.load.mass_kg=0.02", "plant.disturbances.load.attach_s=1.0",
                     "experiment.disturbance.load_at_s=1.0", "experiment.disturbance.hold.duration_s=3",
                     "experiment.disturbance.residual_window_s=1", backend="emulated")
    m = summary["metrics"]
    # emulated: the wall-clock time the simulated operator confirmed, in the first cycle at or after 1 s — late by
    # that cycle's start error, which reached 11 ms under a CPU hog
    assert summary["stop_reason"] == "completed" and 1.0 <= m["load_time_s"] <= 1.05
    assert m["pitch"]["peak_deviation_rad"] > m["pitch"]["band_rad"]
