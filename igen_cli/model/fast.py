"""The compiled backend's public names, where the bench and the simulator import them from.

The code lives in :mod:`igen_cli.model.compiled` (layout, kernels, classes); this module only
re-exports it so that ``from igen_cli.model.fast import FastRenderer`` keeps working.
"""

from .compiled import FastDynamics, FastRenderer, ForwardKernel, forward_rows

__all__ = ["FastRenderer", "FastDynamics", "ForwardKernel", "forward_rows"]
