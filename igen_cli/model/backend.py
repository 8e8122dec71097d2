"""One dynamics facade, two backends: the numpy reference and the compiled production path.

``get_backend("numpy")`` is the readable reference (:mod:`.dynamics`, :mod:`.rendering`);
``get_backend("compiled")`` is the numba path that the simulator and the bench run
(:mod:`.compiled`). Both give the same functions over any :class:`~igen_cli.model.tree.RigidBodyTree`,
batched over any leading shape ``...`` of the state arrays:

=========================  ====================================================  =========
function                   quantity                                              paper
=========================  ====================================================  =========
``mass_matrix``            ``M(q) (..., N, N)``, ``N = 3 + n``                   eq. (2)
``bias``                   velocity terms ``Omega x h + dM Theta_dot - dT/dq``   eq. (5-6)
``inverse_dynamics``       ``[tau_a, tau_m]`` of a motion                        eq. (5-6)
``forward_dynamics``       ``(domega_B, q_ddot)`` under applied torques          eq. (5-6)
``render``                 the rendering law, a :class:`~.rendering.Rendering`   eq. (7-8), (6)
``singularity_measure``    ``sigma_min / sigma_max`` of ``M12``                  eq. (8)
``kinetic_energy``         ``T = 1/2 Theta_dot^T M Theta_dot``                   eq. (1-2)
``angular_momentum``       ``[M11 M12] Theta_dot``                               eq. (4)
``locked_inertia``         ``M11``                                               eq. (4)
=========================  ====================================================  =========

Why a facade: the physics oracles (sympy derivation, Pinocchio, energy and momentum laws, the
rendering law, the singularity) are written once against it and run on both backends, so the
compiled kernel, which re-derives M (by composite inertias) and the Newton-Euler projection (by
subtree wrench sums), is checked by every independent route, not only against the reference.

The compiled backend builds its :class:`~.compiled.FastDynamics` / :class:`~.compiled.FastRenderer`
per call (packing a tree costs microseconds), so the facade is thread-safe; the hot loops (simulate,
the bench) keep their own instances.
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from . import dynamics, rendering
from .compiled import FastDynamics, FastRenderer
from .rendering import DEFAULT_SINGULARITY_THRESHOLD, Rendering
from .tree import RigidBodyTree

BACKENDS = ("numpy", "compiled")
"""The backend names :func:`get_backend` accepts: the reference first."""


class Backend:
    """The dynamics of a rigid-body tree (eq. 1-8) through one implementation.

    Subclasses give ``mass_matrix``, ``bias``, ``inverse_dynamics``, ``forward_dynamics``, ``render``
    and ``singularity_measure``; the quantities made of ``M`` (``kinetic_energy``,
    ``angular_momentum``, ``locked_inertia``) are defined here once, from the backend's own ``M``.
    Every state argument carries any leading shape ``...``: ``q, q_dot, q_ddot, tau_m (..., n)``,
    ``omega_B, domega_B, tau_a (..., 3)`` (SI units, frame coordinates B).
    """

    name = ""

    def __repr__(self):
        return f"<igen model backend {self.name!r}>"

    def mass_matrix(self, tree: RigidBodyTree, q):
        """Eq. (2)'s generalized inertia matrix.

        Parameters
        ----------
        tree : RigidBodyTree
            The device.
        q : array_like, shape (..., n)
            Motor coordinates, rad.

        Returns
        -------
        ndarray, shape (..., 3 + n, 3 + n)
            ``M``, symmetric positive definite, kg m^2.
        """
        raise NotImplementedError

    def bias(self, tree: RigidBodyTree, q, omega_B, q_dot):
        """The velocity terms of eq. (5)-(6) (accelerations zero).

        Parameters
        ----------
        tree : RigidBodyTree
            The device.
        q, q_dot : array_like, shape (..., n)
            Motor coordinates (rad) and rates (rad/s).
        omega_B : array_like, shape (..., 3)
            The frame's angular velocity, frame coordinates, rad/s.

        Returns
        -------
        ndarray, shape (..., 3 + n)
            ``Omega x h + [dM] Theta_dot - dT/dq``, N m.
        """
        raise NotImplementedError

    def inverse_dynamics(self, tree: RigidBodyTree, q, omega_B, q_dot, domega_B, q_ddot):
        """Eq. (5) and (6): the generalized forces of a motion.

        Parameters
        ----------
        tree : RigidBodyTree
            The device.
        q, q_dot, q_ddot : array_like, shape (..., n)
            Motor coordinates, rates and accelerations (rad, rad/s, rad/s^2).
        omega_B, domega_B : array_like, shape (..., 3)
            The frame's angular velocity and acceleration, frame coordinates.

        Returns
        -------
        ndarray, shape (..., 3 + n)
            ``[tau_a, tau_m]``: the user's torque on the frame about the system's centre of mass
            (frame coordinates) and the motor torques, N m.
        """
        raise NotImplementedError

    def forward_dynamics(self, tree: RigidBodyTree, q, omega_B, q_dot, tau_a, tau_m):
        """The inverse of eq. (5)-(6): ``M Theta_ddot = [tau_a, tau_m] - bias``.

        Parameters
        ----------
        tree : RigidBodyTree
            The device.
        q, q_dot : array_like, shape (..., n)
            Motor coordinates (rad) and rates (rad/s).
        omega_B : array_like, shape (..., 3)
            The frame's angular velocity, rad/s.
        tau_a : array_like, shape (..., 3)
            The user's torque on the frame, N m.
        tau_m : array_like, shape (..., n)
            The motor torques, N m.

        Returns
        -------
        domega_B : ndarray, shape (..., 3)
            The frame's angular acceleration, rad/s^2.
        q_ddot : ndarray, shape (..., n)
            The motor accelerations, rad/s^2.
        """
        raise NotImplementedError

    def render(self, tree: RigidBodyTree, q, omega_B, q_dot, domega_B, inertia_a,
               threshold: float | None = DEFAULT_SINGULARITY_THRESHOLD, sr_threshold: float = 0.0,
               sr_damping: float = 0.0, ns_gain: float = 0.0, ns_damping: float = 0.0) -> Rendering:
        """The rendering law: eq. (7), eq. (8) (minimum-norm ``M12^+``), then eq. (6).

        Parameters
        ----------
        tree : RigidBodyTree
            The device (at least 3 motors, ``M12`` of rank 3).
        q, q_dot : array_like, shape (..., n)
            Motor coordinates (rad) and rates (rad/s).
        omega_B, domega_B : array_like, shape (..., 3)
            The frame's prescribed angular velocity and acceleration.
        inertia_a : array_like, shape (3, 3)
            The inertia the user must feel, frame coordinates, kg m^2.
        threshold : float or None
            Singularity threshold on ``sigma_min / sigma_max`` of ``M12``; ``None`` returns the
            measure and possibly non-finite accelerations instead of raising.

        Returns
        -------
        Rendering
            ``q_ddot``, ``tau_m``, ``tau_des``, ``measure``.

        Raises
        ------
        SingularityError
            Where the measure is below ``threshold`` (the first such state is named).
        """
        raise NotImplementedError

    def singularity_measure(self, tree: RigidBodyTree, q):
        """``sigma_min / sigma_max`` of ``M12``: 1 isotropic, 0 at a singularity (eq. 8 impossible).

        Parameters
        ----------
        tree : RigidBodyTree
            The device.
        q : array_like, shape (..., n)
            Motor coordinates, rad.

        Returns
        -------
        ndarray, shape (...)
        """
        raise NotImplementedError

    def kinetic_energy(self, tree: RigidBodyTree, q, omega_B, q_dot):
        """Eq. (1)-(2): ``T = 1/2 Theta_dot^T M Theta_dot``, J, shape ``(...)``, with this backend's
        M (:func:`igen_cli.model.dynamics.kinetic_energy`)."""
        return dynamics.kinetic_energy(tree, q, omega_B, q_dot, M=self.mass_matrix(tree, q))

    def angular_momentum(self, tree: RigidBodyTree, q, omega_B, q_dot):
        """``h = [M11 M12] Theta_dot`` (eq. 4): the angular momentum about the centre of mass, frame
        coordinates, N m s, shape ``(..., 3)``, with this backend's M."""
        return dynamics.angular_momentum(tree, q, omega_B, q_dot, M=self.mass_matrix(tree, q))

    def locked_inertia(self, tree: RigidBodyTree, q):
        """``M11`` (eq. 4): the device's inertia with the motors locked, kg m^2, shape ``(..., 3, 3)``,
        from this backend's M."""
        return dynamics.locked_inertia(tree, q, M=self.mass_matrix(tree, q))


