"""Motor position loops (paper, section IV-C) and the washout (section V), designed together.

On the paper's bench the motor trajectories of the rendering law (eq. 8) are followed by position
PIDs; the paper blames the vibrations it saw at 0.5 and 2.5 I_t on their tuning. :func:`tune` designs
one loop per motor and the washout, and says why they are good:

1. **Plants** (:mod:`igen_cli.control.plant`): ``P_k(s)`` from the drive command to the joint angle, with the
   load inertia ``M22[k,k]`` sampled over the reachable configurations.
2. **Washout**, by one of two designs (``washout_by``), each simulating the full nonlinear model:
   ``"limits"`` (:func:`igen_cli.control.washout_design.select_cutoffs`), the lowest cutoffs that keep
   every motor inside its limits on the scenario(s), for a prescribed motion whose requirement is a
   band (the rendered inertia within 10 % down to the lowest frequency it can); ``"render"``
   (:func:`igen_cli.sim.washout.design_for_motion`, the design of ``igen simulate --washout auto``),
   the washout (and wheel speed) that renders this motion best by the rendering verdict, inside the
   limits with the same margin, for a recorded motion, which is judged by its own rendering.
   The washed-out trajectory from ``simulate()`` is the loops' *reference*.
3. **PID** per motor (:mod:`igen_cli.control.pid`, designed by :func:`igen_cli.control.loop_design.design_loop`): ``C(z) = kp + ki Ts z/(z-1) + kd (z-1)/((Tf+Ts) z - Tf)`` -- the backward-Euler
   form of ``kp + ki/s + kd s/(Tf s + 1)``, which is exactly what :func:`~igen_cli.control.pid.pid_update` computes each
   sample (with clamping anti-windup at the drive's limit). The loop is
   ``L(z) = C(z) P_zoh(z) z^-m`` with the plant discretized by ``control.c2d(..., 'zoh')`` at the loop
   rate and the sensing delay as ``m`` whole samples (a fractional rest by a 2nd-order Pade before
   the ZOH). The PID's shape is set by a crossover ``wc``: derivative zero at ``wc/alpha``, filter
   pole ``1/Tf = alpha wc``, integral zero at ``wc/beta``, gain so ``|L(wc)| = 1`` at the home
   configuration. The optimizer searches ``(alpha, beta)`` on a grid and bisects ``wc`` for the
   widest closed-loop bandwidth (the smallest over the configurations) that keeps, at *every*
   sampled load inertia, a stable loop with phase margin >= 45 deg and gain margin >= 6 dB (both
   the upper and, for this conditionally stable loop, the lower gain margin), and keeps the drive
   command within its limit when following the reference trajectory. The loop is the bench's:
   feed-forward (short by :data:`~igen_cli.control.loop_design.FEEDFORWARD_SHORTFALL`) plus PID.
   Then :func:`choose_crossover` lowers the common crossover to where the user's torque error,
   tracking plus encoder quantization felt through the hand, is least.
4. **Report**: per motor plant, gains, crossover, margins (worst and nominal; computed by
   ``control.stability_margins`` from the same ``L``), closed-loop bandwidth, step overshoot and
   settling (``control.step_info``), the tracking error on the reference from a sample-by-sample
   simulation of the loop (saturation, anti-windup, delay, and the coupling torques of eq. 6 as a
   disturbance), and the user-torque error it causes (eq. 5 re-evaluated on the tracked motion).
   The rendered inertia's frequency response combines the washout ``H_k`` and the loops' tracking
   ``1 - eps S_k``. The reference is the motion faded in from rest, as the bench's hand makes it.

This module is the orchestration only (:func:`tune`, :class:`TuneResult`, :func:`tuning_section`);
the algorithms live in :mod:`igen_cli.control`, the ``tuning:`` YAML writer in
:mod:`igen_cli.report.tuning_yaml`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config.bench import bench_config, delay_ticks_error
from ..control import joint_observer
from ..control.estimator import sensing_response
from ..control.loop_design import (ALPHAS, BETAS, GAIN_MARGIN_DB, PHASE_MARGIN_DEG,  # noqa: F401 (re-exported)
                                   DiscretePlant, LoopDesign, Margins, Reference, at_crossover, design_loop,
                                   discretize, encoder_noise_torque,
                                   disturbance, feedforward_demand, initial_state, loop_polynomials,
                                   loop_transfer_function, margins, quick_margins, reference, simulate_loop)
from ..control.pid import DiscretePID, PIDGains, shaped_gains  # noqa: F401 (re-exported)
from ..control.plant import MotorPlant, plants
from ..control.washout import BUTTERWORTH, Washout
from ..control.washout_design import CutoffSelection, rendered_inertia, select_cutoffs
from ..errors import IgenError, IgenValueError
from ..model import dynamics
from .simulate import simulate

TORQUE_ERROR_TOLERANCE = 0.10
"""Largest user-torque error the loops' tracking may cause, as a fraction of max|tau_des| (eq. 5)."""


