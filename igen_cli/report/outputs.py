"""Files the commands write: a simulation's ``timeseries.csv`` and ``summary.json``, a sweep's
``sweep.csv`` and ``summary.json`` (public interface: README), all through the one writer of
:mod:`igen_cli.serialize`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import __version__
from ..serialize import to_jsonable, write_csv, write_json  # noqa: F401 (re-exported)


def timeseries_columns(n: int):
    """Column names and units for a device with ``n`` motors, in CSV order."""
    cols = [("t", "s")] + [(f"w{a}", "rad/s") for a in "xyz"] + [(f"dw{a}", "rad/s^2") for a in "xyz"]
    cols += [(f"q{k}", "rad") for k in range(1, n + 1)] + [(f"dq{k}", "rad/s") for k in range(1, n + 1)]
    cols += [(f"ddq{k}", "rad/s^2") for k in range(1, n + 1)] + [(f"tau_m{k}", "N m") for k in range(1, n + 1)]
    cols += [(f"tau_a_{a}", "N m") for a in "xyz"] + [(f"tau_des_{a}", "N m") for a in "xyz"]
    return cols


def timeseries_matrix(result) -> np.ndarray:
    return np.column_stack([result.t, result.omega, result.domega, result.q, result.dq, result.ddq,
                            result.tau_m, result.tau_a, result.tau_des])


def simulation_summary(result) -> dict:
    """The summary of a run: device, scenario, version, units, peaks, residuals, singularity."""
    dev = result.device
    n = dev.tree.n_motors
    peaks = result.peaks()
    return {
        "igen_version": __version__,
        "device": {"name": dev.name, "concept": dev.concept, "path": dev.path, "motors": list(dev.tree.motors)},
        "scenario": result.scenario.describe(dev),
        "motion": result.scenario.motion.describe(),
        "status": result.status,
        "message": result.message,
        "failure": result.failure or None,
        "samples": int(result.t.size),
        "t_end_s": float(result.t[-1]) if result.t.size else 0.0,
        "units": dict(timeseries_columns(n)),
        "motor_index": {m: k + 1 for k, m in enumerate(dev.tree.motors)},
        "peaks": peaks["motors"],
        "max_tau_des_Nm": peaks["max_tau_des_Nm"],
        "closest_singularity": peaks.get("closest_singularity"),
        "residuals": result.residuals,
        "replay": result.replay,
        "washout": result.washout,
        "stats": result.stats,
    }


def write_simulation(result, out_dir) -> dict:
    out_dir = Path(out_dir)
    cols = timeseries_columns(result.device.tree.n_motors)
    write_csv(out_dir / "timeseries.csv", [c for c, _ in cols], timeseries_matrix(result))
    summary = simulation_summary(result)
    write_json(out_dir / "summary.json", summary)
    return summary


def write_sweep(result, out_dir) -> dict:
    """``sweep.csv`` (one row per point, the columns of ``result.columns()``) and ``summary.json``;
    returns the summary."""
    out_dir = Path(out_dir)
    cols = result.columns()
    write_csv(out_dir / "sweep.csv", cols, ([row[c] for c in cols] for row in result.rows()))
    summary = result.summary()
    write_json(out_dir / "summary.json", summary)
    return summary


def write_stability(smap, out_dir) -> dict:
    """``stability.csv`` (one row per point and seed, the columns of ``smap.columns()``; README) and
    ``summary.json`` of a stability map (``igen sweep --bench``); returns the summary."""
    out_dir = Path(out_dir)
    cols = smap.columns()
    write_csv(out_dir / "stability.csv", cols, ([row[c] for c in cols] for row in smap.table()))
    summary = smap.summary()
    write_json(out_dir / "summary.json", summary)
    return summary
