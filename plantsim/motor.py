"""Exact zero-order-hold discretisation of the motor model (:mod:`turretd.control.motor_model`)."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


def discretize(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: (Ad, Bd) with x+ = Ad·x + Bd·u."""
    n, m = a.shape[0], b.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a
    big[:n, n:] = b
    e = expm(big * dt)
    return e[:n, :n], e[:n, n:]
