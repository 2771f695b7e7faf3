"""What the runtime needs from an experiment, the plan it declares up front, and the registry by name.

An experiment is stepped once per loop cycle with the time since the start [s]
and the calibrated sensor values by channel name; it returns the actuator
commands by channel name and a record for its own log channel. It must not
block or allocate much: it runs inside the fixed-rate cycle.

Before any actuator moves the runtime asks for its ``Plan`` — duration, the
frequencies it excites, the command and reference ranges it will use — and
checks it against the rig (``rig.plancheck``). During the run the experiment
talks back through the ``RunControl`` it is bound to: end early, abort, log an
event or a re-plan, ask the operator for a step ("hang the load now").
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

EXPERIMENTS: dict[str, str] = {
    "sweep": "experiments.sweep:SweepExperiment",
    "hold": "experiments.hold:HoldExperiment",
    "staircase": "experiments.staircase:StaircaseExperiment",
    "delay": "experiments.delay:DelayExperiment",
    "disturbance": "experiments.disturbance:DisturbanceExperiment",
    "landing": "experiments.landing:LandingExperiment",
}


class SensorView(Protocol):
    """What ``step`` receives: the latest calibrated value of every sensor channel, read-only."""

    def __getitem__(self, name: str) -> float:
        """Latest value of channel ``name`` [channel unit]."""

    def vector(self, prefix: str) -> np.ndarray:
        """``prefix_x``, ``prefix_y``, ``prefix_z`` as a (3,) array (e.g. ``"imu.gyro"`` [rad/s])."""

    def age_s(self, name: str) -> float:
        """Time [s] since channel ``name``'s latest sample arrived."""

    def updated(self, name: str) -> bool:
        """Whether a new sample of ``name`` arrived since the previous cycle."""


@dataclass(frozen=True)
class Span:
    """A range of values [channel unit] that the experiment will put on (or ask of) ``channel``.

    ``key`` is the parameter a refusal names (``experiment.sweep.amplitude``).
    """

    key: str
    channel: str
    low: float
    high: float


@dataclass(frozen=True)
class BenchBound:
    """A value [``unit``] the bench requires inside [``low``, ``high``] (``what`` names the interval, ``why`` where it
    comes from), while a simulated plant takes any: e.g. a target inside the range a model was identified on. ``key``
    is the parameter a refusal names."""

    key: str
    value: float
    low: float
    high: float
    unit: str
    what: str
    why: str = ""


@dataclass(frozen=True)
class Frequency:
    """A frequency [Hz] the experiment excites, and the parameter that sets it."""

    key: str
    hz: float


@dataclass(frozen=True)
class Plan:
    """What an experiment will do, declared before the first cycle.

    ``duration_s`` is the planned run time (an experiment may end earlier);
    ``commands`` are actuator ranges checked against ``[limits]``;
    ``references`` are sensor-channel targets checked against the envelope;
    ``bench_bounds`` are checked on the bench only;
    ``excitation`` is the plain-data description logged in the metadata
    (type, parameters, injection point, start/stop times).
    """

    duration_s: float
    duration_key: str
    frequencies: tuple[Frequency, ...] = ()
    commands: tuple[Span, ...] = ()
    references: tuple[Span, ...] = ()
    excitation: dict[str, Any] = field(default_factory=dict)
    bench_bounds: tuple[BenchBound, ...] = ()


class Prompt(Protocol):
    """An operator step: ``confirmed`` once the operator acknowledged it (at once in simulation)."""

    message: str
    confirmed: bool
    t_confirmed_s: float | None


class RunControl(Protocol):
    """What an experiment may ask of the runtime during a run (``rig.session`` implements it)."""

    backend: str
    rate_hz: float
    last_cycle_io_s: tuple[float, float] | None  # previous cycle: newest sample received, last command write returned [s]

    def event(self, level: str, kind: str, message: str) -> None:
        """Log an event row now (level info | warning | error)."""

    def finish(self, detail: str) -> None:
        """End the run after this cycle as completed (early), saying why."""

    def abort(self, detail: str) -> None:
        """End the run after this cycle as aborted: outputs go safe, ``stop_reason`` is ``aborted``."""

    def replan(self, plan: dict[str, Any]) -> None:
        """Log a change of plan (plain data) as a ``replan`` event."""

    def prompt(self, message: str) -> Prompt:
        """Ask the operator for a step; poll the returned prompt's ``confirmed`` in later cycles."""


class Experiment(Protocol):
    """The per-cycle contract (see module docstring)."""

    name: str
    params: Any
    record_title: str
    record_fields: dict[str, tuple[str, str]]  # per-cycle record: name → (JSON type, description with unit)

    def plan(self) -> Plan:
        """What the run will do, for the checks against the rig and for the log."""

    def duration_s(self) -> float:
        """Planned run time [s] (``plan().duration_s``)."""

    def outputs(self) -> list[str]:
        """Actuator channels this experiment drives."""

    def sensors(self) -> list[str]:
        """Sensor channels this experiment reads or records against."""

    def bind(self, control: RunControl) -> None:
        """Called once before the first cycle with the run's control."""

    def step(self, t_s: float, sensors: SensorView) -> tuple[dict[str, float], dict[str, Any]]:
        """Commands by channel name, and this cycle's record (every field of ``record_fields`` but ``t_ns``)."""

    def metrics(self) -> dict[str, Any]:
        """The run's figures of merit (plain data), also stored in the log."""

    def describe(self) -> dict[str, Any]:
        """Parameters and plan as plain data, for the log's metadata."""


class ExperimentBase:
    """Defaults for the optional parts of the contract; a subclass defines ``plan`` (``duration_s`` reads it)."""

    control: RunControl | None = None
    # its commands follow the measurements (a controller closes the loop) and nothing excites the loop independently
    # of them: a command → measurement FRF of its logs is biased whatever its coherence (``rig delay`` skips them)
    closed_loop = False

    def duration_s(self) -> float:
        """Planned run time [s]."""
        return self.plan().duration_s

    def bind(self, control: RunControl) -> None:
        """Keep the run's control for ``step``."""
        self.control = control

    def metrics(self) -> dict[str, Any]:
        """No figures unless the experiment defines them."""
        return {}


def experiment_class(name: str) -> Any:
    """The class registered as experiment ``name``."""
    module_name, cls_name = EXPERIMENTS[name].split(":")
    return getattr(importlib.import_module(module_name), cls_name)
