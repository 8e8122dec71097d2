"""Divergence detected online: a rendering growing without bound stops the bench like any fault.

The paper's open problem (section V) and issue 9: at flywheel speed the closed loop's free motor
dynamics (the nutation mode) can grow until a gimbal hits its speed or range limit. A limit is the
last line of defence; this monitor stops the run earlier, when the growth itself shows.

:class:`DivergenceMonitor` is fed every tick through the loop's ``on_tick`` callback, or at the end of
each block of the compiled loop through ``on_block`` (the same check, naming the same tick; the log
row is written before it runs, so every sample up to the detection is kept) and raises
:class:`RenderingDiverged`, a :class:`~igen_cli.bench.interfaces.BenchFault`: the loop brings the
motors to the safe state in the same tick, as for any other fault.

What it watches, from the start of rendering (phase 2), in blocks of ``block_s`` (0.25 s):

* **torque error** ``|tau_meas - tau_des|`` (rms over the block; ``tau_meas`` = the plant's true
  interaction torque on the simulated bench, else the F/T; skipped without either) *relative to
  the prescribed torque* ``|tau_des|`` (rms over the block, floored at ``rel_floor`` (0.1) of its
  rms so far): ``tau_des`` is eq. 7 at the *estimated* motion, so a hand that moves more
  vigorously raises the error with it (a phone log's last seconds: error and prescribed torque
  both rising at +0.9/s, the relative error flat at 0.3; judged on the true motion the run was
  2.1 % in band), which is no divergence; an error growing while the prescribed torque does not
  is (a hand at rest included: the floor), provided the error itself grows too (at
  ``abs_growth_per_s``, 0.1/s: a steady error under a hand that slows down is no divergence).
  Backstop: the error itself growing over ``long_windows`` (4) windows, 12 s (no hand speeds up
  36-fold), catches an instability that feeds the estimated motion and so raises ``tau_des``
  with it; and
* **gimbal rates** ``|q_dot|`` of the gimbals (rms over the block) *relative to the frame's rate*
  ``|Omega_hat|`` (rms over the block, floored at ``min_rate_rad_s``): a hand that moves more
  vigorously needs faster gimbals, which is no divergence; gimbals speeding up while the hand does
  not is. It fires only once the gimbals' rms rate is above ``gimbal_speed_fraction`` (0.3) of
  their speed limit: on a real motion (a phone log whose vigour rises over the first seconds) the
  ratio also rises, harmlessly, at a few tens of rpm.

  Each fires when, over the last ``window_s`` (3 s), ``log(rms)`` rises along a straight line
  (least squares) faster than ``growth_per_s`` (0.3/s: the nutation mode grew at +0.5/s in the
  issue's measurements; a periodic motion's modulation has no trend) with a fit ``R^2 >= r2_min``
  (0.6), and, for the error, the block's rms is above ``error_factor`` (0.5) times the prescribed
  torque's rms so far (small errors may grow harmlessly from nothing).

* **wheel speed** ``|q_dot - target|`` of the flywheels: fires when it has grown block after block
  over ``window_s`` and, extrapolated linearly, would reach the speed limit within another
  ``window_s`` (a wheel drifting monotonically toward its limit).

A large but steady error (drives saturated: the motors cannot render the inertia) is not a
divergence: the run goes on and the verdict calls it a ``rendering-error`` at the end.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from .interfaces import BenchFault


class RenderingDiverged(BenchFault):
    """The rendering grows without bound (torque error, gimbal rates or a wheel's speed)."""

    code, kind = 20, "rendering-diverged"


@dataclass(frozen=True)
class MonitorSettings:
    block_s: float = 0.25
    window_s: float = 3.0
    growth_per_s: float = 0.3
    r2_min: float = 0.6
    error_factor: float = 0.5
    min_prescribed_Nm: float = 1e-3
    min_rate_rad_s: float = 0.05
    gimbal_speed_fraction: float = 0.3
    rel_floor: float = 0.1
    abs_growth_per_s: float = 0.1
    long_windows: int = 4


def _sq(X):
    """Per row, the sum of squares of ``X (m, k)`` added in column order (elementwise: the same
    numbers whatever the number of rows)."""
    s = X[:, 0] * X[:, 0]
    for c in range(1, X.shape[1]):
        s = s + X[:, c] * X[:, c]
    return s


def _acc(start, values, a, b):
    """``start + values[a] + ... + values[b - 1]`` per column of ``values (m, k)`` from ``start (k,)``,
    added one after the other (as a per-tick sum): ``np.add.accumulate`` adds sequentially along the
    rows (unlike ``sum``'s pairwise reduction), each column the same float additions as a Python
    loop, all the monitor's sums in one call (a fifth of the cost of one call each)."""
    if b <= a:
        return start
    run = np.empty((b - a + 1, values.shape[1]))
    run[0] = start
    run[1:] = values[a:b]
    return np.add.accumulate(run, axis=0)[-1]


def _columns(rows, live, idx):
    """``rows[live][:, idx]``: a view of the rows' columns where the live rows are one run and the
    columns consecutive (a compiled block while rendering), else a copy (fancy indexing, ~15 us a
    1000-row block)."""
    lo, hi = int(live[0]), int(live[-1]) + 1
    if hi - lo == live.size:
        r = rows[lo:hi]
        c0 = idx[0]
        if list(idx) == list(range(c0, c0 + len(idx))):
            return r[:, c0:c0 + len(idx)]
        return r[:, idx]
    return rows[live[:, None], idx]


def _trend(y, dt):
    """Least-squares slope (per second) and R^2 of ``y`` sampled every ``dt``."""
    y = np.asarray(y, float)
    x = np.arange(y.size) * dt
    x = x - x.mean()
    yc = y - y.mean()
    sxx = float(x @ x)
    syy = float(yc @ yc)
    if sxx <= 0 or syy <= 0:
        return 0.0, 0.0
    slope = float(x @ yc) / sxx
    return slope, slope * slope * sxx / syy


class DivergenceMonitor:
    """Online divergence detector (see the module docstring); ``on_tick`` is the loop's callback.

    ``columns``: the log's column names (rows are looked up by name once); ``rate_hz`` the loop
    rate; ``gimbals`` / ``wheels`` motor indices (0-based); ``wheel_target`` (n,) rad/s;
    ``max_speed`` (n,) rad/s; ``measured`` the column prefix of the measured torque (``tau_true_``
    on the simulated bench, ``tau_ft_`` with an F/T, None without one); ``names`` the motor names;
    ``reference`` the columns it is judged against: eq. 7's ``tau_des_`` when rendering, the model's
    eq. 5 ``tau_model_`` in a model check (the video experiment prescribes no torque)."""

    def __init__(self, columns, rate_hz, gimbals, wheels, wheel_target, max_speed, names, measured,
                 settings=MonitorSettings(), reference="tau_des_"):
        self.s = settings
        idx = {c: k for k, c in enumerate(columns)}
        self.i_phase = idx["phase"]
        self.i_des = [idx[f"{reference}{a}"] for a in "xyz"]     # eq. 7, or eq. 5 for a model check
        self.i_meas = [idx[f"{measured}{a}"] for a in "xyz"] if measured else None
        self.i_gim = [idx[f"dq{k + 1}"] for k in gimbals]
        self.i_w = [idx[f"w{a}"] for a in "xyz"]
        self.i_whl = [idx[f"dq{k + 1}"] for k in wheels]
        self.wheel_target = np.asarray([wheel_target[k] for k in wheels], float)
        self.wheel_limit = np.asarray([max_speed[k] for k in wheels], float)
        self.wheel_names = [names[k] for k in wheels]
        self.gimbal_limit = min((float(max_speed[k]) for k in gimbals), default=np.inf)
        self.block_n = max(1, int(round(settings.block_s * rate_hz)))
        self.block_dt = self.block_n / rate_hz
        n_blocks = max(3, int(round(settings.window_s / self.block_dt)))
        self.err = deque(maxlen=n_blocks)
        self.rel = deque(maxlen=n_blocks)          # the error over the block's prescribed torque
        self.err_long = deque(maxlen=settings.long_windows * n_blocks)
        self.gim = deque(maxlen=n_blocks)
        self.whl = deque(maxlen=n_blocks)
        self._k = 0
        self._e2 = self._g2 = self._w2 = self._d2 = 0.0
        self._des2_total = 0.0
        self._n_total = 0
        self._wdev = np.zeros(len(wheels))
        self.fired = None

    def on_tick(self, k, t, row, timing):
        """The Python loop's per-tick callback: :meth:`on_block` of one row (one definition of the
        check; raises the fault)."""
        hit = self.on_block(k, row[None])
        if hit is not None:
            raise hit[1]

    def on_block(self, k0, rows):
        """The check over a block of logged rows ``rows (m, columns)`` (the compiled bench loop's
        block end; ticks ``k0 ..``): ``(row index, RenderingDiverged)`` of the first tick it fires
        at, or None. The same sums as tick by tick, for any partition into blocks: the per-row
        squares are elementwise (``x0 x0 + x1 x1 + ...`` in column order) and the running sums
        are added row after row (Python floats), so the compiled loop's 1000-row
        blocks and the Python loop's one-row blocks fire at the same tick with the same message.
        Costs ~0.3 us a row (12 us a row as a Python call per tick)."""
        live = np.flatnonzero(rows[:, self.i_phase] >= 2)
        if live.size == 0:
            return None
        des = _columns(rows, live, self.i_des)                # the live rows' needed columns only
        # the per-row squares, one column per running sum: des2 (twice: the total and the block's),
        # then e2, then g2 and w2 where there are those
        sq = [_sq(des)]
        if self.i_meas is not None:
            sq.append(_sq(_columns(rows, live, self.i_meas) - des))
        if self.i_gim:
            sq.append(_sq(_columns(rows, live, self.i_gim)))
            sq.append(_sq(_columns(rows, live, self.i_w)))
        sq = np.column_stack([sq[0]] + sq)
        has_e, has_g = self.i_meas is not None, bool(self.i_gim)
        m = live.size
        a = 0
        while a < m:
            b = min(m, a + self.block_n - self._k)          # the rows up to the next block end
            start = [self._des2_total, self._d2]
            if has_e:
                start.append(self._e2)
            if has_g:
                start += [self._g2, self._w2]
            sums = _acc(np.array(start), sq, a, b)
            if b > a:
                self._des2_total, self._d2 = float(sums[0]), float(sums[1])
                j = 2
                if has_e:
                    self._e2 = float(sums[j])
                    j += 1
                if has_g:
                    self._g2, self._w2 = float(sums[j]), float(sums[j + 1])
            self._n_total += b - a
            self._k += b - a
            if self._k < self.block_n:
                return None
            row = rows[live[b - 1]]
            n = self._k
            self._k = 0
            if self.i_whl:
                self.whl.append(np.abs(row[self.i_whl] - self.wheel_target))
            self.err.append(np.sqrt(self._e2 / (3 * n)))
            self.err_long.append(self.err[-1])
            des_total = np.sqrt(self._des2_total / (3 * max(1, self._n_total)))
            self.rel.append(self.err[-1] / max(np.sqrt(self._d2 / (3 * n)), self.s.rel_floor * des_total,
                                               self.s.min_prescribed_Nm))
            g_rms = np.sqrt(self._g2 / (max(1, len(self.i_gim)) * n))
            self.gim.append(g_rms / max(np.sqrt(self._w2 / (3 * n)), self.s.min_rate_rad_s))
            self.gim_rms = g_rms
            self._e2 = self._g2 = self._w2 = self._d2 = 0.0
            try:
                self._check(float(row[0]))
            except RenderingDiverged as exc:
                return int(live[b - 1]), exc
            a = b
        return None

    def _log_trend(self, values):
        """``(slope per second, R^2)`` of ``log(values)``; ``(0, 0)`` until the window is full."""
        if len(values) < values.maxlen:
            return 0.0, 0.0
        return _trend(np.log(np.maximum(np.asarray(values), 1e-12)), self.block_dt)

    def _growth(self, values):
        slope, r2 = self._log_trend(values)
        return slope if (slope > self.s.growth_per_s and r2 >= self.s.r2_min) else None

    def _check(self, t):
        s = self.s
        w = len(self.err) * self.block_dt
        des_rms = max(np.sqrt(self._des2_total / (3 * max(1, self._n_total))), s.min_prescribed_Nm)
        if self.i_meas is not None and self.err[-1] > s.error_factor * des_rms:
            size = (f"{self.err[-1] * 1e3:.1f} mN m rms ({self.err[-1] / des_rms:.1f} x the prescribed "
                    f"{des_rms * 1e3:.1f} mN m) at t = {t:.3f} s")
            g = self._growth(self.rel)
            if g is not None and self._log_trend(self.err)[0] > s.abs_growth_per_s:
                self._fire(f"rendering diverged: the torque error grew at {g:+.2f}/s relative to the prescribed "
                           f"torque over {w:g} s, to {size}", "torque_error", g)
            g = self._growth(self.err_long)
            if g is not None:
                self._fire(f"rendering diverged: the torque error grew at {g:+.2f}/s over "
                           f"{len(self.err_long) * self.block_dt:g} s, to {size}", "torque_error", g)
        if self.i_gim:
            g = self._growth(self.gim)
            if g is not None and self.gim_rms > s.gimbal_speed_fraction * self.gimbal_limit:
                self._fire(f"rendering diverged: the gimbal rates grew at {g:+.2f}/s relative to the hand's "
                           f"rate over {w:g} s, to {self.gim_rms * 30 / np.pi:.0f} rpm rms at t = {t:.3f} s",
                           "gimbal_rates", g)
        if self.i_whl and len(self.whl) == self.whl.maxlen:
            dev = np.array(self.whl)                           # (blocks, wheels)
            rising = np.all(np.diff(dev, axis=0) > 0, axis=0)
            rate = (dev[-1] - dev[0]) / max(w - self.block_dt, 1e-9)
            room = self.wheel_limit - np.abs(self.wheel_target) - dev[-1]
            hits = rising & (rate > 0) & (room < rate * w)
            if np.any(hits):
                j = int(np.argmax(hits))
                self._fire(f"rendering diverged: {self.wheel_names[j]} drifts from its target speed at "
                           f"{rate[j] * 30 / np.pi:.0f} rpm/s ({dev[-1, j] * 30 / np.pi:.0f} rpm off) and would reach its "
                           f"limit within {w:g} s, at t = {t:.3f} s", "wheel_drift", float(rate[j]))

    def _fire(self, message, what, rate):
        self.fired = {"what": what, "rate_per_s": rate, "message": message}
        raise RenderingDiverged(message, what=what)
