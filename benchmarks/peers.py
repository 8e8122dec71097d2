"""Peer implementation of the rendering law through Pinocchio's Python bindings (lean).

Used by the benchmarks as "the same computation through an established multibody engine". Any
igen RigidBodyTree maps to a Pinocchio model: a free-flyer root (the frame) and one revolute joint
per body (coupled joints become separate joints whose speeds the coupling ties together).

The law, Pinocchio's way: with the frame free and nothing pushing on the device but the user's
couple, the base wrench must be ``[0 (force), tau_des (torque)]``. Its six base rows of
``M v_dot + nle = tau`` are linear in the base's linear acceleration (3 unknowns) and the motor
accelerations (n unknowns) once Omega_dot is prescribed: a least-norm solve gives eq. (8). The base
linear velocity is chosen so that the system's centre of mass is at rest (section IV-B).
"""

from __future__ import annotations

import numpy as np


def pinocchio_model(tree):
    import pinocchio as pin

    model = pin.Model()
    joint_of = {0: 0}
    root = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "frame")
    joint_of[0] = root
    b0 = tree.bodies[0]
    model.appendBodyToJoint(root, pin.Inertia(b0.mass, np.asarray(tree.com0[0]), np.asarray(tree.inertia0[0])),
                            pin.SE3.Identity())
    for i in range(1, len(tree.bodies)):
        p = tree.parent[i]
        placement = pin.SE3(np.eye(3), tree.origin0[i] - tree.origin0[p])
        jid = model.addJoint(joint_of[p], pin.JointModelRevoluteUnaligned(tree.axis0[i]), placement,
                             tree.bodies[i].name)
        joint_of[i] = jid
        model.appendBodyToJoint(jid, pin.Inertia(tree.mass[i], tree.com0[i] - tree.origin0[i],
                                                 np.asarray(tree.inertia0[i])), pin.SE3.Identity())
    model.gravity.setZero()
    return model


class PinocchioRenderer:
    """Eq. (8) through Pinocchio: ``qdd(q, omega, q_dot, domega)`` for one state."""

    def __init__(self, tree, inertia_a):
        import pinocchio as pin

        self.pin = pin
        self.tree = tree
        self.model = pinocchio_model(tree)
        self.data = self.model.createData()
        self.Ia = np.asarray(inertia_a, float)
        self.S = tree.coupling[1:]            # joint rates = S @ motor rates
        nj = self.S.shape[0]
        self.A = np.zeros((6 + nj, 3 + tree.n_motors))   # v = A @ [v_lin, q_dot_m] + [0, omega, 0]
        self.A[:3, :3] = np.eye(3)
        self.A[6:, 3:] = self.S
        self.q = pin.neutral(self.model)

    def _state(self, q_m, omega, qd_m):
        q = self.q.copy()
        q[7:] = self.S @ q_m
        v = np.zeros(self.model.nv)
        v[3:6] = omega
        v[6:] = self.S @ qd_m
        self.pin.centerOfMass(self.model, self.data, q, v)
        v[:3] = -self.data.vcom[0]
        return q, v

    def render(self, q_m, omega, qd_m, domega):
        pin = self.pin
        q, v = self._state(q_m, omega, qd_m)
        M = pin.crba(self.model, self.data, q)
        M = np.triu(M) + np.triu(M, 1).T
        nle = pin.nonLinearEffects(self.model, self.data, q, v)
        tau_des = self.Ia @ domega + np.cross(omega, self.Ia @ omega)
        rows = M[:6]
        lhs = rows @ self.A
        rhs = np.concatenate([np.zeros(3), tau_des]) - nle[:6] - rows[:, 3:6] @ domega
        sol = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        return sol[3:]

    def inverse_dynamics(self, q_m, omega, qd_m, domega, qdd_m):
        """``[tau_a, tau_m]`` by RNEA, base linear acceleration chosen for a fixed centre of mass."""
        pin = self.pin
        q, v = self._state(q_m, omega, qd_m)
        M = pin.crba(self.model, self.data, q)
        M = np.triu(M) + np.triu(M, 1).T
        nle = pin.nonLinearEffects(self.model, self.data, q, v)
        a = np.zeros(self.model.nv)
        a[3:6] = domega
        a[6:] = self.S @ qdd_m
        # net base force zero: solve the 3 force rows for the base linear acceleration
        f0 = M[:3] @ a + nle[:3]
        a[:3] = -np.linalg.solve(M[:3, :3], f0)
        tau = pin.rnea(self.model, self.data, q, v, a)
        return np.concatenate([tau[3:6], self.S.T @ tau[6:]])
