"""The floors that `turretd stabilise --offline` prints beside its figure (docs/frames.md):
each formula against a simulation of the documented filter fed by the simulator's own noise,
and the sensors' bound as the least of their sum over every crossover."""

import math

import msgspec
import numpy as np
import pytest

from plantsim.sensors import Gyro
from turretd.analysis.los_run import estimate_bound, gyro_floor_rad, ins_floor_rad
from turretd.config.load import load_turret
from turretd.config.schema import GyroConfig

DT = 1e-3          # gyro samples
T_INS = 0.01       # INS samples


def _filter_error_std(k: float, gyro_std_density: float, ins_sigma: float, seconds: float, seed: int) -> float:
    """The documented complementary filter on one axis of a still LOS: integrate the gyro every
    DT, turn toward the INS's reading by k·T·δ every T_INS; the error's standard deviation."""
    gyro = Gyro(GyroConfig(noise_density_rad_s_rthz=gyro_std_density), DT, np.random.default_rng(seed))
    ins = np.random.default_rng(seed + 1).standard_normal(int(seconds / T_INS) + 1) * ins_sigma
    every = int(round(T_INS / DT))
    e, out = 0.0, []
    for n in range(int(seconds / DT)):
        e += DT * gyro.read(0.0)
        if n % every == every - 1:
            e += k * T_INS * (ins[n // every] - e)
        out.append(e)
    return float(np.std(out[len(out) // 10:]))


@pytest.mark.parametrize("k", [5.0, 15.0])
def test_the_gyro_floor_is_what_the_simulators_gyro_noise_gives_through_the_filter(k):
    n = 2.6e-4    # the MEMS preset's density
    got = _filter_error_std(k, n, 0.0, 300.0, seed=3)
    assert got == pytest.approx(n / (2 * math.sqrt(k)), rel=0.1), got   # the per-axis floor N/(2√k)


def test_the_ins_floor_is_what_the_ins_noise_gives_through_the_filter():
    k, sigma = 15.0, 8.7e-5
    got = _filter_error_std(k, 0.0, sigma, 300.0, seed=5)
    assert got == pytest.approx(sigma * math.sqrt(k * T_INS / 2), rel=0.1), got   # per axis σ·√(kT/2)


@pytest.mark.parametrize("preset", ["geared-50kg", "geared-50kg-fog"])
def test_the_sensors_bound_is_the_least_sum_of_the_floors_over_every_crossover(preset):
    cfg = load_turret(preset)
    cfg = msgspec.structs.replace(cfg, los=msgspec.structs.replace(cfg.los, slow_path="ins"))
    bound, k_best = estimate_bound(cfg, math.radians(10.0))

    def total(k):
        c = msgspec.structs.replace(cfg, los=msgspec.structs.replace(cfg.los, crossover_rad_s=k))
        return math.hypot(gyro_floor_rad(c, math.radians(10.0)), ins_floor_rad(c))
    grid = np.geomspace(k_best / 50, min(100.0, k_best * 50), 400)
    assert min(total(k) for k in grid) == pytest.approx(bound, rel=1e-3)
    assert total(k_best) == pytest.approx(bound, rel=1e-9)


def test_the_deck_now_bound_is_the_deck_filters_least_floor_over_every_pull():
    from turretd.analysis.los_run import deck_floor_rad
    cfg = load_turret("geared-50kg")
    bound, k_best = estimate_bound(cfg, math.radians(10.0))
    assert k_best is None    # reached as the crossover grows: the deck filter's floor does not rise with it
    grid = np.geomspace(0.01, 9.9, 600)
    assert min(deck_floor_rad(cfg, f) for f in grid) == pytest.approx(bound, rel=1e-3)


@pytest.mark.parametrize("pull_hz", [0.3, 1.0])
def test_the_deck_filters_floor_is_what_the_ins_noise_gives_through_the_deck_filter(pull_hz):
    """``los.slow_path = "deck_now"``: the deck filter blends the INS's angles (white σ a
    sample) with its own rates (white σ_r a sample): on a still deck its angle errs by
    ``√(σ²·g/2 + (σ_r·T)²/(2g))`` (docs/frames.md), ``deck_floor_rad`` being that, two axes."""
    from turretd.analysis.los_run import deck_floor_rad
    from turretd.control.deck_attitude import DeckAttitude
    cfg = load_turret("geared-50kg")
    ins = cfg.ins
    sigma = math.hypot(ins.roll_pitch_noise_rad, ins.resolution_rad / math.sqrt(12.0))
    deck = DeckAttitude(2.0, ins.rate_hz, pull_hz)
    rng = np.random.default_rng(11)
    t_ins = 1.0 / ins.rate_hz
    out = []
    for n in range(30000):
        a = sigma * rng.standard_normal(3)
        r = ins.rate_noise_rad_s * rng.standard_normal(3)
        deck.update(n * t_ins, a[0], a[1], a[2], tuple(r))
        out.append(deck.angles[0])
    got = float(np.std(out[3000:]))
    want = deck_floor_rad(msgspec.structs.replace(cfg, los=msgspec.structs.replace(
        cfg.los, deck_rates_pull_hz=pull_hz))) / math.sqrt(2.0)
    assert got == pytest.approx(want, rel=0.1), (got, want)


def test_the_deck_now_slow_path_beats_the_ins_samples_on_the_mems_turret():
    """The MEMS preset's ``los.slow_path = "deck_now"`` (the deck filter carried to now, every
    cycle, at a high crossover: the gimbal gyros carry only the fastest part) against the
    ``ins`` slow path at its best crossover for these sensors. Same seed and sea, 15 s in
    simulated time."""
    from turretd.analysis.los_run import LosSpec, run_los
    from turretd.config.schema import ShipConfig
    cfg = msgspec.structs.replace(load_turret("geared-50kg"), seed=1,
                                  ship=ShipConfig(sea_state=5.5, speed_kn=18.0, heading_deg=135.0))
    assert cfg.los.slow_path == "deck_now"
    cfg = msgspec.structs.replace(cfg, los=msgspec.structs.replace(cfg.los, rate_blend_rad_s=None))  # the estimate alone
    spec = LosSpec("stabilise", duration_s=15.0)
    deck = run_los(cfg, spec)["los_rms_urad"]
    samples = msgspec.structs.replace(cfg, los=msgspec.structs.replace(cfg.los, slow_path="ins"))
    _, k_best = estimate_bound(samples, spec.elevation_rad)
    ins = run_los(msgspec.structs.replace(samples, los=msgspec.structs.replace(
        samples.los, crossover_rad_s=k_best)), spec)["los_rms_urad"]
    print(f"15 s stabilised: {deck:.1f} µrad RMS with deck_now, {ins:.1f} with the INS samples at {k_best:.3g} rad/s")
    assert deck < 0.8 * ins, (deck, ins)


def test_the_rate_blend_lowers_the_mems_turrets_los_error():
    """``los.rate_blend_rad_s`` (the MEMS preset's): below it the rate loops close on the INS's
    deck rates and the encoders' joint rates instead of the MEMS gyros, whose white noise the
    LOS loop otherwise has to take back. Same seed and sea, 15 s in simulated time."""
    from turretd.analysis.los_run import LosSpec, run_los
    from turretd.config.schema import ShipConfig
    cfg = msgspec.structs.replace(load_turret("geared-50kg"), seed=1,
                                  ship=ShipConfig(sea_state=5.5, speed_kn=18.0, heading_deg=135.0))
    assert cfg.los.rate_blend_rad_s is not None
    spec = LosSpec("stabilise", duration_s=15.0)
    on = run_los(cfg, spec)
    off = run_los(msgspec.structs.replace(cfg, los=msgspec.structs.replace(cfg.los, rate_blend_rad_s=None)), spec)
    print(f"15 s stabilised: {on['los_rms_urad']:.1f} µrad RMS with the rate blend, {off['los_rms_urad']:.1f} on "
          f"the gyros alone; jitter {on['los_jitter_rms_urad']:.1f} and {off['los_jitter_rms_urad']:.1f}")
    # the jitter about the mean: what the blend changes (not the estimate's error at the
    # command's instant, which the command holds in both)
    assert on["los_jitter_rms_urad"] < 0.75 * off["los_jitter_rms_urad"], (on, off)
    assert on["los_rms_urad"] < off["los_rms_urad"]
