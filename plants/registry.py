"""Plant models by name, and the ``[plant]`` table of a rig file.

Like python-can's interface registry, each model name maps to
``(module, params class, plant class)`` imported lazily. A ``[plant]`` table
holds ``model`` plus the keys the simulator itself uses (``delay_s``,
``noise_std``, ``seed``); it may also carry the parameters of several models at
once (so a rig file can ship both the seed's models and a generic linear
fallback, and ``--set plant.model=linear`` switches between them). Only the
selected model's keys are validated (the others need only be finite numbers); a
key no registered model knows is an error.
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass, field
from typing import Any

from plants.base import Plant
from rig import schema
from rig.errors import ConfigError

MODELS: dict[str, tuple[str, str, str]] = {
    "linear": ("plants.linear", "LinearParams", "LinearPlant"),
    "helicopter_elevation_refined": ("plants.helicopter", "ElevationRefinedParams", "HelicopterElevationRefined"),
    "helicopter_elevation_closed_loop": ("plants.helicopter", "ElevationClosedLoopParams", "HelicopterElevationClosedLoop"),
    "helicopter_static_map": ("plants.helicopter_static", "StaticMapParams", "HelicopterStaticMap"),
    "helicopter_3dof": ("plants.helicopter_3dof", "Helicopter3DofParams", "Helicopter3Dof"),
    "gimbal": ("plants.gimbal", "GimbalParams", "GimbalBench"),
    "quadrotor_quaternion": ("plants.quadrotor_quaternion", "QuaternionParams", "QuadrotorQuaternion"),
    "quadrotor_euler": ("plants.quadrotor_euler", "FreeFlightParams", "QuadrotorEuler"),
    "birotor_longitudinal": ("plants.birotor", "BirotorParams", "TiltBirotor"),
}


@dataclass(frozen=True)
class PlantSpec:
    """What the simulator needs: the model, its validated params and the generic extras."""

    model: str = field(metadata={"choices": tuple(MODELS)})
    delay_s: float = field(default=0.0, metadata={"min": 0.0, "max": 60.0, "doc": "input (transport) delay [s]"})
    noise_std: float = field(default=0.0, metadata={"min": 0.0, "max": 1000.0, "doc": "measurement noise std, output unit"})
    seed: int = field(default=0, metadata={"min": 0, "doc": "seed of the noise generator"})
    params: Any = None


def _classes(model: str) -> tuple[type, type[Plant]]:
    module_name, params_name, plant_name = MODELS[model]
    module = importlib.import_module(module_name)
    return getattr(module, params_name), getattr(module, plant_name)


def _model_keys(model: str) -> set[str]:
    params_cls, _ = _classes(model)
    return {f.name for f in dataclasses.fields(params_cls)}


def load_spec(table: dict[str, Any], key: str = "plant", source: str | None = None) -> PlantSpec:
    """Validate a ``[plant]`` table into a ``PlantSpec`` (errors name ``plant.KEY``)."""
    if not isinstance(table, dict):
        raise ConfigError(key, "expected a table", source)
    common = {f.name for f in dataclasses.fields(PlantSpec)} - {"params"}
    if "model" not in table:
        raise ConfigError(f"{key}.model", f"missing required key (one of {sorted(MODELS)})", source)
    generic = schema.load(PlantSpec, {k: v for k, v in table.items() if k in common}, key, source)
    own = _model_keys(generic.model)
    known_elsewhere: set[str] | None = None  # the other models' keys: their modules (and SciPy) load only if asked
    for k in table:
        if k not in common and k not in own:
            if known_elsewhere is None:
                known_elsewhere = set().union(*(_model_keys(m) for m in MODELS if m != generic.model))
            if k not in known_elsewhere:
                raise ConfigError(f"{key}.{k}", f"unknown key for any plant model (model {generic.model!r} takes: {', '.join(sorted(own | common))})", source)
            schema.check_finite(table[k], f"{key}.{k}", source)  # another model's key: not validated, but finite
    params_cls, _ = _classes(generic.model)
    params = schema.load(params_cls, {k: v for k, v in table.items() if k in own}, key, source)
    return dataclasses.replace(generic, params=params)


def build(spec: PlantSpec) -> Plant:
    """Instantiate the plant described by ``spec``."""
    _, plant_cls = _classes(spec.model)
    return plant_cls(spec.params)
