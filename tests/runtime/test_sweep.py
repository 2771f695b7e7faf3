"""The stepped-sine sweep end to end: plan, accuracy against the model, emulated vs lockstep."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.sweep import SweepParams, SweepPlan
from plants import registry
from rig import config
from tests.conftest import HELICOPTER, run_cli_json, stall_tolerant

# Range 1 of seed 003 (6.16): G(s) = b / (s² + a1 s + a2).
A1, A2, B = 0.061824, 0.2890, 0.1613


def test_derived_settling_comes_from_the_slowest_time_constant() -> None:
    cfg, _ = config.load(HELICOPTER)
    plant = registry.build(cfg.plant)
    plan = SweepPlan.build(SweepParams(freq_hz=[0.1], amplitude=0.02, offset=0.17), plant)
    tau = 2.0 / A1  # poles at -a1/2 ± jωd
    assert plan.settle_s == pytest.approx(tau * math.log(1e3))
    assert plan.settle_s > 120.0  # the seed's fixed 120 s is too short for its own model
    seg = plan.segments[0]
    assert seg.t_record == pytest.approx(5.0 + 10.0 + plan.settle_s)
    assert seg.t_end - seg.t_record == pytest.approx(4 / 0.1)
    assert plan.value(seg.t_record + 2.5)[0] == pytest.approx(0.17 + 0.02 * math.sin(2 * math.pi * 0.1 * (10.0 + plan.settle_s + 2.5)))
    assert plan.value(2.5) == (pytest.approx(0.085), "approach", -1, 0.0)
    assert plan.value(plan.duration_s)[0] == 0.0


def test_explicit_settle_wins_and_missing_model_needs_it() -> None:
    plan = SweepPlan.build(SweepParams(freq_hz=[1.0, 2.0], amplitude=1.0, settle_s=3.0), None)
    assert plan.settle_s == 3.0 and plan.settle_source == "set explicitly"
    assert len(plan.segments) == 2 and plan.segments[1].t_start == pytest.approx(plan.segments[0].t_end)


def levy_fit(freq_hz: np.ndarray, h: np.ndarray) -> tuple[float, float, float]:
    """Least squares for b/(s² + a1 s + a2) from H(jω)·(a2 − ω² + j a1 ω) = b (linear in a1, a2, b)."""
    w = 2 * np.pi * freq_hz
    rows = np.column_stack([1j * w * h, h, -np.ones_like(h)])
    rhs = w**2 * h
    a = np.vstack([rows.real, rows.imag])
    y = np.concatenate([rhs.real, rhs.imag])
    a1, a2, b = np.linalg.lstsq(a, y, rcond=None)[0]
    return a1, a2, b


def test_range1_model_reproduces_its_dc_gain_and_resonance_from_its_own_sweep(tmp_path, capsys) -> None:
    freqs = [0.02, 0.05, 0.07, 0.08, 0.085, 0.09, 0.1, 0.13]
    log = tmp_path / "range1.mcap"
    summary = run_cli_json(
        capsys, "run", "sweep", "--rig", HELICOPTER, "--backend", "lockstep", "--out", log,
        "--set", "plant.fixed_range=1", "--set", "rate_hz=20", "--set", f"experiment.freq_hz={freqs}",
        "--set", "experiment.amplitude=0.1", "--set", "experiment.periods=3",
    )
    assert summary["stop_reason"] == "completed" and summary["saturated_cycles"] == 0
    frf = run_cli_json(capsys, "identify", log)["frf"]
    f = np.array(frf["freq_hz"])
    h = 10 ** (np.array(frf["mag_db"]) / 20) * np.exp(1j * np.radians(frf["phase_deg"]))
    # The command is held for one 50-ms cycle (ZOH): the measured FRF carries e^{-jωT/2}.
    h_continuous = h * np.exp(1j * 2 * np.pi * f * 0.05 / 2)
    s = 2j * np.pi * f
    model = B / (s**2 + A1 * s + A2)
    np.testing.assert_allclose(np.abs(h_continuous), np.abs(model), rtol=0.01)
    np.testing.assert_allclose(np.angle(h_continuous), np.angle(model), atol=np.radians(1.0))
    a1, a2, b = levy_fit(f, h_continuous)
    assert b / a2 == pytest.approx(B / A2, rel=0.01)  # DC gain
    assert math.sqrt(a2) == pytest.approx(math.sqrt(A2), rel=0.01)  # natural frequency
    rho, rho_fit = A1 / (2 * math.sqrt(A2)), a1 / (2 * math.sqrt(a2))
    peak = lambda r, dc: dc / (2 * r * math.sqrt(1 - r**2))  # noqa: E731 — resonance peak M_r·k
    assert peak(rho_fit, b / a2) == pytest.approx(peak(rho, B / A2), rel=0.01)


FAST = [
    "--set", "plant.model=linear", "--set", "plant.num=[400.0]", "--set", "plant.den=[1.0, 8.0, 400.0]",
    "--set", "experiment.freq_hz=[1.0, 2.0]", "--set", "experiment.offset=0.0", "--set", "experiment.amplitude=0.5",
    "--set", "experiment.approach_s=0.2", "--set", "experiment.periods=4",
]


def test_emulated_and_lockstep_give_the_same_bode_points(tmp_path, capsys) -> None:
    results = {}
    for backend in ("lockstep", "emulated"):
        log = tmp_path / f"{backend}.mcap"
        tolerant = stall_tolerant(HELICOPTER) if backend == "emulated" else []
        summary = run_cli_json(capsys, "run", "sweep", "--rig", HELICOPTER, "--backend", backend, "--out", log, *FAST, *tolerant)
        assert summary["stop_reason"] == "completed"
        results[backend] = run_cli_json(capsys, "identify", log)["frf"]
    lock, emu = results["lockstep"], results["emulated"]
    assert lock["freq_hz"] == emu["freq_hz"] == [1.0, 2.0]
    # Stated tolerance: 0.2 dB and 3°. Emulated mode applies each command on the
    # emulator's 1-ms plant grid after a pty round trip (≈0.1–1 ms later than in
    # lockstep, ≤ 0.7° at 2 Hz) and jitters the sample instants; 3° at 2 Hz leaves
    # room for 4 ms of extra latency on a loaded machine.
    np.testing.assert_allclose(emu["mag_db"], lock["mag_db"], atol=0.2)
    np.testing.assert_allclose(emu["phase_deg"], lock["phase_deg"], atol=3.0)
    # Both match the model 400/(s² + 8 s + 400) with the half-cycle ZOH lag.
    s = 2j * np.pi * np.array([1.0, 2.0])
    model = 400 / (s**2 + 8 * s + 400) * np.exp(-s * 0.005)
    np.testing.assert_allclose(lock["mag_db"], 20 * np.log10(np.abs(model)), atol=0.1)
    np.testing.assert_allclose(lock["phase_deg"], np.degrees(np.angle(model)), atol=0.5)


def test_the_reshaped_runtime_gives_the_same_bode_points_as_the_reference_log(tmp_path, capsys) -> None:
    """``logs/helicopter-sweep.mcap`` was written by the single-device runtime (``make logs``); the same
    command on today's multi-device runtime must measure the same points (same seeded noise, same
    virtual-time sampling: the board is still polled at each 10-Hz tick)."""
    out = tmp_path / "again.mcap"
    run_cli_json(capsys, "run", "sweep", "--rig", HELICOPTER, "--backend", "lockstep", "--set", "rate_hz=10",
                 "--set", "plant.noise_std=0.001", "--set", "plant.seed=3", "--out", out)
    before = run_cli_json(capsys, "identify", HELICOPTER.parents[1] / "logs" / "helicopter-sweep.mcap")
    after = run_cli_json(capsys, "identify", out)
    a, b = after["frf"], before["frf"]
    assert a["freq_hz"] == b["freq_hz"] and len(a["freq_hz"]) == 6
    assert a["mag_db"] == pytest.approx(b["mag_db"], abs=1e-6)
    assert a["phase_deg"] == pytest.approx(b["phase_deg"], abs=1e-6)


def test_a_plan_ending_on_a_tick_runs_that_tick_though_its_product_rounds_below_it(tmp_path, capsys) -> None:
    """2.01 s × 100 Hz is 200.99999… in floating point: the plan's last tick (t = 2.01 s) was dropped, so a
    one-period dwell settled 1.01 s recorded 0.99 s of its period and the sweep said it had not completed."""
    from rig.session import cycles_of

    assert [cycles_of(2.01, 100.0), cycles_of(2.0, 100.0), cycles_of(0.5, 1000.0), cycles_of(2.0149, 100.0)] == [202, 201, 501, 202]
    summary = run_cli_json(capsys, "run", "sweep", "--rig", HELICOPTER, "--backend", "lockstep", "--out", tmp_path / "s.mcap",
                           *sum((["--set", s] for s in ("experiment.freq_hz=[1.0]", "experiment.periods=1", "experiment.ramp_periods=0",
                                                        "experiment.settle_s=1.01", "experiment.approach_s=0")), []))
    assert summary["cycles"] == 202 and summary["metrics"]["completed"] and summary["metrics"]["completed_frequencies"] == 1
    assert summary["metrics"]["recorded_s"] == pytest.approx(1.0)


@pytest.mark.parametrize("excitation", [
    ["--set", "experiment.freq_hz=[0.1]", "--set", "experiment.periods=2"],
    ["--set", "experiment.excitation=chirp", "--set", "experiment.chirp={f_start_hz=0.05, f_stop_hz=0.3, t_rec_s=60.0}",
     "--set", "experiment.settle_s=60", "--set", "experiment.amplitude=0.005"]], ids=["stepped", "chirp"])
def test_the_output_range_is_the_outputs_under_the_excitation_not_on_the_way_there(tmp_path, capsys, excitation) -> None:
    """output_min counted the approach from rest (a sweep about an offset reported the rest angle, 0.0, as its minimum)
    and a chirp's settling at the operating point before its waveform (the review)."""
    from rig import logread

    log = tmp_path / "s.mcap"
    summary = run_cli_json(capsys, "run", "sweep", "--rig", HELICOPTER, "--out", log, "--set", "rate_hz=10", *excitation)
    record, sensors = logread.read(log).channel("/experiment/sweep"), logread.read(log).channel("/sensors")
    segment, y = record.column("segment"), sensors.column("elevation_rad")
    chirp = "experiment.excitation=chirp" in excitation
    under = ~np.isin(segment, ["approach", "return"] + (["settle"] if chirp else []))
    assert summary["metrics"]["output_min"] == y[under].min() > y[segment == "approach"].min() == 0.0
    assert summary["metrics"]["output_max"] == y[under].max()
    if chirp:  # the settling overshoots what the waveform then swings: what was counted before
        assert y[segment == "settle"].max() > summary["metrics"]["output_max"]
