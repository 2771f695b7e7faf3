"""``rig run EXPERIMENT --rig RIG --backend B --out LOG.mcap``: run one experiment and log it.

The log appears at ``--out`` only once the run has started (an existing file
is refused unless ``--overwrite``, and a run that fails to start leaves it
untouched). Every terminating signal — SIGINT (Ctrl-C), SIGTERM (``timeout``,
``systemctl stop``, ``kill``) and SIGHUP (a closed terminal or SSH session) —
stops the run like Ctrl-C: outputs made safe, the log finalized with its
summary, exit 130. Signals after the first are ignored until then, so a
second Ctrl-C or a repeated SIGTERM cannot cut the clean-up short.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import signal
import sys
import time
from collections.abc import Iterator
from typing import Any

from experiments.base import EXPERIMENTS, Experiment, experiment_class
from plants import registry as plant_registry
from rig import estop, faults, interrupts, outputs, realtime, schema, schemadoc, session
from rig.backends import BACKENDS
from rig.clock import VIRTUAL_BACKENDS
from rig.commands import SUMMARIES, never_began
from rig.commands._common import (add_rig_arguments, check_cpus, check_fifo, error_text, load_rig, print_json, progress_bar,
                                  seconds_type)
from rig.config import RigConfig
from rig.errors import ConfigError, RigError
from rig.loop import STOP
from rig.plancheck import DEFAULT_MAX_DURATION_S, check_plan
from rig.processes import TERMINATING_SIGNALS


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``run`` subcommand."""
    p = sub.add_parser("run", help=SUMMARIES["run"], add_help=False)
    p.add_argument("-h", "--help", action=ExperimentHelp, help="show this help message (after EXPERIMENT: with its parameters, "
                                                                 "and after --rig too: what the rig file sets them to) and exit")
    p.add_argument("experiment", choices=sorted(EXPERIMENTS))
    add_rig_arguments(p)
    p.add_argument("--backend", type=_run_backend, choices=RUN_BACKENDS, default="lockstep",
                   help="bench | emulated | lockstep (default); a log plays back with `rig replay LOG --mode controller`")
    p.add_argument("--out", required=True, help="output log path (.mcap); its folder must exist")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists (once the run has started)")
    p.add_argument("--max-duration", type=seconds_type(0.0), default=DEFAULT_MAX_DURATION_S, metavar="S",
                   help=f"refuse a plan longer than S seconds (default {DEFAULT_MAX_DURATION_S:g} s = 4 h)")
    p.add_argument("--fault", action="append", default=[], metavar="DEVICE.KIND@T[:D]",
                   help="inject a fault from T s of run time (before the plan ends) for D s (> 0, default 0.5), repeatable; kinds: "
                        + "; ".join(f"{k} ({v[0]}; {'/'.join(v[1])})" for k, v in faults.KINDS.items()))
    p.add_argument("--view", action="store_true",
                   help="stream the run live to rerun (a viewer if there is a display, else OUT.rrd next to the log)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object, also for a run that fails (its error in \"error\")")
    rt = p.add_argument_group("real time (bench and emulated backends; README: running on the bench)")
    rt.add_argument("--fifo", type=int, default=0, metavar="PRIO", help="run the loop thread under SCHED_FIFO at PRIO 1..99")
    rt.add_argument("--cpu", type=int, action="append", default=[], metavar="N", help="pin the loop thread to CPU N (repeatable)")
    rt.add_argument("--mlock", action="store_true", help="mlockall the process during the loop (no page faults)")
    rt.add_argument("--spin-us", type=float, default=None, metavar="US",
                    help=f"busy-wait this long before each cycle's deadline (default {realtime.RealtimeSettings.spin_us:g} µs, "
                         "at most half the period; costs that much CPU per cycle)")
    p.set_defaults(func=main, json_failure=failure_record, json_refusal=refusal_record)


