"""Literal parameter sets of the three built-in concepts, shared by the physics tests.

``PAPER_DGG`` and ``PAPER_FLYWHEELS`` are the paper's section III numbers. ``PROTOTYPE_LIKE`` is an
invented, deliberately non-trivial prototype (section IV-B): every centre of mass is off the centre,
every inertia is non-diagonal (the flywheel halves are even slightly unbalanced, so their pose about
their spin axis matters) and the two halves have their own motors (4 motors in all).

``TREES`` maps a concept name to a zero-argument builder of its tree, going through the plugin's
schema exactly as a device file would.

The built-in concepts are symmetric in ways that hide whole terms of the dynamics: every DGG joint
passes through the frame origin, and the flywheels' ring pairs cancel each other's centripetal
torques exactly. ``LOPSIDED`` (in ``EXTRA_TREES``) is a hand-built tree with none of that: joint
origins off the centre, oblique axes, a body on a body, gear ratios, and one motor driving two joints
with ratios of opposite signs. It has 2 motors (M12 has rank 2), so it is not a renderer, only a
multibody test piece. ``GEARED`` is its renderer twin: a DGG-like serial chain of three motors
through gear ratios 2, -0.8 and 3 (one negative), joints off the centre, offset centres of mass and
non-diagonal inertias, and a counterweight on the outer gimbal driven by the wheel motor (a motor
with two joints on different bodies); M12 keeps rank 3 away from the inner gimbal's lock.

``DEVICE_TREES`` are the shipped device files (``devices/*.yaml``, ``dgg-tree`` included) through
the loader. ``ALL_TREES`` is every tree, ``RENDERERS`` those with rank-3 M12 (all but LOPSIDED):
the physics oracles run over them on every backend (``conftest.backend``).
"""

from functools import lru_cache

from igen_cli.model.tree import Body, RigidBodyTree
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


LOPSIDED_MOTORS = ("m1", "m2")
LOPSIDED = [
    {"name": "frame", "mass": 0.5, "com": (0.01, -0.02, 0.015),
     "inertia": ((2.0e-3, 1.0e-4, -5.0e-5), (1.0e-4, 2.4e-3, 8.0e-5), (-5.0e-5, 8.0e-5, 1.8e-3))},
    {"name": "arm", "mass": 0.2, "com": (0.05, 0.02, -0.02),
     "inertia": ((3.0e-4, 2.0e-5, 1.0e-5), (2.0e-5, 4.0e-4, -3.0e-5), (1.0e-5, -3.0e-5, 3.5e-4)),
     "parent": "frame", "axis": (1 / 3, 2 / 3, 2 / 3), "origin": (0.04, 0.01, -0.03), "motor": "m1",
     "ratio": 1.0},
    {"name": "rotor", "mass": 0.1, "com": (0.065, 0.025, -0.005),
     "inertia": ((1.0e-4, 5.0e-6, 0.0), (5.0e-6, 1.2e-4, 4.0e-6), (0.0, 4.0e-6, 1.5e-4)),
     "parent": "arm", "axis": (0.0, 0.6, 0.8), "origin": (0.06, 0.03, -0.01), "motor": "m2",
     "ratio": 2.5},
    {"name": "side", "mass": 0.08, "com": (-0.035, 0.02, 0.025),
     "inertia": ((6.0e-5, 0.0, 3.0e-6), (0.0, 5.0e-5, 0.0), (3.0e-6, 0.0, 7.0e-5)),
     "parent": "frame", "axis": (0.8, 0.0, 0.6), "origin": (-0.03, 0.02, 0.02), "motor": "m2",
     "ratio": -1.5},
]


def lopsided():
    return RigidBodyTree([Body(**b) for b in LOPSIDED], LOPSIDED_MOTORS)


GEARED_MOTORS = ("outer", "inner", "wheel")
GEARED = [
    {"name": "frame", "mass": 0.3, "com": (0.004, -0.006, 0.003),
     "inertia": ((1.9e-3, 6.0e-5, -4.0e-5), (6.0e-5, 2.2e-3, 3.0e-5), (-4.0e-5, 3.0e-5, 1.7e-3))},
    {"name": "outer", "mass": 0.06, "com": (0.012, 0.004, -0.003),
     "inertia": ((2.0e-4, 1.0e-5, 0.0), (1.0e-5, 1.6e-4, -6.0e-6), (0.0, -6.0e-6, 1.8e-4)),
     "parent": "frame", "axis": (1.0, 0.0, 0.0), "origin": (0.01, 0.005, -0.004), "motor": "outer",
     "ratio": 2.0},
    {"name": "inner", "mass": 0.05, "com": (-0.002, 0.015, 0.004),
     "inertia": ((1.2e-4, -4.0e-6, 3.0e-6), (-4.0e-6, 1.4e-4, 0.0), (3.0e-6, 0.0, 1.1e-4)),
     "parent": "outer", "axis": (0.0, 1.0, 0.0), "origin": (0.012, 0.0, 0.006), "motor": "inner",
     "ratio": -0.8},
    {"name": "wheel", "mass": 0.2, "com": (0.001, -0.0015, 0.018),
     "inertia": ((2.9e-4, 3.0e-6, -2.0e-6), (3.0e-6, 3.1e-4, 4.0e-6), (-2.0e-6, 4.0e-6, 5.7e-4)),
     "parent": "inner", "axis": (0.0, 0.0, 1.0), "origin": (0.003, 0.014, 0.0), "motor": "wheel",
     "ratio": 3.0},
    {"name": "counterweight", "mass": 0.04, "com": (-0.02, 0.01, 0.0),
     "inertia": ((3.0e-5, 0.0, 2.0e-6), (0.0, 2.5e-5, 0.0), (2.0e-6, 0.0, 3.5e-5)),
     "parent": "outer", "axis": (0.6, 0.0, 0.8), "origin": (-0.015, 0.0, 0.01), "motor": "wheel",
     "ratio": -1.25},
]


def geared():
    return RigidBodyTree([Body(**b) for b in GEARED], GEARED_MOTORS, wheels=("wheel",))


DEVICES = ("dgg", "dgg-tree", "flywheels", "prototype")


def _device(name):
    from igen_cli.device import load_device
    return lambda: load_device(name).tree


EXTRA_TREES = {"lopsided": lopsided, "geared": geared}
DEVICE_TREES = {f"device-{d}": _device(d) for d in DEVICES}
ALL_TREES = {name: lru_cache(maxsize=None)(make)
             for name, make in {**TREES, **EXTRA_TREES, **DEVICE_TREES}.items()}
RENDERERS = sorted(name for name in ALL_TREES if name != "lopsided")
TREE_BODIES = {"lopsided": (LOPSIDED, LOPSIDED_MOTORS), "geared": (GEARED, GEARED_MOTORS)}


def bodies_of(tree):
    """The literal body dicts of any tree (``Body`` fields), for the engines built body by body."""
    import dataclasses
    return [dataclasses.asdict(b) for b in tree.bodies]
