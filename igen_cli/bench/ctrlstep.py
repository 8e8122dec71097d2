"""The bench controller's tick as one compiled call (issue 14: the real-time loop's compute).

:meth:`BenchController.update <igen_cli.bench.controller.BenchController.update>` is the reference
definition of a tick (bias, Omega / Omega_dot estimate, reference step by eq. 8 or the spin-up /
trajectory references, PIDs and limits, eq. 5's model torque, the log row). In Python it makes
~15 numpy calls and 4 compiled calls a tick (~75 us on the 2-vCPU VM, ``benchmarks/trace_loop.py``:
each numpy call on a 3-vector costs ~1 us, each compiled call 2-5 us of argument unboxing).
:class:`CompiledStep` runs the same tick as **one** compiled call, :func:`controller_step`, on
arrays bound once (the controller's own state arrays, updated in place) and writes the log row
into one reused row buffer: ~10 us a tick warm (p50 9.4-9.8 us on the virtual clock, the VM at load
9-10; 22 us p50 in real time, where each tick starts with cold caches), of which ~8 us is numba
unboxing the ~50 arguments (0.16 us an array argument, measured).

:func:`controller_step` is the tick's one compiled definition: the compiled virtual-clock loop
(:func:`igen_cli.bench.fastloop._run_block`) calls it too, for the controller's part of each of its
ticks, so the two loops run the same machine code for it (and a change to the tick, e.g. a new
argument of ``advance_reference_into``, is made here once, plus in the Python reference). It calls
the same kernels as the Python tick: ``svf_step``, ``spinup_reference``, ``trajectory_reference``,
``advance_reference_into``, ``_feedback`` (hence ``pid_step`` and the encoder observer), eq. (5)-(6)
by ``_packed_inverse_rows``. What stays in Python, per tick: the scalar bookkeeping (phase, the
periods since the last tick, the sequence number, the bias sample count, the PID's first-call
flag), a trajectory given as a Python callable (the video's sine is evaluated there and handed
over), and the limit and singularity messages (built only when one is hit, by the controller's own
``_raise_feedback`` / ``_raise_singular``). ``tests/test_ctrlstep.py`` runs both steps on the same
inputs and compares every logged column bit for bit; ``tests/test_fastloop.py`` compares the
Python loop (this class, in ``run_session``) with the compiled loop's block, i.e. the bookkeeping
around :func:`controller_step`, which each does its own way (Python here, compiled there).

The row buffer is reused: a ``run_loop`` consumer (the log, ``on_tick``) copies what it keeps, as
it already must for the compiled loop's replayed rows (views of its block). The state lives in the
controller's attributes (``ref``, ``filter.x1``/``x2``, ``gyro``, ``bias``, ``pid.state``, ...):
:class:`CompiledStep` reads them at every call, so the compiled virtual-clock loop's pack / unpack
(which reassigns several of them) and this step can hand the run to each other at any tick.
"""

from __future__ import annotations

import numpy as np

from ..model.jitcache import njit
from ..control.estimator import svf_step
from ..control.reference import advance_reference_into, reference_work_size
from ..control.model_observer import MO_ON, observer_step
from ..control.torque_loop import TL_TARE, TL_U, torque_loop_step
from ..control.orbit_hold import orbit_hold_step
from ..model.compiled.entries import inverse_of
from .controller import _feedback, spinup_reference, trajectory_reference
from .interfaces import MotorCommand

_JIT_NO_NRT = dict(cache=True, error_model="numpy", nogil=True, _nrt=False)

OK, LIMIT, NONFINITE, SINGULAR = 0, 1, 2, 3
""":func:`controller_step`'s codes: ``_feedback``'s 0-2, and the rendering law below its threshold."""