class NumpyBackend(Backend):
    """The readable reference: :mod:`igen_cli.model.dynamics` and :mod:`igen_cli.model.rendering`."""

    name = "numpy"

    def mass_matrix(self, tree, q):
        return dynamics.mass_matrix(tree, q)

    def bias(self, tree, q, omega_B, q_dot):
        return dynamics.bias(tree, q, omega_B, q_dot)

    def inverse_dynamics(self, tree, q, omega_B, q_dot, domega_B, q_ddot):
        return dynamics.inverse_dynamics(tree, q, omega_B, q_dot, domega_B, q_ddot)

    def forward_dynamics(self, tree, q, omega_B, q_dot, tau_a, tau_m):
        return dynamics.forward_dynamics(tree, q, omega_B, q_dot, tau_a, tau_m)

    def render(self, tree, q, omega_B, q_dot, domega_B, inertia_a, threshold=DEFAULT_SINGULARITY_THRESHOLD,
               sr_threshold=0.0, sr_damping=0.0, ns_gain=0.0, ns_damping=0.0):
        return rendering.render(tree, q, omega_B, q_dot, domega_B, inertia_a, threshold, sr_threshold, sr_damping,
                                ns_gain, ns_damping)

    def singularity_measure(self, tree, q):
        return rendering.singularity_measure(tree, q)

    def kinetic_energy(self, tree, q, omega_B, q_dot):
        return dynamics.kinetic_energy(tree, q, omega_B, q_dot)

    def angular_momentum(self, tree, q, omega_B, q_dot):
        return dynamics.angular_momentum(tree, q, omega_B, q_dot)

    def locked_inertia(self, tree, q):
        return dynamics.locked_inertia(tree, q)