def loop_settings(device):
    """``(loop_rate_hz, sensing_delay_s)`` from the device's ``bench:`` section, read and validated
    by :func:`igen_cli.config.bench.bench_config` (one schema for tune and run: 100-20000 Hz,
    0-10 ms and at most 50 ticks, defaults 1000 Hz and 1 ms; errors located in the file). The gains are designed for
    the rate the bench will run at."""
    cfg = bench_config(device)
    return float(cfg["loop_rate_hz"]), float(cfg["sensing_delay_ms"]) * 1e-3


@dataclass
class TuneResult:
    """Everything ``igen tune`` designed and measured (result object; the command renders it)."""

    device: object
    scenario: object
    loop_rate_hz: float
    delay_s: float
    plants: dict
    loops: dict                         # motor -> LoopDesign
    washout: Washout
    selection: CutoffSelection | None   # washout_by "limits": the cutoff search
    reference: Reference | None
    inertia_response: object | None
    rendered_torque_error: float | None
    inertia_bands: list = field(default_factory=list)   # per scenario: band with loops and washout-only
    message: str = ""
    warnings: list = field(default_factory=list)
    torque_tolerance: float = TORQUE_ERROR_TOLERANCE
    crossover_choice: dict | None = None   # choose_crossover's report: the cap and the predicted errors
    schedule: dict = field(default_factory=dict)   # wheel speed (rpm) -> TuneResult of the loops at it
    rate_filter: dict | None = None     # the rate filter's cut-off for these loops (rate_filter_for)
    design: object | None = None        # washout_by "render": the MotionDesign (igen_cli.sim.washout)
    steering: object | None = None      # the singularity-robust inverse the design rendered with (written)
    washout_by: str = "limits"          # how the washout was designed: limits, render, or given (--use-washout)
    margin: float | None = None         # the washout's margin on the limits
    design_window: tuple | None = None  # perf_counter (start, end) of the render design (its compiling excluded)
    bench_band: dict | None = None      # bench_band_verdict: the bench's verdict on the model along its motion

    @property
    def failures(self) -> list:
        """Why the design is not good enough (empty when it is): margins, washout, the drive command
        at its limit on the reference, the rendered-torque error above :attr:`torque_tolerance`."""
        out = [margin_violation(m, lp) for m, lp in self.loops.items() if not lp.meets_margins]
        for rpm, r in self.schedule.items():
            out += [f"at {rpm:g} rpm: {f}" for f in r.failures]
        if self.selection is not None and not self.selection.feasible:
            out.append(f"washout: {self.selection.message or 'no cutoff keeps the motors inside their limits'}")
        if self.design is not None and not (self.design.feasible and self.design.score <= 1.0):
            out.append(f"washout: {design_said(self.design)}")
        for m, lp in self.loops.items():
            t = lp.tracking
            if t and not lp.current_ok:
                out.append(f"{m}: the drive command reaches {t['max_command']:.3g} {t['unit']} > its "
                           f"{t['command_limit']:.3g} {t['unit']} limit on {t['saturated_fraction']:.1%} of the "
                           f"reference (saturation allowed on none)")
        e = self.rendered_torque_error
        if e is not None and not e <= self.torque_tolerance:
            out.append(f"the loops' tracking error changes the user torque by {e:.1%} of max|tau_des| "
                       f"(x{e:.3g}), above the {self.torque_tolerance:.0%} tolerance")
        return out

    @property
    def success(self) -> bool:
        return not self.failures

    def motor_report(self, m) -> dict:
        lp = self.loops[m]
        return {"plant": lp.plant.describe(),
                "controller": lp.gains.describe(lp.plant.output_unit, _torque_per_output(lp.plant)),
                "design": lp.shape,
                "margins": {"worst": lp.worst.describe(), "nominal": lp.nominal.describe(),
                            "meets": lp.meets_margins, "required": {"phase_margin_deg": PHASE_MARGIN_DEG,
                                                                     "gain_margin_db": GAIN_MARGIN_DB}},
                "tracking": {k: v for k, v in lp.tracking.items() if not k.startswith("_")},
                "washout": self.washout.filters[m].describe() if m in self.washout.filters else None,
                "message": lp.message}

    def summary(self) -> dict:
        from .. import __version__
        out = {"igen_version": __version__, "device": {"name": self.device.name, "path": self.device.path},
               "scenario": self.scenario.describe(self.device), "loop_rate_hz": self.loop_rate_hz,
               "sensing_delay_ms": self.delay_s * 1e3, "success": self.success,
               "motors": {m: self.motor_report(m) for m in self.loops},
               "rendered_torque_error": self.rendered_torque_error,
               "rendered_torque_error_tolerance": self.torque_tolerance,
               "failures": self.failures, "warnings": self.warnings + self.failures}
        if self.crossover_choice is not None:
            out["crossover_choice"] = self.crossover_choice
        if self.rate_filter is not None:
            out["rate_filter"] = self.rate_filter
        if self.schedule:
            out["schedule"] = {f"{rpm:g}": {"motors": {m: r.motor_report(m) for m in r.loops},
                                            "crossover_choice": r.crossover_choice,
                                            "rendered_torque_error": r.rendered_torque_error,
                                            "rate_filter": r.rate_filter,
                                            "bench_verdict_predicted": r.bench_band,
                                            "warnings": r.warnings,
                                            "failures": r.failures} for rpm, r in self.schedule.items()}
        if self.selection is not None:
            out["washout_selection"] = {"margin": self.selection.margin, "feasible": self.selection.feasible,
                                        "binding": self.selection.binding, "message": self.selection.message,
                                        "simulations": self.selection.simulations, "peaks": self.selection.peaks}
        out["washout_by"] = self.washout_by
        if self.bench_band is not None:
            out["bench_verdict_predicted"] = self.bench_band
        if self.design is not None:
            out["washout_design"] = {**self.design.describe(), "margin": self.margin}
        if self.steering is not None:
            out["steering"] = self.steering.describe()
        if self.inertia_response is not None:
            out["rendered_inertia"] = {**self.inertia_response.describe(), "scenarios": self.inertia_bands}
        return out


