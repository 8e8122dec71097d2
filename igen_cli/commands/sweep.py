"""``igen sweep``: motor requirements against the rendered inertia (Fig. 4), and motor selection."""

from __future__ import annotations

import csv
from pathlib import Path

import click
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from ..config import limits
from ..device import load_device
from ..errors import IgenError
from ..report.console import console, err_console, escape, live_progress, message, print_json, table
from ..report.outputs import write_csv, write_json, write_stability, write_sweep
from ..sim.scenario import ratios_problem
from ..sim.sweep import (EXECUTORS, default_jobs, parse_param, parse_values, prepare_sweep, resume_results,
                         run_sweep, sweep_tolerance)
from .main import cli
from .types import FiniteRange, OutDir
from .options import pop_scenario_options, scenario_from_options, scenario_options

EXIT_POINTS_FAILED = 3
DEFAULT_RATIOS = "0:10:0.5"
DEFAULT_BENCH_RATIOS = "0.5,1,1.5,2,2.5"


def _wheel_rpm(ctx, param, value):
    if value is None:
        return None
    try:
        values = parse_values(value)
    except IgenError as exc:
        raise click.BadParameter(str(exc)) from None
    from ..sim.scenario import LIMITS
    lo, hi = LIMITS["wheel_speed_rpm"]
    bad = [v for v in values if not lo <= v <= hi]
    if bad:
        raise click.BadParameter(f"wheel speeds must be in {lo:g}..{hi:g} rpm, got {bad[0]:g}")
    return values


def _seeds(ctx, param, value):
    if value is None:
        return None
    try:
        seeds = tuple(int(v) for v in value.replace(" ", "").split(",") if v != "")
    except ValueError:
        raise click.BadParameter(f"expected comma-separated integers, got {value!r}") from None
    if not seeds or any(s < 0 or s >= 2 ** 32 for s in seeds):
        raise click.BadParameter("seeds must be integers in 0..2^32-1")
    return seeds


def _ratios(ctx, param, value):
    if value is None:
        return None
    try:
        ratios = parse_values(value)
    except IgenError as exc:
        raise click.BadParameter(str(exc)) from None
    why = ratios_problem(ratios)
    if why:
        raise click.BadParameter(why)
    return ratios


def _file_sets(path, *key):
    """True when the scenario file at ``path`` (None: no file) gives the key ``key`` (already
    validated by the scenario's load)."""
    if not path:
        return False
    from ..config.loader import load
    node = load(path).data
    for k in key:
        node = node.get(k) if isinstance(node, dict) else None
    return node is not None


def _params(ctx, param, values):
    try:
        return tuple(parse_param(v) for v in values)
    except IgenError as exc:
        raise click.BadParameter(str(exc)) from None


@cli.command("sweep")
@click.argument("devices", nargs=-1, required=True)
@scenario_options(without=("inertia", "inertia_ratio", "wheel_rpm"),
                  rtol_default="1e-8 for a design sweep, the scenario file's integrator.rtol if it has one")
@click.option("--wheel-rpm", "wheel_rpm", callback=_wheel_rpm, metavar="RPM|R1,R2|START:STOP:STEP",
              help="Initial flywheel speed [500]; several values sweep it (as --param wheel_speed_rpm=...).")
@click.option("--ratios", callback=_ratios, metavar="START:STOP:STEP|K1,K2",
              help="Inertia ratios k: I_a = k x basis (STOP included) [the scenario file's sweep.ratios, "
                   "else 0:10:0.5].")
@click.option("--basis", type=FiniteRange(0, 10, min_open=True), metavar="KG_M2",
              help="Basis of the ratios in kg m^2 per axis (the paper: I_t = 5.11e-3). "
                   "Default: the scenario file's sweep.basis_kg_m2, else each device's reference inertia.")
