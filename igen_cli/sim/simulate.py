"""Render a prescribed inertia along a prescribed motion, and prove it (paper, section III, Fig. 3).

The motor state ``y = [q, q_dot]`` is integrated under the rendering law (eq. 8) by DOP853 (the
default method), compiled with its whole right-hand side (:mod:`igen_cli.sim.compiled_ode`: scipy's
algorithm and tolerances, ~10x faster), or by a scipy ``OdeSolver`` stepped from Python
(:func:`integrate`: every other method, any motion, and the reference the compiled path is tested
against; ``engine="scipy"``). Either way a singular configuration, a solver failure or a non-finite
value stops the run *and keeps* what was computed up to then, and the output is sampled at a fixed
rate from the solver's dense output.

Proof, built in (every run):

* rendering residual ``max|tau_a - tau_des| / max|tau_des|``, with ``tau_a`` recomputed from the
  sampled states by the numpy reference's Newton-Euler route of eq. (5) (``dynamics``), not by the
  compiled kernel whose mass matrix and velocity terms eq. 8 used;
* energy residual: the change of kinetic energy against the work done by the user and the motors,
  ``max|T(t) - T(0) - int (tau_a . Omega + tau_m . q_dot) dt| / int |P| dt``; it also measures the
  integration error, since T is evaluated on the integrated states;
* with ``replay``: the Adams-style check. The computed user torque and motor torques are applied to
  the full forward dynamics ``M Theta_ddot = tau - bias`` (frame free, Omega integrated) and the
  recovered frame motion is compared with the prescribed one.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import BDF, DOP853, LSODA, RK23, RK45, OdeSolution, Radau, cumulative_simpson

from ..config.units import rad_s_to_rpm
from ..errors import IgenValueError, format_below
from ..model import dynamics, rendering
from ..model.fast import FastDynamics, FastRenderer
from . import compiled_ode
from .scenario import Scenario


@dataclass
class SimResult:
    """Sampled trajectories (SI, frame coordinates) with status and the built-in proofs.

    Arrays have one row per output sample (``T`` samples, ``n`` motors). Names follow the
    ``timeseries.csv`` columns (README); ``dq`` is the paper's q_dot, ``ddq`` its q_ddot.

    Attributes
    ----------
    device : igen_cli.device.Device
        The device simulated.
    scenario : Scenario
        The scenario run.
    inertia_a : numpy.ndarray, shape (3, 3)
        The prescribed inertia I_a [kg m^2] (eq. 7).
    t : numpy.ndarray, shape (T,)
        Sample times [s].
    omega, domega : numpy.ndarray, shape (T, 3)
        The prescribed frame motion Omega [rad/s] and its derivative [rad/s^2], frame B.
    q, dq, ddq : numpy.ndarray, shape (T, n)
        Motor angles [rad], speeds q_dot [rad/s], accelerations q_ddot [rad/s^2] (eq. 8).
    tau_m : numpy.ndarray, shape (T, n)
        Motor torques [N m] (eq. 6).
    tau_a, tau_des : numpy.ndarray, shape (T, 3)
        The user's torque recomputed by Newton-Euler (eq. 5) and the prescribed one (eq. 7) [N m].
    measure : numpy.ndarray, shape (T,)
        Singularity measure sigma_min / sigma_max of M12.
    status : str
        ``ok`` (the run reached the end and the residuals are what ``residuals`` says),
        ``singular``, ``solver_failed`` or ``non_finite``.
    message, failure, residuals, replay, stats, washout
        The human-readable outcome, where it stopped, the built-in proofs (module docstring),
        the replay check, solver statistics, the washout's description (None when off).
    steering : dict or None
        The singularity-robust inverse's parameters when it was on (``--steering``), else None.
    """

    device: object
    scenario: Scenario
    inertia_a: np.ndarray
    t: np.ndarray
    omega: np.ndarray
    domega: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    tau_m: np.ndarray
    tau_a: np.ndarray
    tau_des: np.ndarray
    measure: np.ndarray
    status: str = "ok"                 # ok | singular | solver_failed | non_finite
    message: str = ""
    failure: dict = field(default_factory=dict)
    residuals: dict = field(default_factory=dict)
    replay: dict | None = None
    stats: dict = field(default_factory=dict)
    washout: dict | None = None        # the washout's per-motor description when on (residuals are then
                                       # against the washout-modified law), else None
    steering: dict | None = None       # the singularity-robust inverse's parameters when on, else None

    @property
    def success(self) -> bool:
        return self.status == "ok"

    def peaks(self):
        """Per-motor peaks and the closest approach to a singularity."""
        motors = self.device.tree.motors
        out = {"motors": {}, "max_tau_des_Nm": float(np.abs(self.tau_des).max(initial=0.0))}
        for k, m in enumerate(motors):
            out["motors"][m] = {
                "max_speed_rpm": float(rad_s_to_rpm(np.abs(self.dq[:, k]).max(initial=0.0))),
                "max_torque_Nm": float(np.abs(self.tau_m[:, k]).max(initial=0.0)),
                "max_accel_rad_s2": float(np.abs(self.ddq[:, k]).max(initial=0.0)),
                "max_power_W": float(np.abs(self.tau_m[:, k] * self.dq[:, k]).max(initial=0.0)),
            }
        if self.measure.size:
            k = int(np.argmin(self.measure))
            out["closest_singularity"] = {"measure": float(self.measure[k]), "t_s": float(self.t[k]),
                                          "q_deg": dict(zip(motors, np.degrees(self.q[k]).tolist()))}
        return out


class _Stop(Exception):
    def __init__(self, status, t, y, message, measure=None):
        super().__init__(message)
        self.status, self.t, self.y, self.measure = status, t, y, measure


class RenderingLaw:
    """Eq. (8) and (6) of one device and one ``I_a`` by the compiled kernel (production), and eq.
    (5)-(6) by the numpy reference's Newton-Euler recursion for the residuals: the built-in proof
    compares the kernel with an independent route, never with itself."""

    def __init__(self, tree, inertia_a, steering=None, warm=True):
        self.tree, self.inertia_a = tree, np.asarray(inertia_a, float)
        self.steering = steering if steering is not None and steering.active else None
        sr = self.steering.renderer_args() if self.steering is not None else {}
        self._fast = FastRenderer(tree, inertia_a, threshold=None, **sr)
        self.warmed = False
        if warm:
            self.warmup()                       # compile (or load) before timing
        self.backend = "numba"

    def warmup(self):
        """Compile (or load from the cache) the renderer's kernels now (``FastRenderer.warmup``, with
        the CLI's compile notice); returns ``self``. ``warm=False`` defers it to the first use of
        :attr:`fast`: a washout design's trial (:func:`simulate_trial`) integrates with the packed
        tree alone (:attr:`packed`), and its no-washout trial never calls the exact law's rendering
        kernels (loading them cost ~30 ms of a cold ``--washout auto``)."""
        if not self.warmed:
            self._fast.warmup()
            self.warmed = True
        return self

    @property
    def fast(self) -> FastRenderer:
        """The compiled renderer, its kernels compiled or loaded (:meth:`warmup`) before first use."""
        return self.warmup()._fast

    @property
    def packed(self) -> FastRenderer:
        """The compiled renderer as the integrator reads it (its packed tree, ``_ti, _tf``), whether
        its own kernels are loaded or not."""
        return self._fast

    def one(self, q, omega_B, q_dot, domega_B):
        """``(q_ddot, measure)`` at one state: the integrator's right-hand side."""
        q_ddot, _, _, measure = self.fast.render_one(q, omega_B, q_dot, domega_B)
        return q_ddot, measure

    def batch(self, q, omega_B, q_dot, domega_B) -> rendering.Rendering:
        """Eq. (8), (6), (5) at many states (rows): a :class:`~igen_cli.model.rendering.Rendering`."""
        return rendering.Rendering(*self.fast.render_batch(q, omega_B, q_dot, domega_B))

    def inverse_dynamics(self, q, omega_B, q_dot, domega_B, q_ddot, kin=None, jac=None):
        """Eq. (5)-(6) by the numpy reference's Newton-Euler recursion (``dynamics.inverse_dynamics``):
        the independent route the residuals use (the kernel's eq. 8 uses its own M and bias)."""
        return dynamics.inverse_dynamics(self.tree, q, omega_B, q_dot, domega_B, q_ddot, kin, jac)

    def mass_matrix(self, q):
        """Eq. (2)'s ``M (T, N, N)`` at many states by the compiled kernel (``kernels._mass_matrix_rows``,
        the matrix the law uses): the washout's share of the motor torques, ``M22 restoring``."""
        from ..model.compiled.kernels import _mass_matrix_rows
        Q = np.ascontiguousarray(q, dtype=float).reshape(-1, self.tree.n_motors)
        N = self.tree.n_motors + 3
        out = np.empty((Q.shape[0], N * N))
        fast = self._fast           # the packed tree: this kernel is not one of the renderer's own
        _mass_matrix_rows(fast._ti, fast._tf, Q, fast._buf, out)
        return out.reshape(np.shape(q)[:-1] + (N, N))

    def kinetic_energy(self, q, omega_B, q_dot):
        """``T = 1/2 Theta_dot . M Theta_dot`` (eq. 2) by the compiled kernel: ``M Theta_dot`` is the
        part of its Newton-Euler forces linear in the accelerations, evaluated at accelerations =
        speeds (two batch calls instead of the numpy mass matrix, 60 ms for 2500 samples of the
        flywheels). Against the reference's torques in the energy residual, a cross-check too."""
        zw, zq = np.zeros_like(omega_B), np.zeros_like(q_dot)
        p = (self.fast.inverse_dynamics_batch(q, omega_B, q_dot, omega_B, q_dot)
             - self.fast.inverse_dynamics_batch(q, omega_B, q_dot, zw, zq))
        return 0.5 * (np.einsum("ti,ti->t", p[:, :3], omega_B) + np.einsum("ti,ti->t", p[:, 3:], q_dot))


