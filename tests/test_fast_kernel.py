"""The compiled kernel (igen_cli.model.fast) agrees with the numpy reference (dynamics, rendering).

Trees: every tree of ``_trees`` (the concepts from literal parameters, LOPSIDED and GEARED with
their gear ratios, the shipped device files) and two offset-mass prototypes of this file (four
motors, and the two flywheel halves on one motor), so the kernel is checked on every code path of
the generic tree: massless bodies, offset centres of mass, joints off the origin, gear ratios of
either sign, the pseudo-inverse with n > 3, a motor driving two joints. The rendering law needs a
rank-3 M12, so LOPSIDED (2 motors) is checked on the dynamics only.

Tolerance: 1e-12 relative, per state, against the size of the terms the quantity is made of (a
motor torque is a difference of O(|M22 q_ddot|, |b_m|) terms; comparing it to its own size would
measure the cancellation, not the kernel).
"""

import numpy as np
import pytest

from _kernel_inputs import IA
from _trees import ALL_TREES, LOPSIDED, LOPSIDED_MOTORS
from igen_cli.errors import SingularityError
from igen_cli.model import dynamics, rendering
from igen_cli.model.fast import FastDynamics, FastRenderer
from igen_cli.model.tree import Body, RigidBodyTree
from igen_plugins.offset_mass import OffsetMassPrototype

# One pytest-xdist worker runs this whole file (``--dist loadgroup``, pyproject.toml): the kernel
# generated for each tree (4-10 s of compiling on a cold cache) is compiled once, not by both workers
# at once when consecutive tests of one tree (the ``case`` fixture) go to different workers.
pytestmark = pytest.mark.xdist_group("fast_kernel")

RTOL = 1e-12


def _build(concept, params):
    c = concept()
    return c.build(c.schema.validate(params, ()))


_PROTO = {
    "frame": {"mass_kg": 0.30, "inertia_kg_m2": [2.0e-3, 2.1e-3, 1.9e-3], "com_m": [0.001, -0.002, 0.003]},
    "gimbal1": {"mass_kg": 0.199, "inertia_kg_m2": [1.0e-3, 0.8e-3, 0.9e-3], "com_m": [0.002, 0.001, -0.001]},
    "gimbal2": {"mass_kg": 0.124, "inertia_kg_m2": [0.5e-3, 0.6e-3, 0.4e-3], "com_m": [-0.001, 0.002, 0.001]},
    "flywheels": [
        {"mass_kg": 0.095, "inertia_kg_m2": [0.14e-3, 0.14e-3, 0.28e-3], "com_m": [0.0, 0.0, 0.010]},
        {"mass_kg": 0.094, "inertia_kg_m2": [0.14e-3, 0.14e-3, 0.28e-3], "com_m": [0.0, 0.0, -0.010]},
    ],
}

TREES = {
    **ALL_TREES,
    "offset_mass_even": lambda: _build(OffsetMassPrototype, _PROTO),
    "offset_mass_coupled": lambda: _build(OffsetMassPrototype, dict(_PROTO, coupled=True)),
    # a body with inertia but no mass (the kernel's Newton-Euler skips its force, not its moment)
    "lopsided_massless_rotor": lambda: RigidBodyTree(
        [Body(**dict(b, mass=0.0) if b["name"] == "rotor" else b) for b in LOPSIDED], LOPSIDED_MOTORS),
    # the last body a point mass of exactly 1 kg (no inertia: the kernel's other branch)
    "lopsided_point_mass": lambda: RigidBodyTree(
        [Body(**dict(b, mass=1.0, inertia=((0.0,) * 3,) * 3) if b["name"] == "side" else b) for b in LOPSIDED],
        LOPSIDED_MOTORS),
}



@pytest.fixture(scope="module", params=sorted(TREES))
def case(request):
    tree = TREES[request.param]()
    return request.param, tree, FastRenderer(tree, IA, threshold=None)


