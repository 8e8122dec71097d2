"""Before a bench run: can the declared motors do it, along the bench's own motion and start?

The bench does not start where ``igen simulate`` and ``igen sweep`` do: the simulated hand (and a
user) starts from rest and the scenario motion fades in over :data:`FADE_IN_S` with a smoothstep,
after the wheels were spun up with the gimbals at home. The requirement of a run depends on that
start (issue 9: the prototype at 1000 rpm and 2.0 I_t takes gimbal 2 past its 60 deg range at 0.87 s
along the bench's motion, while along the analysed motion it peaks at 52.6 deg). So the pre-check
runs the sweep's requirement machinery (:func:`igen_cli.sim.sweep.run_point`: eq. 8 integrated,
peak torque, speed and travel margins of every declared motor) along :class:`FadedMotion`, the
motion the bench's hand follows.

A margin < 1 means the motors cannot render the inertia along that motion: ``igen run`` warns,
naming the motor and its margin, and refuses unless ``--force`` (exit :data:`REFUSED_CODE`).

The gyro is checked the same way (:func:`gyro_range_check`): its full scale (``bench.imu.
gyro_range_deg_s``) against the frame's peak rate per axis along that motion. A gyro that clips
feeds the estimator a wrong Omega exactly where the torque is largest (a 120-s hand motion, peak
4.9 rad/s, on the flywheel concept at 0 rpm x0.5: the 250 deg/s gyro read 4.37 rad/s while the
frame turned at 4.66, and that 2-s window rendered 34.6 % full band against the true torque; at
500 deg/s the same run rendered 3.6 %, worst window 4.4 %). Its margin refuses a run like a motor's.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import IgenError

FADE_IN_S = 0.3
"""The bench's hand fades the scenario motion in over this time (the one copy: the simulated
bench imports it)."""
REFUSED_CODE = 22
"""Exit code of ``igen run`` refusing a run its motors cannot do (without ``--force``)."""
MOTORS_SHORT = "motors-short"
"""Status of a run forced past a failed pre-check whose rendering otherwise held (:func:`judge_forced`)."""
MOTORS_SHORT_CODE = 23
"""Exit code of :data:`MOTORS_SHORT`."""


class MotorsInsufficient(IgenError):
    """The declared motors cannot do the run (a margin < 1 along the bench's motion)."""

    code = REFUSED_CODE

    def __init__(self, message, shortfalls=()):
        self.shortfalls = list(shortfalls)
        super().__init__(message)


def fade_in(t, fade_s):
    """The smoothstep (:func:`igen_cli.sim.motion.smoothstep`) of ``u = t / fade_s`` clipped to
    [0, 1], and ``ds/dt``."""
    from .motion import smoothstep
    u = np.clip(np.asarray(t, float) / fade_s, 0.0, 1.0) if fade_s > 0 else np.ones_like(t, float)
    s, ds, _ = smoothstep(u)
    return s, np.where(u < 1, ds / max(fade_s, 1e-12), 0.0)


class FadedMotion:
    """``motion`` faded in from rest: ``s(t) Omega(t)`` with the smoothstep ``s = u^2 (3 - 2u)``,
    ``u = t / fade_s`` clipped to [0, 1]; its derivative ``s' Omega + s Omega_dot`` is exact."""

    def __init__(self, motion, fade_s=FADE_IN_S):
        self.motion, self.fade_s = motion, float(fade_s)

    def __getattr__(self, name):           # duration, source, ... of the motion it fades in
        if name in ("motion", "fade_s"):
            raise AttributeError(name)
        return getattr(self.motion, name)

    def __call__(self, t):
        w, dw = self.motion(t)
        w, dw = np.asarray(w, float), np.asarray(dw, float)
        s, ds = fade_in(t, self.fade_s)
        s, ds = np.asarray(s)[..., None], np.asarray(ds)[..., None]
        return s * w, ds * w + s * dw

    def describe(self):
        return {"type": "faded-in", "fade_in_s": self.fade_s, "motion": self.motion.describe()}


def bench_scenario(scenario):
    """``scenario`` as the bench runs it: the motion faded in from rest (:class:`FadedMotion`)."""
    return scenario.with_(motion=FadedMotion(scenario.motion))


PERIODIC_CHECK_S = 20.0
"""A sine motion (eq. 9, sums of sines) is checked over at most its first 20 s (8 periods of eq. 9):
its requirement repeats. A motion log is checked over the whole run."""


def requirement(device, scenario):
    """The sweep's :class:`~igen_cli.sim.sweep.PointResult` for ``scenario`` along the bench's motion,
    with the washout the bench applies (the device's ``tuning:`` section, as the bench controller
    reads it): without it a tuned device's gimbal travel would be predicted unwashed."""
    from ..config.tuning import validate_tuning
    from ..control.washout import Washout
    from .motion import AxisSine, SineSum
    from .sweep import run_point
    sc = bench_scenario(scenario)
    if isinstance(scenario.motion, (AxisSine, SineSum)) and sc.duration_s > PERIODIC_CHECK_S:
        sc = sc.with_(duration_s=PERIODIC_CHECK_S)
    tuning = validate_tuning(device)
    washout = Washout.from_entries(tuning["motors"], device.tree) if tuning else None
    if washout is not None and washout.active:      # wheels held at the run's speed, as the bench does
        washout = washout.at_wheel_speeds(sc.initial_state(device.tree)[1])
    return run_point(device, sc, washout=washout if washout is not None and washout.active else None)


REFUSING = ("peak_torque_margin", "speed_margin", "range_margin")
"""The margins a run is refused on (the continuous-torque margin is thermal: reported, not refused)."""


def shortfalls(point) -> list:
    """``[{motor, margin_kind, margin}]`` of every :data:`REFUSING` margin < 1 of a :class:`PointResult`."""
    out = []
    for m, vals in point.motors.items():
        for k in REFUSING:
            v = vals.get(k)
            if v is not None and math.isfinite(v) and v < 1.0:
                out.append({"motor": m, "margin_kind": k, "margin": float(v)})
    return sorted(out, key=lambda e: e["margin"])


GYRO = "bench.imu"
"""The name a gyro shortfall goes by where a motor's name would be: its section in the device file
(a motor named so would be confused with it)."""


GYRO_CHECK_RATE_HZ = 1000.0
"""A motion log is sampled at this rate for its peak rate (logs are low-passed at <= 15 Hz: the
peak is then read within 0.1 %); a sum of sines at 50 samples a period of its fastest term (0.2 %)."""
GYRO_OVERSHOOT = 1.05
"""The frame's rate may pass the prescribed peak: the hand is compliant and the device pushes back.
On a 120-s hand motion the simulated frame peaked 2.1 % above the prescription (4.92 / 4.82 rad/s)."""


def _frame_rate_peaks(scenario, R):
    """Peak ``|R Omega|`` per axis along the bench's motion (faded in), rad/s: eq. (9) exactly
    (``2 pi f A |R u|``, the fade only scales it down), other motions sampled."""
    from .motion import AxisSine, SineSum
    m = scenario.motion
    if isinstance(m, AxisSine):
        u = np.asarray(m.axis, float) / np.linalg.norm(m.axis)
        return 2 * math.pi * m.frequency_hz * abs(m.amplitude_rad) * np.abs(R @ u)
    sc = bench_scenario(scenario)
    rate = GYRO_CHECK_RATE_HZ
    if isinstance(m, SineSum):
        rate = max(rate, 50.0 * max(t.frequency_hz for t in m.terms))
    n = min(max(2, int(math.ceil(sc.duration_s * rate)) + 1), 20_000_000)
    peak = np.zeros(3)
    for t in np.array_split(np.linspace(0.0, sc.duration_s, n), max(1, n // 100_000)):
        peak = np.maximum(peak, np.abs(np.asarray(sc.motion(t)[0], float) @ R.T).max(axis=0))
    return peak


def gyro_range_check(device, scenario, config=None) -> dict:
    """The gyro's full scale against the frame's peak rate along the bench's motion (the scenario's,
    faded in: :func:`bench_scenario`): ``{"range_deg_s", "peak_deg_s" (per axis), "need_deg_s",
    "margin", "shortfalls"}``, the margin ``range / need`` of the worst axis. ``config`` is the
    run's bench configuration (:func:`igen_cli.config.bench.bench_config`; the device's own by
    default).

    The counts clip, not the bias-corrected Omega, so the need is the peak in the sensor's axes
    (``R_imu Omega``, with the configured misalignment), times :data:`GYRO_OVERSHOOT`, plus the
    zero-rate offset (3 sigma of the simulated gyro's 1 deg/s) and the noise (4 sigma a sample,
    0.11 deg/s at 1 kHz). What still clips is counted after the run (``limits.gyro_clipped``)."""
    from ..config.bench import bench_config
    from ..control.sensors import GYRO_BIAS_SIGMA_DEG_S, GYRO_RANGES_DPS, gyro_sigma_deg_s
    from .imperfections import Imperfections
    config = config or bench_config(device)
    imu = config["imu"]
    rng = float(imu["gyro_range_deg_s"])
    R = Imperfections.from_config(config, device.tree.motors).R_imu
    peak_dps = np.degrees(_frame_rate_peaks(scenario, R))
    allowance = 3 * GYRO_BIAS_SIGMA_DEG_S + 4 * gyro_sigma_deg_s(imu["sample_rate_hz"])
    need = np.where(peak_dps > 0, GYRO_OVERSHOOT * peak_dps + allowance, 0.0)
    margins = np.divide(rng, need, out=np.full(3, np.inf), where=need > 0)
    short = []
    k = int(np.argmin(margins))
    if margins[k] < 1.0:
        fits = [r for r in GYRO_RANGES_DPS if r >= need.max()]
        fix = (f"set bench.imu.gyro_range_deg_s: {fits[0]}" if fits else
               f"beyond the MPU6050's largest full scale, {GYRO_RANGES_DPS[-1]} deg/s")
        short.append({"motor": GYRO, "margin_kind": "gyro_range_margin", "margin": float(margins[k]),
                      "detail": f"axis {'xyz'[k]} peaks at {peak_dps[k]:.0f} deg/s, {need[k]:.0f} with the frame's "
                                f"overshoot, bias and noise; its full scale is {rng:g} deg/s: {fix}"})
    return {"range_deg_s": rng, "peak_deg_s": [float(v) for v in peak_dps], "need_deg_s": [float(v) for v in need],
            "margin": float(margins[k]), "shortfalls": short}


def _describe(s) -> str:
    return f"{s['motor']} {s['margin_kind']} {s['margin']:.2f}" + (f" ({s['detail']})" if s.get("detail") else "")


def precheck(device, scenario, config=None, motors=True) -> dict:
    """The pre-run check: ``{"checked", "ok", "shortfalls", "status", "message", "motors", "gyro"}``.
    ``checked`` is False when the device declares no motors and the gyro's range covers the motion
    (nothing to compare with). A run that does not complete in the simulation (singular, solver
    failure) is reported by its status, and is not ``ok`` either: the rendering law itself fails
    along that motion. ``config``: the run's bench configuration, for the gyro's full scale
    (:func:`gyro_range_check`). ``motors=False`` checks the gyro alone (a run that renders
    nothing, ``--experiment video``: its gyro still reads the hand's motion); ``status`` is then
    None, as it is without motors (eq. 8 was not integrated)."""
    gyro = gyro_range_check(device, scenario, config)
    if not (motors and device.actuators):      # the gyro alone: eq. 8 not integrated, no status
        short = gyro["shortfalls"]
        msg = ("; ".join(_describe(s) for s in short) if short else
               "no motors: section, nothing to check" if motors else
               "the gyro's full scale covers the motion (no rendering: no motor to check)")
        return {"checked": bool(short) or not motors, "ok": not short, "shortfalls": short, "status": None,
                "gyro": gyro, "motors": {}, "message": msg}
    res = requirement(device, scenario)
    short = sorted(shortfalls(res) + gyro["shortfalls"], key=lambda e: e["margin"])
    ok = res.status == "ok" and not short
    if res.status != "ok":
        msg = (f"the rendering law does not complete along the bench's motion ({res.status}: {res.message})"
               + ("; before that: " if short else ""))
    else:
        msg = ""
    if short:
        msg += "; ".join(_describe(s) for s in short)
    elif ok:
        msg = "every margin >= 1 along the bench's motion"
    margins = {m: {k: v.get(k) for k in ("speed_margin", "peak_torque_margin", "continuous_torque_margin",
                                           "range_margin") if k in v} for m, v in res.motors.items()}
    return {"checked": True, "ok": ok, "shortfalls": short, "status": res.status, "message": msg,
            "motors": margins, "gyro": gyro}


def judge_forced(summary, check) -> dict:
    """``summary`` with the pre-check ``check`` (:func:`precheck`) folded into its verdict.

    A run the declared motors cannot do along its motion (a margin < 1, or eq. 8 not completing
    along it: :func:`precheck`) is never ``ok``, even where its rendering
    stayed inside the tolerance: the motors' peaks were clipped (``limits.saturated_ticks_fraction``)
    or the range was crossed only at instants this seed's noise and this run's length did not
    reach, and another seed, a longer run or the real hand may (the phone log on the flywheels at
    0 rpm x0.5: wheel_y's peak-torque margin 0.92, 0.34 % of ticks saturated, 2.3 / 6.4 % rendered:
    ``ok`` before this). Such a run ends :data:`MOTORS_SHORT` (exit :data:`MOTORS_SHORT_CODE`), its
    figures unchanged; a run whose rendering failed keeps its own status."""
    if check is None:
        return summary
    summary["precheck"] = {**check, "forced": not check["ok"]}
    if check["ok"] or summary.get("status") != "ok":
        return summary
    summary.update(status=MOTORS_SHORT, exit_code=MOTORS_SHORT_CODE,
                   message=("rendered within its tolerance, but forced past a failed pre-check along the bench's "
                            f"motion ({check['message']}): not ok"))
    return summary


# --------------------------------------------------------------------------------------------------
# band need (igen simulate --washout auto, when the design fails): what the motion's band alone asks

BAND_WINDOW_S = 2.0
"""The stretches the band's need is measured over (the verdict's own ``window_s``, so a stretch
the motors cannot render is one the worst-window check judges)."""
BAND_LEAD_S = 1.0
"""Each stretch is rendered from rest at home, its band content faded in over this lead-in (the
smoothstep of :class:`FadedMotion`): a start mid-motion excites the wheels' gyroscopic (nutation)
modes, which a device rendering continuously is not riding (DGG, 2 s stretches started at the
momentum-matched rate: gimbal 1 rang to 90 rpm in 20 ms, 25 rpm along the whole run)."""


def tolerated_low_edge(device, scenario, tolerance=0.1, rate_hz=200.0, band_hz=None, steps=40):
    """The highest lower band edge ``f_lo`` (Hz) such that leaving the motion's ``[0.5, f_lo]`` content
    to the locked device (the motors not moving for it) costs at most ``tolerance`` of the band's
    torque: ``rms((I_a - M11) BP_[0.5, f_lo](Omega_dot)) <= tolerance rms(I_a BP_[0.5, 5](Omega_dot))``
    (``M11`` at the initial angles; eq. 7's ``Omega x I_a Omega`` left out of this accounting).

    Why the low end: a motor's travel weighs a frequency's content by ``1/f``, the torque error by
    ``f``, so of all the ways to spend the tolerance the low end of the band buys the most travel (a
    uniform 0.9 x I_a scale-down, tried first, spends it where travel is cheap). Only this split uses
    the linear torque share; the need itself is the full model's (:func:`band_capacity`)."""
    from ..model import dynamics
    from .simulate import output_grid
    from .verdict import WASHOUT_BAND_HZ, band_content
    lo, hi = band_hz or WASHOUT_BAND_HZ
    t = output_grid(scenario.duration_s, rate_hz)
    dw = np.asarray(scenario.motion(t)[1], float)
    M11 = dynamics.mass_matrix(device.tree, scenario.initial_state(device.tree)[0])[:3, :3]
    Ia = np.asarray(scenario.inertia(device), float)
    band = band_content(dw, rate_hz, (lo, hi))
    if band is None:
        return lo
    ref = float(np.sqrt(np.mean(np.square(band @ Ia.T))))
    share = Ia - M11
    best = lo
    for f in np.geomspace(lo, hi, steps)[1:]:
        cut = band_content(dw, rate_hz, (lo, float(f)))
        if cut is None or float(np.sqrt(np.mean(np.square(cut @ share.T)))) > tolerance * ref:
            break
        best = float(f)
    return best


def band_capacity(device, scenario, tolerance=None, window_s=BAND_WINDOW_S, low_hz=None,
                  rate_hz=200.0, rtol=1e-4, atol=1e-6, simulate_fn=None, progress=None) -> dict:
    """What the motors need to render ``I_a`` along the motion's in-band content alone, by the full
    nonlinear law (eq. 8 exactly, the wheels' gyroscopic coupling included; no robust inverse: a
    stretch that reaches a singular configuration stops there and is reported as such), with NO
    washout: what the washout must leave to them.

    The content is ``[f_lo, 5] Hz`` (the verdict's zero-phase filter,
    :func:`igen_cli.sim.verdict.band_content`), ``f_lo`` = ``low_hz`` or
    :func:`tolerated_low_edge`: the in-band tolerance (``tolerance['in_band_error']``, 10 %) spent on
    the band's low end, where it buys the most travel. A need beyond a gimbal's range or a motor's
    speed there is a **capacity** verdict: no washout renders the motion within tolerance (a
    prediction from the full model, checked against the design on 12 synthetic motions, docs/real-
    motions.md; what it cannot say: a need inside every limit does not promise that a washout
    renders within tolerance, the washout's own cost and the motion below the band count too).
    A torque beyond a motor's catalogue peak is reported too (the simulation's motors are ideal:
    it does not change the run's status).

    Why stretches: eq. 8 from a given start has exactly one motor trajectory that renders a torque
    (``M12`` has full row rank; the prototype's only redundancy, the coaxial halves'
    counter-rotation, moves no gimbal), but along minutes of motion the exact law also drifts
    (nonlinear rectification): drift is what a washout removes at no in-band cost, so it is not
    capacity. Each :data:`BAND_WINDOW_S` stretch (half overlapping) is rendered from rest at home,
    its content faded in over the :data:`BAND_LEAD_S` before it; the need is the worst stretch's
    peak gimbal travel, joint speed and torque, and its closest approach to a singular ``M12``. A
    stretch where the exact law reaches a singular configuration is counted (a shortfall of kind
    ``singular``, ``need`` = how many stretches of ``limit``), not measured: its rates run away
    into the stop.

    Returns ``{"band_hz", "window_s", "windows", "shortfalls": [{motor, kind, need, limit, unit,
    t_s}] (kind travel, speed, torque, or singular with motor None), "motors": {m: {travel_deg, range_deg, speed_rpm, speed_limit_rpm, torque_Nm,
    torque_limit_Nm}}, "min_measure", "min_measure_t_s", "compute_s"}``."""
    import dataclasses
    import time

    from ..control.washout_design import limits
    from .motion import SampledMotion
    from .verdict import WASHOUT_BAND_HZ, band_content
    if simulate_fn is None:
        from .simulate import simulate as simulate_fn
    start = time.perf_counter()
    tol = (tolerance or {}).get("in_band_error", 0.1)
    f_lo = tolerated_low_edge(device, scenario, tol, rate_hz) if low_hz is None else float(low_hz)
    band = (f_lo, WASHOUT_BAND_HZ[1])
    tree = device.tree
    lim = limits(device)
    from .simulate import output_grid
    t = output_grid(scenario.duration_s, rate_hz)
    wb = band_content(np.asarray(scenario.motion(t)[0], float), rate_hz, band)
    if wb is None:
        wb = np.zeros((t.size, 3))
    n_win = max(1, int(round(window_s * rate_hz)))
    starts = list(range(0, max(t.size - n_win, 0) + 1, n_win))
    base = dataclasses.replace(scenario.with_(rate_hz=rate_hz, rtol=rtol, atol=atol), initial_rates_rad_s={})
    q0, _ = base.initial_state(tree)
    motors = tree.motors
    worst = {m: {"travel": (0.0, 0.0), "speed": (0.0, 0.0), "torque": (0.0, 0.0)} for m in motors}
    mu_min, mu_t, stopped = math.inf, 0.0, []
    n_lead = max(1, int(round(BAND_LEAD_S * rate_hz)))
    fade = np.concatenate([fade_in(np.arange(n_lead), n_lead)[0], np.ones(t.size)])   # from rest, as FadedMotion
    for i, s in enumerate(starts):
        seg = slice(max(0, s - n_lead), min(s + n_win + 1, t.size))
        tw = t[seg] - t[seg.start]
        if tw.size < 8:
            continue
        motion = SampledMotion(tw, wb[seg] * fade[:tw.size, None], source="band")
        r = simulate_fn(device, base.with_(motion=motion, duration_s=float(tw[-1])), reference_samples=0)
        if progress:
            progress(i + 1, len(starts))
        j = int(np.argmin(r.measure))
        if r.measure[j] < mu_min:
            mu_min, mu_t = float(r.measure[j]), float(t[seg.start] + r.t[j])
        if not r.success:               # the exact law cannot go on (no steering): singular
            mu_min, mu_t = 0.0, float(t[seg.start] + r.t[-1])
            stopped.append((r.status, float(t[seg.start] + r.t[-1])))
            continue                    # its rates run away into the stop: not a need
        for k, m in enumerate(motors):
            for kind, x in (("travel", np.abs(r.q[:, k] - q0[k])), ("speed", np.abs(r.dq[:, k])),
                            ("torque", np.abs(r.tau_m[:, k]))):
                j = int(np.argmax(x))
                if x[j] > worst[m][kind][0]:
                    worst[m][kind] = (float(x[j]), float(t[seg.start] + r.t[j]))
    out_m, short = {}, []
    for m in motors:
        rng, vmax = lim[m]
        act = device.actuators.get(m)
        tmax = act.peak_torque_Nm if act is not None else None
        w = worst[m]
        entry = {"speed_rpm": w["speed"][0] * 30 / math.pi, "speed_limit_rpm": vmax * 30 / math.pi,
                 "torque_Nm": w["torque"][0], "torque_limit_Nm": tmax}
        checks = [("speed", w["speed"], vmax, 30 / math.pi, "rpm"), ("torque", w["torque"], tmax, 1.0, "N m")]
        if m not in tree.wheels:
            entry.update(travel_deg=math.degrees(w["travel"][0]), range_deg=None if rng is None else math.degrees(rng))
            checks.insert(0, ("travel", w["travel"], rng, 180 / math.pi, "deg"))
        out_m[m] = entry
        for kind, (need, at), limit, unit_scale, unit in checks:
            if limit is not None and need > limit:
                short.append({"motor": m, "kind": kind, "need": need * unit_scale, "limit": limit * unit_scale,
                              "unit": unit, "t_s": at})
    if stopped:
        short.insert(0, {"motor": None, "kind": "singular" if stopped[0][0] == "singular" else stopped[0][0],
                         "need": len(stopped), "limit": len(starts), "unit": "stretches", "t_s": stopped[0][1]})
    return {"band_hz": [float(band[0]), float(band[1])], "window_s": float(window_s), "windows": len(starts),
            "shortfalls": short, "motors": out_m, "min_measure": mu_min, "min_measure_t_s": mu_t,
            "compute_s": time.perf_counter() - start}


def limiting(capacity) -> list:
    """The shortfalls of :func:`band_capacity` that make a washout's run infeasible (gimbal travel
    and joint speed: the limits ``--washout auto`` keeps; torque is reported, not judged)."""
    return [s for s in capacity["shortfalls"] if s["kind"] != "torque"]


def describe_shortfall(s, band_hz) -> str:
    """One line: ``gimbal2 needs 84 deg of travel in the 0.62-5 Hz band (at t = 12.0 s); range 60 deg``."""
    if s["motor"] is None:
        what = "reaches a singular configuration" if s["kind"] == "singular" else f"stops ({s['kind']})"
        return (f"the exact law {what} in {s['need']} of the {s['limit']} stretches of the "
                f"{band_hz[0]:.2g}-{band_hz[1]:g} Hz band (first at t = {s['t_s']:.1f} s; the peaks are those "
                f"of the others)")
    what = {"travel": ("of travel", "range"), "speed": ("of speed", "limit"),
            "torque": ("of torque", "peak torque")}[s["kind"]]
    fmt = (lambda v: f"{v:.3g}") if s["unit"] == "N m" else (lambda v: f"{v:.0f}")
    return (f"{s['motor']} needs {fmt(s['need'])} {s['unit']} {what[0]} in the {band_hz[0]:.2g}-{band_hz[1]:g} Hz "
            f"band (at t = {s['t_s']:.1f} s); {what[1]} {fmt(s['limit'])} {s['unit']}")
