"""The rendering verdict: does the torque the hand feels stay within a declared tolerance of eq. 7?

A run (bench or simulation) renders the inertia ``I_a`` when the torque between the hand and the
frame equals eq. (7) *for the motion the frame actually made*: ``tau_7 = I_a Omega_dot + Omega x
(I_a Omega)`` (:func:`igen_cli.model.rendering.desired_torque`, the one copy of eq. 7). The verdict
compares a rendered torque with that reference (:func:`judge`) and says ``ok`` only when

* **in band**: ``rms(LP(e)) / rms(LP(tau_7)) <= in_band_error`` with ``LP`` a zero-phase 4th-order
  Butterworth low-pass at ``in_band_hz`` (5 Hz: the motions a hand makes and feels as inertia; the
  paper's eq. 9 is at 0.4 Hz, so there is no lower band edge), ``e = tau_rendered - tau_7``;
* **full band**: ``rms(e) / rms(tau_7) <= full_band_error`` (everything, vibration included);
* **in every window**: the same two ratios over every ``window_s`` window (sliding by a quarter
  window), each window's error rms divided by the *whole run's* reference rms, so a run that renders
  well for 50 s and badly for 10 s is not ``ok`` (a window's own reference rms would flatter a window
  where the hand is nearly still).

The reference rms is floored at ``min_prescribed_Nm`` (1 mN m), so a nearly-still hand or ``I_a = 0``
is judged on an absolute error instead of an undefined ratio.

Why these defaults (10 % in band, 25 % full band): the just-noticeable difference of a hand-held
object's moment of inertia is ~10-20 % (Weber fractions for inertia and mass discrimination), so an
in-band error under 10 % is below what the user can tell apart from the prescribed inertia. The full
band adds the vibration and the transients the hand feels as texture rather than as inertia; 25 %
leaves room for the sensors' noise and the closed loop's residual ringing, no more (the issue's
control target is 20 %).

Also reported, not judged: the rms of the error above ``VIBRATION_HZ`` (10 Hz: what the hand feels as
vibration), in N m and relative to the reference.
"""

from __future__ import annotations

import functools

import numpy as np

from ..config.bench import VERDICT_SCHEMA  # noqa: F401 (re-exported: the bench: section's verdict keys)

VIBRATION_HZ = 10.0
MEASURED_MOTION_CUTOFF_HZ = 30.0
"""Zero-phase low-pass of the gyro before eq. 7 is evaluated on the measured motion (the hand's
motions are below 10 Hz; the derivative of unfiltered gyro noise would dominate the reference)."""



def default_tolerance() -> dict:
    """The tolerance with every default (fractions, not percent): see :func:`tolerance_from`."""
    return tolerance_from(VERDICT_SCHEMA.validate({}, ("verdict",)))


def tolerance_from(section: dict, in_band_pct=None, full_band_pct=None) -> dict:
    """A validated ``verdict:`` section (percent) as the tolerance :func:`judge` takes (fractions),
    with the ``--tolerance`` percentages overriding it."""
    return {"in_band_error": (section["in_band_error_pct"] if in_band_pct is None else in_band_pct) / 100.0,
            "full_band_error": (section["full_band_error_pct"] if full_band_pct is None else full_band_pct) / 100.0,
            "in_band_hz": float(section["in_band_hz"]), "window_s": float(section["window_s"]),
            "min_prescribed_Nm": float(section["min_prescribed_Nm"])}


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x)))) if np.size(x) else 0.0


def _padlen(n, rate_hz, cutoff_hz):
    """Samples of edge padding for a zero-phase filter at ``cutoff_hz``: three of its time scales
    (``3 / cutoff_hz`` seconds), not scipy's default of a few *samples*, so that its edge transient,
    and with it the verdict, does not depend on the sampling rate (with the default, a washout run's
    0.5-5 Hz band judged the same run 8.4 % at 1 kHz and 5.9 % at 200 Hz; now 6.4 % at both)."""
    return int(min(n - 1, round(3.0 * rate_hz / cutoff_hz)))


