"""The compiled virtual-clock bench: many ticks of the whole loop per compiled call (issue 14, part 1).

On the virtual clock with the simulated backends nothing waits for hardware, so the tick sequence of
:func:`igen_cli.bench.loop.run_loop` (simulated sensors -> watchdog -> estimator -> reference step ->
PID/limits -> log row -> drive write -> plant step at the next read) runs in one compiled call,
:func:`_run_block`, over a block of up to :data:`BLOCK_TICKS` ticks written into a preallocated log
block; Python takes over only at block ends, at a limit or watchdog event, and from the tick an
injected fault becomes active.

One definition of the loop's behaviour: :func:`_run_block` calls the same compiled kernels as the
Python path. The controller's tick (bias, Omega / Omega_dot estimate, reference step, PIDs and
limits, eq. 5's model torque, the log row) is **one** compiled function,
:func:`~igen_cli.bench.ctrlstep.controller_step`, which both the real-time Python loop
(:class:`~igen_cli.bench.ctrlstep.CompiledStep`) and this block call; the block adds only what
``CompiledStep.update`` does in Python (the periods since the last tick, the phase, the sequence
number and bias count, the video trajectory's ``sine_trajectory``, the first rendering tick's wheel
anchor). The simulated bench's parts are the backends' kernels (the plant's ``_rk4``, the sim
bench's ``_dlpf``, ``_gyro_counts``, ``_encoders``, ``_velocity_observer``, ``_ft_counts``,
``_drive_outputs``). What exists twice is the *order of the calls in a tick* (here and in
``run_loop`` + the backends + ``CompiledStep.update``) and the scalar bookkeeping around
``controller_step``; :meth:`BenchController.update <igen_cli.bench.controller.BenchController.update>`
stays the Python reference both are tested against: ``tests/test_fastloop.py`` runs the loops on
the same seed and compares every logged column bit for bit, ``tests/test_ctrlstep.py`` the
reference against ``controller_step``. (Its cached machine code follows every kernel it calls:
:mod:`igen_cli.model.jitcache` keys igen's kernels on all kernel sources.)

How it plugs into the loop: ``run_loop(..., fast=FastBench(...))`` asks :meth:`FastBench.advance`
at the top of every tick to run as many ticks as it can; the lifecycle (configure, activate, start,
safe state, cleanup), the fault handling and the timing statistics stay ``run_loop``'s. The state
lives in the Python objects (plant, sensor models, watchdog, controller); :meth:`FastBench.advance`
packs it into arrays before a block and writes it back after, so the Python tick can continue from
any tick boundary, exactly where the compiled one stopped. Events:

* an injected fault (``faults={kind: t}``): the compiled block stops before the first tick whose
  bench time reaches ``t``; from there the Python ticks run, so the fault fires at the same tick;
* a limit, the singularity threshold, a non-finite reference (``_feedback``'s codes) or a watchdog
  check failing: the block stops at that tick, the state is written back and the same Python method
  that names the fault raises it (``BenchController._raise_feedback``, ``_raise_singular``,
  ``Watchdog.imu``/``ft``); the failing tick's row is not logged, as in the Python loop.

Timing columns of compiled ticks: ``jitter_us`` 0 (virtual clock), ``compute_us`` the block's wall
time divided by its ticks. ``on_tick`` callbacks (a live panel) are replayed at the block's end for
its rows; a per-tick check (the divergence monitor) plugs in as ``on_block(k0, rows)`` evaluated at
block ends over the block's rows, naming the exact tick (see :meth:`FastBench.advance`).

Supported (:func:`fast_loop_unsupported` says why not, and ``igen run`` then uses the Python loop):
the virtual clock; every part ``sim`` (or ``ft: none``); render mode or a trajectory with a compiled
kernel (:class:`~igen_cli.bench.trajectory.SineTrajectory`, the video's); no joint friction and an
aligned IMU in the plant's ``bench:`` section (their numpy arithmetic is not a shared kernel yet).
``IGEN_BENCH_LOOP=python`` (or ``igen run --loop python``) forces the Python loop.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np

from ..model.jitcache import njit
from ..control.reference import reference_work_size
from .ctrlstep import controller_step
from .interfaces import ImuSample, MotorState
from .plant import _rk4
from .simbench import (MINI40_FORCE_COUNT, MINI40_TORQUE_COUNT, NORMAL_BLOCK, VELOCITY_OBSERVER_HZ, WREF_BLOCK,
                       _dlpf, _drive_outputs, _encoders, _ft_counts, _gyro_counts, _velocity_observer)
from .trajectory import SineTrajectory, sine_trajectory

BLOCK_TICKS = 1000
"""Ticks per compiled call (1 s at 1 kHz): the log block handed to the writer, and how often Python
(the live panel, a block-end monitor) sees the run."""
LOOP_ENV = "IGEN_BENCH_LOOP"
_LOOP_ON_TICK = object()      # FastBench(replay=): the loop's own on_tick

_JIT = dict(cache=True, error_model="numpy", nogil=True)
_JIT_NO_NRT = dict(_JIT, _nrt=False)     # kernels that allocate nothing (see model/compiled/kernels.py)

# event codes of _run_block (0: the block ran to its end or to the stop time)
EV_LIMIT, EV_NONFINITE, EV_SINGULAR, EV_IMU_TIMEOUT, EV_IMU_GAP, EV_FT_TIMEOUT, EV_OVERFLOW = 1, 2, 3, 4, 5, 6, 7

# indices of the packed scalar state
# sf (float64): sim time, plant time, next gyro sample time, motors' previous read time,
#               watchdog last imu t, last sample t, last ft t, controller t_last, deadline
#               the last tick's deadline
SF_T, SF_PT, SF_IMU_NEXT, SF_PREV_T, SF_WD_IMU, SF_WD_SAMPLE, SF_WD_FT, SF_T_LAST, SF_DEADLINE, SF_LAST = range(10)
# si (int64): plant steps, imu seq, ft seq, normals index, motors has prev, queue head, queue count,
#             watchdog has last seq, watchdog last seq, controller has t_last, ctrl seq, bias n,
#             anchored, pid started, saturated ticks
(SI_STEPS, SI_IMU_SEQ, SI_FT_SEQ, SI_NORM_K, SI_HAS_PREV, SI_QHEAD, SI_QCOUNT, SI_WD_HAS_SEQ, SI_WD_SEQ,
 SI_HAS_T_LAST, SI_SEQ, SI_BIAS_N, SI_ANCHORED, SI_PID_STARTED, SI_SATURATED) = range(15)
# pf (float64 parameters)
(PF_PERIOD, PF_START, PF_H, PF_K, PF_D, PF_DLPF, PF_SIGMA, PF_LSB, PF_IMU_RATE, PF_DELAY, PF_FT_SCALE,
 PF_IMU_TIMEOUT, PF_SAMPLE_RATE, PF_FT_TIMEOUT, PF_DT, PF_T_CAL, PF_T_SPIN, PF_T_RENDER, PF_THRESHOLD,
 PF_STOP_T, PF_FADE, PF_LEAD, PF_DLPF_RAMP, PF_DLPF_M, PF_DLPF_FRAC) = range(25)
# pi (int64 parameters): ft on, ft exact, watchdog on, ft watchdog on, max gap, threshold on, mode
PI_FT, PI_FT_EXACT, PI_WD, PI_WD_FT, PI_MAX_GAP, PI_THR, PI_TRAJ = range(7)


@njit(**_JIT_NO_NRT)
def _sync(y, tau_hand, ti, tf, refl, fwd, buf, rk_work, tau_m, wb, kb0, gyro_lp, gyro_bias, normals, R, use_R, qseq, qt, qg,
          sf, si, pf, target, gyro_tmp, lp_tmp):
    """``SimBench.sync``: plant RK4 steps up to ``target`` (the clock), DLPF every step, a gyro
    sample into the delay queue at the IMU's rate. Returns False when the queue is full."""
    h = pf[PF_H]
    while sf[SF_T] + h <= target:
        k = si[SI_STEPS]
        i = k - kb0
        b = i // WREF_BLOCK
        r = 2 * (i - b * WREF_BLOCK)
        _rk4(ti, tf, refl, fwd, buf, y, tau_m, wb[b, r:r + 3], pf[PF_K], pf[PF_D], h, tau_hand, rk_work)
        sf[SF_PT] += h
        si[SI_STEPS] = k + 1
        sf[SF_T] += h
        _dlpf(y, gyro_lp, pf[PF_DLPF], pf[PF_DLPF_RAMP], pf[PF_DLPF_M], pf[PF_DLPF_FRAC])
        if sf[SF_T] >= sf[SF_IMU_NEXT] - 1e-12:
            nk = si[SI_NORM_K]
            if use_R:
                for a in range(3):
                    lp_tmp[a] = R[a, 0] * gyro_lp[0] + R[a, 1] * gyro_lp[1] + R[a, 2] * gyro_lp[2]
                _gyro_counts(lp_tmp, gyro_bias, normals[nk:nk + 3], pf[PF_SIGMA], pf[PF_LSB], gyro_tmp)
            else:
                _gyro_counts(gyro_lp, gyro_bias, normals[nk:nk + 3], pf[PF_SIGMA], pf[PF_LSB], gyro_tmp)
            si[SI_NORM_K] = nk + 3
            si[SI_IMU_SEQ] += 1
            j = si[SI_QHEAD] + si[SI_QCOUNT]
            if j >= qseq.shape[0]:
                return False
            qseq[j] = si[SI_IMU_SEQ]
            qt[j] = sf[SF_T] + pf[PF_DELAY]
            for a in range(3):
                qg[j, a] = gyro_tmp[a]
            si[SI_QCOUNT] += 1
            sf[SF_IMU_NEXT] += 1.0 / pf[PF_IMU_RATE]
    return True


