"""The loops igen tune designs: encoder noise felt through the hand, the crossover chosen against it,
the feed-forward the bench adds, and the washout's wheels held at the run's speed (issue 9, item 4)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml

from igen_cli.control import hand
from igen_cli.control.loop_design import (FEEDFORWARD_SHORTFALL, design_loop, discretize,
                                          encoder_noise_torque)
from igen_cli.control.pid import DiscretePID
from igen_cli.control.plant import plants
from igen_cli.device import load_device, load_device_data


def _gimbal_loop(device="prototype", wc_hz=20.0):
    dev = load_device(device)
    p = plants(dev, "current")["gimbal1"]
    d = design_loop(p, 1e-3, 1e-3, max_crossover_hz=wc_hz)
    return dev, p, d


def _hand_filter(Ts):
    """T_hand(s) discretized (bilinear): the second route's hand, from its two numbers."""
    from scipy.signal import cont2discrete
    w = 2 * math.pi * hand.HAND_FREQUENCY_HZ
    z = hand.HAND_DAMPING
    num, den, _ = cont2discrete(([2 * z * w, w * w], [1.0, 2 * z * w, w * w]), Ts, method="bilinear")
    return np.ravel(num), np.ravel(den)


def test_encoder_noise_torque_matches_a_time_domain_loop_with_quantized_encoder():
    """Second route: the loop run sample by sample (reference PID, ZOH plant, delay) holding a
    reference while its encoder is really quantized, the torque filtered by the hand in the time
    domain; against the frequency-domain integral of encoder_noise_torque."""
    from scipy.signal import cont2discrete, lfilter
    _, p, d = _gimbal_loop(wc_hz=30.0)
    Ts, res = 1e-3, 2 * math.pi / (2048 * p.ratio)
    A, B, C, D = p.state_space(p.joint_inertia())
    Ad, Bd, *_ = cont2discrete((A, B, C, D), Ts, method="zoh")
    rng = np.random.default_rng(1)
    n = 120_000
    # a reference sweeping many counts a sample (as a moving gimbal does), so the quantization error
    # is white; the plant follows it through the feed-forward, the PID sees only the count error
    r = 3.0 * np.sin(2 * np.pi * 0.37 * np.arange(n) * Ts) + np.cumsum(rng.normal(0, 2e-4, n))
    dr = np.gradient(r, Ts)
    ddr = np.gradient(dr, Ts)
    gains = dataclasses.replace(d.gains, output_limit=math.inf)

    def run(quantized):
        pid = DiscretePID(gains)
        x = np.array([r[0], dr[0]])
        hist = [r[0]] * 3
        u_pid = np.empty(n)
        for k in range(n):
            hist = [x[0]] + hist[:-1]
            y = res * np.round(hist[1] / res) if quantized else hist[1]     # 1 ms delay
            u_pid[k] = pid.step(r[k] - y)
            x = Ad @ x + Bd @ np.array([u_pid[k] + p.joint_inertia() * ddr[k] / p.torque_gain, 0.0])
        return u_pid

    tau = p.torque_gain * (run(True) - run(False))      # the loop is linear: the quantization's share
    num, den = _hand_filter(Ts)
    felt = lfilter(num, den, tau)[5000:]
    measured = float(np.sqrt(np.mean(felt ** 2)))
    predicted = encoder_noise_torque(d.gains, d.discrete, res, p.torque_gain)
    assert predicted == pytest.approx(measured, rel=0.15)
    # and the price of bandwidth: a wider loop feeds more of it back
    narrow, wide = design_loop(p, 1e-3, 1e-3, max_crossover_hz=8.0), design_loop(p, 1e-3, 1e-3)
    noise = [encoder_noise_torque(x.gains, x.discrete, res, p.torque_gain) for x in (narrow, d, wide)]
    assert noise[0] < 0.5 * noise[1] < 0.5 * noise[2]


def test_hand_transmission_passes_low_and_attenuates_high():
    assert hand.transmission(0.1) == pytest.approx(1.0, abs=1e-3)
    assert hand.transmission(500.0) < 0.1


def _device_with(name, bench):
    dev = load_device(name)
    data = yaml.safe_load(open(dev.path))
    data["bench"] = {**(data.get("bench") or {}), **bench}
    return load_device_data(data, dev.path)


def test_choose_crossover_lowers_the_loops_when_the_encoder_is_coarse():
    from igen_cli.sim.scenario import Scenario
    from igen_cli.sim.tune import tune
    coarse = tune(load_device("prototype"), Scenario(duration_s=1.5))
    c = coarse.crossover_choice
    assert c["widest"]["encoder_noise_rms_error"] > 3 * c["encoder_noise_rms_error"]
    assert c["crossover_cap_hz"] < 0.5 * c["widest"]["crossover_cap_hz"]
    assert c["predicted_rms_error"] < c["widest"]["predicted_rms_error"]
    assert coarse.success
    fine = tune(_device_with("prototype", {"motors": {"encoder_counts_per_rev": 10 ** 9}}),
                Scenario(duration_s=1.5), washout=coarse.washout)
    f = fine.crossover_choice
    assert f["encoder_noise_rms_error"] < 1e-3
    assert f["crossover_cap_hz"] > 2 * c["crossover_cap_hz"]