def rate_filter_for(device, scenario, loops, rate_hz, delay_s):
    """``(bench config, report)``: the device's ``bench:`` section at the design's loop rate and
    delay, with ``omega_filter_hz`` and ``omega_lead_ms`` the cut-off and Omega lead a run of
    ``scenario`` with these ``loops`` would take (:func:`igen_cli.control.rate_loop.choose_cutoff`:
    the same rule as the bench's; a cut-off the section sets is the one choice). Current-drive
    loops only (their gains have a torque equivalent); else the section's settings. ``report``:
    None when not chosen here, else the choice."""
    cfg = {**bench_config(device), "loop_rate_hz": rate_hz, "sensing_delay_ms": delay_s * 1e3}
    if any(lp.plant.drive != "current" for lp in loops.values()):
        return cfg, None
    from ..config.units import rpm_to_rad_s
    from ..control.rate_loop import choose_cutoff
    tree = device.tree
    params = np.array([[lp.gains.kp * g, lp.gains.ki * g, lp.gains.kd * g, lp.gains.Tf, lp.gains.output_limit * g]
                       for lp in (loops[m] for m in tree.motors) for g in [lp.plant.torque_gain]]).T
    speeds = np.array([rpm_to_rad_s(scenario.wheel_speed_rpm) if m in tree.wheels else 0.0 for m in tree.motors])
    cut, choice = choose_cutoff(device, scenario.inertia(device), cfg, speeds, params)
    lead = choice.pop("lead_s")
    # the estimator and the F/T torque loop such a run designs (the same rules:
    # igen_cli.control.model_observer.for_run, igen_cli.control.torque_loop.for_run)
    from ..control import model_observer
    from ..control.torque_loop import for_run
    run_cfg = {**cfg, "omega_filter_hz": cut}
    # the encoder observer's cut-off such a run designs (igen_cli.control.joint_observer.cutoff_for_run)
    obs_cut, obs_choice = joint_observer.cutoff_for_run(
        device, scenario.inertia(device), run_cfg, speeds, params,
        joint_observer.observed_motors(tree, cfg["encoder_observer"]["motors"]), scenario.motion,
        scenario.duration_s, True, lead)
    run_cfg = {**run_cfg, "encoder_observer": {**cfg["encoder_observer"], "cutoff_hz": obs_cut}}
    try:
        mo, est_how, est = model_observer.for_run(device, scenario.inertia(device), run_cfg, speeds, params, lead,
                                                  scenario.motion, scenario.duration_s)
    except IgenError as exc:          # kind: model that these loops leave without an observer
        mo, est_how, est = None, f"NOT met with these loops: {exc}", None
    observer = mo is not None and bool(mo[model_observer.MO_ON])
    estimator = {"kind": "model" if observer else "rate-filter", "chosen_by": est_how,
                 "model_observer": est.describe() if est is not None else None}
    # the observer's estimate is current: the run takes no lead unless the section sets one
    run_lead = 0.0 if observer and cfg.get("omega_lead_ms") is None else lead
    try:
        design, how = for_run(device, scenario.inertia(device), run_cfg, speeds, params, run_lead,
                              mo=mo if observer else None)
    except IgenError as exc:          # a crossover the file sets that these loops leave without margins
        design, how = None, f"NOT met with these loops: {exc}"
    torque = {"on": design is not None, "chosen_by": how, **(design.describe() if design is not None else {})}
    # the returned section keeps the rate filter's lead: the band's sensing response
    # (estimator.sensing_response) models the rate filter, the observer's estimate has less lag
    from ..control.rate_loop import loop_mode_min_hz
    return ({**cfg, "omega_filter_hz": cut, "omega_lead_ms": lead * 1e3},
            {"cutoff_hz": cut, "omega_lead_ms": run_lead * 1e3, **choice, "modes_from_hz": loop_mode_min_hz(1.0 / rate_hz),
             "estimator": estimator, "torque_loop": torque,
             "encoder_observer": {"cutoff_hz": obs_cut, **obs_choice}})


