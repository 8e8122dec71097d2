"""Motor requirements against the rendered inertia (paper, section III, Fig. 4), and motor selection.

The paper sized the motors by rendering ``I_a = k I_t`` for ``k = 0 ... 10`` along the eq. (9) motion
and plotting every motor's peak speed and peak torque. A sweep here is a grid of *points*:

    devices x inertia ratios k x (optional) parameter values (``--param KEY=...``)

Each point is a :func:`~igen_cli.sim.simulate.simulate` run with the compiled DOP853
(:mod:`igen_cli.sim.compiled_ode`) at the scenario's own tolerances, so a sweep point *is* the
``igen simulate`` run at the same settings (same steps, same peaks, its own exact status); only the
built-in proofs differ (the check against the numpy reference, the energy balance): at
:data:`REFERENCE_SAMPLES` samples of the largest-ratio point of each batch (the fastest dynamics), none on the others. Measured on the issue's
grid (``benchmarks/bench_sweep_scale.py``, docs/performance.md): alone and compiled, a point costs
~2.5x fewer state evaluations than in a batch at sqrt(B)-scaled tolerances with two kernel calls per
state, and the compiled loop costs ~2 us a right-hand side against ~20 us for scipy's stepping from
Python (one DGG point, 19970 evaluations: 42 ms against 0.41 s in the same process). Methods the
compiled integrator lacks (``method: Radau``, ...) keep the former path: points that differ only in
their ratio integrated together by scipy in batches of :data:`BATCH_POINTS`
(:func:`igen_cli.sim.simulate.simulate_batch`: eq. 8 is affine in ``I_a = k R``), a batch in which a
point stops re-run point by point (:func:`run_point`) for exact statuses. A bad parameter value is an
``invalid`` point. Nothing stops the sweep.

The batches are the tasks: serially in this process (``jobs=1``), on a local process pool (the
default, all cores) or on a Dask cluster (``executor="dask"``). Every executor calls the same
:func:`run_batch` on the same batches, so the results are identical. ``benchmarks/bench_sweep.py``
measured batching against one point per task (batches won, 2x per core).

Motor selection: when the device file has a ``motors:`` section, each point gets per-motor margins
at the joint (``igen_cli.motors.Actuator``: through the gearhead's ratio and efficiency):

* speed: ``max_speed_rad_s / max|q_dot|``;
* peak torque: ``peak_torque_Nm / max|tau_req|`` and continuous torque
  ``continuous_torque_Nm / rms(tau_req)``, where ``tau_req = tau_m + J_refl q_ddot`` is eq. (6)'s
  torque plus what it takes to spin the motor's own rotor and gearhead (``J_refl``, reflected
  through the ratio), which the rigid-body tree does not contain;
* travel, for a gimbal with ``range_deg``: ``range / max|q - q0|``.

A margin >= 1 is within limits. :meth:`SweepResult.renderable` gives, per device and parameter
combination, the range of inertia ratios the declared motors can render.
"""

from __future__ import annotations

import copy
import itertools
import math
import os
import re
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import IgenError
from .scenario import LIMITS, MAX_INERTIA_KG_M2, OPEN_BELOW, Scenario, frange, parse_values  # noqa: F401 (re-exported)

MOTOR_METRICS = ("max_speed_rpm", "max_torque_Nm", "max_accel_rad_s2", "max_power_W")
# sweep.csv's names for the metrics (the public interface; units in the README and summary.json)
CSV_METRICS = {"max_speed_rpm": "max_speed_rpm", "max_torque_Nm": "max_torque", "max_accel_rad_s2": "max_accel",
               "max_power_W": "max_power"}
"""Per-motor peaks of every point (from :meth:`SimResult.peaks`), in CSV order."""

MARGINS = ("speed_margin", "peak_torque_margin", "continuous_torque_margin", "range_margin")
"""Per-motor margins (limit / requirement; >= 1 is within limits) when the device declares motors."""

SCENARIO_PARAMS = {
    "wheel_speed_rpm": "initial speed of every flywheel motor, rpm",
    "amplitude_deg": "amplitude A of eq. (9), deg",
    "frequency_hz": "frequency f of eq. (9), Hz",
    "duration_s": "simulated time, s",
    "rate_hz": "output samples per second",
    "rtol": "integrator relative tolerance",
    "atol": "integrator absolute tolerance",
    "singularity_threshold": "sigma_min/sigma_max of M12 below which a run stops",
    "initial_deg.<motor>": "initial angle of one motor, deg",
}
"""Scenario keys ``--param`` accepts besides the device file's numeric keys."""


# --------------------------------------------------------------------------------------------------
# parsing: ranges, key paths, --param


_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_-]*)|\[(\d+)\]|(\.)")


def parse_key_path(text: str) -> tuple:
    """``params.flywheel.inertia_kg_m2[2]`` -> ``('params', 'flywheel', 'inertia_kg_m2', 2)``; the
    syntax of the device-file error messages (``format_path``)."""
    out, pos, want_name = [], 0, True
    for m in _TOKEN.finditer(text):
        if m.start() != pos:
            break
        pos = m.end()
        name, index, dot = m.groups()
        if name is not None:
            if not want_name:
                break
            out.append(name)
            want_name = False
        elif index is not None:
            if want_name:
                break
            out.append(int(index))
        else:
            if want_name:
                break
            want_name = True
    if pos != len(text) or want_name or not out:
        raise IgenError(f"bad key path {text!r}: expected e.g. params.ring.mass_kg or "
                        "params.flywheel.inertia_kg_m2[2]")
    return tuple(out)


