"""How long the flywheels' spin-up before rendering must last for the wheel motors to do it.

The controller ramps each wheel to its speed ``w`` along ``q_dot = w (1 - cos(pi t / T)) / 2``
(:func:`igen_cli.bench.controller.spinup_reference`), whose peak acceleration is ``pi w / (2 T)``.
A ramp faster than the wheel motor can drive leaves the wheel behind at the start of rendering: an
angle debt that the wheel's loop repays with seconds of saturated torque about the spin axis, which
the hand feels as the rendering (at 2000 rpm on the DGG, a 0.5 s ramp asks 0.37 N m of a 0.22 N m
motor and the run rendered 336 % in band). So the spin-up lasts at least long enough that the ramp
asks each wheel motor for :data:`TORQUE_SHARE` of its peak torque, and a spin-up set shorter than the
motor can drive at all is refused with the figure.
"""

from __future__ import annotations

import math

import numpy as np

from ..config.units import rad_s_to_rpm
from ..errors import IgenValueError
from ..model import mass_matrix

TORQUE_SHARE = 0.5
"""Share of a wheel motor's peak torque the automatic ramp asks for at its steepest: the rest is
left to the loop (friction, the gimbals' coupling into the spin axis, the PID's correction)."""

MIN_SPINUP_S = 0.5
"""The shortest automatic spin-up (the default before wheel speeds mattered; zero-speed runs too)."""


def ramp_torques(device, wheel_speed_rad_s: float, spinup_s: float) -> dict:
    """Peak torque the spin-up ramp asks of each wheel motor: ``J pi w / (2 T)`` with ``J`` the
    wheel joint's diagonal of eq. 2's mass matrix at home plus the motor's reflected rotor inertia
    (N m, by motor name)."""
    tree = device.tree
    J = np.diag(mass_matrix(tree, np.zeros(tree.n_motors)))[3:]
    out = {}
    for k, m in enumerate(tree.motors):
        if m in tree.wheels:
            act = device.actuators.get(m)
            jk = J[k] + (act.reflected_inertia_kg_m2 if act else 0.0)
            out[m] = jk * math.pi * abs(wheel_speed_rad_s) / (2 * max(spinup_s, 1e-9))
    return out


def spinup_seconds(device, wheel_speed_rad_s: float, requested: float | None) -> tuple[float, str]:
    """``(spin-up time in s, a note for the summary)``.

    ``requested`` None: the shortest ramp asking each wheel motor for at most :data:`TORQUE_SHARE` of
    its peak torque, and at least :data:`MIN_SPINUP_S`. A requested time is kept unless its ramp asks
    a motor for more than its peak torque: then :class:`IgenValueError` with the figure."""
    peaks = {m: a.peak_torque_Nm for m, a in device.actuators.items() if a is not None}
    asked = ramp_torques(device, wheel_speed_rad_s, 1.0)        # N m x s: the ramp's torque for T = 1 s
    if requested is not None:
        # each motor's shortest drivable ramp, for the motors the requested one asks too much of
        short = {m: asked[m] / peaks[m] for m in asked if m in peaks and asked[m] > peaks[m] * requested}
        if short:
            m = max(short, key=short.get)
            need = math.ceil(short[m] * 100) / 100        # rounded up: the figure given must do
            asks = f"asks {asked[m] / requested:.3g} N m of" if requested > 0 else "is a step beyond"
            msg = (f"{requested:g} s: ramping {m} to {rad_s_to_rpm(abs(wheel_speed_rad_s)):.0f} rpm that fast "
                   f"{asks} its {peaks[m]:.3g} N m peak; give at least {need:g} s, or leave "
                   f"spinup_s unset for the automatic time ({TORQUE_SHARE:.0%} of the peak)")
            doc = getattr(device, "doc", None)
            if doc is not None and "spinup_s" in ((device.sections or {}).get("bench") or {}):
                raise doc.error(("bench", "spinup_s"), msg)
            raise IgenValueError(f"bench.spinup_s {msg}")
        return float(requested), "set in bench.spinup_s"
    need = {m: asked[m] / (TORQUE_SHARE * peaks[m]) for m in asked if m in peaks and peaks[m] > 0}
    t = max([MIN_SPINUP_S, *need.values()])
    if t > MIN_SPINUP_S:
        m = max(need, key=need.get)
        return t, f"automatic: {m} reaches its speed on {TORQUE_SHARE:.0%} of its {peaks[m]:.3g} N m peak"
    return t, "automatic (the shortest)"
