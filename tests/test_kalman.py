"""The float Kalman predictor against filterpy's KalmanFilter."""

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from turretd.control.kalman import (ConstantVelocityKalman, KalmanSettings, measurement_noise,
                                    process_noise)


def _reference(ys, dts, q, sigma):
    """The same recursion with filterpy: eq. 11 start, then predict/update, output F·x."""
    kf = KalmanFilter(dim_x=2, dim_z=2)
    kf.H = np.eye(2)
    preds = [ys[0]]
    dt1 = dts[1]
    y1d = (ys[1] - ys[0]) / dt1
    kf.x = np.array([ys[1], y1d])
    r = measurement_noise(sigma, dt1)
    kf.P = np.array([[r[0], r[1]], [r[1], r[2]]])
    preds.append(ys[1] + dt1 * y1d)
    for k in range(2, len(ys)):
        dt = dts[k]
        kf.F = np.array([[1.0, dt], [0.0, 1.0]])
        qq = process_noise(q, dt)
        kf.Q = np.array([[qq[0], qq[1]], [qq[1], qq[2]]])
        r = measurement_noise(sigma, dt)
        kf.R = np.array([[r[0], r[1]], [r[1], r[2]]])
        kf.predict()
        kf.update(np.array([ys[k], (ys[k] - ys[k - 1]) / dt]))
        preds.append(float(kf.F[0] @ kf.x))
    return np.array(preds), kf


@pytest.mark.parametrize("q,sigma", [(1e3, 1e-4), (10.0, 1e-5), (1e6, 1e-2), (1.0, 1.0)])
def test_matches_filterpy_over_long_random_sequences(q, sigma):
    rng = np.random.default_rng(7)
    n = 5000
    dts = 1e-3 * (1 + 0.2 * (rng.random(n) - 0.5))  # a jittery loop
    truth = np.cumsum(np.cumsum(rng.standard_normal(n)) * 1e-3)
    ys = truth + sigma * rng.standard_normal(n)
    ref, kf = _reference(ys, dts, q, sigma)
    fast = ConstantVelocityKalman(KalmanSettings(q, sigma))
    ours = np.array([fast.update(y, dt) for y, dt in zip(ys, dts)])
    scale = max(1.0, float(np.max(np.abs(ref))))
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose([fast.p00, fast.p01, fast.p11], [kf.P[0, 0], kf.P[0, 1], kf.P[1, 1]],
                               rtol=1e-7)
    assert fast.rate == pytest.approx(float(kf.x[1]), rel=1e-7, abs=1e-9)


def test_first_two_samples_follow_eq_11():
    k = ConstantVelocityKalman(KalmanSettings(1.0, 0.1))
    assert k.update(0.5, 0.01) == 0.5          # one sample: no rate yet
    pred = k.update(0.7, 0.01)                 # Ê(2) = [y(2), (y(2) − y(1))/T]
    assert k.value == 0.7 and k.rate == pytest.approx(20.0)
    assert pred == pytest.approx(0.7 + 0.01 * 20.0)


def test_constant_velocity_signal_is_predicted_exactly():
    k = ConstantVelocityKalman(KalmanSettings(1e-3, 1e-3))
    for n in range(200):
        pred = k.update(0.1 + 2.0 * n * 1e-3, 1e-3)
    assert pred == pytest.approx(0.1 + 2.0 * 200 * 1e-3, abs=1e-12)


def test_settings_reject_non_positive_noise():
    with pytest.raises(ValueError, match="process_psd"):
        KalmanSettings(0.0, 1.0)
    with pytest.raises(ValueError, match="measurement_std"):
        KalmanSettings(1.0, -1.0)