@functools.lru_cache(maxsize=64)
def _sos_design(cutoff_hz, kind, rate_hz):
    from scipy.signal import butter
    return butter(4, cutoff_hz, btype=kind, fs=rate_hz, output="sos")


def _sos(cutoff_hz, kind, rate_hz):
    """The 4th-order Butterworth's second-order sections (a low- or high-pass: a band is the two
    in cascade, :func:`band_content`), designed once per (cutoff, kind, rate): scipy's design costs ~1.4 ms, and ``--washout
    auto`` judges every trial with five filters at the same rate (0.1 s of its 0.3 s on a 10 s log).
    A copy of the cached design (scipy's filter needs a writable array)."""
    return _sos_design(cutoff_hz, kind, rate_hz).copy()


def _filter(x, rate_hz, cutoff_hz, kind="low", timed_pad=False):
    """Zero-phase 4th-order Butterworth along axis 0 (None when too short to filter); ``timed_pad``:
    pad by :func:`_padlen` (a washout run's band; the bench's verdict keeps scipy's default)."""
    from scipy.signal import sosfiltfilt
    if x.shape[0] < 30 or not 0 < cutoff_hz < rate_hz / 2:
        return None
    pad = {"padlen": _padlen(x.shape[0], rate_hz, cutoff_hz)} if timed_pad else {}
    return sosfiltfilt(_sos(float(cutoff_hz), kind, float(rate_hz)), x, axis=0, **pad)


def band_content(x, rate_hz, band_hz):
    """``x`` (along axis 0) kept over ``band_hz = (low, high)``: the zero-phase 4th-order Butterworth
    low-pass at ``high`` then high-pass at ``low``, each padded by three of its time scales (what a
    washout's run is judged on; None when too short to filter). Also the motion's band content that
    :func:`igen_cli.sim.precheck.band_capacity` renders."""
    lp = _filter(np.asarray(x, float), rate_hz, band_hz[1], timed_pad=True)
    return None if lp is None else _filter(lp, rate_hz, band_hz[0], "high", timed_pad=True)


def eq7_along(inertia_a, t, omega_B, cutoff_hz=None, delay_s=0.0):
    """Eq. (7) along a sampled motion ``omega_B (N, 3)`` at times ``t (N,)``: ``Omega_dot`` by
    central differences (:func:`numpy.gradient`). ``cutoff_hz``: zero-phase low-pass the rates
    first (a measured, noisy motion). ``delay_s``: the samples lag the motion by this much (sensor
    filter and line), so the motion at ``t`` is the sample at ``t + delay_s`` (interpolated)."""
    from ..model.rendering import desired_torque
    t = np.asarray(t, float)
    om = np.asarray(omega_B, float)
    if t.size < 3:
        return np.zeros((t.size, 3))
    rate = (t.size - 1) / max(t[-1] - t[0], 1e-12)
    if cutoff_hz is not None:
        lp = _filter(om, rate, cutoff_hz)
        om = om if lp is None else lp
    if delay_s:
        om = np.column_stack([np.interp(t + delay_s, t, om[:, a]) for a in range(3)])
    dom = np.gradient(om, t, axis=0)
    return desired_torque(inertia_a, om, dom)