@dataclass(frozen=True)
class ParamAxis:
    """One ``--param``: a key path and its values. ``target`` is ``device`` (a key of the device
    file, re-validated for every value) or ``scenario`` (one of :data:`SCENARIO_PARAMS`)."""

    key: str
    path: tuple
    target: str
    values: tuple


def parse_param(text: str, device_keys=("params", "reference_inertia_kg_m2", "motors")) -> ParamAxis:
    """``KEY=V1,V2,...`` or ``KEY=START:STOP:STEP``. Device-file keys start with one of
    ``device_keys``; anything else must be a scenario key (:data:`SCENARIO_PARAMS`)."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise IgenError(f"expected KEY=V1,V2,... or KEY=START:STOP:STEP, got {text!r}")
    path = parse_key_path(key)
    vals = parse_values(values)
    if path[0] in device_keys:
        return ParamAxis(key, path, "device", vals)
    if key in SCENARIO_PARAMS or (len(path) == 2 and path[0] == "initial_deg" and isinstance(path[1], str)):
        return ParamAxis(key, path, "scenario", vals)
    if key in ("inertia_ratio", "ratio", "inertia_kg_m2"):
        raise IgenError(f"{key}: the rendered inertia is swept with --ratios and --basis")
    raise IgenError(f"unknown parameter {key!r}: give a numeric key of the device file "
                    f"({', '.join(k + '...' for k in device_keys)}) or a scenario key "
                    f"({', '.join(SCENARIO_PARAMS)})")


# --------------------------------------------------------------------------------------------------
# applying a parameter value


def set_key(data, path: tuple, value: float):
    """A deep copy of parsed YAML ``data`` with the number at ``path`` replaced by ``value``."""
    out = copy.deepcopy(data)
    node, where = out, ()
    for k in path[:-1]:
        node = _child(node, k, where)
        where += (k,)
    last = path[-1]
    old = _child(node, last, where)
    if not isinstance(old, (int, float)) or isinstance(old, bool):
        from ..config.schema import format_path
        raise IgenError(f"{format_path(path)} is not a number in the device file (it is {type(old).__name__}"
                        f"{': ' + repr(old)[:40] if not isinstance(old, (dict, list)) else ''}); "
                        "give the path down to one number, e.g. ...inertia_kg_m2[2]")
    node[last] = float(value)
    return out


def _child(node, key, where):
    from ..config.schema import format_path
    if isinstance(key, int):
        if not isinstance(node, list) or not 0 <= key < len(node):
            size = f"a list of {len(node)}" if isinstance(node, list) else f"a {type(node).__name__}"
            raise IgenError(f"{format_path(where + (key,))}: no such item ({format_path(where) or 'it'} is {size})")
        return node[key]
    if not isinstance(node, dict) or key not in node:
        keys = ", ".join(map(str, node)) if isinstance(node, dict) else f"not a mapping ({type(node).__name__})"
        raise IgenError(f"{format_path(where + (key,))}: no such key in the device file; "
                        f"{format_path(where) or 'the top level'} has {keys}")
    return node[key]


def device_with(device, changes: dict, registry=None):
    """``device`` re-built with device-file numbers changed, ``changes = {path: value}``, through
    the same two-stage validation as :func:`igen_cli.device.load_device` (errors located in the
    original file)."""
    from ..device import load_device_data
    data = device.doc.data
    for path, value in changes.items():
        data = set_key(data, path, value)
    return load_device_data(data, device.doc.path, registry, marks=device.doc.marks)


def scenario_with(scenario: Scenario, path: tuple, value: float) -> Scenario:
    """``scenario`` with one :data:`SCENARIO_PARAMS` key set."""
    from .motion import AxisSine
    key = path[0]
    if key in ("amplitude_deg", "frequency_hz"):
        m = scenario.motion
        if not isinstance(m, AxisSine):
            raise IgenError(f"{key} applies to a single-sine motion (eq. 9), not to {type(m).__name__}")
        _check_limit(key, value)
        if key == "amplitude_deg":
            m = AxisSine(m.axis, math.radians(value), m.frequency_hz, m.phase_rad)
        else:
            m = AxisSine(m.axis, m.amplitude_rad, value, m.phase_rad)
        return scenario.with_(motion=m)
    if key == "initial_deg":
        if not math.isfinite(value):
            raise IgenError(f"initial_deg.{path[1]} must be finite, got {value:g}")
        return scenario.with_(initial_angles_rad={**scenario.initial_angles_rad, path[1]: math.radians(value)})
    _check_limit(key, value)
    return scenario.with_(**{key: float(value)})


def _check_limit(key, value):
    """The scenario's shared ranges (:data:`~igen_cli.sim.scenario.LIMITS`), as the options apply them."""
    if key not in LIMITS:
        return
    lo, hi = LIMITS[key]
    low_ok = value > lo if key in OPEN_BELOW else value >= lo
    if not (math.isfinite(value) and low_ok and value <= hi):
        raise IgenError(f"{key} must be in {lo:g}{'<' if key in OPEN_BELOW else '<='}x<={hi:g}, got {value:g}")


# --------------------------------------------------------------------------------------------------
# points