REFERENCE_SAMPLES = 2500
"""Output samples at which ``simulate`` checks the rendering law against the numpy reference by
default: every sample of the paper's 2.5 s runs at 1 kHz; evenly spaced ones of a longer run (the
reference costs ~10 ms per 1000 samples of the DGG, ~100 ms with a washout: for a 10 s log it was
3-6x the compiled integration)."""


# solve_ivp's method names -> scipy's public solver classes (the same table as solve_ivp's own).
SCIPY_METHODS = {"RK23": RK23, "RK45": RK45, "DOP853": DOP853, "Radau": Radau, "BDF": BDF, "LSODA": LSODA}


def _solver(method, fun, y0, t_end, rtol, atol):
    if method not in SCIPY_METHODS:
        raise ValueError(f"unknown method {method!r}")
    return SCIPY_METHODS[method](fun, 0.0, y0, t_end, rtol=rtol, atol=atol)


_TOO_SMALL = (f"integrator {{method}} failed: {compiled_ode.SMALL_STEPS_IN_A_ROW} steps in a row below "
              f"{compiled_ode.MIN_STEP_OF_DURATION:g} x the duration (the law near a singular configuration, e.g. gimbal "
              "lock with --singularity-threshold 0)")


def integrate(fun, y0, t_end, method, rtol, atol, progress=None, event=None):
    """Step a scipy solver to ``t_end``; return ``(OdeSolution or None, t_reached, stop or None, nfev)``.

    ``fun`` may raise :class:`_Stop`; the solution up to the last accepted step is kept.
    ``event(t, y) -> (value, status, measure)`` is checked after every accepted step; where its value
    turns negative the run stops at the crossing, located by bisection on the step's dense output
    (so a singular configuration is reported where it is reached, not at a trial point of the step
    that overshot it).
    """
    try:
        solver = _solver(method, fun, np.asarray(y0, float), t_end, rtol, atol)
    except _Stop as exc:   # the solver evaluates fun while it chooses its first step
        return None, 0.0, exc, 1
    ts, interpolants, stop = [0.0], [], None
    small = 0
    while solver.status == "running":
        try:
            message = solver.step()
        except _Stop as exc:
            stop = exc
            break
        if solver.status == "failed":
            stop = _Stop("solver_failed", solver.t, solver.y, f"integrator {method} failed: {message}")
            break
        interp = solver.dense_output()
        interpolants.append(interp)
        if event is not None and event(solver.t, solver.y)[0] < 0:
            lo, hi = ts[-1], solver.t          # event >= 0 at lo (checked at the previous step), < 0 at hi
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if event(mid, interp(mid))[0] < 0:
                    hi = mid
                else:
                    lo = mid
            _, status, measure = event(hi, interp(hi))
            ts.append(hi)
            stop = _Stop(status, hi, interp(hi), "near a singular configuration", measure)
            break
        ts.append(solver.t)
        if progress:
            progress(solver.t)
        # the compiled loop's give-up rule (compiled_ode.MIN_STEP_OF_DURATION): small steps in a row
        small = small + 1 if solver.step_size < compiled_ode.MIN_STEP_OF_DURATION * t_end else 0
        if small >= compiled_ode.SMALL_STEPS_IN_A_ROW and solver.status == "running":
            stop = _Stop("solver_failed", solver.t, solver.y, _TOO_SMALL.format(method=method))
            break
    sol = OdeSolution(ts, interpolants) if interpolants else None
    return sol, ts[-1], stop, solver.nfev


