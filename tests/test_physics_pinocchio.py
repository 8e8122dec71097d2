"""The core against an independent multibody engine: Pinocchio.

Each device is rebuilt in Pinocchio from the literal parameter dicts of ``_trees`` (not from igen's
tree): a free-flyer root (the hand-held frame, at a random pose in the world) with revolute child
joints. The flywheels concept's two rings per axis get their own Pinocchio joints; the test gives
them equal rates and sums their torques (the shared motor). ``_trees.LOPSIDED``, a hand-built tree
with off-centre joints, oblique axes, gear ratios and a motor shared by two joints, is converted body
by body, and so are the other trees (``GEARED``, the shipped device files), from their bodies.
Gravity is zero. Every comparison runs on both model backends (the ``backend`` fixture).

Conventions: Pinocchio's free-flyer velocity is the frame's twist in its LOCAL coordinates, linear
velocity of the frame origin then angular velocity, the latter being igen's Omega_B. igen's model
holds the system's centre of mass fixed, so the base linear velocity is chosen to cancel the COM
velocity and the base linear acceleration to cancel the COM acceleration (both are affine in it,
with the frame rotation as coefficient). Then RNEA's base wrench is the user's: its force must be
zero (the COM does not accelerate) and its moment, point-independent for a pure couple, is tau_a in
frame coordinates.
"""

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose

from _trees import ALL_TREES, PARAMS, TREE_BODIES, bodies_of
from igen_cli.model.dynamics import com_position

N_STATES = 20


def inertia(value):
    value = np.asarray(value, float)
    return np.diag(value) if value.ndim == 1 else value


def pin_inertia(p):
    if p is None or p["mass_kg"] == 0 and not np.any(inertia(p["inertia_kg_m2"])):
        return pin.Inertia.Zero()
    return pin.Inertia(float(p["mass_kg"]), np.asarray(p.get("com_m", [0, 0, 0]), float),
                       inertia(p["inertia_kg_m2"]))


def dgg_like(p, wheels, wheel_motors):
    """Frame -> RX gimbal 1 -> RY gimbal 2 -> RZ wheel(s), every joint through the frame origin."""
    model = pin.Model()
    model.gravity = pin.Motion.Zero()
    root = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "frame")
    model.appendBodyToJoint(root, pin_inertia(p["frame"]), pin.SE3.Identity())
    g1 = model.addJoint(root, pin.JointModelRX(), pin.SE3.Identity(), "gimbal1")
    model.appendBodyToJoint(g1, pin_inertia(p.get("gimbal1")), pin.SE3.Identity())
    g2 = model.addJoint(g1, pin.JointModelRY(), pin.SE3.Identity(), "gimbal2")
    model.appendBodyToJoint(g2, pin_inertia(p.get("gimbal2")), pin.SE3.Identity())
    for k, w in enumerate(wheels):
        j = model.addJoint(g2, pin.JointModelRZ(), pin.SE3.Identity(), f"wheel{k}")
        model.appendBodyToJoint(j, pin_inertia(w), pin.SE3.Identity())
    motors = ["gimbal1", "gimbal2"] + list(dict.fromkeys(wheel_motors))
    joint_motor = ["gimbal1", "gimbal2"] + list(wheel_motors)
    return model, coupling(joint_motor, motors)


def coupling(joint_motor, motors):
    """G (n_joints x n_motors): joint rates = G @ motor rates."""
    G = np.zeros((len(joint_motor), len(motors)))
    for j, m in enumerate(joint_motor):
        G[j, motors.index(m)] = 1.0
    return G


def pin_dgg(p):
    return dgg_like(p, [p["flywheel"]], ["flywheel"])


def pin_offset_mass(p):
    wheels = p["flywheels"]
    motors = ["flywheel"] * len(wheels) if p["coupled"] else [f"flywheel{k}" for k in range(len(wheels))]
    return dgg_like(p, wheels, motors)


