"""The simulated world behind a rig's device emulators: one plant, many devices.

Every emulator of a rig reads and drives the same ``Simulator``: an encoder
board reads its outputs, an IMU reads its attitude and rates from the state,
an ESC sets one of its inputs. The world keeps the full input vector, so each
device changes only its own inputs; the plant is integrated exactly to the
time of every read and write.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from plants import registry
from plants.base import Plant
from plants.simulate import Simulator
from rig.errors import ConfigError, SimulationError

Counted = TypeVar("Counted")

VEHICLE = ("attitude", "body_rates", "rotor_speeds")  # what an IMU's emulator reads of a plant's state


class SimWorld:
    """One simulated plant shared by device emulators; times in s."""

    def __init__(self, plant: Plant, simulator: Simulator) -> None:
        self.plant = plant
        self.sim = simulator
        self._u = np.zeros(len(plant.inputs))

    @classmethod
    def from_spec(cls, spec: registry.PlantSpec, step_s: float) -> "SimWorld":
        """Build the plant of a rig file's ``[plant]`` and its simulator stepping at ``step_s``."""
        plant = registry.build(spec)
        sim = Simulator(plant, step_s, delay_s=spec.delay_s, noise_std=spec.noise_std, seed=spec.seed)
        return cls(plant, sim)

    def advance_to(self, t: float) -> None:
        """Integrate the plant up to time ``t``."""
        self.sim.advance_to(t)

    def set_input(self, index: int, value: float, t: float) -> None:
        """Set plant input ``index`` to ``value`` from time ``t`` on."""
        self.set_inputs({index: value}, t)

    def set_inputs(self, values: dict[int, float], t: float) -> None:
        """Set plant inputs ``{index: value}`` from time ``t`` on (one command frame: one change of the input vector)."""
        if not values:
            return
        for index, value in values.items():
            self._u[index] = value
        self.sim.set_input(self._u, t)  # which copies it

    def outputs(self, t: float) -> np.ndarray:
        """Plant outputs (with measurement noise) at time ``t``."""
        self.sim.advance_to(t)
        return self.sim.output()

    def state(self, t: float) -> np.ndarray:
        """The plant's state at time ``t`` (for sensors that read more than the outputs, e.g. an IMU)."""
        self.sim.advance_to(t)
        return self.sim.x


def require_vehicle(world: SimWorld, emulator: str) -> None:
    """A ``ConfigError`` on ``plant.model`` unless ``world``'s plant has a vehicle an IMU can ride (``VEHICLE``)."""
    if not all(hasattr(world.plant, name) for name in VEHICLE):
        raise ConfigError("plant.model", f"the {emulator} emulator needs a plant with an attitude (e.g. gimbal), "
                                         f"got {world.plant.model!r}")


def vehicle(world: SimWorld, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The vehicle at time ``t`` through ``world.state`` (so a device's faulty view of the world, ``drivers.faulty``,
    applies): body → NED rotation matrix, body rates [rad/s], rotor speeds [rad/s] (``require_vehicle`` first)."""
    plant, x = world.plant, world.state(t)
    return plant.attitude(x), plant.body_rates(x), plant.rotor_speeds(x)  # type: ignore[attr-defined]


def counted(world: SimWorld, t: float, count: Callable[[list[float]], Counted]) -> Counted:
    """What ``count`` makes of the plant's outputs at ``t`` [s] (an encoder emulator's counts); ``SimulationError``
    if they are not finite or too large to count (``round`` of an infinite product raised ``OverflowError``)."""
    y = world.outputs(t).tolist()
    what = "not finite"
    if all(math.isfinite(v) for v in y):
        try:
            return count(y)
        except OverflowError:
            what = "too large for an encoder to count"
    raise SimulationError(f"the simulated {world.plant.model} plant diverged by t = {t:.3f} s: its outputs are {what} "
                          f"({', '.join(f'{v:g}' for v in y)}); its parameters drive it past floating point")