def simulate(device, scenario: Scenario = Scenario(), replay=False, progress=None, washout=None,
             steering=None, engine="auto", reference_samples=REFERENCE_SAMPLES) -> SimResult:
    """Integrate the rendering law (eq. 8) along the scenario's motion and check it.

    Parameters
    ----------
    device : igen_cli.device.Device
        The device (its rigid-body tree).
    scenario : Scenario, optional
        Motion, I_a, initial state, duration, output rate, integrator and tolerances (default:
        the paper's Fig. 3 run).
    replay : bool, optional
        Also run the Adams-style replay (forward dynamics under the computed torques).
    progress : callable, optional
        ``progress(t)`` after each accepted solver step (scipy's path) or each chunk of 4096
        steps and at the end (the compiled one).
    washout : igen_cli.control.washout.Washout, optional
        Adds its restoring accelerations to eq. (8)'s; the residuals are then against that modified
        law, and ``residuals['washout_torque_deviation']`` says how far the user's torque moved
        from eq. (7) because of it.
    steering : igen_cli.control.steering.Steering, optional
        Switches the law to its singularity-robust inverse: a singular configuration then no longer
        stops the run (the law stays finite), the residuals are against the damped law and
        ``residuals['torque_deviation']`` (also with a washout) is how far the user's torque moved
        from eq. (7).
    engine : str, optional
        ``auto`` (default), ``compiled`` or ``scipy``: see :data:`ENGINES`. Both integrate with the
        same algorithm and tolerances; ``stats['integrator']`` says which ran.
    reference_samples : int or None, optional
        Check the rendering and motor-torque residuals against the numpy reference at at most
        that many evenly spaced output samples (default :data:`REFERENCE_SAMPLES`: all of a 2.5 s
        run at 1 kHz; ``stats['reference_samples']`` when fewer than all); ``tau_a`` and the
        energy residual then come from the compiled Newton-Euler recursion. None: every sample; 0:
        no residuals at all (``residuals`` holds only the deviations of a washout or steering), the
        outputs alone (most of a sweep's points, :data:`igen_cli.sim.sweep.REFERENCE_SAMPLES`, and a
        washout search's trial runs, whose kept candidate is rendered again with every proof); with
        neither a washout nor steering, ``tau_a`` is then the law's eq. (7) (``tau_des``), not
        recomputed.

    Returns
    -------
    SimResult
        The sampled run up to where it stopped; ``status`` says whether it is complete.

    Raises
    ------
    igen_cli.errors.IgenError
        A scenario that cannot run (e.g. a motion log shorter than the duration).
    """
    scenario.check()
    tree = device.tree
    n = tree.n_motors
    law = RenderingLaw(tree, scenario.inertia(device), steering)
    run = _integrate(device, scenario, law, washout, progress, replay, engine)
    result = _evaluate(device, scenario, law, run.t, run.y[:, :n], run.y[:, n:], washout, reference_samples)
    result.stats.update(compute_s=run.compute_s, nfev=run.nfev, kernel=law.backend, integrator=run.integrator)
    if law.steering is not None:
        result.steering = law.steering.describe()
    if run.stop is not None:
        _describe_stop(result, run.stop, tree)
    if replay and result.t.size > 1:
        result.replay = replay_check(device, scenario, law, run.sol, result.t[-1], washout)
    return result


