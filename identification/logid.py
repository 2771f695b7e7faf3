"""Identification of rig logs end to end, as plain data: sweep FRF → fitted model → validation; delays per path.

The glue between the log adapters (``sweep_log``, ``logsignals``) and the pure
estimators (``frf``, ``tffit``, ``delay``, ``validation``) that the
``rig identify`` and ``rig delay`` commands and the notebooks share. The model
is fitted to the FRF with the command's zero-order hold divided out (the
continuous plant); the FRF reported as measured keeps the hold's lag.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from experiments.base import EXPERIMENTS, experiment_class
from identification.delay import DelayEstimate, model_delay, phase_slope_delay, xcorr_delay
from identification.frf import Frf, broadband_frf, gate
from identification.logsignals import experiment_of, paths, signals
from identification.model import pole_text
from identification.sweep_log import SweepRecord, is_sweep_log, sweep_frf, sweep_record
from identification.tffit import TfFit, fit_tf, select_order
from identification.validation import nrmse_fit_percent, simulate
from rig.errors import IdentificationError, LogError
from rig.logread import Log

#: default model order (zeros, poles): seed 003's b / (s² + a1 s + a2)
SEED_ORDER = (0, 2)
# a broadband path's fit needs this many coherent points per parameter: with fewer, the input excited too narrow a
# band (a staircase's steps: 3 points from 0.63 to 0.86 Hz for k, ωn, ρ, τ) and the fitted delay trades off against
# the poles (3.6 s, 95 % [3.5, 3.8] s, on a plant without delay)
BROADBAND_POINTS_PER_PARAMETER = 2
#: flatness [dB] of |H| over the coherent band below which a path counts as gain + delay (cross-correlation meaningful)
FLAT_DB = 1.0


def parse_order(text: str) -> tuple[int, int] | None:
    """``"NUM/DEN"`` polynomial degrees (``"0/2"``: no zero, two poles) as ``(n_zeros, n_poles)``; ``"auto"`` → None."""
    if text.strip().lower() == "auto":
        return None
    num, sep, den = text.partition("/")
    try:
        n_zeros, n_poles = int(num), int(den)
    except ValueError:
        n_zeros = n_poles = -1
    if not sep or n_poles < 1 or not 0 <= n_zeros <= n_poles:
        raise ValueError(f"--order {text!r}: expected NUM/DEN degrees with 0 <= NUM <= DEN and DEN >= 1 (e.g. 0/2), or auto")
    return n_zeros, n_poles


def _coherent(frf: Frf, min_coherence: float, what: str) -> Frf:
    try:
        return gate(frf, min_coherence)
    except IdentificationError as exc:
        raise LogError(f"{what}: {exc}") from None


def fit_model(frf: Frf, order: tuple[int, int] | None, *, fit_delay: bool, min_coherence: float = 0.8, what: str = "path",
              horizon_s: float | None = None) -> tuple[TfFit, tuple | None]:
    """Fit the coherent points of ``frf``: ``order`` = (zeros, poles), or None to select by BIC (up to 4 poles).

    Returns the fit and, for automatic selection, the candidates
    ``(n_poles, n_zeros, bic, stable)``. The delay is fitted when ``fit_delay``,
    else fixed at 0. ``horizon_s`` [s]: the record the selection's stability is judged over (``select_order``).
    Raises ``LogError`` naming ``what`` when too few points are coherent for the model
    (an ``IdentificationError`` of the fit; any other error, a bug or a bad argument, propagates).
    """
    points = _coherent(frf, min_coherence, what)
    delay: float | str = "fit" if fit_delay else 0.0
    try:
        if order is None:
            selection = select_order(points, max_poles=4, delay=delay, horizon_s=horizon_s)
            return selection.best, selection.candidates
        return fit_tf(points, order[1], order[0], delay=delay), None
    except IdentificationError as exc:
        raise LogError(f"{what}: {exc}") from None


def record_fit_percent(record: SweepRecord, fit: TfFit) -> float:
    """NRMSE fit % [%] of ``fit`` simulated on the whole logged command, scored on the complete record windows.

    The model starts at rest at the log's first sample; each window's own mean is
    removed from the measurement and from the simulation (a linear model around an
    operating point need not reproduce the plant's static offset, and with ``--target loop``
    the logged excitation carries no operating point at all).
    """
    y_sim = simulate(fit, record.u - record.u[0], record.sample_period_s) + record.y[0]
    measured, simulated = [], []
    for w in record.complete_windows():
        inside = (record.t >= w.t_start_s) & (record.t < w.t_stop_s)
        measured.append(record.y[inside] - record.y[inside].mean())
        simulated.append(y_sim[inside] - y_sim[inside].mean())
    return nrmse_fit_percent(np.concatenate(measured), np.concatenate(simulated))


@dataclass(frozen=True, eq=False)
class SweepIdentification:
    """A sweep log identified: the aligned ``record``, the FRF as sampled (``frf``, hold lag included),
    the plant FRF the model is fitted to (``frf_plant``, hold divided out), the ``fit``, the order
    ``candidates`` (automatic selection only), the time-domain ``fit_percent`` [%] on the record windows
    (None for an unstable fit) and the fit's ``unstable_poles`` [rad/s] over the record (``TfModel.unstable_poles``)."""

    record: SweepRecord
    frf: Frf
    frf_plant: Frf
    fit: TfFit
    candidates: tuple | None
    fit_percent: float | None
    unstable_poles: tuple[complex, ...]
    min_coherence: float


