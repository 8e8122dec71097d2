"""Three orthogonal flywheel axes (paper, section II-B, with section III's six-ring arrangement).

Each axis k has a pair of thin rings on opposite walls at +-offset along k, spinning together about k
on one motor (so the centre of mass stays at the geometric centre). The rings sit off the centre, so
their translational energy ``1/2 m |Omega x r|^2`` adds ``m (offset^2)`` to the two other axes.

Locked inertia per axis: ``I_frame + 2 I_axial + 4 (I_transverse + m d^2)``. With section III's
numbers (1.882e-3, 0.285e-3, 0.143e-3 kg m^2, 0.102 kg) the paper's I_t = 5.11e-3 kg m^2 requires
``d = sqrt((5.11e-3 - 1.882e-3 - 2*0.285e-3 - 4*0.143e-3) / (4*0.102)) = 0.0715 m``: a ring centre
3.5 mm inside the 75 mm half-width of the 15 cm box with 2 mm walls.
"""

from igen_cli.concepts import Concept, body_schema
from igen_cli.config.schema import Mapping, Number
from igen_cli.errors import ModelError
from igen_cli.model.tree import Body, RigidBodyTree

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


class ThreeFlywheels(Concept):
    name = "flywheels"
    description = "three orthogonal flywheel axes, a ring pair per axis on opposite walls (II-B)"
    schema = Mapping({
        "frame": body_schema("the hand-held frame"),
        "ring": Mapping({
            "mass_kg": Number(minimum=0.0, doc="mass of one ring"),
            "axial_inertia_kg_m2": Number(minimum=0.0, doc="about the ring's spin axis"),
            "transverse_inertia_kg_m2": Number(minimum=0.0, doc="about a diameter, through its centre"),
            "offset_m": Number(minimum=0.0, doc="distance from the device centre to each ring's centre"),
        }, doc="one of the six identical rings"),
    })

    def build(self, params):
        f, r = params["frame"], params["ring"]
        Ia, It = r["axial_inertia_kg_m2"], r["transverse_inertia_kg_m2"]
        if Ia > 2 * It * (1 + 1e-6):
            raise ModelError(f"ring: axial inertia {Ia:g} > 2 x transverse {It:g} breaks the triangle inequality")
        bodies = [Body("frame", mass=f["mass_kg"], inertia=f["inertia_kg_m2"])]
        for k, (name, axis) in enumerate(AXES.items()):
            diag = [It, It, It]
            diag[k] = Ia
            inertia = ((diag[0], 0, 0), (0, diag[1], 0), (0, 0, diag[2]))
            for sign, side in ((1, "+"), (-1, "-")):
                centre = tuple(sign * r["offset_m"] * a for a in axis)
                bodies.append(Body(f"ring_{name}{side}", mass=r["mass_kg"], com=centre, inertia=inertia,
                                   parent="frame", axis=axis, origin=centre, motor=f"wheel_{name}"))
        motors = tuple(f"wheel_{n}" for n in AXES)
        return RigidBodyTree(bodies, motors, wheels=motors)
