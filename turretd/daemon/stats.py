"""Distributions of loop timing: percentiles as the README and the bench report them."""

from __future__ import annotations

import numpy as np


def percentiles_us(values_ns) -> dict:
    """p50, p99, p99.9 and max of nanosecond samples, in µs."""
    a = np.asarray(values_ns, dtype=float)
    if a.size == 0:
        return {"p50": None, "p99": None, "p999": None, "max": None, "n": 0}
    q = np.percentile(a, [50, 99, 99.9]) / 1e3
    return {"p50": float(q[0]), "p99": float(q[1]), "p999": float(q[2]), "max": float(a.max() / 1e3),
            "n": int(a.size)}