def pin_flywheels(p):
    """Frame plus six ring joints at +-offset along each axis, spinning about that axis."""
    model = pin.Model()
    model.gravity = pin.Motion.Zero()
    root = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "frame")
    model.appendBodyToJoint(root, pin_inertia(p["frame"]), pin.SE3.Identity())
    r = p["ring"]
    joints = (pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ)
    joint_motor = []
    for k in range(3):
        diag = [r["transverse_inertia_kg_m2"]] * 3
        diag[k] = r["axial_inertia_kg_m2"]
        for sign in (1, -1):
            place = np.zeros(3)
            place[k] = sign * r["offset_m"]
            j = model.addJoint(root, joints[k](), pin.SE3(np.eye(3), place), f"ring{k}{sign:+d}")
            model.appendBodyToJoint(j, pin.Inertia(r["mass_kg"], np.zeros(3), np.diag(diag)),
                                    pin.SE3.Identity())
            joint_motor.append(k)
    return model, coupling(joint_motor, [0, 1, 2])


def pin_bodies(bodies, motors):
    """A generic tree given body by body at home (B axes, B coordinates): each joint frame is parallel
    to B at home and sits on the joint's origin, so its placement in its parent's joint frame is a
    pure translation and the body's inertia keeps its B-axes matrix with the COM shifted."""
    model = pin.Model()
    model.gravity = pin.Motion.Zero()
    ids, origins = {}, {}
    joint_motor, ratios = [], []
    for b in bodies:
        com = np.asarray(b["com"], float)
        if b.get("parent") is None:
            j, origin = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), b["name"]), np.zeros(3)
        else:
            origin = np.asarray(b["origin"], float)
            place = pin.SE3(np.eye(3), origin - origins[b["parent"]])
            axis = np.asarray(b["axis"], float)
            j = model.addJoint(ids[b["parent"]], pin.JointModelRevoluteUnaligned(axis), place, b["name"])
            joint_motor.append(b["motor"])
            ratios.append(b["ratio"])
        model.appendBodyToJoint(j, pin.Inertia(b["mass"], com - origin, np.asarray(b["inertia"], float)),
                                pin.SE3.Identity())
        ids[b["name"]], origins[b["name"]] = j, origin
    G = coupling(joint_motor, list(motors)) * np.asarray(ratios)[:, None]
    return model, G


def _from_tree(name):
    """A tree without literal concept parameters, converted body by body."""
    if name in TREE_BODIES:
        return lambda: pin_bodies(*TREE_BODIES[name])
    return lambda: pin_bodies(bodies_of(ALL_TREES[name]()), ALL_TREES[name]().motors)


PIN_MODELS = {"dgg": lambda: pin_dgg(PARAMS["dgg"]),
              "flywheels": lambda: pin_flywheels(PARAMS["flywheels"]),
              "offset_mass": lambda: pin_offset_mass(PARAMS["offset_mass"]),
              **{name: _from_tree(name) for name in ALL_TREES if name not in PARAMS}}


