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
    (with ``steering``, the singularity-robust inverse) and the rendering verdict as its score: the
    worst of the verdict's ratios (in band 0.5-5 Hz, full band, worst windows) to their tolerances
    (:func:`igen_cli.sim.verdict.judge_simulation`; <= 1 is ``ok``)."""
    from .verdict import device_tolerance, judge_simulation

    def sim(dev, sc, washout):
        # the candidates are scored on the user's torque and the motors' excursions alone (no
        # reference check: reference_samples=0); the chosen washout's own run checks it all
        return simulate(dev, sc, washout=washout, steering=steering, reference_samples=0)

    tol = device_tolerance(device)

    def score(r):
        """The verdict's worst ratio to its tolerance (<= 1: ok), in band over 0.5-5 Hz."""
        v = judge_simulation(r, tol)
        ti, tf = v["tolerance"]["in_band_error"], v["tolerance"]["full_band_error"]
        return max(v["in_band_error"] / ti, v["worst_window_in_band_error"] / ti,
                   v["full_band_error"] / tf, v["worst_window_full_band_error"] / tf)

    return _design_for_motion(device, scenario, sim, score, progress=progress, **kwargs)
