"""Motors, gearheads and drives: the catalogue and a device's ``motors:`` section.

The catalogue (``igen_cli/data/motors.yaml``, or any file with the same layout) lists datasheet
values with their source; values that are estimates are named in each entry's ``estimates`` list.
A device's ``motors:`` section maps each motor coordinate to a catalogue motor, an optional gearhead
and the drive's current limit. :class:`Actuator` gives the limits *at the joint* (after the gearhead's
ratio and efficiency), which is what sweeps, tuning and the bench compare against.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

from .config import loader
from .config.schema import Anything, ListOf, Mapping, Number, String
from .config.units import rpm_to_rad_s

_MOTOR = Mapping({
    "description": String(default=""), "source": String(default=""),
    "nominal_voltage_V": Number(positive=True),
    "no_load_speed_rpm": Number(positive=True),
    "max_speed_rpm": Number(positive=True, doc="maximum permissible speed"),
    "nominal_torque_Nm": Number(positive=True, doc="maximum continuous torque"),
    "stall_torque_Nm": Number(positive=True),
    "nominal_current_A": Number(positive=True),
    "torque_constant_Nm_per_A": Number(positive=True),
    "resistance_ohm": Number(positive=True),
    "inductance_H": Number(positive=True),
    "rotor_inertia_kg_m2": Number(positive=True),
    "mass_kg": Number(positive=True),
    "estimates": ListOf(String(), default=[]),
})
_GEARHEAD = Mapping({
    "description": String(default=""), "source": String(default=""),
    "ratio": Number(positive=True), "efficiency": Number(positive=True, maximum=1.0),
    "max_continuous_torque_Nm": Number(positive=True), "max_intermittent_torque_Nm": Number(positive=True),
    "max_input_speed_rpm": Number(positive=True), "inertia_kg_m2": Number(minimum=0.0),
    "mass_kg": Number(minimum=0.0), "estimates": ListOf(String(), default=[]),
})
CATALOGUE_SCHEMA = Mapping({"motors": Anything(default={}), "gearheads": Anything(default={})})

MOTORS_SECTION_ENTRY = Mapping({
    "motor": String(doc="catalogue motor name (igen motors)"),
    "gearhead": String(default=None, doc="catalogue gearhead name, none for direct drive"),
    "current_limit_A": Number(default=None, positive=True, doc="drive's current limit (default: motor's stall current)"),
    "range_deg": Number(default=None, positive=True, scale="deg",   # validated in rad
                        doc="+- travel of a gimbal from home (cables)"),
})


@dataclass(frozen=True)
class Actuator:
    """One motor coordinate's drive train; limits are at the joint (output) side."""

    name: str
    motor: dict
    gearhead: dict | None
    current_limit_A: float
    range_rad: float | None = None

    @property
    def ratio(self) -> float:
        return self.gearhead["ratio"] if self.gearhead else 1.0

    @property
    def efficiency(self) -> float:
        return self.gearhead["efficiency"] if self.gearhead else 1.0

    @property
    def max_speed_rad_s(self) -> float:
        """Joint speed limit: motor's permissible speed (and gearhead input limit) over the ratio."""
        rpm = self.motor["max_speed_rpm"]
        if self.gearhead:
            rpm = min(rpm, self.gearhead["max_input_speed_rpm"])
        return rpm_to_rad_s(rpm / self.ratio)

    @property
    def continuous_torque_Nm(self) -> float:
        tau = self.motor["nominal_torque_Nm"] * self.ratio * self.efficiency
        return min(tau, self.gearhead["max_continuous_torque_Nm"]) if self.gearhead else tau

    @property
    def peak_torque_Nm(self) -> float:
        """Short-term joint torque: drive current limit (or stall), capped by the gearhead."""
        tau = min(self.current_limit_A * self.motor["torque_constant_Nm_per_A"], self.motor["stall_torque_Nm"])
        tau *= self.ratio * self.efficiency
        return min(tau, self.gearhead["max_intermittent_torque_Nm"]) if self.gearhead else tau

    @property
    def reflected_inertia_kg_m2(self) -> float:
        """Rotor (and gearhead) inertia seen at the joint: ``(J_rotor + J_gear) ratio^2``."""
        j = self.motor["rotor_inertia_kg_m2"] + (self.gearhead["inertia_kg_m2"] if self.gearhead else 0.0)
        return j * self.ratio ** 2


def load_catalogue(path=None) -> dict:
    """``{"motors": {name: dict}, "gearheads": {name: dict}}`` validated, from the built-in file or ``path``."""
    path = path or resources.files("igen_cli") / "data" / "motors.yaml"
    doc = loader.load(path)
    data = doc.validate(CATALOGUE_SCHEMA)
    out = {"motors": {}, "gearheads": {}}
    for section, schema in (("motors", _MOTOR), ("gearheads", _GEARHEAD)):
        for name, entry in (data[section] or {}).items():
            out[section][name] = doc.validate(schema, entry, (section, name))
    return out


def actuators(section, motors, doc, catalogue=None) -> dict:
    """Validate a device's ``motors:`` section and resolve it against the catalogue ->
    ``{name: Actuator}``; errors are located in the device file through ``doc``."""
    if not isinstance(section, dict):
        raise doc.error(("motors",), "expected a mapping of motor name -> {motor, gearhead, ...}")
    catalogue = catalogue or load_catalogue()
    out = {}
    for name, raw in section.items():
        entry = doc.validate(MOTORS_SECTION_ENTRY, raw, ("motors", name))
        if name not in motors:
            raise doc.error(("motors", name), f"not a motor of this device; motors are {', '.join(motors)}")
        if entry["motor"] not in catalogue["motors"]:
            raise doc.error(("motors", name, "motor"), f"unknown motor; catalogue has "
                                                       f"{', '.join(catalogue['motors'])}")
        gear = entry["gearhead"]
        if gear is not None and gear not in catalogue["gearheads"]:
            raise doc.error(("motors", name, "gearhead"), f"unknown gearhead; catalogue has "
                                                          f"{', '.join(catalogue['gearheads'])}")
        m = catalogue["motors"][entry["motor"]]
        limit = entry["current_limit_A"] or m["stall_torque_Nm"] / m["torque_constant_Nm_per_A"]
        out[name] = Actuator(name, m, catalogue["gearheads"][gear] if gear else None, limit,
                             entry["range_deg"])   # rad (the schema's scale="deg")
    return out

