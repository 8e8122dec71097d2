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

**Cutoff choice** (:func:`select_cutoffs`): the lowest cutoff per motor that keeps every motor inside
its limits (gimbal ``range_deg``, joint speed) with a stated margin, for given scenarios, found by
simulating the full nonlinear model with the washout on (bisection on a common cutoff, then on each
motor's own cutoff with the others fixed).

Public API: :func:`tuning_entries` / :func:`validate_tuning` (the one reader of a device's
``tuning:`` section, located errors), :class:`Washout` (``from_entries``, ``from_tuning``,
``from_device``, the per-motor constructor), :meth:`Washout.restoring` (simulate) and
:attr:`Washout.gains` (the same term as the bench's compiled kernel applies it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..config.schema import Anything, Mapping, Number, SchemaError, String, format_path
from ..errors import IgenError

BUTTERWORTH = 1 / math.sqrt(2)

WASHOUT_SCHEMA = Mapping({
    "order": Number(integer=True, minimum=1, maximum=2, doc="1 or 2: order of the high-pass"),
    "cutoff_hz": Number(positive=True, doc="cutoff frequency of the high-pass"),
    "damping": Number(default=BUTTERWORTH, positive=True, doc="damping ratio (order 2)"),
    "home_deg": Number(default=0.0, doc="angle a gimbal returns to (wheels, order 2: reference angle at t = 0)"),
    "nominal_speed_rpm": Number(default=None, doc="speed a wheel returns to (wheels only; default 0)"),
})
"""A motor's ``washout:`` entry in a device's ``tuning:`` section."""

CONTROLLER_SCHEMA = Mapping({
    "kp": Number(doc="proportional gain, output unit per rad"),
    "ki": Number(default=0.0, doc="integral gain, output unit per (rad s)"),
    "kd": Number(default=0.0, doc="derivative gain, output unit s per rad"),
    "derivative_filter_s": Number(minimum=0.0, doc="time constant Tf of the derivative filter"),
    "sample_time_s": Number(positive=True, doc="loop sample time"),
    "output_limit": Number(positive=True, doc="clamp of the output (drive's current or voltage limit)"),
    "output_unit": String(choices=("A", "V"), doc="A (current drive) or V (voltage drive)"),
    "torque_per_output_Nm": Number(default=None, positive=True,
                                   doc="joint N m per output unit (eta N K_t, current drive): a loop that "
                                       "commands torque multiplies kp, ki, kd and output_limit by it"),
})
MOTOR_TUNING_SCHEMA = Mapping({
    "drive": String(default="current", choices=("current", "voltage"), doc="drive type"),
    "controller": Mapping(CONTROLLER_SCHEMA.fields, default=None, doc="the position PID"),
    "margins": Anything(default=None, doc="informative: worst-configuration margins at design time"),
    "washout": Anything(default=None, doc="the washout (order, cutoff_hz, damping, home_deg | nominal_speed_rpm)"),
})
TUNING_SCHEMA = Mapping({
    "loop_rate_hz": Number(default=None, positive=True, doc="rate the gains were designed for"),
    "sensing_delay_ms": Number(default=None, minimum=0.0, doc="delay the gains were designed for"),
    "scenario": String(default=None, doc="informative: the scenario of the design"),
    "inertia_band_hz": Anything(default=None, doc="informative: band where I(jw) is within 10% of I_a"),
    "motors": Anything(doc="motor name -> {drive, controller, margins, washout}"),
})
"""A device's ``tuning:`` section, as ``igen tune --write`` writes it (README, igen tune)."""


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
            out["nominal_speed_rpm"] = float(self.nominal_rad_s * 30 / np.pi)
        return out


def builtin_name(device):
    """The built-in device name whose shipped file ``device`` was loaded from, else None."""
    from pathlib import Path

    from ..device import builtin_devices
    try:
        here = Path(device.path).resolve()
    except (TypeError, OSError):
        return None
    return next((n for n, p in builtin_devices().items() if Path(p).resolve() == here), None)


def tune_hint(device) -> str:
    """How to get a ``tuning:`` section: a copy for a built-in device (its shipped file stays as
    it is), ``--write`` for the user's own file."""
    name = builtin_name(device)
    if name is not None:
        return (f"run `igen tune {name} --out my-{name}.yaml` first and use my-{name}.yaml "
                f"(the built-in device file is not overwritten)")
    return f"run `igen tune {device.path} --write` (or `--out FILE`) first"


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
                              nominal_rad_s=(w["nominal_speed_rpm"] or 0.0) * math.pi / 30)
        return cls.build(tree, spec)

    @classmethod
    def from_device(cls, device):
        """The washout written by ``igen tune --write`` into the device's ``tuning:`` section."""
        tuning = validate_tuning(device)
        if tuning is None:
            raise IgenError(f"device {device.name} ({device.path}) has no tuning: section; {tune_hint(device)}")
        return cls.from_entries(tuning["motors"], device.tree)

    def restoring(self, q, q_dot, t=None):
        """Accelerations ``(..., n)`` to ADD to eq. (8)'s motor accelerations at state ``(q, q_dot)``.

        ``t`` (s) is needed only by an order-2 washout of a wheel with a non-zero nominal speed
        (its angle reference moves as ``home + v_nom t``)."""
        q, q_dot = np.asarray(q, float), np.asarray(q_dot, float)
        ref = self._q0
        if self._has_ramp:
            if t is None:
                raise IgenError("an order-2 wheel washout with a non-zero nominal speed needs the time t")
            ref = self._q0 + self._ramp * np.asarray(t, float)[..., None]
        return -self._kq * (q - ref) - self._kv * (q_dot - self._v0)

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

    def describe(self) -> dict:
        return {m: f.describe() for m, f in self.filters.items()}


def tuning_entries(tuning_section, tree, doc=None, prefix=("tuning",)) -> dict:
    """A device's raw ``tuning:`` section validated, errors located with ``doc``: the section by
    :data:`TUNING_SCHEMA`, each ``motors.<name>`` (a motor of ``tree``) by :data:`MOTOR_TUNING_SCHEMA`
    (its ``controller`` by :data:`CONTROLLER_SCHEMA`), each ``washout`` by :data:`WASHOUT_SCHEMA`.
    This is the one reader of the section: ``igen simulate --washout``, ``igen run`` and the round
    trip of ``igen tune --write`` all go through it."""
    section = _validate(doc, TUNING_SCHEMA, tuning_section, prefix)
    motors = section["motors"]
    if not isinstance(motors, dict):
        _raise(doc, prefix + ("motors",), "expected a mapping of motor name -> {drive, controller, margins, washout}")
    out = {}
    for name, entry in motors.items():
        path = prefix + ("motors", name)
        if name not in tree.motors:
            _raise(doc, path, f"not a motor of this device; motors are {', '.join(tree.motors)}")
        e = _validate(doc, MOTOR_TUNING_SCHEMA, entry, path)
        if e["washout"] is not None:
            w = _validate(doc, WASHOUT_SCHEMA, e["washout"], path + ("washout",))
            if name not in tree.wheels and w["nominal_speed_rpm"] is not None:
                _raise(doc, path + ("washout", "nominal_speed_rpm"), "a gimbal returns to home_deg, not to a speed")
            e["washout"] = w
        out[name] = e
    return {**section, "motors": out}


def validate_tuning(device):
    """The device's ``tuning:`` section validated by :func:`tuning_entries` (errors located in the
    file), or None when it has none."""
    section = (device.sections or {}).get("tuning")
    if section is None:
        return None
    return tuning_entries(section, device.tree, getattr(device, "doc", None))


def _raise(doc, path, reason):
    if doc is not None:
        raise doc.error(path, reason)
    raise IgenError(f"{format_path(path)}: {reason}")


def _validate(doc, schema, data, path):
    if doc is not None:
        return doc.validate(schema, data, path)
    try:
        return schema.validate(data, path)
    except SchemaError as exc:
        raise IgenError(str(exc)) from None


def default_washout(device, scenario, cutoff_hz=0.1, gimbal_order=2, wheel_order=1, damping=BUTTERWORTH):
    """A washout on every motor: gimbals back to the scenario's initial angles, wheels to its
    wheel speed (an order-2 wheel's angle reference starts at its initial angle: ``q0 + v_nom t``)."""
    q0, dq0 = scenario.initial_state(device.tree)
    spec = {}
    for k, m in enumerate(device.tree.motors):
        wheel = m in device.tree.wheels
        spec[m] = dict(order=wheel_order if wheel else gimbal_order, cutoff_hz=cutoff_hz, damping=damping,
                       home_rad=q0[k], nominal_rad_s=dq0[k] if wheel else 0.0)
    return Washout.build(device.tree, spec)


# --------------------------------------------------------------------------------------------------
# limits and cutoff selection (full nonlinear model)


def limits(device):
    """Per motor ``(range_rad or None, max_speed_rad_s)`` from the device's ``motors:`` section."""
    if not device.actuators:
        raise IgenError(f"device {device.name} has no motors: section (catalogue motors and limits); "
                        "see devices/prototype.yaml")
    out = {}
    for m in device.tree.motors:
        a = device.actuators.get(m)
        if a is None:
            raise IgenError(f"device {device.name}: motor {m} is missing from the motors: section")
        out[m] = (None if m in device.tree.wheels else a.range_rad, a.max_speed_rad_s)
    return out


def utilisation(result, lim, home, margin):
    """Per motor: peak excursion / allowed excursion (<= 1 is inside the limits with the margin).

    Gimbals: ``max(|q - home| / range, |q_dot| / max_speed)``; wheels: ``|q_dot| / max_speed``; the
    allowed value is ``(1 - margin)`` times the limit. A run that stopped early (singular) counts as
    infinitely over.
    """
    out = {}
    for k, m in enumerate(result.device.tree.motors):
        rng, vmax = lim[m]
        u = float(np.abs(result.dq[:, k]).max(initial=0.0)) / vmax
        if rng is not None:
            u = max(u, float(np.abs(result.q[:, k] - home[k]).max(initial=0.0)) / rng)
        out[m] = u / (1.0 - margin) if result.success else math.inf
    return out


@dataclass
class CutoffSelection:
    """What :func:`select_cutoffs` found; ``peaks`` per scenario, per motor, with the washout on."""

    washout: Washout
    margin: float
    feasible: bool
    binding: dict                     # motor -> True if its limit set the cutoff
    peaks: list                       # [{scenario, inertia_ratio, status, motors: {m: {...}}}]
    message: str = ""
    simulations: int = 0


def select_cutoffs(device, scenarios, margin=0.1, f_min_hz=0.02, f_max_hz=5.0, gimbal_order=2, wheel_order=1,
                   damping=BUTTERWORTH, iterations=8, simulate_fn=None) -> CutoffSelection:
    """The lowest washout cutoff per motor that keeps every motor inside its limits with ``margin``
    in every scenario, by simulating the full nonlinear model (eq. 8 plus the washout).

    1. bisection (log scale, ``iterations`` steps) on a cutoff shared by every motor in
       ``[f_min_hz, f_max_hz]``;
    2. for each motor in turn, bisection of its own cutoff below the shared one, the others fixed.

    Feasibility is assumed monotonic in each cutoff (a faster washout moves less); the result is
    checked by a final simulation of every scenario. If even ``f_max_hz`` is not enough, the
    selection is returned with ``feasible=False`` and the peaks at ``f_max_hz``.
    """
    from .simulate import simulate

    simulate_fn = simulate_fn or simulate
    lim = limits(device)
    base = default_washout(device, scenarios[0], f_max_hz, gimbal_order, wheel_order, damping)
    homes = [sc.initial_state(device.tree)[0] for sc in scenarios]
    count = [0]

    def run(wo):
        results = []
        for sc, home in zip(scenarios, homes):
            count[0] += 1
            r = simulate_fn(device, sc, washout=wo)
            results.append((r, utilisation(r, lim, home, margin)))
        return results

    def ok(wo):
        return all(max(u.values()) <= 1.0 for _, u in run(wo))

    def lowest(make, lo, hi):
        """Smallest f in [lo, hi] with ok(make(f)), assuming ok(make(hi))."""
        if ok(make(lo)):
            return lo
        for _ in range(iterations):
            mid = math.sqrt(lo * hi)
            lo, hi = (lo, mid) if ok(make(mid)) else (mid, hi)
        return hi

    motors = device.tree.motors
    if not ok(base):
        final = run(base)
        return CutoffSelection(base, margin, False, {m: True for m in motors}, _peaks(final, scenarios, lim, homes),
                               f"even a {f_max_hz:g} Hz washout leaves a motor outside its limits "
                               f"(margin {margin:.0%}); the motion is too large for this device",
                               count[0])
    f_common = lowest(lambda f: base.with_cutoffs({m: f for m in motors}), f_min_hz, f_max_hz)
    cut = {m: f_common for m in motors}
    binding = {}
    for m in motors:
        f = lowest(lambda f: base.with_cutoffs({**cut, m: f}), f_min_hz, cut[m])
        binding[m] = f > f_min_hz
        cut[m] = f
    wo = base.with_cutoffs(cut)
    final = run(wo)
    feasible = all(max(u.values()) <= 1.0 for _, u in final)
    msg = "" if feasible else "the per-motor refinement broke a limit (feasibility not monotonic); " \
                              "use the shared cutoff"
    if not feasible:
        wo = base.with_cutoffs({m: f_common for m in motors})
        final = run(wo)
        feasible = all(max(u.values()) <= 1.0 for _, u in final)
    return CutoffSelection(wo, margin, feasible, binding, _peaks(final, scenarios, lim, homes), msg, count[0])


def _peaks(results, scenarios, lim, homes):
    out = []
    for (r, u), sc, home in zip(results, scenarios, homes):
        motors = {}
        for k, m in enumerate(r.device.tree.motors):
            rng, vmax = lim[m]
            motors[m] = {"max_excursion_deg": float(np.degrees(np.abs(r.q[:, k] - home[k]).max(initial=0.0))),
                         "range_deg": None if rng is None else float(np.degrees(rng)),
                         "max_speed_rpm": float(np.abs(r.dq[:, k]).max(initial=0.0) * 30 / np.pi),
                         "speed_limit_rpm": float(vmax * 30 / np.pi),
                         "utilisation": u[m]}
        out.append({"scenario": sc.name, "inertia_ratio": sc.inertia_ratio, "status": r.status,
                    "message": r.message, "t_end_s": float(r.t[-1]) if r.t.size else 0.0,
                    "rendering_deviation": r.residuals.get("washout_torque_deviation"), "motors": motors})
    return out


# --------------------------------------------------------------------------------------------------
# rendered inertia


@dataclass
class InertiaResponse:
    """Rendered inertia ``I(j w)`` (3x3 per frequency) against ``I_a``; ``band_hz`` is where the
    relative error ``||I - I_a||_2 / ||I_a||_2`` stays within ``tolerance``."""

    f_hz: np.ndarray
    inertia: np.ndarray          # (nf, 3, 3) complex
    error: np.ndarray            # (nf,) relative error
    tolerance: float
    band_hz: tuple | None        # (low, high) contiguous band containing the highest within-tolerance point
    locked: np.ndarray
    inertia_a: np.ndarray

    def describe(self):
        return {"tolerance": self.tolerance,
                "band_hz": None if self.band_hz is None else [float(self.band_hz[0]), float(self.band_hz[1])],
                "error_at_1hz": float(np.interp(1.0, self.f_hz, self.error)),
                "min_error": float(self.error.min())}


def rendered_inertia(tree, inertia_a, motor_response, f_hz, q=None, tolerance=0.1) -> InertiaResponse:
    """``I(j w) = M11 + M12 diag(G_k(j w)) M12^+ (I_a - M11)`` at configuration ``q`` (home by
    default), with ``G_k`` the per-motor response ``motor_response (nf, n)``: the washout's
    ``H_k`` times the position loop's closed loop ``T_k``. Linearization with velocity terms
    neglected (exact for small motions with the wheels at rest)."""
    from ..model import dynamics

    q = np.zeros(tree.n_motors) if q is None else np.asarray(q, float)
    M = dynamics.mass_matrix(tree, q)
    M11, M12 = M[:3, :3], M[:3, 3:]
    pinv = M12.T @ np.linalg.inv(M12 @ M12.T)
    Ia = np.asarray(inertia_a, float)
    G = np.asarray(motor_response)
    I = M11[None] + np.einsum("ik,fk,kj->fij", M12, G, pinv @ (Ia - M11))
    scale = np.linalg.norm(Ia, 2) if np.any(Ia) else 1.0
    err = np.linalg.norm(I - Ia[None], ord=2, axis=(1, 2)) / scale
    inside = err <= tolerance
    band = None
    if inside.any():
        idx = np.flatnonzero(inside)
        # the band is the contiguous run containing the highest-error-free stretch: take the longest run
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        run = max(runs, key=lambda r: np.log(f_hz[r[-1]] / f_hz[r[0]]) if r.size > 1 else 0.0)
        band = (float(f_hz[run[0]]), float(f_hz[run[-1]]))
    return InertiaResponse(np.asarray(f_hz, float), I, err, tolerance, band, M11, Ia)
