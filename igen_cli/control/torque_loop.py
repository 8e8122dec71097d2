"""The torque loop: the F/T sensors' measured user torque fed back through the rendering law (issue 9).

Eq. (8) renders eq. (7)'s torque from the model: where the model is wrong (a frame heavier than its
file says, centres of mass offset, friction the feed-forward does not know) the hand feels the
difference, and the paper's two Mini40 on the handles measure it. The loop integrates the error
between eq. (7)'s torque and the measured one and asks the law for that much more torque on the
frame (:func:`~igen_cli.model.compiled.kernels._add_frame_torque`: ``q_ddot += M12^+ u``):

    e[k] = tau_des[k] - (tau_ft[k - D] - tau_0)
    u[k+1] = clip(u[k] + k_i T LP(e)[k], -limit, limit)

``tau_0`` is the F/T reading averaged over the calibration at rest (its offset, and the handles'
static load, which eq. 7 does not have; without a sample there the loop stays idle); ``D`` ticks of
the estimate's lag, since ``tau_des`` is eq. (7) at the *estimated* motion; ``LP`` the rate filter's
state-variable low-pass at :data:`LOW_PASS_RATIO` x the crossover; ``T`` the loop's period.
``u[k]`` enters the tick's four RK4 stages of eq. (8)
(:func:`~igen_cli.control.reference.advance_reference`), the error of the tick updates it for the
next. An integral loop, so the correction is for what the model gets wrong slowly: its gain falls
as ``k_i / w`` above the crossover, where the estimate's lag and the sensors' noise would make a
faster loop feed back more error than it removes.

``k_i`` is designed on the linearised loop (:func:`design`, python-control): the loop broken at
``u``, its transfer to the measured error taken from :func:`~igen_cli.control.rate_loop.closed_loop`
(the rate loop through the gyro closed, the hand's spring-damper holding the frame) and the
crossover placed at ``bench.torque_loop.crossover_hz``; the gain and phase margins per axis and the
closed loop's eigenvalues are checked, and a design without the margins is refused. ``auto`` (the
default, :func:`choose`) takes the fastest of :data:`CROSSOVER_CHOICES_HZ` that meets them. It is
off where the gimbals' references have nothing to hold their orbit (:func:`orbit_held`): the
correction moves the gimbals outside eq. (8)'s momentum relation, and without wheel momentum, or
with only a weakly damped nutation mode, that walks the orbit out of range within minutes (the
600-s stability map: the prototype at 0 rpm, gimbal 2 at its range after 9-158 s). It is off
without an F/T and on a real one (whose frame the ``bench:`` section does not calibrate into the
frame's axes: a sign wrong there would be positive feedback; a crossover set in the file closes
it). docs/explanation/estimation.md has the figures.

State, one float array ``tl`` (:data:`TL_SIZE`; both bench loops advance it with
:func:`torque_loop_step`, the one compiled definition): ``[k_i (1/s, 0 = off), limit (N m), u (3),
tau_0 (3), tare samples, D, head, the low-pass's coefficients (6) and state (3 + 3), scratch (3),
the period T, the tared readings' delay line (3 MAX_DELAY_TICKS)]``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..model.jitcache import njit
from ..errors import IgenError
from .estimator import RateFilter, svf_step

_JIT_NO_NRT = dict(cache=True, error_model="numpy", nogil=True, _nrt=False)

MAX_DELAY_TICKS = 256
"""The delay line's length: 7-8 ticks at 1 kHz, 140 at 20 kHz; a run whose lag is longer has no loop."""
TL_KI, TL_LIMIT, TL_U, TL_TARE, TL_NTARE, TL_DELAY, TL_HEAD = 0, 1, 2, 5, 8, 9, 10
TL_COEF, TL_X1, TL_X2, TL_E, TL_PERIOD, TL_LINE = 11, 17, 20, 23, 26, 27
TL_SIZE = TL_LINE + 3 * MAX_DELAY_TICKS
CROSSOVER_KEY = ("bench", "torque_loop", "crossover_hz")
CROSSOVER_CHOICES_HZ = (3.0, 2.0, 1.0, 0.5)
"""The crossovers ``auto`` tries, the fastest first."""
LOW_PASS_RATIO = 4.0
"""The error's low-pass corner over the crossover: above the crossover the integrator alone would
pass what the F/T line's delay turns toward -180 deg (the encoders' 26-30 Hz vibration, the
differentiated gyro noise in eq. 7's torque) with a sensitivity above one."""
MIN_PHASE_MARGIN_DEG = 45.0
MIN_GAIN_MARGIN_DB = 6.0
DEFAULT_LIMIT_NM = 0.05
GROWTH_TOLERANCE_PER_S = 0.01
"""Closing the loop may make the references' own modes grow by this much more than the nutation
damper's decay (1/s)."""


