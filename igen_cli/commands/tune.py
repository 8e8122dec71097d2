"""``igen tune``: motor position loops and the gimbal/wheel washout (paper IV-C and V)."""

import os
import tempfile
from pathlib import Path

import click
import numpy as np

from ..config.bench import LOOP_RATE_RANGE_HZ, MAX_SENSING_DELAY_TICKS, SENSING_DELAY_RANGE_MS, delay_ticks_error
from ..config.tuning import validate_tuning
from ..control.washout import BUTTERWORTH, Washout
from ..device import load_device
from ..errors import DesignNotMetError, DeviceFileError
from ..report.console import console, err_console, print_json, table
from ..report.tuning_yaml import write_section
from ..sim.tune import TORQUE_ERROR_TOLERANCE, schedule, tune, tuning_section
from .hints import builtin_name
from .main import cli
from .options import _floats, require_positive_inertia, with_scenario
from .types import FiniteRange, OutFile

EXIT_NOT_MET = 4
"""Exit code of a design that does not meet its targets (2 is click's usage error, 1 an IgenError)."""


@cli.command("tune")
@click.argument("device", default="prototype")
@with_scenario
@click.option("--check-ratio", "check_ratios", multiple=True, type=FiniteRange(0, 1000), metavar="K",
              help="Also keep the limits when rendering K x the reference inertia (repeatable).")
@click.option("--loop-rate-hz", type=FiniteRange(*LOOP_RATE_RANGE_HZ),
              help=f"Loop rate in Hz, the bench's range [bench.loop_rate_hz, 1000]. At least "
                   f"{LOOP_RATE_RANGE_HZ[0]:g} Hz: the band felt as inertia reaches 5 Hz and a sampled loop needs "
                   "~10 samples per period of its crossover and of its rate filter (at most a tenth of the loop "
                   "rate); a slower loop renders nothing in band.")
@click.option("--delay-ms", type=FiniteRange(*SENSING_DELAY_RANGE_MS),
              help=f"Sensing delay in ms, the bench's range, and at most {MAX_SENSING_DELAY_TICKS} loop ticks "
                   f"[bench.sensing_delay_ms, 1.0]. Up to {SENSING_DELAY_RANGE_MS[1]:g} ms: beyond, the delay alone "
                   "shifts the rendered torque by over 18 deg at the 5 Hz band edge and holds the loops' crossover "
                   "below ~7 Hz, so nothing in band is rendered; the tick bound keeps the linearised loop's cost "
                   "(the cube of the ticks) to about a minute.")
@click.option("--drive", type=click.Choice(["current", "voltage"]), default="current", show_default=True,
              help="Drive type: current source (the paper's bench) or voltage.")
@click.option("--margin", type=FiniteRange(0, 0.9), default=0.1, show_default=True,
              help="Washout: keep every motor below (1 - margin) x its range and speed limits.")
@click.option("--gimbal-order", type=click.IntRange(1, 2), default=2, show_default=True, help="Gimbal washout order.")
@click.option("--wheel-order", type=click.IntRange(1, 2), default=1, show_default=True, help="Wheel washout order.")
@click.option("--damping", type=FiniteRange(0.05, 5), default=BUTTERWORTH, show_default=True,
              help="Damping ratio of order-2 washouts.")
@click.option("--min-cutoff-hz", type=FiniteRange(1e-4, 100, min_open=True), default=0.02, show_default=True,
              help="Lowest washout cutoff searched (used when no limit binds).")
@click.option("--max-cutoff-hz", type=FiniteRange(1e-3, 100, min_open=True), default=5.0, show_default=True,
              help="Highest washout cutoff searched.")
@click.option("--max-torque-error", type=FiniteRange(0, 100), default=TORQUE_ERROR_TOLERANCE, show_default=True,
              help="Largest user-torque error the loops' tracking may cause, as a fraction of max|tau_des| "
                   "(above it, or with a drive command at its limit, the design fails: exit 4).")
@click.option("--max-crossover-hz", type=FiniteRange(0.5, 10000), default=None,
              help="Highest loop crossover searched [none: the widest the margins allow].")