class TrialRun:
    """A washout design's trial run (:func:`simulate_trial`): the motor states on the output grid and,
    computed on first use, the user's torque ``tau_a`` (eq. 5) and eq. 7's ``tau_des`` there: what a
    candidate is judged on (its motors' peaks, :func:`igen_cli.control.washout_design.utilisation`;
    its rendering, :func:`igen_cli.sim.verdict.judge_simulation`), nothing else (no motor torques, no
    residuals). A candidate that breaks a limit is never scored, so its torque is never computed.

    ``tau_a`` equals :func:`simulate`'s with ``reference_samples=0`` (the compiled Newton-Euler at the
    law's accelerations) to rounding, by eq. 5 itself: wherever the law is exact (always without
    steering; with the singularity-robust inverse, wherever M12's conditioning is at or above its
    ``sr_threshold``) eq. 8 renders eq. 7 exactly, ``M11 dOmega + M12 q_ddot_8 + b = tau_7`` (the
    null-space motion of a redundant device is in M12's null space), so the washout's restoring
    accelerations ``r`` give ``tau_a = tau_7 + M12 r``: one compiled mass matrix a sample instead of
    the law and Newton-Euler (~4x cheaper). Where the robust inverse damps the law (conditioning below
    its threshold, by a bound that never misses such a sample) the torque is computed as
    :func:`simulate` computes it: the law, then Newton-Euler, at those samples."""

    def __init__(self, device, scenario, law, washout, t, q, dq, stats):
        self.device, self.scenario, self.inertia_a = device, scenario, law.inertia_a
        self.t, self.q, self.dq = t, q, dq
        self.status, self.message, self.failure = "ok", "", {}
        self.stats = stats
        self.washout = None if washout is None else washout.describe()
        self.steering = None if law.steering is None else law.steering.describe()
        self._law, self._wash = law, washout
        self._torque = None

    @property
    def success(self) -> bool:
        return self.status == "ok"

    @property
    def tau_a(self):
        return self._torques()[0]

    @property
    def tau_des(self):
        return self._torques()[1]

    @property
    def damped_samples(self) -> int:
        """Samples where the torque came from the law and Newton-Euler (the robust inverse's region)."""
        return self._torques()[2]

    def _torques(self):
        if self._torque is None:
            self._torque = _trial_torque(self._law, self.scenario.motion, self.t, self.q, self.dq, self._wash)
        return self._torque


_MOTION_MEMO = {}


def _motion_along(motion, t, inertia_a):
    """``(Omega, dOmega/dt, tau_7)`` at the times ``t``, kept for one motion, grid and ``I_a``: a washout
    design scores a dozen trials along the same ones (read-only arrays)."""
    key = (id(motion), t.size, float(t[0]) if t.size else 0.0, float(t[-1]) if t.size else 0.0,
           np.asarray(inertia_a, float).tobytes())
    hit = _MOTION_MEMO.get(key)
    if hit is None or hit[0] is not motion or not np.array_equal(hit[1], t):
        omega, domega = motion(t)
        tau_des = rendering.desired_torque(inertia_a, omega, domega)
        for a in (omega, domega, tau_des):
            a.setflags(write=False)
        _MOTION_MEMO.clear()
        _MOTION_MEMO[key] = hit = (motion, t.copy(), omega, domega, tau_des)
    return hit[2:]


def _trial_torque(law, motion, t, q, dq, washout):
    """``(tau_a, tau_des, damped)`` along a trial (see :class:`TrialRun`)."""
    omega, domega, tau_des = _motion_along(motion, t, law.inertia_a)
    if washout is None and law.steering is None:
        return tau_des, tau_des, 0
    M12 = law.mass_matrix(q)[:, :3, 3:]
    extra = washout.restoring(q, dq, t) if washout is not None else np.zeros_like(q)
    tau_a = tau_des + np.einsum("tij,tj->ti", M12, extra)     # a fresh array (tau_des is the memo's)
    damped = 0
    if law.steering is not None:
        rows = np.flatnonzero(_maybe_damped(M12, law.steering.renderer_args()["sr_threshold"]))
        if rows.size:
            Q, W, QD, DW = (np.ascontiguousarray(a[rows]) for a in (q, omega, dq, domega))
            r = law.batch(Q, W, QD, DW)
            qdd = np.ascontiguousarray(r.q_ddot + extra[rows])
            tau_a[rows] = law.fast.inverse_dynamics_batch(Q, W, QD, DW, qdd)[:, :3]
            damped = int(rows.size)
    return tau_a, tau_des, damped


def _maybe_damped(M12, sr_threshold):
    """Samples where the robust inverse may damp the law: M12's conditioning ``sqrt(l_min / l_max)``
    (eigenvalues of the Gram matrix ``G = M12 M12^T``, the kernel's ``_measure``) possibly below
    ``sr_threshold``. By the same trigonometric closed form, vectorized, with a margin that covers
    its rounding (``1e-9`` of ``l_max``, against errors of ~1e-14 measured): a sample it misses
    would be judged on the exact law's torque where the law damps it; one too many costs the law
    and Newton-Euler at that sample, nothing else."""
    if not sr_threshold > 0:
        return np.zeros(M12.shape[0], bool)
    G = M12 @ M12.transpose(0, 2, 1)
    g00, g11, g22 = G[:, 0, 0], G[:, 1, 1], G[:, 2, 2]
    g01, g02, g12 = G[:, 0, 1], G[:, 0, 2], G[:, 1, 2]
    q = (g00 + g11 + g22) / 3.0
    b00, b11, b22 = g00 - q, g11 - q, g22 - q
    p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (g01 * g01 + g02 * g02 + g12 * g12)) / 6.0)
    det = b00 * (b11 * b22 - g12 * g12) - g01 * (g01 * b22 - g12 * g02) + g02 * (g01 * g12 - b11 * g02)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(p > 0.0, np.clip(0.5 * det / (p * p * p), -1.0, 1.0), 1.0)
    phi = np.arccos(r) / 3.0
    l_max = q + 2.0 * p * np.cos(phi)
    l_min = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return ~(l_min >= (sr_threshold * sr_threshold + 1e-9) * l_max)


