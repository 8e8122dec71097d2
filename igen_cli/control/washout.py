"""The washout (paper, section V): keep gimbals inside their range and wheels inside their speed.

The rendering law (eq. 8) integrates the motor accelerations it needs, so any low-frequency content
of the frame motion makes the gimbals drift to their cable stops (or into gimbal lock) and the wheels
run away in speed. The paper ends by asking for "some form of washout filter"; this is one.

**What it is.** A high-pass ``H_k(s)`` on each motor's *rendering motion*: the motion ``q_r`` the law
asks for becomes ``q = H_k(s) q_r`` (gimbals: the angle about its home; wheels: the speed about its
nominal speed). Multiplying out ``H`` gives a restoring term that is simply *added* to eq. (8)'s
motor accelerations, so the law itself is untouched::

    gimbal, order 2   H = s^2 / (s^2 + 2 z w s + w^2)   q_ddot = q_ddot_r - 2 z w q_dot - w^2 (q - q_home)
    gimbal, order 1   H = s / (s + w)                    q_ddot = q_ddot_r - w q_dot
    wheel,  order 1   H = s / (s + w)  (on the speed)    q_ddot = q_ddot_r - w (q_dot - v_nom)
    wheel,  order 2   H = s^2/(s^2 + 2 z w s + w^2)      q_ddot = q_ddot_r - 2 z w (q_dot - v_nom)
                      (on the speed)                                       - w^2 (q - q_home - v_nom t)

(``w = 2 pi cutoff_hz``, ``z`` the damping.) Order 1 removes constant offsets of the rendering motion,
order 2 also constant-rate drift (a ramp), which is why order 2 is the gimbals' default.

**What it costs.** Linearized about a configuration (velocity terms neglected, e.g. wheels at rest),
the user's torque is ``tau_a = M11 dOmega + M12 q_ddot`` and eq. (8) gives
``q_ddot_r = M12^+ (I_a - M11) dOmega``, so with the washout the user feels

    I(s) = M11 + M12 diag(H_k(s)) M12^+ (I_a - M11)

the device's own (locked) inertia ``M11`` below the cutoffs and ``I_a`` above them
(:func:`rendered_inertia`). The motor position loops multiply each ``H_k`` by their closed-loop
``T_k``, which bounds the band from above (``igen_cli.sim.tune``).

The cutoff choice and the rendered inertia's frequency response are in
:mod:`igen_cli.control.washout_design`; the ``tuning:`` section's reader in :mod:`igen_cli.config.tuning`.

The restoring term exists once, :func:`_restoring` (one line): compiled by numba as the scalar
:func:`restoring_term` the bench's per-tick kernel calls, and run as it is on arrays by
:meth:`Washout.restoring`, numpy broadcasting it over a trajectory for ``simulate``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model.jitcache import njit
from ..config.units import rad_s_to_rpm, rpm_to_rad_s
from ..errors import IgenError, MissingTuningError
from ..config.tuning import BUTTERWORTH, tuning_entries, validate_tuning

__all__ = ["BUTTERWORTH", "MotorWashout", "Washout", "default_washout", "restoring_term"]


def _restoring(q, q_dot, t, kq, kv, q0, v0, ramp):
    """The washout's restoring acceleration of one motor (to ADD to eq. 8's):
    ``-k_q (q - (q_0 + ramp t)) - k_v (q_dot - v_0)``; see the module docstring for the gains."""
    return -kq * (q - (q0 + ramp * t)) - kv * (q_dot - v0)


restoring_term = njit(cache=True, error_model="numpy", nogil=True)(_restoring)
""":func:`_restoring` compiled for scalars (the bench's per-tick kernel)."""


@dataclass(frozen=True)
class MotorWashout:
    """One motor's high-pass (SI). ``kind`` is ``angle`` for a gimbal, ``speed`` for a wheel."""

    motor: str
    kind: str
    order: int
    cutoff_hz: float
    damping: float = BUTTERWORTH
    home_rad: float = 0.0
    nominal_rad_s: float = 0.0

    def __post_init__(self):
        if self.kind not in ("angle", "speed"):
            raise IgenError(f"washout of {self.motor}: kind must be angle or speed, got {self.kind!r}")
        if self.order not in (1, 2):
            raise IgenError(f"washout of {self.motor}: order must be 1 or 2, got {self.order!r}")
        if not (self.cutoff_hz > 0 and math.isfinite(self.cutoff_hz)):
            raise IgenError(f"washout of {self.motor}: cutoff_hz must be positive, got {self.cutoff_hz!r}")
        if not self.damping > 0:
            raise IgenError(f"washout of {self.motor}: damping must be positive, got {self.damping!r}")
        if self.kind == "angle" and self.nominal_rad_s:
            raise IgenError(f"washout of {self.motor}: a gimbal returns to an angle, not to a speed")

    @property
    def omega(self) -> float:
        return 2 * math.pi * self.cutoff_hz

    @property
    def gains(self):
        """``(k_q, k_v)`` of the restoring term ``-k_q (q - q_ref) - k_v (q_dot - v_ref)``."""
        w = self.omega
        if self.order == 1:
            return 0.0, w
        return w * w, 2 * self.damping * w

    def transfer_function(self):
        """``H(s)`` from the rendering motion to the washed-out motion (python-control)."""
        import control

        w = self.omega
        if self.order == 1:
            return control.tf([1.0, 0.0], [1.0, w])
        return control.tf([1.0, 0.0, 0.0], [1.0, 2 * self.damping * w, w * w])

    def response(self, f_hz):
        """``H(j 2 pi f)`` evaluated directly (vectorized)."""
        s = 2j * np.pi * np.asarray(f_hz, float)
        w = self.omega
        return s / (s + w) if self.order == 1 else s * s / (s * s + 2 * self.damping * w * s + w * w)

    def describe(self) -> dict:
        """The ``washout:`` entry as written into a device's ``tuning:`` section (file units)."""
        out = {"order": self.order, "cutoff_hz": float(self.cutoff_hz)}
        if self.order == 2:
            out["damping"] = float(self.damping)
        if self.kind == "angle" or self.order == 2:
            out["home_deg"] = float(np.degrees(self.home_rad))
        if self.kind == "speed":
            out["nominal_speed_rpm"] = float(rad_s_to_rpm(self.nominal_rad_s))
        return out


@dataclass(frozen=True, eq=False)
class Washout:
    """The washout of every motor of a device, as accelerations to add to eq. (8).

    ``motors`` names the device's motors in order; ``filters`` maps a motor name to its
    :class:`MotorWashout` (motors without one get no restoring term).
    """

    motors: tuple
    filters: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "motors", tuple(self.motors))
        unknown = sorted(set(self.filters) - set(self.motors))
        if unknown:
            raise IgenError(f"washout for unknown motor(s) {unknown}; motors are {list(self.motors)}")
        n = len(self.motors)
        kq, kv, q0, v0, ramp = (np.zeros(n) for _ in range(5))
        for k, m in enumerate(self.motors):
            f = self.filters.get(m)
            if f is None:
                continue
            kq[k], kv[k] = f.gains
            q0[k], v0[k] = f.home_rad, f.nominal_rad_s
            ramp[k] = f.nominal_rad_s if (f.kind == "speed" and f.order == 2) else 0.0
        for name, value in dict(kq=kq, kv=kv, q0=q0, v0=v0, ramp=ramp).items():
            value.setflags(write=False)
            object.__setattr__(self, "_" + name, value)
        # once here, not per call: simulate() calls restoring() in its right-hand side
        object.__setattr__(self, "_has_ramp", bool(np.any(ramp)))

    @property
    def gains(self) -> np.ndarray:
        """``(5, n)`` rows ``k_q, k_v, q_ref0, v_ref, ramp`` of the restoring term
        ``-k_q (q - q_ref0 - ramp t) - k_v (q_dot - v_ref)`` (what the bench's compiled kernel applies)."""
        return np.array([self._kq, self._kv, self._q0, self._v0, self._ramp])

    @classmethod
    def build(cls, tree, spec: dict):
        """From ``{motor: dict(order=, cutoff_hz=, damping=, home_rad= | nominal_rad_s=)}`` (SI);
        the kind (angle or speed) comes from the tree: its ``wheels`` are speeds."""
        filters = {}
        for m, p in spec.items():
            if m not in tree.motors:
                raise IgenError(f"washout for unknown motor {m!r}; motors are {list(tree.motors)}")
            filters[m] = MotorWashout(m, "speed" if m in tree.wheels else "angle", int(p["order"]),
                                      float(p["cutoff_hz"]), float(p.get("damping", BUTTERWORTH)),
                                      float(p.get("home_rad", 0.0)), float(p.get("nominal_rad_s", 0.0)))
        return cls(tree.motors, filters)

    @classmethod
    def from_tuning(cls, tuning_section, tree, doc=None, prefix=("tuning",)):
        """From a device's raw ``tuning:`` section (``device.sections['tuning']``): each
        ``motors.<name>.washout`` entry. With ``doc`` (``device.doc``) errors are located in the file."""
        return cls.from_entries(tuning_entries(tuning_section, tree, doc, prefix)["motors"], tree)

    @classmethod
    def from_entries(cls, motors, tree):
        """From the validated ``motors`` of :func:`tuning_entries` (motor -> entry with ``washout``)."""
        spec = {}
        for name, entry in motors.items():
            w = entry["washout"]
            if w is None:
                continue
            spec[name] = dict(order=w["order"], cutoff_hz=w["cutoff_hz"], damping=w["damping"],
                              home_rad=math.radians(w["home_deg"]),
                              nominal_rad_s=rpm_to_rad_s(w["nominal_speed_rpm"] or 0.0))
        return cls.build(tree, spec)

    @classmethod
    def from_device(cls, device):
        """The washout written by ``igen tune --write`` into the device's ``tuning:`` section."""
        tuning = validate_tuning(device)
        if tuning is None:
            raise MissingTuningError(device)
        return cls.from_entries(tuning["motors"], device.tree)

    def restoring(self, q, q_dot, t=None):
        """Accelerations ``(..., n)`` to ADD to eq. (8)'s motor accelerations at state ``(q, q_dot)``.

        ``t`` (s) is needed only by an order-2 washout of a wheel with a non-zero nominal speed
        (its angle reference moves as ``home + v_nom t``)."""
        q, q_dot = np.asarray(q, float), np.asarray(q_dot, float)
        if self._has_ramp:
            if t is None:
                raise IgenError("an order-2 wheel washout with a non-zero nominal speed needs the time t")
            t = np.asarray(t, float)[..., None]
        else:
            t = 0.0
        # _restoring on arrays: a numba vectorize of it cost 0.2 s at every import, cached or not, for
        # ~10 us on a 2k x 4 grid
        return _restoring(q, q_dot, t, self._kq, self._kv, self._q0, self._v0, self._ramp)

    @property
    def active(self) -> bool:
        return bool(self.filters)

    def response(self, f_hz) -> np.ndarray:
        """``H_k(j 2 pi f)`` per motor, shape ``(len(f), n)`` (1 for motors without a washout)."""
        f_hz = np.asarray(f_hz, float)
        out = np.ones(f_hz.shape + (len(self.motors),), complex)
        for k, m in enumerate(self.motors):
            if m in self.filters:
                out[..., k] = self.filters[m].response(f_hz)
        return out

    def with_cutoffs(self, cutoffs: dict):
        """A copy with some motors' cutoffs replaced."""
        from dataclasses import replace
        return Washout(self.motors, {m: replace(f, cutoff_hz=float(cutoffs.get(m, f.cutoff_hz)))
                                     for m, f in self.filters.items()})

    def at_wheel_speeds(self, speeds_rad_s):
        """A copy whose wheels return to ``speeds_rad_s`` (per motor, the run's wheel speeds).

        A tuning's ``nominal_speed_rpm`` is the speed it was designed at; a run at another
        ``--wheel-rpm`` keeps its wheels at the speed it spun them to (a washout still pulling them
        to the design speed would spin a 0-rpm run's wheels up, and brake a 1000-rpm run's to 500).
        """
        from dataclasses import replace
        speeds = np.asarray(speeds_rad_s, float)
        return Washout(self.motors, {m: replace(f, nominal_rad_s=float(speeds[self.motors.index(m)]))
                                     if f.kind == "speed" else f for m, f in self.filters.items()})

    def with_dampings(self, dampings: dict):
        """A copy with some motors' damping ratios replaced (order-2 filters; order 1 has none)."""
        from dataclasses import replace
        return Washout(self.motors, {m: replace(f, damping=float(dampings[m])) if m in dampings and f.order == 2
                                     else f for m, f in self.filters.items()})

    def describe(self) -> dict:
        return {m: f.describe() for m, f in self.filters.items()}


def default_washout(device, scenario, cutoff_hz=0.1, gimbal_order=2, wheel_order=1, damping=BUTTERWORTH):
    """A washout on every motor: gimbals back to the scenario's initial angles, wheels to its
    wheel speed (an order-2 wheel's angle reference starts at its initial angle: ``q0 + v_nom t``;
    the scenario's ``initial_rates_rad_s``, a momentum-matched start, are not part of the nominal)."""
    q0, dq0 = scenario.with_(initial_rates_rad_s={}).initial_state(device.tree)
    spec = {}
    for k, m in enumerate(device.tree.motors):
        wheel = m in device.tree.wheels
        spec[m] = dict(order=wheel_order if wheel else gimbal_order, cutoff_hz=cutoff_hz, damping=damping,
                       home_rad=q0[k], nominal_rad_s=dq0[k] if wheel else 0.0)
    return Washout.build(device.tree, spec)


