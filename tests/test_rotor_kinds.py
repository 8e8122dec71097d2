"""Balanced rotors in the kinematics (issue 14): the specialised path against the generic one.

``layout.rotor_kinds`` marks a body whose joint spins it about an axis of symmetry of its inertia
with its centre of mass on that axis; ``kernels._kinematics`` then takes its centre of mass and
inertia through its parent's pose (and forms no pose of its own without children). The packed tree
with every kind zeroed (``ti[4] = 0``) runs the generic path on the same data, so the two must agree
to rounding on every tree, and a body that only *looks* like a rotor (centre of mass slightly off the
axis, inertia slightly asymmetric) must be left generic and still match the numpy reference.
"""

import numpy as np
import pytest
from _trees import ALL_TREES, RENDERERS, bodies_of

from igen_cli.model import dynamics
from igen_cli.model.compiled import kernels
from igen_cli.model.compiled.layout import CONSTANT_M, GENERIC, LEAF_ROTOR, ROTOR, pack, rotor_kinds
from igen_cli.model.fast import FastDynamics, FastRenderer
from igen_cli.model.tree import Body, RigidBodyTree

RTOL = 1e-13


def _states(n, B=8, seed=3):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-1.2, 1.2, (B, n)),      # gimbals away from their lock (M12 of rank 3)
            rng.normal(size=(B, 3)), 20.0 * rng.normal(size=(B, n)),
            rng.normal(size=(B, 3)), rng.normal(size=(B, n)), 0.05 * rng.normal(size=(B, n + 3)))


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=RTOL * max(np.abs(b).max(), 1e-300))


def _generic(ti):
    g = ti.copy()
    g[4] = GENERIC
    return g


def _outputs(tree, ti, tf, render):
    """The mass matrix, the velocity terms, forward and inverse dynamics and (``render``) the
    rendering law at random states, on the packed tree ``ti, tf``."""
    n, N = tree.n_motors, tree.n_motors + 3
    Q, W, QD, DW, QDD, TAU = _states(n)
    B = Q.shape[0]
    buf = FastDynamics(tree).scratch()
    fwd = np.zeros((B, N))
    kernels.forward_rows(ti, tf, np.full(n, 1e-5), Q, W, QD, TAU, buf.copy(), fwd)
    inv = np.zeros((B, N))
    kernels._packed_inverse_rows(ti, tf, Q, W, QD, DW, QDD, buf.copy(), inv)
    M = np.zeros((B, N * N))
    kernels._mass_matrix_rows(ti, tf, Q, buf.copy(), M)
    b = np.zeros((B, N))
    kernels._bias_rows(ti, tf, Q, W, QD, buf.copy(), b)
    out = [M, b, fwd, inv]
    if render:
        law = [np.zeros((B, n)), np.zeros((B, n)), np.zeros((B, 3)), np.zeros(B)]
        kernels._packed_rows(ti, tf, Q, W, QD, DW, buf.copy(), *law, np.zeros((B, 6)), np.zeros(n))
        out += law
    return out


@pytest.mark.parametrize("name", sorted(ALL_TREES))
def test_rotor_path_equals_the_generic_path(name):
    tree = ALL_TREES[name]()
    if name in RENDERERS:
        fr = FastRenderer(tree, np.diag([5e-3, 6e-3, 7e-3]), threshold=None)
        ti, tf = fr._ti, fr._tf
    else:
        fd = FastDynamics(tree)
        ti, tf = fd._ti, fd._tf
    for a, b in zip(_outputs(tree, ti, tf, name in RENDERERS), _outputs(tree, _generic(ti), tf, name in RENDERERS)):
        assert np.all(np.isfinite(a))
        _close(a, b)


def test_the_built_in_wheels_are_rotors():
    """The flywheels' six rings, the DGG's and the prototype's wheels; the DGG's massless gimbals
    carry a child (rotors whose pose is still formed); the test prototype's unbalanced wheels not."""
    assert list(rotor_kinds(ALL_TREES["device-flywheels"]())) == [GENERIC] + [LEAF_ROTOR] * 6
    assert list(rotor_kinds(ALL_TREES["device-dgg"]())) == [GENERIC, ROTOR, ROTOR, LEAF_ROTOR]
    assert list(rotor_kinds(ALL_TREES["device-prototype"]())[3:]) == [LEAF_ROTOR, LEAF_ROTOR]
    assert list(rotor_kinds(ALL_TREES["offset_mass"]())[3:]) == [GENERIC, GENERIC]


