"""The orbit hold: keep a 0-rpm device's gimbals on the configuration of the frame's attitude (issue 9).

Without wheel momentum eq. (8) rendering ``I_a`` exactly holds the momentum deficit at zero, a
velocity-level constraint ``g_dot = B(g) Omega`` (the gimbals; the flywheels' difference is the
null space): the gimbals' orbit is neutral, and a motion that encloses area in attitude (any real
hand: the bench's spring-damper never turns the frame about exactly one axis) walks it across orbits
by the Lie bracket every period, the falling cat's reorientation (docs/explanation/estimation.md,
"Why the walk"). A pull toward a point, or toward the orbit's low-passed centre, is the wrong
handle: a shift applied at every phase of the orbit moves its centre by a tenth of the shift and
the other way (the flow's tangent map averaged over the orbit), so such a hold speeds the walk up.

The hold compares the gimbals with the configuration the *attitude* asks for:

* the frame's attitude since rendering started, ``R``, is integrated from the estimate ``Omega``
  the law gets (the same rates: the attitude is consistent with the reference, bias and all);
* every ``every`` ticks, ``G(R)``: eq. (8)'s deficit-free configuration carried from the start
  configuration ``g_0`` along the geodesic ``exp(s phi)``, ``phi = log R`` (body rate ``phi``
  constant, ``s`` 0..1): ``dg/ds = B(g) phi``, ``B(g) phi`` being the law's ``q_ddot`` at rest for
  ``Omega_dot = phi`` (eq. 8 at zero velocities is the same linear map), ``steps`` RK4 steps. Along a
  rotation about one fixed axis the geodesic *is* the path, so ``G`` is the orbit itself; the walk
  is the difference ``e = g - G(R)`` (the holonomy of the path's enclosed area), slow;
* ``e`` is taken on the configuration and attitude of the same tick, and gives the correction
  ``c = -e / T`` (``time_constant_s``). A shift of ``g`` is a shift of ``e`` at the same attitude,
  and ``e`` is carried by the same tangent map as the shift: the loop is first order at ``1 / T``
  whatever the orbit;
* every ``jump`` ticks the gimbal references are shifted by ``dq = jump dt c`` *and* ``q_dot_ref``
  by ``B(q + dq) Omega - B(q) Omega``, so that the momentum deficit is unchanged. A shift of
  ``q_ref`` alone changes the deficit by ``dD/dq dq``, which eq. (8) then conserves and which walks
  the orbit by itself (in the reduced model that hold diverged within 30 s). Shifts every 0.05 s
  cost the bench nothing measurable in band (every 0.25 s: +0.12 pp in band, +0.55 pp full band);
* the gyro's residual bias walks the integrated attitude (prototype seed 0: 0.9 deg per 100 s while
  the hand held the true one), and ``G`` with it: the attitude's slow mean (two low-pass stages of
  ``attitude_mean_s``, sampled at the evaluations) is held at its value at ``8 attitude_mean_s``.
  A reorientation the user holds for longer than that is taken for bias.

The motors then move ``c`` faster than the law's deficit-free rate: a deficit ``M12 c`` in frame
axes, torque deliberately not rendered, of the walk's size (at most 0.12 deg/s on the bench against
gimbal rates of ~200 deg/s) and at its frequencies (``1 / T`` and below).

Auto (``bench.orbit_hold``) where no flywheel spins and the motion is periodic (:func:`for_run`); off with wheel momentum (the gyroscopic terms
hold that orbit, and its nutation mode is not this neutral one). The state is one flat array
``oh`` per run (:func:`fresh`, its tail the step's scratch), advanced in place by the one compiled
definition :func:`orbit_hold_step`, which both bench loops call after eq. (8)'s step
(``BenchController.update`` and ``ctrlstep.controller_step``). Numba caches ``controller_step`` and
``fastloop._run_block`` keyed on their own files: after editing this file, clear their cache
(``igen_cli/bench/__pycache__/ctrlstep.*.nb?``, ``fastloop.*.nb?``; touching the files did not
suffice here).
"""

from __future__ import annotations

import math

import numpy as np

from ..model.compiled.entries import law_of
from ..model.jitcache import njit

DEFAULT_TIME_CONSTANT_S = 20.0
DEFAULT_EVERY = 250
DEFAULT_STEPS = 8
DEFAULT_JUMP = 50
DEFAULTS = {"mode": "auto", "time_constant_s": DEFAULT_TIME_CONSTANT_S, "attitude_mean_s": 10.0,
            "evaluate_every_s": 0.25, "geodesic_steps": DEFAULT_STEPS,
            "shift_every_s": 0.05}
