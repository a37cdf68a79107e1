"""Offline line-of-sight runs: the turret on a rolling deck, in simulated time, no bus.

The loop is the daemon's shape: read the encoders, gyros and (at its rate) the INS →
update → write the currents → advance the physics one period. The controller sees only
device readings (the INS sample as it would arrive: its capture time is the reading's
time less the configured latency); the simulator's truth (``TurretPlant.los()``,
``attitude``) is only recorded, to measure.

Modes: ``joint`` (today's behaviour: the axes hold their joint angles on the encoders),
``stabilise`` (from ``engage_s`` on, hold the LOS the estimate has at that moment) and
``point`` (from ``engage_s`` on, slew both joints to the joint angles of an earth bearing and
elevation at the deck's attitude — the axes' time-optimal reference generators — then hold
that earth direction with the LOS loop, as the daemon's point mode does). The LOS error is
the angle between the true LOS and the LOS commanded, in truth: for ``stabilise`` (and
``joint``, for the baseline) the true LOS at ``engage_s``; for ``point`` the commanded earth
direction itself (so the INS's absolute error counts).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass

import msgspec
import numpy as np

from drivers.protocol import DriveMode
from plantsim.ins import SimulatedIns
from plantsim.turret import TurretPlant

from ..config.schema import InsConfig, TurretConfig
from ..control.build import build_axis_controller, deck_filter_bandwidths, reference_generator
from ..control.build import build_los_loop as _build_los_loop
from ..control.frames import angle_between, bearing_elevation, direction, joint_angles

MODES = ("joint", "stabilise", "point")
POINT_ARRIVED_RAD = 0.02   # the slew hands over to the LOS loop within this of its joints (as the daemon)
CSV_COLUMNS = ("t_s", "roll_rad", "pitch_rad", "yaw_rad", "az_rad", "el_rad", "los_bearing_rad",
               "los_elevation_rad", "cmd_bearing_rad", "cmd_elevation_rad")


@dataclass(frozen=True)
class LosSpec:
    mode: str = "stabilise"
    duration_s: float = 60.0
    azimuth_rad: float = math.radians(45.0)     # the joints at the start
    elevation_rad: float = math.radians(10.0)
    engage_s: float = 0.0                       # the mode starts here (joint before)
    measure_from_s: float = 5.0                 # the error statistics start here
    warmup_s: float = 20.0                      # joint mode before t = 0: the estimate settles
                                                # (gyro biases), as it does in a daemon running
                                                # before the operator asks for stabilisation
    feedforward: bool = True
    bearing_rad: float = 0.0                    # point: the earth direction
    pointed_elevation_rad: float = 0.0
    ins_protocol: str = "nmea2000"              # nmea0183: each sample through a $PASHR line and
                                                # back (drivers.protocol.nmea0183): no rates

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.ins_protocol not in ("nmea2000", "nmea0183"):
            raise ValueError(f"ins_protocol must be nmea2000 or nmea0183, got {self.ins_protocol!r}")
        if not 0 <= self.engage_s <= self.measure_from_s < self.duration_s:
            raise ValueError(f"need 0 <= engage_s ({self.engage_s}) <= measure_from_s "
                             f"({self.measure_from_s}) < duration_s ({self.duration_s})")


def time_optimal_s(distance: float, rate_max: float, accel_max: float) -> float:
    """The shortest rest-to-rest move of ``distance`` under a rate and an acceleration limit."""
    if distance * accel_max > rate_max * rate_max:
        return distance / rate_max + rate_max / accel_max
    return 2.0 * math.sqrt(distance / accel_max)


def build_los_loop(cfg: TurretConfig, az_ctl, el_ctl, feedforward: bool = True):
    """The LOS loop of ``cfg`` on these controllers' rate loops (:func:`turretd.control.build.build_los_loop`)."""
    return _build_los_loop(cfg, cfg.axes["az"], cfg.axes["el"], (az_ctl.rate_loop, el_ctl.rate_loop),
                           cfg.period_s, feedforward)


def gyro_floor_rad(cfg: TurretConfig, elevation_rad: float) -> float:
    """The LOS estimate's error from white gyro noise alone: ``N/(2√k)`` per axis (N the
    one-sided noise density, k the crossover), the azimuth's scaled by cos e (docs/frames.md)."""
    k = cfg.los.crossover_rad_s
    n_el = cfg.axes["el"].gyro.noise_density_rad_s_rthz
    n_az = cfg.axes["az"].gyro.noise_density_rad_s_rthz * math.cos(elevation_rad)
    return math.hypot(n_el, n_az) / (2.0 * math.sqrt(k))


