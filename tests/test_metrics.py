"""Step metrics against python-control's step_info and closed-form answers."""

import control
import numpy as np
import pytest

from turretd.analysis.metrics import step_metrics


@pytest.mark.parametrize("zeta,wn", [(0.2, 5.0), (0.5, 10.0), (0.7, 2.0), (1.5, 3.0)])
def test_second_order_responses_agree_with_step_info(zeta, wn):
    sys = control.tf([wn**2], [1, 2 * zeta * wn, wn**2])
    t = np.linspace(0, 20 / (zeta * wn), 40001)
    _, y = control.step_response(sys, t)
    info = control.step_info(y, t, yfinal=1.0)
    m = step_metrics(t, y, 1.0, band=0.02)
    assert m.overshoot_pct == pytest.approx(info["Overshoot"], abs=1e-6)
    assert m.rise_time_s == pytest.approx(info["RiseTime"], abs=2 * (t[1] - t[0]))
    assert m.settling_time_s == pytest.approx(info["SettlingTime"], abs=2 * (t[1] - t[0]))
    if zeta < 1:
        assert m.peak_time_s == pytest.approx(info["PeakTime"], abs=2 * (t[1] - t[0]))
        wd = wn * np.sqrt(1 - zeta**2)
        assert m.peak_time_s == pytest.approx(np.pi / wd, rel=1e-3)
        assert m.overshoot_pct == pytest.approx(100 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)), rel=1e-4)


def test_step_info_oracle_on_a_shifted_negative_step():
    sys = control.tf([4.0], [1, 1.2, 4.0])
    t = np.linspace(0, 30, 30001)
    _, y = control.step_response(sys, t)
    y_neg = 2.0 - 0.5 * y  # starts at 2, steps by −0.5
    info = control.step_info(y, t)
    m = step_metrics(t, y_neg, -0.5, y0=2.0)
    assert m.overshoot_pct == pytest.approx(info["Overshoot"], rel=1e-6)
    assert m.settling_time_s == pytest.approx(info["SettlingTime"], abs=2e-3)


def test_first_order_integrals_are_closed_form():
    tau = 0.5
    t = np.linspace(0, 20, 200001)
    y = 1 - np.exp(-t / tau)
    m = step_metrics(t, y, 1.0, u=np.exp(-t / tau))
    assert m.iae == pytest.approx(tau, rel=1e-3)        # ∫ e^{−t/τ} dt
    assert m.itae == pytest.approx(tau**2, rel=1e-3)    # ∫ t e^{−t/τ} dt
    assert m.overshoot_pct == 0.0
    assert m.rise_time_s == pytest.approx(tau * np.log(9), rel=1e-3)
    assert m.settling_time_s == pytest.approx(tau * np.log(50), rel=1e-3)
    assert m.peak_effort == pytest.approx(1.0)
    assert m.steady_state_error == pytest.approx(0.0, abs=1e-12)


def test_a_response_that_ends_outside_the_band_has_not_settled():
    t = np.linspace(0, 10, 1001)
    y = 0.9 * (1 - np.exp(-t))
    m = step_metrics(t, y, 1.0)
    assert m.settled is False and m.settling_time_s is None
    assert m.steady_state_error == pytest.approx(0.1, rel=1e-3)


def test_non_finite_response_is_divergence():
    t = np.linspace(0, 1, 11)
    y = np.full(11, np.inf)
    assert step_metrics(t, y, 1.0).diverged


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="amplitude"):
        step_metrics(np.arange(3.0), np.arange(3.0), 0.0)
    with pytest.raises(ValueError, match="same length"):
        step_metrics(np.arange(3.0), np.arange(4.0), 1.0)
