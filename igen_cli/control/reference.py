"""The motor references: eq. (8) integrated over one loop tick (paper, section V; issue 9).

Eq. (8) fixes the torque on the frame and leaves the motors free inside that constraint. Those free
dynamics have an undamped *nutation* mode (a gimbal rate times the wheel momentum is a torque about
the other gimbal, which eq. 8 answers with an acceleration of that gimbal): linearised, about 5 Hz
for the prototype at 2000 rpm and 33 Hz for the DGG at 1000 rpm. Its eigenvalues lie on the
imaginary axis, so the integrator alone decides whether it grows:

* semi-implicit (symplectic) Euler, which the bench used until issue 9, is not symplectic for
  velocity-dependent accelerations: it amplifies the mode at about ``w^2 h / 2`` per second
  (+0.51/s predicted, +0.58/s measured for the prototype at 2000 rpm and 1 kHz). The prescribed
  motion alone, no bench at all, then fails after 8.3 s (DGG: 0.36 s). This is the paper's
  "divergences happen through the numerical integration of (8)".
* classical RK4 over the tick (:func:`advance_reference`) damps it at ``w^6 h^5 / 144`` per second,
  about zero: along the same motion the gimbals' nutation amplitude stays constant
  (``tests/test_reference.py``). Its stability limit ``w h < 2.83`` is
  far above the mode at every built-in device and speed (``w h = 0.21`` for the DGG at 1000 rpm and
  1 kHz).

**A neutral step is not yet a damped mode.** RK4 keeps the mode from growing by itself, but what
excites it (gyro noise, the hand, the estimate's lag) leaves the gimbals ringing at its frequency,
and through the bench it grew (DGG 1000 rpm x0.5: +0.19/s, diverged at 43-46 s). The nutation
damper (:mod:`igen_cli.control.nutation`, designed from the model per wheel speed) adds ``-c
HP2(q_dot_ref)`` to the damped motors' accelerations at every stage; the high-pass's state ``(x1,
x2)`` is part of the RK4 state (``nut`` rows 3-4, driven by the stage's ``q_dot``), so both bench
loops advance it in the same call. ``nut`` zero (off, every device where the mode would sit in the
rendering band): its arithmetic is skipped, eq. (8) exactly.

**The estimate's lag is predicted away.** The rate filter, the IMU's low-pass and the serial line
make the estimate ``Omega`` about 6 ms old (``bench.omega_lead_ms``). Eq. (8) cancels the wheels'
gyroscopic torque ``Omega x h`` against the gimbals' ``h x q_dot``, so a lag ``delta`` leaves about
``|h| |Omega_dot| delta`` of torque error, in proportion to wheel momentum: along the paper's motion
at 0.5 I_t a 5.5 ms lag costs the DGG and the flywheel concept 11 % in band at 500 rpm, 21 % at
1000, 43 % at 2000 (ideal law, delayed input). The law therefore gets ``Omega + lead Omega_dot``:
measured on the simulated bench (flywheels 500 rpm, 0.5 I_t, 20 s) 8.9 -> 4.3 % in band; DGG 1000
rpm 19.4 -> 8.2 %.

Within the tick the frame's rate is extrapolated with the estimated acceleration,
``Omega(t + s) = Omega + s Omega_dot``, the washout's restoring term
(:func:`igen_cli.control.washout.restoring_term`) is added at every stage, and the four stages are
four calls of the compiled rendering law, inside one compiled call (compiled without numba's
reference counting, which cost as much as the four laws: issue 14).

The law is the renderer's: with the singularity-robust inverse packed into ``tf``
(``FastRenderer(..., sr_threshold=, sr_damping=)``, issue 10, docs/real-motions.md) every stage
uses it (last edited with the kernels' ``_sr`` parameters: this file's cache must not predate them).
"""

from __future__ import annotations

import numpy as np

from ..model.jitcache import njit
from ..model.compiled.entries import generic as generic_kernel
from ..model.compiled.entries import law_of
from ..model.compiled.kernels import _add_frame_torque
from .washout import restoring_term

_JIT = dict(cache=True, error_model="numpy", nogil=True)
_JIT_NO_NRT = dict(_JIT, _nrt=False)
# the stages allocate nothing (one work array per call, from advance_reference): compiled without
# NRT reference counts, which cost about as much as the four rendering laws (see model/compiled/kernels.py)