@njit(**_JIT_NO_NRT)
def _run_block(nt, rows, ev,
               # plant and sim bench
               y, tau_hand, p_ti, p_tf, p_refl, p_fwd, p_buf, rk_work, wb, kb0, gyro_lp, gyro_bias, normals, R, use_R,
               qseq, qt, qg, enc_res, vel, prev_pos, kt, i_max, current, drive_current, tau_m, ft_offset,
               # controller
               r_ti, r_tf, tk, r_buf, law, ref, wash, nut, tl, mo, oh, wheel_anchor, wheel, wheel_target, q_home, gimbals,
               traj_amp, traj_freq, pid_params, pid_state, limits, obs, obs_gain, est, est_coef, c_gyro, c_bias,
               c_bsum, c_tau_ft, c_force_ft, truth,
               # scalars
               sf, si, pf, pi, pos, fb_out,
               # scratch (30 + 3 m + n + reference_work_size(n) + r_buf.size floats, m = max(gimbals, trajectory
               # amplitudes); (2, n); (2, n + 3))
               work, out2, tau2):
    """Up to ``nt`` ticks of the loop (see the module docstring) into ``rows (nt, width)`` (every
    column but the timing ones). Returns ``(ticks done, event code)``; at an event ``ev`` holds
    ``[t, now, has sample, seq, sample t, measure]`` of the failing tick, ``pos``/``vel`` its motor
    state. The deadline advances as in ``run_loop`` (``deadline += period``). Compiled without NRT
    reference counts (every array it uses is an argument or a view of one: nothing is allocated;
    the NRT kernels it calls return no array).

    The tree kernels are arguments, first-class functions (:mod:`igen_cli.model.compiled.entries`):
    ``p_fwd`` the plant's forward dynamics, ``tk`` the renderer tree's ``(forward, inverse, law)``,
    each the kernel generated for its tree's structure or the generic one. So this block compiles
    once for every device (its cache keyed on the functions' signatures), and calls each tree's
    straight-line kernels."""
    n = ref.shape[1]
    m = gimbals.shape[0]
    period, start = pf[PF_PERIOD], pf[PF_START]
    gyro_tmp, lp_tmp, s_gyro = work[0:3], work[3:6], work[6:9]
    torque, force, tau_src = work[9:12], work[12:15], work[15:18]
    m = max(m, traj_amp.shape[0])          # sine_trajectory writes one entry per amplitude
    qg_t, qdg_t, qddg_t = work[18:18 + m], work[18 + m:18 + 2 * m], work[18 + 2 * m:18 + 3 * m]
    c_work = work[18 + 3 * m:30 + 3 * m + n + reference_work_size(n) + r_buf.shape[0]]     # controller_step's
    for i in range(nt):
        deadline = sf[SF_DEADLINE]
        if deadline >= pf[PF_STOP_T]:
            return i, 0
        t = deadline - start
        now = deadline
        # ---- imu.read (SimImu): sync, then the newest delivered sample
        if not _sync(y, tau_hand, p_ti, p_tf, p_refl, p_fwd, p_buf, rk_work, tau_m, wb, kb0, gyro_lp, gyro_bias, normals, R,
                     use_R, qseq, qt, qg, sf, si, pf, now + 1e-12, gyro_tmp, lp_tmp):
            return i, EV_OVERFLOW
        has_s = False
        s_seq = 0
        s_t = 0.0
        while si[SI_QCOUNT] > 0 and qt[si[SI_QHEAD]] <= now + 1e-12:
            j = si[SI_QHEAD]
            has_s = True
            s_seq = qseq[j]
            s_t = qt[j]
            for a in range(3):
                s_gyro[a] = qg[j, a]
            si[SI_QHEAD] = j + 1
            si[SI_QCOUNT] -= 1
        # ---- watchdog.imu
        if pi[PI_WD]:
            if not has_s:
                if now - sf[SF_WD_IMU] > pf[PF_IMU_TIMEOUT]:
                    ev[0], ev[1], ev[2] = t, now, 0.0
                    return i, EV_IMU_TIMEOUT
            else:
                if si[SI_WD_HAS_SEQ]:
                    expected = max(1, int(np.rint((s_t - sf[SF_WD_SAMPLE]) * pf[PF_SAMPLE_RATE])))
                    gap = s_seq - si[SI_WD_SEQ] - expected
                    if gap > pi[PI_MAX_GAP] or s_seq <= si[SI_WD_SEQ]:
                        ev[0], ev[1], ev[2], ev[3], ev[4] = t, now, 1.0, s_seq, s_t
                        return i, EV_IMU_GAP
                si[SI_WD_HAS_SEQ] = 1
                si[SI_WD_SEQ] = s_seq
                sf[SF_WD_SAMPLE] = s_t
                sf[SF_WD_IMU] = now
        # ---- motors.read (SimMotors): encoders, velocity observer (sync is a no-op: same clock)
        _encoders(y, n, enc_res, pos)
        tm = sf[SF_T]
        if si[SI_HAS_PREV] and tm > sf[SF_PREV_T]:
            dtm = tm - sf[SF_PREV_T]
            _velocity_observer(pos, prev_pos, vel, dtm, 1.0 - math.exp(-2 * math.pi * VELOCITY_OBSERVER_HZ * dtm))
        elif not si[SI_HAS_PREV]:
            for k in range(n):
                vel[k] = y[7 + n + k]
        si[SI_HAS_PREV] = 1
        sf[SF_PREV_T] = tm
        for k in range(n):
            prev_pos[k] = pos[k]
        # the state's current is the drives' at the read, before this tick's write
        # ---- ft.read (SimFt)
        if pi[PI_FT]:
            si[SI_FT_SEQ] += 1
            if pi[PI_FT_EXACT]:
                for a in range(3):
                    tau_src[a] = tau_hand[a]
            else:
                for a in range(3):
                    tau_src[a] = pf[PF_FT_SCALE] * tau_hand[a] + ft_offset[a]
            nk = si[SI_NORM_K]
            _ft_counts(tau_src, normals[nk:nk + 6], MINI40_TORQUE_COUNT, MINI40_FORCE_COUNT, torque, force)
            si[SI_NORM_K] = nk + 6
            if pi[PI_WD] and pi[PI_WD_FT]:
                sf[SF_WD_FT] = now
        elif pi[PI_WD] and pi[PI_WD_FT]:
            if now - sf[SF_WD_FT] > pf[PF_FT_TIMEOUT]:
                ev[0], ev[1] = t, now
                return i, EV_FT_TIMEOUT
        # ---- controller.update: the scalar bookkeeping CompiledStep.update does in Python, then
        # the tick itself, ctrlstep.controller_step (its one compiled definition)
        dt0 = pf[PF_DT]
        periods = 1
        if si[SI_HAS_T_LAST]:
            periods = max(1, int(np.rint((t - sf[SF_T_LAST]) / dt0)))
        si[SI_HAS_T_LAST] = 1
        sf[SF_T_LAST] = t
        dt = periods * dt0
        if has_s:
            si[SI_SEQ] = s_seq
        phase = 0 if t < pf[PF_T_CAL] else 1 if t < pf[PF_T_RENDER] else 2
        if phase == 0 and has_s:
            si[SI_BIAS_N] += 1
        traj = pi[PI_TRAJ] != 0
        if phase == 2:
            if traj:
                sine_trajectory(t - pf[PF_T_RENDER], traj_amp, traj_freq, pf[PF_FADE], qg_t, qdg_t, qddg_t)
            elif not si[SI_ANCHORED]:       # first rendering tick: anchor order-2 wheel angle references
                for k in range(n):
                    if wheel_anchor[k]:
                        wash[2, k] = ref[0, k]
                si[SI_ANCHORED] = 1
        row = rows[i]
        code, saturated, measure = controller_step(
            t, dt, phase, has_s, s_gyro, pi[PI_FT] != 0, torque, force, pos, vel, drive_current,
            c_gyro, c_bias, c_bsum, si[SI_BIAS_N], c_tau_ft, c_force_ft, est[0], est[1], est_coef,
            traj, qg_t, qdg_t, qddg_t, pf[PF_T_CAL], pf[PF_T_SPIN], pf[PF_T_RENDER], wheel, wheel_target, q_home,
            gimbals, r_ti, r_tf, tk, r_buf, law, ref, wash, nut, tl, mo, oh, pf[PF_LEAD], pi[PI_THR] != 0, pf[PF_THRESHOLD],
            pid_params, pid_state, not si[SI_PID_STARTED], limits, obs, obs_gain,
            fb_out, tau2, c_work, si[SI_SEQ], row)
        if code:
            ev[0], ev[5] = t, measure
            return i, code
        si[SI_PID_STARTED] = 1
        if saturated:
            si[SI_SATURATED] += 1
        c = 28 + 8 * n                  # after the controller's columns (BenchController.columns)
        if truth:              # session._WithTruth's columns: the plant's hand torque and frame rate
            for a in range(3):
                row[c + a] = tau_hand[a]
                row[c + 3 + a] = y[4 + a]
        # ---- motors.write (SimMotors): currents held until the next write
        for k in range(n):
            current[k] = fb_out[1, k] / kt[k]
        _drive_outputs(current, i_max, kt, True, out2)
        for k in range(n):
            drive_current[k] = out2[0, k]
            tau_m[k] = out2[1, k]
        sf[SF_LAST] = deadline
        sf[SF_DEADLINE] = deadline + period
    return nt, 0


