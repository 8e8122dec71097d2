"""``igen simulate``: render a prescribed inertia along a prescribed motion (Fig. 3), with proofs."""

import time
from pathlib import Path

import click
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from ..config import limits
from ..device import DEFAULT_DEVICE, load_device
from ..report.console import console, err_console, escape, fmt, live_progress, message, print_json, table
from ..report.outputs import write_json, write_simulation
from ..sim.simulate import simulate
from .main import EXIT_STOPPED, cli
from .types import OutDir
from .options import with_scenario



@cli.command("simulate")
@click.argument("device", default=DEFAULT_DEVICE)
@with_scenario
@click.option("--out", "out_dir", type=OutDir(), default=Path("igen-out"),
              show_default=True, help="Directory for timeseries.csv, summary.json (and plot.png).")
@click.option("--plot", is_flag=True, help="Also write plot.png: rendered vs prescribed torque, motor speeds/torques.")
@click.option("--replay", is_flag=True, help="Adams-style check: apply the torques to the forward dynamics.")
@click.option("--washout", "use_washout", is_flag=False, flag_value="tuning", default=None,
              type=click.Choice(["tuning", "auto"]), metavar="[auto]",
              help="Add a washout to the rendering law: alone, the device's tuning: section (igen tune --write); "
                   "'--washout auto' designs one for this device and motion first (seconds) and renders with the "
                   "singularity-robust inverse on; unless --wheel-rpm (or the scenario file) sets the speed, it also "
                   "designs for the wheels at rest when the default speed does not render (docs/real-motions.md).")
@click.option("--steering/--no-steering", "use_steering", default=None,
              help="The singularity-robust inverse near gimbal lock (default: on with --washout auto; with --washout, "
                   "the tuning: section's steering entry; else off).")
