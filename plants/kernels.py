"""Compiled RK4 kernels of ``VectorPlant`` right-hand sides: traced once, emitted as C, built by the system compiler.

``kernel_for(plant)`` traces ``plant.rhs`` on symbols (``plants.trace``; the
plant's own lane equations, so there is one written copy of each), emits C
for ``f(t, x, u, p)`` — ``p`` the plant's coefficients flattened
(``plants.trace.leaves``) — plus classical RK4 over one member and over a
batch of members (one parameter row each), compiles it with ``cc -O2
-ffp-contract=off`` (no fused multiply-add, no fast-math: the same IEEE
operations in the same order as the Python path, so results agree to
rounding) and loads it with ``ctypes``. Libraries are cached by the hash of
their source under ``$RIG_KERNEL_CACHE`` (default ``~/.cache/rig/kernels``).

Why C through the system compiler rather than numba: no new dependency (a
60-MB LLVM) and no import cost for every ``rig`` command; the generated
kernels are straight-line code that ``cc`` builds in well under a second,
once per plant structure; and a plant whose equations cannot be traced, or a
machine without a compiler, simply keeps the Python path (``why_not`` says why).
``disabled()`` forces the Python path (the baseline ``rig bench`` compares against).
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import math
import os
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from plants.base import VectorPlant
from plants.trace import Sym, Tape, TraceError, leaves, symbolize

_enabled = True
_loaded: dict[str, "Kernel"] = {}
why_not: dict[str, str] = {}  # plant model → why it runs in Python

_BINARY = {"add": "+", "sub": "-", "mul": "*", "div": "/", "lt": "<", "gt": ">", "le": "<=", "ge": ">=", "eq": "==", "ne": "!="}
_FLAGS = ["-O2", "-ffp-contract=off", "-fPIC", "-shared"]
_D = ctypes.c_double
_P = ctypes.c_void_p
_L = ctypes.c_long


@contextlib.contextmanager
def disabled() -> Iterator[None]:
    """Within the block, new simulators use the plants' Python equations."""
    global _enabled
    was, _enabled = _enabled, False
    try:
        yield
    finally:
        _enabled = was


def _literal(v: float) -> str:
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    return f"({v.hex()})"


def _c_rhs(tape: Tape, outputs: list, n_states: int) -> str:
    """C body of ``f``: one ``const double`` per tape node, then the outputs."""
    def ref(a):
        return f"v{a}" if isinstance(a, int) else _literal(a)

    lines = []
    for i, (op, args) in enumerate(tape.nodes):
        if op in ("x", "u", "p"):
            expr = f"{op}[{int(args[0])}]"
        elif op == "t":
            expr = "t"
        elif op in _BINARY:
            expr = f"(double)({ref(args[0])} {_BINARY[op]} {ref(args[1])})"
        elif op == "neg":
            expr = f"-{ref(args[0])}"
        elif op in ("sin", "cos", "tanh"):
            expr = f"{op}({ref(args[0])})"
        elif op == "clip":  # lo if v < lo else hi if v > hi else v (plants.lanes MATH)
            v, lo, hi = map(ref, args)
            expr = f"({v} < {lo} ? {lo} : ({v} > {hi} ? {hi} : {v}))"
        elif op == "where":
            cond, a, b = map(ref, args)
            expr = f"({cond} != 0.0 ? {a} : {b})"
        else:
            raise TraceError(f"no C for {op}")
        lines.append(f"    const double v{i} = {expr};")
    for k, out in enumerate(outputs):
        lines.append(f"    dx[{k}] = {ref(out.index) if isinstance(out, Sym) else _literal(float(out))};")
    return "\n".join(lines)


_TEMPLATE = """#include <math.h>
#define NX {nx}
#define NU {nu}
#define NP {np_}
static void f(const double t, const double *x, const double *u, const double *p, double *dx) {{
{body}
}}
void rhs(double t, const double *x, const double *u, const double *p, double *dx) {{ f(t, x, u, p, dx); }}
/* n classical RK4 steps of h from time t, as plants.simulate.rk4_step: x += h/6 (k1 + 2 k2 + 2 k3 + k4) */
void rk4(double t, double h, long n, double *x, const double *u, const double *p) {{
    double k1[NX], k2[NX], k3[NX], k4[NX], y[NX];
    for (long i = 0; i < n; i++) {{
        const double ti = t + (double)i * h;
        f(ti, x, u, p, k1);
        for (int j = 0; j < NX; j++) y[j] = x[j] + h / 2 * k1[j];
        f(ti + h / 2, y, u, p, k2);
        for (int j = 0; j < NX; j++) y[j] = x[j] + h / 2 * k2[j];
        f(ti + h / 2, y, u, p, k3);
        for (int j = 0; j < NX; j++) y[j] = x[j] + h * k3[j];
        f(ti + h, y, u, p, k4);
        for (int j = 0; j < NX; j++) x[j] = x[j] + h / 6 * (k1[j] + 2 * k2[j] + 2 * k3[j] + k4[j]);
    }}
}}
/* members rows of x (members × NX), u (members × NU), p (members × NP) */
void rk4_batch(long members, double t, double h, long n, double *x, const double *u, const double *p) {{
    for (long m = 0; m < members; m++) rk4(t, h, n, x + m * NX, u + m * NU, p + m * NP);
}}
"""


