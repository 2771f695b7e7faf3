"""Log adapter: a sweep log → aligned arrays, its analysed windows and their FRF, by the logged excitation.

Reads what ``rig run sweep`` wrote — the plan in the ``experiment`` metadata,
the command as written in ``/commands``, the measurement in ``/sensors`` and
the excitation at its injection point in ``/experiment/sweep`` — and
estimates the FRF the way the excitation calls for:

* ``stepped`` (and logs from before the excitation was logged) — one point per
  frequency over its ``record`` window (already settled by the plan), with
  ``identification.frf.stepped_sine_frf``;
* ``chirp`` — Welch-averaged H1 (``broadband_frf``) over the waveform and its
  tail, segments of the power of two nearest a quarter of the window
  (``SEGMENTS_PER_WINDOW``), bins inside [f_start, f_stop]; in closed loop the
  joint input-output estimate ``closed_loop_frf`` with the logged excitation as
  the instrument (H1 of u → y would be biased by the feedback);
* ``multisine`` — the complex amplitudes at the excited lines over the
  recorded whole periods (``multisine_frf``).

``target="plant"`` (default): the logged command on the sweep's input → the
output. ``target="loop"``: the logged excitation → the output (for
``reference`` injection the closed loop r → y).

The plan is read back through the writer's own types (``rig.logmeta``):
``params`` as ``SweepParams``, the excitation as its ``*Description``
(``experiments.excitation.DESCRIPTIONS``, by its ``type``), the stepped
``segments`` as ``Segment`` records. A hand-edited or foreign plan — a key
missing, a window not two increasing times, an empty or unsorted band, a
frequency not finite, a copy that contradicts the other — is a one-line
``MetadataError`` naming the key before any signal is read.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from experiments.excitation import DESCRIPTIONS, Description, MultisineDescription, Segment, SteppedDescription
from experiments.sweep import SweepParams
from identification.frf import Frf, SineSegment, broadband_frf, closed_loop_frf, hold_response, multisine_frf, stepped_sine_frf
from identification.logsignals import COMMANDS, SENSORS, common_times_ns, experiment_of, field_for, pick
from rig import logmeta
from rig.errors import ConfigError, IdentificationError, LogError, MetadataError
from rig.logread import Log

RECORD = "/experiment/sweep"
SEGMENTS_PER_WINDOW = 4  # chirp: Welch segment ≈ window / 4 (a power of two)
TARGETS = ("plant", "loop")
MAX_MISSING_FRACTION = 0.01  # a window missing rows for longer than this share of it is left out (complete_windows)
SKIPPED_TICKS_MAX = 4  # a gap of at most this many missing cycles is ticks the loop skipped after an overrun, not a hole
MAX_SKIPPED_FRACTION = 0.1  # a least-squares window missing more of its cycles so is left out: the host was starved


@dataclass(frozen=True)
class SweepRecord:
    """Aligned per-cycle arrays of a sweep log (times in s from run start) and its plan's analysed windows.

    ``windows``: stepped, the record window per frequency; chirp and multisine,
    the one analysed window (``freq_hz`` its lowest excited frequency).
    ``excitation``: the logged excitation description, checked (None: a stepped sine, its windows given);
    ``r``: the excitation at its injection point (None in logs that predate it);
    ``closed_loop``: the sweep ran around a controller.
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    input_field: str
    output_field: str
    windows: tuple[SineSegment, ...]
    excitation: Description | None = None
    r: np.ndarray | None = None
    closed_loop: bool = False
    target: str = "plant"
    path: str = "this sweep log"  # the log it was read from (what its errors name)

    @property
    def excitation_type(self) -> str:
        """``stepped``, ``chirp`` or ``multisine``."""
        return "stepped" if self.excitation is None else self.excitation.type

    @property
    def sample_period_s(self) -> float:
        """Median cycle period [s]."""
        return float(np.median(np.diff(self.t)))

    @property
    def duration_s(self) -> float:
        """Time [s] from the first aligned sample to the last (the span a validation simulates)."""
        return float(self.t[-1] - self.t[0])

    def complete_windows(self) -> list[SineSegment]:
        """The windows (frequency [Hz], start, stop [s]) that the log holds completely (``left_out`` says why the
        others are not)."""
        reasons = self.left_out()
        return [w for w in self.windows if w not in reasons]

    def left_out(self) -> dict[SineSegment, str]:
        """The windows not analysed, each with why.

        A window cut short (a run that stopped early, a truncated log), or with rows missing inside it for more than
        ``MAX_MISSING_FRACTION`` of its length (a hole: chunks of a damaged log lost), is left out rather than
        analysed over a fraction of its length. Stepped-sine and multisine windows are fitted by least squares on
        their samples' own times, so there a gap of up to ``SKIPPED_TICKS_MAX`` cycles (ticks a loop skipped after
        an overrun) only costs its samples: it is no hole, and such gaps may add up to ``MAX_SKIPPED_FRACTION`` of
        the window's cycles. A chirp's Welch estimate takes its samples as a uniform grid: every gap is a hole.
        """
        if len(self.t) < 2:
            return {w: "the log holds no cycles" for w in self.windows}
        period = self.sample_period_s
        last = self.t[-1] + 1.5 * period
        gaps = np.flatnonzero(np.diff(self.t) > 1.5 * period)
        # (last row before, first row after) [s], and whether the gap is skipped ticks, not a hole
        skips = (np.round(np.diff(self.t)[gaps] / period) - 1 <= SKIPPED_TICKS_MAX) & (self.excitation_type != "chirp")
        gaps_s = [(self.t[k], self.t[k + 1], skipped) for k, skipped in zip(gaps, skips)]

        def missing_s(w: SineSegment, skipped: bool) -> float:
            return sum(max(0.0, min(b, w.t_stop_s) - max(a, w.t_start_s) - period) for a, b, s in gaps_s if s == skipped)

        reasons = {}
        for w in self.windows:
            length_s = w.t_stop_s - w.t_start_s
            holes_s, skipped_s = missing_s(w, False), missing_s(w, True)
            if w.t_stop_s > last:
                reasons[w] = f"cut short: it ends at {w.t_stop_s:.4g} s, the log at {self.t[-1]:.4g} s"
            elif w.t_start_s < self.t[0]:
                reasons[w] = f"cut short: it starts at {w.t_start_s:.4g} s, the log at {self.t[0]:.4g} s"
            elif holes_s > MAX_MISSING_FRACTION * length_s:
                reasons[w] = f"rows missing for {holes_s:.3g} s of its {length_s:.4g} s (more than {MAX_MISSING_FRACTION:.0%})"
            elif skipped_s > MAX_SKIPPED_FRACTION * length_s:
                reasons[w] = (f"{skipped_s / length_s:.1%} of its cycles skipped by an overrun loop (more than "
                              f"{MAX_SKIPPED_FRACTION:.0%}: a starved host)")
        return reasons

    def left_out_text(self) -> str:
        """``left_out`` in one line: ``F Hz: why; …`` (empty when every window is analysed)."""
        return "; ".join(f"{w.freq_hz:g} Hz: {reason}" for w, reason in self.left_out().items())