def _states(tree, B, seed):
    """Random states away from the DGG's gimbal lock (|theta| < 1.2 rad), fast flywheels."""
    rng = np.random.default_rng(seed)
    n = tree.n_motors
    q = rng.uniform(-1.2, 1.2, (B, n))
    omega = rng.normal(0.0, 3.0, (B, 3))
    q_dot = rng.normal(0.0, 20.0, (B, n)) + rng.choice([0.0, 300.0], (B, n))
    domega = rng.normal(0.0, 10.0, (B, 3))
    q_ddot = rng.normal(0.0, 50.0, (B, n))
    return q, omega, q_dot, domega, q_ddot


def _per_state_max(*arrays):
    return np.max(np.concatenate([np.abs(a).reshape(a.shape[0], -1) for a in arrays], axis=1), axis=1)


def _assert_close(got, ref, scale, what):
    err = np.max(np.abs(got - ref).reshape(ref.shape[0], -1), axis=1)
    worst = int(np.argmax(err / scale))
    assert np.all(err <= RTOL * scale), (
        f"{what}: state {worst} differs by {err[worst]:.3g} at scale {scale[worst]:.3g} "
        f"({err[worst] / scale[worst]:.3g} relative)")


@pytest.mark.parametrize("specialise", [True, False], ids=["generated", "generic"])
def test_render_agrees_with_reference(case, specialise):
    """Both kernels of the law: the one generated for the tree (``compiled.specialise``,
    ``render_batch``'s) and the generic one (trees the generator does not handle; the compiled
    integrator's and bench's loop)."""
    name, tree, fr = case
    if not specialise:
        fr = FastRenderer(tree, IA, threshold=None, specialise=False)
    if tree.n_motors < 3:
        pytest.skip("M12 has rank < 3: not a renderer")
    q, omega, q_dot, domega, _ = _states(tree, 300, seed=1)
    ref = rendering.render(tree, q, omega, q_dot, domega, IA, threshold=None)
    got = fr.render_batch(q, omega, q_dot, domega)
    M = dynamics.mass_matrix(tree, q)
    b = dynamics.bias(tree, q, omega, q_dot)
    assert np.isfinite(ref.q_ddot).all()
    _assert_close(got[0], ref.q_ddot, _per_state_max(ref.q_ddot), f"{name} q_ddot")
    M21_dw = np.einsum("bij,bj->bi", M[:, 3:, :3], domega)
    M22_qdd = np.einsum("bij,bj->bi", M[:, 3:, 3:], ref.q_ddot)
    _assert_close(got[1], ref.tau_m, _per_state_max(ref.tau_m, M21_dw, M22_qdd, b[:, 3:]), f"{name} tau_m")
    _assert_close(got[2], ref.tau_des, _per_state_max(ref.tau_des), f"{name} tau_des")
    _assert_close(got[3][:, None], ref.measure[:, None], ref.measure, f"{name} measure")
    assert (fr.specialised is not None) == specialise     # every tree of this file is generated


def test_inverse_dynamics_agrees_with_reference(case):
    name, tree, fr = case
    q, omega, q_dot, domega, q_ddot = _states(tree, 300, seed=2)
    ref = dynamics.inverse_dynamics(tree, q, omega, q_dot, domega, q_ddot)
    got = fr.inverse_dynamics_batch(q, omega, q_dot, domega, q_ddot)
    assert got.shape == ref.shape
    # the terms of eq. (5)-(6): M Theta_ddot and the velocity terms
    M = dynamics.mass_matrix(tree, q)
    b = dynamics.bias(tree, q, omega, q_dot)
    Macc = np.einsum("bij,bj->bi", M, np.concatenate([domega, q_ddot], axis=1))
    _assert_close(got, ref, _per_state_max(ref, Macc, b), f"{name} inverse dynamics")