def judge(t, rendered, prescribed, tolerance=None, vibration=True) -> dict:
    """The verdict on ``rendered (N, 3)`` against ``prescribed (N, 3)`` (eq. 7), sampled at ``t``.

    Returns a dict: ``ok``, the four judged ratios (``in_band_error``, ``full_band_error``,
    ``worst_window_in_band_error``, ``worst_window_full_band_error`` with ``worst_window_t_s``), the
    tolerance, ``vibration_rms_Nm`` / ``vibration_relative`` (error above 10 Hz; not computed, and
    None, with ``vibration=False``: a washout design's trials, judged on the four ratios alone),
    ``rms_error_Nm``, ``rms_prescribed_Nm``, and ``failed`` (which checks failed). The band content
    of ``prescribed`` is kept for the next call with the same one (:func:`_prescribed_band`)."""
    tol = default_tolerance() if tolerance is None else tolerance
    t = np.asarray(t, float)
    r, p = np.asarray(rendered, float), np.asarray(prescribed, float)
    e = r - p
    out = {"tolerance": {k: tol[k] for k in ("in_band_error", "full_band_error", "in_band_hz", "window_s",
                                             "in_band_low_hz") if k in tol},
           "samples": int(t.size)}
    if t.size < 2:
        out.update(ok=False, failed=["no samples to judge"])
        return out
    rate = (t.size - 1) / max(t[-1] - t[0], 1e-12)
    floor = tol["min_prescribed_Nm"]
    ref = max(_rms(p), floor)
    low = tol.get("in_band_low_hz")
    if low:     # a washout's run: judged over [low, in_band_hz] (it removes what is below, by design)
        lp_e = band_content(e, rate, (low, tol["in_band_hz"]))
    else:
        lp_e = _filter(e, rate, tol["in_band_hz"])
    lp_p = _prescribed_band(p, rate, low, tol["in_band_hz"])
    if lp_e is None:        # too short to separate the band: judge everything as in band
        lp_e, lp_p = e, p
    ref_band = max(_rms(lp_p), floor)
    vib = None
    if vibration:
        hp = _filter(e, rate, VIBRATION_HZ, "high")
        vib = _rms(hp) if hp is not None else 0.0
    out.update(rms_error_Nm=_rms(e), rms_prescribed_Nm=_rms(p), in_band_error=_rms(lp_e) / ref_band,
               full_band_error=_rms(e) / ref, vibration_rms_Nm=vib, vibration_relative=None if vib is None else vib / ref)
    w = max(2, int(round(tol["window_s"] * rate)))
    step = max(1, w // 4)
    worst_in, worst_full, worst_t = out["in_band_error"], out["full_band_error"], float(t[0])
    if t.size > w:
        s_in, s_full = np.cumsum(np.sum(lp_e ** 2, axis=1)), np.cumsum(np.sum(e ** 2, axis=1))
        s_in, s_full = np.concatenate([[0.0], s_in]), np.concatenate([[0.0], s_full])
        starts = np.arange(0, t.size - w + 1, step)
        win_in = np.sqrt((s_in[starts + w] - s_in[starts]) / (3 * w)) / ref_band
        win_full = np.sqrt((s_full[starts + w] - s_full[starts]) / (3 * w)) / ref
        k = int(np.argmax(np.maximum(win_in / tol["in_band_error"], win_full / tol["full_band_error"])))
        worst_in, worst_full, worst_t = float(win_in.max()), float(win_full.max()), float(t[starts[k]])
    out.update(worst_window_in_band_error=worst_in, worst_window_full_band_error=worst_full,
               worst_window_t_s=worst_t)
    failed = []
    for name, value, limit in (("in_band_error", out["in_band_error"], tol["in_band_error"]),
                               ("full_band_error", out["full_band_error"], tol["full_band_error"]),
                               ("worst_window_in_band_error", worst_in, tol["in_band_error"]),
                               ("worst_window_full_band_error", worst_full, tol["full_band_error"])):
        if not value <= limit:
            failed.append(f"{name} {_above(value, limit)} > {limit * 100:g}%")
    out["ok"] = not failed
    out["failed"] = failed
    return out


_BAND_MEMO = {}


def _prescribed_band(p, rate, low, high):
    """``p``'s in-band content as :func:`judge` filters it, kept for one ``p`` (by its bytes): a
    washout design judges a dozen trials against the same eq. 7 on the same grid (two of a trial's
    five zero-phase filters)."""
    key = (p.tobytes(), p.shape, float(rate), low, high)       # exact: equal bytes, not a hash alone
    if key not in _BAND_MEMO:
        _BAND_MEMO.clear()
        _BAND_MEMO[key] = band_content(p, rate, (low, high)) if low else _filter(p, rate, high)
    return _BAND_MEMO[key]


WASHOUT_BAND_HZ = (0.5, 5.0)
"""The band a washout protects (issue 10): it removes, by design, what lies below its cutoffs."""


def worst_ratio(v) -> float:
    """A verdict's (:func:`judge`) worst ratio of its four figures to their tolerances (<= 1: ok):
    in band and full band, whole run and worst window."""
    ti, tf = v["tolerance"]["in_band_error"], v["tolerance"]["full_band_error"]
    return max(v["in_band_error"] / ti, v["worst_window_in_band_error"] / ti,
               v["full_band_error"] / tf, v["worst_window_full_band_error"] / tf)


def _above(value, limit) -> str:
    """``value`` as a percentage with the digits that show it above ``limit`` (10.04 %, not "10.0 % >
    10 %": a failure must read as one)."""
    for digits in (1, 2, 3, 4):
        said = f"{value:.{digits}%}"
        if float(said[:-1]) / 100.0 > limit:
            return said
    return f"{value:.6%}"


def band_error(t, rendered, prescribed, band_hz=WASHOUT_BAND_HZ, floor_Nm=1e-3):
    """``rms(BP(e)) / rms(BP(tau_7))`` with ``BP`` :func:`band_content` over ``band_hz`` (the verdict's
    own band filter: a washout run's ``in_band_error`` over 0.5-5 Hz is this figure): the rendering
    error where the hand feels inertia and a washout does not reach (NaN when the run is too short
    to filter)."""
    t = np.asarray(t, float)
    if t.size < 30:
        return float("nan")
    rate = (t.size - 1) / max(t[-1] - t[0], 1e-12)
    band = (float(band_hz[0]), float(min(band_hz[1], 0.45 * rate)))
    p = np.asarray(prescribed, float)
    e = band_content(np.asarray(rendered, float) - p, rate, band)
    if e is None:
        return float("nan")
    return _rms(e) / max(_rms(band_content(p, rate, band)), floor_Nm)


RENDERING_ERROR_CODE = 21
"""Exit code of a run (``igen run``, ``igen simulate``) that completed outside its tolerance."""


def device_tolerance(device, in_band_pct=None, full_band_pct=None) -> dict:
    """The tolerance of ``device``'s ``bench.verdict:`` section (validated, errors located in the
    file; defaults without one), with the percentages of ``--tolerance`` overriding it."""
    raw = ((device.sections or {}).get("bench") or {})
    raw = raw.get("verdict") if isinstance(raw, dict) else None
    if getattr(device, "doc", None) is not None:
        section = device.doc.validate(VERDICT_SCHEMA, raw or {}, ("bench", "verdict"))
    else:
        section = VERDICT_SCHEMA.validate(raw or {}, ("bench", "verdict"))
    return tolerance_from(section, in_band_pct, full_band_pct)


def judge_simulation(result, tolerance, vibration=True) -> dict:
    """The verdict on a :class:`~igen_cli.sim.simulate.SimResult`: the user's torque the law
    produces (``tau_a``, eq. 5; with a washout, the washout-modified law's) against eq. 7
    (``tau_des``) along the prescribed motion. Without a washout it is met by construction (up to
    the integration residual); with one it says what the washout costs in rendering, in band over
    :data:`WASHOUT_BAND_HZ` (0.5-5 Hz: the washout removes what lies below its cutoffs by design,
    the trade it is chosen for) and over the full band."""
    if result.washout is not None:
        tolerance = {**(default_tolerance() if tolerance is None else tolerance),
                     "in_band_low_hz": WASHOUT_BAND_HZ[0]}
    out = judge(result.t, result.tau_a, result.tau_des, tolerance, vibration)
    out["judged_on"] = ["model"]
    out["reference"] = "eq. 7 along the prescribed motion"
    return out
