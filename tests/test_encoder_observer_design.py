"""The encoder observer's cut-off, designed per run (igen_cli/control/joint_observer.py, issue 9).

Measured on the simulated bench (20 s of eq. 9, seed 0, in band / full band against the true
torque): the DGG at 2000 rpm x0.5 4 Hz 1.8 / 20.5 %, 1 Hz 1.6 / 11.0 % (the 600-s map's one miss
was this point's worst 2-s window, 25.2 % full band); the flywheel concept at 500 rpm x0.5 4 Hz 0.9 /
6.1 %, 1 Hz 1.1 / 5.2 %, but with the drives' torque 15 % short 3.8 % (4 Hz) against 11.9 % (1 Hz) in
band: its wheels carry 7.9 times eq. (7)'s torque.
"""

import math

import numpy as np
import pytest

from igen_cli.bench.backends import bench_config
from igen_cli.bench.controller import BenchController
from igen_cli.bench.session import run_session
from igen_cli.control import joint_observer
from igen_cli.device import load_device
from igen_cli.sim.motion import AxisSine
from igen_cli.sim.scenario import Scenario


def _controller(name, rpm, ratio, cutoff_hz=None):
    dev = load_device(name)
    cfg = bench_config(dev, "sim")
    cfg = {**cfg, "encoder_observer": {**cfg["encoder_observer"], "cutoff_hz": cutoff_hz}}
    sc = Scenario().with_(wheel_speed_rpm=rpm, inertia_ratio=ratio)
    return BenchController(dev, sc.inertia(dev), cfg, wheel_speed_rad_s=rpm * np.pi / 30)


def test_the_cutoff_is_lowered_where_the_counts_dominate_and_kept_where_the_wheels_render():
    dgg = _controller("dgg", 2000, 0.5)
    assert dgg.cfg["encoder_observer"]["cutoff_hz"] == 1.0
    tried = {r["cutoff_hz"]: r for r in dgg.observer_choice["tried"]}
    # the DGG's wheel carries little of the rendered torque: the noise decides
    assert tried[4.0]["predicted_full_band_error"] > 2 * tried[1.0]["predicted_full_band_error"]
    assert tried[1.0]["of_which_model_error"] < 0.01
    fly = _controller("flywheels", 500, 0.5)
    assert fly.cfg["encoder_observer"]["cutoff_hz"] == 4.0
    tried = {r["cutoff_hz"]: r for r in fly.observer_choice["tried"]}
    # the flywheels' torque is the rendering: at 1 Hz a 10 % drive error would pass as ~11 % in band
    assert tried[1.0]["of_which_model_error"] > 0.08 > 0.01 > tried[4.0]["of_which_model_error"]
    # the gains the observer's design sees are the controller's (the PIDs are not re-tuned)
    np.testing.assert_array_equal(dgg.observer_gain, joint_observer.gains(1.0, dgg.dt))


def test_a_cutoff_in_the_section_is_the_one_used_and_wheels_at_rest_take_the_nominal():
    c = _controller("dgg", 2000, 0.5, cutoff_hz=3.0)
    assert c.cfg["encoder_observer"]["cutoff_hz"] == 3.0
    assert c.observer_choice == {"chosen_by": "bench.encoder_observer.cutoff_hz"}
    rest = _controller("dgg", 0, 1.0)
    assert rest.cfg["encoder_observer"]["cutoff_hz"] == joint_observer.NOMINAL_CUTOFF_HZ
    assert "no observed motor spins" in rest.observer_choice["chosen_by"]