class ExperimentHelp(argparse.Action):
    """``--help``; given after EXPERIMENT, also every ``experiment.NAME.KEY`` it takes (``rig.schemadoc``), and
    given after ``--rig`` (and ``--plant``, ``--set``), the value that rig sets each to."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, default: Any = argparse.SUPPRESS,
                 help: str | None = None) -> None:
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        parser.print_help()
        name = getattr(namespace, "experiment", None)
        if name is None:
            print(f"\n`{parser.prog} EXPERIMENT --help` lists the experiment's parameters.")
            parser.exit()
        rig_values, note, unread = None, "", ""
        if getattr(namespace, "rig", None):
            try:
                rig_values = load_rig(namespace, name)[0].experiment.get(name, {})
                note = f", what {namespace.rig} sets"
            except RigError as exc:
                unread = f"\n  ({namespace.rig} not read: {exc})"
        print(f"\n{name} parameters (--set experiment.{name}.KEY=VALUE, or [experiment.{name}] in the rig file): "
              f"type, default{note} and meaning{unread}")
        print(schemadoc.render(experiment_class(name).params_class, f"experiment.{name}", rig_values))
        parser.exit()


def realtime_settings(args: argparse.Namespace, period_s: float) -> realtime.RealtimeSettings:
    """The ``--fifo/--cpu/--mlock/--spin-us`` options (absent ones: defaults), checked (``ConfigError`` names the option);
    a spin given must end before a loop period of ``period_s`` [s] does, and the default is at most half of one."""
    d = realtime.RealtimeSettings()
    fifo, spin_us, cpus = getattr(args, "fifo", d.fifo_priority), getattr(args, "spin_us", None), tuple(getattr(args, "cpu", d.cpus))
    check_fifo(fifo)
    check_cpus(cpus)
    if spin_us is None:  # the default, shortened for a loop faster than 1/(2 × 300 µs) = 1.7 kHz
        spin_us = min(d.spin_us, 0.5 * period_s * 1e6)
    if not (0 <= spin_us < float("inf")):
        raise ConfigError("--spin-us", f"must be a finite number of µs >= 0, got {spin_us}")
    if spin_us * 1e-6 >= period_s:
        raise ConfigError("--spin-us", f"{spin_us:g} µs is not shorter than the loop period ({period_s * 1e6:g} µs): it would spin all the time")
    return realtime.RealtimeSettings(fifo_priority=fifo, cpus=cpus, lock_memory=getattr(args, "mlock", d.lock_memory), spin_us=spin_us)


RUN_BACKENDS = sorted(b for b in BACKENDS if b != "replay")  # a replay is ``rig replay``'s


def _run_backend(text: str) -> str:
    """``--backend``'s value; ``replay`` (a backend of ``rig replay``) refused with where it is."""
    if text == "replay":
        raise argparse.ArgumentTypeError("replay plays a log back: use `rig replay LOG --mode controller`")
    return text


def build_experiment(name: str, cfg: RigConfig, max_duration_s: float = DEFAULT_MAX_DURATION_S, backend: str | None = None) -> Experiment:
    """Validate ``[experiment.NAME]`` (after overrides) and construct the experiment.

    The channels it drives must be command channels the rig's devices export and
    the channels it reads sensor channels, and its plan must pass
    ``rig.plancheck.check_plan`` (with its bench bounds when ``backend`` is the bench); otherwise a ``ConfigError``
    names the parameter.
    """
    cls = experiment_class(name)
    params = schema.load(cls.params_class, cfg.experiment.get(name, {}), f"experiment.{name}")
    experiment = cls(params, plant_registry.build(cfg.plant))
    check_plan(experiment.plan(), cfg, max_duration_s, backend)
    for kind, wanted in (("command", experiment.outputs()), ("sensor", experiment.sensors())):
        available = cfg.channel_names(kind)
        for channel in wanted:
            if channel not in available:
                raise ConfigError(f"experiment.{name}{channel_key(params, kind, channel)}",
                                  f"no {kind} channel {channel!r} in this rig (has: {', '.join(available) or 'none'})")
    return experiment


