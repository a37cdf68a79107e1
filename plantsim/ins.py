"""The ship's attitude sensor (INS / motion reference unit), as the plant ticks it.

The grade model (:class:`~turretd.config.schema.InsConfig`; an assumption of the simplest
kind, not a model of any one unit's filter):

* rate: one sample every ``round(1 / (rate_hz · period_s))`` plant ticks (at least every
  tick), on the ticks whose count is a multiple of it;
* latency: a sample sent at tick time ``t`` reports the true attitude at
  ``captured_s = t − latency_s``, linearly interpolated between the two ticks around it
  (the yaw along the shorter way round). No sample is sent before the tick history reaches
  back that far, so every sample keeps this contract;
* bias: constant for the run, drawn once at construction from zero-mean normals of RMS
  ``roll_pitch_bias_rad`` (roll, then pitch) and ``heading_bias_rad`` (heading) — the
  residual mounting and alignment error that no averaging removes;
* noise: white, independent per sample and per angle, of RMS ``roll_pitch_noise_rad`` and
  ``heading_noise_rad``;
* quantisation to ``resolution_rad`` (nearest step) after bias and noise; the heading is
  wrapped to [0, 2π) before and after it;
* rates: the true Euler rates dφ/dt, dθ/dt, dψ/dt at the capture time (the slopes of the
  tick segment there) plus white noise of ``rate_noise_rad_s`` each — an INS measures them
  with its own gyros, far finer than the difference of two quantised angles (an MRU's
  angular-rate output; the value is an assumption of that class).

Deterministic for a given generator: the three biases are its first draws, the noise
follows in the order roll, pitch, heading of each sample.

:func:`ins_sentence` puts a sample on a serial line as NMEA 0183 instead (``$PASHR``).
:func:`ins_frames` puts a sample on the bus as NMEA 2000 (:mod:`drivers.protocol.nmea2000`):
the yaw rate in PGN 127251, the roll and pitch rates in our proprietary PGN 65440, the
angles in PGN 127257 — here, since it joins the model to the codec. The frames carry no capture time: the
daemon takes its receive time less the configured ``latency_s`` as the capture time.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np

from drivers.protocol import nmea0183, nmea2000
from turretd.config.schema import InsConfig

from .sensors import _Normals

TWO_PI = 2.0 * math.pi
_EPS_S = 1e-9     # times closer than this are the same tick


class InsSample(NamedTuple):
    roll_rad: float
    pitch_rad: float
    yaw_rad: float                      # true heading in [0, 2π)
    captured_s: float                   # sent_s − latency_s
    sent_s: float
    sid: int                            # 0..252, +1 a sample
    yaw_rate_rad_s: float | None = None  # dψ/dt at captured_s; None: not sent
    roll_rate_rad_s: float | None = None   # dφ/dt at captured_s
    pitch_rate_rad_s: float | None = None  # dθ/dt at captured_s


def wrap_2pi(a: float) -> float:
    """``a`` in [0, 2π)."""
    a = a % TWO_PI
    return 0.0 if a >= TWO_PI else a


def wrap_pi(a: float) -> float:
    """``a`` in [−π, π)."""
    return (a + math.pi) % TWO_PI - math.pi


class SimulatedIns:
    """The INS of a turret's ship: :meth:`update` once a plant tick with the true attitude."""

    __slots__ = ("_cfg", "_hist", "_normals", "_sid", "_tick", "bias_rad", "every_ticks", "latency_s")

    def __init__(self, cfg: InsConfig, period_s: float, rng: np.random.Generator):
        if period_s <= 0:
            raise ValueError(f"period_s: {period_s!r} must be positive")
        self._cfg = cfg
        self.every_ticks = max(1, round(1.0 / (cfg.rate_hz * period_s)))
        self.latency_s = cfg.latency_s
        b = rng.standard_normal(3)
        self.bias_rad = (cfg.roll_pitch_bias_rad * float(b[0]), cfg.roll_pitch_bias_rad * float(b[1]),
                         cfg.heading_bias_rad * float(b[2]))   # roll, pitch, heading
        self._normals = _Normals(rng)
        self._hist: deque[tuple[float, float, float, float]] = deque(
            maxlen=math.ceil(cfg.latency_s / period_s) + 3)
        self._tick = 0
        self._sid = 0

    def update(self, t_s: float, roll_rad: float, pitch_rad: float, yaw_rad: float) -> InsSample | None:
        """The true deck attitude at this tick; the sample sent at this tick, if one is due."""
        self._hist.append((t_s, roll_rad, pitch_rad, yaw_rad))
        tick, self._tick = self._tick, self._tick + 1
        if tick % self.every_ticks:
            return None
        captured = t_s - self.latency_s
        truth = self._truth_at(captured)
        if truth is None:
            return None
        roll, pitch, yaw, rates = truth
        cfg, n = self._cfg, self._normals
        roll += self.bias_rad[0]
        pitch += self.bias_rad[1]
        yaw += self.bias_rad[2]
        if cfg.roll_pitch_noise_rad:
            roll += cfg.roll_pitch_noise_rad * n.next()
            pitch += cfg.roll_pitch_noise_rad * n.next()
        if cfg.heading_noise_rad:
            yaw += cfg.heading_noise_rad * n.next()
        res = cfg.resolution_rad
        yaw = wrap_2pi(yaw)
        if res:
            roll, pitch = _quantise(roll, res), _quantise(pitch, res)
            yaw = wrap_2pi(_quantise(yaw, res))
        if cfg.rate_noise_rad_s:
            rates = tuple(r + cfg.rate_noise_rad_s * n.next() for r in rates)
        sid, self._sid = self._sid, (self._sid + 1) % (nmea2000.SID_MAX + 1)
        return InsSample(roll, pitch, yaw, captured, t_s, sid, rates[2], rates[0], rates[1])

    def _truth_at(self, t: float) -> tuple[float, float, float, tuple[float, float, float]] | None:
        """Roll, pitch, yaw and their rates at ``t`` from the tick history; None before it."""
        h = self._hist
        if t < h[0][0] - _EPS_S:
            return None
        i = len(h) - 1
        while h[i][0] > t + _EPS_S:
            i -= 1
        if len(h) == 1:
            _, r, p, y = h[0]
            return r, p, y, (0.0, 0.0, 0.0)
        j = i if i == len(h) - 1 else i + 1     # the segment (j-1, j) holds t
        t0, r0, p0, y0 = h[j - 1]
        t1, r1, p1, y1 = h[j]
        dy = wrap_pi(y1 - y0)
        dt = t1 - t0
        f = (t - t0) / dt if dt > 0 else 1.0
        rates = ((r1 - r0) / dt, (p1 - p0) / dt, dy / dt) if dt > 0 else (0.0, 0.0, 0.0)
        return r0 + f * (r1 - r0), p0 + f * (p1 - p0), y0 + f * dy, rates