def tune(device, scenario, extra_scenarios=(), drive="current", loop_rate_hz=None, delay_s=None,
         washout=None, margin=0.1, min_cutoff_hz=0.02, max_cutoff_hz=5.0, gimbal_order=2, wheel_order=1,
         damping=BUTTERWORTH, washout_iterations=8, torque_tolerance=TORQUE_ERROR_TOLERANCE,
         progress=None, search_rtol=1e-3, search_atol=1e-5, search_rate_hz=200.0,
         max_crossover_hz=None, washout_on="limited", washout_by="limits", steering=None) -> TuneResult:
    """Design the washout and the position loops of every motor of ``device`` for ``scenario``
    (the washout also keeps the limits in ``extra_scenarios``); see the module docstring.
    ``torque_tolerance``: the largest rendered-torque error (fraction of max|tau_des|) that still
    counts as success.

    ``washout``: a ready :class:`Washout` to use instead of designing one; ``steering`` (a
    :class:`~igen_cli.control.steering.Steering`) the robust inverse its reference renders with.
    ``washout_by``: ``"limits"`` (the lowest cutoffs inside the limits, on ``scenario`` and
    ``extra_scenarios``) or ``"render"`` (the design of ``igen simulate --washout auto`` along
    ``scenario`` alone, with ``margin`` on the limits, the candidates' cutoffs those of
    :data:`~igen_cli.control.washout_design.AUTO_CUTOFFS_HZ` in ``[min_cutoff_hz, max_cutoff_hz]``:
    its wheel speed, when it chose another, becomes the loops' and the file's, and its
    singularity-robust inverse the reference's and the file's ``steering``). Why two: a prescribed
    motion's requirement is a band, a recorded motion is judged by its rendering, and on a recorded
    hand motion the lowest feasible cutoffs render worse than the design that scores the rendering
    (the prototype along a 20 s hand motion at 1.5 x, margin 10 %: ``rendering-error``, 9.5 % in band,
    by ``"limits"``; ``ok``, 4.5 %, by ``"render"``, its wheels at rest; docs/guide/tune.md).
    ``washout_on``: ``"limited"`` keeps the selected washout only on the motors whose limits set
    their cutoff (a washout no limit asks for only costs rendering: on the simulated bench the
    flywheel concept at 500 rpm and I_t rendered 15.5 % in band with 0.02 Hz wheel washouts and
    4.3 % without); ``"all"`` keeps it on every motor (at ``min_cutoff_hz`` where no limit binds).

    ``progress(text, done=None, total=None)``: called at each stage and after each simulation of
    the washout search. The search's simulations run at ``search_rtol``/``search_atol`` (or the
    scenario's, if looser) on a ``search_rate_hz`` output grid: the limits they check are peaks, which
    a 1e-3 tolerance gives to ~1e-4 relative, far better than the margin (on a 120 s hand motion, at
    0.37 of the time of 1e-6; below that the step is set by the motion's spline, not the
    tolerance); the reference the loops are designed on uses the scenario's own tolerances."""
    rate, delay = loop_settings(device)
    rate = loop_rate_hz or rate
    delay = delay if delay_s is None else delay_s
    why = delay_ticks_error(rate, delay * 1e3)
    if why:
        raise IgenValueError(why)
    Ts = 1.0 / rate
    say = progress or (lambda text, done=None, total=None: None)
    if washout_by not in ("limits", "render"):
        raise IgenValueError(f"washout_by must be 'limits' or 'render', got {washout_by!r}")
    why = render_design_error(extra_scenarios, min_cutoff_hz, max_cutoff_hz) \
        if washout is None and washout_by == "render" else None
    if why:
        raise IgenValueError(why)
    ps = plants(device, drive)
    selection = design = design_window = None
    if washout is not None:     # the run's wheel speed, not the one the washout was designed at (as the bench)
        washout = washout.at_wheel_speeds(scenario.initial_state(device.tree)[1])
    elif washout_by == "render":
        import time

        from ..control.steering import Steering
        from ..control.washout_design import AUTO_CUTOFFS_HZ
        from .washout import auto_wheel_speeds, design_for_motion
        say("washout: designing it for this motion by its rendering (nonlinear simulations)")
        steering = Steering.designed(device)
        began = time.perf_counter()
        # from rest, as the bench starts (no momentum-matched start: the loops' reference is faded in)
        design = design_for_motion(device, scenario, steering, margin=margin,
                                   cutoffs_hz=[f for f in AUTO_CUTOFFS_HZ if min_cutoff_hz <= f <= max_cutoff_hz],
                                   gimbal_order=gimbal_order, wheel_order=wheel_order, damping=damping,
                                   wheel_speeds_rpm=auto_wheel_speeds(scenario), matched=False,
                                   search_rtol=search_rtol, search_atol=search_atol, search_rate_hz=search_rate_hz,
                                   progress=lambda done, total: say("washout: simulations", done, total))
        design_window = (began, time.perf_counter())
        washout = design.washout
        if design.wheel_speed_rpm is not None:     # the loops are designed at the speed the washout renders at
            scenario = scenario.with_(wheel_speed_rpm=design.wheel_speed_rpm)
    else:
        say("washout: selecting cutoffs (nonlinear simulations)")
        loose = [sc.with_(rtol=max(sc.rtol, search_rtol), atol=max(sc.atol, search_atol),
                          rate_hz=min(sc.rate_hz, search_rate_hz))
                 for sc in [scenario, *extra_scenarios]]
        selection = select_cutoffs(device, loose, margin, min_cutoff_hz, max_cutoff_hz,
                                   gimbal_order, wheel_order, damping, washout_iterations, simulate_fn=simulate,
                                   progress=lambda done, total: say("washout: simulations", done, total))
        washout = selection.washout
        if washout_on == "limited":
            washout = Washout(washout.motors, {m: f for m, f in washout.filters.items() if selection.binding.get(m)})
    say("reference trajectory")
    # the loops follow what the bench asks of them: the motion faded in from rest, as the bench's
    # hand moves (sim.precheck); the analysed motion's step start rings the gimbals' nutation mode
    # (DGG, paper motion: 600 rad/s^2 of gimbal acceleration against 32 rad/s^2 faded in)
    from .precheck import bench_scenario
    sim = simulate(device, bench_scenario(scenario), washout=washout if washout.active else None, steering=steering)
    warnings = []
    if not sim.success:
        warnings.append(f"reference simulation stopped early: {sim.message}")
    bench_band = bench_band_verdict(device, sim) if washout.active else None
    if bench_band is not None and bench_band.get("said"):
        warnings.append(bench_band["said"])
    ref = reference(sim, Ts) if sim.t.size > 2 else None
    loops = {}
    for k, m in enumerate(device.tree.motors):
        say(f"loop {m}")
        loops[m] = design_loop(ps[m], Ts, delay, ref, k, max_crossover_hz=max_crossover_hz)
    choice = None
    if ref is not None:
        say("loops: crossover (tracking against encoder noise)")
        loops, choice = choose_crossover(device, loops, ref, delay)
    for m, lp in loops.items():
        if lp.message:
            warnings.append(f"{m}: {lp.message}")
    torque_err = None
    if ref is not None:
        torque_err = felt_errors(device, ref, [loops[m].tracking["_trajectory"] for m in device.tree.motors])[1]
    f = np.geomspace(1e-3, 0.45 * rate, 600)
    # the law's input as the bench estimates it (filter, delays, the lead), the washout, the loops;
    # the rate filter's cut-off the bench would choose for these loops (igen_cli.control.rate_loop)
    cfg, rate_filter = rate_filter_for(device, scenario, loops, rate, delay)
    sensed = sensing_response(cfg, Ts, f, spinning=bool(scenario.wheel_speed_rpm))[:, None]
    G = sensed * washout.response(f) * np.stack([loops[m].tracking_response(f) for m in device.tree.motors], -1)
    q0 = scenario.initial_state(device.tree)[0]
    response = rendered_inertia(device.tree, scenario.inertia(device), G, f, q=q0)
    bands = []
    for sc in [scenario, *extra_scenarios]:
        with_loops = rendered_inertia(device.tree, sc.inertia(device), G, f, q=q0)
        alone = rendered_inertia(device.tree, sc.inertia(device), washout.response(f), f, q=q0)
        bands.append({"scenario": sc.name, "inertia_ratio": sc.inertia_ratio,
                      "band_hz": with_loops.describe()["band_hz"], "washout_only_band_hz": alone.describe()["band_hz"]})
    return TuneResult(device, scenario, rate, delay, ps, loops, washout, selection, ref, response, torque_err,
                      inertia_bands=bands, warnings=warnings, torque_tolerance=torque_tolerance,
                      crossover_choice=choice, rate_filter=rate_filter, design=design, steering=steering,
                      washout_by=washout_by if selection is not None or design is not None else "given",
                      margin=margin, design_window=design_window, bench_band=bench_band)


