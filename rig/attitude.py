"""Attitude of the rig as frame transforms: the joint chain from the encoders, and the IMU's own estimate.

Two views of one orientation, so Foxglove's 3D panel and rerun show them side
by side (``foxglove.FrameTransform``, ``rig.wellknown``):

- the encoders, as nested joint frames ``world`` → first joint → … → last,
  one transform per joint about its axis (gimbal, seed 002: yaw about z, roll
  about x, pitch about y, in the plant's ``joint_order``; helicopter: travel
  about z, elevation about y, pitch about the arm, x);
- the IMU: its quaternion group (``*.q``: w, x, y, z), else its Euler group
  (``*.euler``: roll, pitch, yaw, ZYX), else the tilt its accelerometer
  sees at rest (``*.accel``, body x forward, y right, z down: roll =
  atan2(−a_y, −a_z), pitch = atan2(a_x, √(a_y² + a_z²)), no yaw), as
  ``world`` → ``<imu>``.

``plan`` picks the recipes from the exported sensor channels; ``quaternions``
evaluates one recipe over a block of ``/sensors`` rows (numpy, in the log
writer process, never in the loop). Rows whose inputs are not finite yet
(before a device's first sample) get no transform.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.device import ChannelSpec

WORLD = "world"
AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
CHAINS = {
    "helicopter": (("travel", "z"), ("elevation", "y"), ("pitch", "x")),
    "gimbal": (("yaw", "z"), ("roll", "x"), ("pitch", "y")),
}
GIMBAL_AXES = {"z": "yaw", "x": "roll", "y": "pitch"}


@dataclass(frozen=True)
class Recipe:
    """One transform: ``child`` in ``parent`` from sensor fields ``fields`` by ``kind`` (axis | quaternion | euler_zyx | tilt)."""

    topic: str
    parent: str
    child: str
    kind: str
    fields: tuple[str, ...]
    axis: str = ""

    def as_dict(self) -> dict[str, Any]:
        """Plain data (pickled to the log writer process)."""
        return dict(self.__dict__)


def _chain(names: set[str], joint_order: str) -> tuple[str, tuple[tuple[str, str], ...]]:
    if "elevation" in names or "travel" in names:
        return "helicopter", CHAINS["helicopter"]
    order = tuple((GIMBAL_AXES[a], a) for a in joint_order) if sorted(joint_order) == ["x", "y", "z"] else CHAINS["gimbal"]
    return "gimbal", order


def plan(specs: Sequence[ChannelSpec], field_of: Mapping[str, str], joint_order: str = "zxy") -> list[Recipe]:
    """The transforms of a rig: joint chain (if its encoders are there) and IMU attitude (if one has it).

    ``field_of`` maps each sensor channel to its ``/sensors`` field; only
    angle channels in rad count as joints.
    """
    sensors = {s.name: s for s in specs if s.direction == "sensor"}
    angles = {n for n, s in sensors.items() if s.unit == "rad" and "." not in n}
    rig, chain = _chain(angles, joint_order)
    out, parent, path = [], WORLD, f"/tf/{rig}"
    for joint, axis in chain:
        if joint in angles:
            path = f"{path}/{joint}"
            out.append(Recipe(path, parent, joint, "axis", (field_of[joint],), axis))
            parent = joint
    groups: dict[str, list[str]] = {}
    for s in sensors.values():
        if s.group:
            groups.setdefault(s.group, []).append(s.name)
    for group, members in groups.items():
        device, _, quantity = group.rpartition(".")
        by_suffix = {m.rsplit("_", 1)[-1] if quantity != "euler" else m.rsplit(".", 1)[-1]: field_of[m] for m in members}
        wanted = {"q": ("quaternion", ("w", "x", "y", "z")), "euler": ("euler_zyx", ("roll", "pitch", "yaw")),
                  "accel": ("tilt", ("x", "y", "z"))}.get(quantity)
        if wanted and all(c in by_suffix for c in wanted[1]):
            out.append(Recipe(f"/tf/{device}/{quantity}", WORLD, f"{device}.{quantity}", wanted[0], tuple(by_suffix[c] for c in wanted[1])))
    best: dict[str, Recipe] = {}  # one IMU estimate per device: quaternion, else Euler, else tilt
    rank = {"quaternion": 0, "euler_zyx": 1, "tilt": 2}
    for r in out:
        if r.kind in rank:
            device = r.child.rpartition(".")[0]
            if device not in best or rank[r.kind] < rank[best[device].kind]:
                best[device] = r
    return [r for r in out if r.kind == "axis"] + list(best.values())


def _axis_q(angle: np.ndarray, axis: int) -> np.ndarray:
    q = np.zeros((len(angle), 4))
    q[:, axis] = np.sin(angle / 2)
    q[:, 3] = np.cos(angle / 2)
    return q


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (n, 4) quaternions stored x, y, z, w."""
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], axis=1)


def _euler_zyx(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    return _mul(_mul(_axis_q(yaw, 2), _axis_q(pitch, 1)), _axis_q(roll, 0))


def tilt(ax: np.ndarray, ay: np.ndarray, az: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch [rad] of the accelerometer's specific force at rest (body x forward, y right, z down)."""
    return np.arctan2(-ay, -az), np.arctan2(ax, np.hypot(ay, az))


def quaternions(recipe: Mapping[str, Any], block: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """``(rows kept, (n, 4) quaternions x, y, z, w)`` of ``recipe`` over a block of ``/sensors`` columns."""
    cols = [np.asarray(block[f], dtype=np.float64) for f in recipe["fields"]]
    kind = recipe["kind"]
    if kind == "axis":
        q = _axis_q(cols[0], AXIS_INDEX[recipe["axis"]])
    elif kind == "quaternion":
        w, x, y, z = cols
        q = np.stack([x, y, z, w], axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            q = q / np.linalg.norm(q, axis=1, keepdims=True)
    elif kind == "euler_zyx":
        q = _euler_zyx(*cols)
    elif kind == "tilt":
        roll, pitch = tilt(*cols)
        q = _euler_zyx(roll, pitch, np.zeros_like(roll))
    else:
        raise ValueError(f"unknown attitude recipe {kind!r}")
    keep = np.isfinite(q).all(axis=1)
    return keep, q[keep]