def test_one_state_and_batch_agree(case):
    name, tree, fr = case
    if tree.n_motors < 3:
        pytest.skip("M12 has rank < 3: not a renderer")
    q, omega, q_dot, domega, _ = _states(tree, 8, seed=3)
    batch = fr.render_batch(q, omega, q_dot, domega)
    for k in range(len(q)):
        one = fr.render_one(q[k], omega[k], q_dot[k], domega[k])
        assert isinstance(one[3], float)
        for a, b_, what in zip(one, batch, ("q_ddot", "tau_m", "tau_des", "measure")):
            np.testing.assert_allclose(a, b_[k], rtol=1e-14, atol=1e-14 * np.max(np.abs(b_[k])), err_msg=what)
    # any common leading shape, and lists, are accepted
    shaped = fr.render_batch(q.reshape(2, 4, -1), omega.reshape(2, 4, 3), q_dot.reshape(2, 4, -1),
                             domega.reshape(2, 4, 3))
    assert shaped[0].shape == (2, 4, tree.n_motors) and shaped[3].shape == (2, 4)
    np.testing.assert_array_equal(shaped[0].reshape(8, -1), batch[0])
    listed = fr.render_one(list(q[0]), tuple(omega[0]), list(q_dot[0]), list(domega[0]))
    np.testing.assert_array_equal(listed[0], fr.render_one(q[0], omega[0], q_dot[0], domega[0])[0])


def test_inputs_are_not_modified_and_read_only_inputs_work(case):
    _, tree, fr = case
    q, omega, q_dot, domega, q_ddot = _states(tree, 4, seed=4)
    arrays = [q, omega, q_dot, domega, q_ddot]
    copies = [a.copy() for a in arrays]
    for a in arrays:
        a.setflags(write=False)
    fr.render_batch(q, omega, q_dot, domega)
    fr.render_one(q[0], omega[0], q_dot[0], domega[0])
    fr.inverse_dynamics_batch(q, omega, q_dot, domega, q_ddot)
    for a, c in zip(arrays, copies):
        np.testing.assert_array_equal(a, c)