"""``bench.orbit_hold``'s defaults (the schema's: igen_cli.config.bench)."""

OH_ON, OH_RATE, OH_EVERY, OH_STEPS, OH_COUNT, OH_STARTED, OH_R = 0, 1, 2, 3, 4, 5, 6   # R: 9 floats
OH_ATT_RATE, OH_ATT_CAPTURE, OH_ATT_STAGE, OH_T = 15, 16, 17, 18
OH_A1, OH_A2, OH_ASET = 19, 22, 25   # the attitude's slow mean: two low-pass stages, its captured value (3 each)
OH_JUMP, OH_JCOUNT = 28, 29
OH_BASE = 30                    # then per motor: held flag, g_0, correction c, error e (n floats each)


def size(n):
    """Floats of ``oh`` for ``n`` motors (its last :func:`work_size` floats are the step's scratch)."""
    return OH_BASE + 4 * n + work_size(n)


@njit(cache=True, error_model="numpy", nogil=True, _nrt=False)
def _rotate(R, wx, wy, wz):
    """``R <- R exp([w]x)`` (Rodrigues), in place."""
    th2 = wx * wx + wy * wy + wz * wz
    th = math.sqrt(th2)
    if th < 1e-8:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    E = (1.0 - b * (wy * wy + wz * wz), -a * wz + b * wx * wy, a * wy + b * wx * wz,
         a * wz + b * wx * wy, 1.0 - b * (wx * wx + wz * wz), -a * wx + b * wy * wz,
         -a * wy + b * wx * wz, a * wx + b * wy * wz, 1.0 - b * (wx * wx + wy * wy))
    for i in range(3):
        r0, r1, r2 = R[3 * i], R[3 * i + 1], R[3 * i + 2]
        R[3 * i] = r0 * E[0] + r1 * E[3] + r2 * E[6]
        R[3 * i + 1] = r0 * E[1] + r1 * E[4] + r2 * E[7]
        R[3 * i + 2] = r0 * E[2] + r1 * E[5] + r2 * E[8]


@njit(cache=True, error_model="numpy", nogil=True, _nrt=False)
def _log(R, phi):
    """``phi = log R`` (rotation vector; the angle below pi)."""
    c = 0.5 * (R[0] + R[4] + R[8] - 1.0)
    c = min(1.0, max(-1.0, c))
    th = math.acos(c)
    s = math.sin(th)
    k = 0.5 if th < 1e-6 else 0.5 * th / s
    phi[0] = k * (R[7] - R[5])
    phi[1] = k * (R[2] - R[6])
    phi[2] = k * (R[3] - R[1])


@njit(cache=True, error_model="numpy", nogil=True, _nrt=False)
def _rate(ti, tf, law, buf, g, phi, zero3, zeron, out, k_out):
    """``B(g) phi``: eq. (8)'s ``q_ddot`` at rest for ``Omega_dot = phi`` into ``k_out``; ``law`` the
    tree's one-state rendering law as an address pair (``_render_one_into`` or the kernel generated
    for the tree, :mod:`igen_cli.model.compiled.entries`)."""
    n = g.shape[0]
    law_of(law[0], law[1])(ti, tf, g, zero3, zeron, phi, buf, out)
    for k in range(n):
        k_out[k] = out[k]


@njit(cache=True, error_model="numpy", nogil=True, _nrt=False)
def attitude_configuration(ti, tf, law, buf, g0, phi, steps, g, work):
    """``G``: eq. (8)'s deficit-free configuration from ``g0`` along ``exp(s phi)``, s = 0..1, by
    ``steps`` RK4 steps, into ``g (n,)``; ``work``: ``8 n + 13`` floats (module docstring)."""
    n = g0.shape[0]
    k1, k2, k3, k4 = work[0:n], work[n:2 * n], work[2 * n:3 * n], work[3 * n:4 * n]
    x, zeron = work[4 * n:5 * n], work[5 * n:6 * n]
    zero3 = work[6 * n:6 * n + 3]
    out = work[6 * n + 3:9 * n + 13]
    for a in range(3):
        zero3[a] = 0.0
    for k in range(n):
        g[k] = g0[k]
        zeron[k] = 0.0
    h = 1.0 / steps
    for _ in range(steps):
        _rate(ti, tf, law, buf, g, phi, zero3, zeron, out, k1)
        for k in range(n):
            x[k] = g[k] + 0.5 * h * k1[k]
        _rate(ti, tf, law, buf, x, phi, zero3, zeron, out, k2)
        for k in range(n):
            x[k] = g[k] + 0.5 * h * k2[k]
        _rate(ti, tf, law, buf, x, phi, zero3, zeron, out, k3)
        for k in range(n):
            x[k] = g[k] + h * k3[k]
        _rate(ti, tf, law, buf, x, phi, zero3, zeron, out, k4)
        for k in range(n):
            g[k] += h * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]) / 6.0