@njit(**_JIT_NO_NRT)
def controller_step(t, dt, phase, has_imu, s_gyro, has_ft, s_tau, s_force, pos, vel, cur,
                    gyro, bias, bsum, bias_n, tau_ft, force_ft, x1, x2, coef,
                    traj, qg, qdg, qddg, t_cal, t_spin, t_render, wheel, wheel_target, q_home, gimbals,
                    r_ti, r_tf, tk, r_buf, law, ref, wash, nut, tl, mo, oh, lead, thr_on, threshold,
                    pid_params, pid_state, pid_first, limits, obs, obs_gain,
                    fb_out, tau2, work, seq, row):
    """One tick of :meth:`BenchController.update` (module docstring), in place on the state arrays.

    ``phase`` (0 calibration, 1 spin-up, 2 rendering), ``dt`` (the periods since the last tick
    times the period) and ``bias_n`` (the bias samples, this one included) come from the caller;
    ``s_gyro`` / ``s_tau``, ``s_force`` are the new IMU / F/T sample when ``has_imu`` / ``has_ft``.
    ``traj``: the trajectory mode, whose gimbal references ``qg, qdg, qddg`` the caller evaluated.
    ``row`` gets the log row (:meth:`BenchController._columns`), ``fb_out[1]`` the torque to write.
    Returns ``(code, saturated, measure)``: code :data:`OK`, ``_feedback``'s :data:`LIMIT` /
    :data:`NONFINITE` (state as ``_feedback`` leaves it), or :data:`SINGULAR` (before the
    feedback). ``work``: scratch of ``12 + n + reference_work_size(n) + r_buf.size`` floats (the last
    ``r_buf.size``: the model observer's tree scratch, see below); ``nut``: the nutation
    damper's parameters and state (:mod:`igen_cli.control.nutation`); ``tl``: the torque loop's
    (:mod:`igen_cli.control.torque_loop`); ``mo``: the model observer's
    (:mod:`igen_cli.control.model_observer`; when on, its estimate replaces the rate filter's).
    Compiled without NRT: nothing allocated.

    ``tk``: the renderer tree's kernels ``[forward, inverse, law]`` as address pairs
    (:func:`igen_cli.model.compiled.entries.tree_kernels`: the ones generated for the tree's
    structure, or the generic ones), for the model observer's forward dynamics, eq. (5)-(6) (the
    feed-forward, eq. 5's model torque) and eq. (8)'s stages (the reference step, the orbit hold).
    The model observer's forward dynamics runs on a scratch of its own (``work``'s last
    ``r_buf.size`` floats; with a shorter ``work``, on ``r_buf``). Eq. (5)'s model torque at the
    end of the tick computes its own kinematics at ``pos`` (it reused the observer's, at the same
    ``pos``, when they were the generic kernels' scratch; a generated forward dynamics keeps its
    kinematics in registers, and a generated inverse dynamics costs less than the generic
    Newton-Euler alone)."""
    n = ref.shape[1]
    ycorr, zeros3 = work[0:3], work[3:6]
    om, dom = work[6:9], work[9:12]             # the estimate the tick uses: the filter's or the observer's
    ddq = work[12:12 + n]
    o = 12 + n + reference_work_size(n)
    ref_work = work[12 + n:o]                   # advance_reference_into's reference_work_size(n)
    nbuf = r_buf.shape[0]
    own = work.shape[0] >= o + nbuf             # room for the observer's own tree scratch
    obs_buf = work[o:o + nbuf] if own else r_buf
    for a in range(3):
        zeros3[a] = 0.0
    if has_imu:
        for a in range(3):
            gyro[a] = s_gyro[a]
    if has_ft:
        for a in range(3):
            tau_ft[a] = s_tau[a]
            force_ft[a] = s_force[a]
    if phase == 0:                              # GyroBias.add, then RateFilter.reset
        if has_imu:
            for a in range(3):
                bsum[a] += gyro[a]
                bias[a] = bsum[a] / bias_n
        for a in range(3):
            x1[a] = gyro[a] - bias[a]
            x2[a] = 0.0
    else:                                       # RateFilter.update
        for a in range(3):
            ycorr[a] = gyro[a] - bias[a]
        svf_step(x1, x2, ycorr, coef[0], coef[1], coef[2], coef[3], coef[4], coef[5])
    if mo[MO_ON] != 0.0:                        # the model observer (as BenchController.update)
        for a in range(3):
            ycorr[a] = gyro[a] - bias[a]
        observer_step(mo, r_ti, r_tf, tk[0:2], limits[0], obs_buf, phase, ycorr, pos, vel, cur, tau_ft,
                      tl[TL_TARE:TL_TARE + 3], om, dom)
    else:
        for a in range(3):
            om[a] = x1[a]
            dom[a] = x2[a]
    measure = np.nan
    tau_des = zeros3
    if phase < 2 or traj:
        if phase < 2:
            spinup_reference(t, t_cal, t_spin, phase, wheel, wheel_target, q_home, ref, dt, ddq)
        else:
            trajectory_reference(qg, qdg, qddg, gimbals, wheel_target, ref, dt, ddq)
        inverse_of(tk[2], tk[3])(r_ti, r_tf, ref[0][None, :], om[None, :], ref[1][None, :], dom[None, :],
                                 ddq[None, :], r_buf, tau2[0:1])
        tau_ff = tau2[0, 3:]
        torque_loop_step(tl, min(phase, 1), has_ft, tau_ft, zeros3)     # the F/T's tare, its delay line
    else:
        advance_reference_into(r_ti, r_tf, tk[4:6], ref, om, dom, wash, t - t_render, dt, r_buf, law, ref_work,
                               lead, nut, tl[TL_U:TL_U + 3])
        orbit_hold_step(oh, r_ti, r_tf, tk[4:6], r_buf, ref, om, dom, dt)     # after eq. 8's step (control/orbit_hold.py)
        for k in range(n):
            ddq[k] = law[k]
        tau_ff = law[n:2 * n]
        tau_des = law[2 * n:2 * n + 3]
        measure = law[2 * n + 3]
        torque_loop_step(tl, 2, has_ft, tau_ft, tau_des)    # u for the next tick
        if thr_on and not measure >= threshold:
            return SINGULAR, False, measure
    code, saturated = _feedback(ref, ddq, tau_ff, pos, vel, obs, obs_gain, limits, pid_params, pid_state, dt,
                                pid_first, fb_out)
    if code:
        return code, False, measure
    inverse_of(tk[2], tk[3])(r_ti, r_tf, pos[None, :], om[None, :], vel[None, :], dom[None, :], ddq[None, :],
                             r_buf, tau2[1:2])                # eq. (5)-(6) at pos: tau2[1, :3] is the model torque
    row[0], row[1], row[2] = t, phase, seq
    c = 3
    for a in range(3):
        row[c + a] = gyro[a]
        row[c + 3 + a] = om[a]
        row[c + 6 + a] = dom[a]
    c += 9
    for k in range(n):
        row[c + k] = pos[k]
        row[c + n + k] = vel[k]
        row[c + 2 * n + k] = cur[k]
        row[c + 3 * n + k] = ref[0, k]
        row[c + 4 * n + k] = ref[1, k]
        row[c + 5 * n + k] = ddq[k]
        row[c + 6 * n + k] = fb_out[0, k]
        row[c + 7 * n + k] = fb_out[1, k]
    c += 8 * n
    for a in range(3):
        row[c + a] = tau_des[a]
        row[c + 3 + a] = tau2[1, a]
        row[c + 6 + a] = tau_ft[a]
        row[c + 9 + a] = force_ft[a]
    row[c + 12] = measure
    for a in range(3):
        row[c + 13 + a] = tl[TL_U + a]             # the torque loop's correction, for the next tick
    return OK, saturated, measure