def test_wrong_shapes_raise():
    tree = TREES["dgg"]()
    fr = FastRenderer(tree, IA)
    with pytest.raises(ValueError):
        fr.render_one(np.zeros(4), np.zeros(3), np.zeros(3), np.zeros(3))
    # each argument alone (the compiled kernels do not check shapes: the wrapper must)
    good = [np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)]
    for k in range(5):
        bad = list(good)
        bad[k] = np.zeros(4)
        if k < 4:
            with pytest.raises(ValueError, match="render_one: expected"):
                fr.render_one(*bad[:4])
        with pytest.raises(ValueError, match="inverse_dynamics_one: expected"):
            fr.inverse_dynamics_one(*bad)
    with pytest.raises(ValueError):
        fr.render_batch(np.zeros((5, 3)), np.zeros((4, 3)), np.zeros((5, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError):
        FastRenderer(tree, np.ones(3))


def _dgg_state(theta):
    """(q, omega_B, q_dot, domega_B) of the DGG with gimbal 2 at ``theta``."""
    return (np.array([0.3, theta, 0.7]), np.array([0.5, -1.0, 2.0]), np.array([1.0, 2.0, 300.0]),
            np.array([3.0, 1.0, -2.0]))


def test_singularity_raises_like_the_reference():
    tree = TREES["dgg"]()
    fr = FastRenderer(tree, IA)                     # DEFAULT_SINGULARITY_THRESHOLD
    # just below the threshold: same measure, same message as rendering.render
    q, w, qd, dw = _dgg_state(np.pi / 2 - 0.012)
    with pytest.raises(SingularityError) as ref:
        rendering.render(tree, q, w, qd, dw, IA)
    with pytest.raises(SingularityError) as got:
        fr.render_one(q, w, qd, dw)
    assert 0 < ref.value.measure < rendering.DEFAULT_SINGULARITY_THRESHOLD
    assert str(got.value) == str(ref.value)
    assert got.value.measure == pytest.approx(ref.value.measure, rel=1e-9)
    # in a batch: the first offending state is named, as by the reference
    Q = np.stack([_dgg_state(t)[0] for t in (0.2, -0.4, np.pi / 2 - 0.012, np.pi / 2)])
    W, QD, DW = (np.tile(x, (4, 1)) for x in (w, qd, dw))
    with pytest.raises(SingularityError) as ref_b:
        rendering.render(tree, Q, W, QD, DW, IA)
    with pytest.raises(SingularityError) as got_b:
        fr.render_batch(Q, W, QD, DW)
    assert got_b.value.index == ref_b.value.index == 2
    assert str(got_b.value) == str(ref_b.value)
    # at gimbal lock itself (rank 2): raises; without a threshold the measure is ~0 and the
    # accelerations are not finite or huge, as the reference's
    with pytest.raises(SingularityError):
        fr.render_one(*_dgg_state(np.pi / 2))
    free = FastRenderer(tree, IA, threshold=None)
    q_ddot, _, _, measure = free.render_one(*_dgg_state(np.pi / 2))
    assert measure < 1e-6
    assert not np.all(np.abs(q_ddot) < 1e6)
    # the measure tracks the reference's close to the singularity too
    for theta in (np.pi / 2 - 0.05, np.pi / 2 - 0.3, 0.0):
        ref_m = rendering.singularity_measure(tree, _dgg_state(theta)[0])
        assert free.render_one(*_dgg_state(theta))[3] == pytest.approx(float(ref_m), rel=1e-10)


def test_threshold_is_configurable():
    tree = TREES["dgg"]()
    q, w, qd, dw = _dgg_state(np.pi / 2 - 0.3)
    measure = FastRenderer(tree, IA, threshold=None).render_one(q, w, qd, dw)[3]
    FastRenderer(tree, IA, threshold=measure * 0.99).render_one(q, w, qd, dw)
    FastRenderer(tree, IA, threshold=measure).render_one(q, w, qd, dw)      # at the threshold: renders
    with pytest.raises(SingularityError):
        FastRenderer(tree, IA, threshold=measure * 1.01).render_one(q, w, qd, dw)


# --------------------------------------------------------------------------------------------------
# forward dynamics (FastDynamics) against dynamics.forward_dynamics


def _torques(tree, B, seed):
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 0.05, (B, 3)), rng.normal(0.0, 0.05, (B, tree.n_motors))


def test_forward_dynamics_agrees_with_reference(case):
    """``M Theta_ddot = tau - b`` solved in the kernel (Cholesky) vs numpy's LU solve; the scale per
    state is that of the terms: |Theta_ddot| and |M^-1 b|, |M^-1 tau| through ``M^-1``'s norm."""
    name, tree, _ = case
    q, omega, q_dot, _, _ = _states(tree, 300, seed=5)
    tau_a, tau_m = _torques(tree, 300, seed=6)
    fd = FastDynamics(tree)
    dw, qdd = fd.forward_batch(q, omega, q_dot, tau_a, tau_m)
    ref_dw, ref_qdd = dynamics.forward_dynamics(tree, q, omega, q_dot, tau_a, tau_m)
    M = dynamics.mass_matrix(tree, q)
    b = dynamics.bias(tree, q, omega, q_dot)
    Minv = np.linalg.inv(M)
    norm = np.linalg.norm(Minv, 2, axis=(1, 2))
    rhs = np.concatenate([tau_a, tau_m], axis=1)
    scale = np.maximum(_per_state_max(ref_dw, ref_qdd),
                       norm * np.maximum(_per_state_max(b), _per_state_max(rhs)))
    got, ref = np.concatenate([dw, qdd], 1), np.concatenate([ref_dw, ref_qdd], 1)
    _assert_close(got, ref, scale, f"{name} forward dynamics")
    # one state = the batch's row; and a round trip through the inverse dynamics
    for k in (0, 7):
        one = fd.forward_one(q[k], omega[k], q_dot[k], tau_a[k], tau_m[k])
        np.testing.assert_allclose(np.concatenate(one), got[k], rtol=1e-14, atol=1e-14 * np.abs(got[k]).max())
    fr = FastRenderer(tree, IA, threshold=None)
    tau = fr.inverse_dynamics_batch(q, omega, q_dot, dw, qdd)
    _assert_close(tau, rhs, _per_state_max(rhs, b, np.einsum("bij,bj->bi", M, got)), f"{name} round trip")


def test_forward_dynamics_with_motor_inertia(case):
    """The added drive-train inertia goes on the diagonal of M22, nowhere else."""
    name, tree, _ = case
    n = tree.n_motors
    J = np.linspace(1e-4, 3e-4, n)
    q, omega, q_dot, _, _ = _states(tree, 20, seed=7)
    tau_a, tau_m = _torques(tree, 20, seed=8)
    dw, qdd = FastDynamics(tree, motor_inertia=J).forward_batch(q, omega, q_dot, tau_a, tau_m)
    M = dynamics.mass_matrix(tree, q)
    M[:, 3:, 3:] += np.diag(J)
    rhs = np.concatenate([tau_a, tau_m], 1) - dynamics.bias(tree, q, omega, q_dot)
    ref = np.linalg.solve(M, rhs[..., None])[..., 0]
    got = np.concatenate([dw, qdd], 1)
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())
    assert not np.allclose(got, np.concatenate(FastDynamics(tree).forward_batch(q, omega, q_dot, tau_a, tau_m), 1))
    # the matrix it solves with is the one mass_matrix_batch returns
    got_M = FastDynamics(tree, motor_inertia=J).mass_matrix_batch(q)
    np.testing.assert_allclose(got_M, M, rtol=0, atol=1e-12 * np.abs(M).max())


