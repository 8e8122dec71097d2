"""Literal parameter sets of the three built-in concepts, shared by the physics tests.

``PAPER_DGG`` and ``PAPER_FLYWHEELS`` are the paper's section III numbers. ``PROTOTYPE_LIKE`` is an
invented, deliberately non-trivial prototype (section IV-B): every centre of mass is off the centre,
every inertia is non-diagonal (the flywheel halves are even slightly unbalanced, so their pose about
their spin axis matters) and the two halves have their own motors (4 motors in all).

``TREES`` maps a concept name to a zero-argument builder of its tree, going through the plugin's
schema exactly as a device file would.
"""

from igen_plugins.dgg import DoubleGimbalGyroscope
from igen_plugins.flywheels import ThreeFlywheels
from igen_plugins.offset_mass import OffsetMassPrototype

PAPER_DGG = {
    "frame": {"mass_kg": 0.271, "inertia_kg_m2": [1.882e-3, 1.882e-3, 1.882e-3]},
    "flywheel": {"mass_kg": 0.204, "inertia_kg_m2": [0.286e-3, 0.286e-3, 0.570e-3]},
}

PAPER_FLYWHEELS = {
    "frame": {"mass_kg": 0.271, "inertia_kg_m2": [1.882e-3, 1.882e-3, 1.882e-3]},
    "ring": {"mass_kg": 0.102, "axial_inertia_kg_m2": 0.285e-3,
             "transverse_inertia_kg_m2": 0.143e-3, "offset_m": 0.0715},
}

PROTOTYPE_LIKE = {
    "frame": {"mass_kg": 0.62, "com_m": [0.004, -0.003, 0.006],
              "inertia_kg_m2": [[4.1e-3, 2.0e-4, -1.5e-4],
                                [2.0e-4, 3.6e-3, 1.0e-4],
                                [-1.5e-4, 1.0e-4, 5.2e-3]]},
    "gimbal1": {"mass_kg": 0.18, "com_m": [0.002, 0.007, -0.004],
                "inertia_kg_m2": [[6.0e-4, -3.0e-5, 2.0e-5],
                                  [-3.0e-5, 9.0e-4, 4.0e-5],
                                  [2.0e-5, 4.0e-5, 7.5e-4]]},
    "gimbal2": {"mass_kg": 0.31, "com_m": [-0.003, 0.002, 0.008],
                "inertia_kg_m2": [[4.2e-4, 1.5e-5, -2.5e-5],
                                  [1.5e-5, 3.8e-4, 1.0e-5],
                                  [-2.5e-5, 1.0e-5, 5.1e-4]]},
    "flywheels": [
        {"mass_kg": 0.16, "com_m": [0.0012, -0.0008, 0.02],
         "inertia_kg_m2": [[2.9e-4, 4.0e-6, -3.0e-6],
                           [4.0e-6, 3.1e-4, 5.0e-6],
                           [-3.0e-6, 5.0e-6, 5.8e-4]]},
        {"mass_kg": 0.15, "com_m": [-0.0007, 0.0011, -0.02],
         "inertia_kg_m2": [[2.8e-4, -2.0e-6, 4.0e-6],
                           [-2.0e-6, 2.75e-4, -3.0e-6],
                           [4.0e-6, -3.0e-6, 5.4e-4]]},
    ],
    "coupled": False,
}

CONCEPTS = {"dgg": DoubleGimbalGyroscope, "flywheels": ThreeFlywheels, "offset_mass": OffsetMassPrototype}
PARAMS = {"dgg": PAPER_DGG, "flywheels": PAPER_FLYWHEELS, "offset_mass": PROTOTYPE_LIKE}


def validated(name):
    """The SI parameter dict of concept ``name`` after its schema."""
    return CONCEPTS[name].schema.validate(PARAMS[name], ())


def build(name):
    """The tree of concept ``name`` built through its plugin."""
    return CONCEPTS[name]().build(validated(name))


def paper_dgg():
    return build("dgg")


def paper_flywheels():
    return build("flywheels")


def prototype_like():
    return build("offset_mass")


TREES = {"dgg": paper_dgg, "flywheels": paper_flywheels, "offset_mass": prototype_like}
