"""The compiled integrator of eq. (8): scipy's DOP853, step for step, in numba around the kernels.

What :func:`igen_cli.sim.simulate.integrate` does with scipy's :class:`~scipy.integrate.DOP853`
stepped from Python, done here in one compiled loop: the motor state ``y = [q, q_dot]`` of eq. (8)
integrated under

    q_ddot = eq. (8) at (q, Omega(t), q_dot, dOmega/dt(t))   [+ the washout's restoring accelerations]

with every piece of the right-hand side compiled: the rendering law by the compiled kernel's row
loop (``kernels._packed_law_rows`` on the packed tree of :class:`~igen_cli.model.fast.FastRenderer`,
so the singularity-robust inverse packed there applies too; ``kernels._packed_rows`` without the
measure, which is computed only where the loop reads it, and specialised by size for the DGG), the frame motion by the compiled twins
in :mod:`igen_cli.sim.motion` (eq. 9 and sums of it analytic, a sampled log from its quintic
spline's piecewise-polynomial coefficients), the washout by
:func:`igen_cli.control.washout.restoring_term` (the one definition of the restoring term).

**The same algorithm as scipy's, not a look-alike.** The Butcher tableau, the error estimator (the
5th- and 3rd-order estimates of Hairer's DOP853), the step-size control (safety 0.9, factors 0.2-10,
no growth right after a rejection, the ``10 ulp`` minimum step), the initial step (Hairer's
``select_initial_step``) and the 7th-order dense output are scipy's, read from the public
:class:`scipy.integrate.DOP853` class attributes (one copy of the coefficients). ``rtol``/``atol`` mean
what they mean there, so a run agrees with the scipy path to the integration tolerance (tested:
``tests/test_compiled_ode.py``), not bit for bit (the sums are in another order).

Two things differ from the Python loop, neither in the solution:

* the output is sampled on the scenario's grid inside the loop: the dense output of a step is
  built (3 more right-hand sides) only for steps that contain grid points, an event or, with
  ``keep_dense`` (``--replay`` needs the continuous solution), every step; ``nfev`` is therefore
  smaller than scipy's, which builds it for every step;
* the singularity event (``sigma_min/sigma_max`` of M12 below the threshold) reads the measure of
  the step's last stage, the right-hand side at ``(t_new, y_new)`` that DOP853 evaluates anyway
  (the measure depends on ``q`` alone); the crossing is then located by 60 bisections on the step's
  dense output, as ``integrate`` does.

The loop runs in chunks of at most ``max_steps`` accepted steps and returns to Python between
them, so a progress bar moves and Ctrl-C is seen.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import DOP853

from ..model.jitcache import njit
from ..control.washout import restoring_term
from ..model.compiled.kernels import _measure, _packed_law_rows, sized_for
from .motion import _pp_into, _sines_into, smoothstep_jit

# scipy's DOP853 tableau (public class attributes): n_stages = 12, 16 with the dense output's stages
_A = np.ascontiguousarray(DOP853.A, dtype=np.float64)              # (12, 12)
_B = np.ascontiguousarray(DOP853.B, dtype=np.float64)              # (12,)
_C = np.ascontiguousarray(DOP853.C, dtype=np.float64)              # (12,)
_E3 = np.ascontiguousarray(DOP853.E3, dtype=np.float64)            # (13,)
_E5 = np.ascontiguousarray(DOP853.E5, dtype=np.float64)            # (13,)
_D = np.ascontiguousarray(DOP853.D, dtype=np.float64)              # (4, 16)
_A_EXTRA = np.ascontiguousarray(DOP853.A_EXTRA, dtype=np.float64)  # (3, 16)
_C_EXTRA = np.ascontiguousarray(DOP853.C_EXTRA, dtype=np.float64)  # (3,)
N_STAGES = 12
ERROR_EXPONENT = -1.0 / (DOP853.error_estimator_order + 1)
INITIAL_EXPONENT = 1.0 / (DOP853.error_estimator_order + 1)
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0                    # scipy.integrate._ivp.rk's

MIN_STEP_OF_DURATION = 1e-12
SMALL_STEPS_IN_A_ROW = 1000
"""Both integrators (this one and scipy's, ``simulate.integrate``) give up, ``solver_failed``, after
``SMALL_STEPS_IN_A_ROW`` accepted steps in a row each shorter than ``MIN_STEP_OF_DURATION`` x the
run's duration: nothing in these dynamics stays that fast (the fastest modes are some 100 Hz), so it
means the law is (near) singular, e.g. at gimbal lock with ``--singularity-threshold 0``, where
DOP853 otherwise crawls on with accepted steps of ~1e-300 s and never returns (never unbounded
time). In a row, not once: a start-up step can be that short (a loose rtol against a tight atol,
LSODA's and BDF's first steps at ~1e-9 s) and then grows tenfold a step."""

# status codes (the ``status`` of SimResult, by index)
RUNNING, FINISHED, SINGULAR, NON_FINITE, SOLVER_FAILED, CROSSED = 0, 1, 2, 3, 4, 5
STATUS = {SINGULAR: "singular", NON_FINITE: "non_finite", SOLVER_FAILED: "solver_failed", CROSSED: "singular"}
"""SINGULAR / NON_FINITE: a right-hand side was not finite; CROSSED: the event (the conditioning
crossed the threshold between two accepted steps)."""

# motion kinds: the compiled twins of igen_cli.sim.motion
SINES, PPOLY = 0, 1

_JIT = dict(cache=True, nogil=True, error_model="numpy")
_JIT_NO_NRT = dict(_JIT, _nrt=False)
# the loop and its helpers allocate nothing (the caller's :func:`scratch`): compiled without NRT,
# as the kernels (``kernels._JIT_NO_NRT``: no reference-count pair per array view or argument)


def _motion_at(t, motion, w, dw):
    """``Omega_B(t), dOmega_B/dt(t)`` into ``w, dw`` for the packed motion (see :func:`pack_motion`);
    with ``fade > 0`` faded in from rest as the bench's hand does
    (:class:`~igen_cli.sim.precheck.FadedMotion`: ``s Omega``, ``s' Omega + s Omega_dot``, the
    smoothstep :func:`~igen_cli.sim.motion.smoothstep` of ``u = t / fade`` clipped to [0, 1])."""
    kind, U, amp, freq, phase, breaks, c, dc, t0, fade = motion
    if kind == SINES:
        _sines_into(t, U, amp, freq, phase, w, dw)
    else:
        _pp_into(t + t0, breaks, c, dc, w, dw)
    if fade > 0.0 and t < fade:
        s, ds, _ = smoothstep_jit(max(t / fade, 0.0))
        ds /= fade
        for i in range(3):
            dw[i] = ds * w[i] + s * dw[i]
            w[i] = s * w[i]


def _law_rows(law, rows):
    """Eq. (7)-(8), (6) at the one state in ``rows`` by the kernel's row loop without the measure
    (``kernels._packed_law_rows`` on the packed tree, its scratch ``GRAM``, ``GRAD`` allocated once
    per run: nothing is allocated per call); :func:`_law_measure` gives the measure afterwards."""
    ti, tf, buf, gram, grad, sized = law
    Q, W, QD, DW, QDD, TM, TD, ME = rows
    _packed_law_rows(ti, tf, Q, W, QD, DW, buf, QDD, TM, TD, gram, grad, sized)


def _law_measure(law):
    """M12's conditioning ``sigma_min / sigma_max`` at the state of the last :func:`_law_rows`
    (``kernels._packed_measures`` of its Gram row): ``kernels._packed_rows``' ``MEASURE``."""
    gram = law[3]
    return _measure(gram[0, 0], gram[0, 1], gram[0, 2], gram[0, 3], gram[0, 4], gram[0, 5])


def _rhs(t, y, law, rows, motion, wash, threshold, f, want):
    """Eq. (8) (+ the washout) at ``(t, y)`` into ``f = [q_dot, q_ddot]``; returns the status
    (RUNNING, or SINGULAR / NON_FINITE where ``integrate``'s right-hand side raises ``_Stop``) and
    the measure ``sigma_min/sigma_max`` of M12 at ``q``: computed when ``want`` or when the status
    is not RUNNING (it decides SINGULAR against NON_FINITE), else NaN. The measure's eigensolve is
    ~25 % of an evaluation and the loop reads it at one stage of the 12-15 of a step (the last, for
    the singularity event), so the others skip it: the same steps, the same samples."""
    has_wash, gains = wash
    Q, W, QD, DW, QDD, TM, TD, ME = rows
    n = y.shape[0] // 2
    _motion_at(t, motion, W[0], DW[0])
    for i in range(n):
        Q[0, i] = y[i]
        QD[0, i] = y[n + i]
    _law_rows(law, rows)
    measure = _law_measure(law) if want else np.nan
    s = 0.0
    for i in range(n):
        a = QDD[0, i]
        if has_wash:
            a += restoring_term(y[i], y[n + i], t, gains[0, i], gains[1, i], gains[2, i], gains[3, i], gains[4, i])
        f[i] = y[n + i]
        f[n + i] = a
        s += a
    if not math.isfinite(s):
        if not want:
            measure = _law_measure(law)
        return (NON_FINITE if measure >= threshold else SINGULAR), measure
    return RUNNING, measure


def _measure_at(y, law, rows):
    """M12's conditioning at the motor angles of ``y`` alone (the event function: frame at rest,
    motors at rest, as ``simulate``'s ``singular``)."""
    Q, W, QD, DW, QDD, TM, TD, ME = rows
    n = y.shape[0] // 2
    for i in range(3):
        W[0, i] = 0.0
        DW[0, i] = 0.0
    for i in range(n):
        Q[0, i] = y[i]
        QD[0, i] = 0.0
    _law_rows(law, rows)
    return _law_measure(law)


def _copy(src, dst):
    """``dst[:] = src`` as a loop (a slice assignment may allocate a temporary: no NRT here)."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


def _rms(x, scale):
    s = 0.0
    for i in range(x.shape[0]):
        v = x[i] / scale[i]
        s += v * v
    return math.sqrt(s / x.shape[0])


def _dense(K, h, y_old, y_new, f_new, t_old, law, rows, motion, wash, threshold, ytmp, F):
    """The dense output of the accepted step ``t_old -> t_old + h`` (scipy's ``_dense_output_impl``):
    three more stages into ``K[13:16]``, then ``F (7, m)``. Returns ``(status, t, measure)`` of a
    stage that stopped (status RUNNING when none did)."""
    m = y_old.shape[0]
    for s in range(N_STAGES + 1, N_STAGES + 4):
        a = _A_EXTRA[s - N_STAGES - 1]
        for i in range(m):
            acc = 0.0
            for j in range(s):
                acc += K[j, i] * a[j]
            ytmp[i] = y_old[i] + acc * h
        ts = t_old + _C_EXTRA[s - N_STAGES - 1] * h
        st, meas = _rhs(ts, ytmp, law, rows, motion, wash, threshold, K[s], False)
        if st != RUNNING:
            return st, ts, meas
    for i in range(m):
        dy = y_new[i] - y_old[i]
        F[0, i] = dy
        F[1, i] = h * K[0, i] - dy
        F[2, i] = 2.0 * dy - h * (f_new[i] + K[0, i])
        for r in range(4):
            acc = 0.0
            for j in range(N_STAGES + 4):
                acc += _D[r, j] * K[j, i]
            F[3 + r, i] = h * acc
    return RUNNING, t_old, 0.0


def _dense_eval(t, t_old, h, y_old, F, out):
    """scipy's ``Dop853DenseOutput`` at one time into ``out``."""
    x = (t - t_old) / h
    m = y_old.shape[0]
    for i in range(m):
        v = 0.0
        for r in range(6, -1, -1):
            v += F[r, i]
            if (6 - r) % 2 == 0:
                v *= x
            else:
                v *= 1.0 - x
        out[i] = v + y_old[i]


def _first(y, law, rows, motion, wash, threshold, t_end, rtol, atol, f, ytmp, fs, ist, scale, f1):
    """``f = fun(0, y)`` and scipy's ``select_initial_step`` (order 7, no max step); 2 evaluations.
    ``scale, f1 (m,)``: scratch."""
    m = y.shape[0]
    st, meas = _rhs(0.0, y, law, rows, motion, wash, threshold, f, False)
    ist[0] += 1
    if st != RUNNING:
        return st, meas
    for i in range(m):
        scale[i] = atol + abs(y[i]) * rtol
    d0 = _rms(y, scale)
    d1 = _rms(f, scale)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, t_end)
    for i in range(m):
        ytmp[i] = y[i] + h0 * f[i]
    st, meas = _rhs(h0, ytmp, law, rows, motion, wash, threshold, f1, False)
    ist[0] += 1
    if st != RUNNING:
        fs[0] = h0       # where it stopped (t of the trial), y in ytmp
        return st, meas
    for i in range(m):
        f1[i] = f1[i] - f[i]
    d2 = _rms(f1, scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** INITIAL_EXPONENT
    fs[1] = min(100.0 * h0, h1, t_end)
    return RUNNING, 0.0


def run(y, f, fs, ist, law, motion, wash, threshold, event, t_end, rtol, atol, grid, Y, max_steps,
        keep_dense, dense_t, dense_F, dense_y, y_stop, work):
    """Advance DOP853 by up to ``max_steps`` accepted steps (one chunk); the state lives in the
    caller's arrays so that the next call continues where this one stopped.

    ``y, f (m,)``: the state and its derivative at ``fs[0]``; ``fs = [t, h_abs, t_stop, measure]``;
    ``ist = [nfev, next grid row, status, accepted, rejected, started, small steps in a row]``; ``law = (ti, tf, buf, gram,
    grad, sized)`` the packed tree, the kernel's scratch and ``kernels.sized_for``'s; ``motion``
    from :func:`pack_motion`; ``wash = (active, gains (5, n))``; ``event``: stop where M12's conditioning crosses ``threshold``; ``grid
    (T,)`` output times and ``Y (T, m)`` the rows sampled so far; with ``keep_dense`` the chunk's
    steps' ``t_old, h`` into ``dense_t (max_steps, 2)``, ``F`` and ``y_old`` into ``dense_F
    (max_steps, 7, m)`` and ``dense_y (max_steps, m)``. On a stop, ``y_stop`` is the state where it
    stopped. ``work`` is the loop's scratch (:func:`scratch`). Returns the number of steps written to
    the dense buffers.

    Compiled without numba's reference counting (NRT), like the kernels it calls: every array comes
    from the caller (:func:`scratch`), so nothing is allocated and no view the loop makes (``K[s]``,
    the rows) costs an atomic reference-count pair: 1.06 -> 0.73 us a right-hand side (DGG, A/B in one
    process, the same samples bit for bit)."""
    m = y.shape[0]
    rows, ytmp, K, F, y_new, f_new, scale, f1 = work
    T = grid.shape[0]
    if ist[5] == 0:                                   # the solver's construction
        ist[5] = 1
        st, meas = _first(y, law, rows, motion, wash, threshold, t_end, rtol, atol, f, ytmp, fs, ist, scale, f1)
        if st != RUNNING:
            ist[2] = st
            fs[3] = meas
            if ist[0] == 1:
                fs[2] = 0.0
                _copy(y, y_stop)
            else:
                fs[2] = fs[0]
                _copy(ytmp, y_stop)
            fs[0] = 0.0
            return 0
        if t_end == 0.0:
            ist[2] = FINISHED
    kept = 0
    steps = 0
    while ist[2] == RUNNING and steps < max_steps:
        t = fs[0]
        if t == t_end:
            ist[2] = FINISHED
            break
        min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
        h_abs = fs[1]
        if h_abs < min_step:
            h_abs = min_step
        rejected = False
        h = 0.0
        t_new = t
        meas_new = 1.0
        while True:
            if h_abs < min_step:
                ist[2] = SOLVER_FAILED
                fs[2] = t
                _copy(y, y_stop)
                return kept
            t_new = t + h_abs
            if t_new - t_end > 0.0:
                t_new = t_end
            h = t_new - t
            h_abs = abs(h)
            # rk_step: K[0] = f, 11 stages, the 8th-order solution, then f_new (stage 13)
            for i in range(m):
                K[0, i] = f[i]
            for s in range(1, N_STAGES):
                a = _A[s]
                for i in range(m):
                    acc = 0.0
                    for j in range(s):
                        acc += K[j, i] * a[j]
                    ytmp[i] = y[i] + acc * h
                ts = t + _C[s] * h
                st, meas = _rhs(ts, ytmp, law, rows, motion, wash, threshold, K[s], False)
                ist[0] += 1
                if st != RUNNING:
                    ist[2] = st
                    fs[2], fs[3] = ts, meas
                    _copy(ytmp, y_stop)
                    return kept
            for i in range(m):
                acc = 0.0
                for j in range(N_STAGES):
                    acc += K[j, i] * _B[j]
                y_new[i] = y[i] + h * acc
            st, meas_new = _rhs(t + h, y_new, law, rows, motion, wash, threshold, f_new, True)
            ist[0] += 1
            if st != RUNNING:
                ist[2] = st
                fs[2], fs[3] = t + h, meas_new
                _copy(y_new, y_stop)
                return kept
            for i in range(m):
                K[N_STAGES, i] = f_new[i]
                scale[i] = atol + max(abs(y[i]), abs(y_new[i])) * rtol
            # DOP853's error norm (scipy's _estimate_error_norm)
            e5 = 0.0
            e3 = 0.0
            for i in range(m):
                a5 = 0.0
                a3 = 0.0
                for j in range(N_STAGES + 1):
                    a5 += K[j, i] * _E5[j]
                    a3 += K[j, i] * _E3[j]
                a5 /= scale[i]
                a3 /= scale[i]
                e5 += a5 * a5
                e3 += a3 * a3
            if e5 == 0.0 and e3 == 0.0:
                err = 0.0
            else:
                err = h_abs * e5 / math.sqrt((e5 + 0.01 * e3) * m)
            if err < 1.0:
                if err == 0.0:
                    factor = MAX_FACTOR
                else:
                    factor = min(MAX_FACTOR, SAFETY * err ** ERROR_EXPONENT)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            h_abs *= max(MIN_FACTOR, SAFETY * err ** ERROR_EXPONENT)
            rejected = True
            ist[4] += 1
        # accepted: t -> t_new
        ist[3] += 1
        steps += 1
        t_old = t
        hit = event and not (meas_new - threshold >= 0.0)
        need = keep_dense or hit or (ist[1] < T and grid[ist[1]] <= t_new)
        if need:
            st, ts, meas = _dense(K, h, y, y_new, f_new, t_old, law, rows, motion, wash, threshold, ytmp, F)
            ist[0] += 3
            if st != RUNNING:
                ist[2] = st
                fs[2], fs[3] = ts, meas
                _copy(ytmp, y_stop)
                return kept
            if keep_dense:
                dense_t[kept, 0], dense_t[kept, 1] = t_old, h
                for r in range(7):
                    _copy(F[r], dense_F[kept, r])
                _copy(y, dense_y[kept])
                kept += 1
        t_last = t_new
        if hit:                                       # locate the crossing: event >= 0 at t_old, < 0 at t_new
            lo, hi = t_old, t_new
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                _dense_eval(mid, t_old, h, y, F, ytmp)
                if not (_measure_at(ytmp, law, rows) - threshold >= 0.0):
                    hi = mid
                else:
                    lo = mid
            _dense_eval(hi, t_old, h, y, F, y_stop)
            fs[2], fs[3] = hi, _measure_at(y_stop, law, rows)
            ist[2] = CROSSED
            t_last = hi
        while ist[1] < T and grid[ist[1]] <= t_last:
            _dense_eval(grid[ist[1]], t_old, h, y, F, Y[ist[1]])
            ist[1] += 1
        if hit:
            return kept
        for i in range(m):
            y[i] = y_new[i]
            f[i] = f_new[i]
        fs[0] = t_new
        fs[1] = h_abs
        if t_new - t_end >= 0.0:
            ist[2] = FINISHED
        elif h < MIN_STEP_OF_DURATION * t_end:        # MIN_STEP_OF_DURATION's rule: so many small steps in a row
            ist[6] += 1
            if ist[6] >= SMALL_STEPS_IN_A_ROW:
                ist[2] = SOLVER_FAILED
                fs[2] = t_new
                _copy(y, y_stop)
                return kept
        else:
            ist[6] = 0
    return kept


# the right-hand side's helpers inlined at numba's IR level: a call boundary passes ~30 arrays
# (the tree, the rows, the motion) with their reference counts, ~0.5 us a call (measured: 2.0 ->
# 1.5 us a right-hand side, DGG). The cold compile (~24 s at load 5.7, the renderer group's 18 s in
# the same run) is not shortened by inlining more (_first, _dense too: 36 s at load 8) nor by not
# inlining _rhs (22 s): it is LLVM optimizing run with the kernels' code linked in. Without NRT
# (no reference-count calls to optimize away) it is shorter: 11.8 -> 6.8 s CPU (28.4 -> 14.8 s wall
# at load 5.5, one after the other).
_motion_at = njit(inline="always", **_JIT_NO_NRT)(_motion_at)
_law_rows = njit(inline="always", **_JIT_NO_NRT)(_law_rows)
_law_measure = njit(inline="always", **_JIT_NO_NRT)(_law_measure)
_rhs = njit(inline="always", **_JIT_NO_NRT)(_rhs)
_measure_at = njit(inline="always", **_JIT_NO_NRT)(_measure_at)
_copy = njit(inline="always", **_JIT_NO_NRT)(_copy)
_rms = njit(**_JIT_NO_NRT)(_rms)
_dense = njit(**_JIT_NO_NRT)(_dense)
_dense_eval = njit(**_JIT_NO_NRT)(_dense_eval)
_first = njit(**_JIT_NO_NRT)(_first)
run = njit(**_JIT_NO_NRT)(run)


# --------------------------------------------------------------------------------------------------
# the Python side: packing the motion and the washout, the chunked driver, the dense solution


def pack_motion(motion):
    """The tuple :func:`run` takes for ``motion``, or None when the motion has no compiled twin
    (then ``simulate`` uses scipy's stepper): an :class:`~igen_cli.sim.motion.AxisSine` (eq. 9), a
    :class:`~igen_cli.sim.motion.SineSum` of them, a :class:`~igen_cli.sim.motion.SampledMotion`,
    or one of these faded in from rest (:class:`~igen_cli.sim.precheck.FadedMotion`: the bench's
    motion, which the pre-check of every ``igen run`` and stability-map point integrates)."""
    from .motion import SampledMotion, sine_terms
    from .precheck import FadedMotion

    fade = 0.0
    if isinstance(motion, FadedMotion):      # fade_s <= 0: no fade, as FadedMotion's smoothstep
        motion, fade = motion.motion, max(float(motion.fade_s), 0.0)
    none1, none2, none3 = np.zeros(1), np.zeros((1, 3)), np.zeros((1, 1, 3))
    terms = sine_terms(motion)
    if terms is not None:
        U, amp, freq, phase = terms
        return (SINES, U, amp, freq, phase, np.zeros(2), none3, none3, 0.0, fade)
    if isinstance(motion, SampledMotion):
        return (PPOLY, none2, none1, none1, none1, np.ascontiguousarray(motion._breaks, dtype=np.float64),
                np.ascontiguousarray(motion._c, dtype=np.float64), np.ascontiguousarray(motion._dc, dtype=np.float64),
                float(motion.t0), fade)
    return None


def pack_washout(washout, n):
    """``(active, gains (5, n))`` for :func:`run` (the rows of :attr:`Washout.gains`)."""
    if washout is None:
        return (False, np.zeros((5, n)))
    return (True, np.ascontiguousarray(washout.gains, dtype=np.float64))


ALIGN_BYTES = 64


def _aligned(shape, dtype=np.float64):
    """Zeros of ``shape`` starting on a :data:`ALIGN_BYTES` boundary (a cache line, an AVX-512
    vector). Why: LLVM vectorizes the kernels' loops with a peel that depends on where an array
    starts, so the same run summed in another order at the last bit depending on where numpy's
    allocator put the scratch; near a singular configuration (the robust inverse on) that bit grew
    into a different trajectory: a washout design's scores differed by 1e-10 to 6e-5 between two
    processes (the shared log, the prototype), never within one allocation pattern. Aligned, every
    run of the same inputs gives the same bits."""
    dtype = np.dtype(dtype)
    shape = (shape,) if isinstance(shape, (int, np.integer)) else tuple(shape)
    n = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    raw = np.zeros(n + ALIGN_BYTES, np.uint8)
    off = (-raw.ctypes.data) % ALIGN_BYTES
    return raw[off:off + n].view(dtype).reshape(shape)


def _aligned_copy(a, dtype=np.float64):
    """``a`` itself when C-contiguous and on an :data:`ALIGN_BYTES` boundary, else copied into an
    :func:`_aligned` array (of its own dtype when it has one)."""
    a = np.asarray(a)
    if a.flags.c_contiguous and a.ctypes.data % ALIGN_BYTES == 0:
        return a
    out = _aligned(a.shape, a.dtype if a.dtype.kind in "iuf" else dtype)
    out[...] = a
    return out


_PACKED = []


def _packed_aligned(packed):
    """``packed`` (:func:`pack_motion`'s tuple) with its arrays :func:`_aligned`, kept for the last
    tuple of the same arrays (a washout design integrates a dozen trials along one log, whose
    spline's coefficients, 4 MB for 120 s, are then copied once)."""
    def same(a, b):      # the spline's arrays by identity; the scalars and pack_motion's small fresh arrays by value
        if isinstance(a, np.ndarray) and isinstance(b, np.ndarray):
            return a is b or (a.size <= 64 and a.shape == b.shape and np.array_equal(a, b))
        return type(a) is type(b) and a == b
    if _PACKED and len(_PACKED[0]) == len(packed) and all(same(a, b) for a, b in zip(_PACKED[0], packed)):
        return _PACKED[1]
    out = tuple(_aligned_copy(x) if isinstance(x, np.ndarray) else x for x in packed)
    _PACKED[:] = [packed, out]
    return out


def scratch(m):
    """The scratch of :func:`run` for a state of ``m = 2 n`` floats: the kernel's state rows ``(Q,
    OMEGA, QDOT, DOMEGA, Q_DDOT, TAU_M, TAU_DES, MEASURE)`` (one row each), ``ytmp``, the stages
    ``K (16, m)``, the dense output ``F (7, m)``, ``y_new``, ``f_new``, ``scale``, ``f1``."""
    n = m // 2
    rows = (_aligned((1, n)), _aligned((1, 3)), _aligned((1, n)), _aligned((1, 3)), _aligned((1, n)),
            _aligned((1, n)), _aligned((1, 3)), _aligned(1))
    return (rows, _aligned(m), _aligned((N_STAGES + 4, m)), _aligned((7, m)), _aligned(m), _aligned(m),
            _aligned(m), _aligned(m))


class DenseSolution:
    """The continuous solution of a compiled run (``keep_dense``): scipy's ``OdeSolution`` of its
    ``Dop853DenseOutput`` steps, called the same way (``sol(t)`` -> ``(m,)`` for a float, ``(m, T)``
    for an array; at a step boundary the earlier step, as scipy)."""

    def __init__(self, steps, F, y_old):
        self.t_old, self.h = steps[:, 0].copy(), steps[:, 1].copy()
        self.ts = np.append(self.t_old, self.t_old[-1] + self.h[-1])
        self.F, self.y_old = F, y_old

    def __call__(self, t):
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        k = np.clip(np.searchsorted(self.ts, tt, side="left") - 1, 0, self.h.size - 1)
        x = ((tt - self.t_old[k]) / self.h[k])[:, None]
        F = self.F[k]
        y = np.zeros((tt.size, self.y_old.shape[1]))
        for i in range(7):
            y += F[:, 6 - i]
            y *= x if i % 2 == 0 else 1.0 - x
        y += self.y_old[k]
        return y[0] if scalar else y.T


class CompiledRun:
    """What :func:`integrate` returns: ``Y`` the output rows sampled (``rows`` of them, on the
    grid's first times), ``t_reached``, ``status`` (``ok`` or a :data:`STATUS` value), ``crossed``
    (stopped by the singularity event, not by a non-finite right-hand side), where it stopped
    (``t_stop``, ``y_stop``, ``measure``), ``nfev``, accepted ``steps``, ``rejected`` steps and,
    with ``keep_dense``, ``sol``; ``crawled``: a ``solver_failed`` by :data:`SMALL_STEPS_IN_A_ROW`
    (not by a rejected step at the float spacing)."""

    def __init__(self, Y, rows, t_reached, status, crossed, t_stop, y_stop, measure, nfev, steps, rejected, sol,
                 crawled=False):
        self.crawled = crawled
        self.Y, self.rows, self.t_reached, self.status, self.crossed = Y, rows, t_reached, status, crossed
        self.t_stop, self.y_stop, self.measure = t_stop, y_stop, measure
        self.nfev, self.steps, self.rejected, self.sol = nfev, steps, rejected, sol


def warmup(fast):
    """Compile (or load from numba's cache) the integrator now, inside
    :func:`igen_cli.model.jitcache.compiling` (the CLI's "compiling igen's kernels, once" notice):
    a run of zero length compiles every path of :func:`run` (and costs microseconds once it is).
    Returns ``fast``."""
    from ..model.jitcache import compiling
    from .motion import AxisSine

    version = sized_for(fast._ti, fast.n) is not None     # the generic or the DGG-sized run
    if version in _warmed:          # once per version and process (a design warms up per trial: 0.7 ms each)
        return fast
    call = (fast, pack_motion(AxisSine()), None, np.zeros(2 * fast.n), 0.0, 1e-6, 1e-9, 0.0, True, np.zeros(1))
    # asked of this call's own signature: the DGG's sized version compiles beside a cached generic one
    with compiling((run,), "integrator", args=_run_args(*call, chunk=4096, keep_dense=False)):
        integrate(*call)
    _warmed.add(version)
    return fast


_warmed = set()
"""The versions of :func:`run` :func:`warmup` has compiled or loaded in this process."""


def _run_args(fast, motion, washout, y0, t_end, rtol, atol, threshold, event, grid, chunk, keep_dense):
    """:func:`run`'s arguments for :func:`integrate` (its types pick the compiled version: the
    DGG's sizes are one, :func:`warmup` asks whether it is compiled)."""
    y = _aligned(np.shape(y0))          # every array the loop computes in starts on a cache line (_aligned)
    y[:] = np.asarray(y0, dtype=np.float64)
    motion = _packed_aligned(motion)
    m = y.size
    f = _aligned(m)
    fs = np.array([0.0, 0.0, 0.0, np.nan])
    ist = np.zeros(7, dtype=np.int64)          # [.., started, accepted steps in a row below the floor]
    grid = np.ascontiguousarray(grid, dtype=np.float64)
    Y = _aligned((grid.size, m))
    y_stop = _aligned(m)
    law = (_aligned_copy(fast._ti), _aligned_copy(fast._tf), _aligned(fast._buf.shape), _aligned((1, 6)),
           _aligned(m // 2),
           sized_for(fast._ti, m // 2))      # the DGG's sizes as constants (one compiled version of run each)
    work = scratch(m)
    active, gains = pack_washout(washout, m // 2)
    wash = (active, _aligned_copy(gains))
    cap = chunk if keep_dense else 1
    dt, dF, dy = _aligned((cap, 2)), _aligned((cap, 7, m)), _aligned((cap, m))
    return (y, f, fs, ist, law, motion, wash, float(threshold), bool(event), float(t_end), float(rtol), float(atol),
            grid, Y, chunk, bool(keep_dense), dt, dF, dy, y_stop, work)


def integrate(fast, motion, washout, y0, t_end, rtol, atol, threshold, event, grid, progress=None,
              keep_dense=False, chunk=4096, stop=None) -> CompiledRun:
    """Integrate eq. (8) from ``y0`` at ``t = 0`` to ``t_end`` with the compiled DOP853 (:func:`run`).

    Parameters
    ----------
    fast : igen_cli.model.fast.FastRenderer
        The device and ``I_a`` (its packed tree: the law, with the singularity-robust inverse when
        it was built with one).
    motion : tuple
        :func:`pack_motion`'s.
    washout : igen_cli.control.washout.Washout or None
        Its restoring accelerations are added to eq. (8)'s.
    y0 : array_like, shape (2 n,)
        ``[q, q_dot]`` at t = 0.
    t_end, rtol, atol : float
        As scipy's ``t_bound``, ``rtol``, ``atol``.
    threshold : float
        M12's conditioning below which a non-finite right-hand side is reported ``singular``.
    event : bool
        Stop where the conditioning crosses ``threshold`` (off with the singularity-robust inverse).
    grid : numpy.ndarray, shape (T,)
        The output times (increasing, from 0).
    progress : callable, optional
        ``progress(t)`` after each chunk of ``chunk`` steps.
    keep_dense : bool
        Keep every step's dense output (``CompiledRun.sol``).
    stop : callable, optional
        ``stop(rows, Y) -> bool`` after each chunk of ``chunk`` steps, with the ``rows`` output rows
        sampled so far in ``Y[:rows]``: True ends the run there, status ``stopped`` (the states up to
        that chunk's last step are kept; a washout design gives up a trial that broke a limit).
    """
    args = _run_args(fast, motion, washout, y0, t_end, rtol, atol, threshold, event, grid, chunk, keep_dense)
    y, _, fs, ist = args[:4]                      # the loop's state and output, read between its chunks
    Y, dt, dF, dy, y_stop = args[13], *args[16:20]
    parts = []
    while True:
        kept = run(*args)
        if keep_dense and kept:
            parts.append((dt[:kept].copy(), dF[:kept].copy(), dy[:kept].copy()))
        if progress is not None and ist[3]:
            progress(float(fs[0]))
        if ist[2] != RUNNING:
            break
        if stop is not None and stop(int(ist[1]), Y):
            break
    status = "ok" if ist[2] == FINISHED else "stopped" if ist[2] == RUNNING else STATUS[int(ist[2])]
    crossed = ist[2] == CROSSED
    if status == "stopped":
        fs[2] = fs[0]
        y_stop[:] = y
    t_reached = float(fs[2]) if crossed else float(fs[0])
    sol = None
    if keep_dense and parts:
        sol = DenseSolution(*(np.concatenate(p) for p in zip(*parts)))
    return CompiledRun(Y, int(ist[1]), t_reached, status, crossed, float(fs[2]), y_stop.copy(), float(fs[3]),
                       int(ist[0]), int(ist[3]), int(ist[4]), sol, bool(ist[6] >= SMALL_STEPS_IN_A_ROW))
