"""The loop through the gyro (igen_cli/control/rate_loop.py): the linearised model against the
simulated bench, and the cut-off the bench chooses from it.

Measured on the simulated bench (DGG, 2.5 I_t, the hand still, 3 s; brief s5 ratefilter): at 2000
rpm the loop holds at 50 Hz, grows at 52.5 Hz (+1/s) and 57.5 Hz (+9/s), oscillating at 78.7 Hz at
60 Hz; with the 500-rpm loops (at 500 rpm, or at 2000 rpm without the schedule) it holds at 55-57.5
Hz and grows from 60-62.5 Hz. Along the paper's motion at 2000 rpm it rings at 72 Hz at 50 Hz and
holds at 45 and 40 Hz.
"""

import numpy as np
import pytest

from igen_cli.bench.backends import bench_config
from igen_cli.bench.controller import BenchController
from igen_cli.bench.session import run_session
from igen_cli.control.estimator import RateFilter, estimate_lag_s
from igen_cli.control.rate_loop import (DECAY_MARGIN_PER_S, choose_cutoff, closed_loop, design_lead, loop_modes,
                                        rendering_error)
from igen_cli.device import load_device
from igen_cli.sim.motion import AxisSine
from igen_cli.sim.scenario import Scenario


def _loop(rpm, ratio=2.5, **kw):
    dev = load_device("dgg")
    cfg = bench_config(dev, "sim")
    sc = Scenario().with_(wheel_speed_rpm=rpm, inertia_ratio=ratio)
    # the model leaves out the references' nutation damper (rate_loop's docstring): the bench's tick without it
    ctrl = BenchController(dev, sc.inertia(dev), {**cfg, "spinup_s": None, "omega_filter_hz": 50.0,
                                                  "nutation_damping": {**cfg["nutation_damping"], "mode": "off"}},
                           wheel_speed_rad_s=rpm * np.pi / 30)
    return dev, cfg, sc, ctrl


def _least_damped(rpm, cutoff, **kw):
    dev, cfg, sc, ctrl = _loop(rpm)
    return loop_modes(closed_loop(dev, sc.inertia(dev), cfg, ctrl.wheel_target, ctrl.pid.params,
                                  cutoff_hz=cutoff, **kw))[0]


def test_the_model_puts_the_loop_at_the_benchs_frequency_and_its_boundary():
    # 500 rpm: the bench holds at 55 Hz and grows at 60 Hz; the model's boundary lies between
    assert _least_damped(500, 55.0).growth_per_s < 0 < _least_damped(500, 60.0).growth_per_s
    # 2000 rpm (the scheduled loops): the bench holds at 50 Hz and grows at 52.5 (+1/s) and 57.5 Hz (+9/s)
    assert _least_damped(2000, 50.0).growth_per_s < 0 < _least_damped(2000, 55.0).growth_per_s
    assert _least_damped(2000, 57.5).growth_per_s == pytest.approx(9.0, abs=3.0)
    # 2000 rpm at 60 Hz: the bench oscillates at 78.7 Hz; the model's mode within 5 %
    assert _least_damped(2000, 60.0).frequency_hz == pytest.approx(78.7, rel=0.05)
    # at 50 Hz along the motion the bench rings at 72 Hz; the model's mode at rest within 5 %
    assert _least_damped(2000, 50.0).frequency_hz == pytest.approx(72.0, rel=0.05)
    # unstable at 70 Hz (the bench too), stable at 40 Hz (the bench too)
    assert _least_damped(2000, 70.0).growth_per_s > 0 > _least_damped(2000, 40.0).growth_per_s


def test_the_loop_is_the_rendered_delta_i_omega_dot():
    """Cutting the law's Omega_dot input (Delta I Omega_dot, the lead kept) removes the unstable
    mode; cutting Omega (the gyroscopic cancellation) or the lead does not."""
    grows = lambda paths: _least_damped(2000, 70.0, paths=paths).growth_per_s > 0   # noqa: E731
    assert grows(("omega", "omega_dot", "lead"))
    assert not grows(("omega", "lead"))
    assert grows(("omega_dot", "lead"))
    assert grows(("omega", "omega_dot"))