@click.option("--washout-by", type=click.Choice(["auto", "render", "limits"]), default="auto", show_default=True,
              help="How the washout is designed: 'render' as igen simulate --washout auto does (the washout and "
                   "wheel speed that render this motion best, inside the limits with --margin), 'limits' the lowest "
                   "cutoffs inside the limits (the rendered inertia's band reaching lowest); auto: render for a "
                   "motion log, limits for a prescribed motion or with --check-ratio.")
@click.option("--washout-on", type=click.Choice(["limited", "all"]), default="limited", show_default=True,
              help="With --washout-by limits, the motors that get a washout: those whose limits set a cutoff (a "
                   "washout no limit asks for only costs rendering), or all (at --min-cutoff-hz where no limit binds).")
@click.option("--schedule-rpm", default=None, metavar="RPM,...",
              help="Also design the loops at these wheel speeds (written as tuning.schedule; the bench runs the "
                   "design nearest its --wheel-rpm): the wheels' momentum couples the gimbal loops.")
@click.option("--use-washout", is_flag=True, help="Keep the washout already in the device's tuning: section.")
@click.option("--write", is_flag=True, help="Put the tuning: section into the device file (rest of the file kept; a built-in device only "
                   "when given by its file path).")
@click.option("--out", "out_file", type=OutFile(),
              help="Write the device file with the new tuning: section here instead.")
@click.option("--plot", is_flag=True, help="Write bode.png, step.png and inertia.png into --plot-dir.")
@click.option("--plot-dir", type=click.Path(file_okay=False, path_type=Path), default=Path("igen-out"),
              show_default=True, help="Directory for the plots.")