@click.option("--param", "params", multiple=True, callback=_params, metavar="KEY=V1,V2|KEY=START:STOP:STEP",
              help="Also sweep a numeric key of the device file (params.ring.mass_kg, "
                   "params.flywheel.inertia_kg_m2[2]) or of the scenario (wheel_speed_rpm, ...); "
                   "repeat for a grid.")
@click.option("--jobs", "-j", type=click.IntRange(1, 1024), default=None,
              help=f"Worker processes for --executor local [all cores: {default_jobs()}]; 1 runs in this process.")
@click.option("--executor", type=click.Choice(EXECUTORS), default="local", show_default=True,
              help="local: this machine's cores; dask: an existing dask.distributed cluster.")
@click.option("--scheduler", metavar="ADDRESS", help="Dask scheduler address for --executor dask (tcp://host:8786).")
@click.option("--out", "out_dir", type=OutDir(), default=Path("igen-sweep"),
              show_default=True, help="Directory for sweep.csv, summary.json (and sweep.png).")
@click.option("--plot", is_flag=True, help="Also write sweep.png: peak speed and torque against I_a/basis (Fig. 4).")
@click.option("--bench", is_flag=True,
              help="The stability map: one simulated-bench run (igen run, judged by its verdict) per point and "
                   "seed, with the motor margins along the bench's motion; writes stability.csv and "
                   "stability-DEVICE.png.")
@click.option("--seeds", callback=_seeds, metavar="S1,S2", help="--bench: seeds of the simulated bench [0].")
@click.option("--resume", is_flag=True,
              help="Continue a sweep that was stopped: the points already in OUT/sweep.csv are kept, not run again "
                   "(same devices, grid and options).")
