"""The control ring's one copy of each algorithm against a straightforward reference (issue 12).

Each compiled piece (numba) is compared with a plain-Python or numpy transcription of its equation,
tick for tick, so the bench and ``igen tune`` run exactly what the readable form says."""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from igen_cli.bench.controller import _feedback
from igen_cli.control import joint_observer
from igen_cli.control.estimator import GyroBias, OmegaEstimator, RateFilter
from igen_cli.control.loop_design import simulate_loop
from igen_cli.control.pid import DiscretePID, Pid, PIDGains, pid_update
from igen_cli.control.plant import MotorPlant
from igen_cli.control.washout import MotorWashout, Washout, restoring_term


def test_compiled_pid_update_is_the_reference_pid_exactly():
    rng = np.random.default_rng(1)
    for g in (PIDGains(3.0, 20.0, 0.05, 2e-3, 1e-3, 1.0), PIDGains(40.0, 900.0, 0.3, 5e-4, 5e-4, math.inf)):
        ref = DiscretePID(g)
        e_prev = integral = deriv = 0.0
        for e in rng.normal(0.2, 1.0, 500):
            u, _, integral, deriv = pid_update(e, e_prev, integral, deriv, g.kp, g.ki, g.kd, g.Tf, g.Ts,
                                               g.output_limit)
            e_prev = e
            assert u == ref.step(e)                                  # bit for bit, saturation included


def test_bench_pid_takes_its_first_error_as_the_previous_one():
    g = PIDGains(2.0, 5.0, 0.1, 1e-3, 1e-3, 10.0)
    pid, ref = Pid.from_gains(g), DiscretePID(g)
    ref.last_error = 0.7                          # no derivative kick on the first tick
    assert pid(np.array([0.7]))[0] == ref.step(0.7)
    for e in (0.1, -0.4, 2.0):
        assert pid(np.array([e]))[0] == ref.step(e)


def _loop_reference(plant, gains, ref, k, delay_s):
    """simulate_loop written out in plain Python with the reference PID (same discretization), the
    drive getting the bench's feed-forward (short by FEEDFORWARD_SHORTFALL) plus the PID, clipped."""
    from scipy.signal import cont2discrete

    from igen_cli.control.loop_design import FEEDFORWARD_SHORTFALL, disturbance, feedforward_demand, initial_state
    Ts = gains.Ts
    Ad, Bd, *_ = cont2discrete(plant.state_space(plant.joint_inertia()), Ts, method="zoh")
    m = int(math.floor(delay_s / Ts + 1e-9))
    frac = delay_s / Ts - m
    d = disturbance(plant, ref, k)
    r = ref.q[:, k] - ref.q[0, k]
    x, hist, integral0 = initial_state(plant, ref, k, Ts, delay_s)
    hist = list(hist)
    pid = DiscretePID(gains)
    pid.integral = integral0
    ff = (1 - FEEDFORWARD_SHORTFALL) * feedforward_demand(plant, ref, k)
    angle = []
    for j in range(r.size):
        hist = [x[0]] + hist[:-1]
        y = (1 - frac) * hist[m] + frac * hist[m + 1]
        u = min(max(pid.step(r[j] - y) + ff[j], -gains.output_limit), gains.output_limit)
        angle.append(x[0])
        x = Ad @ x + Bd @ np.array([u, d[j]])
    return np.array(angle) + ref.q[0, k]


def test_loop_simulation_runs_the_reference_pid():
    from types import SimpleNamespace
    plant = MotorPlant("m", "current", 0.03, 1.0, 1e-4, 10.0, 0.8, 1e-5, 2e-4, 1e-4, 3e-4, (), (), 1.0, 24.0)
    t = np.arange(0, 0.3, 1e-3)
    q = np.c_[0.2 * np.sin(2 * np.pi * 3 * t)]
    ref = SimpleNamespace(t=t, q=q, dq=np.gradient(q, t, axis=0), ddq=np.gradient(np.gradient(q, t, axis=0), t, axis=0),
                          tau_m=1e-3 * np.cos(t)[:, None])
    g = PIDGains(30.0, 300.0, 0.4, 1e-3, 1e-3, 0.5)
    for delay in (0.0, 1.5e-3):
        angle = simulate_loop(plant, g, ref, 0, delay)[0]
        np.testing.assert_allclose(angle, _loop_reference(plant, g, ref, 0, delay), rtol=1e-12, atol=1e-12)