def simulate_trial(device, scenario: Scenario, washout=None, steering=None, engine="auto", give_up=None) -> TrialRun:
    """A washout design's trial (:func:`igen_cli.sim.washout.design_for_motion`): the integration of
    :func:`simulate`, step for step (the same states on the same grid), without its evaluation; the
    user's torque is computed when first asked for (:class:`TrialRun`). ``give_up(t, q, q_dot) ->
    bool``: asked along the run (every :data:`WATCH_CHUNK` accepted steps of the compiled integrator)
    with the output rows so far; True ends the trial there, status ``stopped``. The chosen washout's
    final render is a :func:`simulate` with every check."""
    scenario.check()
    tree = device.tree
    n = tree.n_motors
    law = RenderingLaw(tree, scenario.inertia(device), steering, warm=False)   # the kernels when the torque needs them
    run = _integrate(device, scenario, law, washout, engine=engine, watch=give_up)
    trial = TrialRun(device, scenario, law, washout, run.t, run.y[:, :n], run.y[:, n:],
                     {"compute_s": run.compute_s, "nfev": run.nfev, "integrator": run.integrator})
    if run.stop is not None:
        _describe_stop(trial, run.stop, tree)
    return trial


@dataclass
class _Run:
    """What :func:`_integrate` returns: the output grid's first ``t`` and the states ``y`` there, the stop
    (None: the run reached the end), right-hand sides, the dense solution (``replay``), the time spent."""

    t: np.ndarray
    y: np.ndarray
    stop: object
    nfev: int
    sol: object
    compute_s: float
    integrator: str


WATCH_CHUNK = 48
"""Accepted steps between two calls of :func:`simulate_trial`'s ``give_up`` (about 0.9 s of the DGG
along a hand motion at the design's tolerances, 2.6 s of the prototype: a call from the compiled
loop back to Python costs ~20 us)."""


def _integrate(device, scenario, law, washout, progress=None, replay=False, engine="auto", watch=None) -> _Run:
    """Integrate the rendering law (eq. 8, plus the washout's restoring accelerations) along the
    scenario's motion and sample it on the output grid (:func:`simulate`'s integration, shared with
    :func:`simulate_trial`). ``watch(t, q, q_dot) -> bool`` (the compiled integrator only): called
    with the output rows sampled so far every :data:`WATCH_CHUNK` accepted steps; True stops the
    run there (status ``stopped``)."""
    tree = device.tree
    n = tree.n_motors
    threshold = scenario.singularity_threshold
    q0, dq0 = scenario.initial_state(tree)
    motion = scenario.motion
    robust = law.steering is not None

    def rhs(t, y):
        q, qd = y[:n], y[n:]
        w, dw = motion(t)
        qdd, measure = law.one(q, w, qd, dw)
        if washout is not None:
            qdd = qdd + washout.restoring(q, qd, t)
        if not math.isfinite(qdd.sum()):   # one scalar test: cheaper than np.isfinite on the hot path
            raise _Stop("singular" if not measure >= threshold else "non_finite", t, y,
                        "non-finite motor accelerations", measure)
        return np.concatenate([qd, qdd])

    zeros3, zeros_n = np.zeros(3), np.zeros(n)

    def singular(t, y):
        """M12's conditioning above the threshold (>= 0) or not: checked after every accepted step."""
        measure = law.one(y[:n], zeros3, zeros_n, zeros3)[1]
        return measure - threshold, "singular", measure

    packed = _compiled_motion(scenario, engine)
    if packed is not None:
        compiled_ode.warmup(law.packed)              # compile (or load) before timing
    start = time.perf_counter()
    y0 = np.concatenate([q0, dq0])
    # M12's conditioning at the start, read only by the exact law (the robust inverse integrates through):
    # the kernel's (numpy's: 0.9 ms a point), or numpy's for a trial whose rendering kernels are not loaded
    measure0 = (math.inf if robust else float(law.one(q0, zeros3, zeros_n, zeros3)[1]) if law.warmed or packed is None
                else float(rendering.singularity_measure(tree, q0)))
    grid = output_grid(scenario.duration_s, scenario.rate_hz)
    integrator = "compiled DOP853" if packed is not None else f"scipy {scenario.method}"
    sol = None
    if not measure0 >= threshold and not robust:   # nothing to integrate; the one sample at t = 0 is written
        t_reached, stop, nfev = 0.0, _Stop("singular", 0.0, y0, "initially singular", measure0), 0
        t, y = grid[:1], y0[None, :]
    elif packed is not None:
        stop, chunk = None, 4096
        if watch is not None:
            stop, chunk = (lambda rows, Y: watch(grid[:rows], Y[:rows, :n], Y[:rows, n:])), WATCH_CHUNK
        run = compiled_ode.integrate(law.packed, packed, washout, y0, scenario.duration_s, scenario.rtol,
                                     scenario.atol, threshold, not robust, grid, progress, keep_dense=replay,
                                     chunk=chunk, stop=stop)
        t_reached, nfev, sol, stop = run.t_reached, run.nfev, run.sol, _compiled_stop(run)
        t, y = (grid[:run.rows], run.Y[:run.rows]) if run.rows else (grid[:1], y0[None, :])
    else:
        sol, t_reached, stop, nfev = integrate(rhs, y0, scenario.duration_s, scenario.method, scenario.rtol,
                                               scenario.atol, progress, event=None if robust else singular)
        t = grid[grid <= t_reached]
        y = sol(t).T if sol is not None else y0[None, :]
    return _Run(t, y, stop, nfev, sol, time.perf_counter() - start, integrator)


