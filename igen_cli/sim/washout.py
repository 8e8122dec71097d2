"""The washout (paper, section V), moved to :mod:`igen_cli.control` (re-exported here for existing
imports): the filters and restoring term in :mod:`igen_cli.control.washout`, the ``tuning:`` reader
in :mod:`igen_cli.control.tuning`, the cutoff search and rendered inertia in
:mod:`igen_cli.control.washout_design`.

:func:`select_cutoffs` here is the design's search with the full nonlinear simulation
(:func:`igen_cli.sim.simulate.simulate`) plugged in.
"""

from __future__ import annotations

from ..control.tuning import (CONTROLLER_SCHEMA, MOTOR_TUNING_SCHEMA, TUNING_SCHEMA,  # noqa: F401
                              WASHOUT_SCHEMA, tuning_entries, validate_tuning)
from ..control.washout import BUTTERWORTH, MotorWashout, Washout, default_washout  # noqa: F401
from ..control.washout_design import (CutoffSelection, InertiaResponse, MotionDesign, limits,  # noqa: F401
                                      rendered_inertia, utilisation)
from ..control.washout_design import design_for_motion as _design_for_motion
from ..control.washout_design import select_cutoffs as _select_cutoffs
from .simulate import simulate


def select_cutoffs(device, scenarios, *args, simulate_fn=None, **kwargs) -> CutoffSelection:
    """:func:`igen_cli.control.washout_design.select_cutoffs` with ``simulate_fn`` defaulting to
    :func:`igen_cli.sim.simulate.simulate`."""
    return _select_cutoffs(device, scenarios, *args, simulate_fn=simulate_fn or simulate, **kwargs)


def design_for_motion(device, scenario, steering=None, progress=None, **kwargs) -> MotionDesign:
    """:func:`igen_cli.control.washout_design.design_for_motion` with the full nonlinear simulation
    (with ``steering``, the singularity-robust inverse) and the 0.5-5 Hz band error of the user's
    torque against eq. (7) (:func:`igen_cli.sim.verdict.band_error`) as its score."""
    from .verdict import band_error

    def sim(dev, sc, washout):
        return simulate(dev, sc, washout=washout, steering=steering)

    return _design_for_motion(device, scenario, sim, lambda r: band_error(r.t, r.tau_a, r.tau_des),
                              progress=progress, **kwargs)
