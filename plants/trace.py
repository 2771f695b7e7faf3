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
    operand bit for bit — ``a * 1``, ``a / 1``, ``a - 0``, ``a + (−0)``, ``-(-a)``,
    ``clip(a, −inf, inf)`` — so the tape computes exactly what the traced
    equations compute. ``a + 0`` (turns −0 into +0) and ``a * 0`` (NaN for an
    infinite ``a``) are kept.

    ``finite=True`` adds the rules that hold when every value is finite, up to
    the sign of a zero result: ``a * ±0 → 0``, ``±0 / a → 0``, ``a ± (±0) → a``,
    ``±0 − a → −a``, ``a − a → 0``. Their tape computes, for every input at
    which the original's intermediates are all finite and no divisor is zero,
    results equal to the original's as real numbers: bit for bit, except that a
    zero may have the other sign. A zero's sign changes a later value only as
    a divisor (``1/±0 = ±inf``): ``+ − ×``, ``sin``, ``cos``, ``tanh``, comparisons,
    ``clip`` and ``where`` map equal reals to equal reals, and a division by a
    zero is excluded (the original gives ``±inf`` or NaN there, not a finite result).
    """

    nodes: list[tuple[str, tuple[Any, ...]]] = field(default_factory=list)
    finite: bool = False
    _seen: dict[tuple[Any, ...], int] = field(default_factory=dict, repr=False)

    def add(self, op: str, *args: Any) -> "Sym | float":
        refs = tuple(a.index if isinstance(a, Sym) else float(a) for a in args)
        same = _identity(self, op, refs)
        if same is not None:
            return Sym(self, same) if isinstance(same, int) else same
        if self.finite:
            folded = _finite_rule(self, op, refs)
            if folded is not None:
                return folded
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


def _const(r: Any, value: float) -> bool:
    """``r`` is the float constant ``value`` (a node index is an int), +0.0 told from −0.0."""
    return isinstance(r, float) and r == value and math.copysign(1.0, r) == math.copysign(1.0, value)


def _zero(r: Any) -> bool:
    return isinstance(r, float) and r == 0.0


def _finite_rule(tape: Tape, op: str, refs: tuple[Any, ...]) -> "Sym | float | None":
    """``Tape(finite=True)``'s rules (see ``Tape``): the result, or None to record the operation."""
    if op == "mul" and (_zero(refs[0]) or _zero(refs[1])):
        return 0.0
    if op == "div" and _zero(refs[0]):
        return 0.0
    if op in ("add", "sub") and _zero(refs[1]) and isinstance(refs[0], int):
        return Sym(tape, refs[0])
    if op == "add" and _zero(refs[0]) and isinstance(refs[1], int):
        return Sym(tape, refs[1])
    if op == "sub" and _zero(refs[0]) and isinstance(refs[1], int):
        return tape.add("neg", Sym(tape, refs[1]))
    if op == "sub" and isinstance(refs[0], int) and refs[0] == refs[1]:
        return 0.0
    return None


def _identity(tape: Tape, op: str, refs: tuple[Any, ...]) -> Any:
    """The operand an operation returns unchanged (bit for bit, NaN and ±0 included): a node index or a constant; else None."""
    const = _const
    if op == "clip":
        v, lo, hi = refs
        if const(lo, -math.inf) and const(hi, math.inf):
            return v  # v < −inf and v > inf are false for every v, NaN included
        return None
    if op == "add":
        a, b = refs
        if isinstance(a, int) and const(b, -0.0):
            return a  # a + (−0) is a, −0 and NaN included
        if isinstance(b, int) and const(a, -0.0):
            return b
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
    if op == "where" and not isinstance(args[0], Sym):  # a condition known while tracing (a folded comparison)
        return args[1] if args[0] else args[2]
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


class Const(float):
    """A coefficient traced as its value (``symbolize``'s ``shared``): a float that asks for the ``TRACE`` ops.

    ``plants.lanes.ops_for`` picks a plant's ops from a probe coefficient; this
    one keeps the traced ops although the number is known. Arithmetic on it
    gives plain floats (Python's IEEE doubles: the C operations' results).
    """

    __slots__ = ()

    @property
    def ops(self) -> Ops:
        return TRACE


def symbolize(c: Any, tape: Tape, offset: int = 0, shared: dict[int, float] | None = None) -> tuple[Any, int]:
    """``c`` with every number replaced by a parameter symbol ``p[offset + k]``; returns it and the count.

    A leaf ``k`` in ``shared`` becomes the constant ``shared[k]`` (a ``Const``)
    instead: the tape then computes with that value, folding what it can.
    """
    count = [0]
    shared = shared or {}

    def make(_: float) -> Any:
        count[0] += 1
        k = count[0] - 1
        return Const(shared[k]) if k in shared else tape.add("p", float(offset + k))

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
