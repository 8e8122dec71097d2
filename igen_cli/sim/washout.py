"""The washout (paper, section V), moved to :mod:`igen_cli.control` (re-exported here for existing
imports): the filters and restoring term in :mod:`igen_cli.control.washout`, the ``tuning:`` reader
in :mod:`igen_cli.config.tuning`, the cutoff search and rendered inertia in
:mod:`igen_cli.control.washout_design`.

:func:`select_cutoffs` here is the design's search with the full nonlinear simulation
(:func:`igen_cli.sim.simulate.simulate`) plugged in.
"""

from __future__ import annotations

from ..config.tuning import (CONTROLLER_SCHEMA, MOTOR_TUNING_SCHEMA, TUNING_SCHEMA,  # noqa: F401
                              WASHOUT_SCHEMA, tuning_entries, validate_tuning)
from ..control.washout import BUTTERWORTH, MotorWashout, Washout, default_washout  # noqa: F401
from ..control.washout_design import (CutoffSelection, InertiaResponse, MotionDesign, limits,  # noqa: F401
                                      rendered_inertia, utilisation)
from ..control.washout_design import design_for_motion as _design_for_motion
from ..control.washout_design import select_cutoffs as _select_cutoffs
from .simulate import simulate, simulate_trial


def select_cutoffs(device, scenarios, *args, simulate_fn=None, **kwargs) -> CutoffSelection:
    """:func:`igen_cli.control.washout_design.select_cutoffs` with ``simulate_fn`` defaulting to
    :func:`igen_cli.sim.simulate.simulate`."""
    return _select_cutoffs(device, scenarios, *args, simulate_fn=simulate_fn or simulate, **kwargs)


AUTO_WHEEL_SPEEDS_RPM = (0.0,)
"""The wheel speeds ``igen simulate --washout auto`` (and ``igen tune``'s design by the rendering) also
design for when the run's speed is the default and its design does not render within tolerance: the
wheels at rest (docs/real-motions.md, "The wheel speed")."""


def at_tuned_wheel_speed(device, scenario):
    """``(scenario, note)``: the scenario at the wheel speed the device's ``tuning:`` section was
    designed at (``tuning.wheel_speed_rpm``) when the user did not set one (``--wheel-rpm``, a
    scenario file's key), with a note saying so, else ``(scenario, None)``. Why: ``igen tune`` on a
    motion log may design the washout and the loops with the wheels at rest (the prototype renders
    moderate hand motions only there); a run of that tuning at the default 500 rpm is another design.
    The built-in devices' sections are at 500 rpm, the default, so nothing changes for them. A speed
    the user did set and that differs from the section's is kept, and the note says the tuning was
    designed at another speed (the built-in scenario files set 500 rpm)."""
    from ..config.tuning import loops_at_wheel_speed, validate_tuning
    tuning = validate_tuning(device) or {}
    rpm = tuning.get("wheel_speed_rpm")
    if rpm is None or float(rpm) == float(scenario.wheel_speed_rpm):
        return scenario, None
    if scenario.wheel_speed_set:
        designed = loops_at_wheel_speed(tuning, scenario.wheel_speed_rpm)[1]   # a schedule entry's speed, if one
        if abs(designed - abs(float(scenario.wheel_speed_rpm))) < 1e-9:
            return scenario, None
        return scenario, (f"{device.name}'s tuning: section was designed with the wheels at {float(rpm):g} rpm "
                          f"(tuning.wheel_speed_rpm); this run spins them to {scenario.wheel_speed_rpm:g} rpm, as "
                          "--wheel-rpm or the scenario file sets")
    return (scenario.with_(wheel_speed_rpm=float(rpm), wheel_speed_from="tuning.wheel_speed_rpm"),
            f"the wheels at {float(rpm):g} rpm, the speed {device.name}'s tuning: section was designed at "
            f"(tuning.wheel_speed_rpm); --wheel-rpm sets another")


def auto_wheel_speeds(scenario):
    """The other wheel speeds the design tries for ``scenario``: :data:`AUTO_WHEEL_SPEEDS_RPM`, none
    when the user set the speed (``--wheel-rpm``, a scenario file's key)."""
    return () if scenario.wheel_speed_set else AUTO_WHEEL_SPEEDS_RPM


