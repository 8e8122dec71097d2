"""Omega and Omega_dot from the device's own model: the frame's acceleration by forward dynamics (issue 9).

The rate filter (:class:`~igen_cli.control.estimator.RateFilter`) differentiates the gyro, and
its estimate trails the frame by the filter's, the DLPF's and the line's delays (7-8 ms at 1 kHz).
On a slow motion the lead makes up for it; on a hand's jerky motion eq. (7)'s ``I_a Omega_dot``
comes late by that much, and the torque the hand feels is wrong by ``|1 - exp(-j w lag)|``: 13 % at
3 Hz (the phone log's flywheels at 500 rpm x0.5: 14.9 % in band; the estimate's Omega_dot is 45 %
off the true one over the whole band, 2 % once shifted 7 ticks).

The bench knows more than the gyro. The two F/T sensors measure the torque the hand puts on the
frame, the drives the currents they apply, the encoders the motors' state: eq. (5)-(6) solved for
the accelerations (the forward dynamics, :func:`~igen_cli.model.compiled.kernels.forward_rows` or the
kernel generated from it for the tree, :mod:`igen_cli.model.compiled.entries`,
with the drive trains' reflected inertia),

    [Omega_dot_m; q_ddot_m] = (M(q) + diag(0, J_refl))^-1 ([tau_ft - tau_0; K_t i] - b(q, q_dot, Omega_hat)),

give the frame's acceleration *now*, from measurements without a derivative, with the F/T's count
(1/4000 N m over the frame's ~5e-3 kg m^2: 0.05 rad/s^2) as its noise. Its error is the model's
(a frame heavier than its file, friction the currents do not see). The gyro corrects it, compared
``D`` ticks late (its DLPF and line, the :func:`~igen_cli.control.estimator.estimate_lag_s` terms
that are not the rate filter's), through a second-order observer of bandwidth ``w``::

    e[k] = gyro[k] - Omega_hat[k - D]
    Omega_dot_hat[k] = Omega_dot_m[k] + beta[k] + 2 zeta w e[k]
    Omega_hat[k + 1] = Omega_hat[k] + T Omega_dot_hat[k]
    beta[k + 1] = beta[k] + T w^2 e[k]

``beta`` absorbs a steady error of the model's acceleration, so the estimate is unbiased; the
estimate's ``Omega_dot_hat`` is exactly the difference of its ``Omega_hat`` (the consistency the
gimbals' neutral orbit needs, :func:`~igen_cli.control.estimator.omega_lead_s`). ``tau_0`` is the
F/T's tare at rest (the torque loop's, :mod:`igen_cli.control.torque_loop`). With the estimate
current, the law takes no lead, and the torque loop compares the F/T without delay.

It needs an F/T on the frame: ``bench.estimator: {kind: auto}`` (the default) uses it on the
simulated bench's Mini40 pair and not on a real one (``netft``: the ``bench:`` section does not
calibrate the sensors' frame into the frame's axes), nor without one; ``kind: model`` asks for it,
``kind: rate-filter`` keeps the gyro alone.

State, one float array ``mo`` (:func:`fresh`; both bench loops advance it with
:func:`observer_step`, the one compiled definition): ``[on, 2 zeta w, w^2, D, head, T, Omega_hat (3),
Omega_dot_hat (3), beta (3), e (3), the delay line of Omega_hat (3 MAX_DELAY_TICKS), the forward
dynamics' torques and accelerations (2 (3 + n)), K_t (n)]``. The offsets and
:data:`MAX_DELAY_TICKS` are compiled into the ticks that call :func:`observer_step`
(``bench/ctrlstep.py``, ``bench/fastloop.py``), whose numba cache is keyed on their own files: a
change here must touch those too, or their cached machine code reads the old layout.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..model.jitcache import njit
from ..device import drive_torque_constants, reflected_inertia
from ..errors import IgenError
from ..model.compiled.entries import forward_of
from .torque_loop import located

_JIT_NO_NRT = dict(cache=True, error_model="numpy", nogil=True, _nrt=False)

MAX_DELAY_TICKS = 256
"""The gyro's delay line: 3 ticks at 1 kHz; a run whose gyro is later keeps the rate filter."""
MO_ON, MO_L1, MO_L2, MO_DELAY, MO_HEAD, MO_PERIOD, MO_ALPHA = 0, 1, 2, 3, 4, 5, 6
MO_OM, MO_DOM, MO_BETA, MO_E, MO_LINE = 7, 10, 13, 16, 19
MO_FWD = MO_LINE + 3 * MAX_DELAY_TICKS
DAMPING = 0.7071
ESTIMATOR_KEY = ("bench", "estimator", "kind")


