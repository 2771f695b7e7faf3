"""PID gains of the gimbal's attitude hold (seed 002 ch. 4): σ-stability design of one axis.

``design_axis`` gives ``controllers.attitude_hold.AttitudeHold`` its gains per axis from the axis's inertia, its
actuator model and the loop's delay; the rig files' ``[experiment.hold]`` gains come from it. Kept apart from the
runtime block: the design needs SciPy's optimizers, the loop does not (a run that holds attitude starts without them).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from controllers.quasipolynomial import QuasiPolynomial, rightmost_roots
from controllers.sigma_stability import DelayedPDPlant, algorithm1_sigma_max, check_gains, chebyshev_centre, sigma_region


@dataclass(frozen=True)
class AxisDesign:
    """One axis's PID gains and the decay rates [1/s] behind them (see ``design_axis``)."""

    kp: float  # N·m/rad
    ki: float  # N·m/(rad·s)
    kd: float  # N·m·s/rad
    sigma_max: float  # best decay rate any PD reaches on the model (Algorithm 1)
    sigma: float  # level whose σ-stable region's Chebyshev centre gave kp, kd
    pd_decay_rate: float  # −Re(rightmost root) with kp, kd alone
    decay_rate: float  # −Re(rightmost root) with the integral


def _pid_characteristic(num, den, delay_s: float, kp: float, kd: float, ki: float) -> QuasiPolynomial:
    """``s³ D(s) + (kd s² + kp s + ki) N(s) e^{−τ s}`` (PID on ``N/(s² D)``)."""
    return QuasiPolynomial(tuple(np.polymul([1.0, 0.0, 0.0, 0.0], den)), tuple(np.polymul([kd, kp, ki], num)), delay_s)


def design_axis(inertia_kgm2: float, actuator_num: Sequence[float], actuator_den: Sequence[float], delay_s: float,
                *, fraction: float = 0.7) -> AxisDesign:
    """PID gains for ``J φ'' = A(s) e^{−τ s} u`` (``A = num/den``: torque demand → torque, ``A(0) = 1``).

    ``delay_s`` lumps every delay of the loop. PD: the Chebyshev centre
    (seed 002 Prop. 4.10 / Algorithm 2) of the σ-stable region of
    ``A(s)/s²`` at σ = ``fraction``·σ_max (Algorithm 1), which keeps the gains
    away from the region's edges (non-fragile against the estimated inertias);
    integral: the ki maximizing the decay rate of the PID loop (bounded search
    over (0, 3 kp], rightmost roots by ``controllers.quasipolynomial``). Gains
    are scaled by ``inertia_kgm2`` [kg·m²] to torque units.
    """
    plant = DelayedPDPlant(tuple(actuator_num), tuple(actuator_den), delay_s)
    sigma_max = algorithm1_sigma_max(plant).sigma_max
    sigma = fraction * sigma_max
    centre = chebyshev_centre(sigma_region(plant, sigma).boundary)
    if centre is None:
        raise ValueError(f"no σ-stable region at σ = {sigma:.4g} 1/s")
    kp, kd = (float(k) for k in centre.k)

    def abscissa(ki: float) -> float:
        return float(rightmost_roots(_pid_characteristic(plant.num, plant.den, delay_s, kp, kd, ki), count=1)[0].real)

    best = minimize_scalar(abscissa, bounds=(1e-6 * kp, 3.0 * kp), method="bounded", options={"xatol": 1e-3 * kp})
    j = inertia_kgm2
    return AxisDesign(j * kp, j * float(best.x), j * kd, sigma_max, sigma, check_gains(plant, kp, kd).decay_rate,
                      -float(best.fun))