ENGINES = ("auto", "compiled", "scipy")
"""``simulate``'s integrators: ``compiled`` (:mod:`igen_cli.sim.compiled_ode`, DOP853 with the
whole right-hand side compiled), ``scipy`` (a scipy ``OdeSolver`` stepped from Python: every
method, any motion; the reference the compiled one is tested against), ``auto`` (compiled where it
applies: method DOP853 and a motion with a compiled twin)."""


def output_grid(duration_s, rate_hz):
    """The output times ``0, 1/rate, ...`` up to ``duration_s`` (the rows of ``timeseries.csv``)."""
    t = np.arange(0.0, duration_s + 1e-12, 1.0 / rate_hz)
    return t[t <= duration_s]


def compiled_applies(scenario, engine="auto") -> bool:
    """True when ``simulate(..., engine=engine)`` integrates ``scenario`` with the compiled DOP853."""
    return _compiled_motion(scenario, engine) is not None


def _compiled_motion(scenario, engine):
    """The motion packed for the compiled integrator, or None where scipy's path runs."""
    if engine not in ENGINES:
        raise IgenValueError(f"unknown integrator engine {engine!r}; expected one of {', '.join(ENGINES)}")
    if engine == "scipy":
        return None
    packed = compiled_ode.pack_motion(scenario.motion) if scenario.method == "DOP853" else None
    if packed is None and engine == "compiled":
        raise IgenValueError(f"the compiled integrator runs method DOP853 along a sine, sines or csv motion, "
                             f"not {scenario.method} along {type(scenario.motion).__name__}")
    return packed


def _compiled_stop(run):
    """The compiled run's stop as ``integrate``'s :class:`_Stop` (same statuses and messages)."""
    if run.status == "ok":
        return None
    if run.status == "stopped":
        return _Stop("stopped", run.t_stop, run.y_stop, "given up by the caller (a washout design's trial outside "
                     "the limits it judges)")
    if run.crossed:
        return _Stop("singular", run.t_stop, run.y_stop, "near a singular configuration", run.measure)
    if run.status == "solver_failed":
        return _Stop("solver_failed", run.t_stop, run.y_stop, _TOO_SMALL.format(method="DOP853") if run.crawled else
                     "integrator DOP853 failed: Required step size is less than spacing between numbers.")
    return _Stop(run.status, run.t_stop, run.y_stop, "non-finite motor accelerations", run.measure)


def simulate_batch(device, scenario: Scenario, ratios, basis_inertia):
    """Render ``I_a = k R`` for every ``k`` in ``ratios`` along one scenario, in ONE vectorized
    integration.

    Parameters
    ----------
    device : igen_cli.device.Device
        The device.
    scenario : Scenario
        The scenario (its own inertia is replaced by ``k R``).
    ratios : array_like, shape (B,)
        The ratios k.
    basis_inertia : array_like, shape (3, 3)
        R [kg m^2].

    Returns
    -------
    list of SimResult or None
        One result per ratio, or None when any point stops (singular, non-finite, solver
        failure): run those one by one with :func:`simulate` to get each one's exact status.

    Notes
    -----
    Why it is exact and cheap: eq. (7) is linear in I_a, so eq. (8)'s motor accelerations are affine
    in k, ``q_ddot(k) = q_ddot(0) + k (q_ddot(R) - q_ddot(0))``: two compiled batch calls per
    right-hand side give every point. The integrator's error norm is the RMS over all points, so the
    tolerances are divided by sqrt(B): each point then meets the tolerance it would meet alone, and its
    peaks agree with :func:`simulate` to that tolerance (tested), not bit for bit.
    """
    tree = device.tree
    n = tree.n_motors
    k = np.asarray(ratios, float)
    B = k.size
    R = np.asarray(basis_inertia, float)
    threshold = scenario.singularity_threshold
    scenario.check()
    q0, dq0 = scenario.initial_state(tree)
    if not float(rendering.singularity_measure(tree, q0)) >= threshold:
        return None
    zero, unit = RenderingLaw(tree, np.zeros((3, 3))), RenderingLaw(tree, R)
    motion = scenario.motion
    kk = k[:, None]
    W, DW = np.empty((B, 3)), np.empty((B, 3))          # one frame motion for every point

    def rhs(t, y):
        Y = y.reshape(B, 2 * n)
        Q, QD = np.ascontiguousarray(Y[:, :n]), np.ascontiguousarray(Y[:, n:])
        W[:], DW[:] = motion(t)
        a0, _, _, measure = zero.fast.render_batch(Q, W, QD, DW)
        a1 = unit.fast.render_batch(Q, W, QD, DW)[0]
        qdd = a0 + kk * (a1 - a0)
        if not (measure.min() >= threshold and math.isfinite(qdd.sum())):
            raise _Stop("singular", t, y, "a point of the batch stopped")
        return np.concatenate([Y[:, n:], qdd], axis=1).ravel()

    start = time.perf_counter()
    scale = math.sqrt(B)
    sol, t_reached, stop, nfev = integrate(rhs, np.tile(np.concatenate([q0, dq0]), B), scenario.duration_s,
                                           scenario.method, scenario.rtol / scale, scenario.atol / scale)
    if stop is not None or sol is None:
        return None
    compute_s = time.perf_counter() - start
    t = np.arange(0.0, t_reached + 1e-12, 1.0 / scenario.rate_hz)
    t = t[t <= t_reached]
    Y = sol(t).T.reshape(t.size, B, 2 * n)
    out = []
    for i, ki in enumerate(k):
        sc = dataclasses.replace(scenario, inertia_kg_m2=ki * R, inertia_ratio=None)
        res = _evaluate(device, sc, RenderingLaw(tree, ki * R), t, Y[:, i, :n], Y[:, i, n:])
        res.stats = {"compute_s": compute_s / B, "nfev": nfev // B, "kernel": "numba, batched",
                     "batch": {"points": B, "nfev": nfev, "compute_s": compute_s}}
        out.append(res)
    return out


