"""Motor position plants from a device: catalogue motor, gearhead, drive and the load from the tree.

For motor ``k`` the joint sees the inertia

    J_k(q) = M22[k, k](q) + (J_rotor + J_gearhead) N^2

``M22[k, k]`` is the diagonal of eq. (4)'s motor block: the inertia of everything that joint moves,
about the joint, with the frame held still (a firm grip) and the other motors locked by their own
loops (the off-diagonal coupling and the velocity terms of eq. 6 enter the loop as a disturbance
torque, see :func:`igen_cli.control.loop_design.simulate_loop`). It depends on the configuration (the DGG's gimbal 1 carries
gimbal 2 whose inertia about X changes with theta), so it is sampled over the *reachable*
configurations: every gimbal angle within its ``range_deg`` (the whole turn without one), wheel
angles over a turn.

The joint torque is ``eta N K_t i`` (gearhead efficiency ``eta``, ratio ``N``; friction neglected),
so with

* a **current** drive (the paper's external current source, section IV-A): ``P(s) = eta N K_t / (J s^2)``,
  input the current command in A;
* a **voltage** drive: ``P(s) = eta N K_t / (s [J (L s + R) s + eta N^2 K_t^2])`` (armature
  ``R``, ``L``, back-emf constant = ``K_t`` in SI), input the voltage in V.

Output: the joint angle in rad. Transfer functions are python-control objects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import IgenError
from ..model import dynamics

DRIVES = ("current", "voltage")


@dataclass(frozen=True)
class MotorPlant:
    """One motor's plant (SI). ``inertia_*`` are the load ``M22[k, k]`` values, *without* the
    reflected rotor inertia; :meth:`joint_inertia` adds it."""

    motor: str
    drive: str
    torque_constant_Nm_per_A: float
    resistance_ohm: float
    inductance_H: float
    ratio: float
    efficiency: float
    reflected_inertia_kg_m2: float
    inertia_nominal_kg_m2: float
    inertia_min_kg_m2: float
    inertia_max_kg_m2: float
    q_min: tuple                   # configuration (rad) where the load inertia is smallest
    q_max: tuple                   # ... and largest
    current_limit_A: float
    voltage_limit_V: float
    catalogue_motor: str = ""
    catalogue_gearhead: str = ""

    @property
    def torque_gain(self) -> float:
        """Joint torque per ampere, ``eta N K_t`` (N m / A)."""
        return self.efficiency * self.ratio * self.torque_constant_Nm_per_A

    @property
    def output_limit(self) -> float:
        """Largest controller output: the current limit (A) or the supply voltage (V)."""
        return self.current_limit_A if self.drive == "current" else self.voltage_limit_V

    @property
    def output_unit(self) -> str:
        return "A" if self.drive == "current" else "V"

    def joint_inertia(self, which="nominal") -> float:
        load = {"nominal": self.inertia_nominal_kg_m2, "min": self.inertia_min_kg_m2,
                "max": self.inertia_max_kg_m2}[which] if isinstance(which, str) else float(which)
        return load + self.reflected_inertia_kg_m2

    def inertia_samples(self, count=5) -> np.ndarray:
        """Joint inertias log-spaced over the reachable range (min, ..., nominal, ..., max)."""
        lo, hi = self.joint_inertia("min"), self.joint_inertia("max")
        vals = np.geomspace(lo, hi, count) if hi > lo * (1 + 1e-9) else np.array([lo])
        return np.unique(np.append(vals, self.joint_inertia("nominal")))

    def state_space(self, J=None):
        """Continuous ``(A, B, C, D)``: inputs ``[u, d]`` (drive command, disturbance torque at the
        joint in N m, opposing), outputs ``[angle rad, current A]``; states ``[angle, rate]`` (+ current
        for a voltage drive)."""
        J = self.joint_inertia() if J is None else J
        b = self.torque_gain
        if self.drive == "current":
            A = np.array([[0.0, 1.0], [0.0, 0.0]])
            B = np.array([[0.0, 0.0], [b / J, -1.0 / J]])
            C = np.array([[1.0, 0.0], [0.0, 0.0]])
            D = np.array([[0.0, 0.0], [1.0, 0.0]])
        else:
            kt, R, L, N = self.torque_constant_Nm_per_A, self.resistance_ohm, self.inductance_H, self.ratio
            A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, b / J], [0.0, -kt * N / L, -R / L]])
            B = np.array([[0.0, 0.0], [0.0, -1.0 / J], [1.0 / L, 0.0]])
            C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
            D = np.zeros((2, 2))
        return A, B, C, D

    def transfer_function(self, J=None):
        """``P(s)`` from the drive command to the joint angle (python-control)."""
        import control

        J = self.joint_inertia() if J is None else J
        b = self.torque_gain
        if self.drive == "current":
            return control.tf([b], [J, 0.0, 0.0])
        kt, R, L, N = self.torque_constant_Nm_per_A, self.resistance_ohm, self.inductance_H, self.ratio
        return control.tf([b], [J * L, J * R, self.efficiency * N * N * kt * kt, 0.0])

    def describe(self) -> dict:
        return {"motor": self.catalogue_motor, "gearhead": self.catalogue_gearhead or None, "drive": self.drive,
                "input_unit": self.output_unit, "torque_constant_Nm_per_A": self.torque_constant_Nm_per_A,
                "resistance_ohm": self.resistance_ohm, "inductance_H": self.inductance_H, "ratio": self.ratio,
                "efficiency": self.efficiency, "torque_gain_Nm_per_A": self.torque_gain,
                "reflected_inertia_kg_m2": self.reflected_inertia_kg_m2,
                "load_inertia_kg_m2": {"nominal": self.inertia_nominal_kg_m2, "min": self.inertia_min_kg_m2,
                                       "max": self.inertia_max_kg_m2},
                "joint_inertia_kg_m2": {"nominal": self.joint_inertia("nominal"),
                                        "min": self.joint_inertia("min"), "max": self.joint_inertia("max")},
                "q_min_inertia_deg": np.degrees(self.q_min).tolist(),
                "q_max_inertia_deg": np.degrees(self.q_max).tolist(),
                "output_limit": self.output_limit,
                "transfer_function": _tf_text(self.transfer_function())}


def _tf_text(tf) -> str:
    num, den = tf.num[0][0], tf.den[0][0]
    poly = lambda c: " + ".join(f"{v:.6g} s^{len(c) - 1 - k}" if len(c) - 1 - k else f"{v:.6g}"  # noqa: E731
                                for k, v in enumerate(c) if v != 0) or "0"
    return f"({poly(num)}) / ({poly(den)})"


def reachable_configurations(device, per_axis=7, wheel_angles=4) -> np.ndarray:
    """A grid of configurations ``(K, n)``: gimbals over ``+-range_deg`` about home (the whole turn
    without a range), wheels over a turn (their angle only matters for offset wheels)."""
    tree = device.tree
    axes = []
    for m in tree.motors:
        a = device.actuators.get(m)
        if m in tree.wheels:
            axes.append(np.linspace(0.0, 2 * np.pi, wheel_angles, endpoint=False))
        else:
            rng = a.range_rad if a is not None and a.range_rad is not None else np.pi
            axes.append(np.linspace(-rng, rng, per_axis))
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.reshape(-1) for g in grid], -1)


def plants(device, drive="current", configurations=None, batch=4096) -> dict:
    """``{motor: MotorPlant}`` for every motor of a device with a ``motors:`` section."""
    if drive not in DRIVES:
        raise IgenError(f"drive must be one of {', '.join(DRIVES)}, got {drive!r}")
    if not device.actuators:
        raise IgenError(f"device {device.name} has no motors: section (catalogue motor, gearhead, current "
                        "limit, range); tuning needs one, see devices/prototype.yaml")
    tree = device.tree
    missing = [m for m in tree.motors if m not in device.actuators]
    if missing:
        raise IgenError(f"device {device.name}: motors {missing} are missing from its motors: section")
    Q = reachable_configurations(device) if configurations is None else np.asarray(configurations, float)
    diag = np.concatenate([np.diagonal(dynamics.mass_matrix(tree, Q[k:k + batch])[..., 3:, 3:], axis1=-2, axis2=-1)
                           for k in range(0, len(Q), batch)])
    home = np.diagonal(dynamics.mass_matrix(tree, np.zeros(tree.n_motors))[3:, 3:])
    raw = (device.doc.data.get("motors") or {}) if device.doc is not None else {}
    out = {}
    for k, m in enumerate(tree.motors):
        a = device.actuators[m]
        names = raw.get(m) if isinstance(raw.get(m), dict) else {}
        mot = a.motor
        kmin, kmax = int(np.argmin(diag[:, k])), int(np.argmax(diag[:, k]))
        out[m] = MotorPlant(
            motor=m, drive=drive, torque_constant_Nm_per_A=mot["torque_constant_Nm_per_A"],
            resistance_ohm=mot["resistance_ohm"], inductance_H=mot["inductance_H"], ratio=a.ratio,
            efficiency=a.efficiency, reflected_inertia_kg_m2=a.reflected_inertia_kg_m2,
            inertia_nominal_kg_m2=float(home[k]), inertia_min_kg_m2=float(min(diag[kmin, k], home[k])),
            inertia_max_kg_m2=float(max(diag[kmax, k], home[k])), q_min=tuple(Q[kmin]), q_max=tuple(Q[kmax]),
            current_limit_A=a.current_limit_A, voltage_limit_V=mot["nominal_voltage_V"],
            catalogue_motor=str(names.get("motor", "")), catalogue_gearhead=str(names.get("gearhead") or ""))
    return out
