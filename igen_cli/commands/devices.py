"""``igen devices`` and ``igen devices show DEVICE``."""

from pathlib import Path

import click
import numpy as np

from ..device import builtin_devices, load_device
from ..errors import IgenError
from ..model import dynamics, rendering
from ..report.console import console, escape, fmt, print_json, table
from .main import cli


@cli.group("devices", invoke_without_command=True)
@click.option("--dir", "directory", type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Also list the device files in this directory.")
@click.pass_context
def devices_group(ctx, directory):
    """List the built-in devices (and those in --dir).

    \b
    Examples:
      igen devices
      igen devices --dir my_devices/
      igen devices show prototype
    """
    if ctx.invoked_subcommand is not None:
        return
    specs = [(name, str(p)) for name, p in builtin_devices().items()]
    if directory:       # a file is given by its path (its name: may repeat a built-in's)
        specs += [(str(p), str(p)) for p in sorted(directory.glob("*.y*ml"))]
    rows = []
    for use_as, spec in specs:
        try:
            d = load_device(spec)
            rows.append((d.name, use_as, d.concept, ", ".join(d.motors), d.tree.total_mass, d.description))
        except IgenError as exc:
            rows.append((Path(spec).stem, use_as, "-", "-", None, f"INVALID: {exc}"))
        except Exception as exc:  # noqa: BLE001 - one file must never take the listing down
            rows.append((Path(spec).stem, use_as, "-", "-", None,
                         f"INVALID (internal error): {type(exc).__name__}: {exc}"))
    console.print(table("Devices", ["name", "use as DEVICE", "concept", "motors", "mass kg", "description"], rows))


def device_summary(device):
    """Bodies, motors, mass, own inertia and singularity measure at home: the ``show`` data."""
    tree = device.tree
    q0 = np.zeros(tree.n_motors)
    kin = dynamics.kinematics(tree, q0)
    M = dynamics.mass_matrix(tree, q0, kin)
    return {
        "name": device.name, "concept": device.concept, "description": device.description,
        "path": device.path,
        "mass_kg": tree.total_mass,
        "inertia_kg_m2": M[:3, :3],
        "reference_inertia_kg_m2": device.reference_inertia,
        "com_m": dynamics.com_position(tree, q0),
        "singularity_measure": float(rendering.gram_inverse(M[:3, 3:])[1]),
        "motors": list(tree.motors),
        "bodies": [{"name": b.name, "parent": b.parent, "motor": b.motor, "axis": b.axis,
                    "mass_kg": b.mass, "com_m": b.com, "inertia_kg_m2": kin.inertia[i]}
                   for i, b in enumerate(tree.bodies)],
    }


@devices_group.command("show")
@click.argument("device", default="dgg")
@click.option("--json", "as_json", is_flag=True, help="Print JSON (mass_kg, inertia_kg_m2, motors, ...).")
def show_command(device, as_json):
    """Show a device's bodies, motors, total mass, own inertia and singularity measure at home.

    DEVICE is a built-in name (igen devices) or a path to a YAML file.

    \b
    Examples:
      igen devices show flywheels
      igen devices show ./my_device.yaml --json
    """
    s = device_summary(load_device(device))
    if as_json:
        print_json(s)
        return
    console.print(f"[bold]{escape(s['name'])}[/bold] ({escape(s['concept'])}): {escape(s['description'])}\n"
                  f"{escape(s['path'])}")
    rows = [(b["name"], b["parent"] or "-", b["motor"] or "-",
             "-" if b["axis"] is None else "[" + ", ".join(fmt(a, 3) for a in b["axis"]) + "]",
             b["mass_kg"], "[" + ", ".join(fmt(c, 3) for c in b["com_m"]) + "]") for b in s["bodies"]]
    console.print(table("Bodies (home configuration, frame coordinates)",
                        ["body", "parent", "motor", "axis", "mass kg", "com m"], rows))
    I = np.asarray(s["inertia_kg_m2"])
    console.print(f"total mass        {s['mass_kg']:.4g} kg")
    console.print("own inertia (home) " + "  ".join("[" + ", ".join(f"{v:.4g}" for v in row) + "]"
                                                     for row in I) + " kg m^2")
    console.print(f"M12 conditioning  {s['singularity_measure']:.3g}  (sigma_min/sigma_max; 0 = singular)")
    console.print(f"motors            {escape(', '.join(s['motors']))}")