def _ins_angle_sigma(ins: InsConfig) -> float:
    """One INS angle's white error per sample: its noise and its quantisation's ``q/√12``."""
    return math.hypot(ins.roll_pitch_noise_rad, ins.resolution_rad / math.sqrt(12.0))


def ins_floor_rad(cfg: TurretConfig) -> float:
    """The LOS estimate's error from the INS, through the slow path in use (docs/frames.md).
    ``los.slow_path = "ins"``: its white noise and quantisation (per sample σ at interval T)
    through the low-pass, ``σ·√(k·T/2)`` per axis, two axes. ``"deck_now"``: the deck filter's
    own error (:func:`deck_floor_rad`), which lies below the crossover and passes whole."""
    if cfg.los.slow_path == "deck_now":
        return deck_floor_rad(cfg)
    ins = cfg.ins or InsConfig()
    return math.sqrt(2.0) * _ins_angle_sigma(ins) * math.sqrt(cfg.los.crossover_rad_s / ins.rate_hz / 2.0)


def deck_floor_rad(cfg: TurretConfig, pull_hz: float | None = None) -> float:
    """The deck filter's attitude error with the INS's own rates, two axes: per angle the
    first-order blend of the angles (σ a sample) and the rates (σ_r a sample, integrated over
    the interval T), pulled by ``g = 1 − exp(−2π·pull·T)`` a sample:
    ``√(σ²·g/2 + (σ_r·T)²/(2g))`` (``pull_hz``: None, the configured one)."""
    ins = cfg.ins or InsConfig()
    t = 1.0 / ins.rate_hz
    if pull_hz is None:
        pull_hz = deck_filter_bandwidths(cfg)[1]
    g = 1.0 - math.exp(-2.0 * math.pi * pull_hz * t)
    sigma, drift = _ins_angle_sigma(ins), ins.rate_noise_rad_s * t
    return math.sqrt(2.0) * math.sqrt(sigma * sigma * g / 2.0 + drift * drift / (2.0 * g))


def deck_best_pull_hz(cfg: TurretConfig) -> float:
    """The pull at which :func:`deck_floor_rad` is least: ``g = σ_r·T/σ`` a sample (about
    ``σ_r/σ`` rad/s)."""
    ins = cfg.ins or InsConfig()
    t = 1.0 / ins.rate_hz
    g = min(ins.rate_noise_rad_s * t / _ins_angle_sigma(ins), 0.5)
    return -math.log1p(-g) / (2.0 * math.pi * t)


def estimate_bound(cfg: TurretConfig, elevation_rad: float) -> tuple[float, float | None]:
    """(the smallest LOS-estimate error the sensors allow through this slow path's structure
    [rad], the crossover that reaches it [rad/s]).

    ``los.slow_path = "ins"``: the gyro floor falls as A/√k, the INS floor rises as B·√k;
    their root-sum-square is least, √(2AB), at k = A/B. For white gyro noise against white
    attitude noise this first-order filter is the steady-state Kalman filter of those two
    signals (docs/frames.md), so no tuning of it does better.

    ``"deck_now"``: the gyro floor falls with k and the deck filter's does not rise with it
    (it lies below the crossover), so the bound is the deck filter's at its best pull, reached
    as k grows without end (None)."""
    if cfg.los.slow_path == "deck_now":
        return deck_floor_rad(cfg, deck_best_pull_hz(cfg)), None
    k = cfg.los.crossover_rad_s
    a = gyro_floor_rad(cfg, elevation_rad) * math.sqrt(k)
    b = ins_floor_rad(cfg) / math.sqrt(k)
    return math.sqrt(2.0 * a * b), a / b