@click.option("--json", "as_json", is_flag=True, help="Print the full report as JSON.")
def tune_command(device, scenario, check_ratios, loop_rate_hz, delay_ms, drive, margin, gimbal_order, wheel_order,
                 damping, min_cutoff_hz, max_cutoff_hz, max_torque_error, max_crossover_hz, washout_by, washout_on,
                 schedule_rpm, use_washout, write, out_file, plot, plot_dir, as_json):
    """Design DEVICE's motor position PIDs and its washout (default device: prototype).

    The scenario options give the motion the washout must keep inside the limits and the
    reference the loops must follow (default: the paper's Fig. 3 motion and I_a). Exit 4 when a
    margin, the washout, the drive's limit or --max-torque-error is not met (the warnings say which);
    1 for a bad device file, 2 for bad options.
    --write refuses a built-in device given by name: use --out FILE.

    \b
    Examples:
      igen tune prototype --inertia-ratio 0.5 --check-ratio 1.5 --check-ratio 2.5 --wheel-rpm 0
      igen tune prototype --delay-ms 2 --loop-rate-hz 500 --json
      igen tune prototype --inertia-ratio 1.5 --wheel-rpm 0 --out my-proto.yaml   # then: igen simulate my-proto.yaml --washout
      igen tune my-proto.yaml --use-washout --write      # re-tune the loops of your own file in place
      igen tune my-device.yaml --out tuned.yaml --plot
    """
    if write and out_file:
        raise click.UsageError("give --write or --out, not both")
    if min_cutoff_hz >= max_cutoff_hz:
        raise click.UsageError("--min-cutoff-hz must be below --max-cutoff-hz")
    source = click.get_current_context().get_parameter_source
    given = lambda name: source(name) is not click.core.ParameterSource.DEFAULT   # noqa: E731
    if use_washout and given("washout_by"):
        raise click.UsageError("--use-washout keeps the file's washout: --washout-by designs a new one, give one of them")
    if washout_by == "auto":     # a recorded motion is judged by its own rendering, a prescribed one by its band
        from ..sim.motion import SampledMotion
        washout_by = "render" if isinstance(scenario.motion, SampledMotion) and not check_ratios else "limits"
    if washout_by == "render" and not use_washout:
        from ..sim.tune import render_design_error
        why = render_design_error(check_ratios, min_cutoff_hz, max_cutoff_hz)
        if why:
            raise click.UsageError(f"--washout-by render: {why}")
        if given("washout_on"):
            err_console.print("[yellow]warning:[/yellow] --washout-on applies to --washout-by limits: the design by the "
                              "rendering chooses every motor's washout", soft_wrap=True)
    try:
        speeds = _floats(schedule_rpm) if schedule_rpm is not None else []
    except click.BadParameter as exc:
        raise click.BadParameter(exc.message, param_hint="--schedule-rpm") from None
    if schedule_rpm is not None and not speeds:
        raise click.BadParameter("give at least one wheel speed in rpm", param_hint="--schedule-rpm")
    if any(not (0 <= r <= 1e5) for r in speeds):
        raise click.BadParameter(f"wheel speeds must lie in 0..100000 rpm, got {schedule_rpm}", param_hint="--schedule-rpm")
    dev = load_device(device)
    from ..sim.tune import loop_settings
    own_rate, own_delay = loop_settings(dev)
    why = delay_ticks_error(loop_rate_hz or own_rate, own_delay * 1e3 if delay_ms is None else delay_ms)
    if why:
        raise click.BadParameter(why, param_hint="--delay-ms / --loop-rate-hz")
    if write and builtin_name(dev) is not None:
        if Path(device).suffix not in (".yaml", ".yml"):
            raise click.UsageError(f"{device} is a built-in device ({dev.path}); --write would change the file "
                                   f"shipped with igen: write a copy with --out my-{device}.yaml, or give the "
                                   f"file's path to overwrite it on purpose")
        err_console.print(f"[yellow]warning:[/yellow] overwriting the tuning: section of the built-in device file "
                          f"{dev.path}", soft_wrap=True)
    require_positive_inertia(scenario, dev, "igen tune", check_ratios)
    washout = Washout.from_device(dev) if use_washout else None
    steering = None
    if use_washout:     # the robust inverse the file's washout was designed with, and its wheel speed
        from ..control.steering import Steering
        steering = Steering.from_device(dev)
        from ..sim.washout import at_tuned_wheel_speed
        scenario, note = at_tuned_wheel_speed(dev, scenario)
        if note:
            err_console.print(f"[cyan]note:[/cyan] {note}", soft_wrap=True)
    extra = [scenario.with_(inertia_ratio=k, name=f"{scenario.name}@{k:g}") for k in check_ratios]
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
    from ..report.console import live_progress
    live = live_progress(as_json)
    with Progress(TextColumn("tuning: {task.description}"), BarColumn(), TextColumn("{task.fields[count]}"),
                  TimeElapsedColumn(), console=err_console, transient=True, disable=not live) as bar:
        task = bar.add_task("start", total=None, count="")
        missed = None
        said = [None]

        def progress(text, done=None, total=None):
            # a stage without a count shows no count (the last stage's "2/42" stayed on the bar for
            # the 22 s of the next one); off a terminal, each stage once as a line (a CI log)
            if done is None:
                bar.update(task, description=text, completed=0, total=None, count="")
            else:
                bar.update(task, description=text, completed=done, total=total, count=f"{done}/{total}")
            if not live and not as_json and text != said[0]:
                err_console.print(f"tuning: {text}", soft_wrap=True, highlight=False)
                said[0] = text

        loop_options = dict(drive=drive, loop_rate_hz=loop_rate_hz, delay_s=None if delay_ms is None else delay_ms * 1e-3,
                            torque_tolerance=max_torque_error, max_crossover_hz=max_crossover_hz)
        try:
            result = tune(dev, scenario, extra, washout=washout, margin=margin,
                          min_cutoff_hz=min_cutoff_hz, max_cutoff_hz=max_cutoff_hz, gimbal_order=gimbal_order,
                          wheel_order=wheel_order, damping=damping, washout_on=washout_on, washout_by=washout_by,
                          steering=steering,
                          progress=progress, **loop_options)
            if speeds:
                schedule(result, speeds, progress=progress, **loop_options)
        except DesignNotMetError as exc:   # no design at all: the target missed (4), nothing written
            missed = exc
    if missed is not None:
        if as_json:
            print_json({"success": False, "failures": [str(missed)], "warnings": [str(missed)]})
        err_console.print(f"[red]error:[/red] {missed} (nothing written)", soft_wrap=True)
        raise SystemExit(EXIT_NOT_MET)
    if result.design_window is not None:   # a first run's compiling is not the design's time
        from .main import compile_seconds
        result.design.compute_s = max(result.design.compute_s - compile_seconds(*result.design_window), 0.0)
    summary = result.summary()
    if write or out_file:
        summary["written"] = str(_write(dev, result, out_file))
    if plot:
        from ..report.tune_plots import plot_tuning   # matplotlib and python-control: only when plotting
        summary["plots"] = [str(p) for p in plot_tuning(result, plot_dir)]
    if as_json:
        print_json(summary)
    else:
        _print(result, summary)
    if not result.success:
        raise SystemExit(EXIT_NOT_MET)


