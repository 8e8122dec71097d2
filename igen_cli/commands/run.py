"""``igen run``: the real-time loop on the bench (simulated by default), with the paper's experiments."""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path

import click

from ..config import limits
from ..config.units import rad_s_to_rpm, rpm_to_rad_s
from ..device import DEFAULT_DEVICE, load_device
from ..report.console import console, escape, fmt, message, print_json, table
from ..report.outputs import write_json
from .main import cli
from .types import OutDir
from .options import pop_scenario_options, require_positive_inertia, scenario_from_options, scenario_options

EXPERIMENT_DEVICE = "prototype"
NOT_FOR_RUN = ("rate", "method", "rtol", "atol")
"""Scenario options ``igen run`` does not offer: the bench has its own loop rate and fixed-step plant."""
EXPERIMENT_SETS = {"fig7": ("inertia", "inertia_ratio", "wheel_rpm"), "video": ("wheel_rpm",)}
"""Options an experiment sets itself, so giving them would be silently overridden: refused."""
EXIT_USER_ABORT = 130


def _faults(ctx, param, values):
    from ..bench.simbench import FAULT_KINDS
    out = {}
    for item in values:
        kind, sep, t = item.partition("@")
        if kind not in FAULT_KINDS or not sep:
            raise click.BadParameter(f"expected KIND@SECONDS with KIND one of {', '.join(FAULT_KINDS)}; got {item!r}")
        try:
            out[kind] = float(t)
        except ValueError:
            raise click.BadParameter(f"expected KIND@SECONDS, got {item!r}") from None
        if not (out[kind] >= 0 and math.isfinite(out[kind])):
            raise click.BadParameter(f"the bench time must be a finite number of seconds >= 0, got {item!r}")
    return out


def _tolerance(ctx, param, value):
    if value is None:
        return None
    parts = [p.strip() for p in value.split(",")]
    try:
        pct = [float(p) for p in parts]
    except ValueError:
        raise click.BadParameter(f"expected IN_BAND_PCT[,FULL_BAND_PCT], got {value!r}") from None
    if len(pct) not in (1, 2) or not all(math.isfinite(p) and 0 < p <= 1e4 for p in pct):
        raise click.BadParameter(f"expected one or two percentages in (0, 10000], got {value!r}")
    return (pct[0], pct[1] if len(pct) == 2 else None)


@cli.command("run")
@click.argument("device", required=False)
@scenario_options(without=NOT_FOR_RUN)
@click.option("--bench", type=click.Choice(["sim", "hardware"]), default=None,
              help="Backends: sim (simulated bench) or hardware (the device file's bench: section). "
                   "Default: the bench: section, or sim without one.")
@click.option("--experiment", type=click.Choice(["fig7", "video"]), default=None,
              help="fig7: render 0.5, 1, 1.5, 2.5 x I_t, wheels 0 rpm (one run each; a fault stops the "
                   "experiment, except a limit-hit on the simulated bench). video: gimbals follow "
                   "50 deg @ 1 Hz and 35 deg @ 0.7 Hz, wheels 750 rpm, F/T vs eq. 5. Default device: prototype.")
@click.option("--out", "out_dir", type=OutDir(), default=Path("igen-run"),
              show_default=True, help="Directory for log/, log.csv and summary.json.")
@click.option("--realtime", is_flag=True, help="Pace the simulated bench on the wall clock (hardware always is).")
@click.option("--seed", type=click.IntRange(0, 2**32 - 1), default=0, show_default=True,
              help="Seed of the simulated bench's noise and bias.")
@click.option("--inject-fault", "faults", multiple=True, callback=_faults, metavar="KIND@SECONDS",
              help="Simulated bench: inject a fault at a bench time (repeatable), e.g. drive-fault@1.2.")
