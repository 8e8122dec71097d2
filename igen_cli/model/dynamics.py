"""Generic dynamics of a rigid-body tree in the hand-held frame (paper, eq. 1-6 and section IV-B).

This is the plain-numpy *reference* path. Every function accepts a batch: state arrays carry any
leading shape ``...`` (``q (..., n)``, ``omega_B (..., 3)``), and results carry the same one.
``igen_cli.model.compiled`` is the compiled backend held to it (both behind ``igen_cli.model.backend``).

Conventions: generalized speeds ``Theta_dot = [Omega_B (3), q_dot (n)]``; ``Omega_B`` is the frame's
angular velocity in frame coordinates (what an IMU on the frame measures); all vectors are in frame
coordinates B; the system's centre of mass is fixed (no external force, gravity neglected), so
translational kinetic energy is taken relative to it (section IV-B).

Two independent routes are used on purpose:

* ``mass_matrix`` builds M from body Jacobians (eq. 2: ``T = 1/2 Theta_dot^T M Theta_dot``);
* ``inverse_dynamics`` is a Newton-Euler recursion (accelerations of every body, d'Alembert forces
  projected on the partial velocities, i.e. Kane's equations in the quasi-velocities Omega), which
  yields eq. (5) in its first three rows and eq. (6) in the others without differentiating M.

Their agreement (``M @ Theta_ddot + bias == inverse_dynamics``) and the energy balance
``dT/dt = tau_a . Omega + tau_m . q_dot`` are the tests that keep both honest.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .tree import RigidBodyTree


class Kinematics(NamedTuple):
    """Poses at a configuration, frame coordinates: rotations ``R (...,nb,3,3)``, centres of mass
    ``com (...,nb,3)``, joint axes ``axis (...,nb,3)``, joint origins ``origin (...,nb,3)`` and
    inertias about the centres of mass ``inertia (...,nb,3,3)``."""

    R: np.ndarray
    com: np.ndarray
    axis: np.ndarray
    origin: np.ndarray
    inertia: np.ndarray


def hat(v):
    """Skew matrix of ``v (...,3)``: ``hat(v) @ x == cross(v, x)``."""
    v = np.asarray(v)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2)


def axis_rotation(axis, angle):
    """Rodrigues' formula: rotation by ``angle (...)`` about the unit ``axis (3,)``."""
    K = hat(np.asarray(axis, dtype=float))
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _mv(A, v):
    return np.einsum("...ij,...j->...i", A, v)


def joint_angles(tree: RigidBodyTree, q):
    """Joint angles ``s (..., nb)`` from motor coordinates (zero for the frame)."""
    return np.asarray(q, dtype=float) @ tree.coupling.T


def kinematics(tree: RigidBodyTree, q) -> Kinematics:
    """Product-of-exponentials poses of every body at motor coordinates ``q``.

    Parameters
    ----------
    tree : RigidBodyTree
        The device.
    q : array_like, shape (..., n)
        Motor coordinates, rad.

    Returns
    -------
    Kinematics
        Rotations, centres of mass, joint axes and origins, inertias about the centres of mass.
    """
    s = joint_angles(tree, q)
    batch = s.shape[:-1]
    nb = len(tree.bodies)
    R = np.empty(batch + (nb, 3, 3))
    t = np.empty(batch + (nb, 3))
    axis = np.zeros(batch + (nb, 3))
    origin = np.zeros(batch + (nb, 3))
    R[..., 0, :, :] = np.eye(3)
    t[..., 0, :] = 0.0
    for i in range(1, nb):
        p = tree.parent[i]
        a0, o0 = tree.axis0[i], tree.origin0[i]
        E = axis_rotation(a0, s[..., i])
        Rp = R[..., p, :, :]
        R[..., i, :, :] = Rp @ E
        t[..., i, :] = _mv(Rp, o0 - _mv(E, o0)) + t[..., p, :]
        axis[..., i, :] = _mv(Rp, a0)
        origin[..., i, :] = _mv(Rp, o0) + t[..., p, :]
    com = np.einsum("...bij,bj->...bi", R, tree.com0) + t
    # two-operand contractions throughout: numpy's einsum runs a three-operand one as one nested
    # loop (7x slower at 2500 states) and optimize= costs a path search per call
    inertia = np.einsum("...bij,bjk->...bik", R, tree.inertia0) @ np.swapaxes(R, -1, -2)
    return Kinematics(R, com, axis, origin, inertia)


