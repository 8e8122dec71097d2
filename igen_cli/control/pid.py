"""The one discrete PID (paper, section IV-C): what ``igen tune`` designs, analyses and simulates is
what the bench runs.

``C(z) = kp + ki Ts z/(z-1) + kd (z-1)/((Tf+Ts) z - Tf)``: the backward-Euler form of
``kp + ki/s + kd s/(Tf s + 1)``, output clamped at ``limit`` with conditional integration (while the
output is saturated and the error pushes further into the limit, the integrator holds).

* :class:`PIDGains` -- the gains, their polynomials and transfer function (design and analysis);
* :func:`pid_update` -- ONE sample of ONE loop, compiled (numba); the only implementation of the
  arithmetic. :func:`pid_step` (every motor of the bench, in place) and the loop simulation of
  :mod:`igen_cli.control.loop_design` both call it;
* :class:`Pid` -- the bench's per-motor PID (packed state for the compiled per-tick kernel);
* :class:`DiscretePID` -- the same controller one sample at a time in plain Python: the readable
  reference the tests compare the compiled step with, tick for tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.jitcache import njit

_JIT = dict(cache=True, error_model="numpy", nogil=True)


@dataclass(frozen=True)
class PIDGains:
    """PID with a first-order derivative filter, discrete (backward Euler) at sample time ``Ts``.

    Output in the drive's unit (A for a current drive, V for a voltage drive): ``kp`` per rad,
    ``ki`` per (rad s), ``kd`` s per rad; ``Tf`` the derivative filter's time constant (s)."""

    kp: float
    ki: float
    kd: float
    Tf: float
    Ts: float
    output_limit: float

    def polynomials(self):
        """``C(z) = num/den`` (descending powers of z)."""
        a, tf = self.Tf + self.Ts, self.Tf
        den = np.array([a, -a - tf, tf])                 # (z - 1)(a z - Tf)
        num = self.kp * den + self.ki * self.Ts * np.array([a, -tf, 0.0]) + self.kd * np.array([1.0, -2.0, 1.0])
        return num, den

    def transfer_function(self):
        import control
        num, den = self.polynomials()
        return control.tf(num, den, self.Ts)

    def continuous(self):
        """``kp + ki/s + kd s/(Tf s + 1)`` (python-control), the design the discrete form follows."""
        import control
        s = control.tf("s")
        return self.kp + self.ki / s + self.kd * s / (self.Tf * s + 1)

    def describe(self, unit="A", torque_per_output=None) -> dict:
        """``torque_per_output``: joint N m per unit of output (``eta N K_t`` for a current drive);
        a loop that commands torque multiplies kp, ki, kd and the limit by it (README, igen tune)."""
        return {"kp": self.kp, "ki": self.ki, "kd": self.kd, "derivative_filter_s": self.Tf,
                "sample_time_s": self.Ts, "output_limit": self.output_limit, "output_unit": unit,
                "torque_per_output_Nm": torque_per_output,
                "form": "kp + ki*Ts*z/(z-1) + kd*(z-1)/((Tf+Ts)*z - Tf)  (backward Euler), clamping anti-windup"}


@njit(**_JIT)
def pid_update(e, e_prev, integral, deriv, kp, ki, kd, tf, ts, limit):
    """One sample of one PID (see the module docstring): returns ``(u_clamped, u_unsaturated,
    integral, deriv)``, the new integrator and derivative-filter states (``deriv`` includes ``kd``).
    ``e_prev`` is the previous error. The one copy of the PID's arithmetic."""
    d = (tf * deriv + kd * (e - e_prev)) / (tf + ts)
    ii = integral + ki * ts * e
    u = kp * e + ii + d
    if abs(u) > limit and u * e > 0:
        ii = integral
        u = kp * e + ii + d
    return min(max(u, -limit), limit), u, ii, d


@njit(**_JIT)
def pid_step(e, params, state, dt, first, out):
    """:func:`pid_update` for one tick and every motor, in place on ``state``. The first call takes
    its error as the previous one (no derivative kick).

    ``params (5, n)`` = kp, ki, kd, Tf, limit; ``state (3, n)`` = integrator, derivative term
    (``kd`` included), previous error (packed: each array argument of a compiled call costs time)."""
    kp, ki, kd, tf, limit = params[0], params[1], params[2], params[3], params[4]
    i_state, d_state, e_prev = state[0], state[1], state[2]
    for k in range(e.shape[0]):
        if first:
            e_prev[k] = e[k]
        u, _, i_state[k], d_state[k] = pid_update(e[k], e_prev[k], i_state[k], d_state[k],
                                                  kp[k], ki[k], kd[k], tf[k], dt, limit[k])
        e_prev[k] = e[k]
        out[k] = u


class Pid:
    """Discrete PID per motor (the bench's): :func:`pid_step` on packed gains and state."""

    def __init__(self, kp, ki, kd, tf, dt, limit):
        self.params = np.array(np.broadcast_arrays(kp, ki, kd, tf, limit), dtype=float)
        self.kp, self.ki, self.kd, self.tf, self.limit = self.params     # views
        self.dt = float(dt)
        self.state = np.zeros((3, self.kp.size))
        self.i, self.d, self.e_prev = self.state                         # views
        self.started = False                # the first call takes its error as the previous one

    @classmethod
    def from_gains(cls, gains: PIDGains):
        """One motor's PID (arrays of one) from :class:`PIDGains`."""
        return cls([gains.kp], [gains.ki], [gains.kd], [gains.Tf], gains.Ts, [gains.output_limit])

    def __call__(self, e):
        out = np.empty_like(self.kp)
        pid_step(np.ascontiguousarray(e, dtype=float), self.params, self.state, self.dt, not self.started, out)
        self.started = True
        return out


class DiscretePID:
    """The controller :class:`PIDGains` describes, one sample at a time, in plain Python: the
    readable reference of :func:`pid_update` (``tests/test_control.py`` compares them tick for tick).

    Anti-windup by clamping: while the output is saturated and the error pushes further into the
    limit, the integrator holds. The previous error starts at 0."""

    def __init__(self, gains: PIDGains):
        self.g = gains
        self.reset()

    def reset(self):
        self.integral = 0.0
        self.derivative = 0.0
        self.last_error = 0.0

    def step(self, error: float) -> float:
        g = self.g
        d = (g.Tf * self.derivative + g.kd * (error - self.last_error)) / (g.Tf + g.Ts)
        integral = self.integral + g.ki * g.Ts * error
        u = g.kp * error + integral + d
        if abs(u) > g.output_limit and u * error > 0:
            integral = self.integral
            u = g.kp * error + integral + d
        self.integral, self.derivative, self.last_error = integral, d, error
        return min(max(u, -g.output_limit), g.output_limit)


def shaped_gains(wc, alpha, beta, K, Ts, limit) -> PIDGains:
    """PID with zeros at ``wc/alpha`` (derivative) and ``wc/beta`` (integral), filter pole at
    ``alpha wc``, static gain ``K``: ``K (1 + wi/s)(1 + s/z)/(1 + Tf s)`` in parallel form."""
    Tf, z, wi = 1.0 / (alpha * wc), wc / alpha, wc / beta
    ki = K * wi
    kp = K * (1 + wi / z) - ki * Tf
    kd = K / z - kp * Tf
    return PIDGains(float(kp), float(ki), float(kd), float(Tf), float(Ts), float(limit))