@click.option("--plant", "plant", default=None, metavar="TRUE_DEVICE",
              help="Simulated bench: build the plant from this device file (mass properties, friction, "
                   "IMU alignment, F/T offset/scale, sensing delay of its bench: section) while the "
                   "controller keeps DEVICE: model error rehearsed.")
@click.option("--tolerance", callback=_tolerance, metavar="IN_PCT[,FULL_PCT]",
              help="The verdict's tolerated relative rms error of the rendered torque against eq. 7, in "
                   "percent: in band (< 5 Hz) and full band [bench.verdict: of the device file, else 10,25].")
@click.option("--force", is_flag=True,
              help="Run even when the pre-check finds a declared motor, or the gyro's full scale, short "
                   "(a margin < 1 along the bench's motion); the warning is still printed.")
@click.option("--loop", "loop", type=click.Choice(["auto", "compiled", "python"]), default=None,
              help="Virtual clock, simulated bench: auto (default; env IGEN_BENCH_LOOP) runs the ticks in "
                   "compiled blocks when it can (the same ticks as the Python loop, faster), python forces "
                   "the Python loop, compiled refuses a run it cannot compile. The summary's timing.loop "
                   "says which ran.")
@click.option("--torque-loop-hz", "torque_loop_hz", default=None, metavar="HZ|auto|off",
              help="The F/T torque loop's crossover (bench.torque_loop.crossover_hz): a number > 0 (refused "
                   "without 45 deg / 6 dB margins on the linearised loop), auto (the fastest of 3, 2, 1, "
                   "0.5 Hz with them; off on a real F/T) or off [the device file's, else auto].")
@click.option("--estimator", "estimator", type=click.Choice(["auto", "model", "rate-filter"]), default=None,
              help="Omega / Omega_dot from (bench.estimator.kind): model (the device's forward dynamics from "
                   "the F/T and the drives' currents, the gyro correcting it; refused where its design on the "
                   "linearised loop finds none), rate-filter (the differentiated gyro), auto (model where it "
                   "renders better and holds; the rate filter on a real F/T) [the device file's, else auto].")
