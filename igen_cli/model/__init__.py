"""The model ring: rigid-body tree, mass matrix, Newton-Euler dynamics and the rendering law.

numpy only (and scipy.linalg at most), SI units, frame coordinates; no I/O. A test asserts it.
"""

from .dynamics import (angular_momentum, bias, forward_dynamics, inverse_dynamics, kinematics,
                       kinetic_energy, locked_inertia, mass_matrix, partition)
from .rendering import (DEFAULT_SINGULARITY_THRESHOLD, Rendering, desired_torque, render,
                        singularity_measure)
from .tree import Body, RigidBodyTree

__all__ = ["Body", "RigidBodyTree", "kinematics", "mass_matrix", "partition", "inverse_dynamics",
           "bias", "kinetic_energy", "angular_momentum", "locked_inertia", "forward_dynamics",
           "render", "desired_torque", "singularity_measure", "Rendering",
           "DEFAULT_SINGULARITY_THRESHOLD"]