@dataclass
class SweepPoint:
    """One run: a device (already re-built for its parameter values) and a scenario."""

    index: int
    device_index: int
    device_name: str
    ratio: float
    params: dict                     # key -> value, in --param order
    device: object = None            # None when the parameter values were rejected
    scenario: Scenario | None = None
    error: str = ""                  # why the point could not be set up
    group: int = 0                   # points of one group differ only in their ratio: one batch
    basis_inertia: object = None     # I_a = ratio x basis_inertia (3x3)


def make_points(devices, scenario: Scenario, ratios, basis=None, params=(), registry=None) -> list:
    """The grid ``devices x ratios x params`` (ratios fastest). ``basis`` (kg m^2 per axis) makes
    ``I_a = k basis 1``; without it ``I_a = k`` times each (re-built) device's reference inertia.
    A parameter value a device file rejects gives points with status ``invalid``, not an error."""
    ratios = tuple(float(r) for r in ratios)
    if not ratios:
        raise IgenError("no inertia ratios to sweep")
    if any(r < 0 or not math.isfinite(r) for r in ratios):
        raise IgenError("inertia ratios must be finite and >= 0")
    if basis is not None and not (basis > 0 and math.isfinite(basis)):
        raise IgenError(f"--basis must be a positive inertia in kg m^2, got {basis}")
    params = tuple(params)
    combos = list(itertools.product(*[p.values for p in params])) or [()]
    for dev in devices:          # a key path that is not in the file is a usage error, not a point status
        for p in params:
            if p.target == "device":
                try:
                    set_key(dev.doc.data, p.path, 0.0)
                except IgenError as exc:
                    raise IgenError(f"--param {p.key} on device {dev.name} ({dev.path}): {exc}") from None
    points = []
    group = 0
    for di, dev in enumerate(devices):
        for combo in combos:
            dev_changes = {p.path: v for p, v in zip(params, combo) if p.target == "device"}
            values = {p.key: v for p, v in zip(params, combo)}
            built, error, sc = dev, "", scenario
            try:
                if dev_changes:
                    built = device_with(dev, dev_changes, registry)
                for p, v in zip(params, combo):
                    if p.target == "scenario":
                        sc = scenario_with(sc, p.path, v)
            except IgenError as exc:
                built, sc, error = None, None, f"{', '.join(f'{k}={v:g}' for k, v in values.items())}: {exc}"
            group += 1
            R = None if built is None else (basis * np.eye(3) if basis is not None
                                            else np.asarray(built.reference_inertia, float))
            said = ", ".join(f"{k}={v:g}" for k, v in values.items())
            for r in ratios:
                point_sc, point_error = None, error
                if sc is not None:
                    point_sc = (replace(sc, inertia_kg_m2=r * basis, inertia_ratio=None) if basis is not None
                                else replace(sc, inertia_ratio=r))
                top = None if R is None else r * float(np.abs(R).max())
                if top is not None and top > MAX_INERTIA_KG_M2:     # this point invalid, the others run
                    point_sc, point_error = None, (
                        f"{said + ': ' if said else ''}ratio {r:g} x {'the basis' if basis is not None else 'the reference inertia'}"
                        f" ({float(np.abs(R).max()):g} kg m^2) is an I_a of {top:g} kg m^2, above "
                        f"{MAX_INERTIA_KG_M2:g} (a hand-held device's is about 1e-3: a unit slip?)")
                points.append(SweepPoint(len(points), di, dev.name, r, values, built if point_sc is not None else None,
                                         point_sc, point_error, group, R))
    return points


# --------------------------------------------------------------------------------------------------
# one point (runs in a worker)


@dataclass
class PointResult:
    """What a worker sends back: peaks, status and margins (no time series)."""

    status: str                                   # ok | singular | solver_failed | non_finite | invalid | error
    message: str = ""
    failure: dict = field(default_factory=dict)   # t_s, q_deg (and measure) where a run stopped
    motors: dict = field(default_factory=dict)    # motor -> {max_speed_rpm, ..., rms_torque_Nm, margins}
    inertia_kg_m2: list | None = None             # the rendered 3x3 I_a
    max_tau_des_Nm: float = float("nan")
    closest_singularity: dict | None = None
    residuals: dict = field(default_factory=dict)
    t_end_s: float = 0.0
    compute_s: float = 0.0
    nfev: int = 0
    inertia_mean_kg_m2: float | None = None     # read back from sweep.csv (--resume): the exact cell

    @property
    def within_limits(self):
        """True/False when the device declares motors (and the run is ok), else None."""
        if self.status != "ok":
            return False
        flags = [m["within_limits"] for m in self.motors.values() if m.get("within_limits") is not None]
        return all(flags) if flags else None   # motors without a catalogue entry are not judged


SWEEP_RTOL = 1e-8
"""A design sweep's relative tolerance when neither ``--rtol`` nor the scenario file's
``integrator.rtol`` gives one (``igen simulate``'s 1e-10 serves its residual proofs; a sweep
reports peaks and margins). Measured on the 1000-point grid ``igen sweep dgg --ratios 0:9.9:0.1
--param wheel_speed_rpm=300:2200:200``: every figure of sweep.csv within 3.4e-7 relative of the same
sweep at 1e-10 (1e-7: 4.4e-6), the residuals unchanged (rendering 8.6e-13, energy 2.1e-8), 0.59 of
the function evaluations and 0.63 of the wall time."""


