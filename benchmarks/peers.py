"""The rendering law through established multibody engines, written lean: the peers of the benchmarks
and the independent engine of ``tests/test_csv_independent_engine.py``.

Any igen RigidBodyTree maps to a free-flyer model (the frame) with one revolute joint per body;
coupled joints are tied by ``S`` (joint rates = S @ motor rates). The law, an engine's way: with the
system's centre of mass at rest and nothing but the user's couple on the device, the base force
vanishes and the base moment is tau_des; eliminating the base linear acceleration from the force
rows leaves eq. (8) with M11, M12 and the bias about the centre of mass (minimum-norm for more than
three motors, as igen's eq. 8).
"""

from __future__ import annotations

import numpy as np



def _cross(a, b):
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def _eliminate(M, M_aa, nle, mass, Ia, omega, domega, S):
    """Eq. (8) from an engine's free-flyer rows (``M`` rows 0-5 valid on and above the diagonal,
    ``M_aa`` the full angular block): the base force must vanish (the centre of mass stays still),
    the base moment must be tau_des. The base linear acceleration is eliminated from the force
    rows (``M[:3, :3] = m I``), leaving M11, M12 and the bias about the centre of mass. Lean: no
    np.cross or np.triu (several microseconds each in numpy 2), one small solve."""
    M_la = M[0:3, 3:6]
    k = M_la.T / mass
    M12 = M[3:6, 6:] - k @ M[0:3, 6:]
    if S is not None:
        M12 = M12 @ S
    Iw = Ia @ omega
    rhs = Ia @ domega + _cross(omega, Iw) - M_aa @ domega + k @ (M_la @ domega + nle[0:3]) - nle[3:6]
    if M12.shape[1] == 3:
        return np.linalg.solve(M12, rhs)
    return M12.T @ np.linalg.solve(M12 @ M12.T, rhs)


class PinocchioLaw:
    """Pinocchio free-flyer model of any igen tree (one revolute joint per body, coupled joints tied
    by ``S``); :meth:`__call__` is one lean evaluation of eq. (8)."""

    def __init__(self, tree, Ia):
        import pinocchio as pin

        self.pin = pin
        model = pin.Model()
        model.gravity = pin.Motion.Zero()
        jid = {0: model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "frame")}
        model.appendBodyToJoint(jid[0], pin.Inertia(float(tree.mass[0]), tree.com0[0].copy(),
                                                    tree.inertia0[0].copy()), pin.SE3.Identity())
        for i in range(1, len(tree.bodies)):
            p = int(tree.parent[i])
            placement = pin.SE3(np.eye(3), tree.origin0[i] - tree.origin0[p])
            jid[i] = model.addJoint(jid[p], pin.JointModelRevoluteUnaligned(tree.axis0[i].copy()),
                                    placement, tree.bodies[i].name)
            model.appendBodyToJoint(jid[i], pin.Inertia(float(tree.mass[i]), tree.com0[i] - tree.origin0[i],
                                                        tree.inertia0[i].copy()), pin.SE3.Identity())
        self.model, self.data = model, model.createData()
        S = np.ascontiguousarray(tree.coupling[1:])            # joint rates = S @ motor rates
        self.S = None if S.shape[0] == S.shape[1] and np.array_equal(S, np.eye(len(S))) else S
        self.upper = np.triu(np.ones((3, 3), bool))
        self.q = pin.neutral(model)
        self.v = np.zeros(model.nv)
        self.Ia = np.asarray(Ia, float)
        self.mass = float(tree.total_mass)

    def _rows(self, q_m, omega, qd_m):
        pin, S, v = self.pin, self.S, self.v
        self.q[7:] = q_m if S is None else S @ q_m
        M = pin.crba(self.model, self.data, self.q)         # upper triangle filled: rows 0-5 are
        v[3:6] = omega
        v[6:] = qd_m if S is None else S @ qd_m
        v[:3] = -(M[0:3, 3:] @ v[3:]) / self.mass           # centre of mass at rest
        nle = pin.nonLinearEffects(self.model, self.data, self.q, v)
        return M, nle

    def __call__(self, q_m, omega, qd_m, domega):
        M, nle = self._rows(q_m, omega, qd_m)
        A = M[3:6, 3:6]
        return _eliminate(M, np.where(self.upper, A, A.T), nle, self.mass, self.Ia, omega, domega, self.S)

    def _rnea(self, q_m, omega, qd_m, domega, qdd_m):
        M, nle = self._rows(q_m, omega, qd_m)
        a = np.zeros(self.model.nv)
        a[3:6] = domega
        a[6:] = qdd_m if self.S is None else self.S @ qdd_m
        a[:3] = -(M[0:3, 3:] @ a[3:] + nle[0:3]) / self.mass   # centre of mass does not accelerate
        return self.pin.rnea(self.model, self.data, self.q, self.v, a)

    def base_wrench(self, q_m, omega, qd_m, domega, qdd_m):
        """RNEA's base wrench for the motion (the centre of mass held still): [force, moment]."""
        return self._rnea(q_m, omega, qd_m, domega, qdd_m)[:6]

    def inverse_dynamics(self, q_m, omega, qd_m, domega, qdd_m):
        """``[tau_a (3), tau_m (n)]`` by RNEA: eq. (5) and (6) through Pinocchio. With no net force
        the base moment is the user's torque about any point, the centre of mass included."""
        tau = self._rnea(q_m, omega, qd_m, domega, qdd_m)
        return np.concatenate([tau[3:6], tau[6:] if self.S is None else self.S.T @ tau[6:]])