def jacobians(tree: RigidBodyTree, kin: Kinematics):
    """Body Jacobians w.r.t. ``Theta_dot``: angular ``Jw (...,nb,3,N)`` and the linear velocity of
    each centre of mass relative to the frame origin ``Jv (...,nb,3,N)``."""
    batch = kin.com.shape[:-2]
    nb, n = len(tree.bodies), tree.n_motors
    Jw = np.zeros(batch + (nb, 3, 3 + n))
    Jv = np.zeros(batch + (nb, 3, 3 + n))
    Jw[..., :3] = np.eye(3)
    Jw[..., 3:] = np.einsum("ij,...jxm->...ixm", tree.ancestors, kin.axis[..., None] * tree.coupling[:, None, :])
    Jv[..., :3] = -hat(kin.com)
    lever = kin.com[..., :, None, :] - kin.origin[..., None, :, :]
    swept = np.cross(kin.axis[..., None, :, :], lever)
    Jv[..., 3:] = np.einsum("...ijx,jm->...ixm", tree.ancestors[..., None] * swept, tree.coupling)
    return Jw, Jv


def mass_matrix(tree: RigidBodyTree, q, kin: Kinematics | None = None, jac=None):
    """Generalized inertia matrix of eq. (2), translational part about the system's centre of mass
    (section IV-B), from the body Jacobians.

    Parameters
    ----------
    tree : RigidBodyTree
        The device.
    q : array_like, shape (..., n)
        Motor coordinates, rad.
    kin : Kinematics, optional
        ``kinematics(tree, q)`` when already computed.
    jac : tuple, optional
        ``jacobians(tree, kin)`` when already computed (the same arrays either way).

    Returns
    -------
    ndarray, shape (..., 3 + n, 3 + n)
        ``M``, symmetric positive definite, kg m^2: ``T = 1/2 Theta_dot^T M Theta_dot``.
    """
    kin = kinematics(tree, q) if kin is None else kin
    Jw, Jv = jacobians(tree, kin) if jac is None else jac
    rot = np.einsum("...bxi,...bxj->...ij", Jw, kin.inertia @ Jw)
    trans = np.einsum("...bxi,...bxj->...ij", tree.mass[:, None, None] * Jv, Jv)
    P = np.einsum("b,...bxi->...xi", tree.mass, Jv)
    return rot + trans - np.einsum("...xi,...xj->...ij", P, P) / tree.total_mass


def partition(M):
    """The blocks ``M11, M12, M21, M22`` of eq. (4): frame rows/columns first."""
    return M[..., :3, :3], M[..., :3, 3:], M[..., 3:, :3], M[..., 3:, 3:]