@click.option("--json", "as_json", is_flag=True, help="Print summary.json to stdout (no live panel).")
def run_command(device, bench, experiment, out_dir, realtime, seed, faults, plant, tolerance, force, loop,
                torque_loop_hz, estimator, as_json, **kw):
    """Run the real-time loop on DEVICE: IMU -> estimate -> rendering law -> PIDs -> motors.

    Without hardware this runs the simulated bench (the device's forward dynamics moved by a
    simulated hand along the scenario motion, MPU6050/encoder/drive/Mini40 models) on a virtual
    clock, faster than real time. The run is: gyro bias calibration at rest, flywheel spin-up, then
    --duration seconds of rendering. Before it, a pre-check along the bench's own motion refuses a
    run the declared motors (or the gyro's range) cannot do (exit 22, unless --force); after it, the verdict: exit 0 only
    when the rendered torque stayed within --tolerance of eq. 7 (else rendering-error, exit 21) and
    the pre-check passed (a forced run that held is motors-short, exit 23). A
    fault ends the run in the safe state with its code (a divergence seen online: 20; see README).

    \b
    Examples:
      igen run                                   # default device, simulated bench, eq. 9 motion
      igen run prototype --inertia-ratio 1.5 --wheel-rpm 0 --out out/run
      igen run --experiment fig7 --force         # Fig. 7 on the prototype (2.5 I_t is short of range)
      igen run --experiment video --realtime
      igen run prototype --inject-fault drive-fault@1.5   # rehearse the fault path
      igen run mydevice.yaml --bench hardware    # real IMU, EPOS4 drives, Net F/T
      igen run prototype --experiment video --plant true.yaml   # a plant that is not the model
    """
    from ..bench.backends import bench_config
    from ..bench.loop import CtrlCGuard
    from ..bench.spinup import spinup_seconds
    from ..bench.session import FIG7_MOTION, FIG7_RATIOS, VIDEO_WHEEL_RPM, run_session, video_trajectory
    from ..sim.motion import AxisSine
    from ..sim.precheck import MOTORS_SHORT, REFUSED_CODE, precheck
    from ..sim.verdict import tolerance_from

    options = pop_scenario_options(kw)
    clash = [k for k in EXPERIMENT_SETS.get(experiment, ()) if options.get(k) is not None]
    if clash:
        names = ", ".join("--" + k.replace("_", "-") for k in clash)
        raise click.UsageError(f"--experiment {experiment} sets {names} itself; drop {names}")
    scenario = scenario_from_options(options)
    dev = load_device(device or (EXPERIMENT_DEVICE if experiment else DEFAULT_DEVICE))
    plant_dev = load_device(plant) if plant else None
    if not experiment:      # the bench runs the tuning's loops and washout: at the speed they were designed at
        from ..sim.washout import at_tuned_wheel_speed
        scenario, note = at_tuned_wheel_speed(dev, scenario)
        if note:                # stderr: said with --json too
            message(note, label="note", style="cyan")
    runs = []
    if experiment == "fig7":
        if scenario.motion == AxisSine():      # no motion option given: Fig. 7's own default
            scenario = scenario.with_(motion=FIG7_MOTION)
        runs = [(f"fig7-{r:g}It", scenario.with_(inertia_ratio=r, wheel_speed_rpm=0.0), {}) for r in FIG7_RATIOS]
    elif experiment == "video":
        runs = [("video", scenario.with_(wheel_speed_rpm=VIDEO_WHEEL_RPM),
                 {"mode": "trajectory", "trajectory": video_trajectory})]
    else:
        runs = [(None, scenario, {})]
    for _, sc, extra in runs:
        sc.check()              # a motion log shorter than the run: bad input (exit 1), before the pre-check
        if extra.get("mode", "render") == "render":
            require_positive_inertia(sc, dev, "igen run")
            if sc.duration_s < MIN_JUDGED_S:
                raise click.BadParameter(
                    f"{sc.duration_s:g} s of rendering cannot be judged: the verdict separates the band below "
                    f"its 5 Hz edge, which needs at least {MIN_JUDGED_S:g} s (shorter runs gave 20-190 % "
                    "errors that were the start's transient, not the rendering)", param_hint="--duration")
    cfg = bench_config(dev, bench)
    if torque_loop_hz is not None:
        setting = _torque_loop_setting(torque_loop_hz, 0.5 * cfg["loop_rate_hz"])
        if isinstance(setting, float) and cfg["ft"]["backend"] == "none":
            raise click.BadParameter("the torque loop closes on the F/T sensors, and the device's bench.ft.backend "
                                     "is none", param_hint="--torque-loop-hz")
        cfg["torque_loop"] = {**cfg["torque_loop"], "crossover_hz": setting, "set_by": "--torque-loop-hz"}
    if estimator is not None:
        cfg["estimator"] = {**cfg["estimator"], "kind": estimator, "set_by": "--estimator"}
    for _, sc, _ in runs:            # the log's size, up front: rows = loop rate x bench time
        spin, _ = spinup_seconds(dev, rpm_to_rad_s(sc.wheel_speed_rpm), cfg["spinup_s"])
        limits.check("samples", cfg["loop_rate_hz"] * (cfg["calibration_s"] + spin + sc.duration_s),
                     "the bench log's length in samples (loop rate x (calibration + spin-up + --duration))",
                     hint="lower --duration or bench.loop_rate_hz")
    if tolerance:           # the run's verdict, which the estimator's design scores its prediction on too
        cfg["verdict"] = {**cfg["verdict"], **{k: v for k, v in zip(("in_band_error_pct", "full_band_error_pct"),
                                                                    tolerance) if v is not None}}
    tol = tolerance_from(cfg["verdict"])
    checks = {}
    for name, sc, extra in runs:      # a run that renders nothing still reads the hand's motion: its gyro
        chk = checks[name] = precheck(dev, sc, cfg, motors=extra.get("mode", "render") == "render")
        if not chk["ok"]:
            label = f" ({name})" if name else ""
            message(f"the declared motors or gyro cannot do this run along the bench's motion: {chk['message']}",
                    label=f"warning{label}", style="yellow")
    if any(not c["ok"] for c in checks.values()) and not force:
        message("a margin < 1 (see above); --force runs it anyway", label="refused")
        if as_json:         # the refusal as the run's JSON would say it (no bench ran: no summary.json)
            print_json({"status": "refused", "exit_code": REFUSED_CODE,
                        "message": "the pre-check found a declared motor or the gyro short; --force runs it anyway",
                        "precheck": {name or "run": c for name, c in checks.items()}})
        raise SystemExit(REFUSED_CODE)
    live = not as_json and sys.stdout.isatty()
    summaries, worst = [], None
    with CtrlCGuard() as guard:      # a second Ctrl-C cannot cut the safe state, the log or the summary
        for name, sc, extra in runs:
            sub = out_dir / name if name else out_dir
            with _run_log(sub), _Live(live, dev) as panel:
                result = run_session(dev, sc, sub, bench=bench, realtime=realtime, seed=seed, faults=faults,
                                     experiment=experiment, on_tick=panel.on_tick if live else None,
                                     plant=plant_dev, tolerance=tol, loop=loop, config=cfg,
                                     precheck=checks.get(name), **extra)
            s = result.summary
            summaries.append(s)
            if not as_json:
                _print_summary(s, sub)
            if not result.success and (worst is None or _severity(result) > _severity(worst)):
                worst = result          # the exit code is the most serious run's (a fault over a verdict)
            if result.loop.status != "ok" and (result.config["hardware"] or result.loop.status != "limit-hit"):
                break       # a fault other than a limit (or any fault on hardware): no further run
            if guard.presses:
                break       # Ctrl-C while this run's summary was secured: no further run
        if experiment:
            write_json(out_dir / "experiment.json", {"experiment": experiment, "runs": summaries})
    if as_json:
        print_json(summaries[0] if len(summaries) == 1 else {"experiment": experiment, "runs": summaries})
    if worst is not None:
        what = ("fault" if worst.loop.status != "ok" else "not ok" if worst.status == MOTORS_SHORT
                else "not rendered")
        message(worst.message, label=f"{what} ({worst.status})")
        raise SystemExit(worst.code)
    if guard.presses:
        message("stopped by the user (Ctrl-C) after the run; its summary is complete", label="user-abort")
        raise SystemExit(EXIT_USER_ABORT)