def test_the_chosen_cutoff_leaves_the_margin():
    dev, cfg, sc, ctrl = _loop(2000)
    c, rep = choose_cutoff(dev, sc.inertia(dev), cfg, ctrl.wheel_target, ctrl.pid.params)
    assert rep["met"] and c < 50.0           # the default 50 Hz does not leave 40/s at 2000 rpm, 2.5 I_t
    assert _least_damped(2000, c, lead_s=rep["lead_s"]).growth_per_s <= -DECAY_MARGIN_PER_S
    assert _least_damped(2000, 50.0).growth_per_s > -DECAY_MARGIN_PER_S


def test_the_dgg_at_2000_rpm_and_a_high_ratio_renders_with_the_chosen_cutoff(tmp_path):
    dev = load_device("dgg")
    sc = Scenario().with_(wheel_speed_rpm=2000.0, inertia_ratio=2.5, duration_s=3.0)
    r = run_session(dev, sc, tmp_path / "run", csv=False)
    s = r.summary
    assert s["estimator"]["cutoff_hz"] < 50.0 and s["estimator"]["cutoff"]["met"]
    assert s["status"] == "ok", s["message"]
    assert s["rendering"]["in_band_error"] < 0.10


def test_the_models_controller_tick_is_the_benchs():
    """The linearised controller is the bench's tick (BenchController.update) on the same state."""
    from types import SimpleNamespace as NS

    from igen_cli.control import joint_observer, rate_loop
    from igen_cli.model.dynamics import mass_matrix
    dev, cfg, sc, ctrl = _loop(2000)
    n = dev.tree.n_motors
    inv = joint_observer.free_inverse_inertia(mass_matrix(dev.tree, np.zeros(n)), ctrl.refl)
    tick = rate_loop._controller_tick(dev, sc.inertia(dev), ctrl.pid.params, ctrl.wheel, inv, ctrl.observer_gain,
                                      ctrl.refl, ctrl.filter, ctrl.omega_lead_s, ctrl.dt, rate_loop.PATHS)
    w = 2000 * np.pi / 30
    ctrl.t_cal = ctrl.t_render = 0.0
    ctrl.start(NS(position_rad=np.zeros(n)))
    rng = np.random.default_rng(1)
    x1, x2 = rng.normal(0, 1e-2, 3), rng.normal(0, 0.3, 3)
    ctrl.ref[0], ctrl.ref[1] = [0.01, -0.02, 0.3], [0.1, 0.2, w]
    ctrl.filter.x1, ctrl.filter.x2 = x1.copy(), x2.copy()
    ctrl.pid.started = True
    ctrl.pid.state[:] = rng.normal(0, 1e-4, (3, n))
    ctrl.observer[0:3] = [[0, 0, 0.3], [0, 0, w + 0.01], [0, 0, 0.5]]       # predicts 0.3 + w dt
    x = np.concatenate([x1, x2, ctrl.ref[0], ctrl.ref[1], ctrl.pid.state.ravel(), ctrl.observer[0:3].ravel()])
    ctrl._t_last = -ctrl.dt
    gyro, pos, vel = np.array([0.011, -0.003, 0.02]), np.array([0.0101, -0.0198, 0.5094]), np.array([0.1, 0.2, w])
    u = np.array([3e-3, -2e-3, 1e-3])          # the torque loop's correction, asked of the law on top of eq. 7
    ctrl._tl[2:5] = u
    cmd, row = ctrl.update(1e-9, NS(gyro_rad_s=gyro + ctrl.bias, seq=1),
                           NS(position_rad=pos, velocity_rad_s=vel, current_A=np.zeros(n)), None)
    y = tick(np.concatenate([x, gyro, pos, vel, u]))
    assert np.all(np.abs(cmd.torque_Nm) < ctrl.peak)             # not clipped: the model has no clamp
    np.testing.assert_allclose(y[-n - 3:-3], cmd.torque_Nm, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(y[6:6 + 2 * n], ctrl.ref.ravel(), rtol=1e-12)
    tau_des = row[[ctrl.columns.index(f"tau_des_{a}") for a in "xyz"]]
    np.testing.assert_allclose(y[-3:], tau_des, rtol=1e-12)


# --- the rendering error and the lead designed on it --------------------------------------------

AXIS = (2.0, 1.0, -2.0)


def _bench_in_band(tmp_path, lead_ms, rpm=2000.0, ratio=1.0, f_hz=1.0):
    """The simulated bench's in-band error against the true torque: DGG, an eq. 9 motion at
    ``f_hz`` (10 deg at 1 Hz, the same peak rate at other frequencies)."""
    dev = load_device("dgg")
    cfg = bench_config(dev, "sim")
    # the loop through the gyro alone: the F/T torque loop (igen_cli.control.torque_loop) would correct
    # the very error this model predicts
    cfg = {**cfg, "omega_lead_ms": lead_ms, "torque_loop": {**cfg["torque_loop"], "crossover_hz": None},
           "estimator": {"kind": "rate-filter"}}
    sc = Scenario().with_(wheel_speed_rpm=rpm, inertia_ratio=ratio, duration_s=4.0,
                          motion=AxisSine(axis=AXIS, amplitude_rad=np.radians(10.0 / f_hz), frequency_hz=f_hz))
    s = run_session(dev, sc, tmp_path / f"lead{lead_ms:g}-{f_hz:g}Hz", config=cfg, csv=False).summary
    assert s["status"] == "ok", s["message"]
    return s["rendering"]["judges"]["true_torque"]["in_band_error"]


@pytest.mark.parametrize("f_hz, leads", [(1.0, (5.0, 6.0, 6.9, 7.5)), (2.0, (5.0, 6.9))])
def test_the_models_rendering_error_is_the_benchs(tmp_path, f_hz, leads):
    """Second route for :func:`rendering_error`: the bench's in-band error on a 1 and a 2 Hz motion,
    at leads on both sides of the best, within 0.5 points (the bench's noise and its 4 s transient;
    measured: model 4.5 / 0.7 / 4.7 / 7.5 %, bench 4.7 / 1.0 / 4.7 / 7.6 % at 1 Hz; 7.9 / 6.7 %
    against 7.7 / 6.4 % at 2 Hz)."""
    dev, cfg, sc, ctrl = _loop(2000, ratio=1.0)
    for lead_ms in leads:
        model = closed_loop(dev, sc.inertia(dev), cfg, ctrl.wheel_target, ctrl.pid.params, cutoff_hz=50.0,
                            lead_s=lead_ms * 1e-3)
        predicted = rendering_error(model, sc.inertia(dev), [f_hz], axis=AXIS)[0]
        assert _bench_in_band(tmp_path, lead_ms, f_hz=f_hz) == pytest.approx(predicted, abs=0.005), lead_ms


def test_the_hand_enters_as_the_exact_sampled_response():
    """:func:`hand_input` against its definition, ``int_0^dt expm(A_c (dt - r)) B_c exp(s r) dr``,
    integrated by 16-point Gauss-Legendre (a matrix exponential per node: the second route to the
    closed form ``(z I - A_d) (s I - A_c)^-1 B_c``)."""
    from scipy.linalg import expm

    from igen_cli.control.rate_loop import hand_input
    dev, cfg, sc, ctrl = _loop(2000, ratio=1.0)
    model = closed_loop(dev, sc.inertia(dev), cfg, ctrl.wheel_target, ctrl.pid.params, cutoff_hz=50.0)
    Ac, Bc, _ = model.hand[:3]
    npz, dt = Ac.shape[0], model.dt
    x, wts = np.polynomial.legendre.leggauss(16)
    r, wts = (x + 1) * dt / 2, wts * dt / 2
    for f in (0.2, 1.0, 5.0, 40.0):
        s = 2j * np.pi * f
        quad = sum(w * expm(Ac * (dt - ri)) @ Bc * np.exp(s * ri) for ri, w in zip(r, wts))
        G = hand_input(model, f)
        np.testing.assert_allclose(G[:npz], quad, rtol=1e-7, atol=1e-10 * np.abs(quad).max())
        assert not G[npz:].any()                 # the hand moves the plant only


def test_the_designed_lead_is_the_benchs_best_and_not_the_estimates_lag(tmp_path):
    """DGG at 2000 rpm and I_t: the estimate is 6.9 ms old, the loop's timing takes ~0.9 ms of
    it back (design_lead's docstring); the bench renders best at the designed lead."""
    dev, cfg, sc, ctrl = _loop(2000, ratio=1.0)
    lead, why = design_lead(dev, sc.inertia(dev), cfg, ctrl.wheel_target, ctrl.pid.params, 50.0)
    lag = estimate_lag_s(RateFilter(50.0, 1e-3), cfg)
    assert why["lead"].startswith("designed") and why["estimate_lag_ms"] == pytest.approx(lag * 1e3)
    assert 0.5e-3 < lag - lead < 1.3e-3
    best = _bench_in_band(tmp_path, lead * 1e3)
    assert best < 0.5 * _bench_in_band(tmp_path, lag * 1e3)
    assert best < _bench_in_band(tmp_path, lead * 1e3 - 0.5) and best < _bench_in_band(tmp_path, lead * 1e3 + 0.5)


def test_the_lead_follows_the_rules_where_there_is_nothing_to_design():
    dev, cfg, sc, ctrl = _loop(2000, ratio=1.0)
    args = (dev, sc.inertia(dev))
    # set in the device file: taken as it is
    assert design_lead(*args, {**cfg, "omega_lead_ms": 4.2}, ctrl.wheel_target, ctrl.pid.params, 50.0)[0] == pytest.approx(4.2e-3)
    # no wheel momentum: no lead (the orbit drift, estimator.omega_lead_s)
    assert design_lead(*args, cfg, 0 * ctrl.wheel_target, ctrl.pid.params, 50.0)[0] == 0.0
    # where the model's minimum is flat (the prototype at rest), the estimate's lag
    pdev = load_device("prototype")
    psc = Scenario().with_(wheel_speed_rpm=2000.0, inertia_ratio=1.0)
    pcfg = bench_config(pdev, "sim")
    pctrl = BenchController(pdev, psc.inertia(pdev), {**pcfg, "omega_filter_hz": 50.0}, wheel_speed_rad_s=2000 * np.pi / 30)
    lead, why = design_lead(pdev, psc.inertia(pdev), pcfg, pctrl.wheel_target, pctrl.pid.params, 50.0)
    assert lead == pytest.approx(estimate_lag_s(RateFilter(50.0, 1e-3), pcfg)) and why["lead"].startswith("the estimate")


def test_an_unstable_cut_off_keeps_the_lag_and_the_report_says_so():
    """At 60 Hz the DGG's loop at 2000 rpm grows (above): no frequency response to design on."""
    dev, cfg, sc, ctrl = _loop(2000)
    lead, why = design_lead(dev, sc.inertia(dev), cfg, ctrl.wheel_target, ctrl.pid.params, 60.0)
    assert lead == pytest.approx(estimate_lag_s(RateFilter(60.0, 1e-3), cfg)) and "unstable" in why["lead"]
    c, rep = choose_cutoff(dev, sc.inertia(dev), cfg, ctrl.wheel_target, ctrl.pid.params, choices=(60.0,))
    assert c == 60.0 and not rep["met"] and rep["growth_per_s"] > 0 and len(rep["tried"]) == 1


def test_a_set_cut_off_is_reported_with_its_margin(tmp_path):
    dev = load_device("dgg")
    cfg = {**bench_config(dev, "sim"), "omega_filter_hz": 45.0}
    sc = Scenario().with_(wheel_speed_rpm=2000.0, inertia_ratio=1.0)
    ctrl = BenchController(dev, sc.inertia(dev), cfg, wheel_speed_rad_s=2000 * np.pi / 30)
    rep = ctrl.rate_filter_choice
    assert rep["chosen by"].startswith("bench.omega_filter_hz") and [t["cutoff_hz"] for t in rep["tried"]] == [45.0]
    assert ctrl.filter.cutoff_hz == 45.0 and ctrl.lead_design["lead"].startswith("designed")
    assert ctrl.omega_lead_s == pytest.approx(rep["tried"][0]["lead_ms"] * 1e-3)


def test_igen_run_says_which_lead_and_why(tmp_path):
    from click.testing import CliRunner

    from igen_cli.commands.main import cli
    out = CliRunner().invoke(cli, ["run", "dgg", "--wheel-rpm", "2000", "--inertia-ratio", "1", "--duration", "1",
                                   "--out", str(tmp_path / "r")])
    assert out.exit_code == 0, out.output
    line = next(ln for ln in out.output.splitlines() if "Omega lead (ms)" in ln)
    assert "designed (the estimate's lag 6.90)" in line and " 5.98" in line
    import json
    est = json.loads((tmp_path / "r" / "summary.json").read_text())["estimator"]
    assert est["lead"]["lead"].startswith("designed") and est["omega_lead_ms"] == pytest.approx(5.98, abs=0.01)
    assert est["cutoff"]["chosen by"] == "igen_cli.control.rate_loop.choose_cutoff" and est["cutoff"]["met"]
