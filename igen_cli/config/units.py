"""Unit conversions: the one place where a value in a file's or a user's unit becomes SI.

igen computes in SI (rad, rad/s, N m, kg m^2) throughout. A YAML key, CLI option, CSV/JSON key or
message in another unit says so in its name (``speed_rpm``, ``range_deg``, ``max_speed_rpm``) and
is converted here, at the edge, and nowhere else:

* reading: the schema's ``scale=`` (:class:`igen_cli.config.schema.Number`, ``Vector``) takes a
  unit name of :data:`TO_SI` (``Number(scale="deg")``) and converts through :func:`to_si`; code
  that reads an rpm value directly calls :func:`rpm_to_rad_s`;
* writing: summaries, tables and messages in rpm call :func:`rad_s_to_rpm`.

The functions are written as ``x * pi / 30``, ``x * 30 / pi``, ``x * pi / 180`` and
``x * 180 / pi`` (in that order) so that routing the former hand-written conversions through them
changed no output bit. Code that converts degrees with numpy's ``np.radians`` / ``np.degrees``
(a library's definition, equal to these within one ulp) may keep doing so. The functions accept a
float or a numpy array (element-wise).
"""

from __future__ import annotations

import math

from ..errors import IgenValueError

#: rad/s per rpm: one revolution (2 pi rad) per minute (60 s).
RAD_S_PER_RPM = math.pi / 30
#: rad per degree.
RAD_PER_DEG = math.pi / 180


def rpm_to_rad_s(rpm):
    """Revolutions per minute -> rad/s (``rpm * pi / 30``)."""
    return rpm * math.pi / 30


def rad_s_to_rpm(rad_s):
    """rad/s -> revolutions per minute (``rad_s * 30 / pi``)."""
    return rad_s * 30 / math.pi


def deg_to_rad(deg):
    """Degrees -> radians (``deg * pi / 180``)."""
    return deg * math.pi / 180


def rad_to_deg(rad):
    """Radians -> degrees (``rad * 180 / pi``)."""
    return rad * 180 / math.pi


#: A unit name (as a key's suffix spells it) -> the function that takes it to SI.
TO_SI = {
    "si": lambda v: v,
    "rpm": rpm_to_rad_s,
    "deg": deg_to_rad,
    "deg_s": deg_to_rad,          # deg/s -> rad/s: the same factor
    "ms": lambda v: v * 1e-3,
}


def to_si(value, unit):
    """``value`` in ``unit`` -> SI. ``unit`` is a name of :data:`TO_SI` or a number (a plain
    factor, kept for schemas written before unit names: ``scale=1.0`` is SI)."""
    if isinstance(unit, str):
        try:
            return TO_SI[unit](value)
        except KeyError:
            raise IgenValueError(f"unknown unit {unit!r}; known are {', '.join(TO_SI)}") from None
    return value * unit if unit != 1.0 else value
