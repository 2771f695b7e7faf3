"""Compiled RK4 kernels of ``VectorPlant`` right-hand sides: traced once, emitted as C, built by the system compiler.

``kernel_for(plant)`` traces ``plant.rhs`` on symbols (``plants.trace``; the
plant's own lane equations, so there is one written copy of each; the tape
keeps each distinct operation once), emits C for ``f(t, x, u, p)`` — ``p`` the
plant's coefficients flattened (``plants.trace.leaves``) — plus classical RK4
over one member and over a batch of members, compiles it with ``cc -O3
-ffp-contract=off -fno-math-errno -fno-trapping-math`` (no fused multiply-add, no fast-math: the
same IEEE operations in the same order as the Python path, so results agree to
rounding) and loads it with ``ctypes``. Libraries are cached by the hash of
their source and flags under ``$RIG_KERNEL_CACHE`` (default ``~/.cache/rig/kernels``).

The batch kernel steps blocks of ``W`` members (8 with AVX-512 or AVX2, else 2)
with the member index innermost, so the compiler vectorizes the arithmetic
across members; coefficients are packed once per batch (``Kernel.pack``). Its
``sin``/``cos`` are glibc's vector functions (libmvec: up to 4 ulp from
the scalar ``libm`` ones ``math`` calls, as NumPy's own ``tanh`` on the Python
batch path differs from ``libm`` too) where libmvec exists, and its ``tanh`` is
computed from libmvec's ``expm1`` (``TANH_FROM_EXPM1``: half the cost of libmvec's ``tanh``); ``scalar_trig()`` builds it with scalar ``libm``
calls instead. The one-member ``rk4`` always calls scalar ``libm``. Blocks are
independent, so a batch call shares them among ``threads`` threads (``batch_pool.c``,
POSIX threads: the caller takes blocks too and never waits for a worker that has
not taken one): the same operations on the same members, so the results are
bit for bit those of one thread.

Why C through the system compiler rather than numba: no new dependency (a
60-MB LLVM) and no import cost for every ``rig`` command; the generated
kernels are straight-line code that ``cc`` builds in a second or two,
once per plant structure; and a plant whose equations cannot be traced, or a
machine without a compiler, simply keeps the Python path (``why_not`` says why).
``disabled()`` forces the Python path (the baseline ``rig bench`` compares against).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import math
import os
import subprocess
import tempfile
import platform
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from plants.base import VectorPlant
from plants.trace import Sym, Tape, TraceError, leaves, symbolize

_enabled = True
_vector_trig = True  # batch blocks call glibc's vector sin/cos/expm1 (libmvec) where it exists; see scalar_trig()
_loaded: dict[str, "Kernel"] = {}
why_not: dict[str, str] = {}  # plant model → why it runs in Python

_BINARY = {"add": "+", "sub": "-", "mul": "*", "div": "/", "lt": "<", "gt": ">", "le": "<=", "ge": ">=", "eq": "==", "ne": "!="}
_TRIG = ("sin", "cos", "tanh")
# no fused multiply-add and no fast-math: the Python path's IEEE operations; -fno-math-errno only
# lets cc treat sin/cos as pure (fuse sin + cos into sincos, which glibc computes bit for bit alike);
# -fno-trapping-math only gives up the floating-point exception flags (rig reads none; NumPy clears them
# before each operation it checks, so a flag a kernel leaves raises no warning): it lets cc
# compute both sides of a clip/where and blend them, which vectorizes the blocks that hold one (gcc 12
# left their divisions scalar; the gimbal batch's kernel 21 % faster, every value bit for bit the same)
_FLAGS = ["-O3", "-ffp-contract=off", "-fno-math-errno", "-fno-trapping-math", "-fPIC", "-shared"]
SHARING = {"measure": -1, "never": 0, "always": 1}  # Kernel.share's modes → pool_set_sharing's argument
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


@contextlib.contextmanager
def scalar_trig() -> Iterator[None]:
    """Within the block, new batch kernels call scalar ``libm`` ``sin``/``cos``/``tanh`` (the Python path's own functions)."""
    global _vector_trig
    was, _vector_trig = _vector_trig, False
    try:
        yield
    finally:
        _vector_trig = was


def _literal(v: float) -> str:
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    return f"({v.hex()})"


def _expr(op: str, args: tuple, ref) -> str:
    """C expression of one tape node; ``ref`` spells an operand."""
    if op in _BINARY:
        return f"(double)({ref(args[0])} {_BINARY[op]} {ref(args[1])})"
    if op == "neg":
        return f"-{ref(args[0])}"
    if op in _TRIG:
        return f"{op}({ref(args[0])})"
    if op == "clip":  # lo if v < lo else hi if v > hi else v (plants.lanes MATH)
        v, lo, hi = map(ref, args)
        return f"({v} < {lo} ? {lo} : ({v} > {hi} ? {hi} : {v}))"
    if op == "where":
        cond, a, b = map(ref, args)
        return f"({cond} != 0.0 ? {a} : {b})"
    raise TraceError(f"no C for {op}")


def _live(tape: Tape, outputs: list) -> list[int]:
    """Indices of the nodes the outputs depend on, in tape order."""
    seen: set[int] = set()
    stack = [o.index for o in outputs if isinstance(o, Sym)]
    while stack:
        i = stack.pop()
        if i not in seen:
            seen.add(i)
            stack.extend(a for a in tape.nodes[i][1] if isinstance(a, int))
    return sorted(seen)


def _out(o) -> Any:
    return o.index if isinstance(o, Sym) else float(o)


def _c_rhs(tape: Tape, outputs: list, live: list[int]) -> str:
    """C body of the one-member ``f``: one ``const double`` per live tape node, then the outputs."""
    def ref(a):
        return f"v{a}" if isinstance(a, int) else _literal(a)

    lines = []
    for i in live:
        op, args = tape.nodes[i]
        expr = f"{op}[{int(args[0])}]" if op in ("x", "u", "p") else "t" if op == "t" else _expr(op, args, ref)
        lines.append(f"    const double v{i} = {expr};")
    lines += [f"    dx[{k}] = {ref(_out(o))};" for k, o in enumerate(outputs)]
    return "\n".join(lines)


def _invariant(tape: Tape, live: list[int]) -> set[int]:
    """The live nodes that depend on neither ``x`` nor ``t``: the same in every RK4 stage of a call (held ``u``, ``p``)."""
    varying: set[int] = set()
    for i in live:
        op, args = tape.nodes[i]
        if op in ("x", "t") or any(isinstance(a, int) and a in varying for a in args):
            varying.add(i)
    return set(live) - varying


def _split_invariant(tape: Tape, outputs: list, live: list[int]) -> tuple[list[int], list[int], list[int]]:
    """``live`` as the invariant nodes, the ones of those the rest reads (hoisted, computed once per call), and the rest.

    ``u`` and ``p`` loads that the rest reads directly stay loads there (no gain in hoisting a load).
    """
    inv = _invariant(tape, live)
    rest = [i for i in live if i not in inv]
    needed = {a for i in rest for a in tape.nodes[i][1] if isinstance(a, int) and a in inv}
    needed |= {r for r in map(_out, outputs) if isinstance(r, int) and r in inv}
    hoisted = sorted(i for i in needed if tape.nodes[i][0] not in ("u", "p"))
    rest += [i for i in sorted(needed - set(hoisted))]
    return sorted(inv), hoisted, sorted(rest)


def _c_block(tape: Tape, outputs: list, live: list[int], columns: dict[int, int], vector_trig: bool,
             held: dict[int, int] | None = None, out: str = "dx") -> str:
    """C body of ``fb``: ``f`` for a block of ``W`` members, member index ``l`` innermost (``x[j * W + l]``).

    ``held`` maps a node computed elsewhere (``pb``, once per call) to its row in
    ``hv``; ``out`` names the array the outputs go to.

    The arithmetic runs in ``for l`` loops the compiler vectorizes; each
    ``sin``/``cos``/``tanh`` runs in a loop of its own between them (stage
    ``s + 1`` reads what stage ``s`` and its functions left in ``a<i>[W]``
    arrays): vector calls with ``vector_trig``, else scalar ``libm`` calls
    (``sin`` and ``cos`` of one angle in one loop, which ``cc`` fuses into ``sincos``).
    ``columns`` maps a parameter index to its column in the packed block.
    """
    nodes = tape.nodes
    inputs = {"x", "u", "p", "t"}
    held = held or {}
    stage: dict[int, int] = {}
    for i in live:
        op, args = nodes[i]
        if op in inputs or i in held:
            continue
        s = max((stage.get(a, 0) for a in args if isinstance(a, int)), default=0)
        stage[i] = s + 1 if op in _TRIG else s
    last = max(stage.values(), default=0)
    out_refs = [_out(o) for o in outputs]

    def load(i: int) -> str:
        op, args = nodes[i]
        if i in held:
            return f"hv[{held[i]} * W + l]"
        if op == "t":
            return "t"
        j = columns[int(args[0])] if op == "p" else int(args[0])
        return f"{op}[{j} * W + l]"

    stored = set()  # nodes read outside the loop that computes them
    for i in stage:
        op, args = nodes[i]
        for a in args:
            if isinstance(a, int) and a in stage and (op in _TRIG or stage[a] != stage[i]):
                stored.add(a)
    stored |= {r for r in out_refs if isinstance(r, int) and r in stage and stage[r] != last}
    stored |= {i for i in stage if nodes[i][0] in _TRIG}

    lines = [f"    double a{i}[W];" for i in sorted(stored)]
    names = _VECTOR_NAMES if vector_trig else {}
    for s in range(last + 1):
        trig = [i for i in live if stage.get(i) == s and nodes[i][0] in _TRIG]
        groups = [[i] for i in trig] if vector_trig else ([trig] if trig else [])
        for group in groups:
            body = " ".join(
                f"a{i}[l] = {names.get(nodes[i][0], nodes[i][0])}({_arg(stage, nodes[i][1][0], load)});" for i in group)
            lines.append(f"    for (int l = 0; l < W; l++) {{ {body} }}")
        mine = [i for i in live if stage.get(i) == s and nodes[i][0] not in _TRIG]
        used = mine + ([r for r in out_refs if isinstance(r, int)] if s == last else [])
        if not used:
            continue
        lines.append("    _Pragma(\"omp simd\") for (int l = 0; l < W; l++) {  /* if-converted and vectorized however long */")
        declared: set[int] = set()

        def ref(a, s=s, declared=declared):
            if not isinstance(a, int):
                return _literal(a)
            if a not in declared:
                declared.add(a)
                source = load(a) if a not in stage else f"a{a}[l]"
                lines.append(f"        const double v{a} = {source};")
            return f"v{a}"

        for i in mine:
            op, args = nodes[i]
            for a in args:  # declare the operands (loads) before the line that uses them
                ref(a)
            lines.append(f"        const double v{i} = {_expr(op, args, ref)};")
            declared.add(i)
            if i in stored:
                lines.append(f"        a{i}[l] = v{i};")
        if s == last:
            lines += [f"        {out}[{k} * W + l] = {ref(r)};" for k, r in enumerate(out_refs)]
        lines.append("    }")
    return "\n".join(lines)


def _arg(stage: dict[int, int], a: Any, load) -> str:
    """A function's argument in its own loop: a constant, an input, or the array a computed node left."""
    if not isinstance(a, int):
        return _literal(a)
    return f"a{a}[l]" if a in stage else load(a)


_TEMPLATE = """#include <math.h>
{declare}
#define NX {nx}
#define NU {nu}
#define NP {np_}
#define NB {nb}
#define W {w}
#define NH {nh}
static inline void f(const double t, const double *restrict x, const double *restrict u, const double *restrict p, double *restrict dx) {{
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
/* what f of W members computes from u and p alone (the same in every stage of a call): hv [NH][W] */
static inline void pb(const double *restrict u, const double *restrict p, double *restrict hv) {{
{pre}
}}
/* f of W members at once: x [NX][W], u [NU][W], p [NB][W] (the parameters f reads), hv from pb, dx [NX][W] */
static inline void fb(const double t, const double *restrict x, const double *restrict u, const double *restrict p,
                      const double *restrict hv, double *restrict dx) {{
{block}
}}
/* The RK4 of the W members from m0 (pool_job, below). A short last block repeats its first member. */
static inline void rk4_block(long m0, long members, double t, double h, long n, const double *xin, double *xout,
                             const double *us, long u_stride, const double *pk) {{
    double x[NX * W], u[NU * W], hv[NH * W], k1[NX * W], k2[NX * W], k3[NX * W], k4[NX * W], y[NX * W];
    const double *p = pk + (m0 / W) * NB * W;
    for (int l = 0; l < W; l++) {{
        const long m = m0 + l < members ? m0 + l : m0;
        for (int j = 0; j < NX; j++) x[j * W + l] = xin[m * NX + j];
        for (int j = 0; j < NU; j++) u[j * W + l] = us[m * u_stride + j];
    }}
    pb(u, p, hv);
    for (long i = 0; i < n; i++) {{
        const double ti = t + (double)i * h;
        fb(ti, x, u, p, hv, k1);
        for (int j = 0; j < NX * W; j++) y[j] = x[j] + h / 2 * k1[j];
        fb(ti + h / 2, y, u, p, hv, k2);
        for (int j = 0; j < NX * W; j++) y[j] = x[j] + h / 2 * k2[j];
        fb(ti + h / 2, y, u, p, hv, k3);
        for (int j = 0; j < NX * W; j++) y[j] = x[j] + h * k3[j];
        fb(ti + h, y, u, p, hv, k4);
        for (int j = 0; j < NX * W; j++) x[j] = x[j] + h / 6 * (k1[j] + 2 * k2[j] + 2 * k3[j] + k4[j]);
    }}
    for (int l = 0; l < W && m0 + l < members; l++)
        for (int j = 0; j < NX; j++) xout[(m0 + l) * NX + j] = x[j * W + l];
}}
{pool}
/* Every block of a call, over up to `threads` threads (batch_pool.c). Blocks are independent (each reads and
   writes its own rows only), so any thread may take any block. */
void rk4_batch(long members, double t, double h, long n, const double *xin, double *xout, const double *us, const double *pk) {{
    const pool_job job = {{members, (members + W - 1) / W, 1, n, NU, 0, 1, t, 0.0, h, xin, xout, us, pk}};
    pool_run(job);
}}
/* `steps` steps of the batch from step k0, in one call: step k starts at k * step_s (as plants.batch computes it) and
   is n RK4 steps of h, all with the held input. Members rows of xin (members x NX) and u (member m's inputs at
   us + m * u_stride: NU for members x NU, 0 for one row for all) into xout, with pk from pack (one [NB][W] block per
   W members); xout may be xin. The arguments but k0 and steps are in one struct (a ctypes call costs ~0.15 us an
   argument). */
struct rk4_args {{ long members; double h; long n; const double *xin; double *xout; const double *us; long u_stride; const double *pk;
                   long threads; double step_s; }};
void rk4_batch_args(const struct rk4_args *a, long k0, long steps) {{
    const pool_job job = {{a->members, (a->members + W - 1) / W, a->threads, a->n, a->u_stride, k0, steps,
                          (double)k0 * a->step_s, a->step_s, a->h, a->xin, a->xout, a->us, a->pk}};
    pool_run(job);
}}
"""


class Rk4Args(ctypes.Structure):
    """The ``struct rk4_args`` of ``rk4_batch_args``: everything but the first step and the step count, kept between
    calls (``threads``: how many share the blocks; ``step_s``: a step [s], ``n`` RK4 steps of ``h`` [s])."""

    _fields_ = [("members", ctypes.c_long), ("h", ctypes.c_double), ("n", ctypes.c_long), ("xin", ctypes.c_void_p),
                ("xout", ctypes.c_void_p), ("us", ctypes.c_void_p), ("u_stride", ctypes.c_long), ("pk", ctypes.c_void_p),
                ("threads", ctypes.c_long), ("step_s", ctypes.c_double)]
#: the threads that share a batch call's blocks (``batch_pool.c``), part of every kernel's source
POOL_SOURCE = (Path(__file__).with_name("batch_pool.c")).read_text()
_DECLARE_SIMD = "".join(f"#pragma omp declare simd notinbranch\nextern double {fn}(double);\n" for fn in ("sin", "cos", "expm1"))
#: the batch block's tanh with vector math: from libmvec's expm1, at half the cost of libmvec's tanh (AMD EPYC, glibc
#: 2.36: the gimbal batch's kernel 13 % faster); a few ulp from libm's tanh for every z (expm1 keeps small z accurate)
TANH_FROM_EXPM1 = """static inline double tanh_expm1(double z) {
    const double e = expm1(-2.0 * fabs(z));  /* tanh |z| = -expm1(-2|z|) / (2 + expm1(-2|z|)) */
    return copysign(-e / (2.0 + e), z);
}
"""
_VECTOR_NAMES = {"tanh": "tanh_expm1"}  # a function the block calls by another name when vector_trig


def _trace(plant: VectorPlant, shared: dict[int, float] | None = None, finite: bool = False) -> tuple[Tape, list, int]:
    tape = Tape(finite=finite)
    n, m = len(plant.states), len(plant.inputs)
    t = tape.add("t")
    x = np.array([tape.add("x", float(i)) for i in range(n)], dtype=object)
    u = np.array([tape.add("u", float(i)) for i in range(m)], dtype=object)
    c, n_params = symbolize(plant.c, tape, shared=shared)
    dx = plant.rhs(t, x, u, c)
    if len(dx) != n:
        raise TraceError(f"rhs returned {len(dx)} derivatives for {n} states")
    return tape, list(dx), n_params


def source(plant: VectorPlant, vector_trig: bool | None = None,
           shared: dict[int, float] | None = None) -> tuple[str, int, list[int]]:
    """C source of ``plant``'s kernel, its parameter count and the parameters the batch block reads (``pack``).

    ``TraceError`` if the equations cannot be traced. ``vector_trig`` (default:
    the machine's ``_isa()``) makes the batch block call the vector ``sin``/``cos`` and ``TANH_FROM_EXPM1``.
    ``shared`` (coefficient index → value, ``plants.trace.leaves`` order) specializes
    the kernel: those coefficients become C literals (exact hex floats) folded
    into the arithmetic, and the tape uses the finite-value rules
    (``plants.trace.Tape``: ``a * 0 → 0``, ``a + 0 → a``, …). Only the other
    coefficients are read from ``p``. ``shared={}`` is the finite-rules kernel of any coefficients.
    """
    tape, dx, n_params = _trace(plant, shared, finite=shared is not None)
    live = _live(tape, dx)
    used = sorted({int(tape.nodes[i][1][0]) for i in live if tape.nodes[i][0] == "p"})
    columns = {k: j for j, k in enumerate(used)}
    width, _, vec = _isa()
    vec = vec if vector_trig is None else vector_trig
    inv, hoisted, rest = _split_invariant(tape, dx, live)
    held = {i: k for k, i in enumerate(hoisted)}
    code = _TEMPLATE.format(
        declare=_DECLARE_SIMD + TANH_FROM_EXPM1 if vec else "", nx=len(plant.states), nu=max(1, len(plant.inputs)), np_=max(1, n_params),
        nb=max(1, len(used)), w=width, nh=max(1, len(hoisted)), body=_c_rhs(tape, dx, live), pool=POOL_SOURCE,
        pre=_c_block(tape, [Sym(tape, i) for i in hoisted], inv, columns, vec, out="hv"),
        block=_c_block(tape, dx, rest, columns, vec, held))
    return code, n_params, used


def _cache_dir() -> Path:
    return Path(os.environ.get("RIG_KERNEL_CACHE") or Path.home() / ".cache" / "rig" / "kernels")


@functools.cache
def cpu() -> tuple[str, frozenset[str]]:
    """This machine's CPU model name and feature flags (the first CPU of ``/proc/cpuinfo``; the machine type and no
    flags where there is none)."""
    try:
        first = Path("/proc/cpuinfo").read_text().split("\n\n", 1)[0]
    except OSError:
        return platform.processor() or platform.machine(), frozenset()
    fields = {key.strip(): value.strip() for key, value in (line.split(":", 1) for line in first.splitlines() if ":" in line)}
    return fields.get("model name", platform.machine()), frozenset(fields.get("flags", "").split())


@functools.cache
def _isa() -> tuple[int, tuple[str, ...], bool]:
    """Batch block width ``W``, the ``-march`` flags that give it, and whether to try glibc's vector math (libmvec).

    x86-64 with AVX-512: 8 members per block (``x86-64-v4``, one vector); AVX2: 8 too (``-v3``: two vectors an
    operation; the gimbal batch ran 6 % faster than with blocks of 4, measured on an AMD EPYC);
    otherwise 2 (baseline SSE2 / the compiler's default). The flags are part of
    the cache key, so a library built for one level is never loaded on another.
    """
    if platform.machine() in ("x86_64", "AMD64"):
        flags = cpu()[1]
        if {"avx512f", "avx512dq", "avx512bw", "avx512vl"} <= flags:
            return 8, ("-march=x86-64-v4", "-mprefer-vector-width=512"), True
        if {"avx2", "fma", "bmi2"} <= flags:
            return 8, ("-march=x86-64-v3",), True
        return 2, (), True
    return 2, (), False


def _flags(vector_trig: bool) -> list[str]:
    """``-fopenmp-simd`` (the ``omp simd`` loops; no OpenMP runtime), ``-pthread`` (``POOL_SOURCE``'s threads),
    ``-lmvec`` with ``vector_trig``."""
    return [*_FLAGS, *_isa()[1], "-fopenmp-simd", "-pthread", *(["-lmvec"] if vector_trig else [])]


def _compile(code: str, vector_trig: bool) -> ctypes.CDLL:
    """The loaded library of ``code`` (``OSError`` if it does not build)."""
    return ctypes.CDLL(str(_build(code, _flags(vector_trig))))


def _build(code: str, flags: list[str]) -> Path:
    """The shared library of ``code``, compiled once per source and flags (atomic rename: parallel builders agree)."""
    libs = [f for f in flags if f.startswith("-l")] + ["-lm"]
    flags = [f for f in flags if not f.startswith("-l")]
    digest = hashlib.sha256((code + " ".join(flags + libs)).encode()).hexdigest()[:20]
    folder = _cache_dir()
    lib = folder / f"k{digest}.so"
    if lib.exists():
        return lib
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        c_file, so_file = Path(tmp) / "k.c", Path(tmp) / "k.so"
        c_file.write_text(code)
        cc = os.environ.get("CC", "cc")
        result = subprocess.run([cc, *flags, "-o", str(so_file), str(c_file), *libs], capture_output=True, text=True)
        if result.returncode != 0:
            raise OSError(f"{cc} failed: {result.stderr.strip().splitlines()[-1] if result.stderr.strip() else result.returncode}")
        os.replace(so_file, lib)
    return lib


class Kernel:
    """A loaded kernel: ``rk4`` (one member) and ``rk4_batch`` advance float64 states in place.

    ``batch`` is the raw C entry ``rk4_batch(members, t, h, n, xin, xout, u, pk)``
    on addresses, for callers that keep their arrays' addresses; ``batch_args(address of
    an Rk4Args, k0, steps)`` runs ``steps`` such steps from step ``k0`` (step ``k`` from ``k · step_s``) in one call,
    with the arguments kept in a struct (``plants.batch``; ``u_stride``
    0 reads one input row for every member; ``threads`` share its blocks: ``POOL_SOURCE``).
    """

    def __init__(self, lib: ctypes.CDLL, n_states: int, n_inputs: int, n_params: int, used: list[int],
                 width: int, vector_trig: bool) -> None:
        self.n_states, self.n_inputs, self.n_params = n_states, n_inputs, n_params
        self.width, self.vector_trig = width, vector_trig
        self.used = list(used)  # coefficient indices the batch block reads from p (the others: literals or dead)
        self._used = np.array(used, dtype=np.intp)
        self._rhs = lib.rhs
        self._rhs.argtypes = [_D, _P, _P, _P, _P]
        self._rk4 = lib.rk4
        self._rk4.argtypes = [_D, _D, _L, _P, _P, _P]
        self.batch = lib.rk4_batch
        self.batch.argtypes = [_L, _D, _D, _L, _P, _P, _P, _P]
        self.batch_args = lib.rk4_batch_args  # (ctypes.addressof(Rk4Args), k0, steps)
        self.batch_args.argtypes = [_P, _L, _L]
        self._held: list[tuple[np.ndarray, int] | None] = [None, None]  # (array, address) of the last u and p
        self._set_sharing = lib.pool_set_sharing
        self._set_sharing.argtypes = [ctypes.c_int]

    def share(self, mode: str) -> None:
        """How a batch call with ``threads`` > 1 uses the workers (``batch_pool.c``; for every batch on this kernel):
        ``"measure"`` (the default) shares or steps alone, whichever has lately cost less; ``"always"`` shares every
        call (a machine whose cores nothing else needs); ``"never"`` steps alone."""
        if mode not in SHARING:
            raise ValueError(f"sharing mode must be one of {list(SHARING)}, got {mode!r}")
        self._set_sharing(SHARING[mode])

    def params(self, plant: VectorPlant) -> np.ndarray:
        """``plant``'s coefficient row (at least one entry, as the C side declares)."""
        p = np.array(leaves(plant.c), dtype=float)
        return p if len(p) else np.zeros(1)

    def pack(self, rows: np.ndarray) -> np.ndarray:
        """Coefficient rows ``(N, P)`` as ``rk4_batch`` reads them: per block of ``width`` members, the used columns × members."""
        rows = np.asarray(rows, dtype=float)
        n, w = len(rows), self.width
        members = np.arange(-(-n // w) * w)
        members = np.where(members < n, members, members - members % w)  # a short last block repeats its first member
        cols = rows[members][:, self._used] if len(self._used) else np.zeros((len(members), 1))
        return np.ascontiguousarray(cols.reshape(-1, w, cols.shape[1]).transpose(0, 2, 1))

    def _address(self, a: np.ndarray, slot: int) -> int:
        """``a.ctypes.data`` (~1 µs), remembered for the same array: the kernel keeps a reference, and NumPy
        will not move the data of an array that has other references (``ndarray.resize`` refuses)."""
        held = self._held[slot]
        if held is not None and held[0] is a:
            return held[1]
        address = a.ctypes.data
        self._held[slot] = (a, address)
        return address

    def rhs(self, t: float, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """dx/dt of one member (for tests; the simulators call ``rk4``)."""
        x, u, out = (np.ascontiguousarray(x, float), np.ascontiguousarray(u, float), np.empty(self.n_states))
        self._rhs(t, x.ctypes.data, u.ctypes.data, p.ctypes.data, out.ctypes.data)
        return out

    def rk4(self, t: float, h: float, n: int, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> None:
        """``n`` RK4 steps of ``h`` [s] from time ``t`` of one member: ``x`` (contiguous float64) in place."""
        self._rk4(t, h, n, ctypes.addressof(ctypes.c_char.from_buffer(x)), self._address(u, 0), self._address(p, 1))

    def rk4_batch(self, t: float, h: float, n: int, x: np.ndarray, u: np.ndarray, packed: np.ndarray,
                  out: np.ndarray | None = None) -> None:
        """The same for every row of ``x`` ``(N, n)`` with inputs ``u`` ``(N, m)`` and ``packed`` coefficients
        (``pack``), into ``out`` (default: ``x`` in place)."""
        out = x if out is None else out
        self.batch(len(x), t, h, n, x.ctypes.data, out.ctypes.data, u.ctypes.data, packed.ctypes.data)


def kernel_for(plant: object, shared: dict[int, float] | None = None) -> Kernel | None:
    """The compiled kernel of ``plant``'s structure, or None (disabled, not a ``VectorPlant``, untraceable, no compiler).

    ``shared`` specializes it on those coefficient values (``source``; a batch
    passes the values every member has). Each distinct set of shared values is
    its own C source: one more compile (~1 s on this class of machine, then cached on disk).
    A specialization that does not trace (a shared value the equations cannot
    fold, e.g. a division by a shared zero) falls back to the generic kernel.
    """
    if not _enabled or not isinstance(plant, VectorPlant):
        return None
    vector = _isa()[2] and _vector_trig
    try:
        try:
            code, n_params, used = source(plant, vector, shared)
        except Exception:
            if shared is None:
                raise
            shared = None
            code, n_params, used = source(plant, vector)
    except Exception as exc:  # equations outside plants.lanes (a NumPy call, a branch on a value): Python path
        why_not[plant.model] = f"equations not traceable: {type(exc).__name__}: {exc}"
        return None
    kernel = _loaded.get(code)
    if kernel is None:
        first = code
        try:
            try:
                lib = _compile(code, vector)
            except OSError:
                if not vector:
                    raise
                vector = False  # no libmvec (or no vector sin for this target): scalar libm in the block too
                code, n_params, used = source(plant, False, shared)
                lib = _compile(code, False)
        except OSError as exc:
            why_not[plant.model] = f"no compiled kernel: {exc}"
            return None
        kernel = Kernel(lib, len(plant.states), len(plant.inputs), max(1, n_params), used, _isa()[0], vector)
        _loaded[code] = _loaded[first] = kernel
    return kernel
