"""The stability map (issue 9 part 2): bench runs over the sweep's grid, judged by the verdict.

``igen sweep DEVICE --bench`` runs one simulated-bench session (:func:`~igen_cli.bench.session.run_session`,
virtual clock, the online divergence monitor on) per point of the sweep's grid
(:func:`igen_cli.sim.sweep.make_points`: devices x inertia ratios x ``--param`` values, wheel speed
included) and per seed of the simulated bench, on the sweep's executors
(:func:`igen_cli.sim.sweep.run_tasks`: serial, process pool, Dask). Each point also gets the
*non-bench* requirement along the bench's own motion (:func:`igen_cli.sim.precheck.requirement`:
the sweep's motor margins, eq. 8 integrated along the faded-in motion), so the map shows both kinds
of point: where the declared motors are sufficient (the closed loop should render) and where they
are not (the run must not be ``ok``).

One row per (point, seed): :data:`COLUMNS` (documented in the README, ``stability.csv``).
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass

import numpy as np

from ..errors import IgenError
from ..sim.precheck import MOTORS_SHORT

COLUMNS = ("device", "ratio", "inertia", "params", "seed", "status", "exit_code", "survived_s", "duration_s",
           "in_band_error", "full_band_error", "worst_window_in_band_error", "worst_window_full_band_error",
           "vibration_rms_Nm", "judged_on", "saturated_fraction", "gimbal_travel_over_range",
           "wheel_speed_over_limit", "min_singularity_measure", "motors_sufficient", "min_margin", "gyro_margin",
           "limiting_margin", "requirement_status", "message", "compute_s")
"""``stability.csv`` columns, in order (``params`` expands to one column per ``--param`` key)."""


@dataclass
class BenchTask:
    """One bench run: a sweep point and a seed (picklable: sent to a worker)."""

    point: object
    seed: int
    tuned_speed: bool = False     # run at the device's tuning.wheel_speed_rpm (at_tuned_wheel_speed)


def run_bench_task(task) -> list:
    """:func:`run_bench_point` as an executor worker: ``[(key, row)]``."""
    return [((task.point.index, task.seed), run_bench_point(task.point, task.seed, task.tuned_speed))]


def run_bench_point(point, seed, tuned_speed=False) -> dict:
    """One row of the map; never raises (an unexpected error is a row with status ``error``).
    ``tuned_speed``: the wheels at the device's ``tuning.wheel_speed_rpm``
    (:func:`igen_cli.sim.washout.at_tuned_wheel_speed`, as ``igen run`` without ``--wheel-rpm``)
    unless the point's parameters set the speed."""
    from ..sim.precheck import precheck, requirement
    from .session import run_session
    start = time.perf_counter()
    sc = point.scenario
    row = {"device": point.device_name, "ratio": point.ratio, "params": dict(point.params), "seed": int(seed),
           "duration_s": sc.duration_s if sc is not None else None}
    if point.device is None:
        return {**row, "status": "invalid", "message": point.error, "compute_s": 0.0}
    dev = point.device
    if tuned_speed and "wheel_speed_rpm" not in dict(point.params):   # as igen run: where the tuning was designed
        from ..sim.washout import at_tuned_wheel_speed
        sc = at_tuned_wheel_speed(dev, sc)[0]
    try:
        row["inertia"] = float(np.trace(sc.inertia(dev))) / 3
        chk = precheck(dev, sc)
        margins = [v for m in chk.get("motors", {}).values() for k, v in m.items()
                   if k in ("peak_torque_margin", "speed_margin", "range_margin") and v is not None]
        short = chk["shortfalls"]
        row["requirement_status"] = chk["status"] if chk["status"] is not None else requirement(dev, sc).status
        row["min_margin"] = min(margins) if margins else None
        row["gyro_margin"] = chk["gyro"]["margin"] if math.isfinite(chk["gyro"]["margin"]) else None
        lim = short[0] if short else _smallest(chk.get("motors", {}))
        row["limiting_margin"] = f"{lim['motor']}:{lim['margin_kind']}" if lim else None
        row["motors_sufficient"] = chk["ok"] if chk["checked"] else None
        with tempfile.TemporaryDirectory(prefix="igen-map-") as tmp:
            res = run_session(dev, sc, tmp, seed=int(seed), precheck=chk if chk["checked"] else None, csv=False)
        s = res.summary
        r = s.get("rendering") or {}
        lim_use = s.get("limits") or {}
        t_render = res.config["calibration_s"] + res.config["spinup_s"]
        row.update(status=s["status"], exit_code=s["exit_code"], message=s["message"],
                   survived_s=max(0.0, min(sc.duration_s, s["t_end_s"] - t_render)),
                   in_band_error=r.get("in_band_error"), full_band_error=r.get("full_band_error"),
                   worst_window_in_band_error=_worst(r, "worst_window_in_band_error"),
                   worst_window_full_band_error=_worst(r, "worst_window_full_band_error"),
                   vibration_rms_Nm=r.get("vibration_rms_Nm"),
                   judged_on="+".join(r.get("judged_on", [])) or None,
                   saturated_fraction=lim_use.get("saturated_ticks_fraction"),
                   gimbal_travel_over_range=max(lim_use.get("gimbal_travel_over_range", {}).values(), default=None),
                   wheel_speed_over_limit=max(lim_use.get("wheel_speed_over_limit", {}).values(), default=None),
                   min_singularity_measure=lim_use.get("min_singularity_measure"))
    except IgenError as exc:
        row.update(status="error", message=str(exc))
    except Exception as exc:  # noqa: BLE001 - a bug: recorded as such, and the map goes on
        row.update(status="error", message=f"unexpected {type(exc).__name__}: {exc}")
    row["compute_s"] = time.perf_counter() - start
    return row