class CompiledBackend(Backend):
    """The production path: the numba kernels of :mod:`igen_cli.model.compiled`."""

    name = "compiled"

    def mass_matrix(self, tree, q):
        return FastDynamics(tree).mass_matrix_batch(q)

    def bias(self, tree, q, omega_B, q_dot):
        return FastDynamics(tree).bias_batch(q, omega_B, q_dot)

    def inverse_dynamics(self, tree, q, omega_B, q_dot, domega_B, q_ddot):
        return FastRenderer(tree, np.zeros((3, 3)), threshold=None).inverse_dynamics_batch(
            q, omega_B, q_dot, domega_B, q_ddot)

    def forward_dynamics(self, tree, q, omega_B, q_dot, tau_a, tau_m):
        return FastDynamics(tree).forward_batch(q, omega_B, q_dot, tau_a, tau_m)

    def render(self, tree, q, omega_B, q_dot, domega_B, inertia_a, threshold=DEFAULT_SINGULARITY_THRESHOLD,
               sr_threshold=0.0, sr_damping=0.0, ns_gain=0.0, ns_damping=0.0):
        return Rendering(*FastRenderer(tree, inertia_a, threshold, sr_threshold, sr_damping, ns_gain, ns_damping)
                         .render_batch(q, omega_B, q_dot, domega_B))

    def singularity_measure(self, tree, q):
        q = np.asarray(q, dtype=float)
        zeros3 = np.zeros(q.shape[:-1] + (3,))
        return FastRenderer(tree, np.zeros((3, 3)), threshold=None).render_batch(q, zeros3, np.zeros_like(q),
                                                                               zeros3)[3]


class GenericCompiledBackend(CompiledBackend):
    """The compiled backend with the rendering law on the generic kernel (``FastRenderer(...,
    specialise=False)``): what a tree the generator of :mod:`.compiled.specialise` does not handle
    gets, and the loop the compiled integrator and bench share. ``"compiled"`` renders through the
    kernel generated for the tree; the physics oracles of the law run on both."""

    name = "compiled-generic"

    def render(self, tree, q, omega_B, q_dot, domega_B, inertia_a, threshold=DEFAULT_SINGULARITY_THRESHOLD,
               sr_threshold=0.0, sr_damping=0.0, ns_gain=0.0, ns_damping=0.0):
        return Rendering(*FastRenderer(tree, inertia_a, threshold, sr_threshold, sr_damping, ns_gain, ns_damping,
                                       specialise=False).render_batch(q, omega_B, q_dot, domega_B))

    def singularity_measure(self, tree, q):
        q = np.asarray(q, dtype=float)
        zeros3 = np.zeros(q.shape[:-1] + (3,))
        return FastRenderer(tree, np.zeros((3, 3)), threshold=None, specialise=False).render_batch(
            q, zeros3, np.zeros_like(q), zeros3)[3]


LAW_BACKENDS = BACKENDS + ("compiled-generic",)
"""Every implementation of the rendering law: :data:`BACKENDS` and the compiled one on its generic
kernel (:class:`GenericCompiledBackend`), for the physics oracles of the law."""

_BACKENDS = {"numpy": NumpyBackend(), "compiled": CompiledBackend(), "compiled-generic": GenericCompiledBackend()}


def get_backend(name: str = "compiled") -> Backend:
    """The backend called ``name``.

    Parameters
    ----------
    name : {"numpy", "compiled", "compiled-generic"}
        ``"numpy"``, the reference, or ``"compiled"``, production (the default); ``"compiled-generic"``
        renders on the generic kernel instead of the tree's specialised one.

    Returns
    -------
    Backend

    Raises
    ------
    ModelError
        For any other name.
    """
    try:
        return _BACKENDS[name]
    except KeyError:
        raise ModelError(f"unknown model backend {name!r}; expected one of {list(LAW_BACKENDS)}") from None