def channel_key(params: Any, kind: str, channel: str) -> str:
    """``.KEY`` of the parameter that names ``channel``: one marked as naming ``kind`` channels (field metadata
    ``channel``) first, then one whose value is it or lists it (a table keyed by it: ``.KEY.CHANNEL``), then one
    marked as naming a device (metadata ``device``) whose value is its device (``imu`` of ``imu.gyro_x``), then any
    other whose value is that device (a literal such as ``attitude = "imu"`` may equal a device's name), and last one
    marked as naming channels of the other kind (``input = "motor1"`` is not what asked for a sensor ``motor1``);
    "" when none does."""
    fields = {f.name: f.metadata for f in dataclasses.fields(params)}
    values = schema.dump(params)
    names = [k for k, v in values.items()
             if v == channel or (isinstance(v, (list, dict)) and channel in v) or (isinstance(v, str) and channel.startswith(f"{v}."))]

    def rank(name: str) -> int:
        marked = fields[name].get("channel")
        if marked == kind:
            return 0
        if marked is not None:
            return 4
        if not isinstance(values[name], str) or values[name] == channel:
            return 1
        return 2 if fields[name].get("device") else 3

    key = min(names, key=rank, default=None)
    if key is None:
        return ""
    return f".{key}.{channel}" if isinstance(values[key], dict) else f".{key}"


@contextlib.contextmanager
def interrupt_on_signals() -> Iterator[None]:
    """Within the block, the first of ``TERMINATING_SIGNALS`` stops the run; later ones are ignored, and so is one
    that was ignored as the block began.

    During the loop the stop comes at the next cycle boundary (``rig.loop.STOP``,
    within one period); before it (opening devices) at once, as ``KeyboardInterrupt``; while the run commits its log
    or closes, not at all (``StopRequest.shielded``: the block's end forgets it).
    """
    received: list[int] = []

    def handler(signum: int, frame: object) -> None:
        if interrupts.settled():  # the run is over and is the command's outcome (``execute``): nothing to stop
            return
        received.append(signum)
        if len(received) == 1:
            interrupts.record()  # ``rig demo``'s Batch, around the run, then publishes nothing
            STOP.request(signal.Signals(signum).name)

    def on_estop(signum: int, frame: object) -> None:
        received.append(signum)
        STOP.request(session.ESTOP_REASON)

    # a signal ignored when rig started stays ignored (``nohup`` through a hang-up, a script's background job)
    previous = {signum: signal.signal(signum, handler) for signum in TERMINATING_SIGNALS if signal.getsignal(signum) is not signal.SIG_IGN}
    previous[estop.ESTOP_SIGNAL] = signal.signal(estop.ESTOP_SIGNAL, on_estop)
    try:
        yield
    finally:
        for signum, action in previous.items():
            signal.signal(signum, action)
        STOP.reset()


def main(args: argparse.Namespace) -> int:
    """Handler of ``rig run``. With ``--json`` a run that fails still prints its one object (``rig.cli`` prints
    ``failure_record``) before the error goes to the CLI's one line on stderr and its exit code."""
    summary = execute(args)
    if args.json:
        print_json(summary.as_dict())
    else:
        print_summary(summary, summary.log or "no log (stopped before the devices were open)")
    return exit_code(summary)


def refusal_record(message: str) -> dict[str, Any]:
    """What ``rig run --json`` prints for a command line its parser refuses: a run that never began."""
    return {**never_began("run", "error"), "stop_detail": message}


def failure_record(args: argparse.Namespace, error: BaseException) -> dict[str, Any]:
    """What ``rig run --json`` prints for a run ``error`` stopped: the run's summary, or, for an error before the
    run began (the rig file, the plan, ``--out``), the summary's identifying keys with ``"log": null``; and, unless it
    was a Ctrl-C, ``error``: what the CLI's line on stderr says (also when the run completed and its scoring failed)."""
    summary = session.summary_of(error)
    interrupted = isinstance(error, KeyboardInterrupt)
    message = error_text(error)
    record = summary.as_dict() if summary is not None else {
        "experiment": args.experiment, "backend": args.backend, "log": None,
        "stop_reason": "interrupted" if interrupted else "error", "stop_detail": message, "metrics": {}}
    return record if interrupted else {**record, "error": message}


