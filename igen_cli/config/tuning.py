"""The ``tuning:`` section of a device file: its schema and its one reader (``igen tune --write``
writes it, :mod:`igen_cli.report.tuning_yaml`; ``igen simulate --washout``, ``igen run`` and the round
trip of ``igen tune --write`` read it here).

Errors are located in the device file when the device has a ``doc``; a device without a section
asked for its washout raises :class:`~igen_cli.errors.MissingTuningError` (the CLI adds how to get one).
"""

from __future__ import annotations

import math

from .schema import Anything, Mapping, Number, SchemaError, String, format_path
from ..errors import IgenError

BUTTERWORTH = 1 / math.sqrt(2)

WASHOUT_SCHEMA = Mapping({
    "order": Number(integer=True, minimum=1, maximum=2, doc="1 or 2: order of the high-pass"),
    "cutoff_hz": Number(positive=True, doc="cutoff frequency of the high-pass"),
    "damping": Number(default=BUTTERWORTH, positive=True, doc="damping ratio (order 2)"),
    "home_deg": Number(default=0.0, doc="angle a gimbal returns to (wheels, order 2: reference angle at t = 0)"),
    "nominal_speed_rpm": Number(default=None, doc="speed a wheel returns to (wheels only; default 0); a run at a given wheel speed (--wheel-rpm) returns to that one"),
})
"""A motor's ``washout:`` entry in a device's ``tuning:`` section."""

CONTROLLER_SCHEMA = Mapping({
    "kp": Number(doc="proportional gain, output unit per rad"),
    "ki": Number(default=0.0, doc="integral gain, output unit per (rad s)"),
    "kd": Number(default=0.0, doc="derivative gain, output unit s per rad"),
    "derivative_filter_s": Number(minimum=0.0, doc="time constant Tf of the derivative filter"),
    "sample_time_s": Number(positive=True, doc="loop sample time"),
    "output_limit": Number(positive=True, doc="clamp of the output (drive's current or voltage limit)"),
    "output_unit": String(choices=("A", "V"), doc="A (current drive) or V (voltage drive)"),
    "torque_per_output_Nm": Number(default=None, positive=True,
                                   doc="joint N m per output unit (eta N K_t, current drive): a loop that "
                                       "commands torque multiplies kp, ki, kd and output_limit by it"),
})
MOTOR_TUNING_SCHEMA = Mapping({
    "drive": String(default="current", choices=("current", "voltage"), doc="drive type"),
    "controller": Mapping(CONTROLLER_SCHEMA.fields, default=None, doc="the position PID"),
    "margins": Anything(default=None, doc="informative: worst-configuration margins at design time"),
    "washout": Anything(default=None, doc="the washout (order, cutoff_hz, damping, home_deg | nominal_speed_rpm)"),
})
STEERING_SCHEMA = Mapping({
    "sr_threshold": Number(default=0.05, minimum=0.0, maximum=0.99,
                           doc="sigma_min/sigma_max of M12 below which the singularity-robust inverse damps (0: off)"),
    "sr_damping": Number(default=0.03, minimum=0.0, maximum=10.0,
                         doc="damping at the singularity, relative to sqrt(tr(M12 M12^T))"),
    "ns_gain_rad2_per_s2": Number(default=0.0, minimum=0.0,
                      doc="null-space motion (redundant devices): gain on the gradient of sigma_min/sigma_max"),
    "ns_damping_per_s": Number(default=0.0, minimum=0.0, doc="null-space motion: damping of the free motor motion"),
})
"""The ``tuning.steering`` entry: the rendering law's singularity-robust inverse (docs/real-motions.md)."""

TUNING_SCHEMA = Mapping({
    "loop_rate_hz": Number(default=None, positive=True, doc="rate the gains were designed for"),
    "sensing_delay_ms": Number(default=None, minimum=0.0, doc="delay the gains were designed for"),
    "scenario": String(default=None, doc="informative: the scenario of the design"),
    "inertia_band_hz": Anything(default=None, doc="informative: band where I(jw) is within 10% of I_a"),
    "motors": Anything(doc="motor name -> {drive, controller, margins, washout}"),
    "wheel_speed_rpm": Number(default=None, minimum=0.0, maximum=1e5,
                              doc="wheel speed the motors' loops and washout were designed at (igen tune's --wheel-rpm "
                                  "or its design); igen simulate --washout, igen run and igen sweep --bench run there "
                                  "unless a speed is set"),
    "schedule": Anything(default=None,
                         doc="loops designed at other wheel speeds (igen tune --schedule-rpm): {rpm: {motor: "
                             "{controller, margins}}}; the bench runs the design nearest its wheel speed"),
    "steering": Mapping(STEERING_SCHEMA.fields, default=None,
                        doc="the singularity-robust inverse {sr_threshold, sr_damping} and the null-space "
                            "motion {ns_gain_rad2_per_s2, ns_damping_per_s} (simulate and the bench)"),
})
"""A device's ``tuning:`` section, as ``igen tune --write`` writes it (README, igen tune)."""


