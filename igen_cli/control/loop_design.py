"""Position-loop design (paper, section IV-C): plant discretization, margins, the sample-by-sample
loop simulation and the optimiser that ``igen tune`` (:mod:`igen_cli.sim.tune`) runs per motor.

* **PID** (:mod:`igen_cli.control.pid`): ``C(z) = kp + ki Ts z/(z-1) + kd (z-1)/((Tf+Ts) z - Tf)``,
  the backward-Euler form of ``kp + ki/s + kd s/(Tf s + 1)``, with clamping anti-windup at the
  drive's limit; the loop simulation steps the same compiled :func:`~igen_cli.control.pid.pid_update`
  the bench runs.
* **Loop**: ``L(z) = C(z) P_zoh(z) z^-m`` with the plant (:mod:`igen_cli.control.plant`) discretized
  by ``control.c2d(..., 'zoh')`` at the loop rate and the sensing delay as ``m`` whole samples (a
  fractional rest by a 2nd-order Pade before the ZOH). It is evaluated factored
  (:func:`loop_response`: the PID, the plant's delta-form state space, ``exp(-j m w Ts)``) and its
  stability judged by the Nyquist criterion (:func:`nyquist_stable`): the expanded polynomials'
  roots crowd ``z = 1`` at a fast loop and lose every digit.
* **Optimiser** (:func:`design_loop`): the PID's shape is set by a crossover ``wc``: derivative zero at
  ``wc/alpha``, filter pole ``1/Tf = alpha wc``, integral zero at ``wc/beta``, gain so ``|L(wc)| = 1``
  at the home configuration. It searches ``(alpha, beta)`` on a grid and bisects ``wc`` for the
  widest closed-loop bandwidth (the smallest over the configurations) that keeps, at *every*
  sampled load inertia, a stable loop with phase margin >= 45 deg and gain margin >= 6 dB (both
  the upper and, for this conditionally stable loop, the lower gain margin), and keeps the drive
  command within its limit when following the reference trajectory.
* **Report**: margins (python-control's definitions, on the loop's exact frequency response), closed-loop
  bandwidth, step overshoot and settling (``control.step_info`` on the sampled step response), the tracking error on the reference from :func:`simulate_loop`
  (saturation, anti-windup, delay, and the coupling torques of eq. 6 as a disturbance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model.jitcache import njit
from ..config.bench import LOOP_RATE_RANGE_HZ
from ..errors import DesignNotMetError
from .pid import PIDGains, pid_update, shaped_gains
from .plant import MotorPlant

PHASE_MARGIN_DEG = 45.0
GAIN_MARGIN_DB = 6.0
ALPHAS = (2.0, 3.0, 4.0, 6.0, 9.0)
BETAS = (4.0, 8.0, 16.0, 32.0)
FEEDFORWARD_SHORTFALL = 0.1
"""Fraction of the modelled drive command the bench's feed-forward (eq. 6's ``tau_m + J_rotor
q_ddot``) is taken to miss when the loops are designed: a motor's torque constant and a gearhead's
efficiency are known to about 10 %, and that error is what the PID must correct."""



@dataclass(frozen=True)
class DiscretePlant:
    """ZOH discretization of a plant at one joint inertia, with the sensing delay.

    ``num``/``den`` (python-control's form, for plots) expand ``P_zoh(z) z^-m`` into polynomials in
    ``z``: at a fast loop their roots crowd ``z = 1`` (the PID's integrator and the plant's two at
    0.2 Hz are within 1e-4 of it at 5 kHz) and evaluating or root-finding them loses every digit.
    The design therefore evaluates the loop factored (:func:`loop_response`): the plant from its
    state space in the delta form ``E = Ad - I`` (accurate near ``z = 1``), the delay as
    ``z^-m = exp(-j m w Ts)`` (its cost independent of ``m``)."""

    J: float
    Ts: float
    delay_s: float
    num: np.ndarray          # P_zoh(z) z^-m (pade rest included), descending powers of z
    den: np.ndarray
    m: int = 0               # whole samples of delay
    E: np.ndarray = None     # Ad - I of P_zoh (pade rest included), drive command -> angle
    Bd: np.ndarray = None
    Cd: np.ndarray = None
    Dd: float = 0.0
    sim: tuple = None        # (Ad, Bd) of plant.state_space(J) (inputs [u, d]) for the step response
    frac: float = 0.0        # the fractional rest of the delay, in samples
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def transfer_function(self):
        import control
        return control.tf(self.num, self.den, self.Ts)

    def response(self, zm1, key=None):
        """``P_zoh(z)`` (no delay) at ``z = 1 + zm1``; cached under ``key``."""
        if key is not None and key in self._cache:
            return self._cache[key]
        n = self.E.shape[0]
        M = zm1[:, None, None] * np.eye(n) - self.E
        x = np.linalg.solve(M, np.broadcast_to(self.Bd.astype(complex), (zm1.size, n, 1)))[..., 0]
        out = x @ self.Cd[:, 0].astype(complex) + self.Dd
        if key is not None:
            self._cache[key] = out
        return out

    def unstable_poles(self) -> int:
        """Open-loop poles of ``P_zoh`` outside the unit circle (none on it: ``z = 1`` is indented)."""
        lam = np.linalg.eigvals(self.E)
        return int(np.sum(np.abs(1.0 + lam) > 1.0 + 1e-12))


def _delta_ss(A, B, Ts):
    """``(Ad - I, Bd)`` of the ZOH discretization, accurately: ``Phi = int_0^Ts e^(A t) dt`` from
    one matrix exponential, ``Ad - I = A Phi``, ``Bd = Phi B`` (no ``I + small`` rounding)."""
    from scipy.linalg import expm
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = A * Ts
    M[:n, n:] = np.eye(n) * Ts
    Phi = expm(M)[:n, n:]
    return A @ Phi, Phi @ B


def discretize(plant: MotorPlant, J, Ts, delay_s) -> DiscretePlant:
    """``P(s)`` at inertia ``J``, ZOH at ``Ts``, sensing delay as whole samples (+ Pade rest)."""
    import control
    from scipy.signal import cont2discrete

    P = plant.transfer_function(J)
    m = int(math.floor(delay_s / Ts + 1e-9))
    rest = delay_s - m * Ts
    if rest > 1e-12:
        P = P * control.tf(*control.pade(rest, 2))
    Pd = control.c2d(P, Ts, "zoh")
    num, den = np.atleast_1d(Pd.num[0][0]), np.atleast_1d(Pd.den[0][0])
    den = np.r_[den, np.zeros(m)]                       # times z^m
    S = control.ss(P)
    E, Bd = _delta_ss(np.asarray(S.A, float), np.asarray(S.B, float), Ts)
    A2, B2, C2, D2 = plant.state_space(J)
    Ad2, Bd2, *_ = cont2discrete((A2, B2, C2, D2), Ts, method="zoh")
    return DiscretePlant(float(J), Ts, delay_s, num, den, m, E, Bd, np.asarray(S.C, float).T,
                         float(np.asarray(S.D).ravel()[0]), (np.ascontiguousarray(Ad2), np.ascontiguousarray(Bd2)),
                         float(delay_s / Ts - m))


def _zm1(theta):
    """``exp(j theta) - 1`` without cancellation."""
    return 2j * np.sin(0.5 * theta) * np.exp(0.5j * theta)


def pid_response(gains: PIDGains, zm1):
    """``C(z)`` at ``z = 1 + zm1``: ``kp + ki Ts z/(z-1) + kd (z-1)/((Tf+Ts)(z-1) + Ts)``."""
    Ts = gains.Ts
    return gains.kp + gains.ki * Ts * (1.0 + zm1) / zm1 + gains.kd * zm1 / ((gains.Tf + Ts) * zm1 + Ts)


def loop_response(gains: PIDGains, dp: DiscretePlant, w, key=None):
    """``L(e^(j w Ts)) = C P_zoh z^-m`` on the frequencies ``w`` [rad/s], factored (see
    :class:`DiscretePlant`): accurate at any loop rate, its cost independent of the delay."""
    theta = np.asarray(w, float) * gains.Ts
    zm1 = _zm1(theta)
    return pid_response(gains, zm1) * dp.response(zm1, key) * np.exp(-1j * dp.m * theta)


def _contour(Ts, w):
    """The Nyquist contour's upper half as ``(z - 1, log z)``: a small arc outside ``z = 1`` (the
    integrators there counted inside), then the unit circle up to ``z = -1``."""
    t0 = float(w[0]) * Ts * 1e-3
    arc = t0 * np.exp(1j * np.linspace(0.0, 0.5 * np.pi, 48))
    th = np.r_[np.geomspace(t0, float(w[0]) * Ts, 120)[1:-1], np.asarray(w) * Ts, np.pi]
    return np.r_[arc, _zm1(th)], np.r_[np.log1p(arc), 1j * th]


def nyquist_stable(gains: PIDGains, dp: DiscretePlant, w) -> bool:
    """Closed-loop stability of ``1 + L`` by the Nyquist criterion on ``L``'s frequency response
    (the encirclements of -1 equal the open loop's poles outside the unit circle), not by the roots
    of the expanded characteristic polynomial (meaningless at a fast loop, see
    :class:`DiscretePlant`; and of degree ``m + 4`` with the delay). A contour too coarse for the
    phase of ``1 + L`` (a step over 90 deg) counts as unstable."""
    key = ("contour", float(w[0]), float(w[-1]), len(w))
    zm1, logz = dp._cache.get(key + ("z",)) or _contour(gains.Ts, w)
    dp._cache[key + ("z",)] = (zm1, logz)
    F = 1.0 + pid_response(gains, zm1) * dp.response(zm1, key) * np.exp(-dp.m * logz)
    if not np.all(np.isfinite(F)) or np.any(F == 0):
        return False
    steps = np.angle(F[1:] / F[:-1])
    if np.max(np.abs(steps)) > 0.5 * np.pi:
        return False
    return int(round(float(np.sum(steps)) / np.pi)) == dp.unstable_poles()


def loop_polynomials(gains: PIDGains, dp: DiscretePlant):
    cn, cd = gains.polynomials()
    return np.convolve(cn, dp.num), np.convolve(cd, dp.den)   # polymul without its poly1d overhead


def loop_transfer_function(gains: PIDGains, dp: DiscretePlant):
    """``L(z) = C(z) P_zoh(z) z^-m`` (python-control)."""
    import control
    num, den = loop_polynomials(gains, dp)
    return control.tf(num, den, gains.Ts)


def _grid(Ts, points=1500):
    return np.geomspace(2 * np.pi * 1e-2, np.pi / Ts * 0.999, points)


def quick_margins(gains: PIDGains, dp: DiscretePlant, w):
    """Fast margins on a frequency grid (for the optimizer): ``(stable, pm_deg, gm_db_min_abs,
    wc, bandwidth_rad_s)``. ``gm_db_min_abs`` is the smaller of the upper and lower gain margins in
    |dB| (this loop is conditionally stable: the phase is below -180 deg at low frequency). The
    loop is evaluated factored (:func:`loop_response`), stability by :func:`nyquist_stable`."""
    Ts = gains.Ts
    stable = nyquist_stable(gains, dp, w)
    L = loop_response(gains, dp, w, key=("grid", float(w[0]), float(w[-1]), len(w)))
    mag = np.abs(L)
    lm = np.log(mag)
    ic = np.flatnonzero(np.diff(np.sign(lm)) != 0)
    pm, wc = math.inf, math.nan
    for i in ic:
        f = lm[i] / (lm[i] - lm[i + 1])
        wx = w[i] * (w[i + 1] / w[i]) ** f
        Lx = loop_response(gains, dp, np.array([wx]))[0]
        p = np.remainder(np.degrees(np.angle(Lx)), 360.0) - 180.0
        if abs(p) < abs(pm):
            pm, wc = p, wx
    im = L.imag
    ig = np.flatnonzero((np.diff(np.sign(im)) != 0) & (L.real[:-1] < 0))
    gm = math.inf
    for i in ig:
        f = im[i] / (im[i] - im[i + 1])
        g = -20 * np.log10(mag[i] + f * (mag[i + 1] - mag[i]))
        gm = min(gm, abs(g))
    T = np.abs(L / (1 + L))
    below = np.flatnonzero(T < 1 / math.sqrt(2))
    bw = float(w[below[0]]) if below.size else float(w[-1])
    return stable, float(pm), float(gm), float(wc), bw


@dataclass
class Margins:
    """Margins of one loop at one joint inertia (:func:`margins`: python-control's definitions on
    the loop's exact frequency response, :func:`loop_response`).

    This loop is conditionally stable (PID integrator and the plant's double integrator: the phase
    is below -180 deg at low frequency), so it has two gain margins: the *upper*, how much the gain
    may rise (phase crossover above the gain crossover; positive dB), and the *lower*, how much it
    may fall (phase crossover below it; negative dB). ``gain_margin_db`` is the one nearer 0 dB
    (python-control's choice, signed): -32 dB means the gain may drop 32 dB before the loop goes
    unstable, not a margin below the 6 dB rule (the rule is on ``|GM|``)."""

    J: float
    gain_margin_db: float
    phase_margin_deg: float
    crossover_hz: float
    phase_crossover_hz: float
    stability_margin: float
    bandwidth_hz: float
    stable: bool
    overshoot_pct: float
    settling_time_s: float
    upper_gain_margin_db: float = math.inf
    lower_gain_margin_db: float = -math.inf

    def describe(self):
        return {"joint_inertia_kg_m2": self.J, "gain_margin_db": self.gain_margin_db,
                "upper_gain_margin_db": self.upper_gain_margin_db, "lower_gain_margin_db": self.lower_gain_margin_db,
                "phase_margin_deg": self.phase_margin_deg, "crossover_hz": self.crossover_hz,
                "phase_crossover_hz": self.phase_crossover_hz, "stability_margin": self.stability_margin,
                "bandwidth_hz": self.bandwidth_hz, "stable": self.stable,
                "step_overshoot_pct": self.overshoot_pct, "step_settling_time_s": self.settling_time_s}


def step_response(gains: PIDGains, dp: DiscretePlant, duration_s):
    """The loop's unit step response (PID only, no saturation) as the bench runs it, sample by
    sample (:func:`_loop_kernel`; the delay a ring of ``m`` samples, its cost independent of ``m``)."""
    Ad, Bd = dp.sim
    n = max(int(round(duration_s / gains.Ts)), 2)
    out = np.zeros((n, 5))
    z = np.zeros(n)
    _loop_kernel(Ad, Bd, np.zeros(Ad.shape[0]), np.zeros(dp.m + 2), 0.0, np.ones(n), z, z, dp.m, dp.frac,
                 gains.kp, gains.ki, gains.kd, gains.Tf, gains.Ts, math.inf, True, out)
    return np.arange(n) * gains.Ts, out[:, 0]


def _crossings(fun, w):
    """Roots of ``fun`` (vectorised) between the sign changes of ``fun(w)``, refined by brentq."""
    from scipy.optimize import brentq
    v = fun(w)
    idx = np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)
    return np.array([brentq(lambda x: float(fun(np.array([x]))[0]), w[i], w[i + 1], xtol=1e-12 * w[i],
                            rtol=1e-12) for i in idx])


def margins(gains: PIDGains, dp: DiscretePlant, points=3000) -> Margins:
    """Margins, closed-loop bandwidth and step response of ``L = C P z^-m``, as python-control's
    ``stability_margins`` defines them (gain margin: the one nearest 0 dB, signed; phase margin: at
    the gain crossover where it is smallest in magnitude) but on the loop's exact frequency response
    (:func:`loop_response`, crossings refined by brentq), not on the expanded transfer function,
    whose polynomials lose every digit at a fast loop (:class:`DiscretePlant`). Stability is
    :func:`nyquist_stable`. The step (``control.step_info`` on the loop simulated sample by sample)
    is followed long enough for the integral zero (``wc / beta``) to settle, so ``settling_time_s``
    is NaN only for an unstable loop."""
    import control

    w = _grid(gains.Ts, points)
    L = loop_response(gains, dp, w)
    stable = nyquist_stable(gains, dp, w)
    Lf = lambda x: loop_response(gains, dp, x)                              # noqa: E731
    wpc = _crossings(lambda x: Lf(x).imag, w)
    wpc = wpc[Lf(wpc).real < 0] if wpc.size else wpc
    wgc = _crossings(lambda x: np.log(np.abs(Lf(x))), w)
    gdb = -20 * np.log10(np.abs(Lf(wpc))) if wpc.size else np.array([])
    up = float(gdb[gdb > 0].min()) if (gdb > 0).any() else math.inf
    lo = float(gdb[gdb < 0].max()) if (gdb < 0).any() else -math.inf
    if gdb.size:
        i = int(np.argmin(np.abs(gdb)))
        gm_db, wp = float(gdb[i]), float(wpc[i])
    else:
        gm_db, wp = math.inf, math.nan
    if wgc.size:
        pms = np.remainder(np.degrees(np.angle(Lf(wgc))), 360.0) - 180.0
        j = int(np.argmin(np.abs(pms)))
        pm, wc = float(pms[j]), float(wgc[j])
    else:
        pm, wc = math.inf, math.nan
    sm = float(np.min(np.abs(1 + L)))
    T = np.abs(L / (1 + L))
    below = np.flatnonzero(T < 1 / math.sqrt(2))
    bw = float(w[below[0]]) if below.size else float(w[-1])
    info = {}
    if stable:
        zero = gains.ki / gains.kp if gains.kp > 0 and gains.ki > 0 else (wc if np.isfinite(wc) else 1.0)
        t, y = step_response(gains, dp, min(max(2.0, 10.0 / zero), 120.0))
        info = control.step_info(y, T=t)
    return Margins(dp.J, gm_db, pm, wc / 2 / np.pi, wp / 2 / np.pi, sm, bw / 2 / np.pi, stable,
                   float(info.get("Overshoot", math.nan)), float(info.get("SettlingTime", math.nan)), up, lo)


def encoder_noise_torque(gains: PIDGains, dp: DiscretePlant, resolution_rad: float, torque_per_output: float,
                         observer_hz=None, points=4000) -> float:
    """RMS torque the hand feels from the encoder's quantization through this loop [N m].

    Quantization by ``resolution_rad`` is white noise of variance ``q^2 / 12`` per sample (one-sided
    PSD ``2 sigma^2 Ts``); the loop turns it into drive command through ``C S = C / (1 + L)``, the
    command into joint torque by ``torque_per_output``, and that torque reacts on the frame and
    reaches the hand through :func:`igen_cli.control.hand.transmission`:

        sigma_tau^2 = int_0^{fs/2} |k C S|^2 |T_hand|^2 2 sigma^2 Ts df.

    This is the price of bandwidth: the derivative term's gain on a one-count step grows with the
    crossover (issue 9: a 43 Hz gimbal loop rendered 10.5 % full-band error with 2048-count encoders
    and 3.2 % with ideal ones, the in-band error unchanged at 2.9 %). ``observer_hz``: the PID sees
    the encoder observer's estimate (:mod:`igen_cli.control.joint_observer`), which passes the
    quantization through its low-pass (:func:`~igen_cli.control.joint_observer.noise_response`).
    """
    from .hand import transmission
    from .joint_observer import noise_response

    Ts = gains.Ts
    f = np.linspace(0.5 / Ts / points, 0.5 / Ts, points)      # z = 1 (the integrators) left out: C S -> 0
    C = pid_response(gains, _zm1(2 * np.pi * f * Ts))
    L = loop_response(gains, dp, 2 * np.pi * f)
    psd = 2.0 * (resolution_rad ** 2 / 12.0) * Ts
    seen = 1.0 if observer_hz is None else np.abs(noise_response(observer_hz, Ts, f)) ** 2
    integrand = np.abs(torque_per_output * C / (1.0 + L)) ** 2 * transmission(f) ** 2 * psd * seen
    return float(np.sqrt(np.sum(integrand) * (f[1] - f[0])))


# --------------------------------------------------------------------------------------------------
# sample-by-sample loop simulation


@njit(cache=True, nogil=True)
def _loop_kernel(Ad, Bd, x0, hist0, integral0, r, d, ff, m, frac, kp, ki, kd, Tf, Ts, lim, current_drive, out):
    """One motor's loop from state ``x0``: ``out[:, 0..4]`` = angle, rate, applied current,
    unsaturated command, applied command. The drive gets feed-forward ``ff`` plus the PID, clipped at
    ``lim`` (the bench's order: :func:`igen_cli.bench.controller._feedback`). The measured angle is ``m + frac`` samples old;
    ``hist0[j]`` is the angle ``j + 1`` samples before the start, ``integral0`` the integrator's
    initial value (the error and the derivative filter start at zero: see :func:`initial_state`)."""
    nx = Ad.shape[0]
    x = x0.copy()
    size = m + 2
    ring = np.empty(size)                 # ring[(head + j) % size]: the angle j samples ago
    for j in range(size - 1):
        ring[(j + 1) % size] = hist0[j]
    head = 0
    integral = integral0
    deriv = 0.0
    last = 0.0
    for k in range(r.shape[0]):
        ring[head] = x[0]
        y = (1.0 - frac) * ring[(head + m) % size] + frac * ring[(head + m + 1) % size]
        head = (head - 1) % size
        e = r[k] - y
        ua, u, integral, deriv = pid_update(e, last, integral, deriv, kp, ki, kd, Tf, Ts, lim)
        last = e
        u = u + ff[k]
        ua = min(max(ua + ff[k], -lim), lim)
        out[k, 0] = x[0]
        out[k, 1] = x[1]
        out[k, 2] = ua if current_drive else x[2]
        out[k, 3] = u
        out[k, 4] = ua
        xn = np.zeros(nx)
        for i in range(nx):
            s = Bd[i, 0] * ua + Bd[i, 1] * d[k]
            for j in range(nx):
                s += Ad[i, j] * x[j]
            xn[i] = s
        x = xn
    return out



@dataclass
class Reference:
    """The loops' reference: the washed-out trajectory of ``simulate()`` at the loop rate."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    tau_m: np.ndarray
    omega: np.ndarray
    domega: np.ndarray
    tau_a: np.ndarray
    tau_des: np.ndarray
    sim: object


def reference(sim, Ts) -> Reference:
    t = np.arange(0.0, sim.t[-1] + 1e-12, Ts)
    interp = lambda X: np.stack([np.interp(t, sim.t, X[:, k]) for k in range(X.shape[1])], -1)  # noqa: E731
    omega, domega = sim.scenario.motion(t)
    return Reference(t, interp(sim.q), interp(sim.dq), interp(sim.ddq), interp(sim.tau_m), omega, domega,
                     interp(sim.tau_a), interp(sim.tau_des), sim)


def disturbance(plant: MotorPlant, ref: Reference, k: int):
    """Joint torque the loop must supply beyond ``J_nominal q_ddot``: the rest of eq. (6)
    (coupling and velocity terms), so that perfect tracking needs exactly ``tau_m + J_rotor q_ddot``."""
    return ref.tau_m[:, k] - plant.inertia_nominal_kg_m2 * ref.ddq[:, k]


def initial_state(plant: MotorPlant, ref: Reference, k: int, Ts: float, delay_s: float):
    """The loop's steady state at the start of the reference, so the first samples kick nothing.

    A spinning wheel (``dq0 != 0``) is a ramp reference; the loop (two integrators: the PID's and
    the plant's) follows a ramp with zero *measured* error, so in steady state the joint leads the
    reference by the sensing delay: ``x(t) = r(t + delay)`` for ``t <= 0``. Then the delayed
    measurement equals the reference (error 0, so the derivative filter and ``last`` error are 0),
    the past measurements ``hist0[j] = dq0 (delay - (j + 1) Ts)`` (relative to ``q0``), and the
    integrator holds the part of the drive command :func:`feedforward_demand` needs at ``t = 0``
    that the feed-forward misses (:data:`FEEDFORWARD_SHORTFALL`). A voltage drive also starts with
    that current flowing.
    Returns ``(x0, hist0, integral0)``.

    Starting instead from an empty history (the angle seen as 0 for ``m`` samples while the wheel
    turns) makes the first measurement an error step of ``dq0 m Ts`` whose derivative kick,
    ``kd dq0 Ts / (Tf + Ts)`` per sample, put the wheels' command at the drive's limit."""
    dq0, a0 = float(ref.dq[0, k]), float(ref.ddq[0, k])
    m = int(math.floor(delay_s / Ts + 1e-9))
    x0 = np.zeros(3 if plant.drive == "voltage" else 2)
    x0[0] = dq0 * delay_s + 0.5 * a0 * delay_s ** 2
    x0[1] = dq0 + a0 * delay_s
    tp = delay_s - Ts * np.arange(1, m + 3)
    hist0 = dq0 * tp + 0.5 * a0 * tp ** 2
    ff = feedforward_demand(plant, ref, k)
    integral0 = FEEDFORWARD_SHORTFALL * float(ff[0]) if ff.size else 0.0
    if plant.drive == "voltage":
        x0[2] = float((ref.tau_m[0, k] + plant.reflected_inertia_kg_m2 * ref.ddq[0, k]) / plant.torque_gain)
    return x0, hist0, integral0


def simulate_loop(plant: MotorPlant, gains: PIDGains, ref: Reference, k: int, delay_s: float):
    """Track motor ``k``'s reference as the bench does, feed-forward plus the discrete PID, on the
    linear plant (nominal inertia), saturation and anti-windup included. The feed-forward is the
    model's demand short by :data:`FEEDFORWARD_SHORTFALL`, so the PID is designed for the model error
    a real drive leaves it. Returns ``(angle, rate, accel, current, command_unsat)``."""
    from scipy.signal import cont2discrete

    Ts = gains.Ts
    J = plant.joint_inertia()
    A, B, C, D = plant.state_space(J)
    Ad, Bd, *_ = cont2discrete((A, B, C, D), Ts, method="zoh")
    m = int(math.floor(delay_s / Ts + 1e-9))
    frac = delay_s / Ts - m
    d = disturbance(plant, ref, k)
    r = ref.q[:, k] - ref.q[0, k]
    out = np.zeros((r.size, 5))
    x0, hist0, integral0 = initial_state(plant, ref, k, Ts, delay_s)
    ff = (1.0 - FEEDFORWARD_SHORTFALL) * feedforward_demand(plant, ref, k)
    _loop_kernel(np.ascontiguousarray(Ad), np.ascontiguousarray(Bd), x0, hist0, float(integral0),
                 np.ascontiguousarray(r), np.ascontiguousarray(d), np.ascontiguousarray(ff), m, float(frac), gains.kp, gains.ki, gains.kd,
                 gains.Tf, Ts, gains.output_limit, plant.drive == "current", out)
    accel = (plant.torque_gain * out[:, 2] - d) / J
    return out[:, 0] + ref.q[0, k], out[:, 1], accel, out[:, 2], out[:, 3]


def feedforward_demand(plant: MotorPlant, ref: Reference, k: int) -> np.ndarray:
    """Drive command perfect tracking needs: current ``(tau_m + J_rotor q_ddot) / (eta N K_t)`` (and,
    for a voltage drive, ``R i + L di/dt + K_t N q_dot``)."""
    i = (ref.tau_m[:, k] + plant.reflected_inertia_kg_m2 * ref.ddq[:, k]) / plant.torque_gain
    if plant.drive == "current":
        return i
    didt = np.gradient(i, ref.t) if i.size > 1 else 0 * i
    return plant.resistance_ohm * i + plant.inductance_H * didt + plant.torque_constant_Nm_per_A * plant.ratio * ref.dq[:, k]


# --------------------------------------------------------------------------------------------------
# design


@dataclass
class LoopDesign:
    """One motor's designed loop and everything reported about it."""

    motor: str
    plant: MotorPlant
    gains: PIDGains
    shape: dict                        # wc_hz, alpha, beta
    nominal: Margins
    worst: Margins
    samples: list                      # Margins at every sampled inertia
    tracking: dict
    meets_margins: bool
    current_ok: bool
    discrete: DiscretePlant            # at the nominal inertia
    message: str = ""
    sampled: list = None               # DiscretePlant at every sampled inertia (the margins' plants)

    def tracking_response(self, f_hz):
        """``q / q_ref`` at the nominal inertia as the bench runs the loop, feed-forward plus PID:
        ``(1 - eps + C P) / (1 + L)`` with ``L = C P z^-m`` (the delayed measurement) and the
        feed-forward's shortfall ``eps`` (:data:`FEEDFORWARD_SHORTFALL`). Without a delay it is
        ``1 - eps S``: the PID only corrects what the model misses; with one, the PID also pushes the
        joint ahead of the reference by about the delay (it sees the joint late)."""
        w = 2 * np.pi * np.asarray(f_hz, float)
        L = loop_response(self.gains, self.discrete, w)
        return (1.0 - FEEDFORWARD_SHORTFALL + L * np.exp(1j * self.discrete.m * w * self.gains.Ts)) / (1 + L)


def _feasible_margins(gains, dps, w, pm_min, gm_min):
    bws = []
    for dp in dps:
        stable, pm, gm, wc, bw = quick_margins(gains, dp, w)
        if not (stable and pm >= pm_min and gm >= gm_min):
            return None
        bws.append(bw)
    return min(bws)


def _gains_at(wc, alpha, beta, Ts, limit, dnom):
    """The PID of shape ``(alpha, beta)`` with crossover ``wc`` [rad/s]: ``|L(wc)| = 1`` on ``dnom``."""
    g1 = shaped_gains(wc, alpha, beta, 1.0, Ts, limit)
    K = 1.0 / abs(loop_response(g1, dnom, np.array([wc]))[0])
    return shaped_gains(wc, alpha, beta, K, Ts, limit)


def design_loop(plant: MotorPlant, Ts, delay_s, ref: Reference | None = None, k: int = 0,
                pm_min=PHASE_MARGIN_DEG, gm_min=GAIN_MARGIN_DB, alphas=ALPHAS, betas=BETAS, iterations=30,
                max_crossover_hz=None):
    """Widest-bandwidth PID for one motor (see the module docstring) with its crossover at most
    ``max_crossover_hz``; returns :class:`LoopDesign`."""
    Js = plant.inertia_samples()
    dps = [discretize(plant, J, Ts, delay_s) for J in Js]
    dnom = discretize(plant, plant.joint_inertia(), Ts, delay_s)
    w = _grid(Ts)
    limit = plant.output_limit
    ff_peak = float(np.abs(feedforward_demand(plant, ref, k)).max(initial=0.0)) if ref is not None else 0.0
    allowed = max(limit, 1.25 * ff_peak)

    def gains_at(wc, alpha, beta):
        return _gains_at(wc, alpha, beta, Ts, limit, dnom)

    def current_ok(g):
        if ref is None:
            return True
        unsat = simulate_loop(plant, PIDGains(g.kp, g.ki, g.kd, g.Tf, g.Ts, math.inf), ref, k, delay_s)[4]
        return float(np.abs(unsat).max(initial=0.0)) <= allowed

    best = None
    w_lo, w_hi = 2 * np.pi * 0.2, 0.5 * np.pi / Ts
    if max_crossover_hz is not None:
        w_hi = max(min(w_hi, 2 * np.pi * max_crossover_hz), 1.01 * w_lo)
    for alpha in alphas:
        for beta in betas:
            lo, hi = w_lo, w_hi
            if _feasible_margins(gains_at(lo, alpha, beta), dps, w, pm_min, gm_min) is None:
                continue
            for _ in range(iterations):
                mid = math.sqrt(lo * hi)
                ok = _feasible_margins(gains_at(mid, alpha, beta), dps, w, pm_min, gm_min) is not None
                lo, hi = (mid, hi) if ok else (lo, mid)
                if hi / lo < 1.005:
                    break
            wc = lo
            g = gains_at(wc, alpha, beta)
            if not current_ok(g):
                lo, hi = w_lo, wc
                if not current_ok(gains_at(lo, alpha, beta)):
                    wc = lo
                else:
                    for _ in range(iterations):
                        mid = math.sqrt(lo * hi)
                        lo, hi = (mid, hi) if current_ok(gains_at(mid, alpha, beta)) else (lo, mid)
                        if hi / lo < 1.01:
                            break
                    wc = lo
                g = gains_at(wc, alpha, beta)
            bw = _feasible_margins(g, dps, w, pm_min, gm_min)
            score = bw if bw is not None else -1.0
            if best is None or score > best[0]:
                best = (score, g, dict(crossover_design_hz=wc / 2 / np.pi, alpha=alpha, beta=beta))
    if best is None:
        # the least bad shape at the lowest crossover searched, for the message
        worst = []
        for alpha in alphas:
            for beta in betas:
                g = gains_at(w_lo, alpha, beta)
                ms = [quick_margins(g, dp, w) for dp in dps]
                worst.append((all(x[0] for x in ms), min(x[1] for x in ms), min(x[2] for x in ms)))
        st, pm, gm = max(worst, key=lambda x: (x[0], min(x[1] - pm_min, x[2] - gm_min)))
        reached = (f"the best reaches PM {pm:.0f} deg, |GM| {gm:.1f} dB" if st
                   else "none of them is even stable")
        rate = 1 / Ts
        advice = "lower the delay" + (" or raise the loop rate" if rate < LOOP_RATE_RANGE_HZ[1] * (1 - 1e-9) else "")
        raise DesignNotMetError(f"motor {plant.motor}: no PID of the searched family meets PM >= {pm_min:g} deg "
                                f"and |GM| >= {gm_min:g} dB at every configuration with a {delay_s * 1e3:g} ms "
                                f"delay at {rate:g} Hz ({reached}, crossover {w_lo / 2 / np.pi:g} Hz); {advice}")
    _, g, shape = best
    return _finish(plant, g, shape, dps, dnom, ref, k, delay_s, pm_min, gm_min)


def at_crossover(design: LoopDesign, crossover_hz, ref: Reference | None, k: int, delay_s,
                 pm_min=PHASE_MARGIN_DEG, gm_min=GAIN_MARGIN_DB, report=True):
    """``design``'s PID shape moved down to ``crossover_hz`` (never up: its crossover is the widest
    the margins allow). ``report=False``: a quick candidate for a search, ``(gains, meets_margins,
    tracked (q, dq, ddq) or None)``, margins checked on the frequency grid only; else the full
    :class:`LoopDesign` (python-control's margins and step response)."""
    plant, Ts = design.plant, design.gains.Ts
    wc = 2 * np.pi * min(crossover_hz, design.shape["crossover_design_hz"])
    shape = dict(design.shape, crossover_design_hz=wc / 2 / np.pi)
    g = _gains_at(wc, shape["alpha"], shape["beta"], Ts, plant.output_limit, design.discrete)
    if report:
        return _finish(plant, g, shape, design.sampled, design.discrete, ref, k, delay_s, pm_min, gm_min)
    meets = _feasible_margins(g, design.sampled, _grid(Ts), pm_min, gm_min) is not None
    return g, meets, simulate_loop(plant, g, ref, k, delay_s)[:3] if ref is not None else None


def _finish(plant, g, shape, dps, dnom, ref, k, delay_s, pm_min, gm_min) -> LoopDesign:
    """Margins (python-control), step response and tracking of the chosen gains ``g``."""
    limit = plant.output_limit
    ff_peak = float(np.abs(feedforward_demand(plant, ref, k)).max(initial=0.0)) if ref is not None else 0.0
    allowed = max(limit, 1.25 * ff_peak)
    samples = [margins(g, dp) for dp in dps]
    nominal = margins(g, dnom)
    worst = min(samples, key=lambda s: (s.stable, min(s.phase_margin_deg - pm_min,
                                                      abs(s.gain_margin_db) - gm_min)))
    meets = all(s.stable and s.phase_margin_deg >= pm_min - 1e-6 and abs(s.gain_margin_db) >= gm_min - 1e-6
                for s in samples)
    tracking = {}
    cur_ok = True
    msg = ""
    if ref is not None:
        q, dq, ddq, i, unsat = simulate_loop(plant, g, ref, k, delay_s)
        err = q - ref.q[:, k]
        tracking = {"max_error_deg": float(np.degrees(np.abs(err).max(initial=0.0))),
                    "rms_error_deg": float(np.degrees(np.sqrt(np.mean(err ** 2)))) if err.size else 0.0,
                    "max_command": float(np.abs(unsat).max(initial=0.0)), "command_limit": limit,
                    "feedforward_peak": ff_peak, "saturated_fraction": float(np.mean(np.abs(unsat) > limit)),
                    "unit": plant.output_unit}
        cur_ok = tracking["max_command"] <= limit
        if ff_peak > limit:
            msg = (f"the reference needs {ff_peak:.3g} {plant.output_unit} > the drive's {limit:.3g} "
                   f"{plant.output_unit} even with perfect tracking: no gains can follow it; the loop "
                   f"was allowed {allowed:.3g} {plant.output_unit} (1.25 x that demand)")
        tracking["_trajectory"] = (q, dq, ddq)
    return LoopDesign(plant.motor, plant, g, shape, nominal, worst, samples, tracking, meets, cur_ok, dnom, msg,
                      sampled=dps)