def test_inverse_dynamics_one_matches_batch(case):
    """One state and a batch agree to rounding. Not bit for bit: the two entries are separately
    compiled callers of the one kernel, and a CI run on a cold cache under pytest-xdist (workers
    compiling and loading each other's cache entries) once gave the geared tree 2 of 6 entries a few
    ulps apart (3.8e-15 relative); warm, they are equal."""
    _, tree, fr = case
    q, omega, q_dot, domega, q_ddot = _states(tree, 3, seed=9)
    batch = fr.inverse_dynamics_batch(q, omega, q_dot, domega, q_ddot)
    for k in range(3):
        np.testing.assert_allclose(fr.inverse_dynamics_one(q[k], omega[k], q_dot[k], domega[k], q_ddot[k]),
                                   batch[k], rtol=1e-13, atol=1e-13 * np.abs(batch[k]).max())


def test_forward_dynamics_bad_input_raises():
    tree = TREES["dgg"]()
    fd = FastDynamics(tree)
    with pytest.raises(ValueError, match="forward_one"):
        fd.forward_one(np.zeros(4), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="motor_inertia"):
        FastDynamics(tree, motor_inertia=[1.0, -1.0, 0.0])
    kern = fd.kernel
    assert kern.function.__name__ == "forward_rows" and len(kern.args) == 3


@pytest.mark.parametrize("name", ["dgg", "offset_mass", "lopsided"])
def test_warmup_returns_the_instance_and_keeps_the_threshold(name):
    """``warmup`` runs every entry point once (compiling or loading it) on a zero state, with the
    singularity check off (a zero state may be singular) and the caller's threshold restored."""
    tree = TREES[name]()
    fr = FastRenderer(tree, IA, threshold=0.5)
    assert fr.warmup() is fr and fr.threshold == 0.5
    fd = FastDynamics(tree, motor_inertia=np.full(tree.n_motors, 1e-5))
    assert fd.warmup() is fd
    np.testing.assert_array_equal(fd.motor_inertia, 1e-5)


def test_singular_mass_matrix_gives_nan_not_garbage():
    """A motor that moves nothing (massless, inertia-free body) makes M singular: the Cholesky
    solve meets a zero pivot and the forward dynamics are NaN, every component."""
    tree = RigidBodyTree([Body("frame", 1.0, inertia=np.eye(3) * 1e-3),
                          Body("ghost", 0.0, parent="frame", axis=(0.0, 0.0, 1.0), motor="m")], ("m",))
    dw, qdd = FastDynamics(tree).forward_one(np.zeros(1), np.ones(3), np.ones(1), np.ones(3), np.ones(1))
    assert np.isnan(dw).all() and np.isnan(qdd).all()