def bench_band_verdict(device, sim):
    """The bench's verdict (``igen run``: in band *below* 5 Hz, where what a washout gives up below
    0.5 Hz counts; :func:`igen_cli.sim.verdict.judge` with the device's tolerance) on the model's
    torque along the bench's motion (``sim``: the reference, faded in, ideal sensing), or None when
    there is nothing to judge. Why: ``igen simulate --washout`` and the design by the rendering judge
    a washout in band over 0.5-5 Hz, the bench below 5 Hz (eq. 9's 0.4 Hz lies there): a tuning can be
    ``ok`` by the first and ``rendering-error`` on the bench (the prototype tuned on a 20 s hand log:
    4.5 % over 0.5-5 Hz; along the bench's motion 7.45 % below 5 Hz and a worst window of 10.13 % in
    the model, 7.62 % and 10.002 % on the simulated bench), and tune says so before the bench does.
    A prediction, not the bench: the reference is eq. 7 along the prescribed motion (the bench's is
    the frame's, moved by a compliant hand), no sensing, loops or F/T; ``worst_window_t_s`` is motion time."""
    from .verdict import device_tolerance, judge, worst_ratio
    if not sim.success or sim.t.size < 3:
        return None
    v = judge(sim.t, sim.tau_a, sim.tau_des, device_tolerance(device), vibration=False)
    tol = v["tolerance"]
    ratio = worst_ratio(v)
    out = {k: v[k] for k in ("in_band_error", "full_band_error", "worst_window_in_band_error",
                             "worst_window_full_band_error", "worst_window_t_s", "ok", "failed")}
    out.update(score=ratio, tolerance={k: tol[k] for k in ("in_band_error", "full_band_error", "in_band_hz")})
    band = (f"the bench judges in band below {tol['in_band_hz']:g} Hz (what the washout gives up there counts, "
            f"below 0.5 Hz too; tolerance {tol['in_band_error'] * 100:g} % in band, {tol['full_band_error'] * 100:g} % "
            "full band, bench.verdict)")
    if not v["ok"]:
        out["said"] = (f"igen run is predicted to report rendering-error: {band}, and along the bench's motion the "
                       f"model renders this tuning outside it ({', '.join(v['failed'])})")
    elif ratio > NEAR_TOLERANCE:
        out["said"] = (f"igen run may report rendering-error: {band}, and along the bench's motion the model "
                       f"renders this tuning at {ratio:.2f} x that tolerance; the bench's sensing and loops added "
                       "0.2-0.6 points where measured")
    return out