def _least_stable(poles: Sequence[complex]) -> complex:
    return max(poles, key=lambda p: p.real)


def time_domain_label(fit_percent: float | None, unstable_poles: Sequence[complex]) -> str:
    """``96.4 % (time domain)``, or for an unstable fit the pole that keeps it from being simulated."""
    if unstable_poles:
        return f"unstable: pole at {pole_text(_least_stable(unstable_poles))} rad/s, not simulated"
    return f"{fit_percent:.1f} % (time domain)"


def identify_sweep(log: Log, *, order: tuple[int, int] | None = SEED_ORDER, fit_delay: bool = False, min_coherence: float = 0.8,
                   target: str = "plant") -> SweepIdentification:
    """Identify the sweep log ``log``: FRF by its excitation (``sweep_log``), fit of ``order`` (see ``fit_model``), validation.

    ``target``: ``plant`` (logged command → output) or ``loop`` (logged excitation → output).
    A fit with poles that grow more than e-fold over the record (``TfModel.unstable_poles``; an integrator does not)
    is not simulated: on the logged command an unstable model diverges from the least mismatch, so its fit % would
    say nothing. The plant swept inside a loop (``target="plant"`` of a closed-loop sweep) may itself be unstable,
    held by the controller: that fit is kept, without ``fit_percent``. Any other swept path — an open-loop plant, the
    closed loop itself — gave a steady sinusoidal response, which only a stable system has: its unstable fit is refused
    with a ``LogError`` naming the log, the path and the pole (a pole the coherent band does not determine, e.g. one
    traded for the delay).
    """
    record = sweep_record(log, target)
    frf, frf_plant = sweep_frf(record)
    what = f"{log.path}: {record.input_field} → {record.output_field}"
    try:
        fit, candidates = fit_model(frf_plant, order, fit_delay=fit_delay, min_coherence=min_coherence, what=what,
                                    horizon_s=record.duration_s)
    except LogError as exc:  # too few points: the windows left out may be why
        left_out = record.left_out_text()
        raise LogError(f"{exc} (windows left out: {left_out})" if left_out else str(exc)) from None
    unstable = fit.model.unstable_poles(record.duration_s)
    if unstable and not (record.closed_loop and record.target == "plant"):
        pole = _least_stable(unstable)
        delay = " with a fitted delay" if fit.delay_fitted else ""
        raise LogError(f"{what}: the {fit.n_zeros}/{fit.n_poles} fit{delay} is refused: its unstable pole at {pole_text(pole)} rad/s "
                       f"grows e-fold every {1 / pole.real:.3g} s, yet the sweep measured a steady response over the "
                       f"{record.duration_s:.4g}-s record (the data do not determine that pole: fit fewer poles with --order)")
    fit_percent = None if unstable else record_fit_percent(record, fit)
    return SweepIdentification(record, frf, frf_plant, fit, candidates, fit_percent, unstable, min_coherence)


