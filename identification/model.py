"""Continuous-time transfer function with pure delay, and the seed's second-order form.

``TfModel`` is ``num(s)/den(s) · e^{−s delay_s}`` (descending powers of s,
``den`` monic). ``SecondOrder`` is seed 003's ``k ωn² / (s² + 2ρωn s + ωn²)``
(Table 6.3), convertible to and from ``(a1, a2, b)`` of ``b / (s² + a1 s + a2)``
(eqs. 6.16–6.21) with standard errors carried by the delta method.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TfModel:
    """``num(s)/den(s) e^{−s·delay_s}``; coefficients in descending powers of s, ``den[0] == 1``, delay [s]."""

    num: tuple[float, ...]
    den: tuple[float, ...]
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        num = tuple(float(c) for c in np.atleast_1d(self.num))
        den = tuple(float(c) for c in np.atleast_1d(self.den))
        if len(den) < 2 or den[0] == 0:
            raise ValueError(f"den needs at least two coefficients and a non-zero leading one, got {den}")
        if not num:
            raise ValueError("num needs at least one coefficient")
        if len(num) > len(den):
            raise ValueError(f"improper model: num has {len(num)} coefficients, den {len(den)}")
        if not all(np.isfinite(num + den)) or not np.isfinite(self.delay_s):
            raise ValueError("model coefficients and delay must be finite")
        if self.delay_s < 0:
            raise ValueError(f"delay_s must be >= 0 (a model cannot answer before its input), got {self.delay_s}")
        object.__setattr__(self, "num", tuple(c / den[0] for c in num))
        object.__setattr__(self, "den", tuple(c / den[0] for c in den))
        object.__setattr__(self, "delay_s", float(self.delay_s))

    def freq_response(self, freq_hz: np.ndarray | float) -> np.ndarray:
        """Complex response at ``freq_hz`` [Hz]."""
        s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
        return np.polyval(self.num, s) / np.polyval(self.den, s) * np.exp(-s * self.delay_s)

    @property
    def poles(self) -> np.ndarray:
        """Poles [rad/s] (roots of ``den``)."""
        return np.roots(self.den)

    def unstable_poles(self, horizon_s: float) -> tuple[complex, ...]:
        """Poles [rad/s] whose modes grow more than e-fold within ``horizon_s`` [s]: real part above ``1/horizon_s``.

        An integrator (a pole at 0) or an undamped mode is not unstable over a finite horizon, and neither is a
        fitted pole so near the imaginary axis that ``horizon_s`` cannot tell it from one (a fitted integrator lands
        on either side of 0).
        """
        if horizon_s <= 0:
            raise ValueError("horizon_s must be positive")
        return tuple(complex(p) for p in self.poles if p.real * horizon_s > 1.0)

    def settling_time_s(self, tolerance: float = 1e-3) -> float:
        """Time [s] for the slowest pole's transient to decay to ``tolerance`` of its start, plus the delay.

        Use it to choose how long to wait at each sine frequency before recording.
        """
        if not 0 < tolerance < 1:
            raise ValueError("tolerance must be in (0, 1)")
        slowest = float(np.min(-self.poles.real))
        if slowest <= 0:
            raise ValueError("model is not asymptotically stable: its transients never settle")
        return float(np.log(1 / tolerance) / slowest + self.delay_s)

    @property
    def dc_gain(self) -> float:
        """Static gain ``num(0)/den(0)`` (infinite for an integrator)."""
        return self.num[-1] / self.den[-1] if self.den[-1] != 0 else float("inf")


def pole_text(pole: complex) -> str:
    """A pole [rad/s] as ``+0.0403±16.1j`` (a complex pair) or ``+0.18`` (real)."""
    return f"{pole.real:+.3g}" + (f"±{abs(pole.imag):.3g}j" if pole.imag else "")


def unstable_text(poles: Sequence[complex], horizon_s: float) -> str:
    """``pole at +0.195 rad/s grows more than e-fold over the 613.4-s record``, for ``poles`` that
    ``TfModel.unstable_poles(horizon_s)`` gave: the least stable first, a complex pair named once."""
    shown = [pole_text(p) for p in sorted(poles, key=lambda p: -p.real) if p.imag >= 0]
    many = len(shown) > 1
    return f"{'poles' if many else 'pole'} at {', '.join(shown)} rad/s {'grow' if many else 'grows'} more than e-fold over the {horizon_s:.4g}-s record"


@dataclass(frozen=True)
class SecondOrder:
    """``k ωn² / (s² + 2ρωn s + ωn²)``: gain ``k``, natural frequency ``wn_rad_s``, damping ``rho``; ``*_std`` are standard errors (nan if unknown)."""

    k: float
    wn_rad_s: float
    rho: float
    k_std: float = float("nan")
    wn_std: float = float("nan")
    rho_std: float = float("nan")

    @classmethod
    def from_coefficients(cls, a1: float, a2: float, b: float, cov: np.ndarray | None = None) -> SecondOrder:
        """From ``b / (s² + a1 s + a2)``; ``cov`` is the 3×3 covariance of ``(a1, a2, b)``."""
        if a2 <= 0:
            raise ValueError(f"a2 = {a2} must be positive for a second-order (k, ωn, ρ) form")
        wn = np.sqrt(a2)
        values = (b / a2, wn, a1 / (2 * wn))
        if cov is None:
            return cls(*values)
        # rows: d(k, wn, rho) / d(a1, a2, b)
        jac = np.array([
            [0.0, -b / a2**2, 1.0 / a2],
            [0.0, 1.0 / (2 * wn), 0.0],
            [1.0 / (2 * wn), -a1 / (4 * a2 * wn), 0.0],
        ])
        std = np.sqrt(np.clip(np.diag(jac @ np.asarray(cov) @ jac.T), 0.0, None))
        return cls(*values, *std)

    def coefficients(self) -> tuple[float, float, float]:
        """``(a1, a2, b) = (2ρωn, ωn², k ωn²)``."""
        return 2 * self.rho * self.wn_rad_s, self.wn_rad_s**2, self.k * self.wn_rad_s**2

    def model(self, delay_s: float = 0.0) -> TfModel:
        """As a ``TfModel`` with optional delay [s]."""
        a1, a2, b = self.coefficients()
        return TfModel((b,), (1.0, a1, a2), delay_s)

    @property
    def resonance(self) -> tuple[float, float]:
        """Seed 003 (6.6): peak ``M_r = 1/(2ρ√(1−ρ²))`` (relative to ``k``) and ``ω_r = ωn√(1−2ρ²)`` [rad/s]; nan without a peak."""
        if self.rho >= 1 / np.sqrt(2):
            return float("nan"), float("nan")
        return 1 / (2 * self.rho * np.sqrt(1 - self.rho**2)), self.wn_rad_s * np.sqrt(1 - 2 * self.rho**2)


def resonance_estimate(freq_hz: np.ndarray, h: np.ndarray) -> SecondOrder:
    """Seed 003 §6.3 step 4: (k, ωn, ρ) from the magnitude peak via (6.6).

    ``k`` is ``|h|`` at the lowest frequency, ``M_r`` the peak ``|h|/k`` and
    ``ω_r`` its frequency. A quick initial estimate, not a fit; raises
    ``ValueError`` when the data show no resonance peak inside the band.
    """
    freq_hz, mag = np.asarray(freq_hz, dtype=float), np.abs(np.asarray(h))
    order = np.argsort(freq_hz)
    freq_hz, mag = freq_hz[order], mag[order]
    i = int(np.argmax(mag))
    k = mag[0]
    mr = mag[i] / k
    if i == 0 or i == len(mag) - 1 or mr <= 1:
        raise ValueError("no resonance peak inside the measured band")
    # invert M_r = 1/(2ρ√(1−ρ²)): ρ² = (1 − √(1 − 1/M_r²)) / 2
    rho = np.sqrt((1 - np.sqrt(1 - 1 / mr**2)) / 2)
    wn = 2 * np.pi * freq_hz[i] / np.sqrt(1 - 2 * rho**2)
    return SecondOrder(float(k), float(wn), float(rho))
