"""The bench's controller: the loop's update step composed from the control pieces -- gyro bias
calibration and Omega / Omega_dot estimation (:mod:`igen_cli.control.estimator`), the rendering law
integrated into motor references, the washout (:mod:`igen_cli.control.washout`), the PIDs
(:mod:`igen_cli.control.pid`), limits (paper, section IV-C; issue 6).

Per tick (``BenchController.update``):

1. **Bias** (start-up, device at rest): the gyro is averaged over ``calibration_s`` and the mean is
   the bias subtracted from then on (the MPU6050's zero-rate offset is up to +-20 deg/s, far more
   than the motions' noise floor).
2. **Omega, Omega_dot**: an :class:`~igen_cli.control.estimator.OmegaEstimator`, today the
   second-order state-variable filter :class:`~igen_cli.control.estimator.RateFilter` (cut-off
   ``omega_filter_hz``; unset, chosen per run by :func:`~igen_cli.control.rate_loop.choose_cutoff`; 4.0 ms delay at 50 Hz and 1 kHz).
3. **Rendering law**: ``q_ddot_ref`` by eq. (8) at the *reference* state (smooth, not the encoder
   readings) plus the washout's restoring acceleration if the device's ``tuning:`` section has one
   (:func:`igen_cli.control.washout.restoring_term`, evaluated at ``t - t_render``; an order-2
   wheel's angle reference starts at the wheel's angle when rendering starts), advanced over the
   tick by RK4 into ``q_dot_ref``, ``q_ref`` (:func:`igen_cli.control.reference.advance_reference`:
   the semi-implicit Euler step used before amplified the spinning device's nutation mode until the
   gimbals ran away within seconds; see that module).
4. **PID** per motor on ``q_ref - q_hat``, ``q_hat`` the encoder observer's position of a flywheel
   (:mod:`igen_cli.control.joint_observer`: its encoder's quantization through the derivative term
   was most of the torque the hand felt above 20 Hz), the encoder reading for a gimbal: igen tune's PID, :func:`igen_cli.control.pid.pid_step` (backward
   Euler, filtered derivative, output clamped with conditional-integration anti-windup), plus the
   feed-forward ``tau_m`` of eq. (6) and the drive train's reflected inertia times ``q_ddot_ref``.
   Gains: the ``tuning:`` section's ``motors.NAME.controller`` (from ``igen tune``; validated when the
   controller is built, errors located in the file; A/rad gains times the torque per amp, output
   limit likewise, capped at the peak torque), else the documented default:
   ``kp = J w^2, kd = 2 zeta J w, ki = kp w / 5``, ``w = 2 pi 10 Hz``, ``zeta = 0.7``, derivative
   filter ``Tf = 1 / (2 pi 100 Hz)``, output limit the peak torque, with ``J`` the joint's own
   inertia at home plus its reflected inertia.
5. **Limits**, before anything is written: ``q_ref`` and the encoder position within
   ``Actuator.range_rad`` of the home angle (the gimbal's angle at start-up: range is travel from
   home, as in ``igen sweep``), ``q_dot_ref`` and the measured speed inside ``max_speed_rad_s``, the
   rendering law away from its singularity -> :class:`LimitHit`. The torque is clipped at the drive's
   current limit (``peak_torque_Nm``), as the drive would, and the clipped ticks are counted.

Cost: the filter is one compiled call per tick (:func:`~igen_cli.control.estimator.svf_step`), the
reference step another (four stages of the compiled rendering law), steps 4-5 a third
(:func:`_feedback`, calling the PID's :func:`~igen_cli.control.pid.pid_step`), the eq. (5) model
torque a fourth (``inverse_dynamics_one``); the same arithmetic on numpy 3-vectors cost several
times more (each numpy call on a tiny array is ~1 us). The limits' messages are built in Python,
only when one is hit (:meth:`BenchController._check_limits`).

``BenchController.update`` is the Python *reference* of a tick. Its one compiled definition is
:func:`igen_cli.bench.ctrlstep.controller_step` (the same kernels, in the same order, as one
call without NRT): the real-time loop runs it through :class:`~igen_cli.bench.ctrlstep.CompiledStep`
(~10 us a tick instead of ~75), and the compiled virtual-clock loop
(:func:`igen_cli.bench.fastloop._run_block`) calls it for the controller's part of every tick. Two
copies of the tick, then: this reference and ``controller_step``; ``tests/test_ctrlstep.py`` and
``tests/test_fastloop.py`` compare them, and the loops, column for column, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.jitcache import njit
from .spinup import spinup_seconds
from ..control import joint_observer, model_observer, nutation, torque_loop
from ..control.estimator import FILTER_DAMPING, GyroBias, RateFilter, estimate_lag_s, omega_lead_s  # noqa: F401 (re-exported)
from ..control.joint_observer import observe, predict_input
from ..control.pid import Pid, pid_step
from ..control.rate_loop import choose_cutoff
from ..config.tuning import loops_at_wheel_speed, validate_tuning
from ..control.reference import advance_reference
from ..model.compiled.entries import tree_kernels, which
from ..control import orbit_hold
from ..control.orbit_hold import orbit_hold_step
from ..control.steering import Steering
from ..control.model_observer import MO_ON, observer_step
from ..control.torque_loop import TL_TARE, TL_U, torque_loop_step
from ..control.washout import Washout
from ..config.units import rad_s_to_rpm
from ..errors import IgenError, SingularityError
from ..model.dynamics import mass_matrix
from ..model.fast import FastRenderer
from ..model.rendering import DEFAULT_SINGULARITY_THRESHOLD, check_measure
from ..sim.motion import AxisSine, sine_terms
from .interfaces import LimitHit, MotorCommand

DEFAULT_BANDWIDTH_HZ = 10.0
DEFAULT_DAMPING = 0.7
DEFAULT_DERIVATIVE_FILTER_HZ = 100.0
DEFAULT_MAX_SPEED_RAD_S = 1000.0
"""Speed limit of a motor without a ``motors:`` entry (about 9500 rpm): the bench still stops a runaway."""

_JIT = dict(cache=True, error_model="numpy", nogil=True)


@njit(**_JIT)
def _feedback(ref, ddq, tau_ff, pos, vel, obs, obs_gain, limits, pid_params, pid_state, dt, first, out):
    """Steps 4 and 5 of the module docstring for one tick, on the references ``ref (2, n)`` = q_ref,
    q_dot_ref already advanced (:func:`~igen_cli.control.reference.advance_reference`) and their
    acceleration ``ddq``. The PIDs see the encoder observer's positions
    (:mod:`igen_cli.control.joint_observer`, state ``obs``, gains ``obs_gain``; the limits are checked on
    the readings ``pos``, ``vel``). ``limits (5, n)`` = reflected inertia, angle range
    (travel from home), speed limit, peak torque, home angle. Returns ``(code, saturated)``: code 0 ok,
    1 a limit is exceeded or a value is NaN (the caller names it), 2 a non-finite reference or torque. ``out[0]`` gets the feed-forward ``tau_ff + refl ddq``,
    ``out[1]`` the torque to write (feed-forward + PID, clipped at the peak); ``out (5, n)``: rows 2-4
    are scratch. Nothing is allocated: the compiled bench's block (compiled without NRT) calls this,
    and numba compiles a callee it has not cached in its caller's mode."""
    n = ddq.shape[0]
    q_ref, qd_ref = ref[0], ref[1]
    refl, rng, max_speed, peak, home = limits[0], limits[1], limits[2], limits[3], limits[4]
    for k in range(n):
        if not (abs(q_ref[k] - home[k]) <= rng[k] and abs(pos[k] - home[k]) <= rng[k]
                and abs(qd_ref[k]) <= max_speed[k] and abs(vel[k]) <= max_speed[k]):
            return 1, False
    ff, tau = out[0], out[1]
    seen, seen_vel = out[2], out[3]
    observe(obs, obs_gain, pos, vel, dt, first, seen, seen_vel)
    e = out[4]
    for k in range(n):
        ff[k] = tau_ff[k] + refl[k] * ddq[k]
        e[k] = q_ref[k] - seen[k]
    pid_step(e, pid_params, pid_state, dt, first, tau)
    total = 0.0
    for k in range(n):
        tau[k] += ff[k]                     # tau = feed-forward + PID
        total += tau[k]
    for k in range(n):
        total += q_ref[k]
    if not np.isfinite(total):
        return 2, False
    saturated = False
    for k in range(n):
        c = min(max(tau[k], -peak[k]), peak[k])
        saturated |= c != tau[k]
        tau[k] = c
    predict_input(obs, ddq, ff, tau)
    return 0, saturated