MIN_JUDGED_S = 0.2
"""The shortest rendering ``igen run`` accepts (``--duration``): one period of the verdict's 5 Hz band
edge (0.001 s ended in a KeyError, 0.01-0.1 s in 20-190 % errors that were the start's transient)."""


def _severity(result):
    """How serious a run's outcome is, for the exit code of several runs (``--experiment``): a fault
    (the motors stopped) over a rendering outside its tolerance over a forced run that held."""
    from ..sim.precheck import MOTORS_SHORT
    if result.loop.status != "ok":
        return 3
    return 1 if result.status == MOTORS_SHORT else 2


class _run_log:
    """Bench diagnostics (logger ``igen.bench``: faults, failed deactivate/cleanup, a second Ctrl-C)
    to ``run.log`` in the run's directory, and at warning level to the terminal (escaped)."""

    def __init__(self, out_dir):
        self.out_dir = Path(out_dir)
        self.handlers = []

    def __enter__(self):
        self.out_dir.mkdir(parents=True, exist_ok=True)
        logger = logging.getLogger("igen.bench")
        logger.setLevel(logging.DEBUG)
        fh = logging.FileHandler(self.out_dir / "run.log", encoding="utf-8")
        fh.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        term = _TerminalHandler(logging.WARNING)
        self.handlers = [fh, term]
        for h in self.handlers:
            logger.addHandler(h)
        return self

    def __exit__(self, *exc):
        logger = logging.getLogger("igen.bench")
        for h in self.handlers:
            logger.removeHandler(h)
            h.close()
        return False


