"""Steering (issue 10): the singularity-robust inverse (numpy and compiled agree, exact away from the
singularity, bounded at it), ``--washout auto`` keeps the gimbals in range on a motion with net
rotation, and ``igen tune`` reports its progress."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from _devices import untuned_text
from igen_cli.commands.main import cli
from igen_cli.control.steering import Steering
from igen_cli.device import load_device
from igen_cli.errors import IgenError
from igen_cli.model import dynamics, rendering
from igen_cli.model.compiled import FastRenderer
from igen_cli.model.compiled.kernels import _render_one
from igen_cli.sim.motion import AxisSine, SampledMotion
from igen_cli.sim.scenario import Scenario
from igen_cli.sim.simulate import simulate

SR = dict(sr_threshold=0.15, sr_damping=0.1)


def _states(tree, seed=0, count=40, near_lock=10):
    """Random states, the first ``near_lock`` of them within 1e-3 rad of gimbal 2 at 90 deg."""
    rng = np.random.default_rng(seed)
    n = tree.n_motors
    q = rng.uniform(-1.2, 1.2, (count, n))
    q[:near_lock, 1] = np.pi / 2 + rng.normal(scale=1e-3, size=near_lock)
    return q, rng.normal(size=(count, 3)), rng.normal(size=(count, n)) * 30, rng.normal(size=(count, 3)) * 5


@pytest.mark.parametrize("name", ["dgg", "prototype"])
def test_sr_inverse_numpy_and_compiled_agree(name, backend):
    dev = load_device(name)
    tree = dev.tree
    q, w, qd, dw = _states(tree)
    Ia = 1.5 * np.asarray(dev.reference_inertia)
    ref = rendering.render(tree, q, w, qd, dw, Ia, None, **SR)
    got = backend.render(tree, q, w, qd, dw, Ia, None, **SR)
    np.testing.assert_allclose(got.q_ddot, ref.q_ddot, rtol=1e-7, atol=1e-7 * np.abs(ref.q_ddot).max())
    np.testing.assert_allclose(got.tau_m, ref.tau_m, rtol=1e-7, atol=1e-7 * np.abs(ref.tau_m).max())
    # the one-state kernel the bench's reference step calls reads the same packed parameters
    fr = FastRenderer(tree, Ia, threshold=None, **SR)
    for k in (0, 1, 20):
        out = _render_one(fr._ti, fr._tf, q[k].copy(), w[k].copy(), qd[k].copy(), dw[k].copy(), fr._buf)
        np.testing.assert_allclose(out[:tree.n_motors], ref.q_ddot[k], rtol=1e-7,
                                   atol=1e-7 * np.abs(ref.q_ddot[k]).max())


def test_sr_inverse_is_exact_away_from_the_singularity(backend):
    dev = load_device("dgg")
    tree = dev.tree
    q, w, qd, dw = _states(tree, seed=1, near_lock=0)
    q[:, 1] = np.clip(q[:, 1], -0.8, 0.8)                   # well inside: measure > sr_threshold
    Ia = 1.5 * np.asarray(dev.reference_inertia)
    exact = backend.render(tree, q, w, qd, dw, Ia, None)
    assert exact.measure.min() > SR["sr_threshold"]
    damped = backend.render(tree, q, w, qd, dw, Ia, None, **SR)
    if backend.name == "compiled":
        # two kernels: the steering's sign is part of the structure the compiled backend generates a
        # kernel for (compiled.specialise), and fastmath may sum the two in other orders
        np.testing.assert_allclose(damped.q_ddot, exact.q_ddot, rtol=1e-14, atol=1e-14 * np.abs(exact.q_ddot).max())
    else:
        np.testing.assert_array_equal(damped.q_ddot, exact.q_ddot)


def test_sr_inverse_is_bounded_at_the_singularity(backend):
    """At gimbal lock the exact law is non-finite or huge; the damped one obeys
    ``|q_ddot| <= |rhs| / (2 lambda)`` and its torque error is the damped part of eq. 8's rhs."""
    dev = load_device("dgg")
    tree = dev.tree
    q = np.array([[0.3, np.pi / 2, 0.0]])
    w, qd, dw = np.array([[1.0, -2.0, 0.5]]), np.array([[0.5, 0.2, 52.0]]), np.array([[3.0, 1.0, -4.0]])
    Ia = 1.5 * np.asarray(dev.reference_inertia)
    r = backend.render(tree, q, w, qd, dw, Ia, None, **SR)
    assert np.isfinite(r.q_ddot).all()
    M = dynamics.mass_matrix(tree, q)
    b = dynamics.bias(tree, q, w, qd)
    rhs = r.tau_des - np.einsum("...ij,...j->...i", M[:, :3, :3], dw) - b[:, :3]
    M12 = M[0, :3, 3:]
    x = 1.0 - r.measure[0] / SR["sr_threshold"]
    lam = SR["sr_damping"] * np.sqrt(np.trace(M12 @ M12.T)) * min(max(x, 0.0), 1.0)
    assert lam > 0
    assert np.linalg.norm(r.q_ddot[0]) <= np.linalg.norm(rhs[0]) / (2 * lam) * (1 + 1e-9)
    exact = rendering.render(tree, q, w, qd, dw, Ia, None)
    assert not np.all(np.abs(exact.q_ddot) < 1e3 * np.abs(r.q_ddot).max())


