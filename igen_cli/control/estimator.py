"""Omega and dOmega/dt of the frame from the gyro (paper, section IV-C; issue 6).

* :class:`GyroBias` -- the zero-rate offset, averaged at start-up with the device at rest (the
  MPU6050's offset is up to +-20 deg/s, far more than the motions' noise floor) and subtracted from
  then on.
* :class:`OmegaEstimator` -- the interface of an estimator the bench's controller runs each tick:
  ``reset(gyro)`` (hold at a measured rate, derivative zero), ``update(gyro, **inputs) -> (omega,
  omega_dot)``, ``delay_s`` (low-frequency group delay). A model-based estimator (a Kalman filter
  over the frame's dynamics fusing encoders and commanded torques, issue 9) implements the same
  interface and takes its further measurements as keyword inputs.
* :class:`RateFilter` -- today's estimator: a second-order state-variable filter per axis,
  ``x1' = x2``, ``x2' = w^2 (y - x1) - 2 zeta w x2`` (a critically-sampled Butterworth low-pass whose
  second state is the exact derivative of the first), discretized exactly (zero-order hold,
  ``scipy.signal.cont2discrete``) at the loop rate with the newest gyro sample held.
  ``Omega_hat = x1``, ``Omega_dot_hat = x2`` read at unit gain (:func:`ramp_steady_state`). Cut-off
  ``omega_filter_hz`` (50 Hz default), ``zeta = 0.707``: it adds a delay of ``2 zeta / w - dt / 2``
  = 4.0 ms at low frequency (:func:`ramp_steady_state`; plus the sensor's DLPF and the serial line:
  ``sensing_delay_ms``); the derivative's noise grows as
  ``w^1.5`` so the cut-off trades delay against torque noise (``x2`` is what enters eq. 7 through
  ``I_a Omega_dot``). One compiled call per tick (:func:`svf_step`).
"""

from __future__ import annotations

import abc

import numpy as np
from scipy.signal import cont2discrete

from ..model.jitcache import njit
from .gyro_dlpf import dlpf_setting

FILTER_DAMPING = 0.7071
DEFAULT_CUTOFF_HZ = 50.0
"""The rate filter's cut-off where nothing chooses one (``bench.omega_filter_hz`` unset outside a
run: ``igen tune``'s sensing response); a run chooses its own (:mod:`igen_cli.control.rate_loop`)."""


def cutoff_hz(config) -> float:
    """``bench.omega_filter_hz``, or :data:`DEFAULT_CUTOFF_HZ` when unset."""
    c = config.get("omega_filter_hz")
    return DEFAULT_CUTOFF_HZ if c is None else float(c)

_JIT = dict(cache=True, error_model="numpy", nogil=True)


@njit(**_JIT)
def svf_step(x1, x2, y, a11, a12, a21, a22, b1, b2):
    """One exact-discretized step of the state-variable filter (see :class:`RateFilter`), in place."""
    for a in range(3):
        u, v = x1[a], x2[a]
        x1[a] = a11 * u + a12 * v + b1 * y[a]
        x2[a] = a21 * u + a22 * v + b2 * y[a]


def estimate_lag_s(rate_filter, config) -> float:
    """How old the bench's Omega estimate is at low frequency: the rate filter's group delay, the
    sensing delay (line, sampling) and the IMU's DLPF's (the register map's: 1.9 ms at 188 Hz,
    :mod:`igen_cli.control.gyro_dlpf`). The bench predicts Omega forward by this
    (``bench.omega_lead_ms``, :mod:`igen_cli.control.reference`)."""
    return (rate_filter.delay_s + config["sensing_delay_ms"] * 1e-3
            + dlpf_setting(config["imu"]["dlpf_hz"]).delay_s)