def _f64(x):
    return np.ascontiguousarray(x, dtype=float)


class CompiledStep:
    """:meth:`BenchController.update` as one compiled call per tick (module docstring).

    ``update(t, imu, state, ft) -> (MotorCommand, row)`` has the controller's signature and
    behaviour (the same state changes, the same faults with the same messages); ``row`` is a view
    of a reused buffer of ``width`` floats (default the controller's columns; a wider buffer leaves
    room for columns a wrapper appends, e.g. the simulated bench's truth)."""

    def __init__(self, ctrl, width=None):
        self.ctrl = c = ctrl
        n = c.n
        self.width = len(c.columns) if width is None else int(width)
        self.buffer = np.zeros(self.width)
        self.row = self.buffer[:len(c.columns)]
        self._fb = np.zeros((5, n))
        self._tau2 = np.zeros((2, n + 3))
        self._work = np.zeros(12 + n + reference_work_size(n) + c.renderer._buf.size)
        self._none3 = np.zeros(3)
        self._coef = np.array(c.filter._a + c.filter._b, dtype=float)
        m = max(1, c.gimbals.size)
        self._traj = (np.zeros(m), np.zeros(m), np.zeros(m))
        r = c.renderer
        self._thr_on = r.threshold is not None
        self._thr = 0.0 if r.threshold is None else float(r.threshold)
        self._warm()

    def _warm(self):
        """Load the kernel from numba's cache now, on scratch state (not in the loop's first tick)."""
        c, n = self.ctrl, self.ctrl.n
        z3, zn = np.zeros(3), np.zeros(n)
        r = c.renderer
        controller_step(0.0, c.dt, 2, True, z3, True, z3, z3, zn, zn, zn, z3.copy(), z3.copy(), z3.copy(), 1,
                        z3.copy(), z3.copy(), z3.copy(), z3.copy(), self._coef, False, *self._traj,
                        1.0, 1.0, 2.0, c.wheel, zn, zn, c.gimbals, r._ti, r._tf, c.tree_kernels, r._buf.copy(),
                        np.zeros_like(c._law), np.zeros((2, n)), c._wash.copy(), c._nut.copy(), c._tl.copy(), c._mo.copy(),
                        c._oh.copy(),
                        c.omega_lead_s, False, 0.0,
                        c.pid.params, c.pid.state.copy(), True, c._limits.copy(), c.observer.copy(),
                        c.observer_gain, np.zeros((5, n)), np.zeros((2, n + 3)), np.zeros_like(self._work), 0,
                        np.zeros_like(self.buffer))

    def __getattr__(self, name):
        return getattr(self.ctrl, name)

    def update(self, t, imu, state, ft):
        """One tick: ``(MotorCommand, row)``; raises :class:`~igen_cli.bench.interfaces.LimitHit`."""
        c = self.ctrl
        periods = 1 if c._t_last is None else max(1, int(round((t - c._t_last) / c.dt)))
        c._t_last = t
        dt = periods * c.dt
        phase = 0 if t < c.t_cal else 1 if t < c.t_render else 2
        if imu is not None:
            c.seq = imu.seq
            s_gyro = _f64(imu.gyro_rad_s)
        else:
            s_gyro = self._none3
        if ft is not None:
            s_tau, s_force = _f64(ft.torque_Nm), _f64(ft.force_N)
        else:
            s_tau = s_force = self._none3
        bias = c._bias
        if phase == 0 and imu is not None:
            bias._n += 1
        traj = c.mode == "trajectory"
        qg, qdg, qddg = self._traj
        if phase == 2:
            if traj:
                qg, qdg, qddg = (_f64(v) for v in c.trajectory(t - c.t_render))
            elif not c._anchored:           # first rendering tick: anchor order-2 wheel angle references
                c._wash[2] = np.where(c._wheel_anchor, c.q_ref, c._wash[2])
                c._anchored = True
        pos, vel, cur = _f64(state.position_rad), _f64(state.velocity_rad_s), _f64(state.current_A)
        r, pid, f = c.renderer, c.pid, c.filter
        code, saturated, measure = controller_step(
            t, dt, phase, imu is not None, s_gyro, ft is not None, s_tau, s_force, pos, vel, cur,
            c.gyro, c.bias, bias._sum, bias._n, c.tau_ft, c.force_ft, f.x1, f.x2, self._coef,
            traj, qg, qdg, qddg, c.t_cal, c.t_spin, c.t_render, c.wheel, c.wheel_target, c.q_home, c.gimbals,
            r._ti, r._tf, c.tree_kernels, r._buf, c._law, c.ref, c._wash, c._nut, c._tl, c._mo, c._oh, c.omega_lead_s,
            self._thr_on, self._thr,
            pid.params, pid.state, not pid.started, c._limits, c.observer, c.observer_gain,
            self._fb, self._tau2, self._work, c.seq, self.buffer)
        if phase == 0 and imu is not None:
            bias.bias = c.bias
        if code:
            if code == SINGULAR:
                c._raise_singular(measure, pos)
            c._raise_feedback(code, t, state)
        pid.started = True
        c.saturated_ticks += saturated
        return MotorCommand(position_rad=c.q_ref.copy(), torque_Nm=self._fb[1].copy()), self.row