class _TerminalHandler(logging.Handler):
    def emit(self, record):
        try:
            text = record.getMessage()
            if record.exc_info and record.exc_info[1] is not None:
                text += f" ({type(record.exc_info[1]).__name__}: {record.exc_info[1]})"
            message(text, label=record.levelname.lower(), style="yellow" if record.levelno < logging.ERROR else "red")
        except Exception:  # noqa: BLE001 - logging must never raise into the loop's shutdown
            self.handleError(record)


class _Live:
    """The live panel: loop rate, jitter, motors, torques, as plain text refreshed 4 times a second
    from the loop's own callback, after the tick's work (its slack).

    Why not rich's auto-refresh thread and tables (as before): that thread renders holding the GIL
    (two rich tables: 5.3 ms a refresh, measured), so the loop, waking for its deadline, waited for
    the GIL: compute p99 450 us, overruns with the panel on (``benchmarks/bench_loop.py --panel``).
    Plain text through ``Live`` costs ~0.4 ms, once every 250 ticks, in the tick's slack."""

    REFRESH_S = 0.25

    def __init__(self, enabled, device):
        self.enabled, self.device = enabled, device
        self.live = None
        self._last = -1.0

    def __enter__(self):
        if self.enabled:
            from rich.live import Live
            self.live = Live(console=console, auto_refresh=False, transient=True)
            self.live.__enter__()
        return self

    def __exit__(self, *exc):
        if self.live is not None:
            self.live.__exit__(*exc)

    def on_tick(self, k, t, row, timing):
        if self.live is None or t - self._last < self.REFRESH_S:
            return
        self._last = t
        from rich.text import Text
        n = self.device.tree.n_motors
        i = 3 + 9
        q, dq, cur = row[i:i + n], row[i + n:i + 2 * n], row[i + 2 * n:i + 3 * n]
        j = i + 8 * n
        des, model, ft = row[j:j + 3] * 1e3, row[j + 3:j + 6] * 1e3, row[j + 6:j + 9] * 1e3
        lines = [f"t = {t:.2f} s  phase {int(row[1])}  jitter {timing[0]:.0f} us  compute {timing[1]:.0f} us  "
                 f"overruns {int(timing[2])}",
                 f"{'motor':<12} {'q deg':>9} {'dq rpm':>10} {'i A':>8}"]
        for k_, m in enumerate(self.device.tree.motors):
            lines.append(f"{m[:12]:<12} {math.degrees(q[k_]):9.2f} {rad_s_to_rpm(dq[k_]):10.1f} {cur[k_]:8.3f}")
        lines.append(f"{'torque on the frame (mN m)':<28} {'x':>8} {'y':>8} {'z':>8}")
        for label, v in (("prescribed eq. 7", des), ("model eq. 5", model), ("measured F/T", ft)):
            lines.append(f"{label:<28} {v[0]:8.2f} {v[1]:8.2f} {v[2]:8.2f}")
        self.live.update(Text("\n".join(lines)), refresh=True)


