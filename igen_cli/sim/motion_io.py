"""Gyroscope logs as they come: the layout from the header, units to SI, sensor axes to frame axes.

Readers only: this module turns a CSV file into ``(t_s, omega_S rad/s, line numbers)`` and says which
layout it was. What is done with the samples (bad-sample checks, smoothing) lives in
:mod:`igen_cli.sim.motion_checks` and :mod:`igen_cli.sim.motion`.

Layouts known (detected from the header line; see README, "Motion logs"):

========== ====================================================== ======== =========
format     header                                                 time     rates
========== ====================================================== ======== =========
igen       ``t,wx,wy,wz``                                         s        rad/s
sensorlog  ``time,seconds_elapsed,z,y,x`` (Sensor Logger app)     s (2nd)  rad/s
phyphox    ``"Time (s)","Gyroscope x (rad/s)",...`` (or deg/s)    s        rad/s|deg/s
euroc      ``#timestamp [ns],w_RS_S_x [rad s^-1],...`` (ASL imu0)  ns       rad/s
columns    any header, mapped by ``t=COL,x=COL,y=COL,z=COL``       s|ms|us|ns rad/s|deg/s
========== ====================================================== ======== =========

Integer time stamps (EuRoC's ns since the epoch) are differenced as integers before they become
seconds, so no precision is lost to float64's 53 bits. Times are relative to the first sample.

The sensor-to-frame rotation ``R`` (``Omega_B = R omega_S``) is parsed by :func:`sensor_rotation`
and validated as a proper rotation (orthonormal to 1e-6, det +1).
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config.units import RAD_PER_DEG
from ..errors import IgenValueError

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
RATE_UNITS = {"rad/s": 1.0, "deg/s": RAD_PER_DEG}

KNOWN_LAYOUTS = (
    "igen: t,wx,wy,wz (s, rad/s)",
    "Sensor Logger Gyroscope.csv: time,seconds_elapsed,z,y,x (rad/s)",
    'phyphox gyroscope: "Time (s)","Gyroscope x (rad/s)",... (or deg/s)',
    "EuRoC/ASL imu0/data.csv: #timestamp [ns],w_RS_S_x [rad s^-1],...",
)
COLUMNS_HELP = ("map the columns of any other layout with --motion-columns t=COL,x=COL,y=COL,z=COL"
                "[,t_unit=s|ms|us|ns][,unit=rad/s|deg/s] (scenario key motion.columns)")


class MotionLogError(IgenValueError):
    """A motion log that cannot be read or used as it is."""


@dataclass(frozen=True)
class Layout:
    """Where the time and the three rates are in a log, and their units."""

    format: str
    time: str
    axes: tuple            # column names of the sensor's x, y, z
    time_unit: str = "s"
    rate_unit: str = "rad/s"
    range_rad_s: float | None = None   # the sensor's full scale when the format says which sensor

    def describe(self):
        return {"format": self.format, "time_column": self.time, "rate_columns": list(self.axes),
                "time_unit": self.time_unit, "rate_unit": self.rate_unit}


@dataclass(frozen=True)
class MotionLog:
    """A log read as it is (no sample dropped yet): times in s from the first sample, rates in rad/s
    in the *sensor's* axes, and the file line of every sample (for located messages)."""

    t: np.ndarray
    omega: np.ndarray
    lines: np.ndarray
    layout: Layout
    source: str


def _norm(name: str) -> str:
    return " ".join(name.strip().strip('"').strip().lower().split())


_PHYPHOX_RATE = re.compile(r"^gyroscope ([xyz]) \((rad/s|deg/s|°/s)\)$")
_PHYPHOX_TIME = re.compile(r"^time \((s|ms)\)$")
_EUROC_TIME = re.compile(r"^#? ?timestamp ?\[ns\]$")
_EUROC_RATE = re.compile(r"^w_rs_s_([xyz]) ?\[rad s\^-1\]$")