def block_check_as_tick(on_block, on_tick=None):
    """An ``on_tick`` for the Python loop that runs the block check ``on_block(k0, rows)`` on each
    tick's row (with its timing columns): the same check, tick by tick, where no compiled blocks
    run (a fault ``(i, fault)`` it returns is raised at that tick)."""
    def tick(k, t, row, timing):
        if on_tick is not None:
            on_tick(k, t, row, timing)
        hit = on_block(k, np.concatenate([row, timing])[None])
        if hit is not None:
            raise hit[1]
    return tick


def fast_loop_unsupported(clock, sim, motors, imu, ft, ctrl, plant_imperfect=None):
    """Why the compiled loop cannot run this session (a sentence), or None when it can."""
    if clock.realtime:
        return "the real-time clock"
    if sim is None or motors is not sim.backend("motors") or imu is not sim.backend("imu") or \
            (ft is not None and ft is not sim.backend("ft")):
        return "a hardware backend"
    if abs(sim.h * sim.rate - 1.0) > 1e-9:
        return "plant sub-steps"
    if sim._friction:
        return "joint friction in the plant's bench: section"
    if sim._R_imu is not None:
        return "a misaligned IMU in the plant's bench: section"
    if ctrl.mode == "trajectory" and not isinstance(ctrl.trajectory, SineTrajectory):
        return "a trajectory without a compiled kernel"
    return None