def _law(law, q, omega, dq, domega, t, washout, idx=slice(None), kin=None, jac=None):
    """Eq. (7)-(8), (6) batched, with the washout's restoring accelerations added when given; and
    the law's own prediction of the user's torque at the samples ``idx`` (None: no prediction, a
    trial nothing is checked on): ``tau_des + M12
    restoring`` (eq. 5), with the damped law ``M11 Omega_dot + M12 q_ddot + b`` (what it renders).

    The outputs at every sample come from the compiled kernels (``tau_m``'s washout part through
    the kernel's mass matrix, ``kernels._mass_matrix_rows``); the prediction at ``idx`` uses the
    numpy reference's M and velocity terms, so the residual (reference Newton-Euler against the
    prediction) compares the kernel's law with an independent route; ``kin``: the reference's
    kinematics at ``q[idx]`` when the caller has them (one pose computation for its three uses), ``jac``
    the reference's body Jacobians there (``dynamics.jacobians``: one computation for its three uses)."""
    tree = law.tree
    r = law.batch(q, omega, dq, domega)
    if washout is None and law.steering is None:
        return r, None if idx is None else r.tau_des[idx]
    mv = lambda A, v: np.einsum("...ij,...j->...i", A, v)  # noqa: E731
    if washout is not None:
        extra = washout.restoring(q, dq, t)
        M = law.mass_matrix(q)
        r = r._replace(q_ddot=r.q_ddot + extra, tau_m=r.tau_m + mv(M[..., 3:, 3:], extra))
    if idx is None:          # no residual asked for (a washout design's trial): no reference prediction
        return r, None
    kin = dynamics.kinematics(tree, q[idx]) if kin is None else kin
    Mr = dynamics.mass_matrix(tree, q[idx], kin, jac)
    if law.steering is None:
        return r, r.tau_des[idx] + mv(Mr[..., :3, 3:], extra[idx])
    # the damped law leaves part of eq. 7 unrendered: its own prediction is eq. 5 with the
    # reference's M and velocity terms (the residual compares it with Newton-Euler)
    b = dynamics.bias(tree, q[idx], omega[idx], dq[idx], kin, jac)
    return r, mv(Mr[..., :3, :3], domega[idx]) + mv(Mr[..., :3, 3:], r.q_ddot[idx]) + b[..., :3]


def _evaluate(device, scenario, law, t, q, dq, washout=None, reference_samples=REFERENCE_SAMPLES) -> SimResult:
    """Everything the CSV holds, at the sample times, plus the residuals (batched).

    ``reference_samples`` (None: every sample) evaluates the numpy reference's Newton-Euler (the
    rendering and motor-torque residuals' independent route) at that many evenly spaced samples
    when the run has more, and the user's torque ``tau_a`` and the energy balance then come from
    the compiled Newton-Euler recursion (``FastRenderer.inverse_dynamics_batch``: its own route,
    not the law's composite mass matrix) at every sample; ``stats['reference_samples']`` says so."""
    omega, domega = scenario.motion(t)
    unchecked = reference_samples == 0     # no proofs (a sweep's point: the CSV holds none), the outputs alone
    spot = unchecked or (reference_samples is not None and t.size > max(int(reference_samples), 2))
    idx = (slice(0, 1) if unchecked else
           np.unique(np.linspace(0, t.size - 1, max(int(reference_samples), 2)).round().astype(int))
           if spot else slice(None))
    kin = None if unchecked else dynamics.kinematics(law.tree, q[idx])   # the reference's poses, once
    jac = None if unchecked else dynamics.jacobians(law.tree, kin)      # and its Jacobians (M, bias, Newton-Euler)
    r, tau_law = _law(law, q, omega, dq, domega, t, washout, None if unchecked else idx, kin, jac)
    if unchecked and washout is None and law.steering is None:
        # exact eq. 8, nothing checked: the user's torque is eq. 7 itself (the point's checked
        # neighbour proves the law to rounding), so the Newton-Euler pass (~1 ms a 2500-sample point,
        # 5 % of a sweep) is not paid for a column no sweep output reads
        tau, ref = np.hstack([r.tau_des, r.tau_m]), None
    elif spot:
        tau = law.fast.inverse_dynamics_batch(q, omega, dq, domega, r.q_ddot)
        ref = None if unchecked else law.inverse_dynamics(q[idx], omega[idx], dq[idx], domega[idx], r.q_ddot[idx], kin,
                                                          jac)
    else:
        tau = ref = law.inverse_dynamics(q, omega, dq, domega, r.q_ddot, kin, jac)
    ref_tau_m = r.tau_m[idx]
    res = SimResult(device, scenario, law.inertia_a, t, omega, domega, q, dq, r.q_ddot, r.tau_m, tau[:, :3],
                    r.tau_des, r.measure, washout=None if washout is None else washout.describe())
    if spot:
        res.stats["reference_samples"] = 0 if unchecked else int(idx.size)
    scale = np.abs(r.tau_des).max(initial=0.0)
    if washout is not None or law.steering is not None:
        dev = np.abs(tau[:, :3] - r.tau_des).max(initial=0.0)
        res.residuals["torque_deviation"] = float(dev / scale) if scale > 0 else float(dev)
    if washout is not None:
        res.residuals["washout_torque_deviation"] = res.residuals["torque_deviation"]
    if unchecked:
        return res
    err = np.abs(ref[:, :3] - tau_law).max(initial=0.0)
    res.residuals["rendering"] = float(err / scale) if scale > 0 else float(err)
    res.residuals["motor_torque"] = float(np.abs(ref[:, 3:] - ref_tau_m).max(initial=0.0)
                                          / max(np.abs(ref_tau_m).max(initial=0.0), 1e-300))
    if t.size >= 3:
        T = law.kinetic_energy(q, omega, dq)
        power = np.einsum("ti,ti->t", tau[:, :3], omega) + np.einsum("ti,ti->t", r.tau_m, dq)
        work = cumulative_simpson(power, x=t, initial=0.0)
        flow = cumulative_simpson(np.abs(power), x=t, initial=0.0)[-1]
        gap = np.abs(T - T[0] - work).max()
        res.residuals["energy"] = float(gap / flow) if flow > 0 else float(gap)
    return res


