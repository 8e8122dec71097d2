"""The rendering law (paper, eq. 7-8): motor accelerations that make the user feel inertia I_a.

The user must feel ``tau_des = I_a Omega_dot + Omega x (I_a Omega)`` (eq. 7, with dM_a/dt = 0).
Equating it with eq. (5) and solving for the motor accelerations gives eq. (8):

    q_ddot = M12^+ [tau_des - M11 Omega_dot - (Omega x h + [dM11 dM12] Theta_dot)]

``M12^+`` is the minimum-norm right inverse ``M12^T (M12 M12^T)^-1``: equal to ``M12^-1`` for three
motors and the least-squares-smallest motor accelerations for more (the prototype's two flywheel
halves). It exists while ``M12`` keeps rank 3; ``singularity_measure`` is
``sigma_min / sigma_max`` of ``M12`` (1 = isotropic, 0 = gimbal lock, the DGG at theta = +-90 deg).
Inserting ``q_ddot`` into eq. (6) gives the motor torques: the control law.

**Singularity-robust inverse** (steering, issue 10): near a singular ``M12`` the exact inverse asks
for accelerations ~ 1/measure. With ``sr_threshold = m0 > 0`` the law becomes damped least squares,

    q_ddot = M12^T (M12 M12^T + lambda^2 I)^-1 rhs,
    lambda^2 = sr_damping^2 tr(M12 M12^T) (1 - measure / m0)^2   where measure < m0, else 0,

so it is *exactly* eq. (8) wherever ``measure >= m0`` and bounded at the singularity
(``|q_ddot| <= |rhs| / (2 lambda)``). The torque it does not render is
``rhs - M12 q_ddot = lambda^2 (M12 M12^T + lambda^2 I)^-1 rhs`` (eq. 5), which the simulation
reports against eq. (7). ``sr_damping`` is relative to ``sqrt(tr(M12 M12^T))`` (between
``sigma_max`` and ``sqrt(3) sigma_max``; cheaper than ``sigma_max`` in the kernel) so it is independent
of the device's scale. The same law is compiled in ``compiled/kernels.py::_law`` (parameters packed at the
end of the renderer's ``tf`` array, so the bench's reference step gets it through the same kernel).

**Null-space motion** (steering, issue 10) of a redundant device (``n > 3`` motors): the motor
accelerations that leave the user's torque unchanged, ``M12 x = 0``, are free; the law adds

    q_ddot += (I - M12^+ M12) z,    z = ns_gain grad_q(sigma_min/sigma_max) - ns_damping q_dot

(``M12^+`` the exact pseudo-inverse, so ``M12 (I - M12^+ M12) = 0``: eq. 5's torque is unchanged
to rounding, with or without the robust inverse). The gradient ascends the singularity measure (steers
away from gimbal lock) and the damping term brings the free motion to rest; the gradient is a forward
difference of step :data:`NS_GRADIENT_STEP` in each motor coordinate (the same formula in the kernel).
What it can do depends on the device's null space: for the prototype, whose only redundancy is its two
coaxial flywheel halves, ``I - M12^+ M12`` has zero gimbal rows (the free motion is the halves'
counter-rotation), so the gradient term is zero and only the damping acts (it equalizes the halves'
speeds); a device with a redundant gimbal gets the steering. ``ns_gain = ns_damping = 0``
(default): off, bit for bit the law without it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import SingularityError, format_below
from . import dynamics
from .tree import RigidBodyTree

DEFAULT_SINGULARITY_THRESHOLD = 1e-2
"""Below this ``sigma_min/sigma_max`` of M12 the law refuses to render (accelerations ~ 1/measure)."""

DEFAULT_SR_THRESHOLD = 0.05
"""Steering's default ``m0``: below this measure the singularity-robust inverse starts damping."""
DEFAULT_SR_DAMPING = 0.03
"""Steering's default ``sr_damping``: ``lambda = 0.03 sqrt(tr(M12 M12^T))`` at the singularity itself."""
NS_GRADIENT_STEP = 1e-6
"""Step (rad) of the forward difference of ``sigma_min/sigma_max`` in each motor coordinate (null space)."""


