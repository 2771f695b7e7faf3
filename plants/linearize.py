"""Linearization about an operating point: numerical Jacobians, ranks, transfer functions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from plants.base import Plant, StateSpace
from rig.errors import SimulationError


def jacobians(plant: Plant, x0: np.ndarray, u0: np.ndarray, t: float = 0.0, rel_step: float = 1e-6) -> StateSpace:
    """``A = ∂f/∂x``, ``B = ∂f/∂u``, ``C = ∂h/∂x``, ``D = ∂h/∂u`` at ``(x0, u0)`` by central differences.

    The step for each variable is ``rel_step · max(1, |value|)`` (truncation error
    O(step²)).
    """
    x0 = np.asarray(x0, dtype=float)
    u0 = np.asarray(u0, dtype=float)
    p = plant.params

    def columns(fun, z0, other, first: bool) -> np.ndarray:
        cols = []
        for j in range(len(z0)):
            step = rel_step * max(1.0, abs(z0[j]))
            zp, zm = z0.copy(), z0.copy()
            zp[j] += step
            zm[j] -= step
            hi = fun(t, zp, other, p) if first else fun(t, other, zp, p)
            lo = fun(t, zm, other, p) if first else fun(t, other, zm, p)
            cols.append((np.asarray(hi) - np.asarray(lo)) / (2 * step))
        return np.array(cols).T.reshape(-1, len(z0))

    A = columns(plant.f, x0, u0, True)
    B = columns(plant.f, u0, x0, False)
    C = columns(plant.h, x0, u0, True)
    D = columns(plant.h, u0, x0, False)
    return StateSpace(A=A, B=B, C=C, D=D)


def linearize(plant: Plant, x0: np.ndarray | None = None, u0: np.ndarray | None = None) -> StateSpace:
    """Exact ``lti`` model when the plant has one there, else numerical Jacobians at the operating point."""
    xd, ud = plant.operating_point()
    x0 = xd if x0 is None else np.asarray(x0, dtype=float)
    u0 = ud if u0 is None else np.asarray(u0, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):  # a plant past floating point is refused below, in one line
        ss = plant.lti(u0)
        ss = ss if ss is not None else jacobians(plant, x0, u0)
    if not all(np.all(np.isfinite(m)) for m in (ss.A, ss.B, ss.C, ss.D)):  # LAPACK would refuse it later, in a traceback
        raise SimulationError(f"the {plant.model} plant's linearization at its operating point is not finite: its parameters "
                              "drive it past floating point")
    return ss


def _reachable_dimension(A: np.ndarray, B: np.ndarray, rel_tol: float = 1e-9) -> int:
    """Dimension of the Krylov space spanned by ``B, AB, …`` (orthonormal, one block at a time).

    Unlike the rank of ``[B, AB, …]`` this does not suffer from the powers of
    ``A`` spreading the column norms over many decades (fast actuator poles).
    """
    n = A.shape[0]
    scale = max(np.linalg.norm(A, 2), 1.0)
    basis = np.zeros((n, 0))
    block = B / max(np.linalg.norm(B, 2), 1e-300)
    for _ in range(n):
        block = block - basis @ (basis.T @ block)
        block = block - basis @ (basis.T @ block)  # re-orthogonalize
        u, s, _ = np.linalg.svd(block, full_matrices=False)
        new = u[:, s > rel_tol * max(1.0, s.max(initial=0.0))] if s.size and s.max() > rel_tol else np.zeros((n, 0))
        if new.shape[1] == 0:
            break
        basis = np.hstack([basis, new])
        block = A @ new / scale
    return basis.shape[1]


def ctrb_rank(ss: StateSpace) -> int:
    """Dimension of the controllable subspace (rank of the controllability matrix)."""
    return _reachable_dimension(ss.A, ss.B)


def obsv_rank(ss: StateSpace) -> int:
    """Dimension of the observable subspace (rank of the observability matrix, by duality)."""
    return _reachable_dimension(ss.A.T, ss.C.T)


@dataclass(frozen=True)
class TransferFunction:
    """``output/input = num(s)/den(s)``, coefficients in descending powers of s."""

    input: str
    output: str
    num: list[float]
    den: list[float]


def transfer_functions(plant: Plant, ss: StateSpace, tol: float = 1e-10) -> list[TransferFunction]:
    """Every input → output transfer function of ``ss`` (tiny coefficients zeroed, relative ``tol``)."""
    result = []
    for j, sig_in in enumerate(plant.inputs):
        num, den = signal.ss2tf(ss.A, ss.B, ss.C, ss.D, input=j)
        scale = max(1.0, float(np.max(np.abs(den))))
        den = np.where(np.abs(den) < tol * scale, 0.0, den)
        for i, sig_out in enumerate(plant.outputs):
            row = np.atleast_2d(num)[i]
            row = np.where(np.abs(row) < tol * scale, 0.0, row)
            result.append(TransferFunction(sig_in.name, sig_out.name, row.tolist(), den.tolist()))
    return result