def omega_lead_s(rate_filter, config, spinning=True) -> float:
    """The lead the bench's law uses: ``bench.omega_lead_ms``; when unset, :func:`estimate_lag_s` for a
    run that spins its flywheels (``spinning``) and 0 for one that does not.

    Why not lead a run without wheel momentum (issue 9, the 0-rpm gimbal drift): the lead exists for
    the gyroscopic terms, whose cancellation turns the estimate's lag into a torque error ``|h|
    |Omega_dot| lag`` (:mod:`igen_cli.control.reference`); with the wheels at rest there is no ``h``
    and the lead buys nothing (prototype 0 rpm x0.5, 60 s: 1.46 % in band with it, 1.42 % without).
    What it costs there: ``Omega + lead Omega_dot`` is no longer the integral of the ``Omega_dot``
    the law also gets, and eq. (8)'s gimbal orbit is only neutrally stable, so the inconsistency
    slides it every period (reduced model, ``tests/test_orbit_drift.py``: 2.4 deg a period with the
    lead, 0.37 without; the prototype at 0 rpm x0.5, 600 s, seed 0: gimbal 2 at its range at 52.8 s
    with the lead, 420 s without; docs/explanation/estimation.md). The filtered estimate without
    lead is consistent (the rate filter's second state is the exact derivative of its first),
    merely late, and a consistent late input moves the orbit along itself, not across.
    """
    lead = config.get("omega_lead_ms")
    if lead is not None:
        return lead * 1e-3
    return estimate_lag_s(rate_filter, config) if spinning else 0.0


def sensing_response(config, dt, f_hz, spinning=True) -> np.ndarray:
    """``Omega_used / Omega`` at ``f_hz`` as the bench's law sees the frame's rate: the IMU's DLPF
    (:mod:`igen_cli.control.gyro_dlpf`: first order, then its dead time), the sensing delay, the rate filter (:class:`RateFilter`), and the
    lead :func:`omega_lead_s` (``1 + s lead``): what bounds the rendered inertia from above besides
    the loops (``igen tune``'s band). ``spinning``: the run spins its flywheels (the lead's default
    depends on it, :func:`omega_lead_s`)."""
    s = 2j * np.pi * np.asarray(f_hz, float)
    f = RateFilter(cutoff_hz(config), dt)
    w = 2 * np.pi * cutoff_hz(config)
    # the discrete filter trails its newest (held) sample by 2 zeta / w - dt / 2 (RateFilter.delay_s)
    svf = w * w / (s * s + 2 * FILTER_DAMPING * w * s + w * w) * np.exp(s * (2 * FILTER_DAMPING / w - f.delay_s))
    st = dlpf_setting(config["imu"]["dlpf_hz"])
    dlpf = np.exp(-s * st.dead_time_s) / (1.0 + s * st.tau_s)
    return dlpf * np.exp(-s * config["sensing_delay_ms"] * 1e-3) * svf * (1.0 + s * omega_lead_s(f, config, spinning))


class GyroBias:
    """The gyro's zero-rate offset: the running mean of the samples given to :meth:`add`."""

    def __init__(self):
        self._sum = np.zeros(3)
        self._n = 0
        self.bias = np.zeros(3)

    def add(self, gyro):
        """One more sample taken at rest; returns the updated bias."""
        self._sum += gyro
        self._n += 1
        self.bias = self._sum / self._n
        return self.bias


class OmegaEstimator(abc.ABC):
    """What the bench's controller asks of an Omega / dOmega/dt estimator (see the module docstring).
    ``omega`` and ``omega_dot`` are the current estimates (3-vectors, rad/s and rad/s^2)."""

    delay_s: float = 0.0
    omega: np.ndarray
    omega_dot: np.ndarray

    @abc.abstractmethod
    def reset(self, gyro):
        """Restart at the bias-corrected rate ``gyro``, derivative zero."""

    @abc.abstractmethod
    def update(self, gyro, **inputs):
        """One tick with the newest bias-corrected gyro sample; returns ``(omega, omega_dot)``."""