@click.option("--json", "as_json", is_flag=True, help="Print summary.json to stdout instead of the tables.")
def sweep_command(devices, ratios, basis, params, jobs, executor, scheduler, out_dir, plot, bench, seeds, as_json,
                  wheel_rpm, resume, **kw):
    """Peak motor speed, torque, acceleration and power of DEVICE(s) against the rendered inertia.

    Every point is an `igen simulate` run (same scenario options; ratios of one device are
    integrated together in batches); one failed point (near a singularity, solver failure) is
    recorded and the sweep goes on. With a `motors:` section in the
    device file the margins of each motor and the renderable range of ratios are reported too.
    A design sweep integrates at rtol 1e-8 unless --rtol or the scenario file's integrator.rtol
    says otherwise (its figures agree with 1e-10's to 3.4e-7, in 0.6 of the time).

    \b
    Examples:
      igen sweep dgg flywheels --scenario scenarios/paper-fig4.yaml --plot     # the paper's Fig. 4
      igen sweep dgg flywheels --ratios 0:10:0.5 --basis 5.11e-3
      igen sweep prototype --ratios 0.5:2.5:0.25 --wheel-rpm 0             # margins of the motors
      igen sweep flywheels --param params.ring.mass_kg=0.08,0.102,0.12 --ratios 1:5:1
      igen sweep dgg --param wheel_speed_rpm=500:2000:500 --param params.flywheel.inertia_kg_m2[2]=5e-4,7e-4
      igen sweep dgg --executor dask --scheduler tcp://10.0.0.5:8786 --ratios 0:10:0.1
      igen sweep flywheels --bench --wheel-rpm 0,500,1000,2000 --ratios 0.5,1,1.5,2,2.5 --duration 20 --seeds 0,1,2
    """
    if executor == "dask" and not scheduler:
        raise click.UsageError("--executor dask needs --scheduler ADDRESS")
    if scheduler and executor != "dask":
        raise click.UsageError("--scheduler applies to --executor dask")
    if jobs is not None and executor == "dask":
        raise click.UsageError("--jobs applies to --executor local (the Dask cluster has its own workers)")
    options = pop_scenario_options(kw)
    scenario = scenario_from_options(options)
    if not bench:       # the bench's plant steps at its tick; a design sweep's integrator at SWEEP_RTOL
        scenario = sweep_tolerance(scenario, options.get("rtol") is not None or
                                   _file_sets(options.get("scenario_file"), "integrator", "rtol"))
    if wheel_rpm is not None:
        if any(p.key == "wheel_speed_rpm" for p in params):
            raise click.UsageError("give the wheel speeds with --wheel-rpm or --param wheel_speed_rpm, not both")
        if len(wheel_rpm) == 1:
            scenario = scenario.with_(wheel_speed_rpm=wheel_rpm[0], wheel_speed_set=True)
        else:
            params = tuple(params) + (parse_param("wheel_speed_rpm=" + ",".join(repr(v) for v in wheel_rpm)),)
    if seeds is not None and not bench:
        raise click.UsageError("--seeds applies to --bench (the simulated bench's noise)")
    if bench:
        if resume:
            raise click.UsageError("--resume applies to the design sweep, not yet to --bench")
        if basis is not None:
            raise click.UsageError("--bench renders k x each device's reference inertia: drop --basis")
        if ratios is None:
            ratios = scenario.sweep_ratios or _ratios(None, None, DEFAULT_BENCH_RATIOS)
        return _bench_map(devices, scenario, ratios, params, seeds or (0,), jobs, executor, scheduler, out_dir,
                          as_json)
    if ratios is None:
        ratios = scenario.sweep_ratios or _ratios(None, None, DEFAULT_RATIOS)
    if basis is None:
        basis = scenario.sweep_basis_kg_m2
    limits.check("samples", scenario.rate_hz * scenario.duration_s + 1,
                 "each point's length in samples (--rate x --duration)")
    grid = len(devices) * len(ratios)
    for axis in params:
        grid *= len(axis.values)
    limits.check("grid_points", grid, "the sweep's grid (devices x ratios x --param values)")
    devs = [load_device(d) for d in devices]
    plan = prepare_sweep(devs, scenario, ratios, basis, params)
    out_dir = Path(out_dir)
    _same_scenario(out_dir, scenario, resume)
    done = _resume(plan, out_dir / "sweep.csv") if resume else {}
    with Progress(TextColumn("sweeping"), BarColumn(), MofNCompleteColumn(), TextColumn("points"),
                  TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(), console=err_console,
                  transient=True, disable=not live_progress(as_json)) as bar, \
            _CsvStream(out_dir / "sweep.csv", plan, append=bool(resume)) as stream:
        task = bar.add_task("sweep", total=None)
        result = run_sweep(plan, jobs=jobs, executor=executor, scheduler=scheduler, on_result=stream.write,
                           progress=lambda done, total: bar.update(task, completed=done, total=total), done=done)
    summary = write_sweep(result, out_dir)
    if plot:
        from ..report.sweep_plot import plot_sweep
        summary["plot"] = str(plot_sweep(result, out_dir / "sweep.png"))
        write_json(out_dir / "summary.json", summary)
    if as_json:
        print_json(summary)
    else:
        _print(result, summary, out_dir)
    if not result.success:
        message(f"{result.message} (see status in sweep.csv)", label="warning", style="yellow")
        raise SystemExit(EXIT_POINTS_FAILED)


class _CsvStream:
    """sweep.csv written one row as each point finishes (flushed), so a killed sweep keeps what it
    computed and ``--resume`` can continue. ``append``: after the rows of a resumed CSV."""

    def __init__(self, path, plan, append=False):
        self.path, self.plan, self.append = Path(path), plan, append
        self.cols = plan.columns()

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fresh = not (self.append and self.path.exists())
        self.fh = self.path.open("w" if fresh else "a", newline="")
        self.w = csv.writer(self.fh, lineterminator="\n")     # serialize.write_csv's format, row by row
        if fresh:
            self.w.writerow(self.cols)
            self.fh.flush()
        return self

    def write(self, point, result):
        row = self.plan.row(point, result, self.cols)
        self.w.writerow([row[c] for c in self.cols])
        self.fh.flush()

    def __exit__(self, *exc):
        self.fh.close()
        return False


