"""Double gimbal gyroscope (paper, section II-A, Fig. 1).

frame -> gimbal 1 (X, phi) -> gimbal 2 (Y, theta) -> flywheel (Z, psi): the product of exponentials
about X, Y, Z at home is the paper's XYZ Euler sequence R = Rx(phi) Ry(theta) Rz(psi). Every body is
concentric (centre of mass at the centre of rotation). The gimbals may be massless, as in the
paper's section III comparison. M12 loses rank at theta = +-90 deg (gimbal lock), where the
flywheel axis aligns with gimbal 1's.
"""

from igen_cli.concepts import Concept, body_schema
from igen_cli.config.schema import Mapping
from igen_cli.model.tree import Body, RigidBodyTree

X, Y, Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
GIMBAL_MOTORS = ("gimbal1", "gimbal2")


def gimbal_chain(frame, gimbal1, gimbal2, wheels, coupled=True):
    """Bodies of a DGG: frame, two gimbals, and one or more flywheel bodies spinning about gimbal 2's
    Z axis; with ``coupled`` all wheels share one motor, otherwise each has its own."""
    def props(p):
        return dict(mass=p["mass_kg"], inertia=p["inertia_kg_m2"], com=p.get("com_m", (0.0, 0.0, 0.0)))

    bodies = [Body("frame", **props(frame)),
              Body("gimbal1", parent="frame", axis=X, motor="gimbal1", **props(gimbal1)),
              Body("gimbal2", parent="gimbal1", axis=Y, motor="gimbal2", **props(gimbal2))]
    names = ["flywheel"] if len(wheels) == 1 else [f"flywheel{k + 1}" for k in range(len(wheels))]
    wheel_motors = ["flywheel"] * len(wheels) if coupled else names
    for name, motor, p in zip(names, wheel_motors, wheels):
        bodies.append(Body(name, parent="gimbal2", axis=Z, motor=motor, **props(p)))
    motors = GIMBAL_MOTORS + tuple(dict.fromkeys(wheel_motors))
    return RigidBodyTree(bodies, motors, wheels=tuple(dict.fromkeys(wheel_motors)))


class DoubleGimbalGyroscope(Concept):
    name = "dgg"
    description = "double gimbal gyroscope: gimbal 1 (X), gimbal 2 (Y), flywheel (Z), concentric (II-A)"
    schema = Mapping({
        "frame": body_schema("the hand-held frame"),
        "gimbal1": body_schema("outer gimbal, rotates about frame X (phi)", optional=True),
        "gimbal2": body_schema("inner gimbal, rotates about gimbal 1's Y (theta)", optional=True),
        "flywheel": body_schema("flywheel, spins about gimbal 2's Z (psi)"),
    })

    def build(self, params):
        return gimbal_chain(params["frame"], params["gimbal1"], params["gimbal2"], [params["flywheel"]])
