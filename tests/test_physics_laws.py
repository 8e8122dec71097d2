"""Physical laws the core must obey, checked without reusing its formulas.

(a) energy balance dT/dt = tau_a.Omega + tau_m.q_dot along smooth trajectories (T differentiated by
    an 8th-order central finite difference, torques from inverse_dynamics);
(b) forward_dynamics and inverse_dynamics are inverses;
(c) render() produces, through inverse_dynamics, exactly the torque of eq. (7) for random
    anisotropic I_a, and its motor torques; with 4 motors its accelerations are the minimum-norm ones;
(d) rendering the device's own locked inertia with the motors at rest asks no motor acceleration;
(e) batched and single evaluations agree;
(f) the paper's section III numbers (masses, I_t);
(g) the DGG's gimbal lock at theta = 90 deg;
(h) with no torque at all, the angular momentum in inertial coordinates and the kinetic energy are
    conserved along forward_dynamics (the frame's orientation integrated with dR/dt = R hat(Omega)).

Every law runs on both backends (the ``backend`` fixture: numpy reference, compiled production)
over every tree of ``_trees`` (renderers for the rendering law, every tree for the others).
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from _trees import ALL_TREES, RENDERERS
from igen_cli.errors import SingularityError
from igen_cli.model import desired_torque


def skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def random_states(n, seed, count=20, theta_max=1.0):
    """Random states; q[1] (the DGG's theta) stays within +-theta_max rad, away from the gimbal lock
    at +-90 deg, so that M12 stays well conditioned."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (count, n))
    q[:, 1] = rng.uniform(-theta_max, theta_max, count)
    omega = rng.normal(0, 3.0, (count, 3))
    qd = rng.normal(0, 5.0, (count, n))
    qd[:, -1] += 50.0
    domega = rng.normal(0, 20.0, (count, 3))
    qdd = rng.normal(0, 30.0, (count, n))
    return q, omega, qd, domega, qdd


def random_spd(rng, count):
    """Anisotropic SPD inertias, principal values spread over a decade, random principal axes."""
    out = []
    for _ in range(count):
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        out.append(Q @ np.diag(rng.uniform(1e-3, 2e-2, 3)) @ Q.T)
    return out


def tau_eq7(Ia, omega, domega):
    """Eq. (7) with dM_a/dt = 0: the torque that turns a rigid body of inertia I_a."""
    return Ia @ domega + np.cross(omega, Ia @ omega)


def close(actual, expected, rtol=1e-9):
    expected = np.asarray(expected, float)
    assert_allclose(actual, expected, rtol=rtol, atol=rtol * np.max(np.abs(expected)))


@pytest.fixture(scope="module", params=RENDERERS)
def tree(request):
    """Every renderer (M12 of rank 3): the concepts, the geared tree and the shipped devices."""
    return ALL_TREES[request.param]()


@pytest.fixture(scope="module", params=sorted(ALL_TREES))
def multibody(request):
    """Every tree, the lopsided one (off-centre joints, ratios, a shared motor) included."""
    return ALL_TREES[request.param]()


# --- (a) energy balance ---------------------------------------------------------------------------

FD8 = np.array([1 / 280, -4 / 105, 1 / 5, -4 / 5, 0, 4 / 5, -1 / 5, 4 / 105, -1 / 280])


def trajectory(n, seed):
    """A random smooth motion: q(t) and Omega(t) sums of sines (derivatives known exactly)."""
    rng = np.random.default_rng(seed)
    amp_q, f_q, ph_q = rng.normal(0, 0.6, (3, n)), rng.uniform(0.5, 3.0, (3, n)), rng.uniform(0, 6, (3, n))
    amp_w, f_w, ph_w = rng.normal(0, 2.0, (3, 3)), rng.uniform(0.5, 3.0, (3, 3)), rng.uniform(0, 6, (3, 3))
    spin = np.zeros(n)
    spin[-1] = 50.0  # the (last) wheel spins at ~500 RPM

    def at(t):
        t = np.asarray(t, float)[..., None, None]
        wq, ww = 2 * np.pi * f_q, 2 * np.pi * f_w
        q = (amp_q * np.sin(wq * t + ph_q)).sum(-2) + spin * t[..., 0, :]
        qd = (amp_q * wq * np.cos(wq * t + ph_q)).sum(-2) + spin
        qdd = -(amp_q * wq ** 2 * np.sin(wq * t + ph_q)).sum(-2)
        om = (amp_w * np.sin(ww * t + ph_w)).sum(-2)
        dom = (amp_w * ww * np.cos(ww * t + ph_w)).sum(-2)
        return q, om, qd, dom, qdd
    return at


def test_energy_balance(multibody, backend):
    """dT/dt equals the power of the user's torque and of the motors (no friction, eq. 3)."""
    tree = multibody
    at = trajectory(tree.n_motors, 21)
    t = np.linspace(0.0, 1.0, 12)
    h = 1e-3
    stencil = t[:, None] + h * np.arange(-4, 5)
    q, om, qd, _, _ = at(stencil)
    T = backend.kinetic_energy(tree, q, om, qd)
    dT = T @ FD8 / h
    q, om, qd, dom, qdd = at(t)
    tau = backend.inverse_dynamics(tree, q, om, qd, dom, qdd)
    power = np.einsum("ki,ki->k", tau, np.concatenate([om, qd], -1))
    assert np.max(np.abs(power)) > 1e-2  # a motion that actually exchanges energy
    assert_allclose(dT, power, rtol=0, atol=1e-7 * np.max(np.abs(power)))


# --- (b) forward and inverse dynamics --------------------------------------------------------------

def test_forward_dynamics_inverts_inverse_dynamics(multibody, backend):
    tree = multibody
    n = tree.n_motors
    q, om, qd, dom, qdd = random_states(n, 22)
    tau = backend.inverse_dynamics(tree, q, om, qd, dom, qdd)
    dom2, qdd2 = backend.forward_dynamics(tree, q, om, qd, tau[:, :3], tau[:, 3:])
    close(dom2, dom)
    close(qdd2, qdd)
    rng = np.random.default_rng(23)
    tau_a, tau_m = rng.normal(0, 0.1, (20, 3)), rng.normal(0, 0.05, (20, n))
    dom3, qdd3 = backend.forward_dynamics(tree, q, om, qd, tau_a, tau_m)
    back = backend.inverse_dynamics(tree, q, om, qd, dom3, qdd3)
    close(back[:, :3], tau_a)
    close(back[:, 3:], tau_m)


# --- (c), (d) the rendering law ---------------------------------------------------------------------

def test_render_produces_eq7_torque(tree, law_backend):
    n = tree.n_motors
    q, om, qd, dom, _ = random_states(n, 24)
    rng = np.random.default_rng(25)
    for k, Ia in enumerate(random_spd(rng, len(q))):
        r = law_backend.render(tree, q[k], om[k], qd[k], dom[k], Ia)
        want = tau_eq7(Ia, om[k], dom[k])
        close(r.tau_des, want)
        close(desired_torque(Ia, om[k], dom[k]), want)
        tau = law_backend.inverse_dynamics(tree, q[k], om[k], qd[k], dom[k], r.q_ddot)
        close(tau[:3], want)          # the user feels I_a
        close(tau[3:], r.tau_m)       # the control law's torques are the ones that move the motors


def test_render_with_redundant_motors_is_minimum_norm(prototype_like, law_backend):
    """4 motors: q_ddot has no component in the null space of M12 (any other solution would)."""
    tree = prototype_like
    assert tree.n_motors == 4
    q, om, qd, dom, _ = random_states(4, 26)
    rng = np.random.default_rng(27)
    for k, Ia in enumerate(random_spd(rng, len(q))):
        r = law_backend.render(tree, q[k], om[k], qd[k], dom[k], Ia)
        M12 = law_backend.mass_matrix(tree, q[k])[:3, 3:]
        _, s, Vt = np.linalg.svd(M12)
        null = Vt[3]
        assert s[2] > 1e-3 * s[0]
        assert abs(null @ r.q_ddot) < 1e-9 * np.linalg.norm(r.q_ddot)
        # and adding a null-space motion changes the motor effort, not the user's torque
        tau = law_backend.inverse_dynamics(tree, q[k], om[k], qd[k], dom[k], r.q_ddot + 10.0 * null)
        close(tau[:3], tau_eq7(Ia, om[k], dom[k]))


def test_rendering_own_inertia_at_rest_needs_no_motor_motion(tree, law_backend):
    n = tree.n_motors
    q, om, _, dom, _ = random_states(n, 28)
    for k in range(len(q)):
        Ia = law_backend.locked_inertia(tree, q[k])
        r = law_backend.render(tree, q[k], om[k], np.zeros(n), dom[k], Ia)
        assert np.max(np.abs(r.q_ddot)) < 1e-9
    # the check can fail: another inertia needs motor accelerations
    r = law_backend.render(tree, q[0], om[0], np.zeros(n), dom[0], 1.5 * law_backend.locked_inertia(tree, q[0]))
    assert np.max(np.abs(r.q_ddot)) > 1e-3


# --- (e) batches ------------------------------------------------------------------------------------

def test_batch_equals_single(multibody, backend):
    tree = multibody
    n = tree.n_motors
    q, om, qd, dom, qdd = random_states(n, 29, 12)
    rng = np.random.default_rng(30)
    tau_a, tau_m = rng.normal(0, 0.1, (12, 3)), rng.normal(0, 0.05, (12, n))
    Ia = random_spd(rng, 1)[0]
    shape = (3, 4)

    def b(x):
        return x.reshape(shape + x.shape[1:])

    batched = {
        "M": backend.mass_matrix(tree, b(q)),
        "tau": backend.inverse_dynamics(tree, b(q), b(om), b(qd), b(dom), b(qdd)),
        "bias": backend.bias(tree, b(q), b(om), b(qd)),
        "T": backend.kinetic_energy(tree, b(q), b(om), b(qd)),
        "h": backend.angular_momentum(tree, b(q), b(om), b(qd)),
        "I": backend.locked_inertia(tree, b(q)),
        "fd": np.concatenate(backend.forward_dynamics(tree, b(q), b(om), b(qd), b(tau_a), b(tau_m)), -1),
        "measure": backend.singularity_measure(tree, b(q)),
    }
    renders = tree.n_motors >= 3
    if renders:
        batched["render"] = np.concatenate(backend.render(tree, b(q), b(om), b(qd), b(dom), Ia)[:3], -1)
    for k in range(12):
        i, j = np.unravel_index(k, shape)
        single = {
            "M": backend.mass_matrix(tree, q[k]),
            "tau": backend.inverse_dynamics(tree, q[k], om[k], qd[k], dom[k], qdd[k]),
            "bias": backend.bias(tree, q[k], om[k], qd[k]),
            "T": backend.kinetic_energy(tree, q[k], om[k], qd[k]),
            "h": backend.angular_momentum(tree, q[k], om[k], qd[k]),
            "I": backend.locked_inertia(tree, q[k]),
            "fd": np.concatenate(backend.forward_dynamics(tree, q[k], om[k], qd[k], tau_a[k], tau_m[k]), -1),
            "measure": backend.singularity_measure(tree, q[k]),
        }
        if renders:
            single["render"] = np.concatenate(backend.render(tree, q[k], om[k], qd[k], dom[k], Ia)[:3], -1)
        for key, value in single.items():
            assert np.shape(value) == np.shape(batched[key][i, j]), key
            assert_allclose(batched[key][i, j], value, rtol=1e-15,
                            atol=1e-15 * np.max(np.abs(value)), err_msg=key)


# --- (f) the paper's numbers --------------------------------------------------------------------------

def test_paper_flywheels_mass_and_total_inertia(paper_flywheels, backend):
    assert paper_flywheels.total_mass == pytest.approx(0.883, rel=1e-12)
    q = np.random.default_rng(31).uniform(-np.pi, np.pi, (10, 3))
    I = backend.locked_inertia(paper_flywheels, q)
    # section III: I_t = 5.11e-3 kg m^2 about each axis, whatever the wheels' angles
    assert_allclose(np.diagonal(I, axis1=-2, axis2=-1), 5.11e-3, rtol=1e-3)
    assert_allclose(I - np.diagonal(I, axis1=-2, axis2=-1)[..., None] * np.eye(3), 0, atol=1e-15)


def test_paper_dgg_mass(paper_dgg, paper_flywheels):
    assert paper_dgg.total_mass == pytest.approx(0.475, rel=1e-12)
    # "0.408 kg lighter than the flywheels concept"
    assert paper_flywheels.total_mass - paper_dgg.total_mass == pytest.approx(0.408, rel=1e-9)


# --- (g) the DGG's gimbal lock ---------------------------------------------------------------------------

def test_dgg_singularity_raises(paper_dgg, law_backend):
    om, qd, dom, Ia = np.array([0.3, -0.2, 0.5]), np.array([0.1, 0.2, 52.0]), np.ones(3), 6.62e-3 * np.eye(3)
    law_backend.render(paper_dgg, np.array([0.4, np.radians(45), 0.7]), om, qd, dom, Ia)  # fine away from it
    with pytest.raises(SingularityError):
        law_backend.render(paper_dgg, np.array([0.4, np.pi / 2 - 1e-6, 0.7]), om, qd, dom, Ia)
    with pytest.raises(SingularityError):
        law_backend.render(paper_dgg, np.array([-1.0, -np.pi / 2 + 1e-6, 2.0]), om, qd, dom, Ia)
    # the threshold is inclusive: a state exactly at it renders, just above it does not
    q = np.array([[0.4, 1.2, 0.7], [0.1, 0.3, 0.2]])
    m = law_backend.singularity_measure(paper_dgg, q)
    law_backend.render(paper_dgg, q, np.tile(om, (2, 1)), np.tile(qd, (2, 1)), np.tile(dom, (2, 1)), Ia,
                   threshold=float(m.min()))
    with pytest.raises(SingularityError) as info:
        law_backend.render(paper_dgg, q, np.tile(om, (2, 1)), np.tile(qd, (2, 1)), np.tile(dom, (2, 1)), Ia,
                       threshold=float(m.min()) * (1 + 1e-9))
    assert info.value.index == int(np.argmin(m))


def test_dgg_singularity_measure_falls_to_zero(paper_dgg, law_backend):
    rng = np.random.default_rng(32)
    theta = np.linspace(0.0, np.pi / 2 - 1e-6, 60)
    for _ in range(3):
        phi, psi = rng.uniform(-np.pi, np.pi, 2)
        q = np.stack([np.full_like(theta, phi), theta, np.full_like(theta, psi)], -1)
        m = law_backend.singularity_measure(paper_dgg, q)
        assert np.all(np.diff(m) < 0)
        assert m[0] > 0.4
        assert m[-1] < 1e-5
        # the same on the way to -90 deg
        q[:, 1] = -theta
        assert np.all(np.diff(law_backend.singularity_measure(paper_dgg, q)) < 0)


# --- (h) conservation with no torque --------------------------------------------------------------------

def free_motion(backend, tree, q0, om0, qd0, duration):
    n = tree.n_motors

    def rhs(t, y):
        R = y[:9].reshape(3, 3)
        q, om, qd = y[9:9 + n], y[9 + n:12 + n], y[12 + n:]
        dom, qdd = backend.forward_dynamics(tree, q, om, qd, np.zeros(3), np.zeros(n))
        return np.concatenate([(R @ skew(om)).ravel(), qd, dom, qdd])

    y0 = np.concatenate([np.eye(3).ravel(), q0, om0, qd0])
    sol = solve_ivp(rhs, (0.0, duration), y0, method="DOP853", rtol=1e-11, atol=1e-12,
                    t_eval=np.linspace(0.0, duration, 15))
    assert sol.success
    R = sol.y[:9].T.reshape(-1, 3, 3)
    q, om, qd = sol.y[9:9 + n].T, sol.y[9 + n:12 + n].T, sol.y[12 + n:].T
    return R, q, om, qd


@pytest.mark.parametrize("name", sorted(ALL_TREES))
def test_free_motion_conserves_momentum_and_energy(name, backend):
    tree = ALL_TREES[name]()
    n = tree.n_motors
    rng = np.random.default_rng(33)
    q0 = rng.uniform(-0.5, 0.5, n)
    om0 = rng.normal(0, 2.0, 3)
    qd0 = rng.normal(0, 2.0, n)
    qd0[-1] = 50.0
    R, q, om, qd = free_motion(backend, tree, q0, om0, qd0, 0.25)
    if name in ("dgg", "offset_mass", "device-dgg", "device-dgg-tree", "device-prototype"):
        assert np.max(np.abs(q[:, 1])) < np.radians(80)  # stayed away from gimbal lock
    if name in ("dgg", "device-dgg", "device-dgg-tree"):
        # the paper's DGG: massless gimbals with free motors transmit no torque at all (a spherical
        # joint), so the isotropic frame keeps its rate while the wheel precesses inside it
        assert_allclose(om, np.broadcast_to(om0, om.shape), rtol=0, atol=1e-9)
        assert np.max(np.abs(qd[:, :2] - qd0[:2])) > 1e-2
    else:
        assert np.max(np.abs(om - om0)) > 1e-2  # the frame's rate does change: momentum is exchanged
    L = np.einsum("kij,kj->ki", R, backend.angular_momentum(tree, q, om, qd))
    T = backend.kinetic_energy(tree, q, om, qd)
    assert_allclose(L, np.broadcast_to(L[0], L.shape), rtol=0, atol=1e-8 * np.linalg.norm(L[0]))
    assert_allclose(T, T[0], rtol=1e-8)
    # the orientation stayed a rotation (the integration itself is trustworthy)
    assert_allclose(np.einsum("kji,kjl->kil", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)


def test_check_measure_names_the_first_state_below_threshold():
    from igen_cli.model.rendering import check_measure
    check_measure(np.array([0.5, 0.01]), 0.01)                      # inclusive: nothing raised
    with pytest.raises(SingularityError) as info:
        check_measure(np.array([[0.5, 0.004], [np.nan, 0.002]]), 0.01)
    assert info.value.index == 1 and info.value.measure == 0.004
    assert str(info.value).startswith("near a singular configuration: M12 conditioning "
                                      "sigma_min/sigma_max = 0.004 < 0.01;")
    with pytest.raises(SingularityError) as info:                   # NaN is below any threshold
        check_measure(np.array([np.nan]), 0.01, q=np.array([[np.pi / 2, 0.0, 1.0]]))
    assert "at q = [90.00, 0.00, 57.30] deg" in str(info.value)