def sr_damping_squared(measure, trace, sr_threshold, sr_damping):
    """``lambda^2`` of the singularity-robust inverse (module docstring): zero where
    ``measure >= sr_threshold`` (or ``sr_threshold <= 0``: the exact law), rising quadratically in
    ``1 - measure / sr_threshold`` to ``sr_damping^2 trace`` at the singularity (``trace`` of
    ``M12 M12^T``)."""
    measure = np.asarray(measure, float)
    if not sr_threshold > 0:
        return np.zeros_like(measure)
    x = np.clip(1.0 - measure / sr_threshold, 0.0, 1.0)
    return sr_damping * sr_damping * np.asarray(trace, float) * x * x


class Rendering(NamedTuple):
    """Result of eq. (8) and (6) for a batch of states."""

    q_ddot: np.ndarray        # (..., n) motor accelerations, eq. (8)
    tau_m: np.ndarray         # (..., n) motor torques, eq. (6)
    tau_des: np.ndarray       # (..., 3) torque the user must feel, eq. (7)
    measure: np.ndarray       # (...) sigma_min / sigma_max of M12


def desired_torque(inertia_a, omega_B, domega_B):
    """Eq. (7): torque needed to rotate a rigid body of inertia ``I_a`` along the frame's motion.

    Parameters
    ----------
    inertia_a : array_like, shape (3, 3)
        The inertia to render, frame coordinates, kg m^2.
    omega_B, domega_B : array_like, shape (..., 3)
        The frame's angular velocity and acceleration, frame coordinates.

    Returns
    -------
    ndarray, shape (..., 3)
        ``tau_des = I_a Omega_dot + Omega x (I_a Omega)``, N m.
    """
    Ia = np.asarray(inertia_a, float)
    omega_B, domega_B = np.asarray(omega_B, float), np.asarray(domega_B, float)
    return np.einsum("ij,...j->...i", Ia, domega_B) + np.cross(omega_B, np.einsum("ij,...j->...i", Ia, omega_B))


def gram_inverse(M12, sr_threshold=0.0, sr_damping=0.0):
    """``(M12 M12^T + lambda^2 I)^-1`` and ``sigma_min/sigma_max`` of ``M12`` from one symmetric
    eigensolve; ``lambda = 0`` (the exact inverse) unless the singularity-robust inverse is on
    (:func:`sr_damping_squared`)."""
    G = M12 @ np.swapaxes(M12, -1, -2)
    lam, V = np.linalg.eigh(G)
    lam = np.maximum(lam, 0.0)
    measure = np.sqrt(lam[..., 0] / np.where(lam[..., -1] > 0, lam[..., -1], 1.0))
    lam = lam + sr_damping_squared(measure, np.trace(G, axis1=-2, axis2=-1), sr_threshold, sr_damping)[..., None]
    with np.errstate(divide="ignore"):
        inv_lam = np.where(lam > 0, 1.0 / np.where(lam > 0, lam, 1.0), np.inf)
    Ginv = np.einsum("...ik,...k,...jk->...ij", V, inv_lam, V)
    return Ginv, measure


def singularity_measure(tree: RigidBodyTree, q):
    """``sigma_min / sigma_max`` of ``M12`` at configurations ``q``: how far from losing a direction.

    Parameters
    ----------
    tree : RigidBodyTree
        The device.
    q : array_like, shape (..., n)
        Motor coordinates, rad.

    Returns
    -------
    ndarray, shape (...)
        1 isotropic, 0 singular (eq. 8 impossible; the DGG at theta = +-90 deg).
    """
    return gram_inverse(dynamics.mass_matrix(tree, q)[..., :3, 3:])[1]


def check_measure(measure, threshold, q=None):
    """Raise :class:`SingularityError` where ``measure < threshold``; name the first offending state."""
    measure = np.asarray(measure)
    bad = np.flatnonzero(~(measure >= threshold))        # NaN counts as below
    if bad.size:
        k = int(bad[0])
        where = ""
        if q is not None:
            qk = np.asarray(q).reshape(-1, np.shape(q)[-1])[k]
            where = " at q = [" + ", ".join(f"{np.degrees(v):.2f}" for v in qk) + "] deg"
        raise SingularityError(
            f"near a singular configuration{where}: M12 conditioning sigma_min/sigma_max = "
            f"{format_below(float(measure.reshape(-1)[k]), threshold, 3)}; the rendering law (eq. 8) cannot produce "
            "torque about every axis here (the DGG's gimbal lock is theta = +-90 deg)",
            measure=float(measure.reshape(-1)[k]), index=k)