def bode_data(frf: Frf) -> dict[str, list[float]]:
    """``freq_hz`` [Hz], ``mag_db`` [dB], unwrapped ``phase_deg`` [deg], ``coherence`` and ``h_std`` of ``frf``."""
    return {
        "freq_hz": frf.freq_hz.tolist(),
        "mag_db": (20 * np.log10(np.abs(frf.h))).tolist(),
        "phase_deg": np.degrees(np.unwrap(np.angle(frf.h))).tolist(),
        "coherence": frf.coherence.tolist(),
        "h_std": frf.h_std.tolist(),
    }


def model_params(fit: TfFit) -> tuple[dict[str, float], dict[str, float]]:
    """Named parameters and their standard errors: ``a1..an`` (den after its leading 1), ``b`` or ``b0..bm`` (num,
    descending powers), ``delay_s`` when fitted, and for a 0/2 fit seed 003's ``k``, ``wn_rad_s`` [rad/s], ``rho``."""
    m = fit.model
    names_num = ["b"] if len(m.num) == 1 else [f"b{j}" for j in range(len(m.num))]
    values = dict(zip(names_num, m.num)) | {f"a{i}": m.den[i] for i in range(1, len(m.den))}
    stds = dict(zip(names_num, fit.num_std)) | {f"a{i}": fit.den_std[i] for i in range(1, len(m.den))}
    if fit.delay_fitted:
        values["delay_s"], stds["delay_s"] = m.delay_s, fit.delay_std_s
    so = fit.second_order
    if so is not None:
        values |= {"k": so.k, "wn_rad_s": so.wn_rad_s, "rho": so.rho}
        stds |= {"k": so.k_std, "wn_rad_s": so.wn_std, "rho": so.rho_std}
    return {k: float(v) for k, v in values.items()}, {k: float(v) for k, v in stds.items()}


def model_report(fit: TfFit, fit_percent: float | None, unstable_poles: Sequence[complex]) -> dict[str, Any]:
    """The ``model`` block of ``rig identify --json``; ``unstable_poles`` [rad/s] as ``[re, im]`` pairs."""
    params, params_std = model_params(fit)
    return {
        "order": f"{fit.n_zeros}/{fit.n_poles}",
        "num": list(fit.model.num),
        "den": list(fit.model.den),
        "delay_s": fit.model.delay_s,
        "delay_fitted": fit.delay_fitted,
        "params": params,
        "params_std": params_std,
        "fit_percent": fit_percent,
        "frf_fit_percent": fit.fit_percent,
        "stable": fit.stable,
        "unstable": bool(unstable_poles),
        "unstable_poles_rad_s": [[p.real, p.imag] for p in unstable_poles],
        "points": fit.n_points,
    }


def identification_report(ident: SweepIdentification) -> dict[str, Any]:
    """Plain data of a sweep identification (the JSON of ``rig identify``)."""
    rec = ident.record
    report: dict[str, Any] = {
        "excitation": rec.excitation_type,
        "target": rec.target,
        "frf_method": ident.frf.method,
        "input": rec.input_field,
        "output": rec.output_field,
        "sample_period_s": rec.sample_period_s,
        "frf": bode_data(ident.frf) | {"input_hold": "included (as sampled)"},
        "frf_plant": bode_data(ident.frf_plant) | {"input_hold": "zero-order hold divided out (fitted)"},
        "min_coherence": ident.min_coherence,
        "model": model_report(ident.fit, ident.fit_percent, ident.unstable_poles),
        "windows_left_out": [{"freq_hz": w.freq_hz, "t_start_s": w.t_start_s, "t_stop_s": w.t_stop_s, "reason": reason}
                             for w, reason in rec.left_out().items()],
    }
    if ident.candidates is not None:
        report["order_candidates"] = [{"order": f"{m}/{n}", "bic": bic, "stable": st} for n, m, bic, st in ident.candidates]
    return report