def size(n) -> int:
    """The state array's length for ``n`` motors."""
    return MO_FWD + 2 * (3 + n) + n


@njit(**_JIT_NO_NRT)
def observer_step(mo, ti, tf, fwd, refl, buf, phase, y, pos, vel, cur, tau_ft, tare, om, dom):
    """One tick of the observer (module docstring) on ``mo`` in place; ``om``, ``dom`` get this
    tick's ``Omega_hat``, ``Omega_dot_hat``. ``y`` the bias-corrected gyro, ``pos``, ``vel`` the
    motors' state, ``cur`` the drives' currents (held since the last tick), ``tau_ft`` the F/T's
    reading and ``tare`` its tare; ``ti, tf, buf`` the renderer's packed tree and scratch (the law's
    model), ``fwd`` its forward dynamics (an address pair, :mod:`igen_cli.model.compiled.entries`:
    ``forward_rows`` or the kernel generated for the tree), ``refl`` the drive trains' reflected
    inertia. ``phase`` 0 (calibration at rest): held at
    the gyro, ``Omega_dot_hat = 0``, the line filled. Compiled without NRT: nothing allocated."""
    n = pos.shape[0]
    N = 3 + n
    size_ = MAX_DELAY_TICKS
    head = int(mo[MO_HEAD])
    if phase == 0:
        for a in range(3):
            mo[MO_OM + a] = y[a]
            mo[MO_DOM + a] = 0.0
            mo[MO_BETA + a] = 0.0
            mo[MO_E + a] = 0.0
            for j in range(size_):
                mo[MO_LINE + 3 * j + a] = y[a]
            om[a] = y[a]
            dom[a] = 0.0
        return
    tau = mo[MO_FWD:MO_FWD + N]
    acc = mo[MO_FWD + N:MO_FWD + 2 * N]
    kt = mo[MO_FWD + 2 * N:MO_FWD + 2 * N + n]
    w_hat = mo[MO_OM:MO_OM + 3]
    for a in range(3):
        tau[a] = tau_ft[a] - tare[a]
    for k in range(n):
        tau[3 + k] = kt[k] * cur[k]
    forward_of(fwd[0], fwd[1])(ti, tf, refl, pos[None, :], w_hat[None, :], vel[None, :], tau[None, :], buf, acc[None, :])
    old = (head - int(mo[MO_DELAY])) % size_
    l1, l2, T = mo[MO_L1], mo[MO_L2], mo[MO_PERIOD]
    for a in range(3):
        mo[MO_LINE + 3 * head + a] = mo[MO_OM + a]
    for a in range(3):
        e = y[a] - mo[MO_LINE + 3 * old + a]
        mo[MO_E + a] = e
        d = mo[MO_DOM + a] + mo[MO_ALPHA] * (acc[a] + mo[MO_BETA + a] + l1 * e - mo[MO_DOM + a])
        om[a] = mo[MO_OM + a]
        dom[a] = d
        mo[MO_DOM + a] = d
        mo[MO_OM + a] += T * d
        mo[MO_BETA + a] += T * l2 * e
    mo[MO_HEAD] = (head + 1) % size_


