"""The model ring: rigid-body tree, mass matrix, Newton-Euler dynamics and the rendering law.

The names here are the numpy reference (``dynamics``, ``rendering``): numpy only, SI units, frame
coordinates, no I/O. The compiled production path is ``igen_cli.model.compiled`` (numba; its public
classes re-exported by ``igen_cli.model.fast``), and ``igen_cli.model.backend.get_backend`` gives
both behind one facade. Neither is imported here, so importing the reference does not load numba.
A test asserts that the whole ring imports no outer ring and no I/O library.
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