def _estimate(d: DelayEstimate) -> dict[str, Any]:
    return {"method": d.method, "interval": d.interval, "delay_s": d.delay_s, "std_s": d.std_s, "ci95_s": list(d.ci_s)}


def path_delays(frf: Frf, fit: TfFit, *, min_coherence: float, u: np.ndarray | None = None, y: np.ndarray | None = None, sample_rate_hz: float | None = None) -> list[DelayEstimate]:
    """Delay estimates [s] of one path from its plant FRF and a fit with a fitted delay.

    The model's delay; the phase slope over the coherent band after the fit's
    rational part is divided out (when at least 3 points are coherent); and the
    cross-correlation lag of ``u`` and ``y`` when they are given (a broadband
    record) and ``|H|`` varies by less than ``FLAT_DB`` over the band — only
    then, a gain + delay path, is the correlation peak the dead time.
    """
    out = [model_delay(fit)]
    coherent = gate(frf, min_coherence)
    if len(coherent.freq_hz) >= 3:
        out.append(phase_slope_delay(frf, min_coherence=min_coherence, rational=fit.model))
    mag_db = 20 * np.log10(np.abs(coherent.h))
    if u is not None and y is not None and sample_rate_hz is not None and np.ptp(mag_db) < FLAT_DB:
        out.append(xcorr_delay(u, y, sample_rate_hz))
    return out


def _closed_loop(experiment: str | None) -> bool:
    """Whether the registered experiment ``experiment`` closes its loop with nothing exciting it independently of the
    measurements (``ExperimentBase.closed_loop``); a log of no registered experiment (a foreign or synthetic log) is
    not known to."""
    return experiment in EXPERIMENTS and experiment_class(experiment).closed_loop


def delay_report(log: Log, *, order: tuple[int, int] | None = SEED_ORDER, min_coherence: float = 0.8, input: str | None = None, output: str | None = None) -> dict[str, Any]:
    """Delays per input→output path of ``log``: the sweep's path for a sweep log, else every command × measurement
    (broadband FRF). Paths without excitation or coherent points are listed under ``skipped`` with the reason;
    raises ``LogError`` when no path is left."""
    if is_sweep_log(log) and input is None and output is None:
        record = sweep_record(log)
        _, frf = sweep_frf(record)
        what = f"{log.path}: {record.input_field} → {record.output_field}"
        fit, _ = fit_model(frf, order, fit_delay=True, min_coherence=min_coherence, what=what)
        estimates = path_delays(frf, fit, min_coherence=min_coherence)
        return {"log": str(log.path), "paths": [_path_entry(record.input_field, record.output_field, frf.method, estimates)], "skipped": []}
    results, skipped = [], []
    experiment = experiment_of(log)
    closed_loop = _closed_loop(experiment)
    for ufield, yfield in paths(log, input, output):
        if closed_loop:
            skipped.append({"input": ufield, "output": yfield, "reason": (
                f"a {experiment} log: its controller closes the loop (the commands follow the measurements) and nothing "
                "excites it independently of them, so the command → measurement FRF is biased (a sweep or a `rig run "
                "delay` measures the delay)")})
            continue
        sig = signals(log, ufield, yfield)
        if np.ptp(sig.y) == 0 or np.ptp(sig.u) == 0:
            skipped.append({"input": ufield, "output": yfield, "reason": "constant signal: no excitation or no response"})
            continue
        label = f"{ufield} → {yfield}"
        try:
            frf = broadband_frf(sig.u, sig.y, sig.sample_rate_hz)
            fit, _ = fit_model(frf, order, fit_delay=True, min_coherence=min_coherence, what=label)
            _require_broadband(frf, fit, min_coherence)
            estimates = path_delays(frf, fit, min_coherence=min_coherence, u=sig.u, y=sig.y, sample_rate_hz=sig.sample_rate_hz)
            _require_agreement(estimates)
        except (IdentificationError, LogError) as exc:  # the reason without the path, which the entry names
            skipped.append({"input": ufield, "output": yfield, "reason": str(exc).removeprefix(f"{label}: ")})
            continue
        results.append(_path_entry(ufield, yfield, "broadband-H1", estimates))
    if not results:
        reasons = grouped_reasons([(f"{s['input']} → {s['output']}", s["reason"]) for s in skipped])
        raise LogError(f"{log.path}: no path with coherent excitation ({reasons})")
    return {"log": str(log.path), "paths": results, "skipped": skipped}


