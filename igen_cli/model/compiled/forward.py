"""The compiled forward dynamics of one device: :class:`FastDynamics` and its :class:`ForwardKernel`.

``M(q) Theta_ddot = tau - b`` (the inverse of eq. 5-6) over the kernels of :mod:`.kernels`, and the
two pieces on their own (``M`` of eq. 2, the velocity terms ``b``); held to
:func:`igen_cli.model.dynamics.forward_dynamics` by the physics tests (every backend, every tree).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..tree import RigidBodyTree
from ..jitcache import compiling
from .kernels import _bias_rows, _forward_one, _mass_matrix_rows, _scratch_size, forward_rows
from .layout import as_f64 as _f64
from .layout import pack as _pack
from .layout import stack_rows as _stack


class ForwardKernel(NamedTuple):
    """The compiled forward dynamics for use *inside other numba code* (see :attr:`FastDynamics.kernel`).

    Call ``function(*args, Q, OMEGA, QDOT, TAU, scratch, OUT)`` from an ``@njit`` function
    (``function`` is :func:`forward_rows`, ``args = (ti, tf, motor_inertia)``: the packed tree and
    the added motor inertia), with ``scratch`` from :meth:`FastDynamics.scratch`. Note for numba's
    on-disk cache: a cached caller embeds this kernel's machine code, and numba invalidates the
    caller's cache only when the *caller's* source file changes; after editing this module, touch
    the caller (or delete its ``__pycache__/*.nbi``)."""

    function: object
    args: tuple


class FastDynamics:
    """Forward dynamics of a device, compiled: ``M(q) Theta_ddot = [tau_a, tau_m] - b(q, Omega, q_dot)``.

    The inverse of eq. (5)-(6) (the frame free, as in ``dynamics.forward_dynamics``, which is the
    reference this is tested against at 1e-12): ``M`` of eq. (2) by composite inertias and ``b`` by
    the Newton-Euler recursion at zero accelerations, the same kernels as :class:`FastRenderer`,
    then a Cholesky solve (``M`` is symmetric positive definite). ``motor_inertia (n,)``, optional,
    is added to the diagonal of ``M22``: the drive train's reflected rotor and gearhead inertia
    ``J_rotor ratio^2``, which the rigid-body tree does not hold (zero: exactly the tree).

    One state costs ~2 us from Python (call overhead included), a batch ~0.5 us a state. Used by
    :func:`igen_cli.sim.simulate.replay_check` and, through :attr:`kernel`, by the simulated bench's
    plant (``igen_cli.bench.plant``). Owns a scratch buffer: one instance per thread.
    """

    def __init__(self, tree: RigidBodyTree, motor_inertia=None):
        self.tree = tree
        self.n = tree.n_motors
        self.nb = len(tree.bodies)
        mi = np.zeros(self.n) if motor_inertia is None else np.array(motor_inertia, dtype=np.float64)
        if mi.shape != (self.n,) or not np.all(np.isfinite(mi)) or np.any(mi < 0):
            raise ValueError(f"motor_inertia: expected {self.n} finite values >= 0, got {mi!r}")
        mi.setflags(write=False)
        self.motor_inertia = mi
        self._ti, self._tf = _pack(tree, np.zeros((3, 3)))
        self._mi = np.array(mi)                 # writeable copy: the kernels' one signature
        self._buf = self.scratch()

    def scratch(self):
        """A fresh scratch buffer for :attr:`kernel` (one per thread or per caller)."""
        return np.zeros(_scratch_size(self.nb, self.n + 3))

    @property
    def kernel(self) -> ForwardKernel:
        """``ForwardKernel(forward_rows, (ti, tf, motor_inertia))`` for compiled callers."""
        return ForwardKernel(forward_rows, (self._ti, self._tf, self._mi))

    def forward_one(self, q, omega_B, q_dot, tau_a, tau_m):
        """Accelerations at one state under applied torques: ``M Theta_ddot = tau - b``.

        Parameters
        ----------
        q, q_dot : array_like, shape (n,)
            Motor coordinates (rad) and rates (rad/s).
        omega_B : array_like, shape (3,)
            The frame's angular velocity, rad/s.
        tau_a : array_like, shape (3,)
            The user's torque on the frame about the centre of mass, frame coordinates, N m.
        tau_m : array_like, shape (n,)
            The motor torques, N m.

        Returns
        -------
        domega_B : ndarray, shape (3,)
            The frame's angular acceleration, rad/s^2.
        q_ddot : ndarray, shape (n,)
            The motor accelerations, rad/s^2.
        """
        n = self.n
        q, omega_B, q_dot = _f64(q), _f64(omega_B), _f64(q_dot)
        tau_a, tau_m = np.asarray(tau_a, dtype=np.float64), np.asarray(tau_m, dtype=np.float64)
        if q.shape != (n,) or q_dot.shape != (n,) or tau_m.shape != (n,) or omega_B.shape != (3,) \
                or tau_a.shape != (3,):
            raise ValueError(f"forward_one: expected q, q_dot, tau_m of shape ({n},) and omega_B, tau_a of "
                             f"shape (3,), got {q.shape}, {q_dot.shape}, {tau_m.shape}, {omega_B.shape}, "
                             f"{tau_a.shape}")
        tau = np.empty(n + 3)
        tau[:3] = tau_a
        tau[3:] = tau_m
        out = _forward_one(self._ti, self._tf, self._mi, q, omega_B, q_dot, tau, self._buf)
        return out[:3], out[3:]

    def forward_batch(self, q, omega_B, q_dot, tau_a, tau_m):
        """:meth:`forward_one` over a batch: ``q, q_dot, tau_m (..., n)``, ``omega_B, tau_a (..., 3)``
        (one common leading shape) -> ``(domega_B (..., 3), q_ddot (..., n))``."""
        n = self.n
        lead, (Q, W, QD, TA, TM) = _stack("forward_batch", (q, n, "q"), (omega_B, 3, "omega_B"),
                                          (q_dot, n, "q_dot"), (tau_a, 3, "tau_a"), (tau_m, n, "tau_m"))
        tau = np.concatenate([TA, TM], axis=1)
        out = np.empty_like(tau)
        forward_rows(self._ti, self._tf, self._mi, Q, W, QD, tau, self._buf, out)
        return out[:, :3].reshape(lead + (3,)), out[:, 3:].reshape(lead + (n,))

    def mass_matrix_batch(self, q):
        """Eq. (2)'s ``M (..., 3 + n, 3 + n)`` at ``q (..., n)``, plus ``diag(0, motor_inertia)``: the
        matrix :meth:`forward_batch` solves with (the tree's own ``M`` when ``motor_inertia`` is zero).

        Parameters
        ----------
        q : array_like, shape (..., n)
            Motor coordinates, rad.

        Returns
        -------
        ndarray, shape (..., 3 + n, 3 + n)
            Symmetric, kg m^2.
        """
        n = self.n
        N = n + 3
        lead, (Q,) = _stack("mass_matrix_batch", (q, n, "q"))
        out = np.empty((Q.shape[0], N * N))
        _mass_matrix_rows(self._ti, self._tf, Q, self._buf, out)
        M = out.reshape(lead + (N, N))
        M[..., 3 + np.arange(n), 3 + np.arange(n)] += self.motor_inertia
        return M

    def bias_batch(self, q, omega_B, q_dot):
        """The velocity terms ``b (..., 3 + n)`` of eq. (5)-(6) (accelerations zero):
        ``Omega x h + dM/dt Theta_dot - dT/dq``, by the compiled Newton-Euler recursion.

        Parameters
        ----------
        q, q_dot : array_like, shape (..., n)
            Motor coordinates (rad) and rates (rad/s).
        omega_B : array_like, shape (..., 3)
            The frame's angular velocity in frame coordinates, rad/s.

        Returns
        -------
        ndarray, shape (..., 3 + n)
            ``[b_a (N m), b_m (N m)]``.
        """
        n = self.n
        lead, (Q, W, QD) = _stack("bias_batch", (q, n, "q"), (omega_B, 3, "omega_B"), (q_dot, n, "q_dot"))
        out = np.empty((Q.shape[0], n + 3))
        _bias_rows(self._ti, self._tf, Q, W, QD, self._buf, out)
        return out.reshape(lead + (n + 3,))

    def warmup(self):
        """Compile (or load from the cache) the kernels now; returns ``self``."""
        z, z3 = np.zeros(self.n), np.zeros(3)
        with compiling((_forward_one, forward_rows, _mass_matrix_rows, _bias_rows), "forward"):
            self.forward_one(z, z3, z, z3, z)
            self.forward_batch(z[None], z3[None], z[None], z3[None], z[None])
            self.mass_matrix_batch(z[None])
            self.bias_batch(z[None], z3[None], z[None])
        return self