def fresh(n, kt=None, bandwidth_hz=None, delay_ticks=0, dt=1e-3, low_pass_hz=None) -> np.ndarray:
    """An observer's state array for ``n`` motors, off when ``bandwidth_hz`` is None: torque per amp
    ``kt (n,)`` (N m/A at the joint), the gyro compared ``delay_ticks`` late, period ``dt``."""
    mo = np.zeros(size(n))
    mo[MO_PERIOD] = float(dt)
    if bandwidth_hz is None:
        return mo
    if not 0 <= int(delay_ticks) < MAX_DELAY_TICKS:
        raise IgenError(f"model observer: a gyro delay of {int(delay_ticks)} ticks does not fit its "
                        f"{MAX_DELAY_TICKS}-tick line")
    w = 2 * math.pi * float(bandwidth_hz)
    mo[MO_ON], mo[MO_L1], mo[MO_L2], mo[MO_DELAY] = 1.0, 2 * DAMPING * w, w * w, float(int(delay_ticks))
    mo[MO_ALPHA] = 1.0 if low_pass_hz is None else 1.0 - math.exp(-2 * math.pi * float(low_pass_hz) * dt)
    N = 3 + n
    mo[MO_FWD + 2 * N:MO_FWD + 2 * N + n] = np.ones(n) if kt is None else np.asarray(kt, float)
    return mo


def gyro_delay_ticks(config) -> int:
    """How many ticks late the gyro's sample is when the loop reads it: the sensing delay (line,
    sampling) in whole ticks, as the loop sees it (``rate_loop.closed_loop``'s line), and the DLPF's
    (:func:`~igen_cli.control.estimator.estimate_lag_s` less the rate filter's)."""
    from .gyro_dlpf import dlpf_setting
    dt = 1.0 / float(config["loop_rate_hz"])
    line = math.ceil(float(config["sensing_delay_ms"]) * 1e-3 / dt - 1e-9)
    return int(line + round(dlpf_setting(config["imu"]["dlpf_hz"]).delay_s / dt))


BANDWIDTH_CHOICES_HZ = (5.0, 10.0, 20.0)
"""The observer bandwidths :func:`design` tries, the most filtering first."""
LOW_PASS_CHOICES_HZ = (50.0, 100.0, None)
"""The low-passes it tries on ``Omega_dot_hat`` (None: none), the most filtering first. One is
needed where the drives' torque reaches the model's acceleration within the tick with a gain above
one: the law's torque of the tick is the next tick's input, and the loop alternates at Nyquist
(the prototype at 2000 rpm and 1.5 I_t: +282/s at 500 Hz without it, stable at 200 Hz). Filtering
costs lag, which a jerky motion pays; a wider observer passes more of the gyro's noise through its
correction, and the model's acceleration carries the F/T's count: which balance renders a run best
is :func:`~igen_cli.control.rate_loop.predicted_errors`' question."""
GROWTH_TOLERANCE_PER_S = 0.01
"""An observer may leave the loop's least damped modes (above and below :data:`SLOW_HZ`) this much
less damped than the rate filter leaves them (1/s)."""
SLOW_HZ = 0.5
"""Modes below this are compared apart: the rigid-body ones at DC (the wheels' angles, the PIDs'
integrators) are there with either estimate, the observer's own integrators join them."""


class Design(NamedTuple):
    """An observer's design on the linearised loop: bandwidth and low-pass (Hz, None: none), the
    gyro's delay (ticks), the loop's least damped mode (growth 1/s, frequency Hz), the verdict's
    figures the loop predicts for the run's motion (in band and full band,
    :func:`~igen_cli.control.rate_loop.predicted_errors`), and the rate filter's, against which it
    was chosen; ``tolerance`` the run's verdict (in band, full band) the prediction is scored on."""

    bandwidth_hz: float
    low_pass_hz: float | None
    delay_ticks: int
    growth_per_s: float
    mode_hz: float
    slow_growth_per_s: float
    in_band_error: float
    full_band_error: float
    filter_growth_per_s: float
    filter_slow_growth_per_s: float
    filter_in_band_error: float
    filter_full_band_error: float
    tolerance: tuple = (0.10, 0.25)

    @property
    def holds(self) -> bool:
        """Its loop's least damped modes grow no faster than the rate filter's (plus the tolerance)."""
        return (self.growth_per_s <= self.filter_growth_per_s + GROWTH_TOLERANCE_PER_S
                and self.slow_growth_per_s <= self.filter_slow_growth_per_s + GROWTH_TOLERANCE_PER_S)

    @property
    def score(self) -> float:
        """The predicted verdict: the larger of the two predicted errors over their tolerances (< 1:
        the prediction is inside the tolerance)."""
        return max(self.in_band_error / self.tolerance[0], self.full_band_error / self.tolerance[1])

    @property
    def filter_score(self) -> float:
        """The rate filter's :attr:`score`."""
        return max(self.filter_in_band_error / self.tolerance[0], self.filter_full_band_error / self.tolerance[1])

    def describe(self) -> dict:
        return {"bandwidth_hz": self.bandwidth_hz, "low_pass_hz": self.low_pass_hz,
                "gyro_delay_ticks": self.delay_ticks,
                "least_damped_mode": {"growth_per_s": self.growth_per_s, "frequency_hz": self.mode_hz},
                "slow_modes_growth_per_s": self.slow_growth_per_s,
                "predicted_in_band_error": self.in_band_error, "predicted_full_band_error": self.full_band_error,
                "scored_on_tolerance": {"in_band_error": self.tolerance[0], "full_band_error": self.tolerance[1]},
                "rate_filter": {"least_damped_growth_per_s": self.filter_growth_per_s,
                                "slow_modes_growth_per_s": self.filter_slow_growth_per_s,
                                "predicted_in_band_error": self.filter_in_band_error,
                                "predicted_full_band_error": self.filter_full_band_error}}