@njit(**_JIT_NO_NRT)
def torque_loop_step(tl, phase, has_ft, tau_ft, tau_des):
    """One tick of the loop (module docstring) on ``tl`` in place, every tick of every phase: at
    calibration (``phase`` 0) a new F/T sample (``has_ft``) joins the mean ``tau_0``; the tared
    reading joins the delay line; while rendering (``phase`` 2) with ``k_i > 0`` and a tare the error
    of this tick's ``tau_des`` against the reading of ``D`` ticks ago is low-passed (the rate filter's
    :func:`~igen_cli.control.estimator.svf_step` at :data:`LOW_PASS_RATIO` x the crossover) and
    integrated into ``u`` over one period (after an overrun too: the line and the low-pass advance a
    tick per call, as designed), clipped at ``+-limit`` per axis (the anti-windup). ``phase`` 1
    (spin-up, or a trajectory run): the line only."""
    if phase == 0 and has_ft:
        tl[TL_NTARE] += 1.0
        for a in range(3):
            tl[TL_TARE + a] += (tau_ft[a] - tl[TL_TARE + a]) / tl[TL_NTARE]
    size = MAX_DELAY_TICKS
    head = int(tl[TL_HEAD])
    old = (head - int(tl[TL_DELAY])) % size     # D ticks ago (D = 0: this tick's)
    for a in range(3):
        tl[TL_LINE + 3 * head + a] = tau_ft[a] - tl[TL_TARE + a]
    tl[TL_HEAD] = (head + 1) % size
    ki = tl[TL_KI]
    if phase == 2 and ki > 0.0 and tl[TL_NTARE] > 0.0:
        e, x1, x2, c = tl[TL_E:TL_E + 3], tl[TL_X1:TL_X1 + 3], tl[TL_X2:TL_X2 + 3], tl[TL_COEF:TL_COEF + 6]
        for a in range(3):
            e[a] = tau_des[a] - tl[TL_LINE + 3 * old + a]
        svf_step(x1, x2, e, c[0], c[1], c[2], c[3], c[4], c[5])
        lim = tl[TL_LIMIT]
        step = ki * tl[TL_PERIOD]
        for a in range(3):
            u = tl[TL_U + a] + step * x1[a]
            tl[TL_U + a] = min(max(u, -lim), lim)


def low_pass(crossover_hz, dt) -> RateFilter:
    """The error's low-pass for a loop crossing at ``crossover_hz``: the rate filter's state-variable
    filter (its ``Omega`` output, unit gain at DC) at :data:`LOW_PASS_RATIO` x that, below Nyquist."""
    return RateFilter(min(LOW_PASS_RATIO * crossover_hz, 0.45 / dt), dt)


