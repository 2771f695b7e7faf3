"""Accuracy and timing figures of the identification toolkit on simulated records and logs (prints, asserts nothing).

Run: .venv/bin/python benchmarks/bench_identification.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "identification"))

from idsynth import prbs, stepped_sine  # noqa: E402
from identification.synthlog import sweep_log  # noqa: E402

from identification.delay import model_delay, phase_slope_delay, xcorr_delay  # noqa: E402
from identification.frf import broadband_frf, gate, stepped_sine_frf  # noqa: E402
from identification.model import SecondOrder  # noqa: E402
from identification.tffit import fit_tf  # noqa: E402
from identification.validation import simulate, validate  # noqa: E402

FS = 1000.0
TRUE = SecondOrder(1.5, 2 * np.pi * 2.0, 0.15)
DELAY = 0.01234
SEEDS = range(10)


def sweep_accuracy() -> None:
    model = TRUE.model(DELAY)
    errs, times = [], []
    for seed in SEEDS:
        t, u, y, segs, settle = stepped_sine(model, np.geomspace(0.3, 30, 24), settle_s=model.settling_time_s(1e-3), dwell_s=1.0, snr_db=20, seed=seed)
        t0 = time.perf_counter()
        fit = fit_tf(stepped_sine_frf(t, u, y, segs, settle_s=settle), 2)
        times.append(time.perf_counter() - t0)
        so = fit.second_order
        errs.append([100 * (so.k / TRUE.k - 1), 100 * (so.wn_rad_s / TRUE.wn_rad_s - 1), 100 * (so.rho / TRUE.rho - 1), (fit.model.delay_s - DELAY) * FS])
    e = np.abs(np.array(errs))
    print(f"stepped-sine sweep, k={TRUE.k} wn={TRUE.wn_rad_s:.3f} rad/s rho={TRUE.rho} delay={DELAY * FS} samples, SNR 20 dB, {len(t)} samples, {len(SEEDS)} seeds:")
    print(f"  max |error|: k {e[:, 0].max():.3f} %  wn {e[:, 1].max():.3f} %  rho {e[:, 2].max():.3f} %  delay {e[:, 3].max():.4f} samples"
          f"   (targets 1 %, 1 %, 1 %, 0.1 sample)   FRF+fit {np.mean(times) * 1e3:.0f} ms")


def delay_accuracy() -> None:
    from identification.model import TfModel

    plant = TfModel((400.0,), (1.0, 28.0, 400.0), 0.0046)
    u = prbs(120_000, hold=2, seed=7)
    y0 = simulate(plant, u, 1 / FS)
    ps, md, xc = [], [], []
    for seed in SEEDS:
        y = y0 + np.random.default_rng(seed).normal(0, np.std(y0) / 10, len(y0))
        frf = broadband_frf(u, y, FS, nperseg=8192)
        ps.append((phase_slope_delay(frf, rational=plant).delay_s - 0.0046) * FS)
        md.append((model_delay(fit_tf(gate(frf, 0.9), 2)).delay_s - 0.0046) * FS)
        # pure-delay channel (e.g. loopback), band-limited input, 7.37-sample delay, SNR 20 dB
        rng = np.random.default_rng(100 + seed)
        spec = np.fft.rfft(rng.standard_normal(40_400))
        f = np.fft.rfftfreq(40_400)
        spec[f > 0.2] = 0
        a = np.fft.irfft(spec, 40_400)[200:-200]
        b = np.fft.irfft(spec * np.exp(-2j * np.pi * f * 7.37), 40_400)[200:-200]
        b += rng.normal(0, np.std(b) / 10, len(b))
        xc.append(xcorr_delay(a, b, FS, max_lag_s=0.1).delay_s * FS - 7.37)
    print(f"delay on a 2-minute PRBS record (plant wn=20 rad/s, 4.6-sample delay, SNR 20 dB), {len(SEEDS)} seeds, max |error| in samples:")
    print(f"  phase slope (rational part divided out) {np.max(np.abs(ps)):.4f}   model-based (fit) {np.max(np.abs(md)):.4f}   "
          f"cross-correlation on a pure-delay channel {np.max(np.abs(xc)):.4f}   (target 0.1)")


def long_record_timing() -> None:
    model = TRUE.model(DELAY)
    n = int(600 * FS)
    u = prbs(n, hold=3, seed=11)
    y = simulate(model, u, 1 / FS)
    y = y + np.random.default_rng(12).normal(0, np.std(y) / 10, n)
    t = np.arange(n) / FS
    t0 = time.perf_counter()
    frf = broadband_frf(u, y, FS, nperseg=16384)
    t1 = time.perf_counter()
    fit = fit_tf(gate(frf, 0.8), 2)
    t2 = time.perf_counter()
    val = validate(fit, t[n // 2 :], u[n // 2 :], y[n // 2 :], offset="none")
    t3 = time.perf_counter()
    so = fit.second_order
    print(f"10-minute 1 kHz PRBS record ({n} samples), SNR 20 dB: FRF {t1 - t0:.3f} s + fit {t2 - t1:.3f} s + validation {t3 - t2:.3f} s"
          f" = {t3 - t0:.3f} s (target < 2 s)")
    print(f"  k {100 * (so.k / TRUE.k - 1):+.3f} %  wn {100 * (so.wn_rad_s / TRUE.wn_rad_s - 1):+.3f} %  rho {100 * (so.rho / TRUE.rho - 1):+.3f} %"
          f"  delay {(fit.model.delay_s - DELAY) * FS:+.4f} samples  validation fit {val.fit_percent[0]:.1f} % (noise limits it to ≈ 90 %)")


def _naive_identify(path: Path) -> list[complex]:
    """Baseline: generic MCAP reader with per-message Protobuf decoding (mcap-protobuf-support), then a nonlinear sine fit per window."""
    import json

    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory
    from scipy.optimize import curve_fit

    cols: dict[str, dict[str, list]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        for _, channel, _, message in reader.iter_decoded_messages(topics=["/commands", "/sensors"]):
            table = cols.setdefault(channel.topic, {})
            for fd in message.DESCRIPTOR.fields:
                table.setdefault(fd.name, []).append(getattr(message, fd.name))
    segments = json.loads(meta["experiment"]["segments"])
    t = np.array(cols["/commands"]["t_ns"]) * 1e-9
    u, y = np.array(cols["/commands"]["motor_V"]), np.array(cols["/sensors"]["elevation_rad"])
    out = []
    for seg in segments:
        w = 2 * np.pi * seg["freq_hz"]
        inside = (t >= seg["t_record"]) & (t < seg["t_end"])
        sine = lambda tt, a, b, c: a * np.cos(w * tt) + b * np.sin(w * tt) + c  # noqa: E731
        pu, _ = curve_fit(sine, t[inside], u[inside])
        py, _ = curve_fit(sine, t[inside], y[inside])
        out.append(complex(py[0], -py[1]) / complex(pu[0], -pu[1]))
    return out


def ten_minute_sweep_log(tmp: Path) -> tuple[Path, object, list[float], int, float]:
    """A 10-minute 1 kHz stepped-sine sweep log of ``TRUE`` in ``tmp``: (path, plan, frequencies, periods, seconds to write)."""
    model = TRUE.model(DELAY)
    freqs = np.geomspace(0.3, 30, 24)
    settle = model.settling_time_s(1e-3)
    inv = float(np.sum(1 / freqs))
    periods = round((600 - 2 - len(freqs) * settle - inv) / inv)
    path = tmp / "sweep-10min-1khz.mcap"
    t0 = time.perf_counter()
    plan = sweep_log(path, model, freqs.tolist(), rate_hz=FS, amplitude=0.5, settle_s=settle, periods=periods, noise_std=0.01, seed=5)
    return path, plan, freqs.tolist(), periods, time.perf_counter() - t0


def timed_identify(path: Path) -> tuple[int, float, dict]:
    """`rig identify PATH --json --delay` in this process: (exit code, seconds, its JSON)."""
    import contextlib
    import io
    import json

    from rig.cli import main as rig_main

    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        code = rig_main(["identify", str(path), "--json", "--delay"])
    return code, time.perf_counter() - t0, json.loads(buf.getvalue())


def identify_log_timing(tmp: Path) -> None:
    """The whole `rig identify LOG --delay` path (log read + FRF + fit + validation) on a 10-minute 1 kHz sweep log."""
    from rig import logread

    path, plan, freqs, periods, t_write = ten_minute_sweep_log(tmp)
    code, t_rig, result = timed_identify(path)
    t0 = time.perf_counter()
    logread.read(path)
    t_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    naive = _naive_identify(path)
    t_naive = time.perf_counter() - t0
    p, s = result["model"]["params"], result["model"]["params_std"]
    raw = 10 ** (np.array(result["frf"]["mag_db"]) / 20) * np.exp(1j * np.radians(result["frf"]["phase_deg"]))
    print(f"`rig identify LOG --json --delay` on a {plan.duration_s:.0f}-s 1 kHz sweep log ({int(plan.duration_s * FS)} cycles, {len(freqs)} frequencies × {periods} periods; written in {t_write:.1f} s):")
    print(f"  exit {code}: {t_rig:.3f} s (target < 2 s)   naive baseline (generic MCAP reader + per-window curve_fit): {t_naive:.3f} s  ({t_naive / t_rig:.1f}×)")
    print(f"  of which rig.logread.read (the columnar copy, after checking every chunk's CRC) {t_read:.3f} s, FRF + fit + delay + validation {t_rig - t_read:.3f} s")
    print(f"  k {p['k']:.4f} ± {s['k']:.4f} (true {TRUE.k})  wn {p['wn_rad_s']:.4f} ± {s['wn_rad_s']:.4f} (true {TRUE.wn_rad_s:.4f})  rho {p['rho']:.5f} ± {s['rho']:.5f} (true {TRUE.rho})"
          f"  delay {p['delay_s'] * 1e3:.3f} ± {s['delay_s'] * 1e3:.3f} ms (true {DELAY * 1e3})  max |FRF − naive| {np.max(np.abs(raw - np.array(naive))):.2e}")


if __name__ == "__main__":
    import tempfile

    sweep_accuracy()
    delay_accuracy()
    long_record_timing()
    with tempfile.TemporaryDirectory() as tmp:
        identify_log_timing(Path(tmp))