class PinDevice:
    """A Pinocchio model of a device and the map from igen's state to Pinocchio's."""

    def __init__(self, name):
        self.model, self.G = PIN_MODELS[name]()
        self.data = self.model.createData()
        self.mass = sum(I.mass for I in self.model.inertias)

    def configuration(self, pose, q):
        return np.concatenate([pin.SE3ToXYZQUAT(pose), self.G @ q])

    def velocity(self, qpin, omega, qd):
        """Base twist (local) with the base linear velocity chosen so the system COM is still."""
        R = pin.Quaternion(qpin[3:7]).toRotationMatrix()
        v = np.concatenate([np.zeros(3), omega, self.G @ qd])
        pin.centerOfMass(self.model, self.data, qpin, v, False)
        v[:3] = -R.T @ self.data.vcom[0]
        pin.centerOfMass(self.model, self.data, qpin, v, False)
        assert np.linalg.norm(self.data.vcom[0]) < 1e-12
        return v

    def acceleration(self, qpin, v, domega, qdd):
        """Base spatial acceleration (local) with the linear part chosen so the COM does not
        accelerate."""
        R = pin.Quaternion(qpin[3:7]).toRotationMatrix()
        a = np.concatenate([np.zeros(3), domega, self.G @ qdd])
        pin.centerOfMass(self.model, self.data, qpin, v, a, False)
        a[:3] = -R.T @ self.data.acom[0]
        pin.centerOfMass(self.model, self.data, qpin, v, a, False)
        assert np.linalg.norm(self.data.acom[0]) < 1e-9 * max(1.0, np.linalg.norm(a))
        return a

    def torques(self, qpin, v, a):
        """(base force, tau_a, tau_m) from RNEA: the base wrench is local, force then moment."""
        tau = pin.rnea(self.model, self.data, qpin, v, a)
        return tau[:3], tau[3:6], self.G.T @ tau[6:]

    def crba(self, qpin):
        M = pin.crba(self.model, self.data, qpin)
        return np.triu(M) + np.triu(M, 1).T


def random_states(n, seed, count=N_STATES):
    rng = np.random.default_rng(seed)
    poses = [pin.SE3(pin.Quaternion(*rng.normal(size=4)).normalized().toRotationMatrix(),
                     rng.normal(0, 0.5, 3)) for _ in range(count)]
    q = rng.uniform(-np.pi, np.pi, (count, n))
    omega = rng.normal(0, 3.0, (count, 3))
    qd = rng.normal(0, 10.0, (count, n))
    qd[:, -1] += 50.0
    domega = rng.normal(0, 20.0, (count, 3))
    qdd = rng.normal(0, 50.0, (count, n))
    return poses, q, omega, qd, domega, qdd


def close(actual, expected, rtol=1e-9):
    expected = np.asarray(expected, float)
    assert_allclose(actual, expected, rtol=rtol, atol=rtol * np.max(np.abs(expected)))


@pytest.fixture(scope="module", params=sorted(PIN_MODELS))
def device(request):
    name = request.param
    return name, ALL_TREES[name](), PinDevice(name)


def test_pinocchio_model_has_the_same_mass(device):
    name, tree, dev = device
    assert dev.mass == pytest.approx(tree.total_mass, rel=1e-14)
    assert dev.G.shape[1] == tree.n_motors


def test_inverse_dynamics_matches_rnea_with_com_held(device, backend):
    name, tree, dev = device
    poses, q, omega, qd, domega, qdd = random_states(tree.n_motors, 11)
    ours = backend.inverse_dynamics(tree, q, omega, qd, domega, qdd)
    for k in range(len(q)):
        qpin = dev.configuration(poses[k], q[k])
        v = dev.velocity(qpin, omega[k], qd[k])
        a = dev.acceleration(qpin, v, domega[k], qdd[k])
        force, tau_a, tau_m = dev.torques(qpin, v, a)
        assert np.linalg.norm(force) < 1e-9 * (1 + np.abs(tau_a).max())
        close(ours[k, :3], tau_a)
        close(ours[k, 3:], tau_m)


def test_velocity_terms_match_rnea(device, backend):
    """Zero Omega_dot and q_ddot (the base still accelerates linearly to hold the COM)."""
    name, tree, dev = device
    poses, q, omega, qd, domega, qdd = random_states(tree.n_motors, 12)
    ours = backend.bias(tree, q, omega, qd)
    close(backend.inverse_dynamics(tree, q, omega, qd, 0 * domega, 0 * qdd), ours, 1e-12)
    for k in range(len(q)):
        qpin = dev.configuration(poses[k], q[k])
        v = dev.velocity(qpin, omega[k], qd[k])
        a = dev.acceleration(qpin, v, np.zeros(3), np.zeros(tree.n_motors))
        _, tau_a, tau_m = dev.torques(qpin, v, a)
        close(ours[k], np.concatenate([tau_a, tau_m]))