def is_sweep_log(log: Log) -> bool:
    """True when the log's ``experiment`` metadata names the sweep experiment."""
    return experiment_of(log) == "sweep"


def logged_excitation(log: Log, params: SweepParams) -> Description:
    """The excitation the sweep log describes, checked (``MetadataError`` naming the key); a log from before the
    excitation was logged is the stepped sine of its ``segments`` at ``params.amplitude``.

    Its ``type`` must be the ``params.excitation`` the run was given, and a stepped description repeats the plan's
    ``segments``: the copies must agree (an edit of one is refused).
    """
    if not logmeta.has(log, "experiment", "excitation"):
        legacy = SteppedDescription("stepped", params.amplitude, _segments(log))
        try:
            legacy.validate()
        except ConfigError as exc:
            raise logmeta.refuse(log, "experiment", exc) from None
        return legacy
    kind = logmeta.load(log, "experiment", str, "excitation.type", choices=tuple(DESCRIPTIONS))
    if kind != params.excitation:
        raise MetadataError(log.path, "experiment", "excitation.type", f"is {kind!r}, but params.excitation is {params.excitation!r}")
    description = logmeta.load(log, "experiment", DESCRIPTIONS[kind], "excitation")
    if isinstance(description, SteppedDescription) and _segments(log) != description.segments:
        raise MetadataError(log.path, "experiment", "segments", "differs from excitation.segments (both are the stepped plan: edit both or neither)")
    return description


def _segments(log: Log) -> tuple[Segment, ...]:
    """The plan's stepped ``segments`` (each checked, at least one)."""
    return logmeta.load(log, "experiment", tuple[Segment, ...], "segments", nonempty=True)


def _windows(excitation: Description) -> tuple[SineSegment, ...]:
    """The analysed windows: per stepped frequency its record window; else the one window, at its lowest frequency."""
    if isinstance(excitation, SteppedDescription):
        return tuple(SineSegment(s.freq_hz, s.t_record, s.t_end) for s in excitation.segments)
    low = excitation.band_hz[0] if excitation.type == "chirp" else excitation.lines_hz[0]
    return (SineSegment(low, *excitation.window_s),)