def detect_layout(header) -> Layout | None:
    """The layout of a header (list of column names), or None when igen does not know it."""
    names = [h.strip().strip('"').strip() for h in header]
    low = [_norm(h) for h in header]
    if low[:4] == ["t", "wx", "wy", "wz"]:
        return Layout("igen", names[0], tuple(names[1:4]))
    if "seconds_elapsed" in low and all(a in low for a in "xyz"):
        # Sensor Logger: calibrated gyroscope in rad/s, device axes, columns z, y, x
        return Layout("sensorlogger", names[low.index("seconds_elapsed")],
                      tuple(names[low.index(a)] for a in "xyz"))
    times = [i for i, h in enumerate(low) if _PHYPHOX_TIME.match(h)]
    rates = {m.group(1): (i, m.group(2)) for i, h in enumerate(low) if (m := _PHYPHOX_RATE.match(h))}
    if times and set(rates) == set("xyz"):
        units = {u for _, u in rates.values()}
        if len(units) == 1:
            unit = "rad/s" if units == {"rad/s"} else "deg/s"
            return Layout("phyphox", names[times[0]], tuple(names[rates[a][0]] for a in "xyz"),
                          time_unit=_PHYPHOX_TIME.match(low[times[0]]).group(1), rate_unit=unit)
    times = [i for i, h in enumerate(low) if _EUROC_TIME.match(h)]
    rates = {m.group(1): i for i, h in enumerate(low) if (m := _EUROC_RATE.match(h))}
    if times and set(rates) == set("xyz"):
        # EuRoC MAV's ADIS16448: full scale +-1000 deg/s (datasheet)
        return Layout("euroc", names[times[0]], tuple(names[rates[a]] for a in "xyz"), time_unit="ns",
                      range_rad_s=math.radians(1000.0))
    return None


def parse_columns(text) -> dict:
    """Parse a motion log's column specification.

    Parameters
    ----------
    text : str or dict
        ``t=COL,x=COL,y=COL,z=COL[,t_unit=ms][,unit=deg/s]`` or the same as a mapping. COL is a
        header name (matched exactly, then ignoring case and spaces). Units default to s and
        rad/s. A column name holding a comma or '=' cannot be given this way (rename it).

    Returns
    -------
    dict
        The columns and units.

    Raises
    ------
    MotionLogError
        A malformed item, an unknown key or unit.
    """
    if isinstance(text, dict):
        items = {str(k).strip(): str(v).strip() for k, v in text.items()}
    else:
        items = {}
        for part in str(text).split(","):
            key, sep, value = part.partition("=")
            if not sep or not key.strip() or not value.strip():
                raise MotionLogError(f"motion columns: expected KEY=VALUE items, got {part.strip()!r} "
                                     f"in {text!r}; {COLUMNS_HELP}")
            items[key.strip()] = value.strip()
    allowed = ("t", "x", "y", "z", "t_unit", "unit")
    unknown = [k for k in items if k not in allowed]
    if unknown:
        raise MotionLogError(f"motion columns: unknown key(s) {unknown}; keys are {', '.join(allowed)}")
    missing = [k for k in "txyz" if k not in items]
    if missing:
        raise MotionLogError(f"motion columns: missing {', '.join(missing)}; {COLUMNS_HELP}")
    named = [items[k] for k in "txyz"]
    twice = sorted({c for c in named if named.count(c) > 1})
    if twice:
        raise MotionLogError(f"motion columns: column {twice[0]!r} is given for "
                             f"{' and '.join(k for k in 'txyz' if items[k] == twice[0])}: each of t, x, y, z "
                             "needs its own column")
    if items.get("t_unit", "s") not in TIME_UNITS:
        raise MotionLogError(f"motion columns: t_unit must be one of {', '.join(TIME_UNITS)}, got {items['t_unit']!r}")
    if items.get("unit", "rad/s") not in RATE_UNITS:
        raise MotionLogError(f"motion columns: unit must be one of {', '.join(RATE_UNITS)}, got {items['unit']!r}")
    return {"t": items["t"], "x": items["x"], "y": items["y"], "z": items["z"],
            "t_unit": items.get("t_unit", "s"), "unit": items.get("unit", "rad/s")}


def _find(name, header, path):
    names = [h.strip().strip('"').strip() for h in header]
    if name in names:
        return names.index(name)
    low = [_norm(h) for h in header]
    if _norm(name) in low:
        return low.index(_norm(name))
    raise MotionLogError(f"{path}:1: motion columns: no column {name!r}; the header has {', '.join(names)}")


def _delimiter(line: str) -> str:
    counts = {d: line.count(d) for d in (",", ";", "\t")}
    return max(counts, key=counts.get) if any(counts.values()) else ","


