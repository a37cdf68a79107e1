"""Identifying an axis's mechanics from an excitation under its own rate loop (offline).

The axis runs under the rate loop of its configuration (the cascade's gyro PI), with no
position loop but a weak one that keeps it near the middle of its travel. Its rate
reference is a slow sine (so that the axis moves in both directions with the rate mostly
away from zero: Coulomb friction shows as a step at each reversal) plus a multisine (so
that the inertia shows at every frequency of the rate loop's band). What is recorded is
what the daemon has: the driver's current, the gyro's rate, the encoder's position.

Two estimates from the same record:

* **Time domain** (least squares): the load-side torque balance
  ``N·Kt·i = J·α + b·ω + c·sign(ω) + τu·cos(θ)`` over the samples where the axis moves
  (``|ω|`` above a threshold; at rest Coulomb friction is stiction, not a torque the model
  knows), with ``α`` the gyro rate's central difference; every term smoothed by the same
  Savitzky-Golay filter (linear and time-invariant: the balance holds for the smoothed
  signals). Gives the
  inertia ``J``, viscous ``b`` and Coulomb ``c`` friction and the unbalance ``τu``, each
  with its standard error from the residuals.
* **Frequency domain**: the response from current to rate, ``H = P_iω / P_ii`` (Welch),
  with its coherence, against the fitted ``N·Kt / (J·s + b)``; a resonance is a peak of
  the measured over the fitted magnitude (none on a rigid plant: ``resonance_hz`` null).

``N·Kt`` (gear ratio times torque constant) is taken from the configuration: a current
to torque scale cannot be told apart from an inertia scale by motion alone.

scipy is imported here only (never in the loop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from drivers.protocol import DriveMode
from plantsim.turret import TurretPlant

from ..config.schema import TurretConfig
from ..control import excitation as X
from ..control.build import ControllerChoice, build_axis_controller, inertia_ff
from ..control.excitation import BAND_HZ, NPERSEG, RESONANCE_BAND_HZ, multisine_hz  # noqa: F401 (the plan's)
from ..control.motor_model import MotorModel

MOVING_RAD_S = 0.05           # samples slower than this are left out of the friction fit
RESONANCE_RATIO = 2.0         # measured/fitted magnitude above this (6 dB) is a resonance


@dataclass(frozen=True)
class IdentifySpec:
    axis: str
    duration_s: float = 10.0
    sweep_rate_rad_s: float = 0.5     # the slow sine's amplitude
    sweep_hz: float = 0.25            # ... and frequency
    multisine_rad_s: float = 0.15     # the multisine's total amplitude (sum of |components|)
    seed: int = 1
    resonance_s: float = 6.0          # the resonance search's length (0: none)
    resonance_current_a: float = 1.2  # its current multisine's peak

    def __post_init__(self) -> None:
        if not self.duration_s >= 4.0:
            raise ValueError(f"the identification needs at least 4 s of motion, got {self.duration_s}")
        if not (self.sweep_rate_rad_s > 0 and self.sweep_hz > 0 and self.multisine_rad_s > 0):
            raise ValueError("the excitation's amplitudes (sweep and multisine) and frequency must be > 0")
        if self.resonance_s and not (self.resonance_s >= 4.0 and self.resonance_current_a > 0):
            raise ValueError("the resonance search needs at least 4 s and a current amplitude > 0 (or 0 s: none)")


@dataclass
class IdentifyResult:
    turret: str
    axis: str
    spec: IdentifySpec
    inertia_kg_m2: float
    viscous_n_m_s_rad: float
    coulomb_n_m: float
    unbalance_n_m: float
    stderr: dict
    resonance_hz: float | None
    coherence_min: float
    travel_rad: tuple[float, float]
    truth: dict
    freq_hz: np.ndarray = field(repr=False)
    measured: np.ndarray = field(repr=False)     # complex H(f) [rad/s per A]
    fitted: np.ndarray = field(repr=False)
    coherence: np.ndarray = field(repr=False)
    resonance: "ResonanceResult | None" = None
    resonance_truth: dict | None = None   # the configured two-mass axis's resonance (the simulator's)

    def as_dict(self) -> dict:
        errors = {k: (getattr(self, k) - v) / v if v else None for k, v in self.truth.items()}
        return {"turret": self.turret, "axis": self.axis, "duration_s": self.spec.duration_s,
                "inertia_kg_m2": self.inertia_kg_m2, "viscous_n_m_s_rad": self.viscous_n_m_s_rad,
                "coulomb_n_m": self.coulomb_n_m, "unbalance_n_m": self.unbalance_n_m,
                "stderr": self.stderr, "resonance_hz": self.resonance_hz,
                "resonance": None if self.resonance is None else self.resonance.as_dict(),
                "configured_resonance": self.resonance_truth,
                "coherence_min": self.coherence_min, "band_hz": list(BAND_HZ),
                "travel_rad": list(self.travel_rad),
                "configured": self.truth, "relative_error": errors}


def configured_mechanics(cfg: TurretConfig, axis: str) -> dict:
    """What the configuration says, in the identified quantities (the simulator's truth)."""
    a = cfg.axes[axis]
    m = MotorModel.from_config(a.motor, a.mechanics)
    n = m.gear_ratio
    return {"inertia_kg_m2": inertia_ff(a).inertia_kg_m2, "viscous_n_m_s_rad": m.damping_n_m_s_rad * n * n,
            "coulomb_n_m": a.mechanics.coulomb_friction_n_m, "unbalance_n_m": a.mechanics.unbalance_torque_n_m}


@dataclass
class ExcitationRecord:
    """What the daemon has of an excitation, one sample per cycle ``k`` of it: the encoder's
    position and the gyro's rate read at the cycle, and the current it commanded then (the
    loop's state record, :mod:`turretd.daemon.record`). The current is the command, not the
    driver's measurement: the driver's current loop follows its command within a period (its
    bandwidth is in the kHz), while its feedback comes at 100 Hz (``sim.feedback_rate_hz``;
    CAN drivers report at such rates), too slow for the multisine's band and far too slow for
    the resonance search's."""

    position_rad: np.ndarray
    rate_rad_s: np.ndarray
    command_a: np.ndarray

    @property
    def current_a(self) -> np.ndarray:
        """The current over the period before each sample (the command of the cycle before;
        the first sample repeats its own)."""
        c = self.command_a
        return np.concatenate([c[:1], c[:-1]])


def sweep_plan(cfg: TurretConfig, spec: IdentifySpec, start_rad: float, direction: int | None = None):
    a = cfg.axes[spec.axis]
    try:
        return X.SweepExcitation(start_rad, cfg.period_s, spec.duration_s, spec.sweep_rate_rad_s, spec.sweep_hz,
                                 spec.multisine_rad_s, spec.seed, a.limits.position_min_rad,
                                 a.limits.position_max_rad, direction)
    except ValueError as err:
        raise ValueError(f"{spec.axis}: {err}") from None


def resonance_plan(cfg: TurretConfig, axis: str, start_rad: float, duration_s: float = 6.0, current_a: float = 1.2,
                   seed: int = 2, direction: int | None = None):
    a = cfg.axes[axis]
    try:
        return X.ResonanceExcitation(start_rad, cfg.period_s, duration_s, current_a, seed,
                                     a.limits.position_min_rad, a.limits.position_max_rad, direction)
    except ValueError as err:
        raise ValueError(f"{axis}: {err}") from None


def _middle(cfg: TurretConfig, axis: str) -> float:
    lim = cfg.axes[axis].limits
    lo = lim.position_min_rad if lim.position_min_rad is not None else -math.pi
    hi = lim.position_max_rad if lim.position_max_rad is not None else math.pi
    return 0.5 * (lo + hi)


def record_offline(cfg: TurretConfig, axis: str, exc, notch_hz: float | None = None) -> ExcitationRecord:
    """Run the excitation ``exc`` on the simulator (``axis`` alone, no ship), in simulated time,
    under the axis's configured rate loop, as the daemon's ``excite`` verb runs it
    (:mod:`turretd.daemon.exciting`): the same law, the same pairing of samples. ``notch_hz``:
    a notch on the rate loop there (half as wide, 20 dB) when the configuration has none."""
    a = cfg.axes[axis]
    period = cfg.period_s
    ctl = build_axis_controller(a, period, ControllerChoice(structure="cascade"))
    rl = ctl.rate_loop
    if notch_hz is not None and rl.output_filter is None:
        from ..control.notch import Notch
        rl.output_filter = Notch(notch_hz, 0.5 * notch_hz, 20.0, period)
    X.detune(rl, exc)
    plant = TurretPlant(cfg, [axis], ship=False)
    plant.axes[0].reset(exc.start)
    n = exc.cycles
    th_rec, w_rec, u_rec = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        th = plant.read_encoder(0)
        w = plant.read_gyro(0)
        if not exc.lo <= th <= exc.hi:
            raise RuntimeError(f"the excitation left its envelope [{exc.lo:.3f}, {exc.hi:.3f}] rad on {axis} "
                               f"at t = {k * period:.3f} s")
        u = X.command(exc, rl, k, th, w, period)
        th_rec[k], w_rec[k], u_rec[k] = th, w, u
        plant.step([DriveMode.CURRENT], [u])
    return ExcitationRecord(th_rec, w_rec, u_rec)


def run_identify(cfg: TurretConfig, spec: IdentifySpec) -> IdentifyResult:
    """Excite ``spec.axis`` of ``cfg`` in simulated time and identify its mechanics."""
    resonance = None
    if spec.resonance_s:
        plan = resonance_plan(cfg, spec.axis, _middle(cfg, spec.axis), spec.resonance_s, spec.resonance_current_a)
        resonance = fit_resonance(cfg, spec.axis, plan, record_offline(cfg, spec.axis, plan))
    excursion = spec.sweep_rate_rad_s / (2 * math.pi * spec.sweep_hz)
    plan = sweep_plan(cfg, spec, _middle(cfg, spec.axis) - excursion, +1)   # the sweep about the middle
    notch = resonance.resonance_hz if resonance is not None else None   # the rate loop would ring at it
    return fit_identify(cfg, spec, plan, record_offline(cfg, spec.axis, plan, notch), resonance)


def fit_identify(cfg: TurretConfig, spec: IdentifySpec, plan, rec: ExcitationRecord,
                 resonance: "ResonanceResult | None" = None) -> IdentifyResult:
    """The mechanics from the record of the sweep ``plan`` (offline or from the daemon)."""
    from scipy import signal

    axis_cfg = cfg.axes[spec.axis]
    period = cfg.period_s
    n_kt = inertia_ff(axis_cfg).newton_metre_per_amp
    th_rec, w_rec, i_rec = rec.position_rad, rec.rate_rad_s, rec.current_a
    n = len(w_rec)
    if n != plan.cycles:
        raise ValueError(f"the record has {n} samples; the excitation had {plan.cycles} cycles")
    ms = plan.exogenous
    # -- time domain: least squares on the torque balance
    skip = int(round(1.0 / period))   # the start-up transient
    # The same linear smoothing on every term of the balance, the acceleration being the
    # smoothed central difference of the rate: both are linear and time-invariant, so the
    # balance holds for the smoothed signals too (a Savitzky-Golay derivative beside a
    # Savitzky-Golay smoothing does not: their responses differ in the multisine's band, and
    # J came out 20 % high).
    win = 31
    smooth = lambda x: signal.savgol_filter(x, win, 2)   # noqa: E731
    alpha = smooth(np.gradient(w_rec, period))   # a central difference, then the same smoothing
    w_s = smooth(w_rec)
    sel = slice(skip, n - win)
    moving = np.abs(w_s[sel]) > MOVING_RAD_S
    # The last column takes up a timing offset τ between the current and the rate samples
    # (N·Kt·i(t + τ) ≈ N·Kt·(i + τ·di/dt)): through the daemon in real time the sensors are
    # sampled by another process on another clock, and an offset of a fraction of a period,
    # times J·ω² over the multisine's band, biased the viscous estimate (az: 0.07 for 0.50).
    di = smooth(np.gradient(i_rec, period))
    A = np.column_stack([alpha[sel], w_s[sel], smooth(np.sign(w_s))[sel], smooth(np.cos(th_rec))[sel],
                         -n_kt * di[sel]])[moving]
    y = (n_kt * smooth(i_rec)[sel])[moving]
    # friction is no source of energy: viscous and Coulomb terms bounded at 0 (real time over
    # the bus, noise and the sampling's jitter drove an unbounded viscous estimate below 0,
    # and no design exists for a plant that gains energy)
    from scipy.optimize import lsq_linear
    coef = lsq_linear(A, y, bounds=([1e-9, 0.0, 0.0, -np.inf, -2 * period], [np.inf] * 4 + [2 * period])).x
    dof = max(1, len(y) - A.shape[1])
    s2 = float(np.sum((y - A @ coef) ** 2)) / dof
    cov = s2 * np.linalg.inv(A.T @ A)
    se = np.sqrt(np.diag(cov))
    J, b, c, tu, _tau = (float(v) for v in coef)
    # -- frequency domain: current to rate, with the rate reference as the instrument (in a
    # closed loop the gyro's noise drives the current too: P_iω/P_ii would be biased by it)
    fs = 1.0 / period
    nper = NPERSEG
    r_ex = ms[skip:]   # the multisine: exogenous (the hold term is feedback, and so is noise)
    f, p_rw = signal.csd(r_ex, w_rec[skip:], fs=fs, nperseg=nper)
    _, p_ri = signal.csd(r_ex, i_rec[skip:], fs=fs, nperseg=nper)
    _, coh = signal.coherence(r_ex, w_rec[skip:], fs=fs, nperseg=nper)
    lines = multisine_hz(period)
    band = np.isin(np.round(f / (fs / nper)), np.round(lines / (fs / nper)))
    H = p_rw[band] / p_ri[band]
    s = 2j * np.pi * f[band]
    fit = n_kt / (J * s + b)
    truth = configured_mechanics(cfg, spec.axis)
    return IdentifyResult(cfg.name, spec.axis, spec, J, b, c, tu,
                          {"inertia_kg_m2": float(se[0]), "viscous_n_m_s_rad": float(se[1]),
                           "coulomb_n_m": float(se[2]), "unbalance_n_m": float(se[3])},
                          None if resonance is None else resonance.resonance_hz,
                          float(np.min(coh[band])), (float(th_rec.min()), float(th_rec.max())),
                          truth, f[band], H, fit, coh[band], resonance, two_mass_resonance(cfg, spec.axis))


def model_toml(result: IdentifyResult, cfg: TurretConfig) -> str:
    """The identified mechanics as a TOML table the turret file can take (``--set`` or an
    edit): the load's inertia and viscous friction are the identified totals less the
    motor's own, reflected through the gear."""
    a = cfg.axes[result.axis]
    model = MotorModel.from_config(a.motor, a.mechanics)
    n = model.gear_ratio
    load = result.inertia_kg_m2 - a.motor.inertia_kg_m2 * n * n
    return (f"# identified by turretd identify, {result.spec.duration_s:g} s of motion\n"
            f"[axes.{result.axis}.mechanics]\n"
            f"load_inertia_kg_m2 = {load:.6g}            # ± {result.stderr['inertia_kg_m2']:.2g} (total "
            f"{result.inertia_kg_m2:.6g} at the load)\n"
            f"viscous_friction_n_m_s_rad = {result.viscous_n_m_s_rad - a.motor.damping_n_m_s_rad * n * n:.6g}"
            f"   # ± {result.stderr['viscous_n_m_s_rad']:.2g} (total {result.viscous_n_m_s_rad:.6g} at the load)\n"
            f"coulomb_friction_n_m = {result.coulomb_n_m:.6g}         # ± {result.stderr['coulomb_n_m']:.2g}\n"
            f"unbalance_torque_n_m = {result.unbalance_n_m:.6g}         # ± {result.stderr['unbalance_n_m']:.2g}\n")


def bode_plot(result: IdentifyResult, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax_m, ax_p, ax_c) = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    f = result.freq_hz
    ax_m.semilogx(f, 20 * np.log10(np.abs(result.measured)), ".", label="measured")
    ax_m.semilogx(f, 20 * np.log10(np.abs(result.fitted)), "-", label="fitted N·Kt/(J·s + b)")
    ax_m.set_ylabel("|ω/i| [dB rad/s/A]")
    ax_m.legend()
    ax_p.semilogx(f, np.degrees(np.angle(result.measured)), ".")
    ax_p.semilogx(f, np.degrees(np.angle(result.fitted)), "-")
    ax_p.set_ylabel("phase [°]")
    ax_c.semilogx(f, result.coherence, ".")
    ax_c.set_ylabel("coherence")
    ax_c.set_xlabel("frequency [Hz]")
    ax_c.set_ylim(0, 1.05)
    fig.suptitle(f"{result.turret} {result.axis}: J = {result.inertia_kg_m2:.4g} kg·m², "
                 f"b = {result.viscous_n_m_s_rad:.3g}, c = {result.coulomb_n_m:.3g} N·m")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


@dataclass
class ResonanceResult:
    """The response above the rate loop's band over the configured rigid body's, and the fit
    of its peak: a two-mass axis with the sensors on the load has the ratio
    ``g·(2ζω·s + ω²)/(s² + 2ζω·s + ω²)`` (``g`` takes up the configured inertia's error)."""

    resonance_hz: float | None
    damping_ratio: float | None
    resonance_stderr_hz: float | None
    peak_ratio: float
    coherence_min: float
    freq_hz: np.ndarray = field(repr=False)
    ratio: np.ndarray = field(repr=False)        # complex: measured over the rigid body
    coherence: np.ndarray = field(repr=False)
    band_hz: tuple[float, float] = RESONANCE_BAND_HZ

    def as_dict(self) -> dict:
        return {"resonance_hz": self.resonance_hz, "damping_ratio": self.damping_ratio,
                "resonance_stderr_hz": self.resonance_stderr_hz, "peak_ratio": self.peak_ratio,
                "coherence_min": self.coherence_min, "band_hz": list(self.band_hz)}


RESONANCE_SNR = 4.0           # a line whose mean response is below this many standard errors is left out
RESONANCE_ZETA_MAX = 0.3      # a fitted peak damped more than this is no structural mode (a harmonic drive's
                              # are 0.01-0.1); on a rigid axis through the daemon one stray line made a "peak"
                              # of 4.3x fitted at 253 Hz with a damping ratio of 0.85


def run_resonance(cfg: TurretConfig, axis: str, duration_s: float = 6.0, current_a: float = 1.2,
                  seed: int = 2) -> ResonanceResult:
    """The resonance search (:class:`~turretd.control.excitation.ResonanceExcitation`) on the
    simulator from the middle of the axis's travel, and its fit (:func:`fit_resonance`)."""
    plan = resonance_plan(cfg, axis, _middle(cfg, axis), duration_s, current_a, seed)
    return fit_resonance(cfg, axis, plan, record_offline(cfg, axis, plan))


def fit_resonance(cfg: TurretConfig, axis: str, plan, rec: ExcitationRecord) -> ResonanceResult:
    """The axis held under its rate loop at a quarter of its gains (so that an axis that rings
    under the full loop stays quiet), moving at a steady rate, with a periodic multisine of
    current over :data:`RESONANCE_BAND_HZ` added to the current command: the response from
    current to rate at its lines, read period by period. The periods' mean is the response,
    their spread its standard error (the gyro's noise); the lines within
    :data:`RESONANCE_SNR` standard errors are left out. The response is taken against the
    configured rigid body ``N·Kt/(J·s + b)`` and the gyro's configured filter (what the
    daemon knows); a peak of the ratio above :data:`RESONANCE_RATIO` is a resonance, whose
    frequency and damping are fitted there, and kept if it is damped like a structural mode
    (:data:`RESONANCE_ZETA_MAX`). ``coherence`` holds each line's signal-to-noise ratio over
    one plus it (1 for a noiseless line)."""
    from scipy import optimize

    a = cfg.axes[axis]
    period = cfg.period_s
    load = inertia_ff(a)
    model = MotorModel.from_config(a.motor, a.mechanics)
    npp, periods, bins, band = plan.npp, plan.periods, plan.bins, plan.band
    if len(rec.rate_rad_s) != plan.cycles:
        raise ValueError(f"the record has {len(rec.rate_rad_s)} samples; the search had {plan.cycles} cycles")
    df = 1.0 / (npp * period)
    # sample k holds the rate read at cycle k and the current over the period before it: the
    # periods from the second on (the first is the transient), shifted by one
    win = slice(npp + 1, npp + 1 + periods * npp)
    I = np.fft.rfft(rec.current_a[win].reshape(periods, npp), axis=1)[:, bins]
    W = np.fft.rfft(rec.rate_rad_s[win].reshape(periods, npp), axis=1)[:, bins]
    H = W.mean(axis=0) / I.mean(axis=0)    # the periodic parts (noise averages out of both)
    se = (W / I).std(axis=0, ddof=1) / math.sqrt(periods)
    snr = np.abs(H) / np.maximum(se, 1e-300)
    f = bins * df
    s = 2j * np.pi * f
    rigid = load.newton_metre_per_amp / (load.inertia_kg_m2 * s + model.damping_n_m_s_rad * model.gear_ratio ** 2)
    if a.gyro.bandwidth_hz:
        rigid = rigid / (1 + s / (2 * np.pi * a.gyro.bandwidth_hz))
    ratio = H / rigid
    good = snr >= RESONANCE_SNR
    mag = np.where(good, np.abs(ratio), 0.0)
    k_peak = int(np.argmax(mag))
    peak = float(mag[k_peak])
    # A peak counts where its lower confidence bound (99 %, Student's t over the periods: their
    # spread is itself an estimate from a few) is above the threshold: through the daemon one
    # line of the rigid az at 4 standard errors read 4.3x the rigid body.
    from scipy import stats
    t99 = float(stats.t.ppf(0.99, max(1, periods - 1)))
    lower = np.where(good, np.abs(ratio) * np.maximum(0.0, 1.0 - t99 / np.maximum(snr, 1e-300)), 0.0)
    res_hz = zeta = se_hz = None
    if float(lower[k_peak]) > RESONANCE_RATIO:
        near = good & (f > 0.6 * f[k_peak]) & (f < 1.6 * f[k_peak])
        sn, rn, wn = s[near], ratio[near], snr[near]

        def resid(p):
            # with a free time shift: the sampling's timing (the current held over a period, the
            # rate read at its end) leads or lags the measured ratio by a fraction of a period
            wr, z, g, tau = 2 * np.pi * p[0], p[1], p[2], p[3]
            m = g * np.exp(-sn * tau) * (2 * z * wr * sn + wr * wr) / (sn * sn + 2 * z * wr * sn + wr * wr)
            d = (m - rn) / np.abs(rn)
            return np.concatenate([d.real, d.imag])
        sol = optimize.least_squares(resid, [float(f[k_peak]), 0.5 / peak, 1.0, 0.0],
                                     bounds=([band[0], 1e-4, 0.2, -2 * period],
                                             [band[1], 2.0, 5.0, 2 * period]))
        res_hz, zeta = float(sol.x[0]), float(sol.x[1])
        dof = max(1, 2 * len(rn) - 4)
        s2 = float(np.sum(sol.fun ** 2)) / dof
        try:
            se_hz = float(np.sqrt(np.linalg.inv(sol.jac.T @ sol.jac)[0, 0] * s2))
        except np.linalg.LinAlgError:
            se_hz = None
        if zeta > RESONANCE_ZETA_MAX:   # not a mode: a stray line's peak
            res_hz = zeta = se_hz = None
    quality = snr / (1 + snr)
    return ResonanceResult(res_hz, zeta, se_hz, peak, float(np.min(quality[good])) if good.any() else 0.0,
                           f, ratio, quality, band)


def two_mass_resonance(cfg: TurretConfig, axis: str) -> dict | None:
    """The configured two-mass axis's resonance (the simulator's truth, for comparison):
    ``{resonance_hz, damping_ratio}``, or None for a rigid axis."""
    a = cfg.axes[axis]
    m = a.mechanics
    if m.stiffness_n_m_rad is None:
        return None
    n = m.gear_ratio
    jm = n * n * a.motor.inertia_kg_m2
    j_eff = jm * m.load_inertia_kg_m2 / (jm + m.load_inertia_kg_m2)
    wr = math.sqrt(m.stiffness_n_m_rad / j_eff)
    return {"resonance_hz": wr / (2 * math.pi), "damping_ratio": m.shaft_damping_n_m_s_rad / (2 * j_eff * wr)}