@njit(**_JIT)
def spinup_reference(t, t_cal, t_spin, phase, wheel, wheel_target, q_home, ref, dt, qdd):
    """References before rendering (phases 0 and 1), in place on ``ref (2, n)``: the gimbals held
    at home, the wheels ramped smoothly to ``wheel_target`` during the spin-up,
    ``q_dot = target (1 - cos(pi s)) / 2``, ``s = (t - t_cal) / t_spin`` (0 during the calibration);
    the wheel angle advances by ``q_dot dt``. ``qdd`` gets the ramp's acceleration. One kernel for
    the Python controller and the compiled loop (:mod:`igen_cli.bench.fastloop`)."""
    T = max(t_spin, 1e-9)
    s = 0.0 if phase == 0 else (t - t_cal) / T
    ramp = 0.5 * (1 - math.cos(math.pi * s))
    dramp = 0.5 * math.pi * math.sin(math.pi * s) / T if phase == 1 else 0.0
    for k in range(ref.shape[1]):
        qd = wheel_target[k] * ramp
        qdd[k] = wheel_target[k] * dramp
        if wheel[k]:
            ref[0, k] = ref[0, k] + qd * dt
            ref[1, k] = qd
        else:
            ref[0, k] = q_home[k]
            ref[1, k] = 0.0