NEAR_TOLERANCE = 0.9
"""A predicted bench verdict above this fraction of its tolerance is warned about too: the simulated
bench rendered 0.2-0.6 points worse than the model along its motion (7.45 -> 7.62 %, 19.3 -> 19.9 %)."""


def render_design_error(extra_scenarios, min_cutoff_hz, max_cutoff_hz):
    """Why ``washout_by="render"`` cannot design for these settings, or None (one copy: ``tune`` and
    the CLI, which says it as a usage error before any simulation)."""
    from ..control.washout_design import AUTO_CUTOFFS_HZ
    if extra_scenarios:
        return ("the washout designed by the rendering is for the one motion rendered: the check ratios need "
                "the design by the limits (--washout-by limits)")
    if not any(min_cutoff_hz <= f <= max_cutoff_hz for f in AUTO_CUTOFFS_HZ):
        return (f"the design by the rendering tries the cutoffs {', '.join(f'{f:g}' for f in AUTO_CUTOFFS_HZ)} Hz: "
                f"none lies in {min_cutoff_hz:g}-{max_cutoff_hz:g} Hz")
    return None


def design_said(design) -> str:
    """Why a washout designed by the rendering (:func:`igen_cli.sim.washout.design_for_motion`) is not
    good enough: none inside the limits, or the best renders beyond the verdict's tolerance."""
    if not design.feasible:
        return design.message or "no washout keeps every motor inside its limits along this motion"
    return (f"the best washout found renders this motion at {design.score:.3g} x the rendering verdict's "
            "tolerance (its worst ratio: in band 0.5-5 Hz, full band, worst windows)"
            + (f"; {design.message}" if design.message else ""))


def margin_violation(motor, lp: LoopDesign) -> str:
    """Which of ``lp``'s margins is not met, where, and by how much (one line for ``failures``)."""
    def why(s):
        if not s.stable:
            return "the closed loop is unstable (Nyquist: -1 encircled)"
        out = []
        if s.phase_margin_deg < PHASE_MARGIN_DEG - 1e-6:
            out.append(f"phase margin {s.phase_margin_deg:.1f} deg < {PHASE_MARGIN_DEG:g}")
        if s.upper_gain_margin_db < GAIN_MARGIN_DB - 1e-6:
            out.append(f"upper gain margin {s.upper_gain_margin_db:.1f} dB < {GAIN_MARGIN_DB:g} (the gain may rise "
                       f"only that much)")
        if s.lower_gain_margin_db > -GAIN_MARGIN_DB + 1e-6:
            out.append(f"lower gain margin {s.lower_gain_margin_db:.1f} dB > -{GAIN_MARGIN_DB:g} (the conditionally "
                       f"stable loop goes unstable if its gain falls that much)")
        return "; ".join(out)
    bad = [(s, why(s)) for s in (lp.samples or [lp.worst]) if why(s)]
    s, text = bad[0] if bad else (lp.worst, "")
    return (f"{motor}: margins not met at joint inertia {s.J * 1e3:.4g} g m2 ({len(bad)} of "
            f"{len(lp.samples or [lp.worst])} configurations): {text or 'see margins'}; the design is not valid "
            f"(required PM >= {PHASE_MARGIN_DEG:g} deg, |GM| >= {GAIN_MARGIN_DB:g} dB both ways)")


