"""The compiled DOP853 (igen_cli/sim/compiled_ode.py) against scipy's, its reference (issue 14 part 4).

Both integrate eq. (8) with the same algorithm and tolerances, so every run must agree to the
integration tolerance: status, stop time, peaks, residuals, the sampled trajectories. No time is
asserted.
"""

import dataclasses

import numpy as np
import pytest

from _motions import vigorous_hand
from igen_cli.control.steering import Steering
from igen_cli.control.washout import default_washout
from igen_cli.device import load_device
from igen_cli.errors import IgenError
from igen_cli.sim import compiled_ode
from igen_cli.sim.motion import AxisSine, SampledMotion, SineSum, _pp_into, _sines_into, sine_terms
from igen_cli.sim.scenario import Scenario
from igen_cli.sim.simulate import compiled_applies, simulate

DEVICES = ("dgg", "prototype", "flywheels")


@pytest.fixture(scope="module")
def devices():
    return {name: load_device(name) for name in DEVICES}


def both(device, scenario, **kw):
    a = simulate(device, scenario, engine="scipy", **kw)
    b = simulate(device, scenario, engine="compiled", **kw)
    assert a.stats["integrator"] == "scipy DOP853" and b.stats["integrator"] == "compiled DOP853"
    return a, b


def agree(a, b, rel=1e-6):
    """Same status, stop, samples; peaks and trajectories to ``rel`` of their scale."""
    assert a.status == b.status, (a.message, b.message)
    assert a.t.size == b.t.size
    np.testing.assert_array_equal(a.t, b.t)
    for name in ("q", "dq", "ddq", "tau_m", "tau_des"):
        x, y = getattr(a, name), getattr(b, name)
        scale = max(np.abs(x).max(initial=0.0), 1e-12)
        assert np.abs(x - y).max(initial=0.0) <= rel * scale, name
    pa, pb = a.peaks(), b.peaks()
    for m, entry in pa["motors"].items():
        for k, v in entry.items():
            assert pb["motors"][m][k] == pytest.approx(v, rel=rel, abs=1e-9), (m, k)
    assert set(a.residuals) == set(b.residuals)
    for k in a.residuals:
        # the residuals are rounding-level or tolerance-level numbers: the same order of magnitude
        assert b.residuals[k] <= 10 * a.residuals[k] + 1e-12, k
    if a.failure:
        assert b.failure["t_s"] == pytest.approx(a.failure["t_s"], rel=rel, abs=1e-9)


@pytest.mark.parametrize("name", DEVICES)
def test_paper_scenario_agrees_with_scipy(devices, name):
    a, b = both(devices[name], Scenario().with_(duration_s=1.5))
    assert b.success and b.residuals["rendering"] < 1e-9 and b.residuals["energy"] < 1e-6
    agree(a, b)
    # the same steps: only the dense outputs of steps without an output sample are skipped
    assert b.stats["nfev"] <= a.stats["nfev"]


@pytest.mark.parametrize("name", DEVICES)
def test_with_washout_agrees_with_scipy(devices, name):
    dev = devices[name]
    sc = Scenario().with_(duration_s=1.5, wheel_speed_rpm=800.0)
    w = default_washout(dev, sc, cutoff_hz=0.3, wheel_order=2)   # order-2 wheels: the ramp (uses t)
    a, b = both(dev, sc, washout=w)
    assert b.washout == a.washout and "washout_torque_deviation" in b.residuals
    agree(a, b)
    # and the washout acts: without it the motors move differently
    c = simulate(dev, sc, engine="compiled")
    assert np.abs(c.q - b.q).max() > 1e-6


def test_singular_stop_agrees_with_scipy(devices):
    sc = Scenario().with_(wheel_speed_rpm=0.0, inertia_kg_m2=0.0, initial_angles_rad={"gimbal2": np.radians(80)})
    a, b = both(devices["dgg"], sc)
    assert a.status == b.status == "singular"
    assert b.message.startswith("stopped at t = ") and "near a singular configuration" in b.message
    assert b.failure["measure"] == pytest.approx(sc.singularity_threshold, rel=1e-6)
    assert b.failure["t_s"] - b.t[-1] < 1.0 / sc.rate_hz
    agree(a, b, rel=1e-5)