NAMED_PATHS = 3  # paths named before "and N more" when one reason has more


def grouped_reasons(skipped: list[tuple[str, str]]) -> str:
    """``(path, reason)`` pairs as one text, each reason once, after the paths it stopped (the first ``NAMED_PATHS``
    of them and how many more): a hold log's 48 paths all stopped by its closed loop had made a 12-kB line."""
    paths: dict[str, list[str]] = {}
    for path, reason in skipped:
        paths.setdefault(reason, []).append(path)
    parts = []
    for reason, names in paths.items():
        more = len(names) - NAMED_PATHS
        shown = ", ".join(names[:NAMED_PATHS]) + (f" and {more} more" if more > 0 else "")
        parts.append(f"{shown}: {reason}")
    return "; ".join(parts)


def _require_broadband(frf: Frf, fit: TfFit, min_coherence: float) -> None:
    """``LogError`` unless ``fit`` rests on ``BROADBAND_POINTS_PER_PARAMETER`` coherent points of ``frf`` per parameter."""
    needed = BROADBAND_POINTS_PER_PARAMETER * len(fit.covariance)
    if fit.n_points < needed:
        band = gate(frf, min_coherence).freq_hz
        raise LogError(f"{fit.n_points} coherent frequency points ({band[0]:.3g}–{band[-1]:.3g} Hz) for {len(fit.covariance)} "
                       f"parameters: the input excited too narrow a band to tell the delay from the poles (needs {needed}; "
                       "a sweep or a `rig run delay` measures it)")


def _require_agreement(estimates: list[DelayEstimate]) -> None:
    """``LogError`` when the model's delay and the phase slope's (``path_delays``) have 95 % intervals that exclude
    each other: a record not made for identification (a closed loop without external excitation biases its FRF)."""
    by_method = {d.method: d for d in estimates}
    model, slope = by_method.get("model"), by_method.get("phase-slope")
    if model is None or slope is None or (model.ci_s[0] <= slope.ci_s[1] and slope.ci_s[0] <= model.ci_s[1]):
        return

    def said(d: DelayEstimate) -> str:
        return f"{d.delay_s * 1e3:.1f} ms, 95 % [{d.ci_s[0] * 1e3:.1f}, {d.ci_s[1] * 1e3:.1f}] ms"

    raise LogError(f"the model's delay ({said(model)}) and the phase slope's ({said(slope)}) exclude each other: the record "
                   "does not determine the delay (a closed loop without external excitation biases its FRF; a sweep or "
                   "a `rig run delay` measures it)")


def _path_entry(ufield: str, yfield: str, frf_method: str, estimates: list[DelayEstimate]) -> dict[str, Any]:
    best = estimates[0]
    return {"input": ufield, "output": yfield, "frf": frf_method, **_estimate(best), "estimates": [_estimate(d) for d in estimates]}
