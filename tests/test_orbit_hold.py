"""The orbit hold (issue 9, igen_cli/control/orbit_hold.py, docs/explanation/estimation.md).

Without wheel momentum eq. (8) leaves the gimbals on a neutral orbit which a motion enclosing area
in attitude walks across orbits (tests/test_orbit_drift.py). The hold pulls the gimbal references
toward eq. (8)'s configuration of the frame's attitude: the kernel's configuration is the orbit
along one fixed axis, the hold stops the walk of a quadrature component in the reduced model, and
on the simulated bench the prototype at 0 rpm x0.5 holds the 600 s that it lost at 437.9 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from igen_cli.model.compiled.entries import kernel as tree_kernel
from igen_cli.bench.session import run_session
from igen_cli.config.bench import bench_config
from igen_cli.control import orbit_hold as oh_mod
from igen_cli.control.reference import advance_reference
from igen_cli.device import load_device
from igen_cli.model.fast import FastRenderer
from igen_cli.sim.motion import AxisSine
from igen_cli.sim.precheck import FADE_IN_S, fade_in
from igen_cli.sim.scenario import Scenario


def _hat(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _held_motion(t, eps, amplitude_deg=60.0, f=0.4):
    """Body rates of the attitude ``exp(theta u + eps theta_q v)``: eq. (9)'s axis ``u`` swung by
    ``A sin`` (faded in), plus ``eps`` of it about a perpendicular ``v`` in quadrature: the attitude
    stays bounded (as the bench's hand holds it) while the path encloses area."""
    base = AxisSine()
    u = np.array(base.axis, float) / np.linalg.norm(base.axis)
    v = np.cross(u, [0.0, 0.0, 1.0])
    v /= np.linalg.norm(v)
    s = np.asarray(fade_in(t, FADE_IN_S)[0])
    a = np.radians(amplitude_deg)
    phi = (s * a * np.sin(2 * np.pi * f * t))[:, None] * u + (s * eps * a * np.cos(2 * np.pi * f * t))[:, None] * v
    dphi = np.gradient(phi, t, axis=0)
    w = np.empty_like(phi)
    for k in range(t.size):
        p = phi[k]
        th, P = np.linalg.norm(p), _hat(p)
        J = (np.eye(3) - 0.5 * P if th < 1e-8 else
             np.eye(3) - (1 - np.cos(th)) / th ** 2 * P + (th - np.sin(th)) / th ** 3 * P @ P)
        w[k] = J @ dphi[k]
    return w, np.gradient(w, t, axis=0)


def _reduced(duration_s, eps, hold_T):
    """The prototype's references (0 rpm, 0.5 I_t) along :func:`_held_motion`, the hold on
    (``hold_T``) or off (None): the gimbals' (min, max) over the first and the last 10 s (deg)."""
    dev = load_device("prototype")
    n = dev.tree.n_motors
    r = FastRenderer(dev.tree, Scenario().with_(inertia_ratio=0.5).inertia(dev), threshold=None).warmup()
    dt = 1e-3
    t = np.arange(int(duration_s / dt)) * dt
    w, dw = _held_motion(t, eps)
    ref, out, wash = np.zeros((2, n)), np.empty(2 * n + 4), np.zeros((5, n))
    oh = oh_mod.fresh(n, [0, 1], hold_T, every=250, steps=8, jump=50)
    q = np.empty((t.size, 2))
    law = tree_kernel("law", r._ti, r._tf, n)
    for k in range(t.size):
        advance_reference(r._ti, r._tf, ref, w[k], dw[k], wash, t[k], dt, r._buf, out, 0.0, law=law)
        oh_mod.orbit_hold_step(oh, r._ti, r._tf, law, r._buf, ref, w[k], dw[k], dt)
        q[k] = ref[0, :2]
    x = np.degrees(q)
    first, last = x[t < 10.0], x[t > duration_s - 10.0]
    return np.r_[first.min(0), first.max(0)], np.r_[last.min(0), last.max(0)], oh


def test_the_attitudes_configuration_is_the_orbit_along_one_fixed_axis():
    """Along a rotation about one fixed axis the geodesic is the path: ``G(R)`` is the law's own
    configuration (the hold's error stays small, so it corrects nearly nothing)."""
    start, end, oh = _reduced(20.0, 0.0, 20.0)
    n = 4
    err = np.degrees(oh[oh_mod.OH_BASE + 3 * n:oh_mod.OH_BASE + 3 * n + 2])
    assert np.all(np.abs(err) < 0.3)
    np.testing.assert_allclose(end, start, atol=0.5)


def test_the_hold_stops_the_walk_of_an_enclosed_area():
    """0.5 % of the swing in quadrature, 60 s: without the hold the gimbals' orbit walks by
    degrees; with it (the default 20 s) it stays within a fraction of one."""
    start, end, _ = _reduced(60.0, 0.005, None)
    walk = np.abs(end - start).max()
    start_h, end_h, _ = _reduced(60.0, 0.005, oh_mod.DEFAULT_TIME_CONSTANT_S)
    held = np.abs(end_h - start_h).max()
    assert walk > 3.0
    assert held < 0.25 * walk


@pytest.mark.parametrize("rpm, on", [(0.0, True), (500.0, False)])
def test_auto_holds_only_without_wheel_momentum(rpm, on):
    dev = load_device("prototype")
    oh, note = oh_mod.for_run(bench_config(dev, "sim")["orbit_hold"], np.array([0, 0, rpm, rpm]),
                              np.array([0, 1]), 4, 1e-3)
    assert note["on"] is on and bool(oh[oh_mod.OH_ON] != 0.0) is on
    oh, note = oh_mod.for_run({"mode": "off"}, np.zeros(4), np.array([0, 1]), 4, 1e-3)
    assert not note["on"] and not oh.any()
    oh, note = oh_mod.for_run(bench_config(dev, "sim")["orbit_hold"], np.zeros(4), np.array([0, 1]), 4, 1e-3,
                              periodic=False)
    assert not note["on"] and "not periodic" in note["reason"] and not oh.any()


def test_auto_leaves_a_hand_log_alone(tmp_path):
    """Along a hand's own motion the attitude's configuration is no orbit the gimbals are near:
    the hold pulled the DGG at 0 rpm x1.5 on the phone log into a divergence at 6.0 s (ok without)."""
    from _motions import vigorous_hand
    from igen_cli.sim.motion import SampledMotion
    t, w = vigorous_hand(duration_s=3.0, seed=1)
    sc = Scenario().with_(motion=SampledMotion(t, w, source="hand"), wheel_speed_rpm=0.0, inertia_ratio=1.0,
                          duration_s=1.0)
    s = run_session(load_device("dgg"), sc, tmp_path / "r", seed=0, csv=False).summary
    assert not s["bench"]["orbit_hold"]["on"] and "not periodic" in s["bench"]["orbit_hold"]["reason"]


def test_the_prototype_at_rest_holds_600_s_on_the_bench(tmp_path):
    """The issue's point: 0 rpm x0.5, seed 0, reached gimbal 2's range at 437.9 s without the hold."""
    dev = load_device("prototype")
    sc = Scenario().with_(wheel_speed_rpm=0.0, inertia_ratio=0.5, duration_s=600.0)
    s = run_session(dev, sc, tmp_path / "r", seed=0, csv=False).summary
    assert s["status"] == "ok", s["message"]
    assert s["bench"]["orbit_hold"]["on"]
    assert s["motors"]["gimbal2"]["max_angle_deg"] < 55.0
    assert s["rendering"]["in_band_error"] < 0.01 and s["rendering"]["full_band_error"] < 0.05