def sweep_tolerance(scenario, rtol_given):
    """``scenario`` at :data:`SWEEP_RTOL` unless the user chose its tolerance (``rtol_given``):
    what ``igen sweep`` applies (the functions here take the scenario as given)."""
    return scenario if rtol_given else scenario.with_(rtol=SWEEP_RTOL)


REFERENCE_SAMPLES = 100
"""Output samples of a checked sweep point at which the rendering residual is checked against the
numpy reference (``simulate(..., reference_samples=)``): at all 2500 samples of a Fig. 4 point the
check cost ~25 ms, 10x the point's compiled integration; the peaks come from every sample.

Only the largest-ratio point of each batch (:data:`BATCH_POINTS`; the fastest dynamics) is checked; the others run with
``reference_samples=0`` (no residuals): sweep.csv holds none, and the proofs (the numpy reference
at 100 samples, the kinetic energy at every sample, the energy balance) were ~5 ms of a point's
~30 ms (measured, ``benchmarks/bench_sweep_scale.py``). ``summary.json``'s ``stats.checked_points``
and ``stats.max_residuals`` report them."""


def run_point(device, scenario, washout=None, reference_samples=REFERENCE_SAMPLES) -> PointResult:
    """One full :func:`simulate` run reduced to its peaks and margins; never raises. ``washout``: the
    restoring term the run adds to eq. (8) (the bench's, for the pre-run check);
    ``reference_samples``: see :data:`REFERENCE_SAMPLES` (None: every sample)."""
    from .simulate import simulate
    start = time.perf_counter()
    try:
        Ia = scenario.inertia(device)
        res = simulate(device, scenario, washout=washout, reference_samples=reference_samples)
    except IgenError as exc:
        from ..errors import SingularityError
        status = "singular" if isinstance(exc, SingularityError) else "error"
        failure = {"t_s": 0.0, "measure": exc.measure} if status == "singular" else {}
        return PointResult(status, str(exc), failure, compute_s=time.perf_counter() - start)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:   # the integrator gave up
        return PointResult("solver_failed", f"{type(exc).__name__}: {exc}", compute_s=time.perf_counter() - start)
    except Exception as exc:  # noqa: BLE001 - a bug: recorded as such, and the sweep goes on
        return PointResult("error", f"unexpected {type(exc).__name__}: {exc}", compute_s=time.perf_counter() - start)
    return point_result(device, res, Ia)


def point_result(device, res, Ia) -> PointResult:
    """A :class:`SimResult` reduced to peaks, margins and status (what a worker sends back)."""
    peaks = res.peaks()
    motors = {}
    q0 = res.q[0] if res.q.size else np.zeros(device.tree.n_motors)
    for k, m in enumerate(device.tree.motors):
        entry = dict(peaks["motors"][m])
        tau = res.tau_m[:, k]
        entry["rms_torque_Nm"] = float(np.sqrt(np.mean(tau ** 2))) if tau.size else 0.0
        act = device.actuators.get(m)
        if act is not None:
            entry.update(_margins(act, res.dq[:, k], res.ddq[:, k], tau, res.q[:, k] - q0[k],
                                  m not in device.tree.wheels))
        motors[m] = entry
    return PointResult(res.status, res.message, res.failure, motors, np.asarray(Ia).tolist(),
                       peaks["max_tau_des_Nm"],
                       peaks.get("closest_singularity"), dict(res.residuals),
                       float(res.t[-1]) if res.t.size else 0.0, res.stats.get("compute_s", 0.0),
                       int(res.stats.get("nfev", 0)))


def _margins(act, dq, ddq, tau_m, travel, is_gimbal):
    """Limit over requirement at the joint; ``tau_req = tau_m + J_refl q_ddot`` (rotor inertia)."""
    tau_req = tau_m + act.reflected_inertia_kg_m2 * ddq
    peak = float(np.abs(tau_req).max(initial=0.0))
    rms = float(np.sqrt(np.mean(tau_req ** 2))) if tau_req.size else 0.0
    speed = float(np.abs(dq).max(initial=0.0))
    out = {"required_torque_Nm": peak, "required_rms_torque_Nm": rms,
           "speed_margin": _ratio(act.max_speed_rad_s, speed),
           "peak_torque_margin": _ratio(act.peak_torque_Nm, peak),
           "continuous_torque_margin": _ratio(act.continuous_torque_Nm, rms),
           "range_margin": (_ratio(act.range_rad, float(np.abs(travel).max(initial=0.0)))
                            if act.range_rad is not None and is_gimbal else None)}
    out["within_limits"] = all(v >= 1.0 for k, v in out.items() if k in MARGINS and v is not None)
    return out


def _ratio(limit, need):
    return float(limit / need) if need > 0 else float("inf")


BATCH_POINTS = 8
"""Ratios per task (and integrated together by :func:`~igen_cli.sim.simulate.simulate_batch` on the
scipy path). Fixed, not derived from ``--jobs``, so that every executor computes exactly the same
batches and the same numbers."""