class FastBench:
    """Runs blocks of ticks of the simulated bench in :func:`_run_block` for ``run_loop``; see the
    module docstring. ``on_block(k0, rows)`` (optional) is called after every block with its first
    tick and its logged rows (every column, timing included); raising a
    :class:`~igen_cli.bench.interfaces.BenchFault` from it ends the run like any fault. ``monitor``
    (optional, the same form: :meth:`~igen_cli.bench.monitor.DivergenceMonitor.on_block`) is the
    check the Python loop runs first in every tick (see :meth:`_callbacks`): the loop's ``on_tick``
    then holds it too, for the Python ticks, and ``replay`` is the ``on_tick`` replayed on the
    compiled rows instead (the loop's without the monitor; default: the loop's)."""

    def __init__(self, sim, imu, motors, ft, controller, watchdog, *, block=BLOCK_TICKS, on_block=None,
                 monitor=None, replay=_LOOP_ON_TICK):
        # ``controller`` may be session._WithTruth (the plant's truth appended to each row): the state
        # lives in the controller it wraps, the row width is the wrapper's
        inner = getattr(controller, "ctrl", controller)
        self.sim, self.imu, self.motors, self.ft, self.ctrl, self.wd = sim, imu, motors, ft, inner, watchdog
        self.block = int(block)
        self.on_block = on_block
        self.monitor = monitor
        self.replay = replay
        c, b = inner, sim
        n = self.n = c.n
        self.width = len(controller.columns)
        self.truth = self.width > len(inner.columns)
        self.rows = np.empty((self.block, self.width + 3))
        self.ev = np.zeros(6)
        self.pos = np.zeros(n)
        self.fb_out = np.zeros((5, n))                         # _feedback's outputs and scratch
        self.work = None                                       # _run_block's scratch (below)
        self.out2 = np.zeros((2, n))
        self.tau2 = np.zeros((2, n + 3))
        self.compiled_ticks = 0
        self.blocks = 0
        self.compiled_wall_s = 0.0
        traj = c.trajectory if c.mode == "trajectory" else None
        self.traj_amp = traj.amp if traj is not None else np.zeros(len(c.gimbals))
        self.traj_freq = traj.freq if traj is not None else np.zeros(len(c.gimbals))
        self.work = np.zeros(30 + 3 * max(len(c.gimbals), self.traj_amp.size) + n + reference_work_size(n)
                             + c.renderer._buf.size)
        f = c.filter
        self.est_coef = np.array(f._a + f._b, dtype=float)
        im = b.imperfect
        self.ft_offset = np.ascontiguousarray(im.ft_offset_Nm, dtype=float)
        self.R = np.eye(3) if b._R_imu is None else np.ascontiguousarray(b._R_imu, dtype=float)
        self.pf = np.zeros(25)
        self.pi = np.zeros(7, dtype=np.int64)
        self._warm()

    def _warm(self):
        """Compile (first run in a checkout: ~6 s once the kernels it calls are compiled) or load the
        block kernel now, on a zero-tick call: not in the loop."""
        self._call(0)

    # ------------------------------------------------------------------ pack / unpack
    def _pack(self, k, deadline, start, period, nt):
        self._nt = nt
        b, c, wd, mot = self.sim, self.ctrl, self.wd, self.motors
        sf = np.zeros(10)
        si = np.zeros(15, dtype=np.int64)
        sf[SF_T], sf[SF_PT], sf[SF_IMU_NEXT] = b.t, b.plant.t, b._imu_next
        if mot._prev is not None:
            sf[SF_PREV_T] = mot._prev[0]
            si[SI_HAS_PREV] = 1
            self.prev_pos = np.array(mot._prev[1], dtype=float)
        else:
            self.prev_pos = np.zeros(self.n)
        self.vel = np.array(mot._vel, dtype=float)
        if wd is not None:
            sf[SF_WD_IMU], sf[SF_WD_SAMPLE], sf[SF_WD_FT] = wd.last_imu_t, wd.last_sample_t, wd.last_ft_t
            if wd.last_seq is not None:
                si[SI_WD_HAS_SEQ], si[SI_WD_SEQ] = 1, wd.last_seq
        if c._t_last is not None:
            sf[SF_T_LAST] = c._t_last
            si[SI_HAS_T_LAST] = 1
        sf[SF_DEADLINE] = deadline
        si[SI_STEPS], si[SI_IMU_SEQ] = b._steps, b._imu_seq
        si[SI_FT_SEQ] = self.ft._seq if self.ft is not None else 0
        si[SI_SEQ], si[SI_BIAS_N] = c.seq, c._bias._n
        si[SI_ANCHORED], si[SI_PID_STARTED], si[SI_SATURATED] = c._anchored, c.pid.started, c.saturated_ticks
        self.sf, self.si = sf, si
        # the delay queue as arrays (room for one sample per plant step of the block)
        qlen = len(b._imu_queue)
        cap = qlen + self._nt + 4
        self.qseq = np.zeros(cap, dtype=np.int64)
        self.qt = np.zeros(cap)
        self.qg = np.zeros((cap, 3))
        for j, (seq, t, g) in enumerate(b._imu_queue):
            self.qseq[j], self.qt[j], self.qg[j] = seq, t, g
        si[SI_QHEAD], si[SI_QCOUNT] = 0, qlen
        # standard normals: at most 3 (gyro) + 6 (F/T) a tick, drawn as _Normals.take would
        nm = b.normals
        need = 9 * (self._nt + 2)
        while nm.z.size - nm.k < need:
            nm.z = np.concatenate([nm.z[nm.k:], nm.rng.standard_normal(NORMAL_BLOCK)])
            nm.k = 0
        si[SI_NORM_K] = nm.k
        # the hand's Omega_ref blocks, exactly as SimBench._wrefs would evaluate them
        self.wb, self.kb0 = self._wref_blocks(b._steps, self._nt + 2)
        # controller arrays (copies where the Python object may reassign its attribute)
        self.c_gyro = np.array(c.gyro, dtype=float)
        self.c_bias = np.array(c.bias, dtype=float)
        self.c_bsum = np.array(c._bias._sum, dtype=float)
        self.c_tau_ft = np.array(c.tau_ft, dtype=float)
        self.c_force_ft = np.array(c.force_ft, dtype=float)
        self.est = np.array([c.filter.x1, c.filter.x2], dtype=float)
        self.current = np.array(b.current, dtype=float)
        self.drive_current = np.array(b.drive_current, dtype=float)
        self.tau_m = np.array(b.tau_m, dtype=float)
        pf, pi, cfg = self.pf, self.pi, b.cfg
        pf[PF_PERIOD], pf[PF_START], pf[PF_H] = period, start, b.h
        pf[PF_K], pf[PF_D], pf[PF_DLPF], pf[PF_DLPF_RAMP] = b.plant.K, b.plant.D, b.dlpf_alpha, b.dlpf_ramp
        pf[PF_DLPF_M], pf[PF_DLPF_FRAC] = b.dlpf_m, b.dlpf_frac
        pf[PF_SIGMA], pf[PF_LSB], pf[PF_IMU_RATE], pf[PF_DELAY] = b.gyro_sigma, b.lsb, b.imu_rate, b.delay
        pf[PF_FT_SCALE] = b.imperfect.ft_scale
        pf[PF_DT], pf[PF_T_CAL], pf[PF_T_SPIN], pf[PF_T_RENDER] = c.dt, c.t_cal, c.t_spin, c.t_render
        thr = c.renderer.threshold
        pf[PF_THRESHOLD] = 0.0 if thr is None else thr
        pf[PF_FADE] = c.trajectory.fade_s if c.mode == "trajectory" else 1.0
        pf[PF_STOP_T] = self._stop_t()
        pf[PF_LEAD] = c.omega_lead_s
        pi[PI_FT], pi[PI_FT_EXACT] = self.ft is not None, b._ft_exact
        pi[PI_WD] = wd is not None
        pi[PI_WD_FT] = wd is not None and wd.ft_timeout_s is not None
        if wd is not None:
            pf[PF_IMU_TIMEOUT], pf[PF_SAMPLE_RATE], pi[PI_MAX_GAP] = wd.imu_timeout_s, wd.sample_rate_hz, wd.max_gap
            pf[PF_FT_TIMEOUT] = wd.ft_timeout_s if wd.ft_timeout_s is not None else np.inf
        pi[PI_THR], pi[PI_TRAJ] = thr is not None, c.mode == "trajectory"

    def _unpack(self):
        b, c, wd, mot, sf, si = self.sim, self.ctrl, self.wd, self.motors, self.sf, self.si
        b.t, b.plant.t, b._imu_next = float(sf[SF_T]), float(sf[SF_PT]), float(sf[SF_IMU_NEXT])
        b._steps, b._imu_seq = int(si[SI_STEPS]), int(si[SI_IMU_SEQ])
        h, cnt = int(si[SI_QHEAD]), int(si[SI_QCOUNT])
        b._imu_queue = deque((int(self.qseq[j]), float(self.qt[j]), self.qg[j].copy()) for j in range(h, h + cnt))
        b.normals.k = int(si[SI_NORM_K])
        b.current, b.drive_current, b.tau_m = self.current, self.drive_current, self.tau_m
        if si[SI_HAS_PREV]:
            mot._prev = (float(sf[SF_PREV_T]), self.prev_pos.copy())
        mot._vel = self.vel
        if self.ft is not None:
            self.ft._seq = int(si[SI_FT_SEQ])
        if wd is not None:
            wd.last_imu_t, wd.last_sample_t, wd.last_ft_t = (float(sf[SF_WD_IMU]), float(sf[SF_WD_SAMPLE]),
                                                             float(sf[SF_WD_FT]))
            wd.last_seq = int(si[SI_WD_SEQ]) if si[SI_WD_HAS_SEQ] else None
        c._t_last = float(sf[SF_T_LAST]) if si[SI_HAS_T_LAST] else None
        c.gyro, c.seq = self.c_gyro, int(si[SI_SEQ])
        c._bias._sum, c._bias._n = self.c_bsum, int(si[SI_BIAS_N])
        if c._bias._n:
            c._bias.bias = self.c_bias
        c.bias = self.c_bias
        c.tau_ft, c.force_ft = self.c_tau_ft, self.c_force_ft
        c.filter.x1, c.filter.x2 = self.est[0].copy(), self.est[1].copy()
        c._anchored, c.pid.started = bool(si[SI_ANCHORED]), bool(si[SI_PID_STARTED])
        c.saturated_ticks = int(si[SI_SATURATED])

    def _stop_t(self):
        """The bench time from which the Python ticks take over: the first injected fault's."""
        faults = self.sim.faults
        return min(faults.values()) - 1e-12 if faults else np.inf

    def _wref_blocks(self, k, steps):
        """``(wb (m, 2 WREF_BLOCK + 1, 3), kb0)``: the blocks of Omega_ref covering plant steps
        ``k .. k + steps``, evaluated as ``SimBench._wrefs`` does (same block starts, same calls:
        the same numbers); :meth:`_keep_wref_cache` leaves the sim bench's cache as the steps taken
        would have."""
        b = self.sim
        blocks = []
        k0 = b._wblock_k0
        if k0 is None or not k0 <= k < k0 + WREF_BLOCK:
            k0 = k
            blk = None
        else:
            blk = b._wblock
        kb0 = k0
        while k0 < k + steps:
            if blk is None:
                j = np.arange(2 * k0, 2 * (k0 + WREF_BLOCK) + 1)
                blk = np.ascontiguousarray(b._wref_many(j * (0.5 * b.h)))
            blocks.append(blk)
            k0 += WREF_BLOCK
            blk = None
        return np.ascontiguousarray(np.stack(blocks)), kb0

    def _keep_wref_cache(self):
        """The sim bench's Omega_ref cache after the block: the block holding the last plant step
        taken (the Python ticks that may follow then evaluate the same blocks)."""
        b, last = self.sim, int(self.si[SI_STEPS]) - 1
        if last >= self.kb0 and last >= 0:
            i = (last - self.kb0) // WREF_BLOCK
            if not (b._wblock_k0 is not None and b._wblock_k0 == self.kb0 + i * WREF_BLOCK):
                b._wblock_k0, b._wblock = self.kb0 + i * WREF_BLOCK, self.wb[i].copy()

    def _call(self, nt):
        b, c = self.sim, self.ctrl
        if nt == 0:       # warm-up: pack a consistent zero-tick state
            self._pack(0, np.inf, 0.0, 1.0 / b.rate, 0)
        r, pl = c.renderer, b.plant
        ti, tf, refl = pl._kargs
        return _run_block(nt, self.rows[:, :self.width], self.ev,
                          pl.y, pl.tau_hand, ti, tf, refl, pl.forward, pl._buf, pl.work, self.wb, self.kb0, b.gyro_lp, b.gyro_bias,
                          b.normals.z, self.R, b._R_imu is not None, self.qseq, self.qt, self.qg, b.enc_res,
                          self.vel, self.prev_pos, b.kt, b.i_max, self.current, self.drive_current, self.tau_m,
                          self.ft_offset,
                          r._ti, r._tf, c.tree_kernels, r._buf, c._law, c.ref if c.ref is not None else np.zeros((2, self.n)),
                          c._wash, c._nut, c._tl, c._mo, c._oh, c._wheel_anchor, c.wheel, c.wheel_target,
                          c.q_home if c.q_home is not None else np.zeros(self.n), c.gimbals,
                          self.traj_amp, self.traj_freq, c.pid.params, c.pid.state, c._limits, c.observer,
                          c.observer_gain, self.est, self.est_coef, self.c_gyro, self.c_bias, self.c_bsum,
                          self.c_tau_ft, self.c_force_ft, self.truth,
                          self.sf, self.si, self.pf, self.pi, self.pos, self.fb_out, self.work, self.out2, self.tau2)

    # ------------------------------------------------------------------ the loop's hook
    def advance(self, k, ticks, deadline, start, period, clock, log, jit, comp, overruns, on_tick=None):
        """Run ticks ``k ..`` compiled, at most a block and never into an injected fault's time.
        Returns ``(ticks counted, deadline, t or None, fault or None)``: ``run_loop`` adds the ticks,
        continues from the deadline, and raises the fault, exactly as its own tick would have:

        * a limit or a watchdog check at the tick after the last one done: ``t`` is that tick's,
          its row is not logged;
        * ``on_tick`` (replayed on the block's rows) or ``on_block`` stopping at row ``i``: the
          block is run again from its start for ``i + 1`` ticks (deterministic: the same rows), so
          the bench stops exactly after tick ``i``, whose row is logged and whose ``t`` is the
          fault's; ``i`` ticks are counted, as ``run_loop`` counts a tick whose callback raised.
        Else ``t`` is the last tick's."""
        if not self.sim.enabled:
            return 0, deadline, None, None
        if self.replay is not _LOOP_ON_TICK:
            on_tick = self.replay
        nt = min(self.block, ticks - k)
        if nt <= 0 or deadline >= self._stop_t():
            return 0, deadline, None, None
        w0 = time.perf_counter()
        checks = on_tick is not None or self.on_block is not None or self.monitor is not None
        snap = self._snapshot() if checks else None
        self._pack(k, deadline, start, period, nt)
        done, code = self._call(nt)
        done = int(done)
        wall = time.perf_counter() - w0
        c_us = wall / max(done, 1) * 1e6
        rows = self._timing(done, c_us, overruns)
        stop = self._callbacks(k, rows, on_tick, c_us, overruns) if done else None
        if stop is not None:                    # stop exactly after tick i: the same ticks again
            i, fault = stop
            self._restore(snap)
            self._pack(k, deadline, start, period, i + 1)
            done, code = self._call(i + 1)
            if int(done) != i + 1 or code:
                raise RuntimeError("compiled bench loop: a re-run of a block differs (a bug)")
            done = i + 1
            rows = self._timing(done, c_us, overruns)
        self._unpack()
        self._keep_wref_cache()
        new_deadline = float(self.sf[SF_DEADLINE])
        if done:
            clock.sleep_until(float(self.sf[SF_LAST]))    # the clock at the last tick done
        self.compiled_ticks += done
        self.blocks += 1
        self.compiled_wall_s += time.perf_counter() - w0
        jit[k:k + done] = 0.0
        comp[k:k + done] = c_us * 1e-6
        if log is not None and done:
            log.extend(rows)
        t_last = float(rows[done - 1, 0]) if done else None
        fault = None
        if stop is not None:
            fault = stop[1]
            return done - 1, float(self.sf[SF_LAST]), t_last, fault
        if code:
            clock.sleep_until(new_deadline)
            fault = self._event(code)
            t_last = float(self.ev[0])              # the failing tick's time (run_loop's fault_t)
        return done, new_deadline, t_last, fault

    def _timing(self, done, c_us, overruns):
        """The block's rows with their timing columns (jitter 0 on the virtual clock, compute the
        block's wall time per tick, the loop's overrun count)."""
        rows = self.rows[:done]
        rows[:, self.width] = 0.0
        rows[:, self.width + 1] = c_us
        rows[:, self.width + 2] = overruns
        return rows

    def _callbacks(self, k, rows, on_tick, c_us, overruns):
        """The block's checks, in the Python loop's order within a tick (the monitor, then
        ``on_tick``, then ``on_block``): ``(i, fault)`` of the first row that stops the run, or
        None. ``on_tick`` is replayed row by row; ``on_block(k, rows)`` returns None or ``(i,
        fault)`` (a check over the block's rows naming the exact tick), or raises (the block's
        last row is taken); the monitor (``monitor(k, rows)``, the same form) sees the rows up to
        the other checks' stop and wins a tie (it runs first in the Python tick)."""
        stop = None
        if on_tick is not None:
            w = self.width
            for i in range(rows.shape[0]):
                try:
                    on_tick(k + i, float(rows[i, 0]), rows[i, :w], (0.0, c_us, overruns))
                except Exception as exc:       # noqa: BLE001 -- run_loop handles it as at its own tick
                    stop = (i, exc)
                    break
        if self.on_block is not None:
            seen = rows if stop is None else rows[:stop[0]]      # on_tick's stop row comes first
            if seen.shape[0]:
                try:
                    hit = self.on_block(k, seen)
                except Exception as exc:           # noqa: BLE001
                    hit = (seen.shape[0] - 1, exc)
                if hit is not None:
                    stop = (int(hit[0]), hit[1])
        if self.monitor is not None:
            hit = self.monitor(k, rows if stop is None else rows[:stop[0] + 1])
            if hit is not None:
                stop = (int(hit[0]), hit[1])
        return stop

    def _snapshot(self):
        """Copies of the arrays the compiled block changes in place (the rest is packed anew)."""
        b, c = self.sim, self.ctrl
        arrays = (b.plant.y, b.plant.tau_hand, b.gyro_lp, c.ref, c._wash, c._nut, c._tl, c._mo, c._oh, c.pid.state, c._law,
                  c.observer)
        return [(a, a.copy()) for a in arrays]

    @staticmethod
    def _restore(snap):
        for a, copy in snap:
            a[...] = copy

    def _event(self, code):
        """The fault of an event at the tick after the last one done, raised by the Python code
        that names it in the Python loop (so the message is the same)."""
        from .interfaces import LimitHit
        ev, c = self.ev, self.ctrl
        t = float(ev[0])
        try:
            if code in (EV_LIMIT, EV_NONFINITE):
                state = MotorState(t=self.sim.t, position_rad=self.pos.copy(), velocity_rad_s=self.vel.copy(),
                                   current_A=self.drive_current.copy())
                c._raise_feedback(code, t, state)
            elif code == EV_SINGULAR:
                c._raise_singular(float(ev[5]), self.pos.copy())
            elif code == EV_IMU_TIMEOUT:
                self.wd.imu(float(ev[1]), None)
            elif code == EV_IMU_GAP:
                self.wd.imu(float(ev[1]), ImuSample(seq=int(ev[3]), t=float(ev[4]), gyro_rad_s=np.zeros(3)))
            elif code == EV_FT_TIMEOUT:
                self.wd.ft(float(ev[1]), None)
            return RuntimeError(f"compiled bench loop: event {code} at t = {t:.3f} s not confirmed by the "
                                "Python check (a bug: the two loops disagree)")
        except LimitHit as exc:
            return exc
        except Exception as exc:               # noqa: BLE001 -- the watchdog's own fault
            return exc