PLAN_FILE = "sweep-scenario.json"
"""Written at a design sweep's start: the scenario its points share (as ``summary.json``'s
``scenario``), so that ``--resume`` can refuse to mix rows computed with other options."""


def _same_scenario(out_dir, scenario, resume):
    """Write ``OUT/sweep-scenario.json``; with ``--resume``, first refuse a ``sweep.csv`` whose
    sweep had another scenario (motion, duration, rate, integrator, ...: a kept row would sit beside
    rows of another computation), and warn when a sweep from before this file cannot be checked."""
    import json
    from ..serialize import to_jsonable
    path, now = out_dir / PLAN_FILE, json.loads(json.dumps(to_jsonable(scenario.describe())))
    if resume and path.exists():
        try:
            before = json.loads(path.read_text())
        except (OSError, ValueError):
            before = None
        if not isinstance(before, dict):
            raise click.UsageError(f"--resume: {path} is not the JSON igen wrote; drop --resume or choose another --out")
        differ = [k for k in sorted(set(now) | set(before)) if now.get(k) != before.get(k)]
        if differ:
            said = "; ".join(f"{k}: {before.get(k)!r} then, {now.get(k)!r} now" for k in differ)
            raise click.UsageError(f"--resume: the rows in {out_dir / 'sweep.csv'} were computed with other scenario "
                                   f"options ({said}); give the same options, or drop --resume")
    elif resume and (out_dir / "sweep.csv").exists():
        message(f"--resume: {out_dir / 'sweep.csv'} has no {PLAN_FILE} beside it (a sweep from before igen wrote "
                "one): the options of the rows kept cannot be checked", label="warning", style="yellow")
    write_json(path, now)


def _resume(plan, path) -> dict:
    """The points of ``plan`` already in ``path`` (``--resume``); none when there is no such file.
    A row cut short by a kill (fewer cells) is dropped and its point run again; the file is
    rewritten with the complete rows so that new rows append cleanly."""
    if not path.exists():
        return {}
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, [])
        rows = [r for r in reader if len(r) == len(header) and r and r[header.index("status")]
                if "status" in header]
    done = resume_results(plan, [dict(zip(header, r)) for r in rows], header)
    write_csv(path, header, rows)
    return done


def _print(result, s, out_dir):
    st = s["stats"]
    console.print(f"[bold]{len(result.points)} points[/bold] ({', '.join(f'{v} {k}' for k, v in s['status_counts'].items())})"
                  f" in {st['wall_s']:.2f} s wall, {st['cpu_s']:.2f} s integrating"
                  f" ({st['executor']}{', ' + str(st['jobs']) + ' jobs' if st['jobs'] else ''})")
    rows = []
    for dev, motors in s["overall_peaks"].items():
        for m, p in motors.items():
            get = lambda k, scale=1.0: (None if p[k] is None else p[k]["value"] * scale)  # noqa: E731
            at = lambda k: None if p[k] is None else p[k]["ratio"]  # noqa: E731
            rows.append((dev, m, get("max_speed_rpm"), at("max_speed_rpm"), get("max_torque_Nm", 1e3),
                         at("max_torque_Nm"), get("max_accel_rad_s2"), get("max_power_W")))
    console.print(table("Overall peaks over the sweep (ok points)",
                        ["device", "motor", "|dq| rpm", "at k", "|tau_m| mN m", "at k", "|ddq| rad/s^2", "|P| W"],
                        rows))
    if s["renderable"]:
        rrows = []
        for e in s["renderable"]:
            lim = e["limiting"] or {}
            why = (f"{lim['motor']} {lim['margin_kind']} {lim['margin']:.2f}" if "motor" in lim
                   else lim.get("status", "-"))
            rrows.append((e["device"], ", ".join(f"{k}={v:g}" for k, v in e["params"].items()) or "-",
                          e["min_ratio"], e["max_ratio"], why))
        console.print(table("Declared motors: renderable ratios", ["device", "params", "min k", "max k",
                                                                    "limited by (margin < 1)"], rrows))
    if s["failures"]:
        frows = [(f["device"], f["ratio"], ", ".join(f"{k}={v:g}" for k, v in f["params"].items()) or "-",
                  f["status"], f["message"][:90]) for f in s["failures"][:20]]
        console.print(table(f"Points that did not complete ({len(s['failures'])})",
                            ["device", "k", "params", "status", "message"], frows))
    console.print(escape(f"wrote {out_dir / 'sweep.csv'}, {out_dir / 'summary.json'}"
                         + (f", {s['plot']}" if s.get("plot") else "")))



