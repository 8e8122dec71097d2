"""Device files: an envelope (``concept``, ``name``, ``description``, ``params``, ...) around the
plugin's own parameters, validated in two stages (envelope, then the concept's ``params`` schema),
with every error located as ``file:line:col: key.path: reason``.

``DEVICE`` on the command line is a built-in name (``dgg``, ``flywheels``, ``prototype``) or a path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import loader
from .config.bench import bench_config
from .config.tuning import validate_tuning
from .config.schema import Anything, Inertia, Mapping, SchemaError, String
from .errors import DeviceFileError, IgenError, ModelError, PluginError
from .model.dynamics import locked_inertia
from .model.tree import RigidBodyTree
from .motors import actuators
from .registry import Registry, call, default_registry

DEFAULT_DEVICE = "dgg"

ENVELOPE_FIELDS = {
    "concept": String(doc="the concept plugin that builds the device (igen plugins)"),
    "name": String(default=None, doc="device name (default: the file name)"),
    "description": String(default="", doc="one line"),
    "reference_inertia_kg_m2": Inertia(default=None, doc="basis of --inertia-ratio (default: own inertia at home)"),
    "params": Anything(default=None, doc="the concept's parameters (igen plugins --schema)"),
    "motors": Anything(default=None, doc="motor name -> {motor, gearhead, current_limit_A, range_deg}"),
    "tuning": Anything(default=None, doc="written by igen tune: gains and washout per motor"),
    "bench": Anything(default=None, doc="igen run: loop rate and hardware backends"),
}
"""Top-level keys of a device file. Later sections (motors, bench, tuning) register here."""


@dataclass(frozen=True, eq=False)
class Device:
    """A validated device: its tree and the envelope's data, in SI units."""

    name: str
    concept: str
    description: str
    tree: RigidBodyTree
    params: dict
    path: str
    reference_inertia: np.ndarray
    actuators: dict = field(default_factory=dict)
    sections: dict = field(default_factory=dict)
    doc: object = None
    """The parsed file, so later stages (tuning, bench) can raise errors located in it."""

    @property
    def motors(self):
        return self.tree.motors


def drive_torque_constants(device) -> np.ndarray:
    """``Kt ratio efficiency`` per motor (N m of joint torque per A): the simulated bench's drives
    (``simbench.SimBench``) and a real drive's current mode alike; 1 N m/A without a ``motors:`` entry."""
    acts = [device.actuators.get(m) for m in device.tree.motors]
    return np.array([a.motor["torque_constant_Nm_per_A"] * a.ratio * a.efficiency if a else 1.0 for a in acts])


def reflected_inertia(device) -> np.ndarray:
    """The drive trains' reflected inertia ``J_rotor ratio^2`` per motor (kg m^2; 0 without an entry)."""
    acts = [device.actuators.get(m) for m in device.tree.motors]
    return np.array([a.reflected_inertia_kg_m2 if a else 0.0 for a in acts])


def builtin_devices() -> dict:
    """Built-in device names -> paths."""
    return loader.builtin_files("igen_devices")


def resolve(spec: str) -> Path:
    """A built-in name or a path to a YAML file."""
    builtin = builtin_devices()
    if spec in builtin:
        return builtin[spec]
    path = Path(spec)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return path
    raise DeviceFileError(f"no such device; built-in devices are {', '.join(builtin)}, "
                          "or give a path to a .yaml file", spec)


def load_device(spec: str = DEFAULT_DEVICE, registry: Registry | None = None) -> Device:
    """Load, validate and build a device (stage 1: envelope; stage 2: the concept's params)."""
    return _build_device(loader.load(resolve(spec)), registry)


def load_device_data(data, path, registry: Registry | None = None, marks=None) -> Device:
    """Build a device from already-parsed device-file ``data`` (e.g. ``device.doc.data`` with a
    parameter changed by ``igen sweep --param``), through the same two-stage validation as
    :func:`load_device`. ``marks`` (``doc.marks`` of the original file) keeps errors located."""
    return _build_device(loader.Document(data, dict(marks or {}), path), registry)


def _build_device(doc, registry: Registry | None = None) -> Device:
    registry = registry or default_registry()
    path = Path(doc.path)
    if not isinstance(doc.data, dict):
        raise doc.error((), "a device file is a mapping with at least 'concept' and 'params'")
    head = doc.validate(Mapping(ENVELOPE_FIELDS))
    try:
        concept = registry.get(head["concept"])
    except IgenError as exc:
        raise doc.error(("concept",), str(exc)) from None
    # the concept's schema and build are plugin code: registry.call contains whatever they raise
    try:
        params = call(concept, "validating params", doc.validate, concept.schema, head.pop("params") or {},
                      ("params",))
        tree = call(concept, "build", concept.build, params)
        if not isinstance(tree, RigidBodyTree):
            raise PluginError(f"concept {head['concept']!r}: build returned {type(tree).__name__}, "
                              "not a RigidBodyTree")
    except SchemaError as exc:   # a plugin that knows which key is wrong says so
        raise doc.error(exc.path, exc.reason) from None
    except (ModelError, PluginError) as exc:
        raise doc.error(("params",), str(exc)) from None
    ref = head.pop("reference_inertia_kg_m2")
    ref = np.array(ref) if ref is not None else locked_inertia(tree, np.zeros(tree.n_motors))
    name, concept_name, description = head.pop("name"), head.pop("concept"), head.pop("description")
    section = head.pop("motors")
    acts = actuators(section, tree.motors, doc) if section is not None else {}
    device = Device(name=name or path.stem, concept=concept_name, description=description, tree=tree,
                    params=params, path=str(path), reference_inertia=ref, actuators=acts, sections=head, doc=doc)
    # the bench: and tuning: sections are checked here, by their one readers, so that every command
    # refuses a misspelt key in them (not only those that use the section)
    bench_config(device)
    validate_tuning(device)
    return device
