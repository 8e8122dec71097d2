"""Washout design (paper, section V): the cutoff search and the rendered inertia's frequency response.

**Cost of a washout.** Linearized about a configuration (velocity terms neglected, e.g. wheels at
rest), the user's torque is ``tau_a = M11 dOmega + M12 q_ddot`` and eq. (8) gives
``q_ddot_r = M12^+ (I_a - M11) dOmega``, so with the washout ``H_k`` the user feels

    I(s) = M11 + M12 diag(H_k(s)) M12^+ (I_a - M11)

the device's own (locked) inertia ``M11`` below the cutoffs and ``I_a`` above them
(:func:`rendered_inertia`). The motor position loops multiply each ``H_k`` by their closed-loop
``T_k``, which bounds the band from above (:mod:`igen_cli.control.loop_design`).

**Cutoff choice** (:func:`select_cutoffs`): the lowest cutoff per motor that keeps every motor inside
its limits (gimbal ``range_deg``, joint speed) with a stated margin, for given scenarios, found by
simulating the full nonlinear model with the washout on (bisection on a common cutoff, then on each
motor's own cutoff with the others fixed). The simulation is passed in (``simulate_fn``, normally
:func:`igen_cli.sim.simulate.simulate`): control sits below sim in the rings (docs/architecture.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config.units import rad_s_to_rpm
from ..errors import IgenError
from ..model import dynamics
from .washout import BUTTERWORTH, Washout, default_washout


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
    peaks = _excursions(result.q, result.dq, result.device.tree.motors, lim, home, margin)
    return {m: u if result.success else math.inf for m, u in peaks.items()}


def _excursions(q, dq, motors, lim, home, margin):
    """:func:`utilisation`'s per motor peaks over the samples ``q, dq (T, n)``, whatever the run's status."""
    out = {}
    for k, m in enumerate(motors):
        rng, vmax = lim[m]
        u = float(np.abs(dq[:, k]).max(initial=0.0)) / vmax
        if rng is not None:
            u = max(u, float(np.abs(q[:, k] - home[k]).max(initial=0.0)) / rng)
        out[m] = u / (1.0 - margin)
    return out


class _GiveUp:
    """A trial's ``give_up(t, q, q_dot)`` (``simulate_fn``'s keyword): True once some motor's peak so
    far exceeds its ``over`` (>= 1: beyond its limit). What the search decides from such a trial is
    then known: it breaks a limit (peaks only grow), and when ``over`` is ``2 - u_ok`` of the last
    feasible neighbour's utilisation, the refinement between them is predicted infeasible too
    (``worth_refining``). Keeps the peaks of the rows seen (``peaks``)."""

    def __init__(self, motors, lim, home, margin, over):
        self.motors, self.lim, self.home, self.margin, self.over = motors, lim, home, margin, over
        self.seen = 0
        self.peaks = {m: 0.0 for m in motors}

    def __call__(self, t, q, dq):
        new = _excursions(q[self.seen:], dq[self.seen:], self.motors, self.lim, self.home, self.margin)
        self.seen = t.size
        self.peaks = {m: max(self.peaks[m], u) for m, u in new.items()}
        return any(self.peaks[m] > self.over[m] for m in self.motors)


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
                   damping=BUTTERWORTH, iterations=8, simulate_fn=None, progress=None) -> CutoffSelection:
    """The lowest washout cutoff per motor that keeps every motor inside its limits with ``margin``
    in every scenario, by simulating the full nonlinear model (eq. 8 plus the washout).

    1. bisection (log scale, ``iterations`` steps) on a cutoff shared by every motor in
       ``[f_min_hz, f_max_hz]``;
    2. for each motor in turn, bisection of its own cutoff below the shared one, the others fixed.

    Feasibility is assumed monotonic in each cutoff (a faster washout moves less); the result is
    checked by a final simulation of every scenario. If even ``f_max_hz`` is not enough, the
    selection is returned with ``feasible=False`` and the peaks at ``f_max_hz``.

    ``progress(done, expected)`` after every simulation (``expected`` is the usual count,
    ``(2 + iterations) (1 + n_motors) + 1`` per scenario; an early exit needs fewer).
    """
    if simulate_fn is None:
        raise IgenError("select_cutoffs needs simulate_fn (igen_cli.sim.simulate.simulate)")
    lim = limits(device)
    base = default_washout(device, scenarios[0], f_max_hz, gimbal_order, wheel_order, damping)
    homes = [sc.initial_state(device.tree)[0] for sc in scenarios]
    count = [0]
    expected = ((2 + iterations) * (1 + device.tree.n_motors) + 2) * len(scenarios)

    def run(wo):
        results = []
        for sc, home in zip(scenarios, homes):
            count[0] += 1
            r = simulate_fn(device, sc, washout=wo)
            if progress:
                progress(count[0], expected)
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
                         "max_speed_rpm": float(rad_s_to_rpm(np.abs(r.dq[:, k]).max(initial=0.0))),
                         "speed_limit_rpm": float(rad_s_to_rpm(vmax)),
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


# --------------------------------------------------------------------------------------------------
# design for one motion (igen simulate --washout auto)


def matched_start(device, scenario) -> dict:
    """Initial motor rates (motor -> rad/s, added to the wheels' speed) that give the device at
    ``t = 0`` the angular momentum of the rendered body already moving with the log's first rate:
    ``M12 dq = (I_a - M11) Omega(0)`` (minimum norm, at the initial angles).

    Why: eq. (8) matches the torques, ``d/dt h_device = d/dt (I_a Omega)`` (eq. 5 = eq. 7), so any
    momentum offset at the start stays constant in inertial space, and in the hand's frame the motors
    must carry it, rotating with the hand: a drift of the gimbals by ``M12^+ (I_a - M11) Omega(0)``
    in rate, which the washout then spends its range and the band's torque on. A log starts
    mid-motion (the hand was moving before the recording began); starting the motors at rest adds
    exactly that offset (on the prototype with a 0.3 rad/s hand: ~46 deg of gimbal 2 washed out over
    the first seconds). A motion starting at rest gets zeros."""
    tree = device.tree
    q0, _ = scenario.with_(initial_rates_rad_s={}).initial_state(tree)
    w0 = np.asarray(scenario.motion(np.zeros(1))[0], float)[0]   # numpy's evaluation at an array: no compiled
    #                                                                 kernel loaded for one sample (the same value)
    M = dynamics.mass_matrix(tree, q0)
    M11, M12 = M[:3, :3], M[:3, 3:]
    dq = np.linalg.pinv(M12) @ ((np.asarray(scenario.inertia(device), float) - M11) @ w0)
    return {m: float(v) for m, v in zip(tree.motors, dq)}

AUTO_CUTOFFS_HZ = (0.02, 0.035, 0.06, 0.1, 0.17, 0.3, 0.5, 0.8, 1.3)
"""The cutoffs :func:`design_for_motion` tries (log-spaced, below the 0.5-5 Hz band it protects
and up to where a second-order high-pass costs the band's lower edge too much)."""

AUTO_DAMPINGS = (BUTTERWORTH, 0.5, 0.35)
"""The gimbals' damping ratios :func:`design_for_motion` tries at the chosen cutoffs. Why: well
above its cutoff a second-order washout's torque cost is ``|1 - H(j w)| ~ 2 zeta w_c / w`` (its
velocity term ``2 zeta w_c q_dot``), so a lower damping ratio halves the in-band cost at the same
cutoff, at the price of a resonant peak ``1 / (2 zeta)`` near the cutoff (where a hand's motion has
little content) that the candidate's simulation checks against the range."""


def _score(result, used, score_fn):
    """``score_fn(result)`` of a trial inside every limit, else ``inf`` (not scored): no decision of the
    search reads the score of a candidate that breaks a limit, and scoring is most of a trial's
    evaluation (the user's torque along the grid, then the verdict's filters)."""
    if not (result.success and result.t.size > 2 and max(used.values(), default=0.0) <= 1.0):
        return math.inf
    return float(score_fn(result))


@dataclass
class MotionDesign:
    """What :func:`design_for_motion` chose, and every candidate it simulated."""

    washout: Washout
    feasible: bool
    score: float                      # score_fn of the chosen candidate (the verdict's worst ratio: <= 1 is ok)
    candidates: list                  # [{stage, cutoff_hz, motors?, damping?, status, utilisation, score, feasible}]
    message: str = ""
    compute_s: float = 0.0
    initial_rates_rad_s: dict = None  # the momentum-matched start when it rendered better, else {} (at rest)
    band_need: dict = None            # igen_cli.sim.precheck.band_capacity, when the design did not render within
                                      # tolerance (what the motion's band alone asks of the motors), else None
    wheel_speed_rpm: float = None     # the wheel speed the design chose when not the scenario's, else None
    wheel_speeds: list = None         # each speed designed for: [{wheel_speed_rpm, feasible, score, simulations,
                                      # compute_s, message?}] (igen_cli.sim.washout.design_for_motion), else None

    def scenario(self, scenario):
        """``scenario`` with the start (and the wheel speed) the design chose (the caller's final render)."""
        return scenario.with_(initial_rates_rad_s=dict(self.initial_rates_rad_s or {}),
                              wheel_speed_rpm=self.wheel_speed_rpm)

    def describe(self) -> dict:
        """JSON-ready (an infinite score, a run that stopped, is None)."""
        fin = lambda x: x if math.isfinite(x) else None  # noqa: E731
        return {"cutoffs_hz": {m: f.cutoff_hz for m, f in self.washout.filters.items()},
                "matched_start": bool(self.initial_rates_rad_s),
                "initial_rates_rpm": {m: v * 30.0 / math.pi for m, v in (self.initial_rates_rad_s or {}).items()},
                "damping": {m: f.damping for m, f in self.washout.filters.items() if f.order == 2},
                "feasible": self.feasible, "score": fin(self.score), "message": self.message,
                "candidates": [{**c, "score": fin(c["score"]),
                                "utilisation": {m: fin(u) for m, u in c["utilisation"].items()}}
                               for c in self.candidates],
                "simulations": len(self.candidates), "compute_s": self.compute_s,
                "band_need": self.band_need, "wheel_speed_rpm": self.wheel_speed_rpm,
                "wheel_speeds": None if self.wheel_speeds is None else
                [{**w, "score": fin(w["score"])} for w in self.wheel_speeds]}


def design_for_motion(device, scenario, simulate_fn, score_fn, margin=0.0, cutoffs_hz=AUTO_CUTOFFS_HZ,
                      dampings=AUTO_DAMPINGS, gimbal_order=2, wheel_order=1, damping=BUTTERWORTH, progress=None,
                      search_rtol=1e-3, search_atol=1e-5, search_rate_hz=200.0, try_none=True,
                      give_up=True, good_enough=1.0, matched=True) -> MotionDesign:
    """The washout for one motion, by simulating the full nonlinear model (eq. 8 plus the washout)
    along it: every motor inside its limits (with ``margin``) over the whole motion, and among such
    candidates the one that renders eq. (7) best by ``score_fn(result)`` (lower is better;
    :func:`igen_cli.sim.washout.design_for_motion` passes the rendering verdict's worst ratio to its
    tolerance, in band over 0.5-5 Hz).

    The search, each stage starting from the best candidate so far:

    0. no washout (``try_none``; ``simulate_fn`` gets an inactive :class:`Washout`): chosen, and
       the search ends, when eq. 8 alone keeps every motor inside its limits along the whole motion
       (it renders eq. 7 exactly: no washout can do better);
    1. a cutoff shared by every motor, every one of ``cutoffs_hz`` from the highest down (not
       stopping at the first that breaks a limit: feasibility is not monotonic in the cutoff; the
       DGG along a brisk 30-s hand motion breaks gimbal 1's speed at 0.3 Hz and not at 0.17 or
       0.1 Hz, which renders 1.4 % in band against the 8.6 % of the 0.8 Hz kept when the scan
       stopped there; a trial that breaks a limit is given up early, about a quarter of a trial on
       the shared log); none feasible: said after the scan (:func:`igen_cli.sim.washout.design_for_motion`
       then says whether the motion's band alone is beyond the motors);
    2. the gimbals' damping ratio among ``dampings`` (:data:`AUTO_DAMPINGS`: the in-band cost of
       the washout scales with it), once refined between the last feasible ratio and the first not
       (when the motors' utilisations interpolated halfway predict a feasible midpoint);
    3. the wheels' own cutoff (a wheel's speed washout and a gimbal's angle washout cost the band
       differently), then each gimbal's own cutoff, the others fixed: down from the current one
       while feasible and the score improves, then up while it improves (the DGG on the shared log
       scanned its wheel's cutoff down to 0.02 Hz, six candidates each worse than the last);
    3b. when the best so far still scores above ``good_enough`` (the verdict's tolerance: 1) and the
       device has two gimbals, their cutoffs jointly: every pair of ``cutoffs_hz`` not yet tried,
       at the chosen damping and wheel cutoff, then stage 3's scans again from the best pair (the
       wheels' cutoff that suits it may differ). Why: one cutoff at a time misses a pair that only
       works together; the DGG along an unseen 120 s hand motion (0.7 rad/s rms a axis) renders
       within tolerance with gimbal 1 at 0.06-0.17 Hz and gimbal 2 at 0.3-0.8 Hz (5 of the 49
       pairs of 0.06-1.3 Hz, 5.1-6.9 % in band), where each of those cutoffs alone, from the shared
       0.8 Hz, breaks gimbal 1's speed near gimbal lock (docs/real-motions.md, stage 3b).

    Why a scan and not :func:`select_cutoffs`' lowest feasible cutoff: with the singularity-robust
    inverse on, a low cutoff that drifts near gimbal lock stays inside the limits but renders badly
    there, and the band error is not monotonic in the cutoff. Why fast: the candidates are simulated
    at loose tolerances (``search_rtol = 1e-3``: on a 120 s hand motion the prototype's in-band error,
    worst window and peak utilisation agree with rtol 1e-6 to 1e-4 relative, at 0.37 of the time;
    the step is limited by the motion's spline, not the tolerance, below that) on a coarse output
    grid (``search_rate_hz``), without the reference checks (``simulate_fn`` is expected to run
    trials that way: :func:`igen_cli.sim.washout.design_for_motion` passes ``reference_samples=0``),
    and the stages stop early; the caller renders the chosen one at the scenario's own tolerances
    with every check. A candidate outside the limits is not scored (no decision reads its score:
    ``score`` inf), and with ``give_up`` (default) its trial ends as soon as what the search decides
    from it is known (``simulate_fn``'s ``give_up(t, q, q_dot)`` keyword, :class:`_GiveUp`: a motor
    beyond its limit, or beyond ``2 - u_ok`` where a refinement against the feasible neighbour
    ``u_ok`` would be considered; status ``stopped``, ``given_up_at_s``, the peaks up to there): the
    same decisions, hence the same design, as every trial run whole (``give_up=False``,
    ``tests/test_washout_auto_speed.py``). The top common cutoff is always run whole (its peaks are
    the message when nothing is feasible).
    Stage 4, the momentum-matched start, only with ``matched`` (``igen tune`` designs from rest:
    the bench's run starts there).
    ``progress(done, expected)`` after each candidate (``expected`` is an upper bound, lowered as
    stages end early; equal to ``done`` at the end)."""
    import time

    start = time.perf_counter()
    lim = limits(device)
    home = scenario.initial_state(device.tree)[0]
    search = scenario.with_(rtol=max(scenario.rtol, search_rtol), atol=max(scenario.atol, search_atol),
                            rate_hz=min(scenario.rate_hz, search_rate_hz))
    motors = device.tree.motors
    wheels = [m for m in motors if m in device.tree.wheels]
    gimbals = [m for m in motors if m not in device.tree.wheels]
    cutoffs = sorted(float(f) for f in cutoffs_hz)
    nf = len(cutoffs)
    bound = {"none": 1 if try_none else 0, "common": nf, "damping": len(dampings) if gimbals and gimbal_order == 2 else 0,
             "wheels": nf if wheels and gimbals else 0, "gimbals": nf * len(gimbals) if len(gimbals) > 1 else 0,
             "pairs": nf * nf if len(gimbals) == 2 else 0}
    bound["pairs"] += bound["wheels"] + bound["gimbals"] if bound["pairs"] else 0   # stage 3 again after it
    candidates, cache = [], {}

    def report(stage_left=0):
        if progress:
            progress(len(candidates), len(candidates) + stage_left)

    def remaining(*stages):
        return sum(bound[s] for s in stages)

    def trial(wo, sc, over):
        """One candidate's simulation and verdict; ``over`` (None: the whole run): the per-motor
        peaks at which the trial is given up (:class:`_GiveUp`), its peaks then those up to there."""
        watch = None if over is None or not give_up else _GiveUp(motors, lim, home, margin, over)
        r = simulate_fn(device, sc, washout=wo, **({} if watch is None else {"give_up": watch}))
        given_up = r.status == "stopped" and watch is not None
        u = _excursions(r.q, r.dq, motors, lim, home, margin) if given_up else utilisation(r, lim, home, margin)
        err = _score(r, u, score_fn)
        ok = r.success and max(u.values()) <= 1.0 and math.isfinite(err)
        c = {"status": r.status, "utilisation": u, "score": err, "feasible": ok}
        if given_up:
            c["given_up_at_s"] = float(r.t[-1]) if r.t.size else 0.0
        return c

    def limit(c_ok=None):
        """``over`` for a trial whose only use, when it breaks a limit, is that it does: 1 (beyond
        the limit); with ``c_ok``, the feasible neighbour it may be refined against: ``2 - u_ok`` per
        motor, past which ``worth_refining`` says no whatever the rest of the run."""
        if c_ok is None:
            return {m: 1.0 for m in motors}
        return {m: max(1.0, 2.0 - c_ok["utilisation"][m]) + 1e-12 for m in motors}

    def evaluate(wo, stage, left, over=None, **label):
        key = tuple((m, round(f.cutoff_hz, 12), round(f.damping, 12)) for m, f in sorted(wo.filters.items()))
        if key in cache:
            wo_c, c = cache[key]      # a trial given up earlier serves when its peaks say enough
            if c["status"] != "stopped" or (over is not None and any(c["utilisation"][m] > over[m] for m in motors)):
                return wo_c, c
        c = {"stage": stage, **label, **trial(wo, search, over)}
        candidates.append(c)
        cache[key] = (wo, c)
        report(left)
        return wo, c

    best = None

    def consider(wo, c):
        nonlocal best
        if c["feasible"] and (best is None or c["score"] < best[1]["score"]):
            best = (wo, c)

    # 0. no washout at all: eq. 8 exactly, if it keeps every motor inside its limits along the whole
    #    motion nothing renders better (the flywheels along every hand motion measured, the DGG along
    #    one of six synthetic ones; a motion that drifts into a singular configuration stops there,
    #    so the trial is cheap when it fails)
    if try_none:
        wo, c = evaluate(Washout(motors, {}), "none", remaining("common", "damping", "wheels", "gimbals", "pairs"),
                         limit())
        if c["feasible"]:
            report()
            return MotionDesign(wo, True, c["score"], candidates, "no washout needed: eq. 8 exactly keeps every "
                                "motor inside its limits along this motion", time.perf_counter() - start, {})
    # 1. the common cutoff, from the top down
    for i, f in enumerate(reversed(cutoffs)):
        # the top one run whole: when it breaks a limit its peaks are the message's
        wo, c = evaluate(default_washout(device, scenario, f, gimbal_order, wheel_order, damping), "common",
                         nf - 1 - i + remaining("damping", "wheels", "gimbals", "pairs"), None if i == 0 else limit(),
                         cutoff_hz=f)
        consider(wo, c)
    if best is None:
        wo = default_washout(device, scenario, cutoffs[-1], gimbal_order, wheel_order, damping)
        top = [c for c in candidates if c["stage"] == "common"]
        worst = max(top[0]["utilisation"].items(), key=lambda kv: kv[1]) if top else (None, 0)
        report()
        return MotionDesign(wo, False, math.inf, candidates,
                            f"no washout cutoff in {cutoffs[0]:g}-{cutoffs[-1]:g} Hz keeps every motor inside its "
                            f"limits along this motion (margin {margin:.0%}; at {cutoffs[-1]:g} Hz {worst[0]} uses "
                            f"{worst[1]:.2g} x its limit)", time.perf_counter() - start, {})
    def worth_refining(c_ok, c_bad):
        """The midpoint between a feasible and an infeasible neighbour, predicted by each motor's
        utilisation interpolated halfway (linear in the log of the cutoff or damping), can be feasible.
        Why: a refinement is a full simulation; on the shared log the DGG's three refinements all
        predicted 1.02-1.2 x a limit and all came out infeasible (1.02-1.41)."""
        return max(0.5 * (c_ok["utilisation"][m] + u) for m, u in c_bad["utilisation"].items()) <= 1.0

    # 2. the gimbals' damping ratio at the chosen cutoffs
    if bound["damping"]:
        chosen = best[0]
        last_ok, last_c = damping, best[1]
        for j, z in enumerate(d for d in dampings if abs(d - damping) > 1e-12):
            wo, c = evaluate(chosen.with_dampings({m: z for m in gimbals}), "damping",
                             bound["damping"] - j + remaining("wheels", "gimbals", "pairs"), limit(last_c), damping=z,
                             motors=gimbals)
            consider(wo, c)
            if not c["feasible"]:       # once between the last feasible ratio and this one
                if worth_refining(last_c, c):
                    z = math.sqrt(last_ok * z)
                    consider(*evaluate(chosen.with_dampings({m: z for m in gimbals}), "damping",
                                       remaining("wheels", "gimbals", "pairs"), limit(), damping=z, motors=gimbals))
                break
            last_ok, last_c = z, c
    # 3. the wheels' own cutoff, then each gimbal's own
    groups = ([("wheels", wheels)] if bound["wheels"] else []) + \
             ([("gimbals", [m]) for m in gimbals] if bound["gimbals"] else [])

    def one_motor_group_at_a_time(after):
        """Stage 3's scans from the best so far (``after``: the stages still to come, for progress)."""
        for k, (stage, group) in enumerate(groups):
            later = nf * (len(groups) - k - 1) + after
            chosen = best[0]
            f0 = chosen.filters[group[0]].cutoff_hz
            i0 = min(range(nf), key=lambda i: abs(math.log(cutoffs[i] / f0)))
            done = 0
            for direction in (-1, +1):        # down while feasible, then up while better
                i = i0 + direction
                last, last_c = best[1]["score"], best[1]
                while 0 <= i < nf:
                    wo = chosen.with_cutoffs({m: cutoffs[i] for m in group})
                    done += 1
                    wo, c = evaluate(wo, stage, max(nf - done, 0) + later, limit(last_c if direction < 0 else None),
                                     cutoff_hz=cutoffs[i], motors=group)
                    consider(wo, c)
                    if not c["feasible"] and direction < 0 and worth_refining(last_c, c):
                        # once between the last feasible cutoff and this one
                        f = math.sqrt(cutoffs[i] * cutoffs[i + 1])
                        done += 1
                        consider(*evaluate(chosen.with_cutoffs({m: f for m in group}), stage,
                                           max(nf - done, 0) + later, limit(), cutoff_hz=f, motors=group))
                    if not c["feasible"] or c["score"] >= last:     # stop where it no longer helps
                        break
                    last, last_c = c["score"], c
                    i += direction

    one_motor_group_at_a_time(bound["pairs"])
    # 3b. both gimbals' cutoffs together, when one at a time did not reach the tolerance; then stage
    #     3's scans again from the best pair (the wheels' cutoff that suits it may differ)
    if bound["pairs"] and not best[1]["score"] <= good_enough:
        chosen, before = best[0], best
        pairs = [(fa, fb) for fa in cutoffs for fb in cutoffs]
        for j, (fa, fb) in enumerate(pairs):
            wo, c = evaluate(chosen.with_cutoffs({gimbals[0]: fa, gimbals[1]: fb}), "pairs",
                             len(pairs) - 1 - j + remaining("wheels", "gimbals"), limit(),
                             cutoffs_hz={gimbals[0]: fa, gimbals[1]: fb})
            consider(wo, c)
        if best is not before:
            one_motor_group_at_a_time(0)
    # 4. the momentum-matched start (matched_start) with the chosen washout: kept if it renders better
    rates = {}
    matched_rates = matched_start(device, scenario) if matched else {}
    if any(abs(v) > 0 for v in matched_rates.values()):
        candidates.append({"stage": "matched_start", **trial(best[0], search.with_(initial_rates_rad_s=matched_rates),
                                                             limit())})
        if candidates[-1]["feasible"] and candidates[-1]["score"] < best[1]["score"]:
            best, rates = (best[0], candidates[-1]), matched_rates
    report()
    return MotionDesign(best[0], True, best[1]["score"], candidates, "", time.perf_counter() - start, rates)
