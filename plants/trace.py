"""Symbolic lanes: run a plant's lane equations once on symbols to record them as straight-line code.

The lane equations (``plants.lanes``) are written with ``+ − × /`` and the
functions of an ``Ops`` namespace, so running them on ``Sym`` objects with
``TRACE`` ops records every operation on a tape instead of computing it. The
tape is the same equations, in the same order, that ``plants.kernels`` turns
into C: there stays one written copy of each equation. Structural settings
(text, booleans, integers) are evaluated while tracing; a branch on a traced
value raises ``TraceError`` (that plant then keeps its Python path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

from plants.lanes import Ops


class TraceError(TypeError):
    """The equations did something a straight-line kernel cannot express (e.g. ``if`` on a traced value)."""


@dataclass
class Tape:
    """Operations in execution order: ``(op, args)``; an argument is a node index (``int``) or a ``float`` constant."""

    nodes: list[tuple[str, tuple[Any, ...]]] = field(default_factory=list)

    def add(self, op: str, *args: Any) -> "Sym":
        self.nodes.append((op, tuple(a.index if isinstance(a, Sym) else float(a) for a in args)))
        return Sym(self, len(self.nodes) - 1)


class Sym:
    """One traced scalar; arithmetic and comparisons with numbers or other ``Sym`` extend the tape."""

    __slots__ = ("tape", "index")
    __hash__ = object.__hash__

    def __init__(self, tape: Tape, index: int) -> None:
        self.tape, self.index = tape, index

    @property
    def ops(self) -> Ops:
        """The ops equations must use on this lane (``plants.lanes.ops_for`` asks)."""
        return TRACE

    def _op(self, op: str, *args: Any) -> "Sym":
        for a in args:
            if not isinstance(a, (Sym, float, int)) or isinstance(a, bool):
                raise TraceError(f"cannot trace {op} with a {type(a).__name__}")
        return self.tape.add(op, *args)

    def __add__(self, o): return self._op("add", self, o)
    def __radd__(self, o): return self._op("add", o, self)
    def __sub__(self, o): return self._op("sub", self, o)
    def __rsub__(self, o): return self._op("sub", o, self)
    def __mul__(self, o): return self._op("mul", self, o)
    def __rmul__(self, o): return self._op("mul", o, self)
    def __truediv__(self, o): return self._op("div", self, o)
    def __rtruediv__(self, o): return self._op("div", o, self)
    def __neg__(self): return self._op("neg", self)
    def __pos__(self): return self
    def __lt__(self, o): return self._op("lt", self, o)
    def __gt__(self, o): return self._op("gt", self, o)
    def __le__(self, o): return self._op("le", self, o)
    def __ge__(self, o): return self._op("ge", self, o)
    def __eq__(self, o): return self._op("eq", self, o)  # type: ignore[override]
    def __ne__(self, o): return self._op("ne", self, o)  # type: ignore[override]

    def __bool__(self) -> bool:
        raise TraceError("a branch on a traced value (use ops.where)")

    def __float__(self) -> float:
        raise TraceError("float() of a traced value")


def _call(op: str, *args: Any) -> Any:
    sym = next((a for a in args if isinstance(a, Sym)), None)
    if sym is None:  # all numbers: compute now, exactly as MATH would
        return {"sin": math.sin, "cos": math.cos, "tanh": math.tanh}[op](*args) if op in ("sin", "cos", "tanh") else _fold(op, *args)
    return sym._op(op, *args)


def _fold(op: str, *args: float) -> float:
    if op == "clip":
        value, lo, hi = args
        return lo if value < lo else hi if value > hi else value
    condition, a, b = args
    return a if condition else b


TRACE = Ops(
    sin=lambda v: _call("sin", v),
    cos=lambda v: _call("cos", v),
    tanh=lambda v: _call("tanh", v),
    clip=lambda v, lo, hi: _call("clip", v, lo, hi),
    where=lambda c, a, b: _call("where", c, a, b),
    scalar=True,
)


def leaves(c: Any) -> list[float]:
    """The numbers of a coefficient namespace in ``symbolize`` order (text, booleans and integers are structure)."""
    out: list[float] = []
    _walk(c, lambda v: out.append(float(v)) or v)
    return out


def symbolize(c: Any, tape: Tape, offset: int = 0) -> tuple[Any, int]:
    """``c`` with every number replaced by a parameter symbol ``p[offset + k]``; returns it and the count."""
    count = [0]

    def make(_: float) -> Sym:
        count[0] += 1
        return tape.add("p", float(offset + count[0] - 1))

    return _walk(c, make), count[0]


def _walk(c: Any, leaf) -> Any:
    if isinstance(c, SimpleNamespace):
        return SimpleNamespace(**{k: _walk(v, leaf) for k, v in vars(c).items()})
    if isinstance(c, tuple):
        return tuple(_walk(v, leaf) for v in c)
    if isinstance(c, list):
        return [_walk(v, leaf) for v in c]
    if isinstance(c, np.ndarray):
        return np.array([_walk(v, leaf) for v in c.ravel().tolist()], dtype=object).reshape(c.shape) if c.dtype.kind == "f" else c
    if isinstance(c, (float, np.floating)):
        return leaf(c)
    return c  # str, bool, int, None: structure
