"""The simulated gyro's DLPF delays the rate as a real MPU6050 does, and as the controller assumes
(control/gyro_dlpf.py, bench/simbench.py)."""

import numpy as np
import pytest

from igen_cli.bench.simbench import _DEG, _dlpf, dlpf_coefficients
from igen_cli.control.estimator import estimate_lag_s, sensing_response, RateFilter
from igen_cli.control.gyro_dlpf import dlpf_setting


def _run(x, f_hz, h):
    """Feed the rates ``x`` (rad/s, one a plant step) through the simulator's DLPF; deg/s out."""
    alpha, ramp, m, frac, size = dlpf_coefficients(f_hz, h)
    y, lp, out = np.zeros(11), np.zeros(size), np.empty_like(x)
    for k, v in enumerate(x):
        y[4] = v
        _dlpf(y, lp, alpha, ramp, m, frac)
        out[k] = lp[0]
    return out / _DEG


@pytest.mark.parametrize("f_hz, h, delay_ms", [(188.0, 1e-3, 1.9), (256.0, 1e-3, 0.98), (98.0, 5e-4, 2.8),
                                               (10.0, 1e-3, 13.4), (150.0, 1e-3, 1.9)])
def test_the_simulated_gyro_lags_a_ramp_by_the_register_maps_delay(f_hz, h, delay_ms):
    """A ramp comes out the register map's delay late (1.9 ms at DLPF_CFG 1, 188 Hz; a request of
    150 Hz gets that setting). The former filter lagged 0.44 ms at 188 Hz and 1 kHz."""
    t = np.arange(3000) * h
    out = _run(2.0 * t, f_hz, h)
    assert t[-1] - out[-1] / 2.0 == pytest.approx(delay_ms * 1e-3, rel=1e-9)


def test_the_simulated_gyro_matches_the_modelled_response_on_a_sine():
    """At 40 Hz (sampled at 1 kHz) the discrete output is the first-order low-pass and dead time
    ``igen tune``'s sensing response takes (within the first-order hold's interpolation)."""
    f_hz, h, f = 188.0, 1e-3, 40.0
    st = dlpf_setting(f_hz)
    t = np.arange(4000) * h
    out = _run(np.sin(2 * np.pi * f * t), f_hz, h)
    H = np.exp(-2j * np.pi * f * st.dead_time_s) / (1.0 + 2j * np.pi * f * st.tau_s)
    want = np.abs(H) * np.sin(2 * np.pi * f * t + np.angle(H))
    assert np.max(np.abs(out[2000:] - want[2000:])) < 0.01


def test_the_estimate_lag_counts_the_dlpf_delay():
    """The Omega lead and the sensing response take the same DLPF delay as the simulated gyro."""
    cfg = {"sensing_delay_ms": 1.0, "omega_filter_hz": 50.0, "imu": {"dlpf_hz": 188.0}, "omega_lead_ms": None}
    f = RateFilter(50.0, 1e-3)
    assert estimate_lag_s(f, cfg) == pytest.approx(f.delay_s + 1.0e-3 + 1.9e-3)
    # the response's phase at low frequency is -(delay - lead) w: with the lead equal to the lag, ~0
    ph = np.angle(sensing_response(cfg, 1e-3, np.array([0.5])))[0]
    assert abs(ph) < 2 * np.pi * 0.5 * 1e-4
