"""Prescribed frame motions: ``Omega_B(t)`` and ``dOmega_B/dt(t)`` in frame coordinates.

* :class:`AxisSine` is the paper's eq. (9): a rotation about a fixed axis ``u`` by
  ``a(t) = A sin(2 pi f t)``. The axis is fixed in space *and* in the frame, so
  ``Omega_B = u a'(t)`` and ``dOmega_B/dt = u a''(t)`` exactly.
* :class:`SineSum` superposes such terms in the body angular velocity,
  ``Omega_B = sum_k u_k a_k'(t)`` (a velocity-level sum: what a gyro on the frame would read).
* :class:`SampledMotion` reads a log of body angular velocities (e.g. an IMU) and fits a cubic
  smoothing spline per axis (``scipy.interpolate.make_smoothing_spline``, penalty chosen by
  generalized cross-validation). ``Omega`` is the spline and ``dOmega/dt`` its exact derivative, so
  the pair is consistent. The spline is a low-pass whose cut-off GCV sets from the data: white gyro
  noise is attenuated above it, and the derivative is not the noise amplifier a finite difference is;
  the price is a smoothed (but zero-lag, non-causal) signal, fine offline and not for the bench.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import limits
from ..errors import IgenError


def unit(axis) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    big = float(np.max(np.abs(axis))) if axis.shape == (3,) else math.nan
    if not (math.isfinite(big) and big > 0):
        raise IgenError(f"rotation axis must be a non-zero 3-vector, got {axis.tolist()}")
    u = axis / big                  # scaled first: the norm of [1e300, 1e300, 0] overflows
    return u / np.linalg.norm(u)


@dataclass(frozen=True)
class AxisSine:
    """Eq. (9): rotation about ``axis`` by ``amplitude_rad * sin(2 pi frequency_hz t + phase_rad)``."""

    axis: tuple = (2.0, 1.0, -2.0)
    amplitude_rad: float = np.radians(60.0)
    frequency_hz: float = 0.4
    phase_rad: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "_u", unit(self.axis))

    def __call__(self, t):
        w = 2 * math.pi * self.frequency_hz
        if isinstance(t, float):   # the integrator's scalar calls: math is 3x cheaper than numpy here
            arg = w * t + self.phase_rad
            a = self.amplitude_rad * w
            return (a * math.cos(arg)) * self._u, (-a * w * math.sin(arg)) * self._u
        arg = w * np.asarray(t, dtype=float) + self.phase_rad
        rate = self.amplitude_rad * w * np.cos(arg)
        accel = -self.amplitude_rad * w * w * np.sin(arg)
        return rate[..., None] * self._u, accel[..., None] * self._u

    def describe(self):
        return {"type": "sine", "axis": list(self.axis), "amplitude_deg": round(float(np.degrees(self.amplitude_rad)), 12),
                "frequency_hz": self.frequency_hz, "phase_deg": round(float(np.degrees(self.phase_rad)), 12)}


@dataclass(frozen=True)
class SineSum:
    """Several :class:`AxisSine` terms summed at the angular-velocity level."""

    terms: tuple

    def __call__(self, t):
        parts = [term(t) for term in self.terms]
        return sum(p[0] for p in parts), sum(p[1] for p in parts)

    def describe(self):
        return {"type": "sines", "components": [t.describe() for t in self.terms]}


class SampledMotion:
    """A measured ``Omega_B`` log (columns ``t, wx, wy, wz``; rad/s) turned into a smooth motion."""

    def __init__(self, t, omega, source="<array>", lam=None):
        from scipy.interpolate import make_smoothing_spline

        t = np.asarray(t, dtype=float)
        omega = np.asarray(omega, dtype=float)
        if t.ndim != 1 or omega.shape != (t.size, 3) or t.size < 5:
            raise IgenError(f"{source}: need at least 5 samples of t, wx, wy, wz")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(omega))):
            raise IgenError(f"{source}: non-finite values in the motion log")
        if np.any(np.diff(t) <= 0):
            k = int(np.flatnonzero(np.diff(t) <= 0)[0])
            raise IgenError(f"{source}: time must increase strictly (row {k + 2}: t = {t[k + 1]})")
        self.source, self.t0, self.t1 = source, float(t[0]), float(t[-1])
        self.splines = [make_smoothing_spline(t, omega[:, k], lam=lam) for k in range(3)]
        self.derivatives = [s.derivative() for s in self.splines]

    @classmethod
    def from_csv(cls, path):
        """Read ``t, wx, wy, wz`` (header line, then one sample per line; extra columns ignored)."""
        path = Path(path)
        limits.check_file(path, "motion_bytes", "the motion log")
        try:
            with path.open(newline="") as fh:
                rows = list(csv.reader(fh))
        except OSError as exc:
            raise IgenError(f"{path}: cannot read motion log: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise IgenError(f"{path}: not a text (CSV) file") from None
        header = [h.strip() for h in rows[0]] if rows else []
        if header[:4] != ["t", "wx", "wy", "wz"]:
            raise IgenError(f"{path}:1: motion log header must start with t,wx,wy,wz; got {','.join(header)!r}")
        data, lines = [], []
        for line, row in enumerate(rows[1:], start=2):
            if not row or not "".join(row).strip():
                continue
            if len(row) < 4:
                raise IgenError(f"{path}:{line}: expected 4 values t,wx,wy,wz, got {len(row)}")
            try:
                values = [float(x) for x in row[:4]]
            except ValueError:
                raise IgenError(f"{path}:{line}: non-numeric value in {','.join(row[:4])!r}") from None
            if not all(math.isfinite(v) for v in values):
                raise IgenError(f"{path}:{line}: non-finite value in {','.join(row[:4])!r}")
            data.append(values)
            lines.append(line)
        if len(data) < 5:
            raise IgenError(f"{path}: need at least 5 samples of t,wx,wy,wz, got {len(data)}")
        limits.check("motion_samples", len(data), f"{path}: the motion log's length in rows")
        data = np.array(data)
        steps = np.diff(data[:, 0])
        if np.any(steps <= 0):
            k = int(np.flatnonzero(steps <= 0)[0])
            raise IgenError(f"{path}:{lines[k + 1]}: time must increase strictly (t = {data[k + 1, 0]:g} after {data[k, 0]:g})")
        return cls(data[:, 0], data[:, 1:4], source=str(path))

    @property
    def duration(self):
        return self.t1 - self.t0

    def __call__(self, t):
        t = np.asarray(t, dtype=float) + self.t0
        omega = np.stack([s(t) for s in self.splines], -1)
        domega = np.stack([d(t) for d in self.derivatives], -1)
        return omega, domega

    def describe(self):
        return {"type": "csv", "path": self.source, "samples_from_s": self.t0, "samples_to_s": self.t1,
                "smoothing": "cubic smoothing spline per axis, penalty by generalized cross-validation"}