MIN_CROSSOVER_HZ = 1.0
"""Lowest common loop crossover :func:`choose_crossover` considers."""


def schedule(result: TuneResult, speeds_rpm, progress=None, **options) -> TuneResult:
    """``result`` with its loops re-designed at each wheel speed of ``speeds_rpm`` (its own skipped):
    the same scenario at that speed, ``result``'s washout kept, the other ``options`` of :func:`tune`.
    The bench runs the design nearest its wheel speed
    (:func:`igen_cli.config.tuning.loops_at_wheel_speed`): the wheels' momentum couples the gimbal
    loops gyroscopically, so one design does not hold from rest to 2000 rpm."""
    say = progress or (lambda text, done=None, total=None: None)
    own = float(result.scenario.wheel_speed_rpm)
    for rpm in sorted({float(r) for r in speeds_rpm} - {own}):
        say(f"schedule: loops at {rpm:g} rpm")
        # tune holds the washout's wheels at this speed (Washout.at_wheel_speeds), as the bench does
        result.schedule[rpm] = tune(result.device, result.scenario.with_(wheel_speed_rpm=rpm),
                                    washout=result.washout, steering=result.steering, **options)
    return result


def encoder_noise_sources(device, plants_by_motor) -> dict:
    """Motor -> ``(resolution_rad, observer_hz or None)``: the angle resolution of its encoder,
    ``2 pi / (encoder_counts_per_rev N)`` on the joint side as the bench reads it, and the cut-off of
    the ``bench.encoder_observer`` its PID sees the counts through (None: the raw counts; unset in
    the section: :data:`~igen_cli.control.joint_observer.NOMINAL_CUTOFF_HZ`, the most a run designs,
    so the loops are designed for the most noise the bench lets through)."""
    cfg = bench_config(device)
    cpr = float(cfg["motors"]["encoder_counts_per_rev"])
    obs = cfg["encoder_observer"]
    observed = dict(zip(device.tree.motors, joint_observer.observed_motors(device.tree, obs["motors"])))
    cut = joint_observer.resolved_cutoff_hz(obs["cutoff_hz"])
    return {m: (2 * np.pi / (cpr * p.ratio), cut if observed[m] else None)
            for m, p in plants_by_motor.items()}


def felt_errors(device, ref, trajectories, noise_Nm=()):
    """The loops' predicted error in the user's torque: ``(tracking_rms, tracking_max, noise_rms)``.

    ``trajectories``: per motor the tracked ``(q, dq, ddq)`` (:func:`simulate_loop`); eq. (5)
    re-evaluated on them against the washed-out law's ``tau_a``. ``tracking_rms`` and ``noise_rms``
    are relative to rms(tau_des), as the bench's verdict judges; ``tracking_max`` to max|tau_des|.
    ``noise_Nm``: per motor the rms torque noise the hand feels (independent, added in power)."""
    q = np.stack([t[0] for t in trajectories], -1)
    dq = np.stack([t[1] for t in trajectories], -1)
    ddq = np.stack([t[2] for t in trajectories], -1)
    tau = dynamics.inverse_dynamics(device.tree, q, ref.omega, dq, ref.domega, ddq)[:, :3]
    e = tau - ref.tau_a
    rms_des = max(float(np.sqrt(np.mean(np.sum(ref.tau_des ** 2, axis=1)))), 1e-300)
    max_des = max(float(np.abs(ref.tau_des).max(initial=0.0)), 1e-300)
    noise = float(np.sqrt(np.sum(np.square(noise_Nm)))) if len(noise_Nm) else 0.0
    return (float(np.sqrt(np.mean(np.sum(e ** 2, axis=1)))) / rms_des, float(np.abs(e).max(initial=0.0)) / max_des,
            noise / rms_des)