def measure_gradient(tree: RigidBodyTree, q, step=NS_GRADIENT_STEP):
    """``d(sigma_min/sigma_max)/dq`` of ``M12`` at ``q (..., n)`` by forward differences (the kernel's
    formula): ``(measure(q + step e_k) - measure(q)) / step``, shape ``(..., n)``."""
    q = np.asarray(q, float)
    m0 = singularity_measure(tree, q)
    out = np.empty(q.shape)
    for k in range(q.shape[-1]):
        qk = q.copy()
        qk[..., k] += step
        out[..., k] = (singularity_measure(tree, qk) - m0) / step
    return out


def null_space_term(tree: RigidBodyTree, q, q_dot, M12, ns_gain, ns_damping):
    """``(I - M12^+ M12) z`` with ``z = ns_gain grad(measure) - ns_damping q_dot`` (module
    docstring), zero for a device without redundancy (3 motors) or with both gains zero."""
    q_dot = np.asarray(q_dot, float)
    if M12.shape[-1] <= 3 or not (ns_gain > 0 or ns_damping > 0):
        return np.zeros_like(q_dot)
    z = -ns_damping * q_dot
    if ns_gain > 0:
        z = z + ns_gain * measure_gradient(tree, q)
    Ginv, _ = gram_inverse(M12)
    u = np.einsum("...ij,...j->...i", M12, z)
    return z - np.einsum("...ji,...jk,...k->...i", M12, Ginv, u)


def render(tree: RigidBodyTree, q, omega_B, q_dot, domega_B, inertia_a,
           threshold: float | None = DEFAULT_SINGULARITY_THRESHOLD, sr_threshold: float = 0.0,
           sr_damping: float = 0.0, ns_gain: float = 0.0, ns_damping: float = 0.0) -> Rendering:
    """Eq. (7)-(8) then (6) for a batch of states.

    Parameters
    ----------
    tree : RigidBodyTree
        The device (M12 of rank 3).
    q, q_dot : array_like, shape (..., n)
        Motor coordinates (rad) and rates (rad/s).
    omega_B, domega_B : array_like, shape (..., 3)
        The frame's prescribed angular velocity and acceleration, frame coordinates.
    inertia_a : array_like, shape (3, 3)
        The inertia the user must feel, kg m^2.
    threshold : float or None
        Singularity threshold on ``sigma_min / sigma_max`` of ``M12``; ``None`` returns the measure
        and possibly non-finite values instead of raising.
    sr_threshold, sr_damping : float
        The singularity-robust inverse (module docstring); ``sr_threshold = 0`` (default) is the
        exact eq. (8).
    ns_gain, ns_damping : float
        The null-space motion (module docstring; ``rad^2/s^2`` per unit gradient of the measure, and
        ``1/s``); zero (default): off.

    Returns
    -------
    Rendering
        ``q_ddot (..., n)`` (eq. 8), ``tau_m (..., n)`` (eq. 6), ``tau_des (..., 3)`` (eq. 7),
        ``measure (...)``.

    Raises
    ------
    SingularityError
        Where ``measure < threshold``, naming the first such state.
    """
    kin = dynamics.kinematics(tree, q)
    M = dynamics.mass_matrix(tree, q, kin)
    b = dynamics.bias(tree, q, omega_B, q_dot, kin)
    M11, M12, M21, M22 = dynamics.partition(M)
    domega_B = np.asarray(domega_B, float)
    tau_des = desired_torque(inertia_a, omega_B, domega_B)
    rhs = tau_des - np.einsum("...ij,...j->...i", M11, domega_B) - b[..., :3]
    Ginv, measure = gram_inverse(M12, sr_threshold, sr_damping)
    if threshold is not None:
        check_measure(measure, threshold, q)
    with np.errstate(invalid="ignore"):
        q_ddot = np.einsum("...ji,...jk,...k->...i", M12, Ginv, rhs)
        if ns_gain > 0 or ns_damping > 0:
            q_ddot = q_ddot + null_space_term(tree, q, q_dot, M12, ns_gain, ns_damping)
    tau_m = (np.einsum("...ij,...j->...i", M21, domega_B) + np.einsum("...ij,...j->...i", M22, q_ddot)
             + b[..., 3:])
    return Rendering(q_ddot, tau_m, tau_des, measure)