def run_batch(points) -> list:
    """Points of one group (same device and scenario, different ratios): each alone with the
    compiled integrator when it applies, else in one vectorized scipy integration (if any of them
    stops, each is run alone so that its status is exact). Returns ``[(index, PointResult)]``;
    never raises."""
    from .simulate import compiled_applies, simulate_batch
    first = points[0]
    start = time.perf_counter()
    runs = None
    if compiled_applies(first.scenario):     # each point alone, compiled, at the scenario's tolerance
        proven = max(range(len(points)), key=lambda k: points[k].ratio)    # the fastest dynamics: the hardest
        return [(p.index, run_point(p.device, p.scenario, reference_samples=REFERENCE_SAMPLES if k == proven else 0))
                for k, p in enumerate(points)]
    if len(points) > 1:
        try:
            runs = simulate_batch(first.device, first.scenario, [p.ratio for p in points], first.basis_inertia)
        except Exception:  # noqa: BLE001 - the point-by-point path reports each point's own error
            runs = None
    if runs is None:
        return [(p.index, run_point(p.device, p.scenario)) for p in points]
    out = []
    for p, res in zip(points, runs):
        r = point_result(p.device, res, p.ratio * first.basis_inertia)
        r.compute_s = (time.perf_counter() - start) / len(points)
        out.append((p.index, r))
    return out


def batches(points) -> list:
    """Runnable points grouped for :func:`run_batch`, longest first (large ratios mean fast dynamics
    and many steps), so the last task to finish on a pool is a short one."""
    groups = {}
    for p in points:
        if p.device is not None:
            groups.setdefault(p.group, []).append(p)
    out = []
    for pts in groups.values():
        pts = sorted(pts, key=lambda p: p.ratio)
        out += [pts[i:i + BATCH_POINTS] for i in range(0, len(pts), BATCH_POINTS)]
    return sorted(out, key=lambda b: -max(abs(math.log((p.ratio + 0.05) / 1.05)) for p in b))


# --------------------------------------------------------------------------------------------------
# executors


EXECUTORS = ("local", "dask")