@pytest.mark.parametrize("name", sorted(ALL_TREES))
def test_only_rotors_on_the_frame_have_a_constant_mass_matrix(name):
    """``CONSTANT_M`` (the packed matrix copied instead of computed) for the flywheels only, and that
    matrix is the numpy reference's at any ``q`` (the generic path's is compared above)."""
    tree = ALL_TREES[name]()
    ti, tf = pack(tree, np.zeros((3, 3)))
    assert (ti[4, 0] == CONSTANT_M) == name.endswith("flywheels")
    if ti[4, 0] == CONSTANT_M:
        n = tree.n_motors
        ref = dynamics.mass_matrix(tree, np.random.default_rng(5).uniform(-3, 3, n))
        np.testing.assert_allclose(tf[-(n + 3) ** 2:].reshape(n + 3, n + 3), ref, rtol=0, atol=1e-13 * np.abs(ref).max())


def _flywheels_with(index, **change):
    tree = ALL_TREES["device-flywheels"]()
    bodies = bodies_of(tree)
    bodies[index] = dict(bodies[index], **change)
    return RigidBodyTree([Body(**b) for b in bodies], tree.motors)


def _on_a_rotor():
    """A body on a ring (a rotor with a child: its pose must still be formed)."""
    tree = ALL_TREES["device-flywheels"]()
    bodies = bodies_of(tree)
    ring = bodies[1]
    bodies.append(dict(name="knob", mass=0.01, com=(0.08, 0.01, 0.02),
                       inertia=((2e-6, 1e-7, 0.0), (1e-7, 3e-6, 0.0), (0.0, 0.0, 4e-6)), parent=ring["name"],
                       axis=(0.0, 0.6, 0.8), origin=(0.075, 0.01, 0.0), motor="wheel_y", ratio=0.5))
    return RigidBodyTree([Body(**b) for b in bodies], tree.motors)


NEAR_ROTORS = {
    # centre of mass 1e-9 m off the spin axis
    "com_off_axis": (lambda: _flywheels_with(1, com=(0.0715, 1e-9, 0.0)), GENERIC),
    # transverse inertias differ by 1e-9 relative
    "asymmetric": (lambda: _flywheels_with(3, inertia=((0.143e-3 * (1 + 1e-9), 0, 0), (0, 0.285e-3, 0),
                                                        (0, 0, 0.143e-3))), GENERIC),
    # a product of inertia with the spin axis
    "tilted": (lambda: _flywheels_with(5, inertia=((0.143e-3, 0, 1e-12), (0, 0.143e-3, 0),
                                                    (1e-12, 0, 0.285e-3))), GENERIC),
    "rotor_with_a_child": (_on_a_rotor, ROTOR),
}


@pytest.mark.parametrize("name", sorted(NEAR_ROTORS))
def test_near_rotors_are_detected_and_match_the_reference(name):
    make, kind = NEAR_ROTORS[name]
    tree = make()
    fd = FastDynamics(tree)
    changed = {"com_off_axis": 1, "asymmetric": 3, "tilted": 5, "rotor_with_a_child": 1}[name]
    assert fd._ti[4, changed] == kind
    assert fd._ti[4, 0] == GENERIC              # one body not a rotor on the frame: M is computed
    ti, tf = fd._ti, fd._tf
    for a, b in zip(_outputs(tree, ti, tf, True), _outputs(tree, _generic(ti), tf, True)):
        _close(a, b)
    # and the numpy reference
    n = tree.n_motors
    Q, W, QD, _, _, _ = _states(n, B=3)
    buf = fd.scratch()
    for k in range(Q.shape[0]):
        M = np.zeros((1, (n + 3) ** 2))
        kernels._mass_matrix_rows(ti, tf, Q[k:k + 1], buf, M)
        ref = dynamics.mass_matrix(tree, Q[k])
        np.testing.assert_allclose(M.reshape(n + 3, n + 3), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
        b = np.zeros((1, n + 3))
        kernels._bias_rows(ti, tf, Q[k:k + 1], W[k:k + 1], QD[k:k + 1], buf, b)
        ref = dynamics.bias(tree, Q[k], W[k], QD[k])
        np.testing.assert_allclose(b[0], ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
