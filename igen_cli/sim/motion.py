"""Prescribed frame motions: ``Omega_B(t)`` and ``dOmega_B/dt(t)`` in frame coordinates.

* :class:`AxisSine` is the paper's eq. (9): a rotation about a fixed axis ``u`` by
  ``a(t) = A sin(2 pi f t)``. The axis is fixed in space *and* in the frame, so
  ``Omega_B = u a'(t)`` and ``dOmega_B/dt = u a''(t)`` exactly.
* :class:`SineSum` superposes such terms in the body angular velocity,
  ``Omega_B = sum_k u_k a_k'(t)`` (a velocity-level sum: what a gyro on the frame would read).
* :class:`SampledMotion` turns a gyroscope log (read by :mod:`igen_cli.sim.motion_io`, bad samples
  caught by :mod:`igen_cli.sim.motion_checks`) into a smooth motion: resampled on a uniform grid at
  the log's median period, low-passed by a zero-phase Butterworth filter at ``cutoff_hz`` (default
  15 Hz), then interpolated by a quintic spline; ``Omega`` is the spline and ``dOmega/dt`` its exact
  derivative, so the pair is consistent (see the class for why this shape and what it costs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import limits
from ..errors import IgenValueError


def unit(axis) -> np.ndarray:
    """The unit vector along a rotation axis.

    Parameters
    ----------
    axis : array_like, shape (3,)
        Any non-zero finite 3-vector (huge components are fine: scaled before the norm).

    Returns
    -------
    numpy.ndarray, shape (3,)

    Raises
    ------
    igen_cli.errors.IgenValueError
        A zero, non-finite or wrongly shaped axis.
    """
    axis = np.asarray(axis, dtype=float)
    big = float(np.max(np.abs(axis))) if axis.shape == (3,) else math.nan
    if not (math.isfinite(big) and big > 0):
        raise IgenValueError(f"rotation axis must be a non-zero 3-vector, got {axis.tolist()}")
    u = axis / big                  # scaled first: the norm of [1e300, 1e300, 0] overflows
    return u / np.linalg.norm(u)


@dataclass(frozen=True)
class AxisSine:
    """Eq. (9): rotation about ``axis`` by ``amplitude_rad * sin(2 pi frequency_hz t + phase_rad)``.

    Calling it gives the motion: ``omega_B, domega_B = motion(t)``, each ``(3,)`` for a float
    ``t`` or ``(..., 3)`` for an array, in rad/s and rad/s^2 (frame B).

    Parameters
    ----------
    axis : tuple of 3 floats
        Rotation axis u in frame B (normalized; the paper's ``(2, 1, -2)``).
    amplitude_rad : float
        A [rad] (the paper's 60 deg).
    frequency_hz : float
        f [Hz] (the paper's 0.4 Hz).
    phase_rad : float
        Phase [rad].
    """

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
    """Several :class:`AxisSine` terms summed at the angular-velocity level.

    Parameters
    ----------
    terms : tuple of AxisSine
        ``Omega_B = sum_k u_k a_k'(t)``; called like :class:`AxisSine`.
    """

    terms: tuple

    def __call__(self, t):
        parts = [term(t) for term in self.terms]
        return sum(p[0] for p in parts), sum(p[1] for p in parts)

    def describe(self):
        return {"type": "sines", "components": [t.describe() for t in self.terms]}


DEFAULT_CUTOFF_HZ = 15.0
"""Low-pass cut-off of a sampled motion (Hz): above the 0.5-5 Hz band a hand-held device renders and
the 8-12 Hz of physiological tremor's bulk, below the band where MEMS gyro noise dominates."""
MIN_CUTOFF_HZ = 0.5
"""The lowest cut-off a log may be smoothed at: the lower edge of the band a hand feels as inertia
(0.5-5 Hz). Below it the low-pass removes the whole motion (0.001 Hz left 3.8e-15 N m of eq. 7 and
an ``ok``), and a Butterworth that slow is mostly its own start-up transient."""
HAND_BAND_HZ = (0.5, 5.0)
"""The band a hand feels as inertia (the verdict's washout band): smoothing inside it is said."""
FILTER_ORDER = 4
"""Butterworth order; applied forward and backward (zero phase), so the magnitude is
``1 / (1 + (f / f_c)^8)``: 0.99985 at f_c / 3, 0.96 at 2 f_c / 3, 0.5 at f_c."""
SPLINE_DEGREE = 5


def band_kept_hz(cutoff_hz, gain=0.99):
    """The frequency below which the zero-phase filter keeps at least ``gain`` of the amplitude.

    Parameters
    ----------
    cutoff_hz : float
        The Butterworth cut-off [Hz].
    gain : float, optional
        Amplitude kept, in (0, 1).

    Returns
    -------
    float
        ``f_c (1/gain - 1)^(1/8)`` [Hz] for the order-4 forward-backward filter.
    """
    return cutoff_hz * (1.0 / gain - 1.0) ** (1.0 / (2 * FILTER_ORDER))


try:
    from ..model.jitcache import njit
except ImportError:  # pragma: no cover - numba missing: scipy's PPoly evaluates instead
    njit = None

def _pp_into(x, breaks, c, dc, w, dw):
    """Omega and dOmega/dt of a sampled motion at one time into ``w, dw``: Horner on the segment's
    polynomial (``c (k+1, m, 3)`` the quintic spline's piecewise-polynomial coefficients, ``dc`` its
    derivative's; scipy's ``PPoly`` layout, extrapolating with the end segments as it does). The
    compiled twin of :meth:`SampledMotion.__call__` used by the integrator's right-hand side
    (:mod:`igen_cli.sim.compiled_ode`) and by :func:`_pp_eval`."""
    i = np.searchsorted(breaks, x, side="right") - 1
    if i < 0:
        i = 0
    elif i > breaks.size - 2:
        i = breaks.size - 2
    dx = x - breaks[i]
    for a in range(3):
        v = 0.0
        for k in range(c.shape[0]):
            v = v * dx + c[k, i, a]
        w[a] = v
        v = 0.0
        for k in range(dc.shape[0]):
            v = v * dx + dc[k, i, a]
        dw[a] = v


def _pp_eval(x, breaks, c, dc):
    """Omega and dOmega/dt at one time (:func:`_pp_into` into fresh arrays; scipy's ``simulate``
    path's scalar calls: ~1 us, against ~20 us for six scipy spline calls)."""
    w = np.empty(3)
    dw = np.empty(3)
    _pp_into(x, breaks, c, dc, w, dw)
    return w, dw


def _sines_into(t, U, amp, freq, phase, w, dw):
    """Eq. (9) summed over terms at one time into ``w, dw``: ``Omega = sum_k u_k A_k w_k cos(w_k t +
    phi_k)`` and its derivative, ``w_k = 2 pi f_k``; ``U (K, 3)`` the unit axes. The compiled twin of
    :meth:`AxisSine.__call__` (``K = 1``) and :meth:`SineSum.__call__` for the integrator
    (:mod:`igen_cli.sim.compiled_ode`; held to them by ``tests/test_compiled_ode.py``)."""
    for a in range(3):
        w[a] = 0.0
        dw[a] = 0.0
    for k in range(U.shape[0]):
        om = 2 * math.pi * freq[k]
        arg = om * t + phase[k]
        ra = amp[k] * om
        r = ra * math.cos(arg)
        d = -ra * om * math.sin(arg)
        for a in range(3):
            w[a] += r * U[k, a]
            dw[a] += d * U[k, a]


def smoothstep(u):
    """The fade-in from rest of every motion igen starts (the bench's hand, the pre-check, the
    integrator's faded motion, the video's gimbal trajectories): ``s = u^2 (3 - 2u)`` and its
    derivatives ``ds/du = 6u (1 - u)``, ``d2s/du2 = 6 - 12u``, for ``u`` in [0, 1] (the caller
    clips). Zero slope at both ends: no velocity step at the start, none where the motion takes
    over. Plain arithmetic, so one definition serves numpy arrays (here) and compiled callers
    (compiled below)."""
    return u * u * (3 - 2 * u), 6 * u * (1 - u), 6 - 12 * u


if njit is not None:
    smoothstep_jit = njit(cache=True, nogil=True)(smoothstep)
    _pp_into = njit(cache=True, nogil=True)(_pp_into)
    _pp_eval = njit(cache=True, nogil=True)(_pp_eval)
    _sines_into = njit(cache=True, nogil=True)(_sines_into)


def sine_terms(motion):
    """``(U (K, 3), amp (K,), freq (K,), phase (K,))`` of an :class:`AxisSine` or a :class:`SineSum`
    of them (the arrays :func:`_sines_into` takes), or None for any other motion."""
    terms = (motion,) if isinstance(motion, AxisSine) else (
        motion.terms if isinstance(motion, SineSum) and all(isinstance(m, AxisSine) for m in motion.terms) else None)
    if not terms:
        return None
    return (np.array([m._u for m in terms], dtype=np.float64),
            np.array([m.amplitude_rad for m in terms], dtype=np.float64),
            np.array([m.frequency_hz for m in terms], dtype=np.float64),
            np.array([m.phase_rad for m in terms], dtype=np.float64))


class SampledMotion:
    """A measured ``Omega_B`` (rad/s, frame axes) turned into a smooth motion with its derivative.

    Why this shape (measured, README "Motion logs"): the integrator takes steps no longer than the
    motion's smoothness allows. A smoothing spline fitted to raw gyro samples (the former route, GCV
    penalty) keeps part of the noise and has a derivative with a kink at every sample, so DOP853 at
    rtol 1e-10 crawled (0.8-2x real time) and the GCV fit alone cost ~1 s for 10 s of log. Here:

    1. resample on a uniform grid at the log's median period (cubic interpolation; bridges the samples
       the checks dropped and evens out clock jitter);
    2. zero-phase low-pass: Butterworth of order 4 run forward and backward (``sosfiltfilt``) at
       ``cutoff_hz`` (default 15 Hz, at most 0.3 x the sample rate). No lag; gain >= 0.999 below
       0.42 f_c and >= 0.99 below 0.56 f_c (6.3 Hz and 8.4 Hz at 15 Hz), 0.5 at f_c: the content
       above f_c (sensor noise, impacts) is removed, the hand's motion is kept;
    3. interpolating quintic spline through the filtered samples (C4: the motor accelerations of
       eq. 8 and their next three derivatives are continuous, so the order-8 integrator is not
       forced to small steps at every knot, and the curvature is bounded by the filtered data's).

    ``t`` and ``omega`` must already be checked (strictly increasing, no bad samples):
    :meth:`from_csv` does that. ``info`` holds what the reader found (format, issues, rotation)."""

    def __init__(self, t, omega, source="<array>", cutoff_hz=None, info=None):
        from scipy.interpolate import PPoly, make_interp_spline
        from scipy.signal import butter, sosfiltfilt

        t = np.asarray(t, dtype=float)
        omega = np.asarray(omega, dtype=float)
        if t.ndim != 1 or omega.shape != (t.size, 3) or t.size < 8:
            raise IgenValueError(f"{source}: need at least 8 samples of t, wx, wy, wz")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(omega))):
            raise IgenValueError(f"{source}: non-finite values in the motion log")
        if np.any(np.diff(t) <= 0):
            k = int(np.flatnonzero(np.diff(t) <= 0)[0])
            raise IgenValueError(f"{source}: time must increase strictly (sample {k + 1}: t = {t[k + 1]})")
        self.source, self.t0, self.t1 = source, float(t[0]), float(t[-1])
        self.info = dict(info or {})
        period = float(np.median(np.diff(t)))
        count = int(round((self.t1 - self.t0) / period)) + 1
        grid = np.linspace(self.t0, self.t1, count)
        h = grid[1] - grid[0]
        rate = 1.0 / h
        if np.array_equal(grid, t):
            uniform = omega
        else:
            uniform = make_interp_spline(t, omega, k=3)(grid)
        fc = DEFAULT_CUTOFF_HZ if cutoff_hz is None else float(cutoff_hz)
        if not (fc >= MIN_CUTOFF_HZ and math.isfinite(fc)):
            raise IgenValueError(f"{source}: the motion's cut-off must be at least {MIN_CUTOFF_HZ:g} Hz (the lower edge "
                                 f"of the band a hand feels; below it the low-pass removes the whole motion), "
                                 f"got {cutoff_hz!r}")
        self.requested_cutoff_hz = fc
        self.cutoff_hz = min(fc, 0.3 * rate)
        sos = butter(FILTER_ORDER, self.cutoff_hz, fs=rate, output="sos")
        filtered = sosfiltfilt(sos, uniform, axis=0, padlen=min(3 * (2 * len(sos) + 1), count - 1))
        spline = make_interp_spline(grid, filtered, k=min(SPLINE_DEGREE, count - 1))
        axes = [PPoly.from_spline((spline.t, spline.c[:, a], spline.k)) for a in range(3)]
        pp = PPoly(np.stack([p.c for p in axes], -1), axes[0].x)
        self._pp, self._dpp = pp, pp.derivative()
        self._breaks = np.ascontiguousarray(pp.x)
        self._c = np.ascontiguousarray(pp.c)
        self._dc = np.ascontiguousarray(self._dpp.c)
        self.grid_rate_hz = rate
        # white noise gives var(x_i - (x_i-1 + x_i+1)/2) = 1.5 sigma^2; the motion's own curvature adds
        # to it, so this is an upper bound on the sensor's noise (rad/s rms per axis)
        d2 = uniform[1:-1] - 0.5 * (uniform[:-2] + uniform[2:])
        self.noise_rad_s = (1.4826 * np.median(np.abs(d2), axis=0) / math.sqrt(1.5)).tolist()
        # what the low-pass kept of the log's motion (a cut-off below the hand's band removes most of it)
        raw_rms = float(np.sqrt(np.mean(uniform ** 2)))
        self.rms_kept = float(np.sqrt(np.mean(filtered ** 2))) / raw_rms if raw_rms > 0 else 1.0
        self.samples = int(t.size)

    @classmethod
    def from_csv(cls, path, columns=None, rotation=None, cutoff_hz=None, range_rad_s=None, max_gap_s=None,
                 strict=False):
        """Read a gyroscope log in any layout :mod:`~igen_cli.sim.motion_io` knows, check its samples
        (:func:`~igen_cli.sim.motion_checks.check_samples`: dropped, bridged, warned or refused), rotate
        the sensor's axes to the frame's (``Omega_B = R omega_S``) and smooth it.

        Parameters
        ----------
        path : str or pathlib.Path
            The CSV log.
        columns : str, optional
            Which columns are t, wx, wy, wz (``--motion-columns``); detected from the header if
            None.
        rotation : optional
            The sensor's orientation in the frame (see
            :func:`~igen_cli.sim.motion_io.sensor_rotation`).
        cutoff_hz : float, optional
            Low-pass cut-off [Hz] (default :data:`DEFAULT_CUTOFF_HZ`).
        range_rad_s : float, optional
            The sensor's full scale [rad/s], for clipping detection.
        max_gap_s : float, optional
            The longest gap bridged [s].
        strict : bool, optional
            Refuse any issue instead of repairing it.

        Returns
        -------
        SampledMotion

        Raises
        ------
        igen_cli.errors.IgenError
            An unreadable or unusable log, located by line.
        """
        from .motion_checks import MAX_GAP_S, check_samples
        from .motion_io import read_log, sensor_rotation

        R = None if rotation is None else sensor_rotation(rotation)
        limits.check_file(Path(path), "motion_bytes", "the motion log")
        log = read_log(path, columns=columns)
        limits.check("motion_samples", int(log.t.size), f"{path}: the motion log's length in rows")
        limit = range_rad_s if range_rad_s is not None else log.layout.range_rad_s
        t, omega, issues = check_samples(log.t, log.omega, log.lines, log.source, range_rad_s=limit,
                                         max_gap_s=MAX_GAP_S if max_gap_s is None else max_gap_s, strict=strict)
        if R is not None:
            omega = omega @ R.T
        info = {**log.layout.describe(), "sensor_range_rad_s": limit, "samples_read": int(log.t.size),
                "rotation": None if R is None else R.tolist(), "issues": issues}
        return cls(t, omega, source=log.source, cutoff_hz=cutoff_hz, info=info)

    @property
    def duration(self):
        return self.t1 - self.t0

    def smoothing_warning(self):
        """What the smoothing costs when its cut-off lies inside :data:`HAND_BAND_HZ` (None above it)."""
        lo, hi = HAND_BAND_HZ
        if self.cutoff_hz >= hi:
            return None
        return (f"{self.source}: low-passed at {self.cutoff_hz:.3g} Hz, inside the {lo:g}-{hi:g} Hz band a hand "
                f"feels as inertia: the run renders the smoothed motion ({self.rms_kept:.0%} of the log's rms "
                "rate), not all of this log")

    @property
    def issues(self):
        return self.info.get("issues", [])

    def __call__(self, t):
        if isinstance(t, float) and njit is not None:
            return _pp_eval(t + self.t0, self._breaks, self._c, self._dc)
        t = np.asarray(t, dtype=float) + self.t0
        return self._pp(t), self._dpp(t)

    def describe(self):
        out = {"type": "csv", "path": self.source, "format": self.info.get("format", "array"),
               "samples_from_s": self.t0, "samples_to_s": self.t1, "samples": self.samples,
               "rate_hz": self.grid_rate_hz}
        out.update({k: v for k, v in self.info.items() if k not in ("issues", "format")})
        out["smoothing"] = {
            "method": f"uniform grid at {self.grid_rate_hz:.6g} Hz, zero-phase Butterworth low-pass "
                      f"(order {FILTER_ORDER}, forward-backward), interpolating quintic spline",
            "cutoff_hz": self.cutoff_hz, "requested_cutoff_hz": self.requested_cutoff_hz, "band_kept_99pct_hz": band_kept_hz(self.cutoff_hz, 0.99),
            "band_kept_999pct_hz": band_kept_hz(self.cutoff_hz, 0.999), "rms_kept": self.rms_kept,
            "noise_upper_bound_rad_s": self.noise_rad_s}
        out["issues"] = list(self.issues)
        return out