def _write(dev, result, out_file):
    """Write the device file with the new ``tuning:`` section, atomically: the text goes to a temporary
    file next to the target, which must load (``load_device``) and validate (the washout and the
    controllers, as ``igen simulate --washout`` and ``igen run`` read them) before it replaces the
    target (``os.replace``). A failed check leaves the target as it was."""
    path = Path(dev.path)
    text = path.read_text(encoding="utf-8")
    sc = result.scenario
    header = [f"written by igen tune {result.summary()['igen_version']}: scenario {sc.name}, "
              f"inertia {'%g x reference' % sc.inertia_ratio if sc.inertia_ratio is not None else 'explicit'}, "
              f"wheels {sc.wheel_speed_rpm:g} rpm; see README, igen tune"]
    header += [f"TARGET MISSED (igen tune exit {EXIT_NOT_MET}): {f}" for f in result.failures]
    new = write_section(text, "tuning", tuning_section(result), header)
    target = (Path(out_file) if out_file else path).resolve()   # through a symlink: update its target
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=".yaml.tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(new)
        try:                               # round trip: the file must load and validate
            check = load_device(tmp)
            validate_tuning(check)
        except DeviceFileError as exc:     # say where, in the text that was not written
            raise DeviceFileError(f"{exc.reason} (in the tuning: section igen tune would write; {target} is "
                                  "unchanged)", str(target), exc.line, exc.column, exc.key) from None
        if target.exists():
            mode = target.stat().st_mode & 0o777
        else:                              # a new file gets the mode the umask gives (mkstemp's is 0600)
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def _gyro_loop(rf) -> str:
    """The rate-filter line's verdict on the loop through the gyro: its least damped mode's decay
    or growth, or that it makes none (never 'decays at inf/s (0 Hz)')."""
    g, f, lo = rf["growth_per_s"], rf["frequency_hz"], rf.get("modes_from_hz")
    met = "" if rf["met"] else ", NOT met"
    if not np.isfinite(g):
        return (f"the loop through the gyro makes no oscillatory mode of its own"
                f"{f' at {lo:.3g} Hz and up' if lo else ''} (nothing for the filter to damp)")
    how = f"decays at {-g:.3g}/s" if g <= 0 else f"GROWS at {g:+.3g}/s"
    return f"the loop through the gyro {how} ({f:.3g} Hz; margin {rf['margin_per_s']:g}/s{met})"