def default_jobs() -> int:
    """All the cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _warm(points):
    """Load the compiled kernels (and the compiled integrator) once in this process so forked
    workers inherit them."""
    from .compiled_ode import warmup
    from .simulate import RenderingLaw
    seen = set()
    for p in points:
        if p.device is not None and id(p.device.tree) not in seen:
            seen.add(id(p.device.tree))
            try:
                warmup(RenderingLaw(p.device.tree, np.eye(3)).fast)   # compiles (or loads) the kernels
            except Exception:  # noqa: BLE001 - the points themselves will report what is wrong
                return


def run_points(points, jobs=None, executor="local", scheduler=None, progress=None, on_result=None,
               done=None) -> list:
    """Run every point; returns PointResults in point order. ``progress(done, total)`` after each
    batch; ``on_result(point, result)`` as each point finishes (in completion order: what streams a
    sweep to its CSV). ``done``: ``{index: PointResult}`` already computed (``--resume``), not run
    again. The batches (:func:`batches`) are the tasks of every executor, so serial, the process
    pool and Dask compute the same numbers."""
    total = len(points)
    results = [None] * total
    done = dict(done or {})
    for index, res in done.items():
        results[index] = res
    finished = len(done)
    for p in points:
        if p.device is None and p.index not in done:
            results[p.index] = PointResult("invalid", p.error)
            finished += 1
            if on_result:
                on_result(p, results[p.index])
    todo = batches([p for p in points if p.index not in done])
    for index, res in run_tasks(todo, run_batch, jobs=jobs, executor=executor, scheduler=scheduler,
                                progress=progress, done=finished, total=total, warm=points):
        results[index] = res
        if on_result:
            on_result(points[index], res)
    return results


def run_tasks(todo, worker, jobs=None, executor="local", scheduler=None, progress=None, done=0, total=None,
              warm=()):
    """The executors, for any task: ``worker(task) -> [(index, result)]`` on each of ``todo``
    serially (``jobs=1``), on a local process pool, or on a Dask cluster. Yields the ``(index,
    result)`` pairs as tasks finish; ``progress(done, total)`` after each (``done`` counts the
    results, starting from ``done``). ``warm``: sweep points whose compiled kernels to load before
    forking. ``worker`` must be a module-level function (it is pickled for the pool and Dask)."""
    total = done + sum(len(t) if isinstance(t, list) else 1 for t in todo) if total is None else total
    if progress:
        progress(done, total)
    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise IgenError(f"--jobs must be >= 1, got {jobs}")
    if executor == "dask":
        finished = _run_dask(todo, scheduler, worker)
    elif executor != "local":
        raise IgenError(f"unknown executor {executor!r}; choose {' or '.join(EXECUTORS)}")
    elif jobs == 1 or len(todo) <= 1:
        finished = (worker(b) for b in todo)
    else:
        finished = _run_pool(todo, jobs, worker, warm)
    for batch in finished:
        yield from batch
        done += len(batch)
        if progress:
            progress(done, total)


def _run_pool(todo, jobs, worker=run_batch, warm=()):
    """``worker`` on a local process pool (forked, so the compiled kernels are inherited)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    _warm(warm)
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    pool = ProcessPoolExecutor(max_workers=min(jobs, len(todo)), mp_context=ctx)
    try:
        for fut in as_completed([pool.submit(worker, b) for b in todo]):
            yield fut.result()
    except BaseException:
        # Ctrl-C, a kill, or the caller stopped reading: stop now. A plain shutdown(wait=True)
        # would first run every queued batch (minutes), and workers survive a SIGINT. What has
        # finished is already streamed (--resume continues from it).
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _run_dask(todo, scheduler, worker=run_batch):
    """The same ``worker`` on a Dask cluster (``scheduler``: an address or a Client)."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise IgenError("--executor dask needs dask.distributed: pip install 'igen[dask]'") from None
    if scheduler is None:
        raise IgenError("--executor dask needs --scheduler ADDRESS (e.g. tcp://10.0.0.5:8786)")
    own = not isinstance(scheduler, Client)
    try:
        client = Client(scheduler, timeout="10s", set_as_default=False) if own else scheduler
    except Exception as exc:  # noqa: BLE001 - connection problems become a clear message
        raise IgenError(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") from None
    try:
        futures = client.map(worker, todo, pure=False)
        for fut in as_completed(futures, loop=client.loop):
            yield fut.result()
    finally:
        if own:
            client.close()


# --------------------------------------------------------------------------------------------------
# the result


@dataclass
class SweepResult:
    """Points and their results, with the grid's layout. No printing: commands render it."""

    points: list
    results: list
    devices: list                       # the devices as given (before --param)
    params: tuple = ()                  # ParamAxis, in --param order
    basis: float | None = None
    stats: dict = field(default_factory=dict)
    _has_actuators: bool | None = field(default=None, repr=False, compare=False)

    @property
    def success(self) -> bool:
        return all(r.status == "ok" for r in self.results)

    @property
    def message(self) -> str:
        bad = [r for r in self.results if r.status != "ok"]
        return "" if not bad else f"{len(bad)} of {len(self.results)} points did not complete"

    @property
    def max_motors(self) -> int:
        return max(d.tree.n_motors for d in self.devices)

    def motors_of(self, device_index) -> tuple:
        return self.devices[device_index].tree.motors

    def has_actuators(self) -> bool:
        if self._has_actuators is None:   # asked once per CSV cell: computed once
            self._has_actuators = any(p.device is not None and p.device.actuators for p in self.points)
        return self._has_actuators

    def columns(self) -> list:
        """CSV columns: ``device, ratio, inertia_kg_m2, <params>``, per motor index i the peaks
        (and margins), then ``status``, ``t_end_s``, ``min_measure``."""
        cols = ["device", "ratio", "inertia"] + [p.key for p in self.params]
        for i in range(1, self.max_motors + 1):
            cols += [f"{CSV_METRICS[m]}_{i}" for m in MOTOR_METRICS]
            if self.has_actuators():
                cols += [f"{m}_{i}" for m in MARGINS]
        return cols + ["status", "t_end_s", "min_measure"]

    def rows(self) -> list:
        """One dict per point, keyed by :meth:`columns` (missing values are ``None``)."""
        cols = self.columns()
        return [self.row(p, r, cols) for p, r in zip(self.points, self.results)]

    def row(self, p, r, cols=None) -> dict:
        """The CSV row of one point ``p`` and its result ``r`` (streamed as points finish)."""
        cols = self.columns() if cols is None else cols
        metrics = MOTOR_METRICS + (MARGINS if self.has_actuators() else ())
        inertia = (r.inertia_mean_kg_m2 if r.inertia_mean_kg_m2 is not None
                   else float(np.trace(r.inertia_kg_m2)) / 3 if r.inertia_kg_m2 else None)
        row = {"device": p.device_name, "ratio": p.ratio, "inertia": inertia}
        row.update(p.params)
        for i, m in enumerate(self.motors_of(p.device_index), start=1):
            vals = r.motors.get(m, {})
            for key in metrics:
                row[f"{CSV_METRICS.get(key, key)}_{i}"] = vals.get(key)
        row["status"] = r.status
        row["t_end_s"] = r.t_end_s
        row["min_measure"] = (r.closest_singularity or {}).get("measure")
        return {c: row.get(c) for c in cols}

    def series(self, device_index, motor, metric, params=None):
        """``(ratios, values, statuses)`` of one device and motor, for one parameter combination
        (``params`` dict; default: the first)."""
        pts = [(p, r) for p, r in zip(self.points, self.results) if p.device_index == device_index]
        combos = self.combos(device_index)
        want = combos[0] if params is None else params
        pts = [(p, r) for p, r in pts if p.params == want]
        x = np.array([p.ratio for p, _ in pts])
        y = np.array([r.motors.get(motor, {}).get(metric, np.nan) for _, r in pts], dtype=float)
        return x, y, [r.status for _, r in pts]

    def combos(self, device_index) -> list:
        """Distinct parameter combinations of one device, in grid order."""
        out = []
        for p in self.points:
            if p.device_index == device_index and p.params not in out:
                out.append(p.params)
        return out

    def overall_peaks(self) -> dict:
        """Per device and motor: the largest peak over the ok points of the sweep (the paper's
        "overall maxima"), with the ratio where it occurs."""
        out = {}
        for di, dev in enumerate(self.devices):
            out[dev.name] = {}
            for m in dev.tree.motors:
                entry = {}
                for metric in MOTOR_METRICS:
                    best = None
                    for p, r in zip(self.points, self.results):
                        if p.device_index == di and r.status == "ok" and m in r.motors:
                            v = r.motors[m][metric]
                            if best is None or v > best[0]:
                                best = (v, p.ratio, p.params)
                    entry[metric] = None if best is None else {"value": best[0], "ratio": best[1],
                                                                 "params": best[2]}
                out[dev.name][m] = entry
        return out

    def renderable(self) -> list:
        """Per device and parameter combination with declared motors: the contiguous range of swept
        ratios, around the least demanding point (largest smallest margin), whose points are ok and
        within every motor's limits. ``max_ratio`` is the largest inertia ratio the declared motors
        can render along this scenario (``None`` when even the easiest point is out of limits)."""
        out = []
        for di, dev in enumerate(self.devices):
            for combo in self.combos(di):
                pts = sorted(((p, r) for p, r in zip(self.points, self.results)
                              if p.device_index == di and p.params == combo), key=lambda pr: pr[0].ratio)
                if not pts or not any(p.device is not None and p.device.actuators for p, _ in pts):
                    continue
                ok = [r.within_limits is True for _, r in pts]
                worst = [min((v for m in r.motors.values() for k, v in m.items() if k in MARGINS
                              and v is not None), default=0.0) if r.status == "ok" else -1.0 for _, r in pts]
                k0 = int(np.argmax(worst))
                limiting = _limiting(pts[k0][1])
                entry = {"device": dev.name, "params": combo, "min_ratio": None, "max_ratio": None,
                         "easiest_ratio": pts[k0][0].ratio, "limiting": limiting}
                if ok[k0]:
                    lo = hi = k0
                    while lo > 0 and ok[lo - 1]:
                        lo -= 1
                    while hi < len(pts) - 1 and ok[hi + 1]:
                        hi += 1
                    entry["min_ratio"], entry["max_ratio"] = pts[lo][0].ratio, pts[hi][0].ratio
                    # what stops the range from growing; nothing when it reaches the last swept ratio
                    entry["limiting"] = _limiting(pts[hi + 1][1]) if hi < len(pts) - 1 else None
                out.append(entry)
        return out

    def summary(self) -> dict:
        """Everything but the per-point table (that is the CSV)."""
        from .. import __version__
        counts = {}
        for r in self.results:
            counts[r.status] = counts.get(r.status, 0) + 1
        sc = next((p.scenario for p in self.points if p.scenario is not None), None)
        failures = [{"device": p.device_name, "ratio": p.ratio, "params": p.params, "status": r.status,
                     "message": r.message, "failure": r.failure or None}
                    for p, r in zip(self.points, self.results) if r.status != "ok"]
        return {
            "igen_version": __version__,
            "devices": [{"name": d.name, "concept": d.concept, "path": d.path,
                         "motors": list(d.tree.motors),
                         "motor_index": {m: k + 1 for k, m in enumerate(d.tree.motors)},
                         "reference_inertia_kg_m2": d.reference_inertia,
                         "actuators": {m: _describe_actuator(a) for m, a in d.actuators.items()}}
                        for d in self.devices],
            "scenario": sc.describe() if sc is not None else None,
            "ratios": sorted({p.ratio for p in self.points}),
            "basis_kg_m2": self.basis,
            "params": [{"key": p.key, "target": p.target, "values": list(p.values)} for p in self.params],
            "points": len(self.points),
            "status_counts": counts,
            "overall_peaks": self.overall_peaks(),
            "renderable": self.renderable(),
            "failures": failures,
            "units": {"ratio": "I_a / basis", "inertia": "kg m^2 (mean of diag I_a)",
                      "max_speed_rpm_i": "rpm", "max_torque_i": "N m", "max_accel_i": "rad/s^2",
                      "max_power_i": "W", "t_end_s": "s", "min_measure": "sigma_min/sigma_max of M12",
                      **{m: "limit / requirement" for m in MARGINS}},
            "stats": self.stats,
        }


