"""Rigid-body tree of an inertia generator (paper, sections II and IV-B).

A device is the hand-held frame B (the root) and a tree of rigid bodies hanging from it through
revolute joints. Everything is described at the *home* configuration (all motor coordinates zero)
in frame coordinates B, SI units:

* each body: mass, centre of mass, inertia about the centre of mass (B axes at home);
* each joint: a unit axis and a point on it (B coordinates at home), the parent body, and the motor
  that drives it with a ratio (joint angle = ratio * motor coordinate). Several joints may share a
  motor (the flywheel concept's ring pairs); each joint has exactly one motor.

At configuration q a body's pose is the product of exponentials of its ancestors' joint twists
(``R_i = R_parent Exp(a0_i s_i)``), which for the DGG gives exactly the paper's XYZ Euler angles.

The tree is immutable; algorithms are free functions over it (``igen_cli.model.dynamics``), as in
Pinocchio. Its arrays are precomputed once so the hot path never touches Python objects.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ModelError

_AXIS_TOL = 1e-9


@dataclass(frozen=True)
class Body:
    """One rigid body. The root (the frame) has ``parent=None`` and no joint."""

    name: str
    mass: float
    com: tuple = (0.0, 0.0, 0.0)
    inertia: tuple = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    parent: str | None = None
    axis: tuple | None = None
    origin: tuple = (0.0, 0.0, 0.0)
    motor: str | None = None
    ratio: float = 1.0


@dataclass(frozen=True, eq=False)
class RigidBodyTree:
    """Immutable device model: bodies in topological order (the frame first) and motor names.

    ``wheels`` names the motors that spin continuously (flywheels): their initial speed is the
    scenario's wheel speed and their washout returns to a nominal speed, not to a home angle.

    Array attributes (``nb`` bodies, ``n`` motors), all in frame coordinates at home:
    ``mass (nb,)``, ``com0 (nb,3)``, ``inertia0 (nb,3,3)``, ``axis0 (nb,3)`` (zero for the frame),
    ``origin0 (nb,3)``, ``parent (nb,)`` (-1 for the frame), ``motor_index (nb,)`` (-1 for the frame),
    ``ratio (nb,)``, ``coupling (nb,n)`` (joint rate = coupling @ q_dot), ``ancestors (nb,nb)``
    (``ancestors[i, j]`` is True when joint j lies on the path from the frame to body i, j itself
    included).
    """

    bodies: tuple
    motors: tuple
    wheels: tuple = ()
    mass: np.ndarray = field(init=False, repr=False)
    com0: np.ndarray = field(init=False, repr=False)
    inertia0: np.ndarray = field(init=False, repr=False)
    axis0: np.ndarray = field(init=False, repr=False)
    origin0: np.ndarray = field(init=False, repr=False)
    parent: np.ndarray = field(init=False, repr=False)
    motor_index: np.ndarray = field(init=False, repr=False)
    ratio: np.ndarray = field(init=False, repr=False)
    coupling: np.ndarray = field(init=False, repr=False)
    ancestors: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        bodies = tuple(self.bodies)
        motors = tuple(self.motors)
        object.__setattr__(self, "bodies", bodies)
        object.__setattr__(self, "motors", motors)
        object.__setattr__(self, "wheels", tuple(self.wheels))
        _validate(bodies, motors)
        unknown = [w for w in self.wheels if w not in motors]
        if unknown:
            raise ModelError(f"wheels {unknown} are not motors {list(motors)}")
        index = {b.name: i for i, b in enumerate(bodies)}
        nb, n = len(bodies), len(motors)
        arrays = {
            "mass": np.array([b.mass for b in bodies], dtype=float),
            "com0": np.array([b.com for b in bodies], dtype=float).reshape(nb, 3),
            "inertia0": np.array([b.inertia for b in bodies], dtype=float).reshape(nb, 3, 3),
            "axis0": np.array([b.axis if b.axis is not None else (0, 0, 0) for b in bodies], dtype=float),
            "origin0": np.array([b.origin for b in bodies], dtype=float).reshape(nb, 3),
            "parent": np.array([index[b.parent] if b.parent else -1 for b in bodies], dtype=np.int64),
            "motor_index": np.array([motors.index(b.motor) if b.motor else -1 for b in bodies], dtype=np.int64),
            "ratio": np.array([b.ratio if b.parent else 0.0 for b in bodies], dtype=float),
        }
        coupling = np.zeros((nb, n))
        for i in range(1, nb):
            coupling[i, arrays["motor_index"][i]] = arrays["ratio"][i]
        ancestors = np.zeros((nb, nb), dtype=bool)
        for i in range(1, nb):
            j = i
            while j > 0:
                ancestors[i, j] = True
                j = arrays["parent"][j]
        arrays["coupling"] = coupling
        arrays["ancestors"] = ancestors
        for key, value in arrays.items():
            value.setflags(write=False)
            object.__setattr__(self, key, value)

    @property
    def n_motors(self) -> int:
        return len(self.motors)

    @property
    def total_mass(self) -> float:
        return float(self.mass.sum())

    def body(self, name: str) -> Body:
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(name)


MAX_BODY_MASS_KG = 1e4
MAX_BODY_INERTIA_KG_M2 = 1e3
MAX_LENGTH_M = 1e2
"""Bounds on one body's mass, inertia entries and positions. A hand-held device weighs about a
kilogram, has about 1e-3 kg m^2 and is a few centimetres across: a value past these bounds is a
unit slip or an overflow (``1e308`` passed as finite, then made the mass matrix ``inf``), not a
device. The rendered inertia's bound is the same (:data:`igen_cli.sim.scenario.MAX_INERTIA_KG_M2`)."""