def _print_design(result, wd):
    """The washout designed by the rendering (``--washout-by render``): what it scored, the wheel speed."""
    from ..sim.washout import wheel_speeds_said
    score = wd["score"]
    said = ("none inside the motors' limits" if not wd["feasible"] else
            f"renders this motion at {score:.3g} x the rendering verdict's tolerance"
            + (" (ok)" if score <= 1.0 else " (NOT within it)"))
    n = wd["simulations"]
    console.print(f"washout: designed by the rendering, as igen simulate --washout auto, margin {wd['margin']:.0%} "
                  f"({n} simulation{'s' if n != 1 else ''}, {wd['compute_s']:.1f} s): {said}", soft_wrap=True)
    if wd["wheel_speed_rpm"] is not None:
        rpm = f"{wd['wheel_speed_rpm']:g}"
        console.print(f"wheels: designed at {rpm} rpm, not the nominal speed ({wheel_speeds_said(wd['wheel_speeds'])});"
                      f" the loops are designed there, and a file written (--write, --out) records it (tuning.wheel_speed_rpm: "
                      f"igen simulate FILE --washout and igen run FILE run there unless --wheel-rpm or a scenario file "
                      f"sets a speed)", soft_wrap=True)
    if result.steering is not None:
        sr = result.steering
        console.print(f"steering: the singularity-robust inverse (threshold {sr.sr_threshold:g}, damping "
                      f"{sr.sr_damping:g}) is part of the design and written with it", soft_wrap=True)