def _limiting(result):
    """The motor and margin that limit a point (smallest margin), or its status."""
    if result.status != "ok":
        return {"status": result.status}
    best = None
    for m, vals in result.motors.items():
        for k in MARGINS:
            v = vals.get(k)
            if v is not None and (best is None or v < best["margin"]):
                best = {"motor": m, "margin_kind": k, "margin": v}
    return best


def _describe_actuator(a):
    return {"motor": a.motor.get("description") or "", "gearhead": (a.gearhead or {}).get("description"),
            "ratio": a.ratio, "efficiency": a.efficiency, "max_speed_rpm": a.max_speed_rad_s * 30 / math.pi,
            "continuous_torque_Nm": a.continuous_torque_Nm, "peak_torque_Nm": a.peak_torque_Nm,
            "reflected_inertia_kg_m2": a.reflected_inertia_kg_m2,
            "range_deg": None if a.range_rad is None else math.degrees(a.range_rad)}


def prepare_sweep(devices, scenario: Scenario = Scenario(), ratios=frange(0, 10, 0.5), basis=None, params=(),
                  registry=None) -> SweepResult:
    """The grid of a sweep, not yet run (``results`` all ``None``): its :meth:`SweepResult.columns`
    are known before the first point finishes, so the CSV can be streamed."""
    scenario.check()                 # a motion log shorter than the duration: refuse once, not per point
    devices = list(devices)
    if not devices:
        raise IgenError("no devices to sweep")
    points = make_points(devices, scenario, ratios, basis, params, registry)
    return SweepResult(points, [None] * len(points), devices, tuple(params), basis)