def source(plant: VectorPlant) -> tuple[str, int]:
    """C source of ``plant``'s kernel and its parameter count (``TraceError`` if the equations cannot be traced)."""
    tape = Tape()
    n, m = len(plant.states), len(plant.inputs)
    t = tape.add("t")
    x = np.array([tape.add("x", float(i)) for i in range(n)], dtype=object)
    u = np.array([tape.add("u", float(i)) for i in range(m)], dtype=object)
    c, n_params = symbolize(plant.c, tape)
    dx = plant.rhs(t, x, u, c)
    if len(dx) != n:
        raise TraceError(f"rhs returned {len(dx)} derivatives for {n} states")
    return _TEMPLATE.format(nx=n, nu=m, np_=max(1, n_params), body=_c_rhs(tape, list(dx), n)), n_params


def _cache_dir() -> Path:
    return Path(os.environ.get("RIG_KERNEL_CACHE") or Path.home() / ".cache" / "rig" / "kernels")


def _build(code: str) -> Path:
    """The shared library of ``code``, compiled once per source (atomic rename: parallel builders agree)."""
    digest = hashlib.sha256((code + " ".join(_FLAGS)).encode()).hexdigest()[:20]
    folder = _cache_dir()
    lib = folder / f"k{digest}.so"
    if lib.exists():
        return lib
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        c_file, so_file = Path(tmp) / "k.c", Path(tmp) / "k.so"
        c_file.write_text(code)
        cc = os.environ.get("CC", "cc")
        result = subprocess.run([cc, *_FLAGS, "-o", str(so_file), str(c_file), "-lm"], capture_output=True, text=True)
        if result.returncode != 0:
            raise OSError(f"{cc} failed: {result.stderr.strip().splitlines()[-1] if result.stderr.strip() else result.returncode}")
        os.replace(so_file, lib)
    return lib


class Kernel:
    """A loaded kernel: ``rk4`` (one member) and ``rk4_batch`` advance float64 states in place."""

    def __init__(self, lib: ctypes.CDLL, n_states: int, n_inputs: int, n_params: int) -> None:
        self.n_states, self.n_inputs, self.n_params = n_states, n_inputs, n_params
        self._rhs = lib.rhs
        self._rhs.argtypes = [_D, _P, _P, _P, _P]
        self._rk4 = lib.rk4
        self._rk4.argtypes = [_D, _D, _L, _P, _P, _P]
        self._batch = lib.rk4_batch
        self._batch.argtypes = [_L, _D, _D, _L, _P, _P, _P]

    def params(self, plant: VectorPlant) -> np.ndarray:
        """``plant``'s coefficient row (at least one entry, as the C side declares)."""
        p = np.array(leaves(plant.c), dtype=float)
        return p if len(p) else np.zeros(1)

    def rhs(self, t: float, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """dx/dt of one member (for tests; the simulators call ``rk4``)."""
        x, u, out = (np.ascontiguousarray(x, float), np.ascontiguousarray(u, float), np.empty(self.n_states))
        self._rhs(t, x.ctypes.data, u.ctypes.data, p.ctypes.data, out.ctypes.data)
        return out

    def rk4(self, t: float, h: float, n: int, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> None:
        """``n`` RK4 steps of ``h`` [s] from time ``t`` of one member: ``x`` (contiguous float64) in place."""
        self._rk4(t, h, n, x.ctypes.data, u.ctypes.data, p.ctypes.data)

    def rk4_batch(self, t: float, h: float, n: int, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> None:
        """The same for every row of ``x`` ``(N, n)`` with inputs ``u`` ``(N, m)`` and parameters ``p`` ``(N, P)``."""
        self._batch(len(x), t, h, n, x.ctypes.data, u.ctypes.data, p.ctypes.data)


def kernel_for(plant: object) -> Kernel | None:
    """The compiled kernel of ``plant``'s structure, or None (disabled, not a ``VectorPlant``, untraceable, no compiler)."""
    if not _enabled or not isinstance(plant, VectorPlant):
        return None
    try:
        code, n_params = source(plant)
    except Exception as exc:  # equations outside plants.lanes (a NumPy call, a branch on a value): Python path
        why_not[plant.model] = f"equations not traceable: {type(exc).__name__}: {exc}"
        return None
    kernel = _loaded.get(code)
    if kernel is None:
        try:
            lib = ctypes.CDLL(str(_build(code)))
        except OSError as exc:
            why_not[plant.model] = f"no compiled kernel: {exc}"
            return None
        kernel = _loaded[code] = Kernel(lib, len(plant.states), len(plant.inputs), max(1, n_params))
    return kernel
