"""Subcommands of the ``rig`` CLI; every public module here is discovered by ``rig.cli``.

Each module's ``register(subparsers)`` adds its parser with ``help=SUMMARIES[NAME]``. The one-line summaries live
here so that ``rig --help`` and a misspelt command list every command without importing any of them: their imports
(SciPy's signal processing and statistics among them) take about a second.
"""

SUMMARIES: dict[str, str] = {
    "bench": "measure loop timing, latency, logging, simulation and identification speed against baselines",
    "delay": "pure delay per command → measurement path of a log, with 95 %% intervals",
    "demo": "sweep the simulated helicopter, identify its Bode points, plot them",
    "design": "offline controller design (right inverse, σ-stability, regulator)",
    "emulate": "serve a rig's device emulators on pseudo-terminals in real time until Ctrl-C",
    "estimators": "compare attitude estimators on the simulated gimbal IMU (Table 5.5)",
    "estop": "e-stop running rigs (latched), or --clear a rig's latch to re-arm it",
    "identify": "FRF, fitted transfer function and exports from a sweep log",
    "info": "summarize a log: channels, rates, timing, metadata",
    "plant": "show a rig's simulated plant and its linearization",
    "recover": "rewrite a damaged or unfinalized log as a finalized, readable one",
    "replay": "replay a log against the simulated plant or today's controller and score it",
    "replay-ci": "replay the reference logs and fail on any regression",
    "report": "write an HTML report of a run (figures as PNG and SVG) from its log",
    "run": "run an experiment on a backend and log it as MCAP",
    "staticmap": "static map from plateaus of logs (or a table): sinusoid and polynomial fits",
    "view": "show a log in rerun (or write it as a .rrd recording)",
}


def never_began(command: str, stop_reason: str) -> dict[str, object]:
    """The keys a command's ``--json`` object always has, for a command stopped before it began (its command line
    refused, or interrupted while it loads): ``rig run``'s ``log`` (null), ``stop_reason`` and ``metrics``; none for
    the others, whose object is ``{"command", "error"}``."""
    return {"log": None, "stop_reason": stop_reason, "metrics": {}} if command == "run" else {}