def inverse_dynamics(tree: RigidBodyTree, q, omega_B, q_dot, domega_B, q_ddot, kin=None, jac=None):
    """Generalized forces of a motion: eq. (5) and eq. (6), by a Newton-Euler recursion,
    independently of ``mass_matrix``.

    Parameters
    ----------
    tree : RigidBodyTree
        The device.
    q, q_dot, q_ddot : array_like, shape (..., n)
        Motor coordinates, rates and accelerations (rad, rad/s, rad/s^2).
    omega_B, domega_B : array_like, shape (..., 3)
        The frame's angular velocity and acceleration, frame coordinates (rad/s, rad/s^2).
    kin : Kinematics, optional
        ``kinematics(tree, q)`` when already computed.
    jac : tuple, optional
        ``jacobians(tree, kin)`` when already computed (the same arrays either way).

    Returns
    -------
    ndarray, shape (..., 3 + n)
        ``[tau_a, tau_m]``, N m: ``tau_a`` the torque the user applies to the frame about the
        system's centre of mass, frame coordinates; ``tau_m`` the motor torques (friction ``Phi``
        neglected).
    """
    kin = kinematics(tree, q) if kin is None else kin
    omega_B, domega_B = np.asarray(omega_B, float), np.asarray(domega_B, float)
    rate = joint_angles(tree, q_dot)
    accel = joint_angles(tree, q_ddot)
    nb = len(tree.bodies)
    batch = kin.com.shape[:-2]
    w = np.empty(batch + (nb, 3))
    dw = np.empty(batch + (nb, 3))
    a_origin = np.empty(batch + (nb, 3))  # acceleration of each joint origin relative to the frame origin
    a_com = np.empty(batch + (nb, 3))
    w[..., 0, :] = omega_B
    dw[..., 0, :] = domega_B
    a_origin[..., 0, :] = 0.0
    for i in range(nb):
        if i > 0:
            p = tree.parent[i]
            ax = kin.axis[..., i, :]
            w[..., i, :] = w[..., p, :] + ax * rate[..., i, None]
            dw[..., i, :] = (dw[..., p, :] + np.cross(w[..., p, :], ax) * rate[..., i, None]
                             + ax * accel[..., i, None])
            r = kin.origin[..., i, :] - kin.origin[..., p, :]
            a_origin[..., i, :] = (a_origin[..., p, :] + np.cross(dw[..., p, :], r)
                                   + np.cross(w[..., p, :], np.cross(w[..., p, :], r)))
        r = kin.com[..., i, :] - kin.origin[..., i, :]
        a_com[..., i, :] = (a_origin[..., i, :] + np.cross(dw[..., i, :], r)
                            + np.cross(w[..., i, :], np.cross(w[..., i, :], r)))
    a_frame_origin = -np.einsum("b,...bx->...x", tree.mass, a_com) / tree.total_mass
    force = tree.mass[:, None] * (a_com + a_frame_origin[..., None, :])
    Iw = _mv(kin.inertia, w)
    moment = _mv(kin.inertia, dw) + np.cross(w, Iw)
    Jw, Jv = jacobians(tree, kin) if jac is None else jac
    return np.einsum("...bxi,...bx->...i", Jw, moment) + np.einsum("...bxi,...bx->...i", Jv, force)


def bias(tree: RigidBodyTree, q, omega_B, q_dot, kin=None, jac=None):
    """Velocity terms of eq. (5)-(6): ``Omega x h + dM/dt Theta_dot - dT/dq`` (accelerations zero).

    Parameters
    ----------
    tree : RigidBodyTree
        The device.
    q, q_dot : array_like, shape (..., n)
        Motor coordinates (rad) and rates (rad/s).
    omega_B : array_like, shape (..., 3)
        The frame's angular velocity, frame coordinates, rad/s.
    kin : Kinematics, optional
        ``kinematics(tree, q)`` when already computed.
    jac : tuple, optional
        ``jacobians(tree, kin)`` when already computed (the same arrays either way).

    Returns
    -------
    ndarray, shape (..., 3 + n)
        ``b``, N m.
    """
    zeros3 = np.zeros(np.shape(omega_B))
    return inverse_dynamics(tree, q, omega_B, q_dot, zeros3, np.zeros(np.shape(q_dot)), kin, jac)


def speeds(omega_B, q_dot):
    """Stack ``Theta_dot = [Omega_B, q_dot]``."""
    return np.concatenate([np.asarray(omega_B, float), np.asarray(q_dot, float)], axis=-1)