def _describe_stop(result, stop, tree):
    result.status = stop.status
    q = np.asarray(stop.y)[:tree.n_motors]
    where = ", ".join(f"{m} = {np.degrees(v):.2f} deg" for m, v in zip(tree.motors, q))
    result.failure = {"t_s": float(stop.t), "q_deg": dict(zip(tree.motors, np.degrees(q).tolist()))}
    if stop.status == "singular":
        result.failure["measure"] = float(stop.measure)
        when = "the initial configuration is singular" if stop.t == 0 else f"stopped at t = {stop.t:.4f} s"
        result.message = (f"{when}: near a singular configuration ({where}); "
                          "M12 conditioning sigma_min/sigma_max = "
                          f"{format_below(stop.measure, result.scenario.singularity_threshold)}. "
                          "The rendering law (eq. 8) cannot "
                          "produce torque about every axis there (the DGG's gimbal lock is theta = "
                          "+-90 deg); try a faster wheel speed, a smaller inertia change or other initial angles.")
    elif stop.status == "non_finite":
        result.message = f"stopped at t = {stop.t:.4f} s: non-finite motor accelerations ({where})"
    elif stop.status == "stopped":
        result.message = f"given up at t = {stop.t:.4f} s: {stop}"
    else:
        result.message = f"stopped at t = {stop.t:.4f} s: {stop}"


def replay_check(device, scenario, law, sol, t_end, washout=None):
    """Apply the computed torques to the full forward dynamics and recover the frame motion.

    One state at a time (the integrator's right-hand side): the torques by the rendering law at the
    integrated motor state (``law.fast.render_one``; with a washout, eq. 5-6 at the washout-modified
    accelerations by ``law.fast.inverse_dynamics_one``), then ``M Theta_ddot = tau - bias`` by the
    compiled :class:`~igen_cli.model.fast.FastDynamics`: ~0.5 s for the paper's DGG scenario
    (~15000 evaluations)."""
    tree = device.tree
    n = tree.n_motors
    motion = scenario.motion
    fast = law.fast
    fd = FastDynamics(tree).warmup()

    def torques(t):
        """``(tau_a, tau_m)`` the law computes at time ``t`` of the rendering run's solution."""
        y = sol(t)
        q, qd = y[:n], y[n:]
        w, dw = motion(t)
        qdd, tau_m, tau_des, _ = fast.render_one(q, w, qd, dw)
        if washout is None and law.steering is None:
            return tau_des, tau_m
        # eq. (5)-(6) at the washout-modified (or damped) accelerations: tau_a = tau_des + M12 restoring,
        # tau_m + M22 restoring (as _law, without forming M)
        if washout is not None:
            qdd = qdd + np.asarray(washout.restoring(q, qd, t), float)
        tau = fast.inverse_dynamics_one(q, w, qd, dw, qdd)
        return tau[:3], tau[3:]

    def rhs(t, x):
        w, q, qd = x[:3], x[3:3 + n], x[3 + n:]
        tau_a, tau_m = torques(t)
        dw, qdd = fd.forward_one(q, w, qd, tau_a, tau_m)
        return np.concatenate([dw, qd, qdd])

    w0, _ = motion(0.0)
    x0 = np.concatenate([w0, sol(0.0)])
    start = time.perf_counter()
    rsol, t_reached, stop, nfev = integrate(rhs, x0, t_end, scenario.method, scenario.rtol, scenario.atol)
    out = {"t_reached_s": float(t_reached), "status": "ok" if stop is None else stop.status,
           "compute_s": time.perf_counter() - start, "nfev": nfev, "omega_error": None, "q_error_rad": None}
    if rsol is None:   # stopped on its first step: nothing to compare
        return out
    t = np.arange(0.0, t_reached + 1e-12, 1.0 / scenario.rate_hz)
    t = t[t <= t_reached]
    x = rsol(t).T
    w_ref, _ = motion(t)
    y_ref = sol(t).T
    err = float(np.abs(x[:, :3] - w_ref).max())
    scale = float(np.abs(w_ref).max())
    out["omega_error"] = err / scale if scale > 0 else err   # relative; absolute (rad/s) for a frame at rest
    out["q_error_rad"] = float(np.abs(x[:, 3:3 + n] - y_ref[:, :n]).max())
    return out