def mjcf(tree):
    """MJCF of an igen tree: a free body (the frame) and nested bodies with hinge joints, body
    frames at the joint origins, axes as at home. Massless bodies get MuJoCo's minimum (boundmass,
    boundinertia): 1e-12 kg and 1e-14 kg m^2, which MuJoCo requires of moving bodies."""
    nb = len(tree.bodies)
    children = {i: [j for j in range(1, nb) if tree.parent[j] == i] for i in range(nb)}

    def fmt(v):
        return " ".join(f"{x:.17g}" for x in v)

    def body(i, depth):
        pad = "  " * depth
        p = tree.parent[i] if i else 0
        pos = tree.origin0[i] - (tree.origin0[p] if i else 0.0)
        joint = "<freejoint/>" if i == 0 else f'<joint type="hinge" pos="0 0 0" axis="{fmt(tree.axis0[i])}"/>'
        inertial = ""
        if tree.mass[i] > 0 or np.any(tree.inertia0[i]):
            I = tree.inertia0[i]
            inertial = (f'<inertial pos="{fmt(tree.com0[i] - tree.origin0[i])}" mass="{tree.mass[i]:.17g}" '
                        f'fullinertia="{fmt([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"/>')
        inner = "\n".join(body(j, depth + 1) for j in children[i])
        return (f'{pad}<body name="{tree.bodies[i].name}" pos="{fmt(pos)}">{joint}{inertial}\n'
                f"{inner}\n{pad}</body>")

    return ('<mujoco><compiler boundmass="1e-12" boundinertia="1e-14"/><option gravity="0 0 0"/>\n'
            f"<worldbody>\n{body(0, 1)}\n</worldbody></mujoco>")


class MujocoLaw:
    """MuJoCo model of any igen tree; :meth:`__call__` is one lean evaluation of eq. (8). The free
    joint's linear velocity is in world axes, its angular velocity in body axes; the frame is held
    at the identity orientation, where both are frame axes (the law does not depend on it)."""

    def __init__(self, tree, Ia):
        import mujoco

        self.mj = mujoco
        self.m = mujoco.MjModel.from_xml_string(mjcf(tree))
        self.d = mujoco.MjData(self.m)
        nv = self.m.nv
        self.M = np.zeros((nv, nv))
        self.bias = np.zeros(nv)
        S = np.ascontiguousarray(tree.coupling[1:])
        self.S = None if S.shape[0] == S.shape[1] and np.array_equal(S, np.eye(len(S))) else S
        self.Ia = np.asarray(Ia, float)
        self.mass = float(np.sum(self.m.body_mass))

    def __call__(self, q_m, omega, qd_m, domega):
        mj, m, d, M, S = self.mj, self.m, self.d, self.M, self.S
        d.qpos[7:] = q_m if S is None else S @ q_m
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        mj.mj_crb(m, d)
        mj.mj_fullM(m, d, M)
        qvel = d.qvel
        qvel[3:6] = omega
        qvel[6:] = qd_m if S is None else S @ qd_m
        qvel[:3] = -(M[0:3, 3:] @ qvel[3:]) / self.mass      # centre of mass at rest
        mj.mj_comVel(m, d)
        mj.mj_rne(m, d, 0, self.bias)
        return _eliminate(M, M[3:6, 3:6], self.bias, self.mass, self.Ia, omega, domega, S)