def _bench_map(devices, scenario, ratios, params, seeds, jobs, executor, scheduler, out_dir, as_json):
    """``igen sweep --bench``: the stability map (:mod:`igen_cli.bench.stability`)."""
    from ..bench.stability import stability_map
    from ..report.stability_plot import plot_stability
    devs = [load_device(d) for d in devices]
    with Progress(TextColumn("bench map"), BarColumn(), MofNCompleteColumn(), TextColumn("runs"),
                  TimeElapsedColumn(), console=err_console, transient=True, disable=not live_progress(as_json)) as bar:
        task = bar.add_task("map", total=None)
        smap = stability_map(devs, scenario, ratios, params, seeds, jobs=jobs, executor=executor,
                             scheduler=scheduler, progress=lambda done, total: bar.update(task, completed=done,
                                                                                          total=total),
                             tuned_speed=not scenario.wheel_speed_set)    # as igen run: the tuning's speed
    summary = write_stability(smap, out_dir)
    summary["plots"] = [str(p) for p in plot_stability(smap, out_dir)]
    write_json(Path(out_dir) / "summary.json", summary)
    if as_json:
        print_json(summary)
    else:
        print_stability(smap, summary, out_dir)
    if not smap.success:
        err_console.print("[yellow]warning:[/yellow] some runs could not be made (status error/invalid in "
                          "stability.csv)", soft_wrap=True)
        raise SystemExit(EXIT_POINTS_FAILED)


def print_stability(smap, s, out_dir):
    def pct(v):
        return "-" if v is None else f"{100 * v:.1f}"

    rows = [(r["device"], r["ratio"], ", ".join(f"{v:g}" for v in (r.get("params") or {}).values()) or "-",
             r["seed"], r["status"], None if r.get("survived_s") is None else round(r["survived_s"], 2),
             pct(r.get("in_band_error")), pct(r.get("full_band_error")),
             None if r.get("vibration_rms_Nm") is None else r["vibration_rms_Nm"] * 1e3,
             pct(r.get("saturated_fraction")), r.get("gimbal_travel_over_range"), r.get("wheel_speed_over_limit"),
             r.get("min_singularity_measure"), r.get("min_margin"), r.get("motors_sufficient"))
            for r in smap.rows]
    console.print(table("Stability map (simulated bench)",
                        ["device", "k", ", ".join(p.key for p in smap.params) or "params", "seed", "status",
                         "survived s", "in-band %", "full %", ">10 Hz mN m", "sat %", "travel/range",
                         "wheel/limit", "min sigma", "min margin", "motors ok"], rows))
    console.print(f"{len(smap.rows)} runs in {s['stats']['wall_s']:.1f} s wall: "
                  + ", ".join(f"{v} {k}" for k, v in s["status_counts"].items())
                  + f"; motors vs verdict: {s['motors_vs_verdict']}")
    console.print(f"wrote {Path(out_dir) / 'stability.csv'}, {Path(out_dir) / 'summary.json'}, "
                  + ", ".join(s["plots"]))