@njit(**_JIT)
def trajectory_reference(qg, qdg, qddg, gimbals, wheel_target, ref, dt, qdd):
    """References of the ``trajectory`` mode while rendering (phase 2), in place on ``ref``: the
    gimbals ``gimbals`` take ``(qg, qdg, qddg)``, the wheels hold ``wheel_target`` (angle advanced
    by ``target dt``); ``qdd`` the accelerations (zero for the wheels)."""
    for k in range(ref.shape[1]):
        ref[0, k] = ref[0, k] + wheel_target[k] * dt
        ref[1, k] = wheel_target[k]
        qdd[k] = 0.0
    for j in range(gimbals.shape[0]):
        k = gimbals[j]
        ref[0, k] = qg[j]
        ref[1, k] = qdg[j]
        qdd[k] = qddg[j]


def _tuning_gains(controller, name, actuator, dt, error=None):
    """``(kp, ki, kd, Tf, limit)`` of motor ``name`` in N m per rad (the bench commands torque) from its
    validated ``tuning.motors.NAME.controller`` entry (:data:`~igen_cli.config.tuning.CONTROLLER_SCHEMA`,
    as ``igen tune --write`` writes it), or None without one. ``igen tune`` designs current-drive
    loops (``output_unit: A``): kp, ki, kd and ``output_limit`` are scaled by the drive train's torque
    per amp (``torque_per_output_Nm``, else Kt x ratio x efficiency of the catalogue motor); a
    voltage-drive loop (``V``) has no torque equivalent and is refused, and so is a loop designed at
    another sample time, since its margins hold only at the rate it was designed for.
    ``error(key, reason)`` makes the exception (located in the device file); default an IgenError."""
    if controller is None:
        return None
    if error is None:
        def error(key, reason):
            return IgenError(f"tuning.motors.{name}.controller.{key}: {reason}")
    unit = controller["output_unit"]
    if unit != "A":
        raise error("output_unit", f"the bench commands torque; gains in {unit!r} cannot be used "
                                   "(re-run igen tune --drive current)")
    scale = controller.get("torque_per_output_Nm")
    if scale is None:
        if actuator is None:
            raise error("output_unit", f"gains in A/rad but the device declares no motor for {name!r} "
                                       "(motors: section) to convert them to torque")
        scale = actuator.motor["torque_constant_Nm_per_A"] * actuator.ratio * actuator.efficiency
    ts = controller["sample_time_s"]
    if abs(ts - dt) > 1e-3 * dt:
        raise error("sample_time_s", f"designed for a {1 / ts:g} Hz loop, the bench runs at {1 / dt:g} Hz; "
                                     "re-run igen tune for this loop rate")
    return (controller["kp"] * scale, controller["ki"] * scale, controller["kd"] * scale,
            controller["derivative_filter_s"], controller["output_limit"] * scale)