def test_initially_singular(devices):
    sc = Scenario().with_(initial_angles_rad={"gimbal2": np.radians(90)})
    a, b = both(devices["dgg"], sc)
    assert a.status == b.status == "singular" and b.t.size == 1 and b.failure["t_s"] == 0.0


def test_steering_agrees_with_scipy(devices):
    # through the gimbal lock with the singularity-robust inverse: no stop, the damped law
    sc = Scenario().with_(wheel_speed_rpm=0.0, inertia_kg_m2=0.0, initial_angles_rad={"gimbal2": np.radians(80)},
                          duration_s=1.5)
    a, b = both(devices["dgg"], sc, steering=Steering())
    assert b.success and b.steering == a.steering and "torque_deviation" in b.residuals
    agree(a, b, rel=1e-5)


def test_sines_and_csv_motion_agree_with_scipy(devices, tmp_path):
    motion = SineSum((AxisSine((1, 0, 0), 0.3, 0.5), AxisSine((0, 1, 1), 0.2, 1.1, 0.4)))
    a, b = both(devices["flywheels"], Scenario().with_(motion=motion, duration_s=1.0))
    agree(a, b)
    t, w = vigorous_hand(duration_s=4.0, seed=3)
    log = SampledMotion(t, w, source="hand")
    for name in ("dgg", "prototype"):
        sc = Scenario().with_(motion=log, duration_s=3.0, inertia_ratio=1.0)
        a, b = both(devices[name], sc, washout=default_washout(devices[name], sc, cutoff_hz=0.5))
        agree(a, b, rel=1e-5)


def test_replay_uses_the_compiled_dense_output(devices):
    dev = devices["dgg"]
    sc = Scenario().with_(duration_s=0.6)
    a, b = both(dev, sc, replay=True)
    assert b.replay["status"] == a.replay["status"] == "ok"
    assert b.replay["omega_error"] < 1e-6 and b.replay["q_error_rad"] < 1e-6


def test_dense_solution_matches_the_samples(devices):
    dev = devices["prototype"]
    sc = Scenario().with_(duration_s=0.5)
    from igen_cli.sim.simulate import RenderingLaw, output_grid
    law = RenderingLaw(dev.tree, sc.inertia(dev))
    q0, dq0 = sc.initial_state(dev.tree)
    grid = output_grid(sc.duration_s, sc.rate_hz)
    run = compiled_ode.integrate(law.fast, compiled_ode.pack_motion(sc.motion), None, np.concatenate([q0, dq0]),
                                 sc.duration_s, sc.rtol, sc.atol, sc.singularity_threshold, True, grid,
                                 keep_dense=True, chunk=7)     # many chunks: the driver's continuation
    assert run.status == "ok" and run.rows == grid.size and run.t_reached == sc.duration_s
    np.testing.assert_allclose(run.sol(grid).T, run.Y, rtol=0, atol=1e-12)
    k = int(np.argmin(np.abs(grid - 0.25)))
    np.testing.assert_allclose(run.sol(float(grid[k])), run.Y[k], rtol=0, atol=1e-12)
    assert run.sol.ts[0] == 0.0 and run.sol.ts[-1] == sc.duration_s


def test_progress_is_reported(devices):
    seen = []
    simulate(devices["flywheels"], Scenario().with_(duration_s=1.0), progress=seen.append, engine="compiled")
    assert seen and seen[-1] == pytest.approx(1.0) and seen == sorted(seen)


def test_engine_choice(devices):
    assert compiled_applies(Scenario())
    radau = Scenario().with_(method="Radau", duration_s=0.2, rtol=1e-6, atol=1e-9)
    assert not compiled_applies(radau)
    r = simulate(devices["flywheels"], radau)
    assert r.stats["integrator"] == "scipy Radau" and r.success
    with pytest.raises(IgenError, match="compiled integrator"):
        simulate(devices["flywheels"], radau, engine="compiled")
    with pytest.raises(IgenError, match="unknown integrator engine"):
        simulate(devices["flywheels"], Scenario(), engine="fast")

    class Odd:     # a motion without a compiled twin: scipy's path
        def __call__(self, t):
            return AxisSine()(t)

        def describe(self):
            return {"type": "odd"}

    assert not compiled_applies(Scenario().with_(motion=Odd()))