def _print_summary(s, out_dir):
    console.print(f"[bold]{escape(s['device']['name'])}[/bold] on the {escape(s['bench']['motors'])} bench "
                  f"({escape(s['bench']['clock'])} clock), {s['t_end_s']:.3f} s, {s['samples']} samples, "
                  f"status [bold]{escape(s['status'])}[/bold]" + (f": {escape(s['message'])}" if s["message"] else ""))
    rows = [(m, p["max_angle_deg"], p["max_speed_rpm"], p["max_current_A"], p["max_torque_Nm"] * 1e3,
             p["rms_tracking_error_deg"]) for m, p in s["motors"].items()]
    console.print(table("Motors", ["motor", "|q| deg", "|dq| rpm", "|i| A", "|tau| mN m", "rms err deg"], rows))
    tm = s["timing"]
    checks = []
    if s["rendering"]:
        r = s["rendering"]
        checks += [("rendered vs prescribed: rms|tau_ft - tau_des| / rms|tau_des|", r["relative_rms_error"]),
                   ("  same, both low-passed at 5 Hz", r.get("relative_rms_error_5hz")),
                   ("rms prescribed torque (mN m)", r["rms_prescribed_Nm"] * 1e3)]
    judged = (s["rendering"] or {}) if (s["rendering"] or {}).get("judges") else (s["model_check"] or {})
    if judged.get("judges"):
        tol = judged["tolerance"]
        checks.append((f"verdict (judged on {' and '.join(judged['judged_on'])}, vs {judged['reference']})",
                       "ok" if judged["ok"] else "OUTSIDE TOLERANCE" if not judged.get("within_tolerance", False)
                       else f"NOT OK: stopped at {s['t_end_s']:.3f} s ({s['status']}); within tolerance until then"))
        for j, v in judged["judges"].items():
            checks.append((f"  {j}: in band < {tol['in_band_hz']:g} Hz / full band (tol {tol['in_band_error']:.0%} / "
                           f"{tol['full_band_error']:.0%})", f"{v['in_band_error']:.1%} / {v['full_band_error']:.1%}"
                           if "in_band_error" in v else "; ".join(v.get("failed", ["not judged"]))))
            if "worst_window_in_band_error" in v:     # not where there were no samples to judge
                checks.append((f"  {j}: worst {tol['window_s']:g}-s window, in band / full band",
                               f"{v['worst_window_in_band_error']:.1%} / {v['worst_window_full_band_error']:.1%}"))
        checks.append(("  error above 10 Hz, rms (mN m)", judged["vibration_rms_Nm"] * 1e3))
        lim = judged["limits"]
        checks.append(("  saturated ticks", f"{lim['saturated_ticks_fraction']:.1%}"))
        use = {**lim["gimbal_travel_over_range"], **lim["wheel_speed_over_limit"]}
        if use:
            checks.append(("  peak travel / range, speed / limit", ", ".join(f"{m} {v:.2f}" for m, v in use.items())))
        checks.append(("  closest singularity (sigma_min/sigma_max)", lim["min_singularity_measure"]))
        clip = lim.get("gyro_clipped") or {}
        if clip.get("samples"):
            checks.append(("  gyro at its full scale", f"{clip['samples']} samples ({clip['fraction']:.2%}), axes "
                                                      f"{', '.join(clip['axes'])}, first at t = {clip['first_t_s']:.3f} s"))
    if s.get("precheck", {}).get("checked"):
        pc = s["precheck"]
        checks.append(("pre-check along the bench's motion", "ok" if pc["ok"] else
                       ("FORCED: " if pc["forced"] else "") + pc["message"]))
    if s["model_check"]:
        checks.append(("model check: rms|tau_ft - tau_eq5| / rms|tau_ft|", s["model_check"]["relative_rms_error"]))
        checks.append(("  same, both low-passed at 5 Hz", s["model_check"].get("relative_rms_error_5hz")))
    checks += [("jitter p50 / p99 / max (us)", f"{tm['jitter_p50_us']:.0f} / {tm['jitter_p99_us']:.0f} / "
                                               f"{tm['jitter_max_us']:.0f}"),
               ("compute p50 / p99 (us)", f"{tm['compute_p50_us']:.0f} / {tm['compute_p99_us']:.0f}"),
               ("overruns", tm["overruns"]), ("speed (x real time)", tm["speed_x_realtime"]),
               ("estimator", s["estimator"].get("chosen_by", "rate filter")),
               ("Omega filter cut-off (Hz) / delay (ms)", f"{s['estimator']['cutoff_hz']:g} / {s['estimator']['delay_ms']:.3g}"),
               ("Omega lead (ms)", _lead_line(s["estimator"])),
               ("encoder observer", _encoder_observer_line(s["estimator"].get("encoder_observer"))),
               ("washout", s["washout"]),
               ("nutation damper", _nutation_line(s["bench"].get("nutation"))),
               ("F/T torque loop", _torque_loop_line(s["bench"].get("torque_loop")))]
    console.print(table("Checks", ["quantity", "value"], [(k, fmt(v, 3)) for k, v in checks]))
    console.print(escape(f"wrote {out_dir / 'log'}, {out_dir / 'log.csv'}, {out_dir / 'summary.json'}"))


