"""First-order filter in the feedback path (paper eq. 24).

    f(z⁻¹) = (1 − α) / (1 − α·z⁻¹),   0 ≤ α < 1

i.e. ``y(n) = α·y(n−1) + (1 − α)·x(n)``. α = 0 passes the signal through. The paper
leaves its place open; here it filters the measured position before the error is formed.
The first sample initialises the state, so a loop at rest starts without a transient.
"""

from __future__ import annotations


class FeedbackFilter:
    __slots__ = ("alpha", "_y", "_primed")

    def __init__(self, alpha: float):
        if not 0.0 <= alpha < 1.0:
            raise ValueError(f"feedback filter alpha must be in [0, 1), got {alpha}")
        self.alpha = float(alpha)
        self.reset()

    def reset(self) -> None:
        self._y = 0.0
        self._primed = False

    def update(self, x: float) -> float:
        if not self._primed:
            self._primed = True
            self._y = x
            return x
        y = self.alpha * self._y + (1.0 - self.alpha) * x
        self._y = y
        return y
