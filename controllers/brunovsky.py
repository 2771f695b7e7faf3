"""Brunovsky canonical form of a controllable pair (A, B) (seed 003 §3.3).

One job: find the controllability indices k_i and the feedback F_B and
isomorphisms T_B, G_B such that ``T_B⁻¹ (A + B F_B) T_B = A_B`` and
``T_B⁻¹ B G_B = B_B`` (block-diagonal integrator chains, eq. 3.5). The flat
output of chain i is ``f_i = q_i x`` (z = T_B⁻¹ x = [f_1, f_1', …, f_2, …]); each
q_i is normalized so that its largest-magnitude coefficient is 1, which for a
SISO plant in output/derivative coordinates gives f = y, T_B = I and the seed's
``F_B = [1/k, 2ρ/(k ωn)]``, ``G_B = 1/(k ωn²)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Brunovsky:
    """Brunovsky data: ``indices`` k_i (input order), F_B (m×n), T_B (n×n), G_B (m×m)."""

    indices: tuple[int, ...]
    F_B: np.ndarray
    T_B: np.ndarray
    G_B: np.ndarray

    @property
    def T_B_inv(self) -> np.ndarray:
        """T_B⁻¹: maps x to the chain coordinates z."""
        return np.linalg.inv(self.T_B)


def canonical_pair(indices: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(A_B, B_B) of eq. (3.5) for the given controllability indices."""
    n, m = sum(indices), len(indices)
    a, b = np.zeros((n, n)), np.zeros((n, m))
    start = 0
    for i, k in enumerate(indices):
        a[start : start + k - 1, start + 1 : start + k] = np.eye(k - 1)
        b[start + k - 1, i] = 1.0
        start += k
    return a, b


def controllability_indices(a: np.ndarray, b: np.ndarray, tol: float = 1e-10) -> tuple[int, ...]:
    """k_i by the Luenberger column search of [B, AB, A²B, …] (input order)."""
    n, m = b.shape
    if np.linalg.matrix_rank(b, tol) < m:
        raise ValueError("B must be injective (ker B = 0)")
    chosen: list[np.ndarray] = []
    counts = [0] * m
    active = [True] * m
    power = b.copy()
    for _ in range(n):
        for i in range(m):
            if not active[i]:
                continue
            trial = np.column_stack(chosen + [power[:, i]])
            if np.linalg.matrix_rank(trial, tol * max(1.0, np.abs(trial).max())) > len(chosen):
                chosen.append(power[:, i])
                counts[i] += 1
            else:
                active[i] = False
        power = a @ power
    if len(chosen) < n:
        raise ValueError("(A, B) is not controllable")
    return tuple(counts)


def brunovsky(a: np.ndarray, b: np.ndarray) -> Brunovsky:
    """Brunovsky form of the controllable pair (A, B); B (n×m) must be injective."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.asarray(b, dtype=float).reshape(a.shape[0], -1)
    indices = controllability_indices(a, b)
    cols = [np.linalg.matrix_power(a, j) @ b[:, i] for i, k in enumerate(indices) for j in range(k)]
    m_inv = np.linalg.inv(np.column_stack(cols))
    rows, alpha, gamma = [], [], []
    last = np.cumsum(indices) - 1
    for i, k in enumerate(indices):
        q = m_inv[last[i]]
        q = q / q[np.argmax(np.abs(q))]
        rows += [q @ np.linalg.matrix_power(a, j) for j in range(k)]
        alpha.append(q @ np.linalg.matrix_power(a, k))
        gamma.append(q @ np.linalg.matrix_power(a, k - 1) @ b)
    t_inv = np.array(rows)
    g_b = np.linalg.inv(np.array(gamma))
    return Brunovsky(indices, -g_b @ np.array(alpha), np.linalg.inv(t_inv), g_b)


def companion_realization(num: list[float], den: list[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of ``num(s)/den(s)`` (descending powers, strictly proper).

    State ``x = [z, z', …, z^(n−1)]`` with ``y = num(d/dt) z / c``, where c = num(0)
    (or the leading coefficient of num if num(0) = 0) and ``B = c e_n``: for a
    constant numerator this is x = [y, y', …], the seed's coordinates.
    """
    den = np.trim_zeros(np.asarray(den, dtype=float), "f")
    num = np.trim_zeros(np.asarray(num, dtype=float), "f")
    n = den.size - 1
    if num.size == 0:
        raise ValueError("numerator must not be zero")
    if n < 1 or num.size > n:
        raise ValueError("transfer function must be strictly proper with deg den >= 1")
    num, den = num / den[0], den / den[0]
    c = num[-1] if num[-1] != 0 else num[0]
    a = np.zeros((n, n))
    a[:-1, 1:] = np.eye(n - 1)
    a[-1] = -den[:0:-1]
    b = np.zeros((n, 1))
    b[-1, 0] = c
    cmat = np.zeros((1, n))
    cmat[0, : num.size] = num[::-1] / c
    return a, b, cmat