def test_kinetic_energy_matches_pinocchio(device, backend):
    name, tree, dev = device
    poses, q, omega, qd, _, _ = random_states(tree.n_motors, 13)
    ours = backend.kinetic_energy(tree, q, omega, qd)
    for k in range(len(q)):
        qpin = dev.configuration(poses[k], q[k])
        v = dev.velocity(qpin, omega[k], qd[k])
        T_crba = 0.5 * v @ dev.crba(qpin) @ v
        T_pin = pin.computeKineticEnergy(dev.model, dev.data, qpin, v)
        close(ours[k], T_crba)
        close(ours[k], T_pin)


def test_mass_matrix_is_crba_with_zero_linear_momentum(device, backend):
    """igen's M is Pinocchio's CRBA matrix with the base linear velocity eliminated by zero linear
    momentum (COM at rest): v_pin = P Theta_dot, M = P^T M_pin P."""
    name, tree, dev = device
    poses, q, *_ = random_states(tree.n_motors, 14)
    ours = backend.mass_matrix(tree, q)
    n = tree.n_motors
    for k in range(len(q)):
        qpin = dev.configuration(poses[k], q[k])
        Mp = dev.crba(qpin)
        assert_allclose(Mp[:3, :3], dev.mass * np.eye(3), atol=1e-14)
        rest = np.zeros((Mp.shape[0] - 3, 3 + n))
        rest[:3, :3] = np.eye(3)
        rest[3:, 3:] = dev.G
        P = np.vstack([-Mp[:3, 3:] @ rest / dev.mass, rest])
        close(ours[k], P.T @ Mp @ P)


def test_centre_of_mass_matches_pinocchio(device):
    """``com_position``: the system centre of mass in frame coordinates moves as the bodies turn."""
    name, tree, dev = device
    poses, q, *_ = random_states(tree.n_motors, 15)
    ours = com_position(tree, q)
    for k in range(len(q)):
        qpin = dev.configuration(poses[k], q[k])
        c_world = pin.centerOfMass(dev.model, dev.data, qpin)
        theirs = poses[k].rotation.T @ (c_world - poses[k].translation)
        assert_allclose(ours[k], theirs, rtol=0, atol=1e-12)


def test_rendering_law_gives_the_user_the_rendered_couple(device, law_backend):
    """Eq. (7)-(8), (6) of every implementation of the law (the kernel generated for the tree too)
    through Pinocchio's RNEA: with the law's q_ddot the base wrench is the pure couple tau_des =
    I_a Omega_dot + Omega x I_a Omega (zero force: the COM holds) and the joint torques are the
    law's tau_m. Trees whose M12 has rank < 3 do not render."""
    name, tree, dev = device
    if tree.n_motors < 3:
        pytest.skip("M12 has rank < 3: not a renderer")
    poses, q, omega, qd, domega, _ = random_states(tree.n_motors, 16)
    q = np.clip(q, -1.2, 1.2)                 # away from the gimbal lock of the DGG-like trees
    Ia = np.array([[6.0e-3, 0.3e-3, -0.2e-3], [0.3e-3, 5.0e-3, 0.1e-3], [-0.2e-3, 0.1e-3, 7.0e-3]])
    r = law_backend.render(tree, q, omega, qd, domega, Ia, threshold=None)
    for k in range(len(q)):
        qpin = dev.configuration(poses[k], q[k])
        v = dev.velocity(qpin, omega[k], qd[k])
        a = dev.acceleration(qpin, v, domega[k], r.q_ddot[k])
        force, tau_a, tau_m = dev.torques(qpin, v, a)
        want = Ia @ domega[k] + np.cross(omega[k], Ia @ omega[k])
        assert np.linalg.norm(force) < 1e-9 * (1 + np.abs(tau_a).max())
        close(r.tau_des[k], want)
        close(tau_a, want)
        close(r.tau_m[k], tau_m)
