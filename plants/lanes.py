"""Physics written once for one run and for a batch: equations over "lanes".

A lane is one scalar quantity of the model: a Python ``float`` in a single run,
a NumPy array over the batch members (shape ``(N,)``) in a batch run. Vectors
are 3-tuples of lanes, matrices tuples of columns (or of rows when symmetric).
Equations written with ``+ − × /`` and the functions of an ``Ops`` namespace
therefore run unchanged on floats with ``math`` (``MATH``) and on arrays with
NumPy (``NUMPY``). A single gimbal ``f`` on floats costs tens of microseconds,
where the same equations on NumPy arrays of three or four elements cost one
NumPy call (~1.5 µs) per operation.

The array-shaped helpers of ``plants.actuators``, ``plants.allocation`` and
``plants.mechanics`` are thin adapters around the lane equations here and in
those modules, so there is one copy of each equation.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

#: a lane: a float (one run) or an array over the batch
Lane = Any
Vec = tuple[Lane, Lane, Lane]
#: a 3 × 3 matrix as a tuple of its three columns
Cols = tuple[Vec, Vec, Vec]


def _clip(value: float, lo: float, hi: float) -> float:
    return lo if value < lo else hi if value > hi else value


def _where(condition: bool, a: float, b: float) -> float:
    return a if condition else b


def _np_clip(value: np.ndarray, lo: Lane, hi: Lane) -> np.ndarray:
    return np.minimum(np.maximum(value, lo), hi)  # two ufunc calls: cheaper than np.clip's wrapper


@dataclass(frozen=True)
class Ops:
    """The elementwise functions an equation may use besides arithmetic."""

    sin: Callable[[Lane], Lane]
    cos: Callable[[Lane], Lane]
    tanh: Callable[[Lane], Lane]
    clip: Callable[[Lane, Lane, Lane], Lane]
    where: Callable[[Lane, Lane, Lane], Lane]
    #: lanes are scalars (one run; or symbols being traced, ``plants.trace``) rather than arrays over a batch
    scalar: bool = False


MATH = Ops(sin=math.sin, cos=math.cos, tanh=math.tanh, clip=_clip, where=_where, scalar=True)
NUMPY = Ops(sin=np.sin, cos=np.cos, tanh=np.tanh, clip=_np_clip, where=np.where)

def ops_for(x: np.ndarray, probe: Lane) -> Ops:
    """``MATH`` when state ``x`` is one ``(n,)`` vector and coefficient ``probe`` a float, else ``NUMPY``.

    A traced coefficient (``plants.trace.Sym``) brings its own ops.
    """
    traced = getattr(probe, "ops", None)
    if traced is not None:
        return traced
    return MATH if np.ndim(x) == 1 and isinstance(probe, float) else NUMPY


def split(a: np.ndarray, ops: Ops) -> list[Lane]:
    """Lanes of the last axis of ``a``: floats with ``MATH``, arrays over the leading axes with ``NUMPY``."""
    if ops.scalar:
        return list(a) if isinstance(a, (list, tuple)) else a.tolist()
    a = np.asarray(a, dtype=float)
    return list(a.transpose(-1, *range(a.ndim - 1)))


def join(parts: Sequence[Lane], ops: Ops, axis: int = -1) -> np.ndarray:
    """Inverse of ``split``: stack lanes (broadcast against each other) along a new ``axis`` (-1 or -2)."""
    if ops is MATH:
        return np.array(parts, dtype=float)
    if ops.scalar:  # traced: the symbols themselves
        return list(parts)
    shape = np.broadcast_shapes(*(np.shape(p) for p in parts))
    out = np.empty((*shape, len(parts)))
    for k, part in enumerate(parts):
        out[..., k] = part
    return out if axis == -1 else np.moveaxis(out, -1, axis)


def params(p: Any, member_axis: bool = False) -> SimpleNamespace:
    """Lane form of a parameter dataclass or of its stacked batch namespace.

    Numbers become lanes and lists (stacked: ``(N, k)`` arrays) tuples of lanes;
    text is kept. With ``member_axis`` every lane gains a trailing axis so it
    broadcasts against ``(..., n_actuators)`` arrays (the array-shaped helpers).
    """
    items = vars(p) if isinstance(p, SimpleNamespace) else {f.name: getattr(p, f.name) for f in dataclasses.fields(p)}

    def lane(v: Any) -> Lane:
        return np.asarray(v, dtype=float)[..., None] if member_axis else (float(v) if np.ndim(v) == 0 else v)

    out = {}
    for name, value in items.items():
        if isinstance(value, (str, bool)):
            out[name] = value
        elif isinstance(value, (list, tuple)) or np.ndim(value) == 2:
            columns = np.asarray(value, dtype=float)
            out[name] = tuple(lane(columns[..., k]) for k in range(columns.shape[-1]))
        else:
            out[name] = lane(value)
    return SimpleNamespace(**out)


def add(a: Vec, b: Vec) -> Vec:
    """``a + b``."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sub(a: Vec, b: Vec) -> Vec:
    """``a − b``."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def scale(a: Vec, s: Lane) -> Vec:
    """``s a``."""
    return (a[0] * s, a[1] * s, a[2] * s)


def dot(a: Vec, b: Vec) -> Lane:
    """``a · b``."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: Vec, b: Vec) -> Vec:
    """``a × b``."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def combine(cols: Cols, v: Vec) -> Vec:
    """``M v`` for ``M`` given by its columns (``Σ_k v_k col_k``)."""
    c0, c1, c2 = cols
    return (
        c0[0] * v[0] + c1[0] * v[1] + c2[0] * v[2],
        c0[1] * v[0] + c1[1] * v[1] + c2[1] * v[2],
        c0[2] * v[0] + c1[2] * v[1] + c2[2] * v[2],
    )


def unit(axis: int, value: Lane = 1.0) -> Vec:
    """``value e_axis``."""
    return (value, 0.0, 0.0) if axis == 0 else (0.0, value, 0.0) if axis == 1 else (0.0, 0.0, value)


def rotate(axis: int, c: Lane, s: Lane, v: Vec) -> Vec:
    """``R_axis v`` for the elementary rotation with ``cos = c``, ``sin = s`` (``plants.rotations.axis_rotation``)."""
    x, y, z = v
    if axis == 0:
        return (x, c * y - s * z, s * y + c * z)
    if axis == 1:
        return (c * x + s * z, y, c * z - s * x)
    return (c * x - s * y, s * x + c * y, z)


def unrotate(axis: int, c: Lane, s: Lane, v: Vec) -> Vec:
    """``R_axisᵀ v`` (the inverse of ``rotate``)."""
    return rotate(axis, c, -s, v)


def matrix(cols: Cols, ops: Ops) -> np.ndarray:
    """A ``(..., 3, 3)`` array from a matrix given by columns."""
    if ops is MATH:
        return np.array(cols, dtype=float).T
    return np.stack([join(col, ops) for col in cols], axis=-1)


def solve3(m: Cols, b: Vec) -> Vec:
    """``m⁻¹ b`` for a non-singular 3 × 3 ``m`` (by columns) by Cramer's rule."""
    c0, c1, c2 = m
    k0, k1, k2 = cross(c1, c2), cross(c2, c0), cross(c0, c1)  # rows of adj(m) (up to det)
    det = dot(c0, k0)
    return (dot(k0, b) / det, dot(k1, b) / det, dot(k2, b) / det)