def _quantise(x: float, step: float) -> float:
    return math.floor(x / step + 0.5) * step


def ins_sentence(sample: InsSample, cfg: InsConfig) -> bytes:
    """A sample as NMEA 0183 (:mod:`drivers.protocol.nmea0183`): one ``$PASHR`` line, its time
    the capture time of day, its accuracies the grade's noise; no rates (the sentence has
    none), no heave (the ship model has none: 0)."""
    return nmea0183.pashr(sample.captured_s, sample.roll_rad, sample.pitch_rad, sample.yaw_rad, 0.0,
                          cfg.roll_pitch_noise_rad, cfg.heading_noise_rad)


def ins_frames(sample: InsSample, source: int = nmea2000.DEFAULT_SOURCE) -> list[tuple[int, bytes]]:
    """A sample as NMEA 2000 frames, one SID for all: PGN 127251 Rate of Turn if the sample
    has a yaw rate, our PGN 65440 Attitude Rates if it has a roll or pitch rate (one that
    does not fit the field's ±0.327 rad/s goes as "not available"), then PGN 127257 Attitude
    (the yaw signed, in [−π, π), as the field is). The attitude goes last: a receiver that
    assembles a sample when its attitude arrives has the rates of that SID by then."""
    frames = []
    if sample.yaw_rate_rad_s is not None:
        frames.append(nmea2000.encode_rate_of_turn(sample.sid, sample.yaw_rate_rad_s, source=source))
    roll_rate, pitch_rate = (r if r is not None and nmea2000.fits_attitude_rate(r) else None
                             for r in (sample.roll_rate_rad_s, sample.pitch_rate_rad_s))
    if sample.roll_rate_rad_s is not None or sample.pitch_rate_rad_s is not None:
        frames.append(nmea2000.encode_attitude_rates(sample.sid, roll_rate, pitch_rate, source=source))
    frames.append(nmea2000.encode_attitude(sample.sid, sample.roll_rad, sample.pitch_rad,
                                           wrap_pi(sample.yaw_rad), source=source))
    return frames