def design_for_motion(device, scenario, steering=None, progress=None, wheel_speeds_rpm=(), **kwargs) -> MotionDesign:
    """:func:`igen_cli.control.washout_design.design_for_motion` with the full nonlinear simulation
    (with ``steering``, the singularity-robust inverse) and the rendering verdict as its score: the
    worst of the verdict's ratios (in band 0.5-5 Hz, full band, worst windows) to their tolerances
    (:func:`igen_cli.sim.verdict.judge_simulation`; <= 1 is ``ok``).

    ``wheel_speeds_rpm``: other wheel speeds to design for, in turn, when the design at the
    scenario's speed does not render within tolerance (``igen simulate --washout auto`` passes
    ``(0,)`` unless the user set the speed); the best is kept (feasible first, then the score) and
    said (``wheel_speed_rpm``, ``wheel_speeds``). Why the wheel speed: spinning wheels make the
    gimbals carry the wheels' momentum against every turn of the hand (``Omega x h``), which the wheels
    at rest do not ask; which renders better depends on the device and the motion, measured both
    ways (docs/real-motions.md, "The wheel speed"): the prototype along moderate unseen hand motions
    renders within tolerance only at rest, the DGG only at 500 rpm."""
    from .verdict import device_tolerance

    def sim(dev, sc, washout, give_up=None):
        # the candidates are scored on the user's torque and the motors' excursions alone
        # (simulate_trial: simulate's integration, no reference check, the torque only for a
        # candidate inside its limits); the chosen washout's own run checks it all. The
        # no-washout candidate runs the exact law (no robust inverse): it stops where it would need
        # one, cheaply (a drift into gimbal lock with the robust inverse on crawls: 31 s of CPU for
        # 30 s of the DGG), and where it completes the robust inverse is bit for bit the same law
        # above its threshold (the final render, with steering, is judged again)
        if not washout.active:
            return simulate_trial(dev, sc, give_up=give_up)
        return simulate_trial(dev, sc, washout=washout, steering=steering, give_up=give_up)

    tol = device_tolerance(device)
    score = rendering_score(tol)
    renders = lambda d: d.feasible and d.score <= 1.0      # noqa: E731
    done = [0]

    def design_at(rpm):
        sc = scenario if rpm is None else scenario.with_(wheel_speed_rpm=rpm, initial_rates_rad_s={})
        offset = done[0]
        step = None if progress is None else (lambda n, total: progress(offset + n, offset + total))
        d = _design_for_motion(device, sc, sim, score, progress=step, **kwargs)
        done[0] += len(d.candidates)
        return d

    design = design_at(None)
    tried = [(scenario.wheel_speed_rpm, design)]
    for rpm in (wheel_speeds_rpm if device.tree.wheels else ()):
        if renders(tried[-1][1]) or any(abs(float(rpm) - r) < 1e-9 for r, _ in tried):
            continue
        tried.append((float(rpm), design_at(float(rpm))))
    kept = scenario.wheel_speed_rpm
    if len(tried) > 1:
        kept, design = min(tried, key=lambda rd: (not rd[1].feasible, rd[1].score))
        design.wheel_speed_rpm = None if kept == scenario.wheel_speed_rpm else kept
        design.wheel_speeds = [{"wheel_speed_rpm": r, "feasible": d.feasible, "score": d.score,
                                "simulations": len(d.candidates), "compute_s": d.compute_s,
                                **({"message": d.message} if d.message else {})} for r, d in tried]
        design.candidates = [{**c, "wheel_speed_rpm": r} for r, d in tried for c in d.candidates]
        design.compute_s = sum(d.compute_s for _, d in tried)
    if not renders(design):
        explain_with_band_need(design, device, design.scenario(scenario), tol)
        if len(tried) > 1:
            design.message = (f"with the wheels at {kept:g} rpm (the better of the speeds designed for: "
                              + wheel_speeds_said(design.wheel_speeds) + "): " + design.message)
    return design


def wheel_speed_said(entry) -> str:
    """One ``wheel_speeds`` entry's outcome in a few words (the design's trials: the final render's
    verdict is the run's)."""
    said = f"{entry['wheel_speed_rpm']:g} rpm "
    if not entry["feasible"]:
        return said + "no washout inside the motors' limits"
    return said + f"{entry['score']:.2f} x the verdict's tolerance" + (" (ok)" if entry["score"] <= 1.0 else "")