class BenchController:
    """The update step of the loop for one device, rendered inertia and experiment.

    ``mode`` is ``"render"`` (eq. 8 drives the motors) or ``"trajectory"`` (the video's model check:
    gimbals follow ``trajectory(t) -> (q, q_dot, q_ddot)`` of the gimbal motors, wheels hold speed).
    ``wheel_speed_rad_s`` is the target flywheel speed reached during the spin-up phase.
    """

    def __init__(self, device, inertia_a, config, *, wheel_speed_rad_s=0.0, mode="render",
                 trajectory=None, singularity_threshold=None, motion=None, duration_s=None):
        self.device, self.tree, self.cfg = device, device.tree, config
        tree = self.tree
        n = self.n = tree.n_motors
        self._t_last = None
        self.dt = 1.0 / config["loop_rate_hz"]
        self.mode, self.trajectory = mode, trajectory
        thr = DEFAULT_SINGULARITY_THRESHOLD if singularity_threshold is None else singularity_threshold
        # tuning.steering: the singularity-robust inverse near gimbal lock (igen_cli.control.steering);
        # the law then stays finite at a singular configuration, and the verdict judges what it renders
        self.steering = Steering.from_device(device)
        st = self.steering if self.steering is not None and self.steering.active else None
        self.renderer = FastRenderer(tree, inertia_a, threshold=None if st else thr,
                                     **(st.renderer_args() if st else {})).warmup()
        r = self.renderer
        self.tree_kernels = tree_kernels(r._ti, r._tf, n)
        """The renderer tree's ``[forward, inverse, law]`` as address pairs, the kernels
        generated for its structure where there are (:mod:`igen_cli.model.compiled.entries`): both
        bench loops' ticks and this reference run the same kernels."""
        self.inertia_a = np.asarray(inertia_a, float)
        self.wheel = np.array([m in tree.wheels for m in tree.motors])
        self.gimbals = np.array([k for k, m in enumerate(tree.motors) if m not in tree.wheels], dtype=np.int64)
        self.wheel_target = np.where(self.wheel, wheel_speed_rad_s, 0.0)
        acts = [device.actuators.get(m) for m in tree.motors]
        self.range = np.array([a.range_rad if a and a.range_rad else np.inf for a in acts])
        self.range[self.wheel] = np.inf
        self.max_speed = np.array([a.max_speed_rad_s if a else DEFAULT_MAX_SPEED_RAD_S for a in acts])
        self.peak = np.array([a.peak_torque_Nm if a else np.inf for a in acts])
        self.refl = np.array([a.reflected_inertia_kg_m2 if a else 0.0 for a in acts])
        J = np.diag(mass_matrix(tree, np.zeros(n)))[3:] + self.refl
        # the tuning: section, validated once here (errors located in the file: a bench must not run
        # with a misspelt gain or without the washout it was given)
        tuning = validate_tuning(device)
        entries, self.tuning_rpm = (loops_at_wheel_speed(tuning, rad_s_to_rpm(wheel_speed_rad_s)) if tuning
                                    else ({}, None))
        doc = getattr(device, "doc", None)
        gains, self.gain_source = [], {}
        w = 2 * np.pi * DEFAULT_BANDWIDTH_HZ
        for k, m in enumerate(tree.motors):
            where = ("tuning", "motors", m)
            if tuning and self.tuning_rpm in tuning["schedule_keys"] and m in tuning["schedule"][self.tuning_rpm]:
                where = ("tuning", "schedule", tuning["schedule_keys"][self.tuning_rpm], m)
            located = None if doc is None else (
                lambda key, reason, where=where: doc.error(where + ("controller", key), reason))
            g = _tuning_gains((entries.get(m) or {}).get("controller"), m, acts[k], self.dt, located)
            self.gain_source[m] = ("default" if not g else "tuning" if self.tuning_rpm is None
                                   else f"tuning ({self.tuning_rpm:g} rpm design)")
            if g is not None:
                g = g[:4] + (min(g[4], self.peak[k]),)
            gains.append(g or (J[k] * w * w, J[k] * w ** 3 / 5, 2 * DEFAULT_DAMPING * J[k] * w,
                               1.0 / (2 * np.pi * DEFAULT_DERIVATIVE_FILTER_HZ), self.peak[k]))
        kp, ki, kd, tf, lim = np.array(gains).T
        self.gains = {m: dict(kp=kp[k], ki=ki[k], kd=kd[k], tf_s=tf[k], output_limit_Nm=lim[k])
                      for k, m in enumerate(tree.motors)}
        self.pid = Pid(kp, ki, kd, tf, self.dt, lim)
        self._limits = np.array([self.refl, self.range, self.max_speed, self.peak, np.zeros(n)])
        obs_cfg = config["encoder_observer"]
        observed = joint_observer.observed_motors(tree, obs_cfg["motors"])
        self.observer = joint_observer.state(observed, joint_observer.free_inverse_inertia(
            mass_matrix(tree, np.zeros(n)), self.refl))
        self.washout = Washout.from_entries(entries, tree) if tuning else None
        if self.washout is not None and not self.washout.active:
            self.washout = None
        if self.washout is not None:       # the wheels return to this run's speed, not the design speed
            self.washout = self.washout.at_wheel_speeds(self.wheel_target)
        self.washout_note = ("washout from the tuning section" if self.washout is not None else
                             "no washout in the tuning section" if tuning else "no tuning section: no washout")
        self._wash = self.washout.gains if self.washout is not None else np.zeros((5, n))
        # an order-2 wheel's angle reference starts at the wheel's angle when rendering starts (it
        # turned during the spin-up): q0 is set then (update)
        self._wheel_anchor = self.wheel & (self._wash[0] != 0)
        self._anchored = False
        self._law = np.empty(2 * n + 4)      # advance_reference's output, reused every tick
        self.nutation = nutation.for_bench(self.renderer, wheel_speed_rad_s, config)   # the references' damper
        self._nut = self.nutation.fresh()    # its parameters and high-pass state, advanced with ref
        # the rate filter's cut-off: bench.omega_filter_hz, else chosen for this run's wheel speed,
        # inertia and loops from the linearised loop through the gyro (igen_cli.control.rate_loop)
        # and the Omega lead: bench.omega_lead_ms, none without wheel momentum (it would only slide
        # the gimbals' orbit: omega_lead_s), else designed on the same model (rate_loop.design_lead)
        # (a cut-off set in bench.omega_filter_hz is the one choice: its margin is reported the same way)
        cutoff, choice = choose_cutoff(device, inertia_a, config, self.wheel_target, self.pid.params)
        self.omega_lead_s, self.lead_design = choice.pop("lead_s"), choice.pop("lead")
        # the encoder observer's cut-off: bench.encoder_observer.cutoff_hz, else designed for this
        # run's loops, wheel speed, motion, rate filter and lead (which were chosen with the
        # observer at its nominal cut-off); the estimator's and the torque loop's designs see it
        motion_or_paper = AxisSine() if motion is None else motion
        obs_cut, self.observer_choice = joint_observer.cutoff_for_run(
            device, inertia_a, {**config, "omega_filter_hz": cutoff}, self.wheel_target, self.pid.params,
            self.observer[3] != 0, motion_or_paper, 30.0 if duration_s is None else duration_s,
            mode == "render", self.omega_lead_s)
        config = {**config, "encoder_observer": {**config["encoder_observer"], "cutoff_hz": obs_cut}}
        self.observer_gain = joint_observer.gains(obs_cut, self.dt)
        # the model observer (bench.estimator, igen_cli.control.model_observer): where it is on, its
        # estimate is current, and the law takes no lead
        # (designed for the run's ``motion``; the paper's eq. 9 motion where none is given)
        self._mo, self.estimator_note, self.observer_design = model_observer.for_run(
            device, inertia_a, {**config, "omega_filter_hz": cutoff}, self.wheel_target, self.pid.params,
            self.omega_lead_s, motion_or_paper, 30.0 if duration_s is None else duration_s, mode)
        self.model_observer_on = bool(self._mo[MO_ON])
        if self.model_observer_on and config.get("omega_lead_ms") is None:
            self.omega_lead_s, self.lead_design = 0.0, {"lead": "none: the model observer's estimate is current"}
        self._om, self._dom = np.zeros(3), np.zeros(3)
        self.rate_filter_choice = choice
        config = {**config, "omega_filter_hz": cutoff}
        self.cfg = config
        self.filter = RateFilter(config["omega_filter_hz"], self.dt)
        # the F/T torque loop (bench.torque_loop, default auto): designed on the same linearised loop,
        # with this run's cut-off and lead (igen_cli.control.torque_loop.for_run)
        self.torque_loop, self.torque_loop_note = (torque_loop.for_run(
            device, inertia_a, config, self.wheel_target, self.pid.params, self.omega_lead_s, self.nutation,
            self._mo if self.model_observer_on else None)
            if mode == "render" else (None, "off (not rendering)"))
        d = self.torque_loop
        self._tl = (torque_loop.fresh() if d is None else
                    torque_loop.fresh(d.ki_per_s, d.limit_Nm, d.delay_ticks, d.crossover_hz, self.dt))
        # the orbit hold (bench.orbit_hold, igen_cli.control.orbit_hold): without wheel momentum, the
        # gimbals held on the configuration of the frame's attitude against the walk of an enclosed area
        periodic = not config.get("hardware") and (motion is None or sine_terms(motion) is not None)
        self._oh, self.orbit_hold_note = (orbit_hold.for_run(config.get("orbit_hold"), self.wheel_target,
                                                             self.gimbals, n, self.dt, periodic)
                                          if mode == "render" else (orbit_hold.fresh(n), {"on": False,
                                                                    "reason": "off (not rendering)"}))
        self.t_cal = float(config["calibration_s"])
        self.t_spin, _ = spinup_seconds(device, wheel_speed_rad_s, config.get("spinup_s"))   # None: automatic
        self.t_render = self.t_cal + self.t_spin
        self._bias = GyroBias()
        self.bias = self._bias.bias
        self.gyro = np.zeros(3)
        self.seq = -1
        self.tau_ft = np.zeros(3)
        self.force_ft = np.zeros(3)
        self.q_ref = self.qd_ref = self.q_home = self.ref = None
        self.saturated_ticks = 0
        self.columns, self.units = self._columns()
        self._warmup()

    def orbit_hold_summary(self):
        """``bench.orbit_hold`` of the run's summary: the design, and per held gimbal the last error
        against the attitude's configuration and the last correction."""
        out = dict(self.orbit_hold_note)
        if out.get("on"):
            oh, names = self._oh, self.tree.motors
            b, n = orbit_hold.OH_BASE, self.n
            out["gimbals"] = {names[k]: {"last_error_deg": float(np.degrees(oh[b + 3 * n + k])),
                                         "last_correction_deg_s": float(np.degrees(oh[b + 2 * n + k]))}
                              for k in range(n) if oh[b + k] != 0.0}
        return out

    @property
    def torque_correction(self):
        """The F/T torque loop's correction ``u`` (N m, frame axes) the next tick's law asks for."""
        return self._tl[TL_U:TL_U + 3]

    @property
    def ft_tare(self):
        """The F/T reading at rest the torque loop subtracts (N m; the calibration's mean)."""
        return self._tl[torque_loop.TL_TARE:torque_loop.TL_TARE + 3]

    def __getstate__(self):
        """Pickled (or copied to another process) without :attr:`tree_kernels`: kernel addresses are
        this process's; the copy resolves its own."""
        state = dict(self.__dict__)
        state.pop("tree_kernels", None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        r = self.renderer
        self.tree_kernels = tree_kernels(r._ti, r._tf, self.n)

    def _warmup(self):
        """Load the compiled kernels now (numba loads each from its cache on its first call, tens of
        ms: not in the loop's first ticks); on scratch copies, the state is untouched."""
        n, z = self.n, np.zeros(self.n)
        self.filter.warmup()
        _feedback(np.zeros((2, n)), z.copy(), z, z, z, self.observer.copy(), self.observer_gain, self._limits,
                  self.pid.params, self.pid.state.copy(), self.dt, True, np.zeros((5, n)))
        spinup_reference(0.0, 1.0, 1.0, 1, self.wheel, z, z, np.zeros((2, n)), self.dt, np.zeros(n))
        trajectory_reference(np.zeros(self.gimbals.size), np.zeros(self.gimbals.size), np.zeros(self.gimbals.size),
                             self.gimbals, z, np.zeros((2, n)), self.dt, np.zeros(n))
        r = self.renderer
        tk = self.tree_kernels
        advance_reference(r._ti, r._tf, np.zeros((2, n)), np.zeros(3), np.zeros(3), self._wash, 0.0, self.dt,
                          np.zeros_like(r._buf), np.empty(2 * n + 4), self.omega_lead_s, self._nut.copy(),
                          self._tl[TL_U:TL_U + 3].copy(), law=tk[4:6])   # the tick's signature
        torque_loop_step(self._tl.copy(), 2, True, np.zeros(3), np.zeros(3))
        orbit_hold_step(self._oh.copy(), r._ti, r._tf, tk[4:6], np.zeros_like(r._buf), np.zeros((2, n)), np.zeros(3),
                        np.zeros(3), self.dt)
        observer_step(self._mo.copy(), r._ti, r._tf, tk[0:2], self.refl, np.zeros_like(r._buf), 1, np.zeros(3),
                      z, z, z, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))

    # ---------------------------------------------------------------- log layout
    def _columns(self):
        n = self.n
        xyz = "xyz"
        cols = [("t", "s"), ("phase", "0 calib 1 spin-up 2 run"), ("imu_seq", "1")]
        cols += [(f"gyro_{a}", "rad/s") for a in xyz] + [(f"w{a}", "rad/s") for a in xyz]
        cols += [(f"dw{a}", "rad/s^2") for a in xyz]
        for name, unit in (("q", "rad"), ("dq", "rad/s"), ("i", "A"), ("q_ref", "rad"), ("dq_ref", "rad/s"),
                           ("ddq_ref", "rad/s^2"), ("tau_ff", "N m"), ("tau_cmd", "N m")):
            cols += [(f"{name}{k}", unit) for k in range(1, n + 1)]
        cols += [(f"tau_des_{a}", "N m") for a in xyz] + [(f"tau_model_{a}", "N m") for a in xyz]
        cols += [(f"tau_ft_{a}", "N m") for a in xyz] + [(f"f_ft_{a}", "N") for a in xyz]
        cols += [("measure", "1")] + [(f"tau_loop_{a}", "N m") for a in xyz]
        return [c for c, _ in cols], dict(cols)

    # ---------------------------------------------------------------- lifecycle
    def start(self, state):
        self.q_home = np.array(state.position_rad, dtype=float)
        self._limits[4] = np.where(self.wheel, 0.0, self.q_home)    # gimbal range: travel from home
        self.ref = np.zeros((2, self.n))    # [q_ref, q_dot_ref], updated in place
        self.ref[0] = state.position_rad
        self.q_ref, self.qd_ref = self.ref   # views

    def phase(self, t):
        return 0 if t < self.t_cal else 1 if t < self.t_render else 2

    def update(self, t, imu, state, ft):
        """One tick: ``(MotorCommand, log row)``; raises :class:`LimitHit`.

        The references advance by the bench time since the last tick, a whole number of periods:
        after skipped deadlines (an overrun) they stay in step with the device instead of lagging."""
        n = self.n
        periods = 1 if self._t_last is None else max(1, int(round((t - self._t_last) / self.dt)))
        self._t_last = t
        dt = periods * self.dt
        if imu is not None:
            self.gyro, self.seq = imu.gyro_rad_s, imu.seq
        if ft is not None:
            self.tau_ft, self.force_ft = ft.torque_Nm, ft.force_N
        phase = self.phase(t)
        if phase == 0:
            if imu is not None:
                self.bias = self._bias.add(self.gyro)
            self.filter.reset(self.gyro - self.bias)
            om, dom = self.filter.omega, self.filter.omega_dot
        else:
            om, dom = self.filter.update(self.gyro - self.bias)
        pos = np.ascontiguousarray(state.position_rad, dtype=float)
        vel = np.ascontiguousarray(state.velocity_rad_s, dtype=float)
        if self.model_observer_on:
            r = self.renderer
            observer_step(self._mo, r._ti, r._tf, self.tree_kernels[0:2], self.refl, r._buf, phase,
                          np.ascontiguousarray(self.gyro - self.bias, dtype=float), pos, vel,
                          np.ascontiguousarray(state.current_A, dtype=float), self.tau_ft,
                          self._tl[TL_TARE:TL_TARE + 3], self._om, self._dom)
            om, dom = self._om, self._dom
        measure = np.nan
        tau_des = np.zeros(3)
        integrating = not (phase < 2 or self.mode == "trajectory")   # the rendering law drives q_ref
        if not integrating:
            ddq = np.empty(n)
            if phase < 2:
                # hold the gimbals at home; ramp the wheels smoothly to speed during the spin-up
                spinup_reference(t, self.t_cal, self.t_spin, phase, self.wheel, self.wheel_target, self.q_home,
                                 self.ref, dt, ddq)
            else:
                qg, qdg, qddg = self.trajectory(t - self.t_render)
                trajectory_reference(np.ascontiguousarray(qg, dtype=float), np.ascontiguousarray(qdg, dtype=float),
                                     np.ascontiguousarray(qddg, dtype=float), self.gimbals, self.wheel_target,
                                     self.ref, dt, ddq)
            tau_ff = self._inverse(self.q_ref, om, self.qd_ref, dom, ddq)[3:]
            torque_loop_step(self._tl, min(phase, 1), ft is not None, self.tau_ft, tau_des)   # tare, delay line
        else:
            if not self._anchored:          # first rendering tick: anchor order-2 wheel angle references
                self._wash[2] = np.where(self._wheel_anchor, self.q_ref, self._wash[2])
                self._anchored = True
            r, law = self.renderer, self._law
            advance_reference(r._ti, r._tf, self.ref, om, dom, self._wash, t - self.t_render, dt, r._buf, law,
                              self.omega_lead_s, self._nut, self._tl[TL_U:TL_U + 3], law=self.tree_kernels[4:6])
            orbit_hold_step(self._oh, r._ti, r._tf, self.tree_kernels[4:6], r._buf, self.ref, om, dom, dt)
            ddq, tau_ff, tau_des, measure = law[:n], law[n:2 * n], law[2 * n:2 * n + 3], law[2 * n + 3]
            torque_loop_step(self._tl, 2, ft is not None, self.tau_ft, tau_des)    # u for the next tick
            if r.threshold is not None and not measure >= r.threshold:
                self._raise_singular(measure, pos)
        out = np.empty((5, n))
        pid = self.pid
        code, saturated = _feedback(self.ref, ddq, tau_ff, pos, vel, self.observer, self.observer_gain,
                                    self._limits, pid.params, pid.state, dt, not pid.started, out)
        if code:
            self._raise_feedback(code, t, state)
        pid.started = True
        self.saturated_ticks += saturated
        tau_ff_total, clipped = out[0], out[1]
        tau_model = self._inverse(pos, om, vel, dom, ddq)[:3]
        row = np.concatenate([(t, phase, self.seq), self.gyro, om, dom, pos, vel, state.current_A, self.q_ref,
                              self.qd_ref, ddq, tau_ff_total, clipped, tau_des, tau_model, self.tau_ft,
                              self.force_ft, (measure,), self._tl[TL_U:TL_U + 3]])
        return MotorCommand(position_rad=self.q_ref.copy(), torque_Nm=clipped), row

    def _inverse(self, q, omega, q_dot, domega, q_ddot):
        """Eq. (5)-(6) at one state, ``[tau_a (3), tau_m (n)]``, by the tree's inverse-dynamics kernel
        (:attr:`tree_kernels`: the one the compiled ticks call)."""
        r, out = self.renderer, np.empty((1, self.n + 3))

        def row(x):
            return np.ascontiguousarray(x, dtype=float)[None, :]
        which(self.tree_kernels[2:4])(r._ti, r._tf, row(q), row(omega), row(q_dot), row(domega), row(q_ddot),
                                      r._buf, out)
        return out[0]

    def _raise_singular(self, measure, q):
        """The :class:`LimitHit` of a rendering law below its singularity threshold (``measure``), at
        the motors' measured angles ``q`` (not ``q_ref``: the tick's reference was advanced through
        the singular law, and its angles are then meaningless, 1e31 deg once)."""
        try:
            check_measure(measure, self.renderer.threshold, q)
        except SingularityError as exc:
            raise LimitHit(f"rendering law near its singularity: {exc}") from None
        raise LimitHit(f"rendering law near its singularity: measure {measure:g}")

    def _raise_feedback(self, code, t, state):
        """The :class:`LimitHit` of :func:`_feedback`'s non-zero ``code`` at tick time ``t``."""
        if code == 1:
            self._check_limits(t, state)    # raises LimitHit naming the motor and the limit (not for NaN)
        raise LimitHit(f"non-finite motor reference or torque at t = {t:.3f} s (the rendering diverged)")

    def _check_limits(self, t, state):
        """Name the motor and the limit :func:`_feedback` found exceeded (angles: travel from home)."""
        home = self._limits[4]
        values = (self.q_ref - home, state.position_rad - home, self.qd_ref, state.velocity_rad_s)
        names = self.tree.motors
        for label, value, lim in zip(("reference angle", "encoder angle", "reference speed", "measured speed"),
                                     values, (self.range, self.range, self.max_speed, self.max_speed)):
            over = np.abs(value) > lim
            if np.any(over):
                k = int(np.argmax(over))
                if "angle" in label:
                    raise LimitHit(f"{names[k]}: {label} {np.degrees(value[k] + home[k]):.1f} deg is "
                                   f"{np.degrees(value[k]):+.1f} deg from home ({np.degrees(home[k]):.1f} deg), "
                                   f"outside +-{np.degrees(lim[k]):.1f} deg at t = {t:.3f} s", motor=names[k])
                raise LimitHit(f"{names[k]}: {label} {rad_s_to_rpm(value[k]):.1f} rpm outside "
                               f"+-{rad_s_to_rpm(lim[k]):.1f} rpm at t = {t:.3f} s", motor=names[k])