def run_los(cfg: TurretConfig, spec: LosSpec, csv_path: str | None = None) -> dict:
    """One run; deterministic for ``cfg.seed``. Needs axes ``az`` and ``el`` (cascade)."""
    for name in ("az", "el"):
        if name not in cfg.axes:
            raise ValueError(f"a LOS run needs axes 'az' and 'el'; turret {cfg.name!r} has {', '.join(cfg.axes)}")
    plant = TurretPlant(cfg, ["az", "el"])
    period = cfg.period_s
    plant.axes[0].reset(spec.azimuth_rad)
    plant.axes[1].reset(spec.elevation_rad)
    ctls = [build_axis_controller(cfg.axes[n], period) for n in ("az", "el")]
    loop = build_los_loop(cfg, ctls[0], ctls[1], spec.feedforward)
    ins_cfg = cfg.ins or InsConfig()
    ins = SimulatedIns(ins_cfg, period, np.random.default_rng(np.random.SeedSequence(cfg.seed).spawn(8)[7]))
    nmea0183 = spec.ins_protocol == "nmea0183"
    if nmea0183:
        from drivers.protocol.nmea0183 import parse as parse_sentence
        from plantsim.ins import ins_sentence
    refs = (spec.azimuth_rad, spec.elevation_rad)
    modes = [DriveMode.CURRENT, DriveMode.CURRENT]
    warm = int(round(spec.warmup_s / period))
    n = int(round(spec.duration_s / period)) + warm
    engage = int(round(spec.engage_s / period)) + warm
    rec = np.zeros((n, len(CSV_COLUMNS)))
    err = np.zeros(n)
    v_cmd = None
    gens = [reference_generator(cfg.axes[a], refs[j])
            for j, a in enumerate(("az", "el"))]
    los_on = False          # the LOS loop drives (stabilise, or point once the slew arrived)
    slew = {}
    for k in range(n):
        t = (k - warm) * period
        enc = (plant.read_encoder(0), plant.read_encoder(1))
        gyro = (plant.read_gyro(0), plant.read_gyro(1))
        s = ins.update(t, *plant.attitude)
        if s is not None:
            if nmea0183:   # the daemon's path for a $PASHR line: the angles as they parse, no rates
                a = parse_sentence(ins_sentence(s, ins_cfg))
                loop.ins(s.captured_s, a.roll_rad, a.pitch_rad, a.yaw_rad, t, *enc, None)
            else:
                rates = (None if s.roll_rate_rad_s is None else
                         (s.roll_rate_rad_s, s.pitch_rate_rad_s, s.yaw_rate_rad_s))
                loop.ins(s.captured_s, s.roll_rad, s.pitch_rad, s.yaw_rad, t, *enc, rates)
        observed = loop.observe(t, enc[0], enc[1], gyro[0], gyro[1], period)
        if k == engage:
            v_cmd = plant.los()
            if spec.mode == "stabilise":
                loop.command(loop.estimator.u)
                los_on = True
            elif spec.mode == "point":
                v_cmd = direction(spec.bearing_rad, spec.pointed_elevation_rad)
                az_t, el_t = joint_angles(v_cmd, *loop.deck.at(t))
                az_t = enc[0] + math.remainder(az_t - enc[0], 2 * math.pi)
                gens[0].move_to(az_t)
                gens[1].move_to(el_t)
                slew = {"azimuth_rad": az_t - enc[0], "elevation_rad": el_t - enc[1],
                        "time_optimal_s": max(time_optimal_s(abs(az_t - enc[0]), gens[0].rate_max, gens[0].accel_max),
                                              time_optimal_s(abs(el_t - enc[1]), gens[1].rate_max, gens[1].accel_max))}
        if (spec.mode == "point" and k > engage and not los_on and all(g.done for g in gens)
                and all(abs(gens[j].position - enc[j]) < POINT_ARRIVED_RAD for j in range(2))):
            loop.command(v_cmd)
            los_on = True
            slew["handover_s"] = t - spec.engage_s
        if los_on:
            cmds = list(loop.update(t, enc[0], enc[1], gyro[0], gyro[1], period, observed))
            for j in range(2):
                gens[j].hold(enc[j])
        else:
            cmds = [ctls[j].update(gens[j].update(period), enc[j], gyro[j], period, gens[j].rate, gens[j].accel)
                    for j in range(2)]
        los = plant.los()
        roll, pitch, yaw = plant.attitude
        az, el = plant.joint_angles()
        b, e = bearing_elevation(los)
        cb, ce = bearing_elevation(v_cmd) if v_cmd is not None else (math.nan, math.nan)
        rec[k] = (t, roll, pitch, yaw, az, el, b, e, cb, ce)
        err[k] = angle_between(los, v_cmd) if v_cmd is not None else math.nan
        plant.step(modes, cmds)
    if csv_path:
        with open(csv_path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(CSV_COLUMNS)
            w.writerows(rec[warm:].tolist())
    rec = rec[warm:]
    m = int(round(spec.measure_from_s / period))
    e = err[warm + m:]
    yaw0 = math.radians(cfg.ship.course_deg) if cfg.ship is not None else 0.0
    ship = {"roll_rms_deg": math.degrees(float(np.sqrt(np.mean(rec[:, 1] ** 2)))),
            "pitch_rms_deg": math.degrees(float(np.sqrt(np.mean(rec[:, 2] ** 2)))),
            "yaw_rms_deg": math.degrees(float(np.sqrt(np.mean(
                (np.remainder(rec[:, 3] - yaw0 + math.pi, 2 * math.pi) - math.pi) ** 2))))}
    # the jitter: the true LOS about its own mean direction over the window (the error above
    # also holds what is constant: in point the INS's alignment error, in stabilise the
    # estimate's error at the command's instant, which the command then holds)
    los = np.column_stack([np.cos(rec[m:, 7]) * np.cos(rec[m:, 6]), np.cos(rec[m:, 7]) * np.sin(rec[m:, 6]),
                           -np.sin(rec[m:, 7])])
    mean = los.mean(axis=0)
    mean /= np.linalg.norm(mean)
    jitter = float(np.sqrt(np.mean(np.arccos(np.clip(los @ mean, -1.0, 1.0)) ** 2)) * 1e6)
    out = {"los_jitter_rms_urad": jitter}
    if spec.mode == "point":
        after = err[engage:]
        outside = np.nonzero(after > 1e-3)[0]
        last = 0 if len(outside) == 0 else int(outside[-1]) + 1
        # after the command, when the LOS entered 1 mrad of it for good (None: it never did)
        slew["reached_1mrad_s"] = last * period if last < len(after) else None
        out["hold_jitter_rms_urad"] = jitter
        out["slew"] = slew
    return {**out, "mode": spec.mode, "los_rms_urad": float(np.sqrt(np.mean(e ** 2)) * 1e6),
            "los_p99_urad": float(np.percentile(e, 99) * 1e6), "los_max_urad": float(e.max() * 1e6),
            "ship": ship, "gyro_bias_estimate_rad_s": {"az": loop.estimator.bias_az, "el": loop.estimator.bias_el},
            "ins_corrections": loop.estimator.corrections}


def sea_of(cfg: TurretConfig) -> dict:
    """The sea a report ran in (a still one without a ship)."""
    ship = cfg.ship
    return {"sea_state": ship.sea_state if ship else 0.0, "speed_kn": ship.speed_kn if ship else 0.0,
            "heading_deg": ship.heading_deg if ship else 0.0}


def stabilise_report(cfg: TurretConfig, spec: LosSpec, csv_path: str | None = None) -> dict:
    """The stabilised run beside the joint-mode baseline of the same seed and sea, and the
    floors of the design."""
    r = run_los(cfg, spec, csv_path)
    j = run_los(cfg, LosSpec(**{**spec.__dict__, "mode": "joint"}))
    r["joint_mode_los_rms_urad"] = j["los_rms_urad"]
    r["joint_mode_los_p99_urad"] = j["los_p99_urad"]
    los = cfg.los
    if los.slow_path == "deck_now" and spec.ins_protocol == "nmea0183":
        # samples without rates: the estimate takes the ins path (LosLoop), at this crossover
        los = msgspec.structs.replace(los, slow_path="ins", crossover_rad_s=(
            los.crossover_without_rates_rad_s or los.crossover_rad_s))
    eff = msgspec.structs.replace(cfg, los=los)
    r["slow_path"] = los.slow_path
    r["crossover_rad_s"] = los.crossover_rad_s
    r["gyro_floor_urad"] = gyro_floor_rad(eff, spec.elevation_rad) * 1e6
    r["ins_floor_urad"] = ins_floor_rad(eff) * 1e6
    bound, k_best = estimate_bound(eff, spec.elevation_rad)
    r["estimate_bound_urad"] = bound * 1e6          # the best this structure gives, at any crossover
    r["estimate_bound_crossover_rad_s"] = k_best    # None: as the crossover grows (deck_now)
    r["turret"] = cfg.name
    r["seed"] = cfg.seed
    r["sea"] = sea_of(cfg)
    r["duration_s"] = spec.duration_s
    r["measured_from_s"] = spec.measure_from_s
    return r