def test_steering_parameters_are_checked():
    with pytest.raises(IgenError, match="sr_threshold"):
        Steering(sr_threshold=1.5)
    with pytest.raises(IgenError, match="unknown"):
        Steering.from_section({"sr_treshold": 0.1})
    with pytest.raises(ValueError):
        FastRenderer(load_device("dgg").tree, np.eye(3) * 1e-3, sr_threshold=-1.0)


def test_steering_lets_simulate_cross_gimbal_lock():
    """The exact law stops singular; with the robust inverse the same run completes and its
    residuals (against the damped law, by the independent Newton-Euler route) stay tiny."""
    dev = load_device("dgg")
    sc = Scenario().with_(motion=AxisSine(axis=(0, 1, 0), amplitude_rad=np.radians(120), frequency_hz=0.4),
                          inertia_ratio=1.5, duration_s=1.0, rate_hz=200)
    exact = simulate(dev, sc)
    assert exact.status == "singular"
    steered = simulate(dev, sc, steering=Steering())
    assert steered.status == "ok" and steered.t[-1] == pytest.approx(1.0)
    assert steered.measure.min() < 0.01                     # it went through gimbal lock
    assert steered.residuals["rendering"] < 1e-8
    assert steered.residuals["torque_deviation"] > 0.1     # and says what that cost against eq. 7
    assert steered.steering["singularity_robust_inverse"]["sr_threshold"] == rendering.DEFAULT_SR_THRESHOLD