def execute(args: argparse.Namespace, final: bool = True) -> session.RunSummary:
    """The run ``rig run``'s arguments ``args`` describe, logged at ``args.out``, in ``interrupt_on_signals``; its summary.

    ``final``: the run is the command's outcome (``rig run``'s): once it has ended the command is settled
    (``rig.interrupts.settle``), so a signal while its summary is printed changes nothing. ``rig demo``, whose
    identification follows, passes False."""
    with interrupt_on_signals():
        outputs.check(args.out, "--out", args.overwrite, (".mcap",))
        cfg, document = load_rig(args, args.experiment)
        experiment = build_experiment(args.experiment, cfg, args.max_duration, args.backend)
        injected = [faults.parse(spec, cfg, args.backend, experiment.duration_s()) for spec in args.fault]
        settings = realtime_settings(args, 1.0 / cfg.rate_hz)
        if args.backend != "lockstep":
            for message in realtime.probe(settings).messages:
                print(f"rig run: {message}", file=sys.stderr)
        options = {"source": args.rig, "overwrite": args.overwrite, "max_duration_s": args.max_duration, "faults": injected,
                   "view": args.view}
        real_time = args.backend not in VIRTUAL_BACKENDS  # where rig estop reaches the run and an e-stop latches
        registration = estop.register_run(cfg.name) if real_time else None
        try:
            # registered first: an e-stop from now on reaches the run; one sent while it started latched it
            started_s = getattr(args, "started_s", time.time())  # set by rig.cli (rig demo's run: now)
            held = (estop.latched(cfg.name) or estop.missed(cfg.name, started_s)) if real_time else None
            if held is not None:
                raise ConfigError("--rig", f"{cfg.name} is e-stopped since {held['since']} ({held['reason']}); "
                                           f"`rig estop --clear --rig {args.rig}` re-arms it")
        except BaseException:
            if registration is not None:
                registration.unlink(missing_ok=True)
            raise
        bar = progress_bar(not args.json)
        try:
            with realtime.using(settings):
                if bar is None:
                    summary = session.run(cfg, document, experiment, args.backend, args.out, **options)
                else:
                    with bar:
                        task = bar.add_task(f"{args.experiment} ({args.backend})", total=experiment.duration_s())
                        summary = session.run(cfg, document, experiment, args.backend, args.out,
                                              progress=lambda t, total: bar.update(task, completed=t), **options)
        finally:
            if registration is not None:
                registration.unlink(missing_ok=True)
        if real_time and summary.stop_reason == "estop":
            estop.latch(cfg.name, summary.stop_detail or "rig estop")
        if final:
            interrupts.settle()  # before this block's handlers go: from here to the exit, no signal is a stop
    return summary


def print_summary(summary: session.RunSummary, destination: str) -> None:
    """``summary`` as ``rig run`` prints it: one line ending in ``destination`` (where the log is), then the live
    recording and the stop detail, if any."""
    t = summary.timing
    print(
        f"{summary.experiment} on {summary.backend}: {summary.stop_reason}, {summary.cycles} cycles, "
        f"{summary.duration_s:.1f} s in {summary.wall_s:.2f} s wall ({summary.speed_x:.1f}× real time), "
        f"start error p99 {t.start_error_p99_ns / 1e3:.1f} µs, overruns {t.overruns}, "
        f"saturated {summary.saturated_cycles} → {destination}"
    )
    if summary.rrd is not None:
        print(f"live recording → {summary.rrd}")
    if summary.stop_detail:
        print(f"stop: {summary.stop_reason}: {summary.stop_detail}")


def exit_code(summary: session.RunSummary) -> int:
    """``rig run``'s exit code for a run that ended with ``summary``: 0 completed, 130 interrupted, else 1."""
    return 0 if summary.stop_reason == "completed" else (130 if summary.stop_reason == "interrupted" else 1)
