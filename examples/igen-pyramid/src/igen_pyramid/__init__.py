"""An example igen concept: three identical flywheels whose spin axes form a pyramid.

The wheels' axes are tilted by ``tilt_deg`` from the frame's Z axis and spaced 120 deg apart in
azimuth; each wheel sits ``offset_m`` from the centre along its own axis. With ``tilt_deg`` at
54.7356 deg (``acos(1/sqrt(3))``) the axes are mutually orthogonal: the paper's three-flywheel
concept (section II-B) turned onto its corner, and with ``offset_m: 0`` the locked inertia is
isotropic; the offset moves the centre of mass up Z, which lowers the X and Y inertia about it by
``m |c|^2`` (section IV-B). Smaller tilts trade Z authority against X/Y.

It follows the plugin rules of :mod:`igen_cli.concepts`: a ``schema`` for the ``params:`` section
(units in the key names; ``tilt_deg`` carries its ``scale`` to radians, so ``build`` sees SI), a
``build`` that returns a :class:`~igen_cli.model.tree.RigidBodyTree` whose first body is the frame,
an ``example`` for the contract test, and the entry point in ``pyproject.toml``.
"""

from __future__ import annotations

import math

from igen_cli.concepts import Concept, body_schema
from igen_cli.config.schema import Mapping, Number
from igen_cli.errors import ModelError
from igen_cli.model.tree import Body, RigidBodyTree

__all__ = ["PyramidWheels"]


def wheel_axes(tilt_rad: float):
    """Unit spin axes of the three wheels, frame coordinates, 120 deg apart about Z."""
    s, c = math.sin(tilt_rad), math.cos(tilt_rad)
    return [(s * math.cos(a), s * math.sin(a), c) for a in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)]


def _rotated_inertia(axis, axial, transverse):
    """Inertia of a disc spinning about ``axis``: ``I_t 1 + (I_a - I_t) a a^T`` (frame axes)."""
    return tuple(tuple((transverse if i == j else 0.0) + (axial - transverse) * axis[i] * axis[j]
                       for j in range(3)) for i in range(3))


class PyramidWheels(Concept):
    """Three flywheels on a pyramid of axes; motors ``wheel_a``, ``wheel_b``, ``wheel_c``."""

    name = "pyramid"
    description = "three flywheels whose axes form a pyramid about Z (example plugin)"
    schema = Mapping({
        "frame": body_schema("the hand-held frame"),
        "wheel": Mapping({
            "mass_kg": Number(minimum=0.0, doc="mass of one wheel"),
            "axial_inertia_kg_m2": Number(minimum=0.0, doc="about the wheel's spin axis"),
            "transverse_inertia_kg_m2": Number(minimum=0.0, doc="about a diameter, through its centre"),
        }, doc="one of the three identical wheels"),
        "tilt_deg": Number(default=54.7356, minimum=0.0, maximum=90.0, scale=math.pi / 180,
                           doc="angle of each spin axis from frame Z (54.7356: orthogonal axes)"),
        "offset_m": Number(default=0.05, minimum=0.0, doc="distance from the centre to each wheel, along its axis"),
    })
    example = {
        "frame": {"mass_kg": 0.4, "inertia_kg_m2": [1.5e-3, 1.5e-3, 1.5e-3]},
        "wheel": {"mass_kg": 0.1, "axial_inertia_kg_m2": 2.9e-4, "transverse_inertia_kg_m2": 1.5e-4},
    }

    def build(self, params):
        """The tree: the frame, then one revolute wheel per axis (eq. 1-4 are generic over it)."""
        f, w, tilt = params["frame"], params["wheel"], params["tilt_deg"]
        Ia, It = w["axial_inertia_kg_m2"], w["transverse_inertia_kg_m2"]
        if Ia > 2 * It * (1 + 1e-6):
            # a combination the schema cannot express: say which key, the loader adds file:line:col
            raise ModelError(f"wheel: axial inertia {Ia:g} > 2 x transverse {It:g} breaks the triangle inequality")
        if tilt < 1e-3:
            raise ModelError("tilt_deg: three parallel axes render nothing about X and Y (M12 is singular)")
        bodies = [Body("frame", mass=f["mass_kg"], inertia=f["inertia_kg_m2"])]
        motors = ("wheel_a", "wheel_b", "wheel_c")
        for motor, axis in zip(motors, wheel_axes(tilt)):
            centre = tuple(params["offset_m"] * a for a in axis)
            bodies.append(Body(motor, mass=w["mass_kg"], com=centre, inertia=_rotated_inertia(axis, Ia, It),
                               parent="frame", axis=axis, origin=centre, motor=motor))
        return RigidBodyTree(bodies, motors, wheels=motors)