def sweep_record(log: Log, target: str = "plant") -> SweepRecord:
    """Align command, measurement and excitation of a sweep log by cycle time; the windows come from the plan, checked
    first (``logged_excitation``)."""
    if not is_sweep_log(log):
        if "experiment" not in log.metadata:  # a log cut before its plan was written names nothing at all
            raise LogError(f"{log.path}: no experiment metadata (cut short before it, or not a log of `rig run`): "
                           "nothing says it is a sweep")
        raise LogError(f"{log.path}: not a sweep log (its experiment metadata does not name 'sweep'); run `rig run sweep`")
    if target not in TARGETS:
        raise LogError(f"target must be one of {', '.join(TARGETS)}, got {target!r}")
    params = logmeta.load(log, "experiment", SweepParams, "params")
    excitation = logged_excitation(log, params)
    injection = logmeta.load(log, "experiment", str, "injection.channel") if logmeta.has(log, "experiment", "injection") else params.input
    has_r = RECORD in log.channels and "excitation" in log.channels[RECORD].schema.get("properties", {})
    common = common_times_ns(log, [COMMANDS, SENSORS] + ([RECORD] if has_r else []))
    if len(common) < 4:
        raise LogError(f"{log.path}: only {len(common)} cycles with both a command and a measurement")
    input_field, output_field = field_for(log, COMMANDS, params.input), field_for(log, SENSORS, params.output)
    u = pick(log, COMMANDS, input_field, common).astype(float)
    r = pick(log, RECORD, "excitation", common).astype(float) if has_r else None
    if target == "loop":
        if r is None:
            raise LogError(f"{log.path}: this sweep log has no logged excitation; only --target plant")
        u, input_field = r, f"excitation ({injection})"
    return SweepRecord(t=common * 1e-9, u=u, y=pick(log, SENSORS, output_field, common).astype(float), input_field=input_field,
                       output_field=output_field, windows=_windows(excitation), excitation=excitation, r=r,
                       closed_loop=params.controller != "none", target=target, path=str(log.path))


def welch_segment(n: int) -> int:
    """Chirp Welch segment [samples]: the power of two nearest ``n / SEGMENTS_PER_WINDOW``, within [16, n]."""
    return int(min(n, max(16, 2 ** round(np.log2(max(n / SEGMENTS_PER_WINDOW, 1.0))))))


def _sampled_frf(record: SweepRecord, windows: list[SineSegment]) -> Frf:
    """The FRF as sampled (no hold correction) by the record's excitation (see module docstring)."""
    ex, t = record.excitation, record.t
    if ex is None or isinstance(ex, SteppedDescription):
        return stepped_sine_frf(t, record.u, record.y, windows, input_hold="none")
    w = windows[0]
    if isinstance(ex, MultisineDescription):
        return multisine_frf(t, record.u, record.y, ex.lines_hz, ex.period_s, w.t_start_s, ex.periods, input_hold="none")
    inside = (t >= w.t_start_s - 1e-9) & (t < w.t_stop_s - 1e-9)
    u, y, rate = record.u[inside], record.y[inside], 1.0 / record.sample_period_s
    f_start, f_stop = ex.band_hz
    options = {"nperseg": welch_segment(int(inside.sum())), "input_hold": "none", "max_freq_hz": f_stop}
    if record.closed_loop and record.target == "plant":
        frf = closed_loop_frf(record.r[inside], u, y, rate, **options)
    else:
        frf = broadband_frf(u, y, rate, **options)
    return frf.select(frf.freq_hz >= f_start)


def sweep_frf(record: SweepRecord) -> tuple[Frf, Frf]:
    """FRFs with coherence over the complete windows: as sampled (hold lag included) and of the plant.

    The plant FRF has the command's zero-order hold divided out (the
    continuous plant, for fitting). Raises ``LogError`` when no window is complete or the estimator finds
    nothing to estimate in them (an ``IdentificationError``: no excitation, a window too short).
    """
    windows = record.complete_windows()
    if not windows:
        raise LogError(f"{record.path}: no complete recorded window ({len(record.windows)} planned; {record.left_out_text()})")
    try:
        sampled = _sampled_frf(record, windows)
    except IdentificationError as exc:
        raise LogError(f"{record.path}: {exc}") from None
    hold = hold_response(sampled.freq_hz, record.sample_period_s)
    plant = replace(sampled, h=sampled.h / hold, h_std=sampled.h_std / np.abs(hold))
    return sampled, plant
