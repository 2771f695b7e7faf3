"""Luenberger state observer for second-order models switched by the input (seed 003's range models).

One job: estimate x = [θ, θ'] of ``θ'' + a1 θ' + a2 θ = b u`` from the measured
angle θ [rad] and the applied input u, with the model of the range that u falls
in. The gain places the observer poles at ``s² + 2ζω s + ω²`` for every range
(``second_order_gain``), so switching ranges never changes the error dynamics'
speed. Predictor form, exact zero-order hold of (u, θ) over each step:
``x̂ ← e^{(A−LC)dt} x̂ + ∫ e^{(A−LC)s} ds [B L] (u, θ)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from controllers.lti import ZohLTI


def second_order_gain(a1: float, a2: float, omega: float, zeta: float) -> np.ndarray:
    """L = (l1, l2) with det(sI − (A − L C)) = s² + 2ζω s + ω² for A = [[0, 1], [−a2, −a1]], C = [1, 0]."""
    l1 = 2.0 * zeta * omega - a1
    return np.array([l1, omega**2 - a2 - a1 * l1])


class SwitchedObserver:
    """Observer over models ``(a1, a2, b)``; ``select(u, theta)`` gives the model index at input u and elevation θ.

    ``omega`` [rad/s] and ``zeta`` [1] set the observer poles. ``x`` holds the
    estimate for the current cycle; ``update(u, theta, dt)`` absorbs this cycle's
    measurement and applied input and predicts the next cycle's.
    """

    def __init__(self, models: Sequence[tuple[float, float, float]], select: Callable[[float, float], int], *,
                 omega: float, zeta: float) -> None:
        self.select = select
        self._blocks = []
        for a1, a2, b in models:
            gain = second_order_gain(a1, a2, omega, zeta)
            a = np.array([[0.0, 1.0], [-a2, -a1]]) - np.outer(gain, [1.0, 0.0])
            self._blocks.append(ZohLTI(a, np.column_stack([[0.0, b], gain]), np.eye(2)))
        self.x = np.zeros(2)
        self._input = np.zeros(2)

    def reset(self, x0: Sequence[float]) -> None:
        """Estimate back to ``x0`` = (θ [rad], θ' [rad/s])."""
        self.x[:] = x0

    def update(self, u: float, theta: float, dt: float) -> np.ndarray:
        """Absorb input ``u`` and measurement ``theta`` [rad] of this cycle; the estimate dt [s] later."""
        block = self._blocks[self.select(u, theta)]
        block.x[:] = self.x
        self._input[0], self._input[1] = u, theta
        block.step(self._input, dt)
        self.x[:] = block.x
        return self.x