def tuning_entries(tuning_section, tree, doc=None, prefix=("tuning",)) -> dict:
    """A device's raw ``tuning:`` section validated, errors located with ``doc``: the section by
    :data:`TUNING_SCHEMA`, each ``motors.<name>`` (a motor of ``tree``) by :data:`MOTOR_TUNING_SCHEMA`
    (its ``controller`` by :data:`CONTROLLER_SCHEMA`), each ``washout`` by :data:`WASHOUT_SCHEMA`.
    This is the one reader of the section: ``igen simulate --washout``, ``igen run`` and the round
    trip of ``igen tune --write`` all go through it."""
    section = _validate(doc, TUNING_SCHEMA, tuning_section, prefix)
    motors = section["motors"]
    if not isinstance(motors, dict):
        _raise(doc, prefix + ("motors",), "expected a mapping of motor name -> {drive, controller, margins, washout}")
    out = {}
    for name, entry in motors.items():
        path = prefix + ("motors", name)
        if name not in tree.motors:
            _raise(doc, path, f"not a motor of this device; motors are {', '.join(tree.motors)}")
        e = _validate(doc, MOTOR_TUNING_SCHEMA, entry, path)
        if e["washout"] is not None:
            w = _validate(doc, WASHOUT_SCHEMA, e["washout"], path + ("washout",))
            if name not in tree.wheels and w["nominal_speed_rpm"] is not None:
                _raise(doc, path + ("washout", "nominal_speed_rpm"), "a gimbal returns to home_deg, not to a speed")
            e["washout"] = w
        out[name] = e
    schedule, keys = {}, {}
    if section["schedule"] is not None:
        if not isinstance(section["schedule"], dict):
            _raise(doc, prefix + ("schedule",), "expected a mapping of wheel speed (rpm) -> {motor: {controller, margins}}")
        if section["wheel_speed_rpm"] is None:
            _raise(doc, prefix + ("schedule",), "a schedule needs tuning.wheel_speed_rpm, the speed the main loops "
                                                "were designed at (igen tune writes both)")
    for key, loops in (section["schedule"] or {}).items():
        path = prefix + ("schedule", key)
        try:
            rpm = float(key)
        except (TypeError, ValueError):
            rpm = math.nan
        if not (math.isfinite(rpm) and rpm >= 0):
            _raise(doc, path, f"expected a wheel speed in rpm (a number >= 0) as the key, got {key!r}")
        if not isinstance(loops, dict):
            _raise(doc, path, "expected a mapping of motor name -> {controller, margins}")
        entries = {}
        for name, entry in loops.items():
            if name not in tree.motors:
                _raise(doc, path + (name,), f"not a motor of this device; motors are {', '.join(tree.motors)}")
            e = _validate(doc, MOTOR_TUNING_SCHEMA, entry, path + (name,))
            if e["controller"] is None or e["washout"] is not None:
                _raise(doc, path + (name,), "a scheduled design gives a controller (and margins), no washout")
            entries[name] = e
        if rpm in schedule or rpm == section["wheel_speed_rpm"]:
            _raise(doc, path, f"a second design at {rpm:g} rpm (each wheel speed has one)")
        schedule[rpm] = entries
        keys[rpm] = key
    return {**section, "motors": out, "schedule": schedule, "schedule_keys": keys}


SCHEDULE_NOTE = "the design nearest the run's wheel speed (a tie: the faster one)"


def loops_at_wheel_speed(tuning: dict, wheel_speed_rpm: float) -> tuple[dict, float | None]:
    """``(motor entries, design speed in rpm)``: the validated section's ``motors`` with the
    controllers of the design nearest ``|wheel_speed_rpm|`` (:data:`SCHEDULE_NOTE`).

    Why a schedule: a spinning wheel couples the gimbal loops gyroscopically (a torque about one gimbal
    turns the other at ``tau / h``), so a loop designed at one wheel momentum does not hold at four
    times it (the DGG's 500-rpm loops at 2000 rpm: 16-41 % in-band error on the simulated bench; its
    2000-rpm design: 7.4 %). The washout stays the main section's. A section without
    ``wheel_speed_rpm`` (written before the schedule) is one design at an unknown speed (a schedule
    without it is refused by :func:`tuning_entries`)."""
    main = tuning["motors"]
    if tuning.get("wheel_speed_rpm") is None or not tuning.get("schedule"):
        return main, tuning.get("wheel_speed_rpm")
    designs = {float(tuning["wheel_speed_rpm"]): {}, **tuning["schedule"]}
    w = abs(float(wheel_speed_rpm))
    rpm = min(designs, key=lambda s: (abs(s - w), -s))
    chosen = {m: dict(e) for m, e in main.items()}
    for m, e in designs[rpm].items():
        chosen[m] = {**chosen.get(m, {"drive": e["drive"], "washout": None}), "controller": e["controller"],
                     "margins": e["margins"]}
    return chosen, rpm


def validate_tuning(device):
    """The device's ``tuning:`` section validated by :func:`tuning_entries` (errors located in the
    file), or None when it has none."""
    section = (device.sections or {}).get("tuning")
    if section is None:
        return None
    return tuning_entries(section, device.tree, getattr(device, "doc", None))


def _raise(doc, path, reason):
    if doc is not None:
        raise doc.error(path, reason)
    raise IgenError(f"{format_path(path)}: {reason}")


def _validate(doc, schema, data, path):
    if doc is not None:
        return doc.validate(schema, data, path)
    try:
        return schema.validate(data, path)
    except SchemaError as exc:
        raise IgenError(str(exc)) from None