def test_model_error_cost_is_what_the_observer_kernel_leaves_uncorrected():
    """Second route for the cost's factor ``|1 - O(f)|``: the compiled observer run on a motion the
    model predicts short by ``delta`` (a sine at ``f``) leaves ``|1 - O(f)| |delta|`` of it in its
    estimate's error."""
    dt, fc = 1e-3, 2.0
    for f in (0.4, 1.0, 3.0):
        t = np.arange(0, 20.0, dt)
        w = 2 * np.pi * f
        # the model predicts a wheel at a constant speed; the plant is ahead of it by delta
        q_true = 50.0 * t + 1e-3 * np.sin(w * t)
        v_true = 50.0 + 1e-3 * w * np.cos(w * t)
        obs = joint_observer.state([True], [1.0])
        g = joint_observer.gains(fc, dt)
        est = np.empty(t.size)
        pos, vel = np.empty(1), np.empty(1)
        for k in range(t.size):
            joint_observer.observe(obs, g, q_true[k:k + 1], v_true[k:k + 1], dt, k == 0, pos, vel)
            est[k] = pos[0]
            obs[2, 0] = 0.0                                               # the model's acceleration
        err = q_true - est
        tail = t > 10.0                                                   # past the start
        amp = math.sqrt(2 * np.mean(err[tail] ** 2))
        want = abs(1 - joint_observer.noise_response(fc, dt, [f])[0]) * 1e-3
        assert amp == pytest.approx(want, rel=0.03), f


def test_model_error_cost_weighs_the_observed_motors_torque_from_eq_6():
    """The cost against a hand computation at one frequency: the paper's motion is one sine, so
    the cost is ``|1 - O(f)|`` times the observed motors' rms torque (eq. 6, gimbals at home) over
    eq. (7)'s, both in band."""
    from igen_cli.model.compiled.renderer import FastRenderer
    from igen_cli.model.rendering import desired_torque
    dev = load_device("flywheels")
    Ia = 0.5 * np.asarray(dev.reference_inertia)
    n = dev.tree.n_motors
    w = np.full(n, 500 * np.pi / 30)
    motion = AxisSine()
    from igen_cli.control.rate_loop import spectrum_samples
    got = joint_observer.model_error_cost(dev, Ia, w, np.ones(n, bool), spectrum_samples(motion, 30.0, 200.0),
                                          (1.0, 4.0), 1e-3, 5.0, 1e-6)
    t = np.arange(0, 30.0, 1 / 200.0)
    om, dom = motion(t)
    tau_m = FastRenderer(dev.tree, Ia, threshold=None).render_one
    tau = np.array([tau_m(np.zeros(n), om[k], w, dom[k])[1] for k in range(0, t.size, 7)])
    des = desired_torque(Ia, om[::7], dom[::7])
    # the motion's second harmonic (Omega x h, Omega x I Omega) is in the band too: compare the
    # first-harmonic-dominated total within 15 %
    f = motion.frequency_hz
    for c, g in zip((1.0, 4.0), got):
        factor = abs(1 - joint_observer.noise_response(c, 1e-3, [f])[0])
        assert g == pytest.approx(factor * np.sqrt(np.mean(tau ** 2) * n) / np.sqrt(np.mean(np.sum(des ** 2, 1))),
                                  rel=0.15)


def test_the_dgg_at_2000_rpm_renders_its_full_band_with_the_designed_observer(tmp_path):
    """The 600-s map's one motors-sufficient miss (DGG 2000 rpm x0.5: 19.4 % full band, its worst
    2-s window 25.2 % against the 25 % tolerance) was the wheel encoder's quantization through the
    scheduled 22 Hz loops; with the designed cut-off its full band is near half."""
    dev = load_device("dgg")
    sc = Scenario(duration_s=10.0).with_(wheel_speed_rpm=2000, inertia_ratio=0.5)
    s = run_session(dev, sc, tmp_path / "auto", seed=0, csv=False).summary
    assert s["status"] == "ok", s["message"]
    assert s["estimator"]["encoder_observer"]["cutoff_hz"] == 1.0
    assert s["rendering"]["in_band_error"] < 0.03
    assert s["rendering"]["full_band_error"] < 0.14
    cfg = bench_config(dev, "sim")
    cfg = {**cfg, "encoder_observer": {**cfg["encoder_observer"], "cutoff_hz": 4.0}}
    forced = run_session(dev, sc, tmp_path / "4hz", seed=0, csv=False, config=cfg).summary
    assert forced["rendering"]["full_band_error"] > 1.5 * s["rendering"]["full_band_error"]