def read_log(path, columns=None) -> MotionLog:
    """Read a gyroscope log as it is (no sample dropped yet).

    Parameters
    ----------
    path : str or pathlib.Path
        The CSV file.
    columns : str or dict, optional
        Which columns are t, wx, wy, wz and their units (:func:`parse_columns`); from the header
        (:func:`detect_layout`) if None.

    Returns
    -------
    MotionLog
        Times [s] from the first sample, rates [rad/s] in the sensor's axes, file lines.

    Raises
    ------
    MotionLogError
        An unreadable file, an unknown layout, a malformed or non-numeric cell (with its line).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise MotionLogError(f"{path}: cannot read motion log: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise MotionLogError(f"{path}: not a text (CSV) file") from None
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise MotionLogError(f"{path}: empty motion log (need a header line, then samples)")
    delim = _delimiter(lines[0])
    decimal_comma = delim == ";"          # phyphox's "semicolon, decimal comma" export
    header = next(csv.reader(lines[:1], delimiter=delim))
    if columns is not None:
        spec = parse_columns(columns)
        idx = [_find(spec[k], header, path) for k in "txyz"]
        names = [header[i].strip().strip('"').strip() for i in idx]
        layout = Layout("columns", names[0], tuple(names[1:]), time_unit=spec["t_unit"], rate_unit=spec["unit"])
    else:
        layout = detect_layout(header)
        if layout is None:
            shown = ",".join(h.strip() for h in header)
            raise MotionLogError(f"{path}:1: unknown motion log layout (header {shown!r}). igen reads: "
                                 + "; ".join(KNOWN_LAYOUTS) + f". Otherwise {COLUMNS_HELP}.")
        idx = [_find(n, header, path) for n in (layout.time,) + layout.axes]
    need = max(idx) + 1
    fast = None if decimal_comma else _fast_columns(lines, delim, idx)
    if fast is not None:
        rel, rates, where = fast
    else:                    # the row-by-row path: locates the first bad row (and reads decimal commas)
        body = [(line, row) for line, row in enumerate(csv.reader(lines[1:], delimiter=delim), start=2)
                if row and "".join(row).strip()]
        rel, rates, where = _slow_columns(body, idx, need, header, decimal_comma, path)
    t = rel * TIME_UNITS[layout.time_unit]
    omega = np.asarray(rates, dtype=float) * RATE_UNITS[layout.rate_unit]
    return MotionLog(t, omega, np.asarray(where), layout, str(path))


def _fast_columns(lines, delim, idx):
    """numpy's C parser on the whole file (~5x faster than row by row, for logs of minutes); None
    when anything is unusual (a short row, a non-numeric cell, a non-finite value): the row-by-row
    path then finds and locates it (a missing rate it keeps as NaN for the checks; a ``nan`` or
    ``inf`` rate is kept here too, so one such cell does not send a long log row by row)."""
    where = [k for k, line in enumerate(lines[1:], start=2) if line.strip()]
    if not where:
        return None
    opts = dict(delimiter=delim, comments=None, quotechar='"', ndmin=1)
    try:
        try:
            ints = np.loadtxt(lines[1:], usecols=idx[0], dtype=np.int64, **opts)
            rel = (ints - ints[0]).astype(float)          # exact integer differences (ns since the epoch)
        except (ValueError, OverflowError):
            ts = np.loadtxt(lines[1:], usecols=idx[0], dtype=float, **opts)
            with np.errstate(invalid="ignore", over="ignore"):    # inf/nan times: refused just below
                rel = ts - ts[0]
        rates = np.loadtxt(lines[1:], usecols=idx[1:], dtype=float, **opts).reshape(-1, 3)
    except (ValueError, IndexError):
        return None
    if rel.size != len(where) or rates.shape[0] != len(where):
        return None
    if not np.all(np.isfinite(rel)):
        return None                      # a non-finite time: refused, located, by the row-by-row path
    return rel, rates, where             # a non-finite rate is a bad sample for the checks, as there


def _rate(cell):
    """A rate cell: its value, NaN for a missing one (empty, ``nan``, ``inf``: a bad sample that
    :func:`igen_cli.sim.motion_checks.check_samples` reports and drops); ValueError for text."""
    return float(cell) if cell else math.nan


def _slow_columns(body, idx, need, header, decimal_comma, path):
    times, rates, where = [], [], []
    for k, (line, row) in enumerate(body):
        if len(row) < need:
            if k < len(body) - 1 or len(row) <= idx[0]:
                raise MotionLogError(f"{path}:{line}: expected {need} values "
                                     f"{','.join(h.strip() for h in header[:need])}, got {len(row)}")
            row = row + [""] * (need - len(row))     # the last row cut short (a log stopped mid-write)
        cells = [row[i].strip().strip('"') for i in idx]
        if decimal_comma:
            cells = [c.replace(",", ".") for c in cells]
        try:
            stamp = int(cells[0]) if re.fullmatch(r"[+-]?\d+", cells[0]) else float(cells[0])
            values = [_rate(c) for c in cells[1:]]
        except ValueError:
            raise MotionLogError(f"{path}:{line}: non-numeric value in {','.join(cells)!r}") from None
        if not math.isfinite(stamp):
            raise MotionLogError(f"{path}:{line}: non-finite time in {','.join(cells)!r}")
        times.append(stamp)
        rates.append(values)
        where.append(line)
    if not times:
        raise MotionLogError(f"{path}: need at least 8 samples of the rates, got 0")
    first = times[0]
    if all(isinstance(s, int) for s in times):
        rel = np.array([s - first for s in times], dtype=float)   # exact integer differences
    else:
        rel = np.asarray(times, dtype=float) - float(first)
    return rel, rates, where


# --- sensor axes -> frame axes ------------------------------------------------------------------

_SIGNED_AXIS = re.compile(r"^([+-]?)([xyz])$")


def sensor_rotation(value) -> np.ndarray:
    """The rotation ``R`` with ``Omega_B = R omega_S``, from any of

    * a signed permutation ``"x=-y,y=x,z=z"`` (frame x is the sensor's -y, ...) or ``"-y,x,z"``
      (the same, frame axes in order);
    * 9 numbers (row-major) or a 3x3 nested list: the matrix itself;
    * 4 numbers: a unit quaternion ``w, x, y, z`` (scalar first) of the sensor-to-frame rotation.

    Parameters
    ----------
    value : str or sequence
        One of the forms above.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        R, a proper rotation.

    Raises
    ------
    MotionLogError
        Unless ``R`` is a proper rotation (orthonormal to 1e-6, det +1).
    """
    if isinstance(value, str):
        text = value.replace(" ", "")
        parts = [p for p in text.split(",") if p != ""]
        if parts and all(_SIGNED_AXIS.match(p.partition("=")[2] if "=" in p else p) for p in parts):
            if any("=" in p for p in parts):
                keys = [p.partition("=")[0] for p in parts]
                if sorted(keys) != ["x", "y", "z"]:
                    raise MotionLogError(f"rotation {value!r}: give each frame axis once (x=..,y=..,z=..)")
                parts = [dict(p.split("=", 1) for p in parts)[k] for k in "xyz"]
            if len(parts) != 3:
                raise MotionLogError(f"rotation {value!r}: a signed permutation has 3 axes, e.g. -y,x,z")
            R = np.zeros((3, 3))
            for row, p in enumerate(parts):
                sign, axis = _SIGNED_AXIS.match(p).groups()
                R[row, "xyz".index(axis)] = -1.0 if sign == "-" else 1.0
            return _check_rotation(R, value)
        try:
            numbers = [float(p) for p in parts]
        except ValueError:
            raise MotionLogError(f"rotation {value!r}: expected a signed permutation (-y,x,z or x=-y,y=x,z=z), "
                                 "9 matrix entries or a quaternion w,x,y,z") from None
    else:
        try:
            numbers = np.asarray(value, dtype=float).ravel().tolist()
        except (TypeError, ValueError):
            raise MotionLogError(f"rotation {value!r}: expected a signed permutation, a 3x3 matrix or a "
                                 "quaternion w,x,y,z") from None
    if not all(map(math.isfinite, numbers)):
        raise MotionLogError(f"rotation {value!r}: values must be finite")
    if len(numbers) == 9:
        return _check_rotation(np.reshape(numbers, (3, 3)), value)
    if len(numbers) == 4:
        w, x, y, z = numbers
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if abs(norm - 1.0) > 1e-6:
            raise MotionLogError(f"rotation {value!r}: the quaternion w,x,y,z must have unit norm "
                                 f"(|q| = {norm:.9g})")
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        return _check_rotation(R, value)
    raise MotionLogError(f"rotation {value!r}: expected 3 signed axes, 9 matrix entries or 4 quaternion "
                         f"values, got {len(numbers)} values")


def _check_rotation(R, value) -> np.ndarray:
    err = float(np.abs(R @ R.T - np.eye(3)).max())
    if err > 1e-6:
        raise MotionLogError(f"rotation {value!r}: not orthonormal (max|R R^T - I| = {err:.3g} > 1e-6)")
    det = float(np.linalg.det(R))
    if det < 0:
        raise MotionLogError(f"rotation {value!r}: a reflection (det = {det:.6g}), not a rotation; "
                             "flip the sign of one axis")
    return R
