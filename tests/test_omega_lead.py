"""The bench's Omega estimate predicted forward by its known lag (issue 9: the gyroscopic terms turn
the estimate's ~6 ms lag into torque error in proportion to wheel momentum)."""

from __future__ import annotations

import numpy as np
import pytest

from igen_cli.bench.session import run_session
from igen_cli.config.bench import bench_config
from igen_cli.control.estimator import RateFilter, estimate_lag_s
from igen_cli.control.reference import advance_reference
from igen_cli.device import load_device
from igen_cli.model.fast import FastRenderer
from igen_cli.sim.scenario import Scenario


def test_lead_is_the_law_at_the_predicted_rate():
    """advance_reference(lead=L) is advance_reference at Omega + L Omega_dot, bit for bit."""
    dev = load_device("dgg")
    r = FastRenderer(dev.tree, 6.62e-3 * np.eye(3)).warmup()
    n = dev.tree.n_motors
    om, dom = np.array([0.3, -1.2, 0.8]), np.array([4.0, 2.0, -7.0])
    ref0 = np.array([[0.2, -0.4, 3.0], [0.5, 0.1, 52.0]])
    a, b = ref0.copy(), ref0.copy()
    out_a, out_b = np.empty(2 * n + 4), np.empty(2 * n + 4)
    advance_reference(r._ti, r._tf, a, om, dom, np.zeros((5, n)), 0.0, 1e-3, r._buf, out_a, 6e-3)
    advance_reference(r._ti, r._tf, b, om + 6e-3 * dom, dom, np.zeros((5, n)), 0.0, 1e-3, r._buf, out_b)
    assert np.array_equal(a, b) and np.array_equal(out_a, out_b)


def test_the_estimates_lag_counts_the_filter_the_line_and_the_dlpf():
    dev = load_device("flywheels")
    cfg = bench_config(dev, "sim")
    f = RateFilter(50.0, 1e-3)                 # the default cut-off when a run does not choose
    lag = estimate_lag_s(f, cfg)
    # the filter's delay is the discrete one, 2 zeta / w - dt / 2 (the lag it shows on a ramp); the
    # MPU6050's DLPF at 188 Hz delays 1.9 ms (register map; tests/test_sim_dlpf.py: the simulated gyro too)
    assert lag == pytest.approx(2 * 0.7071 / (2 * np.pi * 50) - 0.5e-3 + 1e-3 + 1.9e-3, rel=1e-3)


def _in_band(dev, cfg, tmp_path, tag):
    sc = Scenario().with_(wheel_speed_rpm=500.0, inertia_ratio=0.5, duration_s=4.0)
    r = run_session(dev, sc, tmp_path / tag, config=cfg, csv=False)
    return r.summary["rendering"]["judges"]["true_torque"]["in_band_error"]


def test_the_lead_halves_the_in_band_error_of_a_spinning_device(tmp_path):
    """Flywheels at 500 rpm, 0.5 I_t (the lag's worst case among the ratios): 8.9 -> 4.3 % over 20 s."""
    dev = load_device("flywheels")
    cfg = bench_config(dev, "sim")
    cfg["calibration_s"], cfg["spinup_s"] = 0.3, 0.3
    cfg["estimator"] = {"kind": "rate-filter"}      # the lead is the rate filter's (the observer needs none)
    with_lead = _in_band(dev, cfg, tmp_path, "lead")
    cfg["omega_lead_ms"] = 0.0
    without = _in_band(dev, cfg, tmp_path, "none")
    assert with_lead < 0.7 * without
    assert with_lead < 0.06


