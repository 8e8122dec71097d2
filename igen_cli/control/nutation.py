"""The nutation damper of the motor references: designed from the device model (issue 9).

Eq. (8) fixes the torque on the frame and leaves the motors free inside that constraint. With the
frame at rest the free motion keeps the internal angular momentum ``M12(q) q_dot`` constant, and a
spinning wheel makes it gyroscopic: a gimbal rate ``q_dot_1`` tilts the wheel momentum ``h``, which
eq. (8) answers with an acceleration of the other gimbal, and back. Linearised at home this is the
*nutation* mode, undamped (its eigenvalues lie on the imaginary axis), at

    w_n = |a1 . (a2 x h)| / sqrt(det A),     A_ij = a_i . M12[:, j]   (i, j the two gimbals)

(``a_i`` the gimbal axes at home, ``A`` the frame-momentum of a unit gimbal rate about the gimbal
axes). For the DGG, whose gimbals carry only the wheel, that is ``|h| / I_wheel,transverse``: 33.2 Hz
at 1000 rpm; the prototype's gimbal frames make it ``|h| / sqrt(J1 J2)``, 5.08 Hz at 2000 rpm
(:func:`closed_form_hz`). :func:`linearised_hz` is the second route: the eigenvalues of the
numerical Jacobian of eq. (8)'s free reference dynamics ``(q, q_dot) -> (q_dot, q_ddot)`` at home
(the compiled law itself, frame at rest); the two agree (``tests/test_nutation.py``).

A neutral integrator (RK4, :mod:`igen_cli.control.reference`) keeps the mode from growing by itself,
but anything that excites it (gyro noise, the hand, the estimate's lag) leaves the gimbals ringing at
``f_n``, and through the bench it can grow (DGG 1000 rpm x0.5: +0.19/s, diverged at 43-46 s of 600).
The damper adds to each gimbal's reference acceleration

    q_ddot_ref += -c HP2(q_dot_ref)

with ``HP2`` a 2nd-order Butterworth high-pass at ``f_c = f_n / corner_ratio`` (3 by default): at
``f_n`` it passes the rate (gain 0.99, 28 deg of lead), so the mode's rates decay at about ``c``;
in the band felt as inertia it passes nothing (``(f / f_c)^2``), so the rendering law there is
eq. (8) untouched. ``c`` is designed so that the linearised damped reference dynamics (the same
Jacobian, with the filter's states) have the nutation pole at damping ratio ``zeta`` (default 0.02:
a decay time of ``1 / (zeta w_n)``, 0.24 s for the DGG at 1000 rpm); :func:`design` computes it,
one correction of ``c = zeta w_n`` by the achieved ratio.

**Weak inside the band.** Where ``f_c`` falls inside the rendering band (``bench.verdict.in_band_hz``:
the prototype, whose mode is 2.5-5 Hz at 1000-2000 rpm; the DGG below ~450 rpm) a full damper
would change the felt inertia (``zeta`` 0.02 at ``f_n / 1.5``: the prototype's in-band error
doubled on richer motions), so ``c`` is capped (:func:`in_band_cap_per_s`): at no frequency of
the band does the damper change a gimbal's acceleration by more than :data:`IN_BAND_COST` (1 %).
That leaves a damping ratio of about 0.004, enough against the slow growth the bench gives the mode
there (the prototype at 2000 rpm x2.5, seed 1: a 7 Hz vibration growing from 250 s to a 66 %
full-band window at 599 s; at 1000 rpm x1.5 the gimbals rang at 2.7 Hz into their range at 180 s;
both ``ok`` for 600 s with it, and at a lower in-band error).
(Above the band the full damper stands, as measured on the DGG at 500-2000 rpm, and is not
capped: where the corner crosses the band's edge ``c`` steps up about 5x, DGG 445 -> 455 rpm:
0.44 -> 2.1/s, the latter changing a 5 Hz gimbal motion's acceleration by 4.8 %.)

**Off** (the summary's ``bench.nutation`` says why) where there is no mode (wheels at rest, no
gimbal: the flywheel concept) or when ``bench.nutation_damping: off``.

The filter's state lives with the reference (:func:`params`, the ``nut (5, n)`` array that
:func:`igen_cli.control.reference.advance_reference_into` integrates inside its RK4 step): one
definition for the Python and the compiled bench.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.dynamics import mass_matrix

NUT_ROWS = 5
"""Rows of the damper's array: ``[c (1/s), w_c^2 (1/s^2), 2 zeta_f w_c (1/s), x1, x2]`` per motor
(``c = 0``: not damped; ``x1, x2`` the high-pass's state, driven by the motor's reference rate)."""
_BUTTERWORTH = np.sqrt(2.0)        # 2 zeta_f of a 2nd-order Butterworth


def _gimbals(tree):
    return [k for k, m in enumerate(tree.motors) if m not in tree.wheels]


def _speeds(tree, wheel_speed_rad_s):
    return np.array([wheel_speed_rad_s if m in tree.wheels else 0.0 for m in tree.motors], dtype=float)


def closed_form_hz(tree, wheel_speed_rad_s) -> float:
    """The nutation frequency at home, Hz, from the model in closed form (module docstring):
    ``|a1 . (a2 x h)| / (2 pi sqrt(det A))`` over the two gimbals; 0 without two gimbals or with the
    wheels at rest. For more than two gimbals, the largest ``|Im|`` of ``eig(-A^-1 G)``,
    ``G_ij = a_i . (a_j x h)``, of which the two-gimbal formula is the solution."""
    g = _gimbals(tree)
    if len(g) < 2 or wheel_speed_rad_s == 0:
        return 0.0
    n = tree.n_motors
    M12 = mass_matrix(tree, np.zeros(n))[:3, 3:]
    h = M12 @ _speeds(tree, wheel_speed_rad_s)          # the wheels' momentum, frame axes at home
    axes = np.array([_axis(tree, k) for k in g])
    A = axes @ M12[:, g]
    G = np.array([[ai @ np.cross(aj, h) for aj in axes] for ai in axes])
    if len(g) == 2:
        return float(abs(G[0, 1]) / np.sqrt(np.linalg.det(A)) / (2 * np.pi))
    lam = np.linalg.eigvals(-np.linalg.solve(A, G))
    return float(np.max(np.abs(lam.imag)) / (2 * np.pi))


def _axis(tree, k):
    """Motor ``k``'s joint axis at home (frame coordinates): its first joint's."""
    i = int(np.flatnonzero(tree.motor_index == k)[0])
    return tree.axis0[i]


def jacobian(renderer, wheel_speed_rad_s, nut=None, eps=1e-6):
    """The numerical Jacobian of the reference dynamics at home, frame at rest: state
    ``(q, q_dot)`` (and, with ``nut``, the high-pass states ``x1, x2`` of the damped motors), the
    dynamics eq. (8) (``renderer.render_one``) plus ``-c HP2(q_dot)``. Central differences of
    step ``eps`` (the law is quadratic in the rates: exact to rounding there)."""
    tree = renderer.tree
    n = tree.n_motors
    z3 = np.zeros(3)
    c = np.zeros(n) if nut is None else np.asarray(nut[0], float)
    wc2 = np.zeros(n) if nut is None else np.asarray(nut[1], float)
    bw = np.zeros(n) if nut is None else np.asarray(nut[2], float)
    d = np.flatnonzero(c != 0)
    m = d.size

    def f(x):
        q, v = x[:n], x[n:2 * n]
        x1, x2 = x[2 * n:2 * n + m], x[2 * n + m:]
        acc = np.array(renderer.render_one(q, z3, v, z3)[0], dtype=float)
        y = v[d] - wc2[d] * x1 - bw[d] * x2          # HP2(v), = x2'
        acc[d] -= c[d] * y
        return np.concatenate([v, acc, x2, y])

    x0 = np.concatenate([np.zeros(n), _speeds(tree, wheel_speed_rad_s), np.zeros(2 * m)])
    J = np.empty((x0.size, x0.size))
    for j in range(x0.size):
        e = np.zeros(x0.size)
        e[j] = eps
        J[:, j] = (f(x0 + e) - f(x0 - e)) / (2 * eps)
    return J


def _nutation_pole(J):
    """The eigenvalue of ``J`` with the largest imaginary part (the nutation pole), or None."""
    lam = np.linalg.eigvals(J)
    k = int(np.argmax(lam.imag))
    return lam[k] if lam[k].imag > 1e-6 * max(1.0, float(np.max(np.abs(lam)))) else None


def linearised_hz(renderer, wheel_speed_rad_s) -> float:
    """The nutation frequency at home, Hz, as the largest ``|Im|`` of the eigenvalues of eq. (8)'s
    free reference dynamics (:func:`jacobian`, no damper); 0 where there is no oscillatory mode."""
    pole = _nutation_pole(jacobian(renderer, wheel_speed_rad_s))
    return 0.0 if pole is None else float(pole.imag / (2 * np.pi))


def damping_ratio(renderer, wheel_speed_rad_s, nut) -> float:
    """The nutation pole's damping ratio ``-Re / |lambda|`` of the damped reference dynamics
    (:func:`jacobian` with ``nut``), linearised at home."""
    pole = _nutation_pole(jacobian(renderer, wheel_speed_rad_s, nut))
    return float("nan") if pole is None else float(-pole.real / abs(pole))


def params(tree, c_per_s, corner_hz):
    """The damper's ``nut (5, n)`` array (:data:`NUT_ROWS`): ``c`` on the gimbals, the high-pass at
    ``corner_hz``, state zero; ``c_per_s = 0``: all zeros (off: the reference step skips the
    damper's arithmetic)."""
    n = tree.n_motors
    nut = np.zeros((NUT_ROWS, n))
    if c_per_s > 0:
        wc = 2 * np.pi * corner_hz
        for k in _gimbals(tree):
            nut[0, k], nut[1, k], nut[2, k] = c_per_s, wc * wc, _BUTTERWORTH * wc
    return nut


@dataclass(frozen=True)
class NutationDamper:
    """The damper of one run (device, wheel speed, ``bench.nutation_damping``): :attr:`nut` for the
    reference step and :meth:`note` for the summary."""

    nut: np.ndarray
    on: bool
    reason: str
    frequency_hz: float = 0.0
    frequency_linearised_hz: float = 0.0
    corner_hz: float = 0.0
    c_per_s: float = 0.0
    zeta: float = 0.0
    damping_ratio: float = 0.0

    def fresh(self):
        """The array for a new run (state zero)."""
        nut = self.nut.copy()
        nut[3:] = 0.0
        return nut

    def note(self) -> dict:
        """``bench.nutation`` of the run's summary."""
        out = {"damping": "on" if self.on else "off", "reason": self.reason}
        if self.frequency_hz:
            out.update(frequency_hz=self.frequency_hz, frequency_linearised_hz=self.frequency_linearised_hz)
        if self.on:
            out.update(corner_hz=self.corner_hz, c_per_s=self.c_per_s, zeta=self.zeta,
                       damping_ratio_linearised=self.damping_ratio)
        return out


def design(renderer, wheel_speed_rad_s, setting, in_band_hz) -> NutationDamper:
    """The damper for ``renderer``'s device at ``wheel_speed_rad_s`` (rad/s).

    ``setting``: ``bench.nutation_damping`` validated (:func:`igen_cli.config.bench.bench_config`):
    ``{"mode": "auto" | "off", "zeta": .., "corner_ratio": ..}``; ``in_band_hz``: the band felt as
    inertia (``bench.verdict.in_band_hz``), which the high-pass corner must stay above."""
    tree = renderer.tree
    n = tree.n_motors
    off = np.zeros((NUT_ROWS, n))
    zeta, ratio = setting["zeta"], setting["corner_ratio"]
    if wheel_speed_rad_s == 0:
        return NutationDamper(off, False, "wheels at rest: no nutation mode")
    if len(_gimbals(tree)) < 2:
        return NutationDamper(off, False, "fewer than two gimbals: no nutation mode")
    f_cf = closed_form_hz(tree, wheel_speed_rad_s)
    f_lin = linearised_hz(renderer, wheel_speed_rad_s)
    base = dict(frequency_hz=f_cf, frequency_linearised_hz=f_lin)
    if setting["mode"] == "off":
        return NutationDamper(off, False, "bench.nutation_damping: off", **base)
    if f_lin <= 0:
        return NutationDamper(off, False, "no oscillatory mode in the linearised reference dynamics", **base)
    corner = f_lin / ratio
    w = 2 * np.pi * f_lin
    c = zeta * w
    achieved = damping_ratio(renderer, wheel_speed_rad_s, params(tree, c, corner))
    if achieved > 0:          # one correction: the high-pass's lead and gain at f_n
        c *= zeta / achieved
        achieved = damping_ratio(renderer, wheel_speed_rad_s, params(tree, c, corner))
    why = f"designed at {f_lin:.3g} Hz (linearised at home)"
    cap = in_band_cap_per_s(corner, in_band_hz) if corner <= in_band_hz else np.inf
    if c > cap:               # the corner inside the band: a weak damper, its cost there bounded
        c = cap
        achieved = damping_ratio(renderer, wheel_speed_rad_s, params(tree, c, corner))
        why += (f"; its high-pass corner {corner:.3g} Hz lies in the rendering band (<= {in_band_hz:g} Hz): "
                f"weak, c capped at {cap:.3g}/s so that it changes no gimbal's acceleration by more than "
                f"{IN_BAND_COST:.0%} there")
    return NutationDamper(params(tree, c, corner), True, why,
                          corner_hz=corner, c_per_s=c, zeta=zeta, damping_ratio=achieved, **base)


IN_BAND_COST = 0.01
"""The largest relative change of a gimbal's acceleration the damper may make at any frequency of
the rendering band (:func:`in_band_cap_per_s`)."""


def in_band_cap_per_s(corner_hz, in_band_hz) -> float:
    """The largest ``c`` (1/s) whose ``-c HP2(q_dot)`` changes a sinusoidal gimbal motion's
    acceleration by at most :data:`IN_BAND_COST` at every frequency up to ``in_band_hz``: the
    change is ``c |HP2(f)| / (2 pi f)``, largest at the corner (``1 / (sqrt 2 2 pi f_c)``) when it
    lies in the band, else at the band's edge. (:func:`design` caps only a corner inside the band:
    above it the full damper was measured, DGG 500-2000 rpm.)"""
    f = min(corner_hz, in_band_hz)
    x = (f / corner_hz) ** 2
    gain = x / np.sqrt(1.0 + x * x) / (2 * np.pi * f)
    return IN_BAND_COST / gain if gain > 0 else np.inf


def for_bench(renderer, wheel_speed_rad_s, config) -> NutationDamper:
    """The damper of a bench run: :func:`design` with the validated ``bench:`` section ``config``
    (its ``nutation_damping`` and ``verdict.in_band_hz``)."""
    from ..config.bench import BENCH_SCHEMA
    defaults = BENCH_SCHEMA.fields
    setting = config.get("nutation_damping") or defaults["nutation_damping"].validate("auto", ())
    band = (config.get("verdict") or {}).get("in_band_hz", defaults["verdict"].fields["in_band_hz"].default)
    return design(renderer, float(wheel_speed_rad_s), setting, float(band))