@click.option("--json", "as_json", is_flag=True, help="Print summary.json to stdout instead of the table.")
def simulate_command(device, scenario, out_dir, plot, replay, use_washout, use_steering, as_json):
    """Render a prescribed inertia on DEVICE (built-in name or YAML path; default dgg).

    With no options this is the paper's Fig. 3 scenario: rotation about [2, 1, -2] by
    60 deg sin(2 pi 0.4 t) for 2.5 s, I_a = 6.62e-3 kg m^2, wheels at 500 rpm.

    \b
    Examples:
      igen simulate
      igen simulate flywheels --plot --replay
      igen simulate prototype --inertia-ratio 1.5 --wheel-rpm 0 --out out/proto
      igen simulate --inertia 5e-3,6e-3,7e-3 --axis 0,1,0 --amplitude-deg 30 --json
      igen simulate --scenario scenarios/paper-fig3.yaml --motion-csv imu.csv
      igen simulate flywheels --motion-csv Gyroscope.csv --motion-rotation -y,x,z --strict
      igen simulate --motion-csv log.csv --motion-columns t=ms,x=gx,y=gy,z=gz,t_unit=ms,unit=deg/s
      igen simulate dgg --motion-csv Gyroscope.csv --inertia-ratio 1.5 --washout auto
    """
    limits.check("samples", scenario.rate_hz * scenario.duration_s + 1,
                 "the output's length in samples (--rate x --duration)")
    if scenario.rate_hz * scenario.duration_s < 1.0 - 1e-9:
        raise click.BadParameter(f"{scenario.rate_hz:g} Hz over {scenario.duration_s:g} s is one output sample (t = 0): "
                                 "nothing to judge; raise --rate to at least 1 / --duration", param_hint="--rate")
    start, start_cpu = time.perf_counter(), time.process_time()
    dev = load_device(device)
    washout, design, steering = None, None, None
    if use_steering or (use_steering is None and use_washout == "auto"):
        from ..control.steering import Steering
        steering = Steering.designed(dev)       # the robust inverse, and null-space motion if redundant
    if use_washout == "tuning":
        from ..sim.washout import Washout, at_tuned_wheel_speed
        scenario, note = at_tuned_wheel_speed(dev, scenario)
        if note:                # stderr: said with --json too
            message(note, label="note", style="cyan")
        # wheels held at the run's wheel speed, not the tuning's design speed (as the bench does)
        washout = Washout.from_device(dev).at_wheel_speeds(scenario.initial_state(dev.tree)[1])
        if not washout.active:
            err_console.print(f"[yellow]warning:[/yellow] {dev.name}'s tuning: section has no washout (igen tune "
                              f"found no limit that needs one on its motion): simulating without; design one for "
                              f"this motion with --washout auto", soft_wrap=True)
            washout = None
        if use_steering is None:            # the tuning: section's steering entry, if it has one
            from ..control.steering import Steering
            steering = Steering.from_device(dev)
    elif use_washout == "auto":
        from ..sim.washout import auto_wheel_speeds, design_for_motion
        with Progress(TextColumn("designing the washout"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                      TimeElapsedColumn(), console=err_console, transient=True, disable=not live_progress(as_json)) as bar:
            task = bar.add_task("design", total=1)
            # a wheel speed the user did not set may be the design's: the wheels at rest when they
            # render this motion better than the default speed (docs/real-motions.md, "The wheel speed")
            began = time.perf_counter()
            design = design_for_motion(dev, scenario, steering, wheel_speeds_rpm=auto_wheel_speeds(scenario),
                                       progress=lambda done, total: bar.update(task, completed=done, total=total))
            from .main import compile_seconds      # a first run's compiling is timing.compile_s, not the design's
            design.compute_s = max(design.compute_s - compile_seconds(began, time.perf_counter()), 0.0)
        washout = design.washout if design.washout.active else None    # none needed along this motion
        if design.wheel_speed_rpm is not None and not as_json:
            from ..sim.washout import wheel_speeds_said
            message(f"washout auto: the wheels' nominal speed {design.wheel_speed_rpm:g} rpm, not "
                    f"{scenario.wheel_speed_rpm:g}, by the design's trials ({wheel_speeds_said(design.wheel_speeds)}); "
                    f"--wheel-rpm {scenario.wheel_speed_rpm:g} keeps the wheels at that speed", label="note", style="cyan")
        scenario = design.scenario(scenario)    # the start (and wheel speed) that rendered best
    designed = time.perf_counter()
    with Progress(TextColumn("simulating"), BarColumn(), TextColumn("{task.completed:.2f}/{task.total:.2f} s"),
                  TimeElapsedColumn(), console=err_console, transient=True, disable=not live_progress(as_json)) as bar:
        task = bar.add_task("sim", total=scenario.duration_s)
        result = simulate(dev, scenario, replay=replay, progress=lambda t: bar.update(task, completed=t),
                          washout=washout, steering=steering)
    simulated = time.perf_counter()
    summary = write_simulation(result, out_dir)
    if steering is not None:
        summary["steering"] = result.steering
    if design is not None:
        summary["washout_design"] = design.describe()
    from ..sim.verdict import RENDERING_ERROR_CODE, device_tolerance, judge_simulation
    tol = device_tolerance(dev)
    verdict = judge_simulation(result, tol) if result.t.size >= 2 else None
    if verdict is not None:
        from ..sim.verdict import band_error
        verdict["band_0p5_5hz_error"] = band_error(result.t, result.tau_a, result.tau_des,
                                                   floor_Nm=tol["min_prescribed_Nm"])
        summary["verdict"] = verdict
        if result.success and not verdict["ok"]:
            summary["status"] = "rendering-error"
            summary["message"] = "rendered torque outside its tolerance: " + ", ".join(verdict["failed"])
            if design is not None and design.message:    # why: what the band alone asks beyond a limit
                summary["message"] += "; washout auto: " + design.message
            elif washout is not None and use_washout == "tuning":
                summary["message"] += _tuning_band_hint(dev, scenario.motion)
    if design is not None and not design.feasible and result.success:
        summary["status"] = "rendering-error"
        summary["message"] = "washout auto: " + design.message
    elif design is not None and result.success:
        # the design judged its candidates on a 200 Hz grid at loose tolerances: the final render's own
        # motor peaks are checked against the limits too (ok means inside them along this run)
        from ..control.washout_design import limits as motor_limits, utilisation
        used = utilisation(result, motor_limits(dev), scenario.initial_state(dev.tree)[0], 0.0)
        summary["washout_design"]["final_utilisation"] = used
        over = {m: u for m, u in used.items() if u > 1.0}
        if over:
            said = summary["message"] + "; " if summary.get("status") == "rendering-error" else ""
            summary["status"] = "rendering-error"
            summary["message"] = said + "washout auto: the final render takes " + \
                ", ".join(f"{m} to {u:.3g} x its limit" for m, u in over.items())
    if result.success and dev.actuators:
        # the simulation of eq. 8 is exact either way; whether the declared motors can do it is said
        # (the margins of igen sweep, the refusal of igen run): an ok here is not a feasible device.
        # With --washout auto too: its design keeps the gimbals' range and every motor's speed (a
        # final render beyond them is rendering-error, above), not the peak torque, which the
        # motion's own content and I_a set (the flywheels along the shared log: wheel_y at 0.42 N m
        # of its 0.22)
        from ..sim.precheck import shortfalls
        from ..sim.sweep import point_result
        short = shortfalls(point_result(dev, result, result.inertia_a))
        summary["motor_shortfalls"] = short
        if short:
            err_console.print("[yellow]warning:[/yellow] eq. 8 along this motion asks more than the declared motors: "
                              + ", ".join(f"{s['motor']} {s['margin_kind']} {s['margin']:.3g}" for s in short[:4])
                              + " (limit / requirement; the simulation itself is exact: igen sweep gives every margin, "
                              "igen run refuses such a run)", soft_wrap=True)
    summary["timing"] = _timing(result, start, designed, simulated, design is not None, start_cpu)
    write_json(out_dir / "summary.json", summary)
    if plot:
        from ..report.plots import plot_simulation
        summary["plot"] = str(plot_simulation(result, out_dir / "plot.png"))
    if as_json:
        print_json(summary)
    else:
        _print_summary(summary, out_dir)
    if not result.success:
        message(result.message)
        raise SystemExit(EXIT_STOPPED)
    if summary.get("status") == "rendering-error":
        err_console.print(f"[red]not rendered:[/red] {summary['message']}", soft_wrap=True)
        raise SystemExit(RENDERING_ERROR_CODE)


def _tuning_band_hint(dev, motion):
    """Why the tuning's washout misses: the band ``igen tune`` wrote it for (``inertia_band_hz``)
    against the motion's frequency where it is one (a sine, a sum of sines: their lowest)."""
    from ..config.tuning import validate_tuning
    from ..sim.motion import AxisSine, SineSum
    band = (validate_tuning(dev) or {}).get("inertia_band_hz")
    if not band:
        return ""
    try:
        lo, hi = float(band[0]), float(band[1])
    except (TypeError, ValueError, IndexError):     # informative key, hand-edited: no hint rather than a traceback
        return ""
    terms = motion.terms if isinstance(motion, SineSum) else (motion,) if isinstance(motion, AxisSine) else ()
    f = min((t.frequency_hz for t in terms), default=None)
    said = f"; the tuning's washout renders I_a within 10 % over {lo:.3g}-{hi:.3g} Hz"
    if f is not None and f < lo:
        said += (f", and the motion is at {f:g} Hz, below it: that content is given up to keep the motors in "
                 "their limits (--washout auto designs for this motion and says whether any washout can)")
    return said


def _timing(result, start, designed, simulated, with_design, start_cpu=None):
    """``summary.timing``: where the command's wall time went and the speed in x real time (the
    device load and washout design, the integration, the evaluation of the output grid with its
    proofs, the verdict and the files; reading the motion log comes before, with the options)."""
    from .main import compile_seconds
    end = time.perf_counter()
    cpu = None if start_cpu is None else time.process_time() - start_cpu
    integrate_s = float(result.stats.get("compute_s", 0.0))     # timed after its kernels' warm-up
    # the kernels compiled during a stage (a first run, a changed igen) are said apart, not as its cost
    compiled = {"design": compile_seconds(start, designed), "evaluate": compile_seconds(designed, simulated),
                "output": compile_seconds(simulated, end)}
    replay_s = float((result.replay or {}).get("compute_s", 0.0))
    total = end - start
    simulated_s = float(result.t[-1]) if result.t.size else 0.0
    from .. import STARTED
    process = end - STARTED
    return {"simulated_s": simulated_s, "total_s": total,
            # from igen's first import: what `time igen simulate` sees, but Python's own start-up
            "process_s": process, "x_realtime_process": simulated_s / process if process > 0 else None,
            "compile_s": sum(compiled.values()),
            "washout_design_s": (designed - start - compiled["design"]) if with_design else 0.0,
            "integrate_s": integrate_s, "integrator": result.stats.get("integrator"),
            "evaluate_s": max(simulated - designed - integrate_s - replay_s - compiled["evaluate"], 0.0),
            "replay_s": replay_s, "verdict_and_output_s": end - simulated - compiled["output"],
            "x_realtime": simulated_s / total if total > 0 else None,
            "x_realtime_integration": simulated_s / integrate_s if integrate_s > 0 else None,
            # the process's CPU over the same span: the speed on a machine it has to itself (on a
            # shared one the wall figures above include waiting for a core)
            **({} if cpu is None else {"cpu_s": cpu, "x_realtime_cpu": simulated_s / cpu if cpu > 0 else None})}


def _print_motion(m):
    """A motion log's layout and every bad sample found (warnings; summary.json motion.issues)."""
    if m.get("type") != "csv":
        return
    from rich.markup import escape

    from ..sim.motion_checks import describe_issue
    sm = m.get("smoothing", {})
    console.print(escape(f"motion log {m['path']}: format {m.get('format')}, {m.get('samples')} samples at "
                         f"{m.get('rate_hz', 0):.4g} Hz, low-pass {sm.get('cutoff_hz', 0):.3g} Hz (band kept to "
                         f"{sm.get('band_kept_99pct_hz', 0):.3g} Hz at 99 %)"), soft_wrap=True)
    issues = m.get("issues") or []
    if issues:
        shown = issues[:20]
        rows = [(f"{it['t_s']:.4f}", it["kind"], escape(describe_issue(it))) for it in shown]
        if len(issues) > len(shown):
            rows.append(("...", "", f"{len(issues) - len(shown)} more in summary.json motion.issues"))
        console.print(table("Motion log warnings", ["t (s)", "kind", "what"], rows))


def _print_summary(s, out_dir):
    sc = s["scenario"]
    console.print(f"[bold]{escape(s['device']['name'])}[/bold] ({escape(s['device']['concept'])}), "
                  f"scenario {escape(sc['name'])}: "
                  f"{s['t_end_s']:.3f} s, {s['samples']} samples, status [bold]{s['status']}[/bold]")
    rows = [(m, p["max_speed_rpm"], p["max_torque_Nm"] * 1e3, p["max_accel_rad_s2"], p["max_power_W"])
            for m, p in s["peaks"].items()]
    console.print(table("Motor peaks", ["motor", "|dq| rpm", "|tau_m| mN m", "|ddq| rad/s^2", "|P| W"], rows))
    _print_motion(s.get("motion") or {})
    r = s["residuals"]
    checks = [("rendering residual max|tau_a - tau_des|/max|tau_des|"
               + (" (washout-modified law)" if s.get("washout") else ""), r.get("rendering")),
              ("energy residual |dT - work| / energy flow", r.get("energy")),
              ("peak prescribed torque |tau_des| (mN m)", s["max_tau_des_Nm"] * 1e3)]
    v = s.get("verdict")
    if v:
        lo = v["tolerance"].get("in_band_low_hz")
        band = f"{lo:g}-{v['tolerance']['in_band_hz']:g} Hz" if lo else f"< {v['tolerance']['in_band_hz']:g} Hz"
        checks.append((f"verdict: tau_a vs eq. 7, in band {band} / full band "
                       f"(tol {v['tolerance']['in_band_error']:.0%} / {v['tolerance']['full_band_error']:.0%})",
                       f"{v['in_band_error']:.1%} / {v['full_band_error']:.1%}" + ("" if v["ok"] else " OUTSIDE")))
    from ..sim.verdict import WASHOUT_BAND_HZ
    if v and v.get("band_0p5_5hz_error") is not None and (v["tolerance"].get("in_band_low_hz"),
                                                           v["tolerance"]["in_band_hz"]) != tuple(WASHOUT_BAND_HZ):
        # a washout's run is judged over 0.5-5 Hz already (the same figure, the row above)
        checks.append(("user's torque vs eq. 7, rms error in 0.5-5 Hz", f"{v['band_0p5_5hz_error']:.1%}"))
    if s.get("washout") or s.get("steering"):
        checks.append(("washout/steering: max|tau_a - tau_des (eq. 7)| / max|tau_des|", r.get("torque_deviation")))
    wd = s.get("washout_design")
    if wd:
        cut = ", ".join(f"{m} {f:.3g} Hz" for m, f in wd["cutoffs_hz"].items()) or "none needed (eq. 8 exactly)"
        n = len(wd["candidates"])
        checks.append((f"washout auto ({n} candidate{'s' if n != 1 else ''}, {wd['compute_s']:.1f} s): cutoffs",
                       cut + ("" if wd["feasible"] else " (NOT feasible)")))
        if wd.get("wheel_speeds"):
            from ..sim.washout import wheel_speeds_said
            checks.append(("washout auto: wheel speeds designed for (worst verdict ratio to its tolerance)",
                           wheel_speeds_said(wd["wheel_speeds"]) + f"; rendered at {s['scenario']['wheel_speed_rpm']:g} rpm"))
    if s.get("motor_shortfalls") is not None:
        short = s["motor_shortfalls"]
        checks.append(("declared motors: limit / requirement (peak torque, speed, range)",
                       ", ".join(f"{e['motor']} {e['margin_kind'].removesuffix('_margin').replace('_', ' ')} "
                                 f"{e['margin']:.2f}" for e in short) + " (SHORT: igen run refuses this)"
                       if short else "within them"))
    if s.get("steering"):
        sr = s["steering"]["singularity_robust_inverse"]
        checks.append(("steering: singularity-robust inverse below sigma ratio / damping",
                       f"{sr['sr_threshold']:g} / {sr['sr_damping']:g}"))
        ns = s["steering"].get("null_space")
        if ns:
            checks.append(("steering: null-space motion gain (rad^2/s^2) / damping (1/s)",
                           f"{ns['ns_gain_rad2_per_s2']:.3g} / {ns['ns_damping_per_s']:.3g}"))
    cs = s.get("closest_singularity")
    if cs:
        checks.append((f"closest to singular (sigma ratio of M12) at t = {cs['t_s']:.3f} s", cs["measure"]))
    if s.get("replay"):
        rp = s["replay"]
        checks.append(("replay: max|Omega - Omega_prescribed| / max|Omega|", rp["omega_error"]))
        checks.append(("replay: max|q - q_rendered| (rad)", rp["q_error_rad"]))
    checks.append(("compute time (s)", s["stats"]["compute_s"]))
    if s.get("timing", {}).get("x_realtime"):
        tm = s["timing"]
        checks.append(("speed (x real time): from loading the device / from igen's start (imports, the log)",
                       f"{fmt(tm['x_realtime'])} / {fmt(tm['x_realtime_process'])}"
                       + (f" ({tm['compile_s']:.1f} s of it compiling, once)" if tm.get("compile_s", 0) >= 0.05 else "")))
    console.print(table("Checks", ["quantity", "value"], [(k, fmt(v, 3)) for k, v in checks]))
    console.print(escape(f"wrote {out_dir / 'timeseries.csv'}, {out_dir / 'summary.json'}"
                         + (f", {s['plot']}" if s.get("plot") else "")))