def run_sweep(plan: SweepResult, jobs=None, executor="local", scheduler=None, progress=None, on_result=None,
              done=None) -> SweepResult:
    """Run a :func:`prepare_sweep` grid (in place; returns it). ``on_result`` and ``done`` as
    :func:`run_points`: streaming and resuming."""
    start = time.perf_counter()
    done = dict(done or {})
    plan.results = run_points(plan.points, jobs=jobs, executor=executor, scheduler=scheduler, progress=progress,
                              on_result=on_result, done=done)
    wall = time.perf_counter() - start
    jobs_used = default_jobs() if jobs is None else jobs
    run = [r for i, r in enumerate(plan.results) if i not in done]
    checked = [r for r in run if r.residuals.get("rendering") is not None]
    worst = {}
    for r in checked:
        for k, v in r.residuals.items():
            worst[k] = max(worst.get(k, v), v)
    plan.stats = {"wall_s": wall, "executor": executor, "jobs": jobs_used if executor == "local" else None,
                  "cpu_s": float(sum(r.compute_s for r in run)), "nfev": int(sum(r.nfev for r in run)),
                  "resumed_points": len(done), "checked_points": len(checked), "max_residuals": worst}
    return plan


def sweep(devices, scenario: Scenario = Scenario(), ratios=frange(0, 10, 0.5), basis=None, params=(),
          jobs=None, executor="local", scheduler=None, progress=None, registry=None, on_result=None,
          done=None) -> SweepResult:
    """Fig. 4 for any devices, scenario and parameters: build the grid, run it, return the result."""
    plan = prepare_sweep(devices, scenario, ratios, basis, params, registry)
    return run_sweep(plan, jobs=jobs, executor=executor, scheduler=scheduler, progress=progress,
                     on_result=on_result, done=done)


# --------------------------------------------------------------------------------------------------
# the CSV, streamed, and --resume


POINT_STATUSES = ("ok", "singular", "solver_failed", "non_finite", "error", "invalid")
"""Every status a sweep point can have (``sweep.csv``'s ``status``; ``--resume`` refuses others)."""


def _key(device_name, ratio, params: dict):
    """What identifies a point in sweep.csv: device, ratio and the --param values (floats compared
    after a round trip through the CSV's ``repr``)."""
    return (str(device_name), repr(float(ratio)), tuple((k, repr(float(v))) for k, v in params.items()))


def resume_results(plan: SweepResult, rows, columns) -> dict:
    """``{index: PointResult}`` of the points of ``plan`` that ``rows`` (dicts read back from a
    previous sweep.csv with header ``columns``) already hold. Raises :class:`IgenError` when the
    CSV belongs to another sweep (other columns, a row that is no point of this grid).

    What a row cannot carry comes back empty: a failed point's message (its status stays), the
    failure location, residuals; the rendered inertia as ``mean(diag) 1``. ``summary.json``'s
    overall peaks, renderable ranges and status counts are exact."""
    want = plan.columns()
    if list(columns) != want:
        raise IgenError("the CSV to resume was written by another sweep (its columns differ: devices, "
                        "--param keys or motors); drop --resume or choose another --out")
    by_key = {_key(p.device_name, p.ratio, p.params): p for p in plan.points}
    out = {}
    metrics = MOTOR_METRICS + (MARGINS if plan.has_actuators() else ())
    for n, row in enumerate(rows, start=2):
        try:
            params = {a.key: float(row[a.key]) for a in plan.params}
            p = by_key.get(_key(row["device"], float(row["ratio"]), params))
        except (KeyError, TypeError, ValueError):
            p = None
        if p is None:
            raise IgenError(f"the CSV to resume, line {n}: not a point of this sweep's grid "
                            f"(device {row.get('device')!r}, ratio {row.get('ratio')!r}); drop --resume or "
                            "choose another --out")
        status = row.get("status")
        if status not in POINT_STATUSES:
            raise IgenError(f"the CSV to resume, line {n}: status {status!r} is none of {', '.join(POINT_STATUSES)} "
                            "(a damaged file); drop --resume or choose another --out")

        def num(column):
            """The cell as a float (None when empty); a margin may be inf (nothing required)."""
            v = row.get(column)
            if v in ("", None):
                return None
            try:
                x = float(v)
            except ValueError:
                x = math.nan
            if not (math.isfinite(x) or (x == math.inf and column.rsplit("_", 1)[0] in MARGINS)):
                raise IgenError(f"the CSV to resume, line {n}, column {column}: {v!r} is not a finite number "
                                "(a damaged file); drop --resume or choose another --out")
            return x

        motors = {}
        for i, m in enumerate(plan.motors_of(p.device_index), start=1):
            vals = {key: num(f"{CSV_METRICS.get(key, key)}_{i}") for key in metrics}
            if any(v is not None for v in vals.values()):
                margins = [vals[k] for k in MARGINS if vals.get(k) is not None]
                if p.device is not None and m in p.device.actuators:
                    vals["within_limits"] = all(v >= 1.0 for v in margins)
                motors[m] = vals
        inertia = num("inertia")
        measure = num("min_measure")
        out[p.index] = PointResult(
            row["status"], "resumed from the CSV" if row["status"] != "ok" else "",
            motors=motors, inertia_kg_m2=None if inertia is None else (inertia * np.eye(3)).tolist(),
            closest_singularity=None if measure is None else {"measure": measure},
            t_end_s=num("t_end_s") or 0.0, inertia_mean_kg_m2=inertia)
    return out
