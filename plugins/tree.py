"""A general rigid-body tree written out in the device file: any gimbal/flywheel arrangement.

Each body names its parent (the first body is the frame and has none), its joint axis and a point
on it at home (frame coordinates), the motor that drives the joint and the ratio (joint angle =
ratio x motor coordinate; two joints may share a motor). ``wheels`` lists the motors that spin
continuously (their initial speed is the scenario's wheel speed). A DGG or the flywheel concept can
be written this way too; ``tests/test_contract.py`` checks that such a file matches the dedicated
plugin.
"""

from igen_cli.concepts import Concept
from igen_cli.config.schema import Inertia, ListOf, Mapping, Number, SchemaError, String, Vector
from igen_cli.model.tree import Body, RigidBodyTree

BODY = Mapping({
    "name": String(doc="unique body name"),
    "parent": String(default=None, doc="parent body (omit for the frame, the first body)"),
    "mass_kg": Number(minimum=0.0, doc="mass"),
    "inertia_kg_m2": Inertia(doc="about the centre of mass, frame axes at home"),
    "com_m": Vector(default=[0.0, 0.0, 0.0], doc="centre of mass at home, frame coordinates"),
    "axis": Vector(default=None, unit=True, doc="unit joint axis at home, frame coordinates"),
    "origin_m": Vector(default=[0.0, 0.0, 0.0], doc="a point on the joint axis at home"),
    "motor": String(default=None, doc="motor driving the joint"),
    "ratio": Number(default=1.0, doc="joint angle / motor angle"),
})


class GeneralTree(Concept):
    name = "tree"
    description = "any tree of bodies on revolute joints, written out body by body"
    schema = Mapping({
        "bodies": ListOf(BODY, min_length=2, unique="name", doc="the frame first, then every body"),
        "wheels": ListOf(String(), default=[], doc="motors that spin continuously (flywheels)"),
    })

    def build(self, params):
        bodies, motors = [], []
        for k, b in enumerate(params["bodies"]):
            where = ("params", "bodies", k)
            if k > 0 and (b["axis"] is None or b["motor"] is None or b["parent"] is None):
                raise SchemaError(where, f"body {b['name']!r} needs parent, axis and motor")
            if k == 0 and (b["parent"] is not None or b["axis"] is not None or b["motor"] is not None):
                raise SchemaError(where, f"body {b['name']!r} is the frame (the first body): no parent, axis or motor")
            if k > 0 and b["parent"] not in [x.name for x in bodies]:
                raise SchemaError(where + ("parent",), f"{b['parent']!r} is not a body listed before {b['name']!r}")
            if b["motor"] is not None and b["motor"] not in motors:
                motors.append(b["motor"])
            bodies.append(Body(b["name"], b["mass_kg"], b["com_m"], b["inertia_kg_m2"], b["parent"], b["axis"],
                               b["origin_m"], b["motor"], b["ratio"]))
        unknown = [w for w in params["wheels"] if w not in motors]
        if unknown:
            raise SchemaError(("params", "wheels"), f"{unknown} are not motors of this tree ({', '.join(motors)})")
        return RigidBodyTree(bodies, tuple(motors), wheels=tuple(params["wheels"]))