def _washout():
    return Washout(("g", "w1", "w2"), {
        "g": MotorWashout("g", "angle", 2, 0.3, 0.6, home_rad=0.2),
        "w1": MotorWashout("w1", "speed", 1, 0.1, nominal_rad_s=50.0),
        "w2": MotorWashout("w2", "speed", 2, 0.05, 0.8, home_rad=-0.1, nominal_rad_s=-30.0)})


def test_washout_restoring_term_is_the_section_v_law():
    """-k_q (q - q_home - v_nom t) - k_v (q_dot - v_nom) with (k_q, k_v) = (w^2, 2 z w) or (0, w)."""
    wo = _washout()
    rng = np.random.default_rng(2)
    q, qd, t = rng.normal(size=(7, 3)), rng.normal(size=(7, 3)) * 40, rng.uniform(0, 5, 7)
    w = 2 * np.pi * np.array([0.3, 0.1, 0.05])
    kq, kv = np.array([w[0] ** 2, 0.0, w[2] ** 2]), np.array([2 * 0.6 * w[0], w[1], 2 * 0.8 * w[2]])
    qref = np.array([0.2, 0.0, -0.1]) + np.array([0.0, 0.0, -30.0]) * t[:, None]
    expected = -kq * (q - qref) - kv * (qd - np.array([0.0, 50.0, -30.0]))
    np.testing.assert_allclose(wo.restoring(q, qd, t), expected, rtol=1e-13, atol=1e-12)
    G = wo.gains
    for i in range(7):                     # the scalar compiled for the bench's kernel: the same numbers
        got = [restoring_term(q[i, k], qd[i, k], t[i], *G[:, k]) for k in range(3)]
        assert got == list(wo.restoring(q[i], qd[i], t[i]))


def test_bench_kernel_leaves_the_references_and_adds_the_feed_forward():
    n, dt = 3, 1e-3
    rng = np.random.default_rng(3)
    ref = rng.normal(size=(2, n))
    ddq, tau_ff, pos = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
    refl = np.array([0.1, 0.2, 0.3])
    limits = np.array([refl, np.full(n, np.inf), np.full(n, np.inf), np.full(n, np.inf), np.zeros(n)])
    pid = Pid(np.ones(n), np.zeros(n), np.zeros(n), np.full(n, 1e-3), dt, np.full(n, np.inf))
    work, out = ref.copy(), np.zeros((5, n))
    obs = joint_observer.state(np.zeros(n, bool), np.ones(n))             # nothing observed: the readings
    code, _ = _feedback(work, ddq, tau_ff, pos, np.zeros(n), obs, joint_observer.gains(4.0, dt), limits,
                        pid.params, pid.state, dt, True, out)
    assert code == 0
    np.testing.assert_array_equal(work, ref)
    np.testing.assert_allclose(out[0], tau_ff + refl * ddq, rtol=1e-15)
    np.testing.assert_allclose(out[1], out[0] + (ref[0] - pos), rtol=1e-14)   # kp = 1, no ki/kd


