"""Python side of the compiled backend's data layout: the packed tree and the state arrays.

The kernels (:mod:`.kernels`) are compiled for exactly one signature each, so everything they get
goes through here first:

* :func:`pack` flattens a :class:`~igen_cli.model.tree.RigidBodyTree` (and a rendered inertia
  ``I_a``) into one int64 and one float64 array; ``kernels._unpack`` reads the same layout back as
  views (change both together);
* :func:`as_f64` and :func:`stack_rows` turn the caller's state arrays into C-contiguous, writeable
  float64 ``(B, k)`` rows and check their shapes.

Per-body quantities live in flat float arrays, body i's 3-vector at ``[3i:3i+3]`` and its 3x3
matrix row-major at ``[9i:9i+9]``; the N x N mass matrix row-major. Flat indexing keeps the
per-state code free of stride arithmetic (about 20 % faster than 2-D/3-D views, measured).
"""

from __future__ import annotations

import weakref

import numpy as np

from ..tree import RigidBodyTree


def pack(tree: RigidBodyTree, inertia_a, sr=(0.0, 0.0, 0.0, 0.0), generic=False):
    """The packed tree ``(ti (5, nb) int64, tf float64)`` with ``inertia_a``, the total mass and the
    steering's ``sr = (sr_threshold, sr_damping[, ns_gain, ns_damping])`` (zeros: the exact eq. 8).

    Parameters
    ----------
    tree : RigidBodyTree
        The device.
    inertia_a : array_like, shape (3, 3)
        The inertia to render (eq. 7), baked in; zeros when only the dynamics are wanted.
    generic : bool
        Every body :data:`GENERIC` and no constant mass matrix (the reference layout the rotor
        paths are tested against, and the constant matrix's own computation).

    Returns
    -------
    ti : ndarray, shape (5, nb), int64
        ``parent``, ``motor_index`` (the frame's -1 as 0, never read), ``active`` (mass or inertia),
        ``has_inertia``, the body's kind (:func:`rotor_kinds`; all :data:`GENERIC` is always valid),
        the frame's :data:`CONSTANT_M` when every other body is a rotor on the frame.
    tf : ndarray, float64
        ``ratio, mass, com0, inertia0, axis0, origin0, inertia_a`` flattened, then the total mass,
        then ``sr_threshold, sr_damping, ns_gain, ns_damping`` (``kernels._sr``), then with
        :data:`CONSTANT_M` that mass matrix (N x N row-major, the generic kernel's at q = 0).
    """
    nb = len(tree.bodies)
    has_inertia = np.any(np.reshape(tree.inertia0, (nb, 9)) != 0.0, axis=1)
    kinds, constant_m = (np.zeros(nb, dtype=np.int64), None) if generic else _kinds_of(tree)
    ti = np.array([tree.parent, np.maximum(tree.motor_index, 0),   # the frame's -1 is never read
                   (tree.mass != 0.0) | has_inertia, has_inertia, kinds], dtype=np.int64)
    tf = np.concatenate([np.reshape(x, -1) for x in (tree.ratio, tree.mass, tree.com0, tree.inertia0,
                                                     tree.axis0, tree.origin0, inertia_a)]
                        + [[float(np.sum(tree.mass))], [float(x) for x in (tuple(sr) + (0.0, 0.0))[:4]]]
                        + ([constant_m] if constant_m is not None else [])
                        ).astype(np.float64)
    return ti, tf


_KINDS = weakref.WeakKeyDictionary()


def _kinds_of(tree):
    """``(ti[4], the constant mass matrix flattened or None)`` of ``tree``, once per tree (the tree
    is immutable): ~0.1 ms of numpy for the kinds, ~0.4 ms for the flywheels' matrix, against
    ~20 us for the rest of :func:`pack`, which a sweep calls for every point."""
    hit = _KINDS.get(tree)
    if hit is None:
        kinds = rotor_kinds(tree)
        constant = len(kinds) > 1 and bool(np.all(kinds[1:] != GENERIC) and np.all(np.asarray(tree.parent[1:]) == 0))
        kinds[0] = CONSTANT_M if constant else GENERIC
        m = _generic_mass_matrix_at_home(tree) if constant else None
        hit = _KINDS[tree] = (kinds, m)
    return hit


def _generic_mass_matrix_at_home(tree):
    """``M`` at ``q = 0`` (flattened) by the compiled kernel's generic path (every kind
    :data:`GENERIC`): the constant matrix stays the compiled route's own, so the tests that hold
    the kernels to the numpy reference still compare two computations."""
    from .kernels import _mass_matrix_rows, _scratch_size
    nb, N = len(tree.bodies), tree.n_motors + 3
    ti, tf = pack(tree, np.zeros((3, 3)), generic=True)
    out = np.empty((1, N * N))
    _mass_matrix_rows(ti, tf, np.zeros((1, tree.n_motors)), np.zeros(_scratch_size(nb, N)), out)
    return out[0]


