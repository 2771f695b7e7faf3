"""Roots of retarded quasi-polynomials ``Δ(s) = P(s) + Q(s) e^{−τ s}``.

One job: locate the rightmost characteristic roots of a single-delay
quasi-polynomial without using any closed-form design result, so that design
formulas (e.g. seed 002 Prop. 4.7) can be checked against it. Two independent
tools are provided:

* ``rightmost_roots`` — Chebyshev collocation of the infinitesimal generator of
  the equivalent delay differential equation (spectral discretization), whose
  eigenvalues approximate the rightmost roots, each then polished by Newton's
  method on Δ itself;
* ``count_roots_right_of`` — the argument principle along the vertical line
  ``Re s = c`` (number of roots with ``Re s > c``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_LINE_POINTS = 2e6  # frequency points of one root count along a vertical line (32 MB of complex values)


@dataclass(frozen=True)
class QuasiPolynomial:
    """``Δ(s) = P(s) + Q(s) e^{−τ s}``; ``p``, ``q`` in descending powers of s, ``tau`` in s.

    Retarded type is required: ``deg Q < deg P``.
    """

    p: tuple[float, ...]
    q: tuple[float, ...]
    tau: float

    def __post_init__(self) -> None:
        p = np.trim_zeros(np.asarray(self.p, dtype=float), "f")
        q = np.trim_zeros(np.asarray(self.q, dtype=float), "f")
        if p.size < 2:
            raise ValueError("P must have degree >= 1")
        if q.size >= p.size:
            raise ValueError("not retarded: deg Q must be < deg P")
        if self.tau < 0:
            raise ValueError("delay tau must be >= 0")
        object.__setattr__(self, "p", tuple(p))
        object.__setattr__(self, "q", tuple(q) if q.size else (0.0,))

    @property
    def degree(self) -> int:
        """Degree of the principal polynomial P."""
        return len(self.p) - 1

    def __call__(self, s: complex | np.ndarray) -> complex | np.ndarray:
        """Δ(s)."""
        return np.polyval(self.p, s) + np.polyval(self.q, s) * np.exp(-self.tau * s)

    def derivative(self, s: complex | np.ndarray) -> complex | np.ndarray:
        """dΔ/ds at s."""
        q = np.asarray(self.q)
        dq = np.polyder(q) if q.size > 1 else np.zeros(1)
        return np.polyval(np.polyder(self.p), s) + (np.polyval(dq, s) - self.tau * np.polyval(q, s)) * np.exp(
            -self.tau * s
        )


def _cheb(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev points x_j = cos(jπ/n) on [−1, 1] and the differentiation matrix."""
    x = np.cos(np.pi * np.arange(n + 1) / n)
    c = np.ones(n + 1)
    c[0] = c[-1] = 2.0
    c *= (-1.0) ** np.arange(n + 1)
    dx = x[:, None] - x[None, :]
    d = np.outer(c, 1.0 / c) / (dx + np.eye(n + 1))
    d -= np.diag(d.sum(axis=1))
    return x, d


def generator_matrix(qp: QuasiPolynomial, nodes: int = 24) -> np.ndarray:
    """Spectral discretization (``nodes`` Chebyshev intervals) of the DDE generator.

    The DDE is ``X' = A0 X(t) + A1 X(t − τ)`` with ``X = [y, y', …, y^(n−1)]``, A0
    the companion matrix of P (made monic) and A1 = −e_n q̃ᵀ; its characteristic
    function is Δ(s)/p_0. Returns the n(nodes+1) square matrix whose eigenvalues
    approximate the characteristic roots (rightmost ones first to converge).
    """
    p = np.asarray(qp.p) / qp.p[0]
    q = np.asarray(qp.q) / qp.p[0]
    n = qp.degree
    a0 = np.zeros((n, n))
    a0[:-1, 1:] = np.eye(n - 1)
    a0[-1, :] = -p[:0:-1]
    a1 = np.zeros((n, n))
    qa = np.zeros(n)
    qa[: q.size] = q[::-1]
    a1[-1, :] = -qa
    if qp.tau == 0.0:
        return a0 + a1
    _, d = _cheb(nodes)
    d = d * (2.0 / qp.tau)  # θ = τ (x − 1)/2 maps x ∈ [−1, 1] to θ ∈ [−τ, 0]
    m = np.kron(d, np.eye(n))
    m[:n, :] = 0.0
    m[:n, :n] = a0
    m[:n, -n:] = a1
    return m