def test_motion_twins_match_the_python_motions():
    t = np.linspace(-0.3, 3.7, 57)
    for motion in (AxisSine(), AxisSine((0.3, -1, 2), 0.7, 2.3, 0.9),
                   SineSum((AxisSine((1, 0, 0), 0.3, 0.5), AxisSine((0, 1, 1), 0.2, 1.1, 0.4)))):
        U, amp, freq, phase = sine_terms(motion)
        w_ref, dw_ref = motion(t)
        for k, tk in enumerate(t):
            w, dw = np.empty(3), np.empty(3)
            _sines_into(float(tk), U, amp, freq, phase, w, dw)
            np.testing.assert_allclose(w, w_ref[k], rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(dw, dw_ref[k], rtol=1e-13, atol=1e-12)
    tt, ww = vigorous_hand(duration_s=3.0, seed=1)
    log = SampledMotion(tt + 5.0, ww)      # a log that does not start at 0: the motion's t0 offset
    ts = np.linspace(0.0, log.duration, 301)
    w_ref, dw_ref = log(ts)                 # scipy's PPoly
    for k, tk in enumerate(ts):
        w, dw = np.empty(3), np.empty(3)
        _pp_into(float(tk) + log.t0, log._breaks, log._c, log._dc, w, dw)
        np.testing.assert_allclose(w, w_ref[k], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(dw, dw_ref[k], rtol=1e-12, atol=1e-9)


def test_faded_motion_twin_and_run_agree_with_scipy(devices):
    """The bench's motion (faded in from rest, what every pre-check integrates) has a compiled twin:
    ``_motion_at`` on the packed motion is ``FadedMotion`` sample for sample (through the fade, at
    its end and after), and the run agrees with scipy's stepper along it."""
    from igen_cli.sim.compiled_ode import _motion_at
    from igen_cli.sim.precheck import FadedMotion
    tt, ww = vigorous_hand(duration_s=3.0, seed=2)
    for inner in (AxisSine((0.3, -1, 2), 0.7, 2.3, 0.9), SampledMotion(tt, ww)):
        faded = FadedMotion(inner, 0.4)
        packed = compiled_ode.pack_motion(faded)
        assert packed is not None and packed[-1] == 0.4
        ts = np.r_[np.linspace(0.0, 0.6, 61), 0.4, 2.5]
        w_ref, dw_ref = faded(ts)
        for k, tk in enumerate(ts):
            w, dw = np.empty(3), np.empty(3)
            _motion_at(float(tk), packed, w, dw)
            np.testing.assert_allclose(w, w_ref[k], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(dw, dw_ref[k], rtol=1e-12, atol=1e-9)
    sc = Scenario().with_(motion=FadedMotion(AxisSine()), duration_s=1.0, inertia_ratio=1.5, wheel_speed_rpm=1000.0)
    a, b = both(devices["prototype"], sc)
    agree(a, b)


def test_sweep_point_is_the_simulate_run(devices):
    """A sweep point integrates alone with the compiled DOP853: its peaks are simulate's, exactly;
    the first point of the batch carries the proofs (the others none), in the sweep's stats."""
    from igen_cli.sim.sweep import frange, sweep
    dev = devices["dgg"]
    sc = Scenario().with_(duration_s=0.5)
    res = sweep([dev], sc, frange(0.5, 2.0, 0.5), 5.11e-3, jobs=1)
    assert res.success
    for p, r in zip(res.points, res.results):
        run = simulate(dev, dataclasses.replace(sc, inertia_kg_m2=p.ratio * 5.11e-3, inertia_ratio=None))
        for m, entry in run.peaks()["motors"].items():
            for k, v in entry.items():
                assert r.motors[m][k] == v, (p.ratio, m, k)
    checked = [r for r in res.results if r.residuals]
    assert len(checked) == res.stats["checked_points"] == 1
    assert checked[0].residuals["rendering"] < 1e-9 and checked[0].residuals["energy"] < 1e-6
    assert res.stats["max_residuals"] == checked[0].residuals


def test_no_reference_samples_same_outputs_no_proofs(devices):
    """reference_samples=0 (a sweep's unchecked point): the same outputs, no residuals claimed;
    with a washout its torque deviation (an output, not a proof) stays."""
    dev = devices["dgg"]
    sc = Scenario().with_(duration_s=0.5, wheel_speed_rpm=800.0)
    for w in (None, default_washout(dev, sc, cutoff_hz=0.3, wheel_order=2)):
        full = simulate(dev, sc, washout=w)
        bare = simulate(dev, sc, washout=w, reference_samples=0)
        for name in ("t", "q", "dq", "ddq", "tau_m", "tau_des", "measure"):
            np.testing.assert_array_equal(getattr(bare, name), getattr(full, name), err_msg=name)
        np.testing.assert_allclose(bare.tau_a, full.tau_a, rtol=0, atol=1e-9 * np.abs(full.tau_a).max())
        assert bare.peaks() == full.peaks() and bare.stats["reference_samples"] == 0
        if w is None:
            assert bare.residuals == {} and "rendering" in full.residuals
        else:
            assert set(bare.residuals) == {"torque_deviation", "washout_torque_deviation"}
            assert bare.residuals["torque_deviation"] == pytest.approx(full.residuals["torque_deviation"], rel=1e-6)


def test_spot_reference_residuals(devices):
    """reference_samples: the numpy reference at a few samples; the peaks from every sample."""
    dev = devices["dgg"]
    full = simulate(dev, Scenario().with_(duration_s=1.0))
    spot = simulate(dev, Scenario().with_(duration_s=1.0), reference_samples=50)
    assert spot.stats["reference_samples"] == 50 and "reference_samples" not in full.stats
    assert spot.peaks() == full.peaks()
    np.testing.assert_allclose(spot.tau_a, full.tau_a, rtol=0, atol=1e-9 * np.abs(full.tau_a).max())
    assert spot.residuals["rendering"] < 1e-9 and spot.residuals["energy"] == pytest.approx(
        full.residuals["energy"], rel=1e-3, abs=1e-12)


def test_cli_summary_says_which_integrator_ran_and_where_the_time_went(tmp_path):
    import json

    from click.testing import CliRunner

    from igen_cli.commands.main import cli
    out = CliRunner().invoke(cli, ["simulate", "flywheels", "--out", str(tmp_path), "--json", "--duration", "0.5"],
                             catch_exceptions=False)
    assert out.exit_code == 0
    s = json.loads(out.stdout)
    assert s["stats"]["integrator"] == "compiled DOP853"
    t = s["timing"]
    assert t["simulated_s"] == pytest.approx(0.5) and t["integrator"] == "compiled DOP853"
    parts = t["washout_design_s"] + t["integrate_s"] + t["evaluate_s"] + t["replay_s"] + t["verdict_and_output_s"]
    assert 0 < parts <= t["total_s"] * (1 + 1e-9)
    assert t["x_realtime"] == pytest.approx(t["simulated_s"] / t["total_s"])
    assert t["process_s"] >= t["total_s"] and t["x_realtime_process"] == pytest.approx(t["simulated_s"] / t["process_s"])
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["timing"] == t
    radau = CliRunner().invoke(cli, ["simulate", "flywheels", "--out", str(tmp_path), "--json", "--duration", "0.2",
                                     "--method", "Radau"], catch_exceptions=False)
    assert json.loads(radau.stdout)["stats"]["integrator"] == "scipy Radau"


def test_washout_and_steering_together_along_a_log(devices):
    """What --washout auto runs: the damped law plus a washout along a hand motion."""
    t, w = vigorous_hand(duration_s=3.5, seed=5)
    sc = Scenario().with_(motion=SampledMotion(t, w, source="hand"), duration_s=3.0, inertia_ratio=1.5)
    dev = devices["dgg"]
    a, b = both(dev, sc, washout=default_washout(dev, sc, cutoff_hz=0.5), steering=Steering())
    assert b.success and b.stats["reference_samples"] == 2500
    agree(a, b, rel=1e-5)