def _growths(model):
    """``(growth, frequency)`` of the least damped mode at :data:`SLOW_HZ` and up, and the growth of
    the least damped one below."""
    from .rate_loop import modes
    ms = modes(model)
    fast = next((m for m in ms if m.frequency_hz >= SLOW_HZ), None)
    slow = next((m for m in ms if m.frequency_hz < SLOW_HZ), None)
    return (fast.growth_per_s if fast else -math.inf, fast.frequency_hz if fast else 0.0,
            slow.growth_per_s if slow else -math.inf)


_DESIGNS: dict = {}
""":func:`design`'s results by their inputs, so that a process's runs of one point design once (a
design is ten linearised loops with their noise and rendering-error sweeps, ~0.5 s; the test suite's bench
runs repeat a few points many times)."""


def design_key(device, inertia_a, config, wheel_speeds_rad_s, params, lead_s, bandwidths, low_passes, spectrum):
    """Everything :func:`design` reads, as bytes: the device's tree, drive trains and hand (its
    reference inertia), the sensors' noise on its measurements, the run's point, gains and motion
    (a digest of its torque spectrum), and the ``bench:`` keys the loop model and the verdict take."""
    import hashlib

    from ..model.compiled.layout import pack
    from .sensors import measurement_noise
    ti, tf = pack(device.tree, np.asarray(inertia_a, float))
    motion = hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in spectrum)).digest()
    arrays = (ti, tf, reflected_inertia(device), drive_torque_constants(device), np.asarray(device.reference_inertia, float),
              measurement_noise(device, config, True), np.asarray(wheel_speeds_rad_s, float), np.asarray(params, float))
    keys = (config["loop_rate_hz"], config["sensing_delay_ms"], config["imu"]["dlpf_hz"],
            config.get("omega_filter_hz"), tuple(sorted(config["encoder_observer"].items())), verdict_tolerances(config),
            config["ft"]["backend"])
    return b"".join(np.ascontiguousarray(a).tobytes() + bytes(str(a.shape), "ascii") for a in arrays) + motion + \
        repr((keys, float(lead_s), tuple(bandwidths), tuple(low_passes))).encode()


def verdict_tolerances(config) -> tuple:
    """``(in band, full band, in_band_hz, min_prescribed_Nm)`` of the run's verdict (``bench.verdict``,
    its schema's defaults for what it leaves out; tolerances as fractions)."""
    from ..config.bench import VERDICT_SCHEMA
    v = {**VERDICT_SCHEMA.validate({}, ("verdict",)), **{k: x for k, x in (config.get("verdict") or {}).items()
                                                          if x is not None}}
    return (float(v["in_band_error_pct"]) / 100.0, float(v["full_band_error_pct"]) / 100.0, float(v["in_band_hz"]),
            float(v["min_prescribed_Nm"]))


