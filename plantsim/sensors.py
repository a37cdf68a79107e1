"""Sensor models: absolute encoder and MEMS rate gyro, sampled at the control rate.

Both are deterministic for a given ``numpy.random.Generator``.
"""

from __future__ import annotations

import math

import numpy as np

from turretd.config.schema import EncoderConfig, GyroConfig

_CHUNK = 4096


class _Normals:
    """Standard normal numbers drawn in chunks (plain floats are cheap to index)."""

    __slots__ = ("_rng", "_buf", "_k")

    def __init__(self, rng: np.random.Generator):
        self._rng = rng
        self._buf: list[float] = []
        self._k = 0

    def next(self) -> float:
        k = self._k
        if k >= len(self._buf):
            self._buf = self._rng.standard_normal(_CHUNK).tolist()
            k = 0
        self._k = k + 1
        return self._buf[k]


class Encoder:
    """Absolute multi-turn encoder on the load.

    A reading is the angle ``latency_s`` ago (extrapolated back with the current rate, exact
    for the short latencies of real encoders), plus white noise of ``noise_std_rad``,
    quantised to ``2π / 2**bits``; 0 bits is ideal.
    """

    __slots__ = ("lsb_rad", "latency_s", "noise_std_rad", "_normals")

    def __init__(self, cfg: EncoderConfig, rng: np.random.Generator):
        self.lsb_rad = 2.0 * math.pi / 2**cfg.resolution_bits if cfg.resolution_bits else 0.0
        self.latency_s = cfg.latency_s
        self.noise_std_rad = cfg.noise_std_rad
        self._normals = _Normals(rng)

    def read(self, position_rad: float, rate_rad_s: float) -> float:
        p = position_rad - rate_rad_s * self.latency_s
        if self.noise_std_rad:
            p += self.noise_std_rad * self._normals.next()
        lsb = self.lsb_rad
        if lsb:
            p = math.floor(p / lsb + 0.5) * lsb
        return p


class Gyro:
    """MEMS gyro: inertial rate + bias (with random walk) + white noise, first-order band limit.

    White noise of density ``nd`` [rad/s/√Hz] sampled every ``dt`` has standard deviation
    ``nd/√(2·dt)`` (its one-sided band is the Nyquist band ``1/(2·dt)``); the bias walks
    by ``rw·√dt`` per sample. The low-pass runs on the sum, at the sample rate.
    """

    __slots__ = ("_normals", "_noise_std", "_rw_std", "bias_rad_s", "_alpha", "_y", "_primed")

    def __init__(self, cfg: GyroConfig, sample_dt_s: float, rng: np.random.Generator):
        self._normals = _Normals(rng)
        self._noise_std = cfg.noise_density_rad_s_rthz / math.sqrt(2.0 * sample_dt_s)
        self._rw_std = cfg.bias_random_walk_rad_s_rts * math.sqrt(sample_dt_s)
        self.bias_rad_s = cfg.bias_rad_s
        self._alpha = (math.exp(-2.0 * math.pi * cfg.bandwidth_hz * sample_dt_s)
                       if cfg.bandwidth_hz else 0.0)
        self._y = 0.0
        self._primed = False

    def read(self, inertial_rate_rad_s: float) -> float:
        if self._rw_std:
            self.bias_rad_s += self._rw_std * self._normals.next()
        x = inertial_rate_rad_s + self.bias_rad_s
        if self._noise_std:
            x += self._noise_std * self._normals.next()
        if not self._primed:
            self._primed = True
            self._y = x
            return x
        a = self._alpha
        y = a * self._y + (1.0 - a) * x
        self._y = y
        return y
