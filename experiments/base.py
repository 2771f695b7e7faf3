"""What the runtime needs from an experiment, and the registry of experiments by name.

An experiment is stepped once per loop cycle with the time since the start [s]
and the calibrated sensor values by channel name; it returns the actuator
commands by channel name and a record for its own log channel. It
must not block or allocate much: it runs inside the fixed-rate cycle.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

EXPERIMENTS: dict[str, str] = {
    "sweep": "experiments.sweep:SweepExperiment",
    "hold": "experiments.hold:HoldExperiment",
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


class Experiment(Protocol):
    """The per-cycle contract (see module docstring)."""

    name: str
    params: Any
    record_title: str
    record_fields: dict[str, tuple[str, str]]  # per-cycle record: name → (JSON type, description with unit)

    def duration_s(self) -> float:
        """Total run time [s]."""

    def outputs(self) -> list[str]:
        """Actuator channels this experiment drives."""

    def sensors(self) -> list[str]:
        """Sensor channels this experiment reads or records against."""

    def step(self, t_s: float, sensors: Mapping[str, float]) -> tuple[dict[str, float], dict[str, Any]]:
        """Commands by channel name, and this cycle's record (every field of ``record_fields`` but ``t_ns``)."""

    def describe(self) -> dict[str, Any]:
        """Parameters and plan as plain data, for the log's metadata."""


def experiment_class(name: str) -> Any:
    """The class registered as experiment ``name``."""
    module_name, cls_name = EXPERIMENTS[name].split(":")
    return getattr(importlib.import_module(module_name), cls_name)
