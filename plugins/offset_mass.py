"""The paper's prototype (section IV): a DGG whose bodies' centres of mass are offset.

Section IV-B: the centres of mass of frame, gimbals and flywheels do not coincide with the system's
centre of mass, so each body's translational kinetic energy about the (fixed) system centre of mass
enters T. Motor 1 is lumped into the frame, motors 2-4 into the inner gimbal. The flywheel is two
annuli on gimbal 2's Z axis, each on its own motor (4 motors), or on one (``coupled: true``).
"""

from igen_cli.concepts import Concept, body_schema
from igen_cli.config.schema import Boolean, ListOf, Mapping

from .dgg import gimbal_chain


class OffsetMassPrototype(Concept):
    name = "offset_mass"
    description = "DGG prototype with offset centres of mass and two flywheel halves (IV-B)"
    schema = Mapping({
        "frame": body_schema("the hand-held frame, motor 1 included", com=True),
        "gimbal1": body_schema("outer gimbal (X)", com=True),
        "gimbal2": body_schema("inner gimbal (Y), motors 2-4 included", com=True),
        "flywheels": ListOf(body_schema("one flywheel annulus, spins about gimbal 2's Z", com=True),
                            min_length=1, max_length=4, doc="the flywheel halves"),
        "coupled": Boolean(default=False, doc="drive every flywheel half with one motor"),
    })

    def build(self, params):
        return gimbal_chain(params["frame"], params["gimbal1"], params["gimbal2"], params["flywheels"],
                            coupled=params["coupled"])