def _print(result, s):
    gains, loops = [], []
    for m, r in s["motors"].items():
        c, w, n, t = r["controller"], r["margins"]["worst"], r["margins"]["nominal"], r["tracking"]
        J = r["plant"]["joint_inertia_kg_m2"]
        gains.append((m, J["min"] * 1e3, J["max"] * 1e3, c["kp"], c["ki"], c["kd"], c["derivative_filter_s"] * 1e3,
                      t.get("max_error_deg"), t.get("max_command"), c["output_limit"]))
        loops.append((m, w["crossover_hz"], w["phase_margin_deg"], w["upper_gain_margin_db"],
                      w["lower_gain_margin_db"], n["phase_margin_deg"], n["upper_gain_margin_db"],
                      n["lower_gain_margin_db"], w["bandwidth_hz"], w["step_overshoot_pct"],
                      w["step_settling_time_s"] * 1e3 if w["stable"] else "unstable",
                      "yes" if r["margins"]["meets"] else "NO"))
    unit = next(iter(result.plants.values())).output_unit
    console.print(f"[bold]{result.device.name}[/bold]: loops at {result.loop_rate_hz:g} Hz, sensing delay "
                  f"{result.delay_s * 1e3:g} ms, drive {next(iter(result.plants.values())).drive}")
    console.print(table(f"PID gains (output in {unit}) and tracking of the reference",
                        ["motor", "J min g m2", "J max", "kp", "ki", "kd", "Tf ms", "err deg", "cmd", "limit"], gains))
    console.print(table("Margins: worst configuration, nominal (home)",
                        ["motor", "fc Hz", "PM", "GM+ dB", "GM- dB", "PM nom", "GM+ nom", "GM- nom", "BW Hz", "OS %",
                         "ts ms", "met"], loops))
    console.print("GM+: how far the loop gain may rise, GM-: how far it may fall before the loop goes unstable "
                  "(conditionally stable: integrators in the loop); both must be at least 6 dB in size, PM 45 deg",
                  soft_wrap=True)
    wrows = []
    wd = s.get("washout_design")
    for m, f in result.washout.filters.items():
        wrows.append((m, f.kind, f.order, f.cutoff_hz, f.damping if f.order == 2 else None,
                      "-" if wd else "yes" if s.get("washout_selection", {}).get("binding", {}).get(m) else "no"))
    if wd:
        _print_design(result, wd)
    if wrows:
        console.print(table("Washout", ["motor", "returns", "order", "cutoff Hz", "damping", "limited"], wrows))
    elif wd:
        console.print("washout: none needed (eq. 8 exactly keeps every motor inside its limits along this motion)")
    else:
        console.print("washout: none needed (no motor's limit binds on this motion; --washout-on all adds one at "
                      "--min-cutoff-hz)")
    c = s.get("crossover_choice")
    if c:
        wide = c.get("widest") or {}
        console.print(f"loops: crossover at most {c['crossover_cap_hz']:.3g} Hz (widest the margins allow "
                      f"{wide.get('crossover_cap_hz', float('nan')):.3g} Hz): predicted user-torque error "
                      f"{c['predicted_rms_error']:.1%} rms (tracking {c['tracking_rms_error']:.1%} and encoder noise "
                      f"{c['encoder_noise_rms_error']:.1%} added in power; widest: {wide.get('predicted_rms_error', float('nan')):.1%})")
    for label, rf in [("", s.get("rate_filter"))] + [(f" at {rpm} rpm", r.get("rate_filter"))
                                                      for rpm, r in (s.get("schedule") or {}).items()]:
        if rf:
            est = rf.get("estimator") or {}
            lead_why = ("none: the model observer's estimate is current" if est.get("kind") == "model"
                        and rf["omega_lead_ms"] == 0.0 else rf["lead"]["lead"])
            console.print(f"rate filter{label}: {rf['cutoff_hz']:.3g} Hz, Omega lead {rf['omega_lead_ms']:.2f} ms "
                          f"({lead_why}); {_gyro_loop(rf)}; a run with these loops chooses the same")
            if est:
                console.print(f"estimator{label}: {est['chosen_by']}"
                              + ("; igen tune's band models the rate filter's lag" if est.get("kind") == "model" else ""),
                              soft_wrap=True)
            tl = rf.get("torque_loop") or {}
            if tl.get("on"):
                console.print(f"F/T torque loop{label}: crossover {tl['crossover_hz']:g} Hz, k_i {tl['ki_per_s']:.3g}/s, "
                              f"PM {min(tl['phase_margin_deg']):.0f} deg, GM {min(tl['gain_margin_db']):.1f} dB "
                              f"({tl['chosen_by']})", soft_wrap=True)
            elif tl:
                console.print(f"F/T torque loop{label}: {tl['chosen_by']}", soft_wrap=True)
            eo = rf.get("encoder_observer") or {}
            if eo:
                tried = ", ".join(f"{r['cutoff_hz']:g} Hz {r['predicted_full_band_error']:.1%}"
                                  for r in eo.get("tried", []))
                console.print(f"encoder observer{label}: {eo['cutoff_hz']:g} Hz ({eo['chosen_by']}"
                              + (f"; predicted full band {tried}" if tried else "") + ")", soft_wrap=True)
    for rpm, r in (s.get("schedule") or {}).items():
        c = r.get("crossover_choice") or {}
        console.print(f"schedule: loops at {rpm} rpm: crossover at most {c.get('crossover_cap_hz', float('nan')):.3g} Hz, "
                      f"predicted user-torque error {c.get('predicted_rms_error', float('nan')):.1%} rms")
    sel = s.get("washout_selection")
    if sel:
        prow = []
        for p in sel["peaks"]:
            for m, v in p["motors"].items():
                prow.append((p["scenario"], m, v["max_excursion_deg"], v["range_deg"], v["max_speed_rpm"],
                             v["speed_limit_rpm"], v["utilisation"]))
        console.print(table(f"Peaks with the washout (full nonlinear model, margin {sel['margin']:.0%})",
                            ["scenario", "motor", "|q| deg", "range deg", "|dq| rpm", "limit rpm", "use"], prow))
        if sel["message"]:
            err_console.print(f"[yellow]washout:[/yellow] {sel['message']}")
    ri = s.get("rendered_inertia")
    if ri:
        span = lambda b: f"{b[0]:.3g} .. {b[1]:.3g} Hz" if b else "nowhere"  # noqa: E731
        for b in ri["scenarios"]:
            console.print(f"{b['scenario']}: rendered inertia within {ri['tolerance']:.0%} of I_a over "
                          f"{span(b['band_hz'])} (washout alone: {span(b['washout_only_band_hz'])})")
    e = s["rendered_torque_error"]
    if e is not None:
        times = f" = x{e:.3g}" if e >= 1 else ""
        console.print(f"user-torque error caused by loop tracking: {e:.1%} of max|tau_des|{times} "
                      f"(tolerance {s['rendered_torque_error_tolerance']:.0%})")
    for w in s["warnings"]:
        err_console.print(f"[yellow]warning:[/yellow] {w}", soft_wrap=True)
    if "written" in s:
        console.print(f"wrote the tuning: section to {s['written']}")
    for p in s.get("plots", []):
        console.print(f"wrote {p}")