@pytest.mark.parametrize("hz, dt", [(50.0, 1e-3), (20.0, 5e-4), (200.0, 1e-4)])
def test_rate_filter_is_the_exact_zoh_discretization(hz, dt):
    w, z = 2 * np.pi * hz, 0.7071
    big = np.zeros((3, 3))
    big[:2, :2] = [[0.0, 1.0], [-w * w, -2 * z * w]]
    big[1, 2] = w * w
    E = expm(big * dt)
    f = RateFilter(hz, dt)
    np.testing.assert_allclose(f.Ad, E[:2, :2], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(f.Bd, E[:2, 2], rtol=1e-12, atol=1e-12)
    assert isinstance(f, OmegaEstimator) and f.delay_s == pytest.approx(2 * z / w - dt / 2, rel=2e-3)
    f.reset(np.array([0.1, 0.2, 0.3]))
    y = np.array([1.0, -1.0, 0.5])
    x1, x2 = np.array([0.1, 0.2, 0.3]), np.zeros(3)
    for _ in range(5):
        x1, x2 = E[0, 0] * x1 + E[0, 1] * x2 + E[0, 2] * y, E[1, 0] * x1 + E[1, 1] * x2 + E[1, 2] * y
        om, dom = f.update(y)
    np.testing.assert_allclose(om, x1, rtol=1e-12)
    np.testing.assert_allclose(dom, x2 / f.derivative_gain, rtol=1e-12)   # read at unit gain


@pytest.mark.parametrize("hz, dt", [(50.0, 1e-3), (20.0, 5e-4), (200.0, 1e-4)])
def test_rate_filter_derivative_has_unit_gain(hz, dt):
    """The sampled derivative of the held-input filter reads a ramp (1 - (w dt)^2 / 12) low; the
    filter corrects it: a ramp's slope and a slow sine's derivative come out at gain 1 (issue 9:
    0.82 % low at 50 Hz / 1 kHz slid the prototype's gimbals out of range at 0 rpm)."""
    f = RateFilter(hz, dt)
    assert f.derivative_gain == pytest.approx(1 - (2 * np.pi * hz * dt) ** 2 / 12, rel=5e-5)
    f.reset(np.zeros(3))
    for k in range(int(0.5 / dt)):
        om, dom = f.update(np.array([1.0, -2.0, 0.5]) * k * dt)
    np.testing.assert_allclose(dom, [1.0, -2.0, 0.5], rtol=1e-9)
    # and Omega trails the newest sample by delay_s (2 zeta / w - dt / 2: the held sample's half period less)
    np.testing.assert_allclose(om, np.array([1.0, -2.0, 0.5]) * ((k * dt) - f.delay_s), rtol=1e-9, atol=1e-12)
    f0, n = 0.4, int(8 / dt)                     # 2 periods of eq. 9 at 0.4 Hz after 3 s of settling
    t = np.arange(n) * dt
    f.reset(np.zeros(3))
    d = np.empty(n)
    for k in range(n):
        d[k] = f.update(np.full(3, np.sin(2 * np.pi * f0 * t[k])))[1][0]
    m = t >= 3.0
    amp = 2 * abs(np.sum(d[m] * np.exp(-2j * np.pi * f0 * t[m]))) / m.sum()
    assert amp / (2 * np.pi * f0) == pytest.approx(1.0, abs=2e-4)


def test_gyro_bias_is_the_mean_at_rest():
    b = GyroBias()
    samples = np.random.default_rng(4).normal(size=(50, 3))
    for s in samples:
        bias = b.add(s)
    np.testing.assert_allclose(bias, samples.mean(0), rtol=1e-12)


def test_joint_observer_is_the_textbook_predictor_corrector_with_a_double_pole_at_its_cutoff():
    dt, fc, n = 1e-3, 4.0, 2
    g = joint_observer.gains(fc, dt)
    p = np.exp(-2 * np.pi * fc * dt)
    # the error dynamics' matrix [[1 - l1, (1 - l1) dt], [-l2, 1 - l2 dt]] has the double eigenvalue p
    A = np.array([[1 - g[0], (1 - g[0]) * dt], [-g[1], 1 - g[1] * dt]])
    np.testing.assert_allclose(np.linalg.eigvals(A), [p, p], rtol=1e-6)
    obs = joint_observer.state([True, False], [2.0, 3.0])
    rng = np.random.default_rng(0)
    q_hat = v_hat = a = None
    for k in range(50):
        pos, vel = rng.normal(size=n), rng.normal(size=n)
        seen, seen_vel = np.empty(n), np.empty(n)
        joint_observer.observe(obs, g, pos, vel, dt, k == 0, seen, seen_vel)
        if k == 0:
            q_hat, v_hat = pos[0], vel[0]
        else:
            qp, vp = q_hat + dt * v_hat + 0.5 * dt * dt * a, v_hat + dt * a
            q_hat, v_hat = qp + g[0] * (pos[0] - qp), vp + g[1] * (pos[0] - qp)
        assert seen[0] == pytest.approx(q_hat, rel=1e-13) and seen_vel[0] == pytest.approx(v_hat, rel=1e-13)
        assert seen[1] == pos[1] and seen_vel[1] == vel[1]            # not observed: the reading itself
        ddq, ff, tau = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
        joint_observer.predict_input(obs, ddq, ff, tau)
        a = ddq[0] + 2.0 * (tau[0] - ff[0])


def test_free_inverse_inertia_is_the_diagonal_of_the_inverse_with_the_drives():
    M = np.diag([1.0, 1.0, 1.0, 2.0, 4.0])
    M[0, 3] = M[3, 0] = 0.5
    got = joint_observer.free_inverse_inertia(M, [0.0, 1.0])
    M[4, 4] += 1.0
    np.testing.assert_allclose(got, np.diag(np.linalg.inv(M))[3:])
