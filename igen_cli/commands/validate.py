"""``igen validate``: the model against a measured bench log (Fig. 7), and identification."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from ..device import load_device
from ..errors import IgenError
from ..report.console import console, fmt, print_json, table
from .main import cli
from .types import OutFile


def _imperfections(device):
    from ..bench.backends import bench_config
    from ..sim.imperfections import Imperfections
    return Imperfections.from_config(bench_config(device, "sim"), device.tree.motors)


def _device_for(run, summary, spec):
    if spec:
        dev = load_device(spec)
        logged = (summary or {}).get("device", {}).get("motors")
        if logged is not None and list(logged) != list(dev.tree.motors):
            raise IgenError(f"{run}: the log is of {summary['device'].get('name')} (motors {', '.join(logged)}), "
                            f"{dev.name} has {', '.join(dev.tree.motors)}: its columns would be read as the wrong "
                            "motors; give a model of the same motors (an identified copy keeps them)")
        return dev
    path = (summary or {}).get("device", {}).get("path")
    if not path:
        raise IgenError(f"{run}: no summary.json naming the device; give --device DEVICE")
    return load_device(path)


@cli.command("validate", short_help="Compare the model (eq. 5) with a measured bench log; identify the device.")
@click.argument("log", type=click.Path(path_type=Path))
@click.option("--device", "device_spec", default=None, metavar="DEVICE",
              help="The model to check (default: the device summary.json names).")
@click.option("--cutoff-hz", type=click.FloatRange(0.5, 500.0), default=20.0, show_default=True,
              help="Zero-phase low-pass of both torques before comparing (the states are reconstructed at 80 Hz).")
@click.option("--identify", is_flag=True, help="Least-squares identification of the device from the log.")
@click.option("--out", "out_path", type=OutFile(), default=None,
              help="With --identify: write the identified device file here [identified.yaml].")
@click.option("--plot", is_flag=True, help="Write validate.png (Fig. 7 style) beside the log.")
@click.option("--json", "as_json", is_flag=True, help="Print every figure as JSON.")
def validate_command(log, device_spec, cutoff_hz, identify, out_path, plot, as_json):
    """Compare the model's eq. 5 torque, computed offline from a log's gyro and encoders, with the
    torque the F/T sensors measured (the paper's Fig. 7); with --identify, estimate the device's
    inertial parameters, friction, F/T offset and scale, IMU alignment and sensing delay, and
    write a device file with them.

    LOG is a run directory of igen run (log/ or log.csv, and summary.json), an experiment
    directory (each run validated), a log directory, or a CSV with igen's log column names.

    \b
    Examples:
      igen run prototype --experiment video --out bench/
      igen validate bench/video --plot
      igen validate bench/video --identify --out prototype-identified.yaml
      igen validate bench/video --device prototype-identified.yaml
    """
    from ..bench.runlog import find_runs, load_run
    from ..sim.validate import validate

    runs = find_runs(log)
    if identify and len(runs) > 1:
        raise IgenError(f"{log}: --identify takes one run; give one of {', '.join(str(r) for r in runs)}")
    if out_path is not None and not identify:
        raise click.UsageError("--out is the identified device file: it needs --identify")
    results = []
    for run in runs:
        cols, summary = load_run(run)
        dev = _device_for(run, summary, device_spec)
        v = validate(cols, dev, _imperfections(dev), cutoff_hz=cutoff_hz)
        entry = {"run": str(run), "validation": v.summary}
        if plot:
            png = (run if run.is_dir() else run.parent) / ("validate.png" if run.is_dir() else f"{run.stem}-validate.png")
            from ..report.validate_plot import plot_validation
            entry["plot"] = str(plot_validation(v, png))
        if identify:
            entry.update(_identify(cols, dev, cutoff_hz, out_path or Path("identified.yaml"), plot, run))
        results.append(entry)
    if as_json:
        print_json(results[0] if len(results) == 1 else {"runs": results})
        return
    for e in results:
        _print(e)


def _identify(cols, dev, cutoff_hz, out_path, plot, run):
    import yaml

    from ..sim.identify import identified_device_data, identify, report
    from ..sim.validate import reconstruct, validate
    imp = _imperfections(dev)
    m = reconstruct(cols, dev, cutoff_hz=cutoff_hz)
    ident = identify(dev, m, imp)
    data = identified_device_data(dev, ident, imp.dlpf_delay_s)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(out_path.name + ".tmp.yaml")     # in place only once it loads: no bad file left
    tmp.write_text("# written by igen validate --identify from " + str(run) + "\n"
                   + yaml.safe_dump(data, sort_keys=False, default_flow_style=None))
    try:
        load_device(str(tmp))                   # the file must load (igen devices show)
    except IgenError as exc:
        tmp.unlink()
        raise IgenError(f"the identified device does not load, not written to {out_path}: "
                        + str(exc).replace(str(tmp), str(out_path))) from None
    tmp.replace(out_path)
    new = load_device(str(out_path))
    after = validate(cols, new, _imperfections(new), cutoff_hz=cutoff_hz)
    out = {"identification": report(ident), "identified_device": str(out_path), "validation_after": after.summary}
    if plot:
        from ..report.validate_plot import plot_validation
        png = (run if run.is_dir() else run.parent) / "validate-identified.png"
        out["plot_after"] = str(plot_validation(after, png, title=f"{new.name}: after identification"))
    return out


def _errors_table(title, frame):
    rows = []
    for label in ("raw", "band"):
        e = frame[label]
        rows.append((label, *[x * 1e3 for x in e["per_axis_rms_error_Nm"]], e["rms_error_Nm"] * 1e3,
                     e["relative_rms_error"]))
    return table(title, ["band", "x mN m", "y mN m", "z mN m", "all mN m", "relative"], rows)


def _print(e):
    s = e["validation"]
    rec = s["reconstruction"]
    console.print(f"[bold]{e['run']}[/bold]: {s['device']['name']}, {s['samples']} run-phase samples at "
                  f"{s['rate_hz']:.0f} Hz, {s['t_start_s']:.2f}-{s['t_end_s']:.2f} s; {rec['lowpass']}, "
                  f"derivatives {rec['derivatives']}, delay {rec['delay_ms']:.2f} ms; band = "
                  f"{rec['band_hz'][0]:g}-{rec['band_hz'][1]:g} Hz", soft_wrap=True)
    console.print(_errors_table("Model (eq. 5) vs measured (F/T): rms error", s["frame"]))
    console.print(table("Torque rms (mN m)", ["", "x", "y", "z"],
                        [("measured F/T", *np.multiply(s["rms_measured_Nm"], 1e3)),
                         ("model eq. 5", *np.multiply(s["rms_model_Nm"], 1e3)),
                         ("prescribed eq. 7", *np.multiply(s["rms_prescribed_Nm"], 1e3))]))
    if s["motors"]:
        console.print(table("Motor rows (eq. 6 + drive train + friction) vs drive torque", ["motor", "rms error mN m",
                                                                                           "rms drive mN m", "relative"],
                            [(k, v["rms_error_Nm"] * 1e3, v["rms_drive_Nm"] * 1e3, v["relative_rms_error"])
                             for k, v in s["motors"].items()]))
    if "identification" in e:
        r = e["identification"]
        rows = [(p["name"], p["prior"], p["estimate"], "-" if p["ci95"] is None else fmt(p["ci95"], 2),
                 p["identifiable"]) for p in r["parameters"]]
        console.print(table(f"Identification: {r['identifiable_directions']} of {r['parameters_total']} directions "
                            f"identifiable; condition number {r['condition_number']:.3g} (all), "
                            f"{r['condition_number_identifiable']:.3g} (identifiable)",
                            ["parameter", "prior", "estimate", "95 % CI +-", "identifiable"], rows))
        for c in r["combinations"][:8]:
            console.print("  combination: " + " ".join(f"{v:+.2f} {k}" for k, v in c["combination"].items()))
        for a in r["not_identifiable_advice"][:12]:
            console.print(f"  [yellow]not identifiable[/yellow] {a}", soft_wrap=True)
        console.print(_errors_table("After identification: rms error", e["validation_after"]["frame"]))
        before, after = s["frame"]["raw"]["relative_rms_error"], e["validation_after"]["frame"]["raw"]["relative_rms_error"]
        console.print(f"relative rms error {before:.4g} -> {after:.4g} ({before / max(after, 1e-15):.2f} x); "
                      f"wrote {e['identified_device']}")
    for key in ("plot", "plot_after"):
        if key in e:
            console.print(f"wrote {e[key]}")