def _newton(qp: QuasiPolynomial, s0: complex, iterations: int = 60) -> complex:
    """Newton polish of a root estimate; returns the best iterate found."""
    s, best, best_res = s0, s0, abs(qp(s0))
    for _ in range(iterations):
        ds = qp.derivative(s)
        if ds == 0:
            break
        step = qp(s) / ds
        s = s - step
        res = abs(qp(s))
        if res < best_res:
            best, best_res = s, res
        if res == 0 or abs(step) < 1e-15 * (1 + abs(s)) or abs(s - best) > 1e3 * (1 + abs(s0)):
            break
    return complex(best)


def rightmost_roots(qp: QuasiPolynomial, *, count: int = 6, nodes: int = 24) -> np.ndarray:
    """The ``count`` rightmost characteristic roots, sorted by decreasing real part [1/s]."""
    eig = np.linalg.eigvals(generator_matrix(qp, nodes))
    eig = eig[np.argsort(-eig.real)][: 2 * count + 2]
    polished = np.array([_newton(qp, complex(z)) for z in eig])
    # keep one of each conjugate pair / duplicates, then sort by real part
    polished = polished[np.argsort(-polished.real)]
    unique: list[complex] = []
    for z in polished:
        if all(abs(z - u) > 1e-7 * (1 + abs(z)) for u in unique):
            unique.append(z)
    return np.array(unique[:count])


def count_roots_right_of(qp: QuasiPolynomial, c: float) -> int:
    """Number of roots with ``Re s > c`` by the argument principle on ``Re s = c``.

    Along ``s = c + jω``, ω: −∞ → ∞, the phase of Δ increases by π(n − 2Z) where Z
    is the count sought. Beyond |ω| = W the principal term dominates (|rest| <
    |lead|/2) so the tail adds no winding besides that of the leading term.
    The ω grid is refined until consecutive phase steps are below 0.2 rad, so
    roots close to the line are resolved. Raises ValueError if a root lies
    (numerically) on the line.
    """
    p = np.asarray(qp.p)
    q = np.asarray(qp.q)
    n = qp.degree
    # |Δ(s) − lead(s)| < |lead(s)|/2 for |s| ≥ W: each of the m lower-order terms below 1/(2m) of it
    lower = np.zeros(n)
    lower[n - p.size + 1 :] += np.abs(p[1:])[: n] if p.size > 1 else 0.0
    lower[n - q.size :] += np.abs(q) * np.exp(-qp.tau * c)
    powers = np.arange(n - 1, -1, -1)  # lower[i] multiplies |s|^powers[i]
    m = max(1, np.count_nonzero(lower))
    radius = (2.0 * m * lower / abs(p[0])) ** (1.0 / (n - powers))
    w_max = 2.0 * max(1.0, abs(c), float(radius.max()))
    points = max(2000.0, 20.0 * w_max * qp.tau)  # the delay's phase turns once per 2π/τ rad/s: 20 points a turn
    if not points <= MAX_LINE_POINTS:  # (a 1e9-s delay asked for 298 GiB)
        raise ValueError(f"the root count along Re s = {c:g} needs {points:.3g} points (|s| up to {w_max:.3g} rad/s with a "
                         f"{qp.tau:g}-s delay); at most {MAX_LINE_POINTS:.0e}")
    omega = np.linspace(0.0, w_max, int(points))
    values = qp(c + 1j * omega)
    for _ in range(60):  # refine until consecutive phase steps are small
        with np.errstate(divide="ignore", invalid="ignore"):  # a value of 0 is a root on the line: refused below
            step = np.angle(values[1:] / values[:-1])
        coarse = np.nonzero(np.abs(step) > 0.2)[0]
        if coarse.size == 0:
            break
        mid = 0.5 * (omega[coarse] + omega[coarse + 1])
        omega = np.insert(omega, coarse + 1, mid)
        values = np.insert(values, coarse + 1, qp(c + 1j * mid))
    else:
        raise ValueError(f"a root lies (numerically) on Re s = {c}")
    s = c + 1j * omega
    scale = np.abs(np.polyval(p, s)) + np.abs(np.polyval(q, s) * np.exp(-qp.tau * s))
    if np.any(np.abs(values) <= 1e-12 * scale):  # no division: at a root on a grid point both sides are 0
        raise ValueError(f"a root lies on Re s = {c}")
    lead = p[0] * (c + 1j * w_max) ** n
    # phase still to come on [W, ∞): the leading term turns to n·π/2 and the ratio to 0
    ratio_phase = np.angle(values[-1] / lead)
    tail = n * (np.pi / 2 - np.angle(c + 1j * w_max)) - ratio_phase
    half = step.sum() + tail
    z = (n - 2.0 * half / np.pi) / 2.0
    return int(round(z))
