"""Null-space steering (issue 10): ``q_ddot += (I - M12^+ M12) z`` for a redundant device, in the numpy
reference and the compiled law (they agree, also through the bench's one-state kernel), leaves the
user's torque of eq. (5) unchanged, and its gains are designed from the device, not tuned; and a
short synthetic hand motion renders ``ok`` on each built-in device with ``--washout auto``."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from _motions import vigorous_hand, write_igen_csv
from _trees import ALL_TREES
from _devices import untuned_text
from igen_cli.commands.main import cli
from igen_cli.control.steering import Steering, design_null_space
from igen_cli.device import load_device
from igen_cli.errors import IgenError
from igen_cli.model import dynamics, rendering
from igen_cli.model.compiled import FastRenderer
from igen_cli.model.compiled.kernels import _render_one

# One pytest-xdist worker runs this whole file (``--dist loadgroup``, pyproject.toml): the kernels
# generated for each tree and steering (3-9 s each to compile on a cold cache) are compiled once, not
# by both workers at once when two tests of one tree go to different workers.
pytestmark = pytest.mark.xdist_group("null_space")

NS = dict(ns_gain=2.0e3, ns_damping=6.0)


def _states(n, seed=0, count=30):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-1.0, 1.0, (count, n)), rng.normal(size=(count, 3)), rng.normal(size=(count, n)) * 30,
            rng.normal(size=(count, 3)) * 5)


def _redundant(name):
    if name == "prototype":
        dev = load_device("prototype")
        return dev.tree, 1.5 * np.asarray(dev.reference_inertia)
    tree = ALL_TREES[name]()            # the invented prototype: unbalanced halves, off-centre bodies
    return tree, np.diag([9e-3, 8e-3, 1e-2])


@pytest.mark.parametrize("name", ["prototype", "offset_mass"])
@pytest.mark.parametrize("sr", [{}, dict(sr_threshold=0.15, sr_damping=0.1)])
def test_null_space_numpy_and_compiled_agree(name, sr, backend):
    tree, Ia = _redundant(name)
    q, w, qd, dw = _states(tree.n_motors)
    ref = rendering.render(tree, q, w, qd, dw, Ia, None, **sr, **NS)
    off = rendering.render(tree, q, w, qd, dw, Ia, None, **sr)
    assert np.abs(ref.q_ddot - off.q_ddot).max() > 1e-3 * np.abs(off.q_ddot).max()   # the term is there
    got = backend.render(tree, q, w, qd, dw, Ia, None, **sr, **NS)
    scale = np.abs(ref.q_ddot).max()
    np.testing.assert_allclose(got.q_ddot, ref.q_ddot, rtol=1e-7, atol=1e-8 * scale)
    np.testing.assert_allclose(got.tau_m, ref.tau_m, rtol=1e-7, atol=1e-8 * np.abs(ref.tau_m).max())
    # the bench's reference step reads the same packed parameters (kernels._sr)
    fr = FastRenderer(tree, Ia, threshold=None, **sr, **NS)
    for k in (0, 7, 20):
        out = _render_one(fr._ti, fr._tf, q[k].copy(), w[k].copy(), qd[k].copy(), dw[k].copy(), fr._buf)
        np.testing.assert_allclose(out[:tree.n_motors], ref.q_ddot[k], rtol=1e-7, atol=1e-8 * scale)


@pytest.mark.parametrize("name", ["prototype", "offset_mass"])
def test_null_space_leaves_the_users_torque_of_eq5_unchanged(name, backend):
    """eq. (5) by the reference's Newton-Euler route at the steered accelerations: the same user's
    torque as without the term (and eq. 7's, the exact law), while the motor torques change."""
    tree, Ia = _redundant(name)
    q, w, qd, dw = _states(tree.n_motors, seed=1)
    on = backend.render(tree, q, w, qd, dw, Ia, None, **NS)
    off = backend.render(tree, q, w, qd, dw, Ia, None)
    tau_on = dynamics.inverse_dynamics(tree, q, w, qd, dw, on.q_ddot)
    tau_off = dynamics.inverse_dynamics(tree, q, w, qd, dw, off.q_ddot)
    scale = np.abs(on.tau_des).max()
    np.testing.assert_allclose(tau_on[..., :3], tau_off[..., :3], atol=1e-11 * scale)
    np.testing.assert_allclose(tau_on[..., :3], on.tau_des, atol=1e-10 * scale)
    np.testing.assert_allclose(tau_on[..., 3:], on.tau_m, atol=1e-10 * np.abs(on.tau_m).max())
    assert np.abs(on.tau_m - off.tau_m).max() > 1e-6 * np.abs(off.tau_m).max()


def test_the_prototypes_null_space_is_its_flywheel_halves_counter_rotation():
    """Why null-space motion cannot steer the prototype away from gimbal lock: the free motion has no
    gimbal component, the measure does not change along it (designed gradient gain 0), and the
    damping alone brings the halves to a common speed: z = -k (q_dot_3 - q_dot_4)/2 (0, 0, 1, -1)."""
    dev = load_device("prototype")
    tree = dev.tree
    Ia = 1.5 * np.asarray(dev.reference_inertia)
    gain, damping, curvature = design_null_space(tree)
    assert gain == 0.0 and curvature == 0.0 and damping == pytest.approx(2 * np.pi)
    q = np.array([0.3, 0.7, 1.0, -2.0])
    w, dw = np.array([0.5, -1.0, 2.0]), np.array([3.0, 1.0, -2.0])
    qd = np.array([1.0, -2.0, 60.0, 40.0])
    on = rendering.render(tree, q, w, qd, dw, Ia, None, ns_damping=damping)
    off = rendering.render(tree, q, w, qd, dw, Ia, None)
    expected = -damping * (qd[2] - qd[3]) / 2 * np.array([0.0, 0.0, 1.0, -1.0])
    np.testing.assert_allclose(on.q_ddot - off.q_ddot, expected, atol=1e-9 * np.abs(expected).max())


def test_null_space_gains_are_designed_from_the_devices_curvature():
    tree = ALL_TREES["offset_mass"]()
    gain, damping, c = design_null_space(tree, f_hz=0.5, zeta=1.0)
    assert c > 0 and gain == pytest.approx((2 * np.pi * 0.5) ** 2 / c) and damping == pytest.approx(2 * np.pi)
    assert design_null_space(load_device("dgg").tree) == (0.0, 0.0, 0.0)          # 3 motors: no null space
    st = Steering.designed(load_device("prototype"))
    assert st.null_space and st.describe()["null_space"]["ns_damping_per_s"] == pytest.approx(2 * np.pi)
    assert Steering.designed(load_device("flywheels")).describe()["null_space"] is None


def test_null_space_keys_are_read_and_checked(tmp_path):
    st = Steering.from_section({"sr_threshold": 0.05, "ns_gain_rad2_per_s2": 10, "ns_damping_per_s": 3})
    assert st.renderer_args() == {"sr_threshold": 0.05, "sr_damping": rendering.DEFAULT_SR_DAMPING,
                                  "ns_gain": 10.0, "ns_damping": 3.0}
    with pytest.raises(IgenError, match="ns_damping"):
        Steering(ns_damping=-1.0)
    with pytest.raises(IgenError, match="unknown"):
        Steering.from_section({"ns_gian": 1.0})
    text = untuned_text("prototype")
    text += ("tuning:\n  motors:\n    gimbal1: {washout: {order: 2, cutoff_hz: 0.5}}\n"
             "  steering: {sr_threshold: 0.05, ns_damping_per_s: -2}\n")
    path = tmp_path / "proto.yaml"
    path.write_text(text)
    res = CliRunner().invoke(cli, ["simulate", str(path), "--washout", "--duration", "0.2", "--out",
                                   str(tmp_path / "out")])
    assert res.exit_code == 1 and "tuning.steering.ns_damping_per_s" in res.output, res.output
    ok = path.read_text().replace("ns_damping_per_s: -2", "ns_damping_per_s: 4")
    path.write_text(ok)
    res = CliRunner().invoke(cli, ["simulate", str(path), "--washout", "--duration", "0.2", "--rate", "200",
                                   "--out", str(tmp_path / "out"), "--json"])
    assert res.exit_code in (0, 21), res.output
    assert json.loads(res.stdout)["steering"]["null_space"] == {"ns_gain_rad2_per_s2": 0.0, "ns_damping_per_s": 4.0}


@pytest.mark.parametrize("device", ["flywheels", "dgg", "prototype"])
def test_a_short_synthetic_hand_motion_renders_ok(device, tmp_path):
    """``--washout auto`` and nothing else, 1.5 x the reference inertia, 8 s of a synthetic hand
    motion (tests/_motions.py, rms 0.2 rad/s per axis, peaks 0.6-0.7 rad/s: the prototype's gimbal 2
    turns 2.8 x the hand's rotation about its axis within +-60 deg, so a livelier hand at 1.5 x is
    beyond it, docs/real-motions.md): ``ok``, in band (0.5-5 Hz) within 10 %."""
    t, w = vigorous_hand(8.0, seed=5, rms_rad_s=0.2)
    log = write_igen_csv(tmp_path / "hand.csv", t, w)
    res = CliRunner().invoke(cli, ["simulate", device, "--motion-csv", str(log), "--inertia-ratio", "1.5",
                                   "--washout", "auto", "--out", str(tmp_path / "out"), "--json"])
    s = json.loads(res.stdout)
    assert res.exit_code == 0, (s["status"], s.get("message"), s.get("verdict"))
    assert s["status"] == "ok" and s["t_end_s"] == pytest.approx(t[-1], abs=0.01)
    assert s["verdict"]["band_0p5_5hz_error"] < 0.10
    assert s["washout_design"]["feasible"] and s["washout_design"]["simulations"] >= 1
    # no washout when eq. 8 alone stays inside the limits (the flywheels: no range, wheels far from
    # their speed limit), else the scan
    assert (s["washout_design"]["cutoffs_hz"] == {}) == (s["washout_design"]["candidates"][0]["feasible"])


def test_matched_start_gives_the_rendered_bodys_momentum():
    """``--washout auto`` starts the motors so that the device's momentum is ``I_a Omega(0)`` (plus the
    wheels' spin): ``M11 Omega(0) + M12 dq = I_a Omega(0)``; zero for a motion starting at rest."""
    from igen_cli.control.washout_design import matched_start
    from igen_cli.sim.motion import AxisSine
    from igen_cli.sim.scenario import Scenario
    dev = load_device("prototype")
    t, w = vigorous_hand(4.0, seed=2, rms_rad_s=0.5)
    import os
    import tempfile

    from igen_cli.sim.motion import SampledMotion
    with tempfile.TemporaryDirectory() as d:
        motion = SampledMotion.from_csv(write_igen_csv(os.path.join(d, "h.csv"), t, w))
    sc = Scenario().with_(motion=motion, duration_s=motion.duration, inertia_ratio=1.5)
    extra = matched_start(dev, sc)
    q0, dq0 = sc.with_(initial_rates_rad_s=extra).initial_state(dev.tree)
    _, nominal = sc.initial_state(dev.tree)
    M = dynamics.mass_matrix(dev.tree, q0)
    w0 = motion(0.0)[0]
    np.testing.assert_allclose(M[:3, :3] @ w0 + M[:3, 3:] @ (dq0 - nominal), sc.inertia(dev) @ w0, atol=1e-12)
    assert np.abs(dq0 - nominal).max() > 0.1
    at_rest = AxisSine(axis=(0, 1, 0), amplitude_rad=0.5, frequency_hz=0.4, phase_rad=np.pi / 2)   # Omega(0) = 0
    assert max(abs(v) for v in matched_start(dev, Scenario().with_(motion=at_rest)).values()) < 1e-12


def test_washout_auto_says_a_motion_too_large_for_the_device_after_every_common_cutoff():
    """The scan tries every common cutoff from the highest down (feasibility is not monotonic: at
    3 rad/s rms this motion breaks a limit at 0.3 Hz and above and at 0.06 Hz and below, not at
    0.17 or 0.1 Hz, score 0.13, where the scan stopped at the first and said it could not be done);
    at 5 rad/s rms every one breaks a limit, each given up where it does, and the design says so
    (after the no-washout trial, which drifts into gimbal lock here)."""
    from igen_cli.sim.washout import design_for_motion
    from igen_cli.sim.motion import SampledMotion
    from igen_cli.sim.scenario import Scenario
    import os
    import tempfile
    t, w = vigorous_hand(4.0, seed=1, rms_rad_s=5.0)
    with tempfile.TemporaryDirectory() as d:
        motion = SampledMotion.from_csv(write_igen_csv(os.path.join(d, "h.csv"), t, w))
    dev = load_device("dgg")
    sc = Scenario().with_(motion=motion, duration_s=motion.duration, inertia_ratio=1.5, rate_hz=200)
    calls = []
    d = design_for_motion(dev, sc, Steering(), progress=lambda done, total: calls.append((done, total)))
    assert not d.feasible and [c["stage"] for c in d.candidates] == ["none"] + ["common"] * 9
    assert all(c["status"] == "stopped" for c in d.candidates[2:])      # given up early, all but the top
    assert "keeps every motor inside its limits" in d.message
    assert calls[-1] == (10, 10)
    # and why: what the motion's band alone asks of the motors (the full model, no washout)
    assert d.band_need is not None and d.band_need["windows"] >= 2
    assert ("asks beyond the motors" in d.message) == bool([s for s in d.band_need["shortfalls"]
                                                            if s["kind"] in ("travel", "speed")])