def ramp_steady_state(Ad, Bd, dt) -> tuple:
    """``(lag_s, derivative_gain)`` of the discretized state-variable filter ``x_{k+1} = Ad x_k + Bd y_k``
    in steady state under a unit ramp ``y_k = k dt``: how far ``x1`` (after the step that took
    ``y_k``) trails its newest sample, and the gain of ``x2`` at low frequency.

    Neither is the continuous filter's: the step advances the state a whole period under the
    *held* newest sample, so ``x1`` trails that sample by ``2 zeta / w - dt / 2`` (4.0 ms at 50 Hz and
    1 kHz, not 4.5 ms: measured on the simulated bench's log, Omega_hat trails the bias-corrected gyro
    by 4.002 ms at 0.4 Hz); and ``x2``, the exact derivative of ``x1`` under the held input, is sampled
    at the end of each hold, where the ripple the staircase puts on it is below its mean:
    ``g = 1 - (w dt)^2 / 12 + ...`` (0.99179 at 50 Hz and 1 kHz: Omega_dot read 0.82 % low at every
    frequency the hand moves at). The steady state ``x_k = a + b k`` gives ``b = (I - Ad)^-1 Bd dt``
    (``= [dt, 0]``: x1 follows the ramp) and ``a = (Ad - I)^-1 b``; after the step that took
    ``y_k = k dt``, ``x1 = (k + 1) dt + a[0]``: lag ``-a[0] - dt``; ``g = a[1]``."""
    eye = np.eye(2)
    b = np.linalg.solve(eye - Ad, Bd) * dt
    a = np.linalg.solve(Ad - eye, b)
    return float(-a[0] - dt), float(a[1])


def ramp_derivative_gain(Ad, Bd, dt) -> float:
    """The low-frequency gain of the filter's sampled derivative (:func:`ramp_steady_state`)."""
    return ramp_steady_state(Ad, Bd, dt)[1]


class RateFilter(OmegaEstimator):
    """Omega and Omega_dot from the bias-corrected gyro: 2nd-order state-variable filter (see module).

    ``Ad, Bd`` are the exact (zero-order hold) discretization of the filter; the state stepped is
    ``(x1, x2 / g)``, ``g`` = :func:`ramp_derivative_gain` (``derivative_gain``), so that
    ``omega_dot`` has unit gain at low frequency. Without that, Omega_dot enters eq. (8) 0.82 % low
    (50 Hz, 1 kHz), and along the paper's motion the prototype at 0 rpm and 0.5 I_t, whose gimbals
    follow a neutrally stable periodic path (no wheel momentum holds them), slid along it by 3 deg
    a period (2.5 s) until gimbal 2 left its 60 deg range at 16.7 s (issue 9; with unit gain the same
    replayed inputs move it 0.2 deg a period). ``delay_s`` is the lag :func:`ramp_steady_state`
    finds, ``2 zeta / w - dt / 2`` (4.0 ms at 50 Hz, 1 kHz; it was taken as ``2 zeta / w``, 4.5 ms,
    and the default Omega lead led by 0.5 ms too much: DGG at 2000 rpm, 60 s, in band 15 -> 11 %
    at 0.5 I_t, 7.6 -> 5.6 % at 1 I_t)."""

    def __init__(self, cutoff_hz, dt, zeta=FILTER_DAMPING):
        self.cutoff_hz = float(cutoff_hz)
        w = 2 * np.pi * cutoff_hz
        A = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
        Bc = np.array([[0.0], [w * w]])
        Ad, Bd, *_ = cont2discrete((A, Bc, np.eye(2), np.zeros((2, 1))), dt, method="zoh")
        self.Ad, self.Bd = Ad, Bd[:, 0]
        self.delay_s, self.derivative_gain = ramp_steady_state(self.Ad, self.Bd, dt)
        g = self.derivative_gain
        # the state stepped is (x1, x2 / g): the same filter, its derivative read at unit gain
        S, Si = np.diag([1.0, 1.0 / g]), np.diag([1.0, g])
        self._a = tuple(float(v) for v in (S @ self.Ad @ Si).ravel())
        self._b = tuple(float(v) for v in S @ self.Bd)
        self.x1 = np.zeros(3)
        self.x2 = np.zeros(3)

    @property
    def omega(self):
        return self.x1

    @property
    def omega_dot(self):
        return self.x2

    def reset(self, gyro):
        self.x1 = np.array(gyro, dtype=float)
        self.x2 = np.zeros(3)

    def update(self, gyro, **inputs):
        """One step with the newest sample ``gyro``; returns ``(x1, x2)`` (updated in place)."""
        svf_step(self.x1, self.x2, gyro, *self._a, *self._b)
        return self.x1, self.x2

    def warmup(self):
        """Load the compiled step now (numba loads it from its cache on the first call), on scratch copies."""
        svf_step(np.zeros(3), np.zeros(3), np.zeros(3), *self._a, *self._b)
        return self