def _check_size(body, what, value, bound, unit):
    largest = float(np.abs(np.asarray(value, dtype=float)).max(initial=0.0))
    if not largest <= bound:
        raise ModelError(f"body {body.name!r}: {what} {largest:g} {unit} is beyond {bound:g} {unit} (a hand-held "
                         "device's bodies are ~1 kg, ~1e-3 kg m^2, centimetres: a unit slip?)")


def _validate(bodies, motors):
    if not bodies:
        raise ModelError("a device needs at least the frame body")
    if bodies[0].parent is not None:
        raise ModelError(f"body {bodies[0].name!r}: the first body is the frame and has no parent")
    if len(set(motors)) != len(motors):
        raise ModelError(f"duplicate motor names in {list(motors)}")
    seen = set()
    driven = set()
    for k, b in enumerate(bodies):
        if b.name in seen:
            raise ModelError(f"duplicate body name {b.name!r}")
        if not (np.isfinite(b.mass) and b.mass >= 0):
            raise ModelError(f"body {b.name!r}: mass must be finite and >= 0, got {b.mass}")
        inertia = np.asarray(b.inertia, dtype=float)
        if inertia.shape != (3, 3) or not np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-15):
            raise ModelError(f"body {b.name!r}: inertia must be a symmetric 3x3 matrix")
        _check_size(b, "mass", b.mass, MAX_BODY_MASS_KG, "kg")
        _check_size(b, "inertia", inertia, MAX_BODY_INERTIA_KG_M2, "kg m^2")
        _check_size(b, "com", b.com, MAX_LENGTH_M, "m")
        _check_size(b, "origin", b.origin, MAX_LENGTH_M, "m")
        if k > 0:
            if b.parent is None or b.parent not in seen:
                raise ModelError(f"body {b.name!r}: parent {b.parent!r} must be a body listed before it")
            axis = np.asarray(b.axis if b.axis is not None else (0, 0, 0), dtype=float)
            if axis.shape != (3,) or abs(np.linalg.norm(axis) - 1.0) > _AXIS_TOL:
                raise ModelError(f"body {b.name!r}: joint axis must be a unit 3-vector, got {b.axis}")
            if b.motor not in motors:
                raise ModelError(f"body {b.name!r}: motor {b.motor!r} is not one of {list(motors)}")
            if not (np.isfinite(b.ratio) and b.ratio != 0):
                raise ModelError(f"body {b.name!r}: ratio must be finite and non-zero")
            driven.add(b.motor)
        seen.add(b.name)
    idle = [m for m in motors if m not in driven]
    if idle:
        raise ModelError(f"motors {idle} drive no joint")
    if sum(b.mass for b in bodies) <= 0:
        raise ModelError("the device has no mass")