def _net_rotation_log(path, duration_s=6.0, rate_hz=200.0):
    """A hand turning steadily (a net rotation of ~1.7 rad about y) with a shake on top."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    w = np.column_stack([0.8 * np.sin(2 * np.pi * 1.3 * t), 0.3 + 0.9 * np.sin(2 * np.pi * 0.9 * t + 1),
                         0.6 * np.sin(2 * np.pi * 2.1 * t + 2)])
    np.savetxt(path, np.column_stack([t, w]), delimiter=",", header="t,wx,wy,wz", comments="", fmt="%.10g")
    return path


def test_washout_auto_keeps_gimbals_in_range_with_net_rotation(tmp_path):
    log = _net_rotation_log(tmp_path / "turn.csv")
    dev = load_device("prototype")
    motion = SampledMotion.from_csv(log)
    sc = Scenario().with_(motion=motion, duration_s=motion.duration, inertia_ratio=1.5, rate_hz=200)
    bare = simulate(dev, sc)
    home = sc.initial_state(dev.tree)[0]
    ranges = {m: dev.actuators[m].range_rad for m in ("gimbal1", "gimbal2")}
    drift = (not bare.success) or any(np.abs(bare.q[:, k] - home[k]).max() > ranges[m]
                                      for k, m in enumerate(ranges))
    assert drift, "the motion must drive the exact law out of range (else the test proves nothing)"
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["simulate", "prototype", "--motion-csv", str(log), "--inertia-ratio", "1.5",
                                   "--rate", "200", "--washout", "auto", "--out", str(out), "--json"])
    s = json.loads(res.stdout)
    assert s["washout_design"]["feasible"], s["washout_design"]
    assert s["t_end_s"] == pytest.approx(motion.duration, abs=0.01)
    import csv
    rows = list(csv.DictReader(open(out / "timeseries.csv")))
    for k, m in enumerate(ranges):
        col = f"q{k + 1}"                                  # timeseries.csv: q1..qn in motor order
        peak = max(abs(float(r[col]) - home[k]) for r in rows)
        assert peak < ranges[m], (m, np.degrees(peak))
    assert s["steering"]["singularity_robust_inverse"]["sr_threshold"] > 0
    assert "band_0p5_5hz_error" in s["verdict"]


def _tuned_dgg(tmp_path, steering=None):
    from pathlib import Path
    text = untuned_text("dgg")
    text += ("tuning:\n  motors:\n    gimbal1: {washout: {order: 2, cutoff_hz: 0.5}}\n"
             "    gimbal2: {washout: {order: 2, cutoff_hz: 0.5}}\n")
    if steering:
        text += "  steering: " + steering + "\n"
    path = tmp_path / "dgg-tuned.yaml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("steering, expected", [(None, None), ("{sr_threshold: 0.2}", 0.2)])
def test_washout_flag_alone_keeps_its_meaning(tmp_path, steering, expected):
    """``--washout`` alone: the tuning: section's washout (no design), and its steering entry if any."""
    dev = _tuned_dgg(tmp_path, steering)
    res = CliRunner().invoke(cli, ["simulate", dev, "--washout", "--duration", "0.3", "--rate", "200",
                                   "--out", str(tmp_path / "out"), "--json"])
    assert res.exit_code in (0, 21), res.output
    s = json.loads(res.stdout)
    assert "washout_design" not in s
    assert s["washout"]["gimbal1"]["cutoff_hz"] == 0.5
    if expected is None:
        assert "steering" not in s
    else:
        assert s["steering"]["singularity_robust_inverse"]["sr_threshold"] == expected


def test_steering_entry_is_validated(tmp_path):
    res = CliRunner().invoke(cli, ["simulate", _tuned_dgg(tmp_path, "{sr_threshold: 2}"), "--washout",
                                   "--duration", "0.3", "--out", str(tmp_path / "out")])
    assert res.exit_code == 1 and "tuning.steering.sr_threshold" in res.output, res.output


def test_tune_reports_progress_per_simulation():
    from igen_cli.sim.tune import tune
    dev = load_device("prototype")
    sc = Scenario().with_(duration_s=0.5, inertia_ratio=1.5, wheel_speed_rpm=0, rate_hz=200)
    calls = []
    tune(dev, sc, progress=lambda text, done=None, total=None: calls.append((text, done, total)))
    counted = [c for c in calls if c[1] is not None]
    assert counted and [c[1] for c in counted] == list(range(1, len(counted) + 1))
    assert all(c[2] >= 1 for c in counted)
    assert any(c[0].startswith("loop") for c in calls)


def test_bench_reference_step_gets_the_robust_inverse_through_the_packed_tree():
    """``advance_reference`` (the bench's RK4 tick) takes the renderer's ``ti, tf``: the robust
    inverse packed there bounds its step at gimbal lock, where the exact law's step blows up."""
    from igen_cli.control.reference import advance_reference
    dev = load_device("dgg")
    tree = dev.tree
    n = tree.n_motors
    Ia = 1.5 * np.asarray(dev.reference_inertia)
    w, dw = np.array([1.0, -2.0, 0.5]), np.array([3.0, 1.0, -4.0])
    steps = {}
    for name, sr in (("exact", {}), ("robust", SR)):
        fr = FastRenderer(tree, Ia, threshold=None, **sr)
        ref = np.array([[0.3, np.pi / 2, 0.0], [0.5, 0.2, 52.0]])
        out = np.empty(2 * n + 4)
        advance_reference(fr._ti, fr._tf, ref, w, dw, np.zeros((5, n)), 0.0, 1e-3, fr._buf, out)
        steps[name] = out[:n]
    assert np.isfinite(steps["robust"]).all()
    assert np.abs(steps["robust"]).max() < 1e6
    assert not (np.isfinite(steps["exact"]).all() and np.abs(steps["exact"]).max() < 1e6)