def design(device, inertia_a, config, wheel_speeds_rad_s, params, lead_s, spectrum, bandwidths=BANDWIDTH_CHOICES_HZ,
           low_passes=LOW_PASS_CHOICES_HZ) -> tuple:
    """``(best Design or None, every Design tried)``: the observer for a run, on the linearised loop
    (:func:`~igen_cli.control.rate_loop.closed_loop` with the observer in the tick and the F/T among
    the measurements). A candidate qualifies when its least damped modes (0.5 Hz and up, and
    below) grow no faster than the rate filter's (with its ``lead_s``) plus
    :data:`GROWTH_TOLERANCE_PER_S` (:attr:`Design.holds`). Each one's verdict is predicted for the
    run's motion (``spectrum``, :func:`~igen_cli.control.rate_loop.torque_spectrum`): its rendering
    error weighed by the motion's torque spectrum and the sensors' noise it passes
    (:func:`~igen_cli.control.rate_loop.predicted_errors`), scored against the run's tolerances
    (:attr:`Design.score`): the qualifying candidate of lowest score, None where none qualifies (an
    observer the model says grows is never taken). Whether it beats the rate filter
    (:attr:`Design.filter_score`) is :func:`for_run`'s question (``auto`` asks it, ``model`` does not)."""
    key = design_key(device, inertia_a, config, wheel_speeds_rad_s, params, lead_s, bandwidths, low_passes, spectrum)
    if key not in _DESIGNS:
        if len(_DESIGNS) >= 256:
            _DESIGNS.clear()
        _DESIGNS[key] = _design(device, inertia_a, config, wheel_speeds_rad_s, params, lead_s, spectrum, bandwidths,
                                low_passes)
    best, tried = _DESIGNS[key]
    return best, list(tried)


def _design(device, inertia_a, config, wheel_speeds_rad_s, params, lead_s, spectrum, bandwidths, low_passes) -> tuple:
    """:func:`design` itself (uncached)."""
    from .rate_loop import closed_loop, predicted_errors
    from .sensors import FT_TORQUE_SIGMA_NM, measurement_noise

    n = device.tree.n_motors
    dt = 1.0 / float(config["loop_rate_hz"])
    delay = gyro_delay_ticks(config)
    kt = drive_torque_constants(device)
    tol_in, tol_full, hz, floor = verdict_tolerances(config)
    tol = (tol_in, tol_full)
    # the worse judge counts: where an F/T reads the hand, its own count is in that judge's error
    reading = FT_TORQUE_SIGMA_NM if config["ft"]["backend"] != "none" else 0.0
    ref = closed_loop(device, inertia_a, config, wheel_speeds_rad_s, params, lead_s=lead_s)
    g_ref, _, s_ref = _growths(ref)
    e_ref = predicted_errors(ref, inertia_a, spectrum, measurement_noise(device, config, False), hz, floor, reading)
    sig = measurement_noise(device, config, True)
    tried = []
    for bw in bandwidths:
        for lp in low_passes:
            model = closed_loop(device, inertia_a, config, wheel_speeds_rad_s, params, lead_s=0.0,
                                mo=fresh(n, kt, bw, delay, dt, lp))
            g, f, slow = _growths(model)
            e = predicted_errors(model, inertia_a, spectrum, sig, hz, floor, reading)
            tried.append(Design(float(bw), lp, delay, g, f, slow, *e, g_ref, s_ref, *e_ref, tol))
    ok = [d for d in tried if d.holds]
    if not ok:
        return None, tried
    return min(ok, key=lambda d: d.score), tried