def test_tracking_response_is_what_the_loop_simulation_does():
    """1 - eps S(jw) (feed-forward short by eps plus PID) against the sample-by-sample loop on a sine."""
    from types import SimpleNamespace

    from igen_cli.control.loop_design import simulate_loop
    _, p, d = _gimbal_loop(wc_hz=8.0)
    Ts, f = 1e-3, 6.0
    t = np.arange(0, 4.0, Ts)
    q = 0.02 * np.sin(2 * np.pi * f * t)            # within the drive's 1 A (no clipping)
    dq = 0.02 * 2 * np.pi * f * np.cos(2 * np.pi * f * t)
    ddq = -(2 * np.pi * f) ** 2 * q
    tau_m = p.inertia_nominal_kg_m2 * ddq           # no coupling: the disturbance is zero
    ref = SimpleNamespace(t=t, q=q[:, None], dq=dq[:, None], ddq=ddq[:, None], tau_m=tau_m[:, None])
    out = simulate_loop(p, d.gains, ref, 0, 1e-3)[0]
    tail = slice(t.size // 2, None)
    basis = np.exp(-2j * np.pi * f * t[tail])
    measured = (out[tail] @ basis) / (q[tail] @ basis)
    predicted = d.tracking_response([f])[0]
    assert abs(measured - predicted) < 0.03     # the model leaves out the feed-forward's ZOH (1.7 % here)
    assert abs(1 - predicted) > 0.2 * FEEDFORWARD_SHORTFALL      # the shortfall shows at 6 Hz


def test_washout_wheels_return_to_the_runs_speed_not_the_design_speed(tmp_path):
    """A tuning designed at 500 rpm on a run at 1000 rpm: the bench holds the wheels at 1000 (it pulled
    them to 500), and the pre-check predicts with the same washout."""
    from _devices import untuned_device

    from igen_cli.bench.controller import BenchController
    from igen_cli.config.bench import bench_config
    dev = untuned_device(tmp_path, "prototype", "tuning:\n  motors:\n    flywheel1:\n      washout: {order: 1, "
                         "cutoff_hz: 0.5, nominal_speed_rpm: 500}\n    gimbal1:\n      washout: {order: 2, cutoff_hz: 0.5}\n")
    ctrl = BenchController(dev, 6.62e-3 * np.eye(3), bench_config(dev), wheel_speed_rad_s=104.72)
    k = dev.tree.motors.index("flywheel1")
    assert ctrl._wash[3][k] == pytest.approx(104.72)
    assert ctrl._wash[3][dev.tree.motors.index("gimbal1")] == 0.0
    w = ctrl.washout.at_wheel_speeds(np.full(len(dev.tree.motors), 5.0))
    assert all(f.nominal_rad_s == (5.0 if f.kind == "speed" else 0.0) for f in w.filters.values())


@pytest.mark.parametrize("name", ["prototype", "dgg", "flywheels"])
def test_built_in_devices_ship_igen_tunes_design(name, tmp_path):
    """devices/*.yaml carry the tuning igen tune designs for them today (stale gains fail here:
    re-run `igen tune devices/NAME.yaml --write`)."""
    from _devices import untuned_device

    from igen_cli.config.tuning import validate_tuning
    from igen_cli.sim.scenario import Scenario
    from igen_cli.sim.tune import schedule, tune
    dev = load_device(name)
    section = validate_tuning(dev)
    shipped = section["motors"]
    fresh = tune(untuned_device(tmp_path, name), Scenario())
    schedule(fresh, section["schedule"])          # the DGG's 2000-rpm design (igen tune --schedule-rpm 2000)
    assert fresh.success, fresh.failures
    assert set(shipped) == set(dev.tree.motors)
    assert section["wheel_speed_rpm"] == Scenario().wheel_speed_rpm
    designs = [(shipped, fresh)] + [(section["schedule"][rpm], fresh.schedule[rpm]) for rpm in section["schedule"]]
    for entries, result in designs:
        for m, lp in result.loops.items():
            c = entries[m]["controller"]
            assert (c["kp"], c["ki"], c["kd"]) == pytest.approx((lp.gains.kp, lp.gains.ki, lp.gains.kd), rel=1e-6), m
    for m in fresh.loops:
        assert (shipped[m]["washout"] is None) == (m not in fresh.washout.filters), m
    assert bool(section["schedule"]) == (name == "dgg")