GENERIC, ROTOR, LEAF_ROTOR = 0, 1, 2
"""Kinds of body in the packed tree's last row (``ti[4]``), read by ``kernels._kinematics``."""
CONSTANT_M = 1
"""``ti[4, 0]`` (the frame's kind) when every other body is a balanced rotor on the frame (the
flywheels concept): no body's inertia or centre of mass in frame coordinates depends on ``q``, so
neither does the mass matrix, packed once at the end of ``tf`` and copied by ``kernels._mass_matrix``
(the law and the plant's four forward-dynamics stages skip its ~0.27 us each)."""

ROTOR_TOL = 1e-12
"""Relative tolerance of :func:`rotor_kinds`' tests (a balanced rotor's data is usually exact)."""


def rotor_kinds(tree: RigidBodyTree):
    """``(nb,)`` int64: :data:`ROTOR` for a body whose joint turns it about an axis of symmetry of its
    inertia with its centre of mass on that axis (a balanced flywheel), :data:`LEAF_ROTOR` for such a
    body without children, :data:`GENERIC` otherwise (the frame too).

    Why: such a body's inertia and centre of mass in its parent's frame do not depend on its own
    angle (``E I0 E^T = I0`` and ``E (c0 - o0) = c0 - o0`` for the joint's rotation ``E``), so the
    kinematics take them from the parent's pose and skip the rotation products; a leaf rotor's own
    pose is read by nobody, so its rotation is not even formed. The same results to rounding (the
    flywheels are six such rotors on a frame; the DGG's and the prototype's wheels are leaf rotors
    of a gimbal). The tests are relative, ``ROTOR_TOL``: the axis unit, ``I0 = alpha 1 + beta a
    a^T`` and the centre of mass's distance from the joint's axis line."""
    nb = len(tree.bodies)
    kinds = np.zeros(nb, dtype=np.int64)
    has_child = np.zeros(nb, dtype=bool)
    has_child[np.asarray(tree.parent[1:], dtype=np.int64)] = True
    I0 = np.reshape(tree.inertia0, (nb, 3, 3))
    for i in range(1, nb):
        a = np.asarray(tree.axis0[i], dtype=float)
        if abs(float(a @ a) - 1.0) > ROTOR_TOL:           # the kinematics' Rodrigues uses |a|^2
            continue
        u = a / np.sqrt(a @ a)
        ia = float(u @ I0[i] @ u)
        alpha = 0.5 * (np.trace(I0[i]) - ia)
        sym = alpha * np.eye(3) + (ia - alpha) * np.outer(u, u)
        if np.max(np.abs(I0[i] - sym)) > ROTOR_TOL * np.max(np.abs(I0[i])):
            continue
        r = np.asarray(tree.com0[i], dtype=float) - np.asarray(tree.origin0[i], dtype=float)
        off = r - (r @ u) * u
        scale = max(np.max(np.abs(tree.com0[i])), np.max(np.abs(tree.origin0[i])))
        if np.max(np.abs(off)) > ROTOR_TOL * scale:
            continue
        kinds[i] = ROTOR if has_child[i] else LEAF_ROTOR
    return kinds


def as_f64(x):
    """``x`` as a C-contiguous, writeable float64 array: the one type the kernels are compiled for."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    return a if a.flags.writeable else a.copy()


def stack_rows(name, *arrays):
    """C-contiguous float64 ``(B, k)`` views of ``(..., k)`` arrays sharing one leading shape.

    Parameters
    ----------
    name : str
        The caller's name, for the error message.
    *arrays : tuple of (array_like, int, str)
        Each array with its last dimension ``k`` and its name.

    Returns
    -------
    lead : tuple
        The common leading shape.
    rows : list of ndarray
        Each array reshaped to ``(B, k)``, ``B = prod(lead)``.

    Raises
    ------
    ValueError
        On a wrong last dimension or leading shapes that differ.
    """
    out = []
    lead = None
    for x, k, what in arrays:
        a = as_f64(x)
        if a.ndim < 1 or a.shape[-1] != k:
            raise ValueError(f"{name}: {what} must have shape (..., {k}), got {a.shape}")
        if lead is None:
            lead = a.shape[:-1]
        elif a.shape[:-1] != lead:
            raise ValueError(f"{name}: {what} has leading shape {a.shape[:-1]}, expected {lead}")
        out.append(a.reshape(-1, k))
    return lead, out


_F64 = np.dtype(np.float64)


def ready_rows(B, *arrays):
    """True when every ``(array, k)`` of ``arrays`` is already what the kernels take: a
    C-contiguous, writeable float64 ``ndarray`` of shape ``(B, k)`` (``B`` from the first): rows
    that :func:`stack_rows` would pass through uncopied (its conversions and reshapes cost ~12 us a
    call, more than the kernel for a batch of 8 states). ``FastRenderer.render_batch`` no longer
    asks: numba's dispatcher makes the same check in C (``renderer._strict``)."""
    for a, k in arrays:
        if type(a) is not np.ndarray or a.dtype is not _F64 or a.shape != (B, k):
            return False
        f = a.flags
        if not (f.c_contiguous and f.writeable):
            return False
    return True