def _lead_line(est):
    """The lead and where it came from (``estimator.lead``: :func:`~igen_cli.control.rate_loop.design_lead`)."""
    why = (est.get("lead") or {}).get("lead", "")
    lead = f"{est['omega_lead_ms']:.2f}"
    if why.startswith("designed"):
        return f"{lead}, designed (the estimate's lag {est['lead']['estimate_lag_ms']:.2f})"
    return f"{lead}, {why}" if why else lead


def _encoder_observer_line(eo):
    """The observed motors, the cut-off and where it came from (``estimator.encoder_observer``:
    :func:`~igen_cli.control.joint_observer.cutoff_for_run`)."""
    if not eo:
        return None
    if not eo["observed"]:
        return "none observed"
    why = (eo.get("cutoff") or {}).get("chosen_by", "")
    how = "designed (1, 2 or 4 Hz)" if why.startswith("designed") else why
    return f"{', '.join(eo['observed'])} at {eo['cutoff_hz']:g} Hz, {how}"


def _torque_loop_setting(text, nyquist_hz):
    """``--torque-loop-hz``: a crossover in (0, ``nyquist_hz``) Hz, ``auto`` or ``off`` (None)."""
    t = text.strip().lower()
    if t in ("auto", "off"):
        return None if t == "off" else "auto"
    try:
        f = float(t)
    except ValueError:
        f = math.nan
    if not 0.0 < f < nyquist_hz:
        raise click.BadParameter(f"{text!r} is not a crossover in (0, {nyquist_hz:g}) Hz (below the loop rate's "
                                 f"Nyquist frequency), auto or off", param_hint="--torque-loop-hz")
    return f


def _torque_loop_line(note):
    """The summary's ``bench.torque_loop`` in one line of the checks table."""
    if not note or not note.get("on"):
        return (note or {}).get("chosen_by", "off")
    return (f"crossover {note['crossover_hz']:g} Hz, k_i {note['ki_per_s']:.3g}/s, PM {min(note['phase_margin_deg']):.0f} "
            f"deg, GM {min(note['gain_margin_db']):.1f} dB, F/T {note['ft_delay_ticks']} ticks late; correction rms "
            f"{note['correction_rms_Nm'] * 1e3:.3g} mN m ({note['correction_rms_of_prescribed']:.1%} of eq. 7's), "
            f"max {note['correction_max_Nm'] * 1e3:.3g} mN m (limit {note['limit_Nm'] * 1e3:.3g})")


def _nutation_line(note):
    """The summary's ``bench.nutation`` in one line of the checks table."""
    if not note:
        return "-"
    if note["damping"] == "on":
        weak = "weak (corner in the band, c capped), " if "weak" in note["reason"] else ""
        return (f"on: {weak}mode {note['frequency_hz']:.3g} Hz, high-pass {note['corner_hz']:.3g} Hz, "
                f"c {note['c_per_s']:.3g}/s, damping ratio {note['damping_ratio_linearised']:.2g}")
    return f"off: {note['reason']}"