def fresh(ki_per_s=0.0, limit_Nm=DEFAULT_LIMIT_NM, delay_ticks=0, crossover_hz=None, dt=1e-3) -> np.ndarray:
    """A loop's state array: gain, limit, no correction yet, no tare, the F/T reading compared
    ``delay_ticks`` late (``< MAX_DELAY_TICKS``), the error's low-pass for ``crossover_hz``, period ``dt``."""
    if not 0 <= int(delay_ticks) < MAX_DELAY_TICKS:
        raise IgenError(f"torque loop: a delay of {int(delay_ticks)} ticks does not fit its {MAX_DELAY_TICKS}-tick line")
    tl = np.zeros(TL_SIZE)
    tl[TL_KI], tl[TL_LIMIT], tl[TL_PERIOD] = float(ki_per_s), float(limit_Nm), float(dt)
    tl[TL_DELAY] = float(int(delay_ticks))
    if crossover_hz is not None:
        f = low_pass(crossover_hz, dt)
        tl[TL_COEF:TL_COEF + 6] = f._a + f._b
    else:                                     # no low-pass: x1 = e
        tl[TL_COEF:TL_COEF + 6] = (0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    return tl


def _low_pass_response(crossover_hz, dt, w):
    """The low-pass's frequency response at ``w`` as :func:`torque_loop_step` uses it (the state
    after the tick's update): ``z C (z I - A)^-1 B``, ``C = [1, 0]``."""
    a11, a12, a21, a22, b1, b2 = fresh(crossover_hz=crossover_hz, dt=dt)[TL_COEF:TL_COEF + 6]
    z = np.exp(1j * w * dt)
    det = (z - a11) * (z - a22) - a12 * a21
    return z * ((z - a22) * b1 + a12 * b2) / det


class Design(NamedTuple):
    """A torque loop's design: integral gain, the margins per axis (python-control's
    ``stability_margins`` of ``L = C P``, ``C = k_i dt / (z - 1)``), the crossover found, and the
    largest closed-loop eigenvalue modulus (< 1: stable) with the loop closed on every axis."""

    crossover_hz: float
    ki_per_s: float
    limit_Nm: float
    delay_ticks: int
    gain_margin_db: tuple
    phase_margin_deg: tuple
    crossover_found_hz: tuple
    phase_crossover_hz: tuple
    growth_per_s: float
    neutral_growth_per_s: float
    neutral_decay_per_s: float

    @property
    def stable(self) -> bool:
        return (self.growth_per_s < 0.0 and
                self.neutral_growth_per_s <= self.neutral_decay_per_s + GROWTH_TOLERANCE_PER_S)

    @property
    def meets(self) -> bool:
        return (self.stable and min(self.phase_margin_deg) >= MIN_PHASE_MARGIN_DEG
                and min(self.gain_margin_db) >= MIN_GAIN_MARGIN_DB)

    def describe(self) -> dict:
        return {"crossover_hz": self.crossover_hz, "ki_per_s": self.ki_per_s, "limit_Nm": self.limit_Nm,
                "ft_delay_ticks": self.delay_ticks,
                "gain_margin_db": list(self.gain_margin_db), "phase_margin_deg": list(self.phase_margin_deg),
                "crossover_found_hz": list(self.crossover_found_hz),
                "phase_crossover_hz": list(self.phase_crossover_hz), "growth_per_s": self.growth_per_s,
                "references_growth_per_s": self.neutral_growth_per_s,
                "nutation_damper_decay_per_s": self.neutral_decay_per_s, "stable": self.stable, "meets_margins": self.meets,
                "minimum_margins": {"gain_margin_db": MIN_GAIN_MARGIN_DB, "phase_margin_deg": MIN_PHASE_MARGIN_DEG}}


def open_loop(model, delay_ticks, w) -> np.ndarray:
    """The frequency response at ``w`` (rad/s) of ``P``, per axis (rows), the transfer from the
    correction ``u`` on that axis to minus the error the loop integrates on it, ``-(tau_des - z^-D
    tau_hand)``, the rate loop closed (``model``: a :class:`~igen_cli.control.rate_loop.LoopModel`):
    ``C (z I - A)^-1 B`` with one solve a frequency for the three inputs and both outputs
    (python-control's ``frequency_response`` solves once per input and output, six times the work).
    Checked against python-control's in ``tests/test_torque_loop.py``."""
    A, B, Cd, Ch, dt = model.A, model.torque_in, model.torque_des, model.torque_hand, model.dt
    out = np.empty((3, w.size), complex)
    eye = np.eye(A.shape[0])
    for i, z in enumerate(np.exp(1j * w * dt)):
        X = np.linalg.solve(z * eye - A, B)
        d, h = Cd @ X, Ch @ X
        out[:, i] = -(np.diag(d) - z ** -delay_ticks * np.diag(h))
    return out


def closed_modes(model, ki, delay_ticks=0, crossover_hz=None, tol=1e-3) -> tuple:
    """The rate loop with the torque loop closed on all three axes (states ``[x, u, the F/T line's D
    readings, the low-pass's (x1, x2) per axis]``: ``e = C_des x - line[D]``, ``s' = A_f s + B_f e``,
    ``u' = u + k_i dt [1 0] s'``): ``(growth, neutral growth)`` (1/s) of its fastest mode and of its
    fastest among the controller's own (within ``tol`` in ``z`` of an eigenvalue of the controller
    alone: the references' nutation, undamped by eq. 8 and damped on the bench by
    :mod:`igen_cli.control.nutation`, which the model leaves out, and their neutral double
    integrators; as :func:`igen_cli.control.rate_loop.loop_modes`). ``crossover_hz`` None: no low-pass."""
    A, Bu, Cd, Ch, dt = model.A, model.torque_in, model.torque_des, model.torque_hand, model.dt
    nx, D = A.shape[0], int(delay_ticks)
    o_u, o_l = nx, nx + 3
    o_f = o_l + 3 * D
    N = o_f + 6
    E = np.zeros((3, N))                      # the error e from the state
    E[:, :nx] = Cd
    if D == 0:
        E[:, :nx] -= Ch
    else:
        E[:, o_l + 3 * (D - 1):o_l + 3 * D] = -np.eye(3)
    if crossover_hz is None:
        Af, Bf = np.zeros((2, 2)), np.array([1.0, 0.0])      # x1' = e: the error itself
    else:
        a11, a12, a21, a22, b1, b2 = fresh(crossover_hz=crossover_hz, dt=dt)[TL_COEF:TL_COEF + 6]
        Af, Bf = np.array([[a11, a12], [a21, a22]]), np.array([b1, b2])
    Acl = np.zeros((N, N))
    Acl[:nx, :nx], Acl[:nx, o_u:o_u + 3] = A, Bu
    if D:
        Acl[o_l:o_l + 3, :nx] = Ch                            # line[1] <- this tick's reading
        for j in range(1, D):
            Acl[o_l + 3 * j:o_l + 3 * j + 3, o_l + 3 * (j - 1):o_l + 3 * j] = np.eye(3)
    for a in range(3):                                        # the low-pass, axis by axis
        r1, r2 = o_f + a, o_f + 3 + a
        Acl[r1, r1], Acl[r1, r2], Acl[r2, r1], Acl[r2, r2] = Af[0, 0], Af[0, 1], Af[1, 0], Af[1, 1]
        Acl[r1] += Bf[0] * E[a]
        Acl[r2] += Bf[1] * E[a]
        Acl[o_u + a] = ki * dt * Acl[r1]                      # u' = u + k_i dt x1'
        Acl[o_u + a, o_u + a] += 1.0
    z = np.linalg.eigvals(Acl)
    zc = np.linalg.eigvals(np.asarray(model.controller.A))
    own = np.array([np.min(np.abs(zc - v)) <= tol for v in z])
    growth = np.log(np.maximum(np.abs(z), 1e-300)) / dt
    return (float(growth[~own].max(initial=-np.inf)), float(growth[own].max(initial=-np.inf)))


def for_run(device, inertia_a, config, wheel_speeds_rad_s, params, lead_s, damper=None, mo=None) -> tuple:
    """``(design or None, how chosen)``: the torque loop a bench run of ``device`` rendering
    ``inertia_a`` takes with ``config`` (its ``bench:`` section with the run's ``omega_filter_hz``),
    motor speeds ``wheel_speeds_rad_s``, PID ``params`` (N m) and Omega lead ``lead_s``: designed on
    the linearised loop (:func:`igen_cli.control.rate_loop.closed_loop`), the F/T compared the
    estimate's lag late, the references' modes allowed the nutation damper's decay (``damper``:
    the run's :class:`~igen_cli.control.nutation.NutationDamper`, else designed here), the estimate the
    model observer's where ``mo`` (its state array) is given: current, the F/T compared without
    delay (:mod:`igen_cli.control.model_observer`). One rule for
    the bench's controller and ``igen tune``. A crossover set in the file without the margins is an
    error located there."""
    from .estimator import estimate_lag_s
    from .nutation import for_bench
    from .rate_loop import closed_loop
    from ..model.compiled.renderer import FastRenderer

    setting = config["torque_loop"]["crossover_hz"]
    where = config["torque_loop"].get("set_by") or "bench.torque_loop.crossover_hz"
    if setting is None:
        return None, "off"
    if setting == "auto" and config["ft"]["backend"] == "none":
        return None, "auto: off (no F/T sensor: bench.ft.backend is none)"
    if setting == "auto" and config["ft"]["backend"] != "sim":
        return None, ("auto: off on a real F/T (the bench: section does not calibrate its frame into the "
                      "frame's axes, where a wrong sign would be positive feedback): set a crossover to close it")
    if config["ft"]["backend"] == "none":
        raise located(device, where, CROSSOVER_KEY,
                      "the torque loop closes on the F/T sensors, and bench.ft.backend is none")
    dt = 1.0 / float(config["loop_rate_hz"])
    if setting != "auto" and not setting < 0.5 / dt:
        raise located(device, where, CROSSOVER_KEY, f"{setting:g} Hz is not below the loop rate's Nyquist frequency, "
                                      f"{0.5 / dt:g} Hz")
    if damper is None:
        damper = for_bench(FastRenderer(device.tree, inertia_a, threshold=None),
                           float(np.max(np.abs(wheel_speeds_rad_s), initial=0.0)), config)
    decay = 2 * np.pi * damper.frequency_hz * damper.damping_ratio if damper.on else 0.0
    held, why = orbit_held(device, damper)
    if setting == "auto" and not held:
        return None, f"auto: off; {why}"
    model = closed_loop(device, inertia_a, config, wheel_speeds_rad_s, params, lead_s=lead_s, mo=mo)
    # the F/T reading is compared with eq. 7's torque at the estimated motion, which is the
    # estimate's lag old: the reading as late, so that the error is the rendering's
    delay = 0 if mo is not None else int(round(estimate_lag_s(RateFilter(config["omega_filter_hz"], dt), config) / dt))
    if delay >= MAX_DELAY_TICKS:
        msg = (f"the F/T would have to be compared {delay} ticks late (the estimate's lag), longer than the "
               f"loop's {MAX_DELAY_TICKS}-tick line")
        if setting == "auto":
            return None, "auto: off; " + msg
        raise located(device, where, CROSSOVER_KEY, msg)
    d, note = choose(model, setting, config["torque_loop"]["limit_Nm"], delay, decay)
    if d is not None and not d.meets:
        reason = (f"{d.crossover_hz:g} Hz leaves the F/T torque loop {min(d.phase_margin_deg):.1f} deg of phase "
                  f"margin and {min(d.gain_margin_db):.1f} dB of gain margin (needs {MIN_PHASE_MARGIN_DEG:g} deg "
                  f"and {MIN_GAIN_MARGIN_DB:g} dB; closed, its fastest mode grows at {d.growth_per_s:+.3g}/s, the "
                  f"references' at {d.neutral_growth_per_s:+.3g}/s against the nutation damper's {decay:.3g}/s): "
                  f"lower it")
        raise located(device, where, CROSSOVER_KEY, reason)
    return d, note


def located(device, where, key, reason):
    """The error of a setting the user made: at its option (``where``, e.g. ``--torque-loop-hz``)
    or, where the device file sets the ``key`` (a path such as ``("bench", "torque_loop",
    "crossover_hz")``), at it there (file:line:col), else named by ``where``."""
    from ..errors import IgenValueError

    if where.startswith("--"):
        return IgenValueError(f"{where}: {reason}")
    doc = getattr(device, "doc", None)
    raw = getattr(device, "sections", None) or {}
    for part in key[:-1]:
        raw = raw.get(part) if isinstance(raw, dict) else None
    if doc is not None and isinstance(raw, dict) and key[-1] in raw:
        return doc.error(tuple(key), reason)
    return IgenError(f"{where}: {reason}")


def orbit_held(device, damper) -> tuple:
    """``(held, why not)``: whether the gimbals' references have something that holds their orbit
    against the loop's correction, which moves them outside eq. (8)'s momentum relation. A device
    without gimbals (the flywheel concept) has no orbit; with gimbals it takes the wheels' momentum
    and a nutation damper at full strength (:mod:`igen_cli.control.nutation`, not the weak one
    capped inside the band). On the simulated bench over 600 s with the loop: the prototype at 0
    rpm x0.5 and x1 reached gimbal 2's range after 9-158 s (without it: 208-267 s on two seeds, ok
    on the third; ok), at 1000 rpm (weak damper) x0.5, x1, x1.5 after 236-560 s (ok without); the
    DGG at 0 rpm x1 its gimbal speed limit after 17-40 s (ok); the DGG at 500-2000 rpm and the
    flywheel concept held on every point and seed."""
    tree = device.tree
    if all(m in tree.wheels for m in tree.motors):
        return True, ""
    if not damper.on:
        return False, f"the gimbals' orbit has nothing to hold it ({damper.reason}): the loop's correction would walk it"
    if damper.damping_ratio < 0.5 * damper.zeta:
        return False, (f"the nutation mode at {damper.frequency_hz:.3g} Hz is only weakly damped (ratio "
                       f"{damper.damping_ratio:.2g}): the loop's correction would walk the gimbals' orbit")
    return True, ""


def choose(model, setting, limit_Nm=DEFAULT_LIMIT_NM, delay_ticks=0, neutral_decay_per_s=0.0) -> tuple:
    """``(design or None, how chosen)`` for ``bench.torque_loop.crossover_hz`` = ``setting``: a number
    is designed as it is (the caller refuses it without margins); ``"auto"`` tries
    :data:`CROSSOVER_CHOICES_HZ` fastest first and keeps the first that meets the margins, else none."""
    if setting != "auto":
        return design(model, setting, limit_Nm, delay_ticks, neutral_decay_per_s), "set in bench.torque_loop"
    tried = []
    for f in CROSSOVER_CHOICES_HZ:
        d = design(model, f, limit_Nm, delay_ticks, neutral_decay_per_s)
        if d.meets:
            return d, "auto: the fastest of " + ", ".join(f"{c:g}" for c in CROSSOVER_CHOICES_HZ) + \
                " Hz that meets the margins" + (f" ({', '.join(tried)} did not)" if tried else "")
        tried.append(f"{f:g} Hz: PM {min(d.phase_margin_deg):.0f} deg, GM {min(d.gain_margin_db):.1f} dB")
    return None, "auto: none of " + "; ".join(tried) + " meets the margins: off"


def design(model, crossover_hz, limit_Nm=DEFAULT_LIMIT_NM, delay_ticks=0, neutral_decay_per_s=0.0,
           points=500) -> Design:
    """``k_i`` placing the most responsive axis's crossover at ``crossover_hz`` (``|L| = 1`` there,
    ``L = k_i dt / (z - 1) P``, :func:`open_loop`), each axis's margins by python-control
    (``stability_margins`` of ``L``'s frequency response on ``points`` log-spaced frequencies up to
    Nyquist: the polynomial method is unreliable on a loop of ~100 states), and the loop closed on
    all three axes at once (:func:`closed_modes`: the MIMO check of the per-axis view; the
    references' own modes, neutral in the model, may grow by ``neutral_decay_per_s``: the decay the
    bench's nutation damper gives them, ``zeta 2 pi f_n``)."""
    import control

    dt = model.dt
    f = float(crossover_hz)
    if not (0.0 < f < 0.5 / dt):
        raise IgenError(f"bench.torque_loop.crossover_hz: {f:g} Hz is outside (0, {0.5 / dt:g}) Hz "
                        f"(the loop rate's Nyquist frequency)")
    w = 2 * np.pi * np.unique(np.append(np.geomspace(1e-3, 0.499 / dt, points), f))
    integ = dt / (np.exp(1j * w * dt) - 1.0) * _low_pass_response(f, dt, w)     # the integrator after the low-pass
    resp = open_loop(model, delay_ticks, w)
    at = int(np.searchsorted(w, 2 * np.pi * f))
    ki = min(1.0 / abs(integ[at] * r[at]) for r in resp if abs(r[at]) > 0.0)
    gm, pm, wc, wp = [], [], [], []
    for r in resp:
        g, ph, _, wpc, wgc = control.stability_margins(control.frd(ki * integ * r, w))[:5]
        gm.append(float(20 * math.log10(g)) if np.isfinite(g) and g > 0 else math.inf)
        pm.append(float(ph) if np.isfinite(ph) else math.inf)
        wc.append(float(wgc) / (2 * np.pi) if np.isfinite(wgc) else math.nan)
        wp.append(float(wpc) / (2 * np.pi) if np.isfinite(wpc) else math.nan)
    growth, neutral = closed_modes(model, ki, delay_ticks, f)
    return Design(f, float(ki), float(limit_Nm), int(delay_ticks), tuple(gm), tuple(pm), tuple(wc), tuple(wp),
                  growth, neutral,
                  float(neutral_decay_per_s))
