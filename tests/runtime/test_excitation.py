"""The sweep's excitation generators: ArduPilot chirp semantics, Schroeder multisine, stepped sine; and refused plans."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.excitation import Chirp, ChirpParams, Multisine, MultisineParams, schroeder_phases
from tests.conftest import HELICOPTER, ROOT, run_cli, set_args

KEY = "experiment.sweep"
GIMBAL_QUAD = ROOT / "rigs" / "gimbal-quad.toml"
REFERENCE = 0.1613 / 0.2890 * 0.1732  # range 1 (6.16) steady state b/a2 · offset [rad]: the PID's default reference


def chirp(**kw) -> Chirp:
    params = ChirpParams(**({"f_start_hz": 0.5, "f_stop_hz": 8.0, "t_rec_s": 20.0, "t_fade_in_s": 2.0, "t_fade_out_s": 1.0} | kw))
    return Chirp.build(params, 0.3, 10.0, 5.0, KEY)


def test_chirp_holds_the_start_frequency_for_two_cycles_then_sweeps_exponentially() -> None:
    c = chirp()
    hold = 2.0 / 0.5  # ArduPilot SystemID: time_const_freq = 2 / f_start
    assert c.t_hold_s == hold
    assert c.value(10.0 + 1.0)[1:] == ("hold", 0, 0.5)
    # exponential: log-frequency is linear in time, so mid-sweep is the geometric mean
    assert c.value(10.0 + (hold + 20.0) / 2)[3] == pytest.approx(math.sqrt(0.5 * 8.0))
    assert c.value(10.0 + 20.0)[3] == pytest.approx(8.0)
    # the instantaneous frequency is the phase's derivative / 2π, in the hold and in the sweep
    for tau in (1.0, 7.0, 15.0):
        (p0, _), (p1, f) = c.phase_and_frequency(tau - 1e-6), c.phase_and_frequency(tau + 1e-6)
        assert (p1 - p0) / 2e-6 / (2 * math.pi) == pytest.approx(f, rel=1e-5)
    # the phase is continuous (zero) where the sweep takes over from the hold
    assert c.phase_and_frequency(hold)[0] == pytest.approx(0.0, abs=1e-12)
    assert c.phase_and_frequency(hold + 1e-9)[0] == pytest.approx(0.0, abs=1e-6)


def test_chirp_fades_in_and_out_with_raised_cosines_and_is_zero_in_the_tail() -> None:
    c = chirp()
    assert c.window(0.0) == 0.0 and c.window(1.0) == pytest.approx(0.5) and c.window(2.0) == 1.0
    assert c.window(19.5) == pytest.approx(0.5) and c.window(20.0) == pytest.approx(0.0, abs=1e-12) and c.window(20.1) == 0.0
    t = np.linspace(10.0, 35.0, 20001)
    values = np.array([c.value(x)[0] for x in t])
    assert np.max(np.abs(values)) == pytest.approx(0.3, rel=1e-3)  # magnitude
    assert np.all(values[t > 30.0] == 0.0) and c.value(31.0)[1] == "tail"
    assert c.t_stop == 10.0 + 20.0 + 5.0


def test_multisine_has_schroeder_phases_equal_lines_and_its_peak_at_the_amplitude() -> None:
    assert schroeder_phases(4) == pytest.approx([0.0, -math.pi / 2, -3 * math.pi / 2, -3 * math.pi])
    m = Multisine.build(MultisineParams(period_s=4.0, f_min_hz=0.5, f_max_hz=3.0, periods=2), 0.2, 1.0, 9.0, KEY)
    assert m.harmonics == tuple(range(2, 13)) and m.settle_periods == 3  # ⌈9 s / 4 s⌉
    # the settling follows the one-period ramp-in: at least settle_s = 9 s at full amplitude before recording
    # (the ramp was counted as a settling period: 8 s, recording from t = 13 s)
    assert m.t_record == 1.0 + 4.0 + 3 * 4.0 and m.t_record - (1.0 + 4.0) >= 9.0
    t = 1.0 + 5 * 4.0 + np.arange(4000) * 1e-3  # one recorded period, 1-ms samples
    x = np.array([m.value(v)[0] for v in t])
    spectrum = np.fft.rfft(x) / len(x) * 2
    lines = np.abs(spectrum[list(m.harmonics)])
    assert lines == pytest.approx(np.full(11, m.amplitude / m.peak_unit), rel=1e-9)  # equal amplitudes at the lines …
    assert np.abs(np.delete(spectrum, list(m.harmonics))).max() < 1e-9  # … and nothing elsewhere
    assert np.abs(x).max() == pytest.approx(0.2, rel=1e-3)
    # Schroeder's phases give a crest factor well below zero phases' √(2N) = 4.69
    assert m.crest_factor < 0.5 * math.sqrt(2 * 11)
    assert m.value(1.0 + 2.0)[1] == "ramp" and m.value(1.0 + 5.0)[1] == "settle" and m.value(16.5)[1] == "settle"
    assert m.value(1.0 + 16.0 + 5.0)[1:3] == ("record", 1) and m.describe()["t_record_s"] == 17.0


@pytest.mark.parametrize(
    ("rig", "assignments", "message"),
    [
        # Nyquist: 0.8 × 50 Hz at the helicopter's 100-Hz loop
        (HELICOPTER, ["experiment.excitation=chirp", "experiment.chirp={f_start_hz=1.0, f_stop_hz=45.0, t_rec_s=20.0}"],
         "experiment.sweep.chirp.f_stop_hz: 45 Hz is above 40 Hz (0.8 × Nyquist of the 100-Hz loop)"),
        (HELICOPTER, ["experiment.excitation=multisine", "experiment.multisine={period_s=1.0, f_min_hz=1.0, f_max_hz=42.0}"],
         "experiment.sweep.multisine.f_max_hz: 42 Hz is above 40 Hz (0.8 × Nyquist of the 100-Hz loop)"),
        # amplitude against [limits.motor] ±6 V around the 0.1732-V operating point
        (HELICOPTER, ["experiment.excitation=chirp", "experiment.amplitude=6.0", "experiment.chirp={f_start_hz=0.1, f_stop_hz=1.0, t_rec_s=60.0}"],
         "experiment.sweep.amplitude: command range of motor [-5.8268, 6.1732] leaves its limits [-6, 6]"),
        (HELICOPTER, ["experiment.controller=pid", "experiment.injection=reference", "experiment.amplitude=1.2"],
         f"experiment.sweep.amplitude: reference range of elevation [{REFERENCE - 1.2:.6g}, {REFERENCE + 1.2:.6g}] leaves its limits [-1.2, 1.2]"),
        # the chirp's own consistency
        (HELICOPTER, ["experiment.excitation=chirp", "experiment.chirp={f_start_hz=1.0, f_stop_hz=1.0, t_rec_s=20.0}"],
         "experiment.sweep.chirp.f_start_hz: 1 Hz must be below f_stop_hz 1 Hz (a single frequency is the stepped excitation)"),
        (HELICOPTER, ["experiment.excitation=chirp", "experiment.chirp={f_start_hz=0.1, f_stop_hz=1.0, t_rec_s=15.0}"],
         "experiment.sweep.chirp.t_rec_s: 15 s leaves no sweep after the 20-s hold at f_start (2/f_start)"),
        (HELICOPTER, ["experiment.excitation=chirp", "experiment.chirp={f_start_hz=1.0, f_stop_hz=5.0, t_rec_s=10.0, t_fade_in_s=6.0, t_fade_out_s=5.0}"],
         "experiment.sweep.chirp.t_fade_in_s: fade-in 6 s + fade-out 5 s exceed t_rec_s 10 s"),
        (HELICOPTER, ["experiment.excitation=chirp"], "experiment.sweep.chirp: chirp excitation needs the table [experiment.sweep.chirp]"),
        # multisine lines on the period's grid
        (HELICOPTER, ["experiment.excitation=multisine", "experiment.multisine={period_s=10.0, freq_hz=[0.1, 0.2, 0.33]}"],
         "experiment.sweep.multisine.freq_hz[2]: 0.33 Hz is not a harmonic of 1/period_s = 0.1 Hz (nearest 0.3 Hz)"),
        (HELICOPTER, ["experiment.excitation=multisine", "experiment.multisine={period_s=10.0, f_min_hz=0.11, f_max_hz=0.19}"],
         "experiment.sweep.multisine.period_s: no harmonic of 1/period_s = 0.1 Hz lies in [0.11, 0.19] Hz"),
        (HELICOPTER, ["experiment.excitation=multisine", "experiment.multisine={period_s=10.0, f_min_hz=0.1, f_max_hz=1.0, periods=1}"],
         "experiment.sweep.multisine.periods: must be >= 2, got 1"),
        # lines beyond what the peak search takes, refused before the lines are listed (a list of 1e9 ints had raised
        # MemoryError, a line at 1e300 Hz numpy's "Maximum allowed size exceeded": tracebacks)
        (HELICOPTER, ["experiment.excitation=multisine", "experiment.multisine={period_s=100.0, f_min_hz=0.02, f_max_hz=1e7}"],
         "experiment.sweep.multisine.f_max_hz: a line at 1e+07 Hz, harmonic 1e+09 of 1/period_s: more lines × harmonics than "
         "a multisine takes (lines × highest harmonic ≤ 312500); a narrower band or a shorter period_s"),
        (HELICOPTER, ["experiment.excitation=multisine", "experiment.multisine={period_s=100.0, freq_hz=[0.02, 1e300]}"],
         "experiment.sweep.multisine.freq_hz: 2 lines up to 1e+300 Hz, harmonic 1e+302 of 1/period_s: more lines × harmonics "
         "than a multisine takes (lines × highest harmonic ≤ 312500); a narrower band or a shorter period_s"),
        (HELICOPTER, ["experiment.excitation=multisine", "experiment.multisine={period_s=100.0, f_min_hz=0.01, f_max_hz=10.0}"],
         "experiment.sweep.multisine.f_max_hz: 1000 lines up to 10 Hz, harmonic 1000 of 1/period_s: more lines × harmonics "
         "than a multisine takes (lines × highest harmonic ≤ 312500); a narrower band or a shorter period_s"),
        # injection points need a loop, a loop needs its bounds around the operating point
        (HELICOPTER, ["experiment.injection=reference"],
         "experiment.sweep.injection: 'reference' needs a closed loop: set controller to 'pid' or 'hold'"),
        (HELICOPTER, ["experiment.controller=pid", "experiment.pid.u_min=0.2"],
         "experiment.sweep.pid.u_min: command bounds [0.2, 1] must contain the operating point offset 0.1732"),
        (GIMBAL_QUAD, ["experiment.controller=hold", "experiment.input=motor1", "experiment.output=pitch", "experiment.amplitude=10.0",
                       "experiment.freq_hz=[1.0]", "experiment.settle_s=1.0"],
         "experiment.sweep.hold: hold controller needs the table [experiment.sweep.hold]"),
    ],
)
def test_a_sweep_plan_that_fails_a_check_is_refused_with_one_line_and_no_log(tmp_path, capsys, rig, assignments, message) -> None:
    out = tmp_path / "never.mcap"
    code, _, err = run_cli(capsys, "run", "sweep", "--rig", rig, "--out", out, *set_args(assignments))
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.strip().endswith(message), err
    assert not out.exists()


def test_a_chirp_longer_than_max_duration_names_its_record_time(tmp_path, capsys) -> None:
    out = tmp_path / "never.mcap"
    code, _, err = run_cli(capsys, "run", "sweep", "--rig", HELICOPTER, "--out", out, "--max-duration", "600",
                           "--set", "experiment.excitation=chirp", "--set", "experiment.chirp={f_start_hz=0.02, f_stop_hz=0.3, t_rec_s=900.0}")
    settle = 2 / 0.061824 * math.log(1e3)  # range 1 (6.16): slowest time constant 2/a1 × ln(1/tolerance)
    planned = 5.0 + settle + 900.0 + settle + 5.0  # approach, settle, t_rec, tail (= settle), return
    assert code == 2 and err.strip().endswith(f"experiment.sweep.chirp.t_rec_s: plans {planned:.6g} s, more than --max-duration 600 s"), err
    assert not out.exists()