def work_size(n):
    """Floats of :func:`orbit_hold_step`'s scratch for ``n`` motors."""
    return 3 + 3 * n + 9 * n + 13


@njit(cache=True, error_model="numpy", nogil=True, _nrt=False)
def orbit_hold_step(oh, ti, tf, law, buf, ref, omega, domega, dt):
    """One tick of the hold after eq. (8)'s step (module docstring), in place on ``oh`` and
    ``ref``: the attitude advanced by ``omega dt``; every ``oh[OH_EVERY]`` ticks the error ``e``
    against the attitude's configuration and the correction ``c = -e / T``; every ``oh[OH_JUMP]``
    ticks the shift ``dq = jump dt c`` applied at once to ``q_ref`` and consistently to
    ``q_dot_ref`` (``+ B(q + dq) Omega - B(q) Omega``: the momentum deficit unchanged), ``Omega``
    the tick's end rate. Its scratch is ``oh``'s tail. Off (``oh[OH_ON]`` zero): nothing."""
    if oh[OH_ON] == 0.0:
        return
    n = ref.shape[1]
    work = oh[OH_BASE + 4 * n:]
    held, g0 = oh[OH_BASE:OH_BASE + n], oh[OH_BASE + n:OH_BASE + 2 * n]
    corr, err = oh[OH_BASE + 2 * n:OH_BASE + 3 * n], oh[OH_BASE + 3 * n:OH_BASE + 4 * n]
    R = oh[OH_R:OH_R + 9]
    if oh[OH_STARTED] == 0.0:             # the first rendering tick: the start configuration, R = I
        for k in range(n):
            g0[k] = ref[0, k]
        for i in range(9):
            R[i] = 0.0
        R[0] = R[4] = R[8] = 1.0
        oh[OH_STARTED] = 1.0
    _rotate(R, omega[0] * dt, omega[1] * dt, omega[2] * dt)
    oh[OH_T] += dt
    oh[OH_COUNT] += 1.0
    oh[OH_JCOUNT] += 1.0
    phi, g = work[0:3], work[3:3 + n]
    b0, b1 = work[3 + n:3 + 2 * n], work[3 + 2 * n:3 + 3 * n]
    rest = work[3 + 3 * n:]
    if oh[OH_COUNT] >= oh[OH_EVERY]:
        oh[OH_COUNT] = 0.0
        _log(R, phi)
        a1, a2, aset = oh[OH_A1:OH_A1 + 3], oh[OH_A2:OH_A2 + 3], oh[OH_ASET:OH_ASET + 3]
        if oh[OH_ATT_RATE] != 0.0:         # the attitude's slow mean held where it settled
            if oh[OH_ATT_STAGE] == 0.0:
                for a in range(3):
                    a1[a] = phi[a]
                    a2[a] = phi[a]
                oh[OH_ATT_STAGE] = 1.0
            x = oh[OH_EVERY] * dt * oh[OH_ATT_RATE]
            for a in range(3):
                a1[a] += x * (phi[a] - a1[a])
                a2[a] += x * (a1[a] - a2[a])
            if oh[OH_ATT_STAGE] == 1.0 and oh[OH_T] >= oh[OH_ATT_CAPTURE]:
                for a in range(3):
                    aset[a] = a2[a]
                oh[OH_ATT_STAGE] = 2.0
            if oh[OH_ATT_STAGE] == 2.0:
                for a in range(3):
                    phi[a] -= a2[a] - aset[a]
        attitude_configuration(ti, tf, law, buf, g0, phi, int(oh[OH_STEPS]), g, rest)
        for k in range(n):
            if held[k] != 0.0:
                err[k] = ref[0, k] - g[k]
                corr[k] = -oh[OH_RATE] * err[k]
    if oh[OH_JCOUNT] < oh[OH_JUMP]:
        return
    oh[OH_JCOUNT] = 0.0
    span = oh[OH_JUMP] * dt
    for k in range(n):                     # the shift dq of this interval (in b1)
        b1[k] = span * corr[k] if held[k] != 0.0 else 0.0
    for a in range(3):                     # Omega at the tick's end
        phi[a] = omega[a] + dt * domega[a]
    zero3, zeron, out = rest[0:3], rest[3:3 + n], rest[3 + n:6 * n + 13]
    for a in range(3):
        zero3[a] = 0.0
    for k in range(n):
        zeron[k] = 0.0
        g[k] = ref[0, k]
    _rate(ti, tf, law, buf, g, phi, zero3, zeron, out, b0)          # B(q) Omega
    for k in range(n):
        g[k] = ref[0, k] + b1[k]
    _rate(ti, tf, law, buf, g, phi, zero3, zeron, out, g)           # B(q + dq) Omega (into g: read first)
    for k in range(n):
        ref[0, k] += b1[k]
        ref[1, k] += g[k] - b0[k]