def for_run(device, inertia_a, config, wheel_speeds_rad_s, params, lead_s, motion, duration_s,
            mode="render") -> tuple:
    """``(state array, how chosen, Design or None)`` of the estimate a bench run of ``device`` with
    ``config`` (its ``bench:`` section, the run's rate-filter cut-off) takes: ``bench.estimator.kind``
    ``model`` or ``auto`` on the simulated F/T: the observer :func:`design` finds (for ``auto``, the
    rate filter where it finds none or where the filter is predicted to render no worse; for
    ``model``, an error where it finds none); a ``bandwidth_hz`` or
    ``low_pass_hz`` set in the file narrows its search to that value. The rate filter with
    ``rate-filter``, without an F/T, with ``auto`` on a real one (whose frame the ``bench:`` section
    does not calibrate into the frame's axes), and outside rendering (the video's model check
    compares the F/T with eq. 5 at the estimated motion, which must not come from the F/T).
    ``motion`` (``motion(t) -> (Omega, Omega_dot)``) and ``duration_s``: the run's, along which the
    design predicts the verdict (eq. (7)'s torque spectrum, :func:`~igen_cli.control.rate_loop.torque_spectrum`,
    computed only where a design is made)."""
    n = device.tree.n_motors
    dt = 1.0 / float(config["loop_rate_hz"])
    est = config.get("estimator") or {}
    kind = est.get("kind", "auto")
    where = est.get("set_by") or ".".join(ESTIMATOR_KEY)
    ft = config["ft"]["backend"]
    off = fresh(n, dt=dt)
    if mode != "render":
        return off, "rate filter (not rendering: the model check must not estimate from the F/T)", None
    if kind == "rate-filter":
        return off, "rate filter (bench.estimator.kind: rate-filter)", None
    if ft == "none":
        if kind == "model":
            raise located(device, where, ESTIMATOR_KEY,
                          "model needs the F/T sensors, and bench.ft.backend is none")
        return off, "rate filter (auto: no F/T sensor)", None
    if kind == "auto" and ft != "sim":
        return off, ("rate filter (auto: a real F/T's frame is not calibrated into the frame's axes by the "
                     "bench: section; kind: model uses it)"), None
    delay = gyro_delay_ticks(config)
    if delay >= MAX_DELAY_TICKS:
        why = f"the gyro is {delay} ticks late, longer than the observer's {MAX_DELAY_TICKS}-tick line"
        if kind == "model":
            raise located(device, where, ESTIMATOR_KEY, f"model: {why}")
        return off, f"rate filter (auto: {why})", None
    bws = BANDWIDTH_CHOICES_HZ if est.get("bandwidth_hz") is None else (float(est["bandwidth_hz"]),)
    lps = LOW_PASS_CHOICES_HZ if est.get("low_pass_hz") is None else (float(est["low_pass_hz"]),)
    from .rate_loop import torque_spectrum
    spectrum = torque_spectrum(inertia_a, motion, duration_s, config["loop_rate_hz"])
    d, tried = design(device, inertia_a, config, wheel_speeds_rad_s, params, lead_s, spectrum, bws, lps)
    if d is None:
        c = min(tried, key=lambda t: t.growth_per_s)
        why = (f"none of {len(tried)} observers leaves its linearised loop as damped as the rate filter (the least "
               f"growing, {c.bandwidth_hz:g} Hz: {c.growth_per_s:+.2f}/s at {c.mode_hz:.1f} Hz, slow modes "
               f"{c.slow_growth_per_s:+.2f}/s, against the rate filter's {c.filter_growth_per_s:+.2f}/s and "
               f"{c.filter_slow_growth_per_s:+.2f}/s; every closed-loop mode from {SLOW_HZ:g} Hz and below it, "
               f"the controller's own included)")
        if kind == "model":
            raise located(device, where, ESTIMATOR_KEY, f"model: {why}")
        return off, f"rate filter (auto: {why})", None
    if kind == "auto" and not d.score < d.filter_score:
        lp = f" with a {d.low_pass_hz:g} Hz low-pass" if d.low_pass_hz else ""
        return off, (f"rate filter (auto: the observers its linearised loop holds are predicted to render no better "
                     f"along this motion: at best {d.bandwidth_hz:g} Hz{lp}, {d.in_band_error:.1%} in band and "
                     f"{d.full_band_error:.1%} full band, against the filter's {d.filter_in_band_error:.1%} and "
                     f"{d.filter_full_band_error:.1%})"), None
    return (fresh(n, drive_torque_constants(device), d.bandwidth_hz, d.delay_ticks, dt, d.low_pass_hz),
            f"model observer ({kind}): forward dynamics from the F/T and the drives' currents, the gyro "
            f"{d.delay_ticks} ticks late correcting it at {d.bandwidth_hz:g} Hz"
            + (f", Omega_dot low-passed at {d.low_pass_hz:g} Hz" if d.low_pass_hz else "")
            + f"; predicted along this motion {d.in_band_error:.1%} in band, {d.full_band_error:.1%} full band (rate "
              f"filter {d.filter_in_band_error:.1%}, {d.filter_full_band_error:.1%})", d)