@njit(**_JIT_NO_NRT)
def _stage(ti, tf, law, q, v, omega, domega, s, lead, wash, t_wash, buf, acc, w, out, tau_x, extra):
    """Eq. (8) plus the washout at ``(q, v)`` and ``(Omega + lead Omega_dot) + s Omega_dot``: the accelerations into
    ``acc``; the render output ``[q_ddot, tau_m, tau_des, measure]`` (and 6 floats of scratch) into
    ``out (3 n + 10,)``; ``w (3,)`` scratch. ``extra``: the law also asks for ``tau_x`` more torque on
    the frame (the torque loop's correction, :func:`~igen_cli.model.compiled.kernels._add_frame_torque`,
    on the mass matrix ``law`` left in ``buf``). ``law``: the tree's one-state rendering law as an
    address pair (:mod:`igen_cli.model.compiled.entries`)."""
    n = q.shape[0]
    for a in range(3):
        w[a] = (omega[a] + lead * domega[a]) + s * domega[a]
    law_of(law[0], law[1])(ti, tf, q, w, v, domega, buf, out)
    if extra:
        _add_frame_torque(ti, tf, buf, tau_x, out)
    for k in range(n):
        acc[k] = out[k] + restoring_term(q[k], v[k], t_wash + s, wash[0, k], wash[1, k], wash[2, k],
                                         wash[3, k], wash[4, k])


@njit(**_JIT_NO_NRT)
def _euler(q0, v0, rate, acc, h, q, v):
    """One RK4 stage's state: ``q = q0 + h rate``, ``v = v0 + h acc``."""
    for k in range(q0.shape[0]):
        q[k] = q0[k] + h * rate[k]
        v[k] = v0[k] + h * acc[k]


def _work_size(n):
    """Floats of :func:`advance_reference_into`'s scratch for ``n`` motors."""
    return 25 * n + 13


reference_work_size = njit(**_JIT_NO_NRT)(_work_size)


@njit(**_JIT_NO_NRT)
def _damp(nut, v, x1, x2, k1, k2, acc):
    """The nutation damper at one RK4 stage (:mod:`igen_cli.control.nutation`): for each damped
    motor (``nut[0, k] = c != 0``) the high-pass ``HP2`` of the stage's rate ``v`` from its state
    ``(x1, x2)``, ``y = v - w_c^2 x1 - 2 zeta_f w_c x2``; the state's rates into ``k1 = x2, k2 = y``
    and ``-c y`` added to ``acc``."""
    for k in range(v.shape[0]):
        c = nut[0, k]
        if c != 0.0:
            y = v[k] - nut[1, k] * x1[k] - nut[2, k] * x2[k]
            k1[k] = x2[k]
            k2[k] = y
            acc[k] -= c * y
        else:
            k1[k] = 0.0
            k2[k] = 0.0


def advance_reference(ti, tf, ref, omega, domega, wash, t_wash, dt, buf, out, lead=0.0, nut=None, tau_x=None,
                      law=None):
    """Advance ``ref (2, n) = [q_ref, q_dot_ref]`` in place by one classical RK4 step of eq. (8)
    plus the washout's restoring term (see the module docstring) and the nutation damper.

    ``lead`` (s): the estimate ``omega`` is that old (the rate filter's group delay, the sensor's,
    the line's); the law gets it predicted forward, ``Omega + lead Omega_dot`` (see the module
    docstring: the gyroscopic terms turn a lag into torque error in proportion to wheel speed).

    ``nut (5, n)``: the nutation damper (:func:`igen_cli.control.nutation.params`), its high-pass
    state (rows 3-4) integrated in the same RK4 step and updated in place; None or zeros: off (its
    arithmetic skipped: eq. 8 alone; the same bits with zeros as with None).

    ``ti, tf``: the packed tree of :class:`~igen_cli.model.fast.FastRenderer`; ``wash (5, n)``: the
    washout gains (:attr:`~igen_cli.control.washout.Washout.gains`, zeros for none), evaluated at
    ``t_wash`` (time since rendering started). ``out (2 n + 4,)`` receives ``[q_ddot (n), tau_m (n),
    tau_des (3), measure]``: the step's mean acceleration ``(k1 + 2 k2 + 2 k3 + k4) / 6`` (the one that
    moves ``q_dot_ref`` over the tick, the feed-forward's), eq. (6)'s motor torques and eq. (7)'s
    torque at the tick's start, and the smallest singularity measure of the four stages (the
    caller checks it against the threshold). ``buf`` is the renderer's scratch buffer. ``law``: the
    tree's one-state law as an address pair (:func:`igen_cli.model.compiled.entries.kernel`;
    None: the generic kernel). From Python (the compiled ticks call :func:`advance_reference_into`)."""
    n = ref.shape[1]
    d = np.zeros((5, n)) if nut is None else nut
    x = np.zeros(3) if tau_x is None else tau_x
    if law is None:
        law = generic_kernel("law")
    advance_reference_into(ti, tf, law, ref, omega, domega, wash, t_wash, dt, buf, out,
                           np.empty(_work_size(n)), lead, d, x)