def _worst(r, key):
    vals = [j.get(key) for j in (r.get("judges") or {}).values() if j.get(key) is not None]
    return max(vals) if vals else None


def _smallest(motors):
    best = None
    for m, vals in motors.items():
        for k in ("peak_torque_margin", "speed_margin", "range_margin"):
            v = vals.get(k)
            if v is not None and math.isfinite(v) and (best is None or v < best["margin"]):
                best = {"motor": m, "margin_kind": k, "margin": v}
    return best


@dataclass
class StabilityMap:
    """Rows of the map (one per point and seed) and the grid they came from."""

    points: list
    seeds: tuple
    rows: list
    devices: list
    params: tuple
    stats: dict

    def columns(self) -> list:
        cols = []
        for c in COLUMNS:
            cols += [p.key for p in self.params] if c == "params" else [c]
        return cols

    def table(self) -> list:
        """Rows flattened for the CSV (``params`` as one column per key)."""
        out = []
        for r in self.rows:
            flat = {k: v for k, v in r.items() if k != "params"}
            flat.update(r.get("params") or {})
            out.append({c: flat.get(c) for c in self.columns()})
        return out

    @property
    def success(self) -> bool:
        """Every point ran (whatever its verdict: the map is a measurement)."""
        return not any(r["status"] in ("error", "invalid") for r in self.rows)

    def summary(self) -> dict:
        from .. import __version__
        counts = {}
        for r in self.rows:
            counts[r["status"]] = counts.get(r["status"], 0) + 1
        # insufficient_held: of the insufficient_not_ok, the runs whose rendering held all the same
        # (motors-short: within tolerance, forced past the pre-check), so the map still shows them
        both = {"sufficient_ok": 0, "sufficient_not_ok": 0, "insufficient_ok": 0, "insufficient_not_ok": 0,
                "insufficient_held": 0}
        for r in self.rows:
            if r.get("motors_sufficient") is None:
                continue
            key = ("sufficient" if r["motors_sufficient"] else "insufficient") + ("_ok" if r["status"] == "ok" else "_not_ok")
            both[key] += 1
            both["insufficient_held"] += r["status"] == MOTORS_SHORT
        return {"igen_version": __version__, "kind": "stability-map", "devices": [d.name for d in self.devices],
                "seeds": list(self.seeds), "params": [{"key": p.key, "values": list(p.values)} for p in self.params],
                "ratios": sorted({p.ratio for p in self.points}), "rows": len(self.rows),
                "status_counts": counts, "motors_vs_verdict": both, "stats": self.stats,
                "units": {"survived_s": "s", "duration_s": "s", "vibration_rms_Nm": "N m",
                          "in_band_error": "rms(LP5(e))/rms(LP5(tau_7))", "full_band_error": "rms(e)/rms(tau_7)",
                          "saturated_fraction": "ticks with a clipped torque / ticks",
                          "gimbal_travel_over_range": "max |q - home| / range_deg (worst gimbal)",
                          "wheel_speed_over_limit": "max |dq| / max speed (worst wheel)",
                          "min_singularity_measure": "sigma_min/sigma_max of M12",
                          "min_margin": "smallest peak-torque, speed or range margin along the bench's motion",
                          "gyro_margin": "the gyro's full scale / its need along the bench's motion"}}


def stability_map(devices, scenario, ratios, params=(), seeds=(0,), jobs=None, executor="local", scheduler=None,
                  progress=None, registry=None, tuned_speed=False) -> StabilityMap:
    """Build the grid (the sweep's), run every (point, seed) on the bench, return the map;
    ``tuned_speed``: see :func:`run_bench_point` (``igen sweep --bench`` passes it when no speed is set)."""
    from ..sim.sweep import make_points, run_tasks
    start = time.perf_counter()
    scenario.check()
    devices = list(devices)
    if not devices:
        raise IgenError("no devices to map")
    seeds = tuple(int(s) for s in seeds) or (0,)
    points = make_points(devices, scenario, ratios, None, params, registry)
    tasks = [BenchTask(p, s, tuned_speed) for p in points for s in seeds]
    out = {}
    for key, row in run_tasks([[t] for t in tasks], _run_tasks, jobs=jobs, executor=executor, scheduler=scheduler,
                              progress=progress, total=len(tasks), warm=points):
        out[key] = row
    rows = [out[(t.point.index, t.seed)] for t in tasks]
    stats = {"wall_s": time.perf_counter() - start, "executor": executor, "jobs": jobs,
             "cpu_s": float(sum(r.get("compute_s") or 0.0 for r in rows))}
    return StabilityMap(points, seeds, rows, devices, tuple(params), stats)


def _run_tasks(batch) -> list:
    """The executors' worker: a list of :class:`BenchTask` (one, here)."""
    out = []
    for task in batch:
        out += run_bench_task(task)
    return out
