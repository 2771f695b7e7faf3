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


_COMMUTATIVE = frozenset({"add", "mul", "eq", "ne"})  # IEEE a + b == b + a, a * b == b * a exactly


@dataclass
class Tape:
    """Operations in execution order: ``(op, args)``; an argument is a node index (``int``) or a ``float`` constant.

    ``add`` keeps each distinct operation once (hash-consing: the same ``sin``
    or product traced twice is one node) and drops operations that return an
    operand bit for bit — ``a * 1``, ``a / 1``, ``a - 0``, ``-(-a)`` — so the tape
    computes exactly what the traced equations compute. ``a + 0`` (turns −0 into
    +0) and ``a * 0`` (NaN for an infinite ``a``) are kept.
    """

    nodes: list[tuple[str, tuple[Any, ...]]] = field(default_factory=list)
    _seen: dict[tuple[Any, ...], int] = field(default_factory=dict, repr=False)

    def add(self, op: str, *args: Any) -> "Sym":
        refs = tuple(a.index if isinstance(a, Sym) else float(a) for a in args)
        same = _identity(self, op, refs)
        if same is not None:
            return Sym(self, same)
        if op in _COMMUTATIVE:
            refs = tuple(sorted(refs, key=_order))
        key = (op, *(r if isinstance(r, int) else r.hex() for r in refs))  # hex: 0.0 and -0.0 stay apart
        index = self._seen.get(key)
        if index is None:
            index = self._seen[key] = len(self.nodes)
            self.nodes.append((op, refs))
        return Sym(self, index)


def _order(ref: Any) -> tuple[int, Any]:
    return (0, ref) if isinstance(ref, int) else (1, ref.hex())


def _identity(tape: Tape, op: str, refs: tuple[Any, ...]) -> int | None:
    """The operand an operation returns unchanged (bit for bit, NaN and ±0 included), else None."""
    def const(r: Any, value: float) -> bool:  # a float constant (a node index is an int), +0.0 told from −0.0
        return isinstance(r, float) and r == value and math.copysign(1.0, r) == math.copysign(1.0, value)

    if op == "mul":
        a, b = refs
        if isinstance(a, int) and const(b, 1.0):
            return a
        if isinstance(b, int) and const(a, 1.0):
            return b
    elif op in ("div", "sub"):
        a, b = refs
        if isinstance(a, int) and const(b, 1.0 if op == "div" else 0.0):
            return a  # a / 1 and a − (+0) are a; a − (−0) turns −0 into +0
    elif op == "neg" and isinstance(refs[0], int):
        inner_op, inner = tape.nodes[refs[0]]
        if inner_op == "neg" and isinstance(inner[0], int):
            return inner[0]
    return None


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