def choose_crossover(device, loops, ref, delay_s, points=24):
    """Lower the loops' common crossover to where the hand feels the least error (issue 9).

    The widest loops the margins allow track best but feed the encoders' quantization back as torque
    (:func:`~igen_cli.control.loop_design.encoder_noise_torque`, through the encoder observer where
    the bench has one); narrow ones leave the feed-forward's
    model error (:data:`~igen_cli.control.loop_design.FEEDFORWARD_SHORTFALL`) uncorrected. Every
    crossover cap on a log grid from :data:`MIN_CROSSOVER_HZ` to the widest design is tried with each
    motor's PID shape kept; the cap minimizing ``hypot(tracking_rms, noise_rms)``
    (:func:`felt_errors`) among those meeting every margin wins. Returns ``(loops, report)``."""
    motors = device.tree.motors
    sources = encoder_noise_sources(device, {m: lp.plant for m, lp in loops.items()})

    def noise_of(m, g, lp):
        tpo = _torque_per_output(lp.plant)
        if tpo is None:                  # a voltage drive: no static torque per volt to weigh it with
            return 0.0
        return encoder_noise_torque(g, lp.discrete, *sources[m][:1], tpo, observer_hz=sources[m][1])

    def evaluate(cap):
        cands = [at_crossover(loops[m], cap, ref, k, delay_s, report=False) for k, m in enumerate(motors)]
        if not all(c[1] for c in cands):
            return None
        noise = [noise_of(m, c[0], loops[m]) for m, c in zip(motors, cands)]
        tr_rms, tr_max, nz = felt_errors(device, ref, [c[2] for c in cands], noise)
        return {"crossover_cap_hz": float(cap), "tracking_rms_error": tr_rms, "tracking_max_error": tr_max,
                "encoder_noise_rms_error": nz, "predicted_rms_error": float(np.hypot(tr_rms, nz))}

    widest = max(lp.shape["crossover_design_hz"] for lp in loops.values())
    base = evaluate(widest)
    tried = [r for r in (evaluate(c) for c in np.geomspace(min(MIN_CROSSOVER_HZ, widest), widest, points)) if r]
    best = min(tried + ([base] if base else []), key=lambda r: r["predicted_rms_error"])
    report = {**best, "widest": base,
              "encoders": {m: {"resolution_rad": r, "observer_hz": o} for m, (r, o) in sources.items()}}
    if base is not None and best is base:
        return loops, report
    chosen = {m: at_crossover(loops[m], best["crossover_cap_hz"], ref, k, delay_s) for k, m in enumerate(motors)}
    return chosen, report


# --------------------------------------------------------------------------------------------------
# the tuning: section


def _torque_per_output(plant: MotorPlant):
    """Joint torque per unit of controller output: ``eta N K_t`` N m per A for a current drive
    (the gains are A per rad; a torque-commanding loop multiplies them by this). None for a voltage
    drive, whose output has no static torque equivalent (back-emf)."""
    return plant.torque_gain if plant.drive == "current" else None


def tuning_section(result: TuneResult) -> dict:
    """The ``tuning:`` section ``--write`` puts into the device file (file units, see README, igen tune)."""
    motors = {}
    for m, lp in result.loops.items():
        entry = {"drive": lp.plant.drive, **_loop_entry(lp)}
        if m in result.washout.filters:
            entry["washout"] = result.washout.filters[m].describe()
        motors[m] = entry
    band = result.inertia_response.band_hz if result.inertia_response is not None else None
    out = {"loop_rate_hz": result.loop_rate_hz, "sensing_delay_ms": result.delay_s * 1e3,
           "scenario": result.scenario.name,
           "inertia_band_hz": None if band is None else [band[0], band[1]],
           "wheel_speed_rpm": float(result.scenario.wheel_speed_rpm),
           "motors": motors}
    if result.steering is not None:     # the robust inverse the washout was designed with (simulate, the bench)
        out["steering"] = result.steering.section()
    if result.schedule:
        out["schedule"] = {f"{rpm:g}": {m: {"drive": lp.plant.drive, **_loop_entry(lp)} for m, lp in r.loops.items()}
                           for rpm, r in result.schedule.items()}
    return out


def _loop_entry(lp) -> dict:
    """A motor's ``controller`` and ``margins`` entries (file units) of loop design ``lp``."""
    g = lp.gains
    tpo = _torque_per_output(lp.plant)
    return {"controller": {"kp": g.kp, "ki": g.ki, "kd": g.kd, "derivative_filter_s": g.Tf,
                           "sample_time_s": g.Ts, "output_limit": g.output_limit,
                           "output_unit": lp.plant.output_unit,
                           **({"torque_per_output_Nm": tpo} if tpo is not None else {})},
            "margins": {"gain_margin_db": lp.worst.gain_margin_db,
                        "upper_gain_margin_db": lp.worst.upper_gain_margin_db,
                        "lower_gain_margin_db": lp.worst.lower_gain_margin_db,
                        "phase_margin_deg": lp.worst.phase_margin_deg,
                        "crossover_hz": lp.worst.crossover_hz, "bandwidth_hz": lp.worst.bandwidth_hz,
                        "stable": lp.worst.stable, "meets": lp.meets_margins}}