def fresh(n, gimbals=(), time_constant_s=None, every=DEFAULT_EVERY, steps=DEFAULT_STEPS,
          attitude_mean_s=None, jump=DEFAULT_JUMP):
    """``oh`` for a run: off (zeros) without ``time_constant_s``, else the hold on ``gimbals``
    (indices), evaluated every ``every`` ticks by ``steps`` RK4 steps along the geodesic, the
    attitude's slow mean held from ``8 attitude_mean_s`` on (None: not held)."""
    oh = np.zeros(size(n))
    if time_constant_s:
        oh[OH_ON], oh[OH_RATE], oh[OH_EVERY], oh[OH_STEPS] = 1.0, 1.0 / float(time_constant_s), every, steps
        oh[OH_JUMP] = jump
        if attitude_mean_s:
            oh[OH_ATT_RATE], oh[OH_ATT_CAPTURE] = 1.0 / float(attitude_mean_s), 8.0 * float(attitude_mean_s)
        for k in gimbals:
            oh[OH_BASE + k] = 1.0
    return oh


def for_run(setting, wheel_speed_rad_s, gimbals, n, dt, periodic=True):
    """``(oh, note)`` of a bench run (loop period ``dt``) from the validated ``bench.orbit_hold``
    (:data:`igen_cli.config.bench.BENCH_SCHEMA`): auto holds where no wheel spins and the motion is
    ``periodic`` (eq. 9 or a sum of sines, on the simulated bench). Why only there: the walk the
    hold stops is a small holonomy per period that accumulates over minutes; along a hand's own
    motion (a log, the real hand) the enclosed area is the motion itself, the attitude's
    configuration along the geodesic is no orbit the gimbals are near, and pulling toward it fights
    the rendering (the phone log on the DGG at 0 rpm x1.5: `ok` 0.9 / 2.9 % without the hold,
    `rendering-diverged` at 6.0 s with it)."""
    d = dict(DEFAULTS)
    d.update(setting or {})
    mode = d["mode"]
    spinning = bool(np.any(np.asarray(wheel_speed_rad_s, float) != 0.0))
    if mode == "off" or (mode == "auto" and (spinning or not periodic)) or len(gimbals) == 0:
        why = ("off (bench.orbit_hold)" if mode == "off" else "no gimbals" if len(gimbals) == 0 else
               "auto: off; the flywheels spin (the gyroscopic terms hold that orbit: not eq. 8's neutral one)"
               if spinning else "auto: off; the motion is not periodic (a log or the real hand: no slow walk "
                                "to hold, the hand's own motion encloses the area)")
        return fresh(n), {"on": False, "reason": why}
    every = max(1, int(round(float(d["evaluate_every_s"]) / dt)))
    jump = max(1, int(round(float(d["shift_every_s"]) / dt)))
    steps = max(1, int(d["geodesic_steps"]))
    att = float(d["attitude_mean_s"]) or None
    oh = fresh(n, gimbals, float(d["time_constant_s"]), every, steps, att, jump)
    return oh, {"on": True, "reason": ("auto: no wheel momentum, the gimbals' orbit is eq. 8's neutral one"
                                       if mode == "auto" else "on (bench.orbit_hold)"),
                "time_constant_s": float(d["time_constant_s"]), "evaluate_every_ticks": every, "shift_every_ticks": jump,
                "geodesic_rk4_steps": steps,
                "attitude_mean_s": att, "attitude_mean_held_from_s": None if att is None else 8.0 * att}