def wheel_speeds_said(entries) -> str:
    """Every speed designed for, in a few words (the message, the CLI's note and table row)."""
    return ", ".join(wheel_speed_said(w) for w in entries)


def rendering_score(tolerance):
    """``score(result)``: the rendering verdict's worst ratio to its tolerance (<= 1: ok), in band over
    0.5-5 Hz (:func:`igen_cli.sim.verdict.judge_simulation`): what :func:`design_for_motion` ranks
    its candidates by."""
    from .verdict import judge_simulation, worst_ratio

    def score(r):
        return worst_ratio(judge_simulation(r, tolerance, vibration=False))
    return score


def explain_with_band_need(design, device, scenario, tolerance):
    """A design that did not find a washout rendering within tolerance, explained by what the full
    model needs along the motion's in-band content alone (:func:`igen_cli.sim.precheck.band_capacity`,
    eq. 8 exactly, no washout): ``design.band_need`` set, and ``design.message`` saying whether that
    need fits the motors' limits (then the washout, not the device's size, is what fails: the DGG on
    vigorous synthetic hand motions needs <= 50 rpm of its gimbals' 207 in band, where a 1.3 Hz
    washout still let gimbal 1 spin to 2-4.6 x its limit near gimbal lock) or not (naming the motor,
    the figure and its limit, and, when the wheels spin, whether the same content fits with them at
    rest: ``band_need['wheels_at_rest']``; the prototype at 500 rpm is beyond its gimbals in band on
    every synthetic hand motion measured, at 0 rpm its moderate ones fit). Only travel and speed are judged (the limits the design keeps); a torque
    beyond a motor's catalogue peak is named as such. Not a verdict that no washout can do it: the
    prototype's exact law along the shared phone log's band takes gimbal 2 to 71 deg of its 60,
    and a washout renders that log within 5 % (module docs/real-motions.md, "Capacity or control")."""
    from .precheck import band_capacity, describe_shortfall, limiting
    need = band_capacity(device, scenario, tolerance)
    design.band_need = need
    short = limiting(need)
    band = need["band_hz"]
    if short:
        said = ("the motion's in-band content alone, rendered exactly (full model, no washout), asks beyond the "
                "motors: " + "; ".join(describe_shortfall(s, band) for s in short))
        nominal = scenario.with_(initial_rates_rad_s={})     # a matched start's rates are not a spin
        spinning = device.tree.wheels and any(abs(v) > 0 for m, v in zip(
            device.tree.motors, nominal.initial_state(device.tree)[1])
            if m in device.tree.wheels)
        if spinning:    # the wheels' momentum couples the gimbals gyroscopically: the same band at rest
            rest = band_capacity(device, scenario.with_(wheel_speed_rpm=0.0, initial_rates_rad_s={}), tolerance)
            need["wheels_at_rest"] = rest
            if not limiting(rest):
                g = [(m, e["travel_deg"], e["range_deg"]) for m, e in rest["motors"].items()
                     if e.get("range_deg") is not None]
                said += ("; with the wheels at rest (--wheel-rpm 0) the same content fits the motors"
                         + (": " + ", ".join(f"{m} at most {tr:.0f} of {r:.0f} deg" for m, tr, r in g) if g else ""))
    else:
        worst = max(((m, e.get("travel_deg"), e["speed_rpm"], e["speed_limit_rpm"], e.get("range_deg"))
                     for m, e in need["motors"].items() if m not in device.tree.wheels),
                    key=lambda x: x[2] / x[3], default=None)
        said = (f"the motion's {band[0]:.2g}-{band[1]:g} Hz content alone fits the motors (full model, no washout: "
                + (f"{worst[0]} at most {worst[2]:.0f} of {worst[3]:.0f} rpm" if worst else "every motor inside")
                + f", closest sigma ratio {need['min_measure']:.2g}): the washout, not the device's size, is what "
                  "fails to render it (the motion below the band drives the gimbals)")
    torque = [s for s in need["shortfalls"] if s["kind"] == "torque"]
    if torque:
        said += "; beyond the catalogue peak torque: " + "; ".join(describe_shortfall(s, band) for s in torque)
    design.message = (design.message + "; " if design.message else "") + said
    return design