@njit(**_JIT_NO_NRT)
def advance_reference_into(ti, tf, law, ref, omega, domega, wash, t_wash, dt, buf, out, work, lead, nut, tau_x):
    """:func:`advance_reference` with its arrays carved from ``work`` (:func:`reference_work_size`
    floats): no allocation (what the compiled bench's block, itself compiled without NRT, calls).

    The nutation damper ``nut`` (:func:`_damp`) is part of the RK4 state: ``(q, q_dot, x1, x2)``,
    ``x = (x1, x2)`` the high-pass state of each damped motor, driven by that stage's ``q_dot``.
    ``tau_x (3,)``: torque asked of the frame beyond eq. (7)'s at every stage (the torque loop's
    correction, :mod:`igen_cli.control.torque_loop`); zeros: skipped, eq. (8) exactly."""
    n = ref.shape[1]
    q0, v0 = work[0:n], work[n:2 * n]
    a1, a2, a3, a4 = work[2 * n:3 * n], work[3 * n:4 * n], work[4 * n:5 * n], work[5 * n:6 * n]
    q, v = work[6 * n:7 * n], work[7 * n:8 * n]
    v2, v3 = work[8 * n:9 * n], work[9 * n:10 * n]
    w, stage = work[10 * n:10 * n + 3], work[10 * n + 3:13 * n + 13]
    o = 13 * n + 13                              # the damper's: state at the tick's start, stage, rates
    x10, x20, x1, x2 = work[o:o + n], work[o + n:o + 2 * n], work[o + 2 * n:o + 3 * n], work[o + 3 * n:o + 4 * n]
    o += 4 * n
    kx = work[o:o + 8 * n]
    damped = False
    extra = tau_x[0] != 0.0 or tau_x[1] != 0.0 or tau_x[2] != 0.0
    for k in range(n):
        q0[k] = ref[0, k]
        v0[k] = ref[1, k]
        x10[k] = nut[3, k]
        x20[k] = nut[4, k]
        damped = damped or nut[0, k] != 0.0
    _stage(ti, tf, law, q0, v0, omega, domega, 0.0, lead, wash, t_wash, buf, a1, w, stage, tau_x, extra)
    if damped:
        _damp(nut, v0, x10, x20, kx[0:n], kx[n:2 * n], a1)
    for k in range(2 * n + 3):
        out[k] = stage[k]
    measure = stage[2 * n + 3]
    h = 0.5 * dt
    _euler(q0, v0, v0, a1, h, q, v2)             # stage 2 at q0 + h k1q, v0 + h k1v (k1q = v0)
    _stage(ti, tf, law, q, v2, omega, domega, h, lead, wash, t_wash, buf, a2, w, stage, tau_x, extra)
    if damped:
        _euler(x10, x20, kx[0:n], kx[n:2 * n], h, x1, x2)
        _damp(nut, v2, x1, x2, kx[2 * n:3 * n], kx[3 * n:4 * n], a2)
    measure = min(measure, stage[2 * n + 3])
    _euler(q0, v0, v2, a2, h, q, v3)             # stage 3: k2q = v2
    _stage(ti, tf, law, q, v3, omega, domega, h, lead, wash, t_wash, buf, a3, w, stage, tau_x, extra)
    if damped:
        _euler(x10, x20, kx[2 * n:3 * n], kx[3 * n:4 * n], h, x1, x2)
        _damp(nut, v3, x1, x2, kx[4 * n:5 * n], kx[5 * n:6 * n], a3)
    measure = min(measure, stage[2 * n + 3])
    _euler(q0, v0, v3, a3, dt, q, v)             # stage 4: k3q = v3
    _stage(ti, tf, law, q, v, omega, domega, dt, lead, wash, t_wash, buf, a4, w, stage, tau_x, extra)
    if damped:
        _euler(x10, x20, kx[4 * n:5 * n], kx[5 * n:6 * n], dt, x1, x2)
        _damp(nut, v, x1, x2, kx[6 * n:7 * n], kx[7 * n:8 * n], a4)
    measure = min(measure, stage[2 * n + 3])
    for k in range(n):
        mean_acc = (a1[k] + 2.0 * a2[k] + 2.0 * a3[k] + a4[k]) / 6.0
        ref[0, k] = q0[k] + dt * (v0[k] + 2.0 * v2[k] + 2.0 * v3[k] + v[k]) / 6.0
        ref[1, k] = v0[k] + dt * mean_acc
        out[k] = mean_acc
        if damped:
            nut[3, k] = x10[k] + dt * (kx[k] + 2.0 * kx[2 * n + k] + 2.0 * kx[4 * n + k] + kx[6 * n + k]) / 6.0
            nut[4, k] = x20[k] + dt * (kx[n + k] + 2.0 * kx[3 * n + k] + 2.0 * kx[5 * n + k] + kx[7 * n + k]) / 6.0
    out[2 * n + 3] = measure
