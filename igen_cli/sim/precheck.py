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


class MotorsInsufficient(IgenError):
    """The declared motors cannot do the run (a margin < 1 along the bench's motion)."""

    code = REFUSED_CODE

    def __init__(self, message, shortfalls=()):
        self.shortfalls = list(shortfalls)
        super().__init__(message)


class FadedMotion:
    """``motion`` faded in from rest: ``s(t) Omega(t)`` with the smoothstep ``s = u^2 (3 - 2u)``,
    ``u = t / fade_s`` clipped to [0, 1]; its derivative ``s' Omega + s Omega_dot`` is exact."""

    def __init__(self, motion, fade_s=FADE_IN_S):
        self.motion, self.fade_s = motion, float(fade_s)

    def __getattr__(self, name):           # duration, source, ... of the motion it fades in
        if name in ("motion", "fade_s"):
            raise AttributeError(name)
        return getattr(self.motion, name)

    def _s(self, t):
        u = np.clip(np.asarray(t, float) / self.fade_s, 0.0, 1.0) if self.fade_s > 0 else np.ones_like(t, float)
        s = u * u * (3 - 2 * u)
        ds = np.where(u < 1, 6 * u * (1 - u) / max(self.fade_s, 1e-12), 0.0)
        return s, ds

    def __call__(self, t):
        w, dw = self.motion(t)
        w, dw = np.asarray(w, float), np.asarray(dw, float)
        s, ds = self._s(t)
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
    from ..control.tuning import validate_tuning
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


def precheck(device, scenario) -> dict:
    """The pre-run check: ``{"checked", "ok", "shortfalls", "status", "message", "motors"}``.
    ``checked`` is False when the device declares no motors (nothing to compare with). A run that
    does not complete in the simulation (singular, solver failure) is reported by its status, and
    is not ``ok`` either: the rendering law itself fails along that motion."""
    if not device.actuators:
        return {"checked": False, "ok": True, "shortfalls": [], "status": None,
                "message": "no motors: section, nothing to check"}
    res = requirement(device, scenario)
    short = shortfalls(res)
    ok = res.status == "ok" and not short
    if res.status != "ok":
        msg = (f"the rendering law does not complete along the bench's motion ({res.status}: {res.message})"
               + ("; before that: " if short else ""))
    else:
        msg = ""
    if short:
        msg += "; ".join(f"{s['motor']} {s['margin_kind']} {s['margin']:.2f}" for s in short)
    elif ok:
        msg = "every margin >= 1 along the bench's motion"
    margins = {m: {k: v.get(k) for k in ("speed_margin", "peak_torque_margin", "continuous_torque_margin",
                                           "range_margin") if k in v} for m, v in res.motors.items()}
    return {"checked": True, "ok": ok, "shortfalls": short, "status": res.status, "message": msg,
            "motors": margins}