def test_the_bench_blocks_callees_allocate_nothing():
    """The compiled bench's block is compiled without NRT, and numba compiles a callee it has not
    cached for those types in the caller's mode: a callee that allocates then fails to compile, in a
    fresh process only (every point of a 600-s map errored so once). Compiled here without NRT,
    fresh (no cache), the three loop kernels must type."""
    from numba import njit

    from igen_cli.bench.controller import _feedback
    from igen_cli.control import joint_observer
    from igen_cli.control.pid import Pid
    from igen_cli.control import nutation
    from igen_cli.control.reference import advance_reference_into, reference_work_size
    dev = load_device("prototype")
    r = FastRenderer(dev.tree, 6.62e-3 * np.eye(3)).warmup()
    n = dev.tree.n_motors
    adv = njit(_nrt=False, cache=False)(advance_reference_into.py_func)
    from igen_cli.model.compiled.entries import generic
    adv(r._ti, r._tf, generic("law"), np.zeros((2, n)), np.zeros(3), np.zeros(3), np.zeros((5, n)), 0.0, 1e-3,
        np.zeros_like(r._buf), np.empty(2 * n + 4), np.empty(reference_work_size(n)), 6e-3,
        nutation.params(dev.tree, 5.0, 12.0), np.array([1e-3, 0.0, 0.0]))   # the damper on, an extra frame torque
    from igen_cli.control import torque_loop
    step = njit(_nrt=False, cache=False)(torque_loop.torque_loop_step.py_func)
    tl = torque_loop.fresh(10.0, 0.05, 3, 2.0, 1e-3)
    step(tl, 0, True, np.zeros(3), np.zeros(3))
    step(tl, 2, True, np.zeros(3), np.ones(3))
    assert tl[torque_loop.TL_U] > 0
    fb = njit(_nrt=False, cache=False)(_feedback.py_func)
    pid = Pid(np.ones(n), np.zeros(n), np.zeros(n), np.full(n, 1e-3), 1e-3, np.full(n, np.inf))
    limits = np.array([np.zeros(n), np.full(n, np.inf), np.full(n, np.inf), np.full(n, np.inf), np.zeros(n)])
    obs = joint_observer.state(np.zeros(n, bool), np.ones(n))
    code, _ = fb(np.zeros((2, n)), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), obs,
                 joint_observer.gains(4.0, 1e-3), limits, pid.params, pid.state, 1e-3, True, np.zeros((5, n)))
    assert code == 0


def test_the_estimate_is_the_benchs_true_rate_that_lag_late(tmp_path):
    """The estimator against the simulated bench's true state (with the MPU6050's noise): Omega_hat
    is the true Omega delayed by estimate_lag_s (the best shift found by a search within 0.05 ms
    of it), and Omega_dot_hat the true derivative delayed alike, both to a few percent rms."""
    dev = load_device("dgg")
    cfg = {**bench_config(dev, "sim"), "omega_filter_hz": 50.0, "estimator": {"kind": "rate-filter"}}
    sc = Scenario().with_(wheel_speed_rpm=500.0, inertia_ratio=1.0, duration_s=3.0)
    r = run_session(dev, sc, tmp_path / "run", config=cfg, csv=False)
    from igen_cli.bench.log import read_log
    cols, data = read_log(tmp_path / "run" / "log")
    d = {c: data[:, k] for k, c in enumerate(cols)}
    run = d["phase"] == 2
    t = d["t"][run]
    est = np.column_stack([d[f"w{a}"][run] for a in "xyz"])
    dest = np.column_stack([d[f"dw{a}"][run] for a in "xyz"])
    true = np.column_stack([d[f"w_true_{a}"] for a in "xyz"])
    tt = d["t"]

    def delayed(y, lag):
        return np.column_stack([np.interp(t - lag, tt, y[:, k]) for k in range(3)])

    def rel(a, b):
        return np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2))

    lag = estimate_lag_s(RateFilter(50.0, 1e-3), cfg)
    shifts = np.arange(4.0, 10.0, 0.01) * 1e-3
    best = shifts[np.argmin([rel(est, delayed(true, s)) for s in shifts])]
    assert best == pytest.approx(lag, abs=5e-5)
    assert rel(est, delayed(true, lag)) < 0.01
    # the derivative carries the differentiated noise (~10 % rms of this motion's Omega_dot at 50 Hz);
    # in the band the law renders (both low-passed at 5 Hz, zero phase) it is the true one, late
    from scipy.signal import butter, sosfiltfilt
    sos = butter(4, 5.0, fs=1000.0, output="sos")
    dtrue = delayed(np.gradient(true, tt, axis=0), lag)
    assert rel(dest, dtrue) < 0.15
    assert rel(sosfiltfilt(sos, dest, axis=0), sosfiltfilt(sos, dtrue, axis=0)) < 0.01
    assert r.summary["estimator"]["delay_ms"] == pytest.approx(RateFilter(50.0, 1e-3).delay_s * 1e3)