def kinetic_energy(tree: RigidBodyTree, q, omega_B, q_dot, M=None):
    """Kinetic energy ``T = 1/2 Theta_dot^T M Theta_dot`` (eq. 1-2).

    Parameters
    ----------
    tree : RigidBodyTree
        The device.
    q, q_dot : array_like, shape (..., n)
        Motor coordinates (rad) and rates (rad/s).
    omega_B : array_like, shape (..., 3)
        The frame's angular velocity, rad/s.
    M : array_like, shape (..., 3 + n, 3 + n), optional
        The mass matrix at ``q`` when already computed (another backend's, in
        :mod:`igen_cli.model.backend`); by default :func:`mass_matrix`.

    Returns
    -------
    ndarray, shape (...)
        ``T``, J.
    """
    v = speeds(omega_B, q_dot)
    M = mass_matrix(tree, q) if M is None else M
    return 0.5 * np.einsum("...i,...ij,...j->...", v, M, v)


def angular_momentum(tree: RigidBodyTree, q, omega_B, q_dot, M=None):
    """Total angular momentum about the centre of mass: ``h = [M11 M12] Theta_dot`` (eq. 4).

    Parameters
    ----------
    tree : RigidBodyTree
        The device.
    q, q_dot : array_like, shape (..., n)
        Motor coordinates (rad) and rates (rad/s).
    omega_B : array_like, shape (..., 3)
        The frame's angular velocity, rad/s.
    M : array_like, shape (..., 3 + n, 3 + n), optional
        The mass matrix at ``q`` when already computed; by default :func:`mass_matrix`.

    Returns
    -------
    ndarray, shape (..., 3)
        ``h``, frame coordinates, N m s.
    """
    v = speeds(omega_B, q_dot)
    M = mass_matrix(tree, q) if M is None else M
    return np.einsum("...ij,...j->...i", M[..., :3, :], v)


def locked_inertia(tree: RigidBodyTree, q, M=None):
    """The device's own inertia at a configuration with the motors locked: ``M11`` (eq. 4).

    Parameters
    ----------
    tree : RigidBodyTree
        The device.
    q : array_like, shape (..., n)
        Motor coordinates, rad.
    M : array_like, shape (..., 3 + n, 3 + n), optional
        The mass matrix at ``q`` when already computed; by default :func:`mass_matrix`.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        kg m^2, frame coordinates.
    """
    M = mass_matrix(tree, q) if M is None else M
    return np.asarray(M)[..., :3, :3]


def forward_dynamics(tree: RigidBodyTree, q, omega_B, q_dot, tau_a, tau_m):
    """Accelerations under applied torques, the inverse of eq. (5)-(6): ``M Theta_ddot = tau - bias``.

    Parameters
    ----------
    tree : RigidBodyTree
        The device.
    q, q_dot : array_like, shape (..., n)
        Motor coordinates (rad) and rates (rad/s).
    omega_B : array_like, shape (..., 3)
        The frame's angular velocity, rad/s.
    tau_a : array_like, shape (..., 3)
        The user's torque on the frame about the centre of mass, frame coordinates, N m.
    tau_m : array_like, shape (..., n)
        The motor torques, N m.

    Returns
    -------
    domega_B : ndarray, shape (..., 3)
        The frame's angular acceleration, rad/s^2.
    q_ddot : ndarray, shape (..., n)
        The motor accelerations, rad/s^2.
    """
    kin = kinematics(tree, q)
    M = mass_matrix(tree, q, kin)
    rhs = np.concatenate([np.asarray(tau_a, float), np.asarray(tau_m, float)], -1)
    rhs = rhs - bias(tree, q, omega_B, q_dot, kin)
    acc = np.linalg.solve(M, rhs[..., None])[..., 0]
    return acc[..., :3], acc[..., 3:]


def com_position(tree: RigidBodyTree, q):
    """System centre of mass relative to the frame origin, frame coordinates.

    Parameters
    ----------
    tree : RigidBodyTree
        The device.
    q : array_like, shape (..., n)
        Motor coordinates, rad.

    Returns
    -------
    ndarray, shape (..., 3)
        m, frame coordinates (it moves in the frame as the bodies turn: section IV-B).
    """
    kin = kinematics(tree, q)
    return np.einsum("b,...bx->...x", tree.mass, kin.com) / tree.total_mass
