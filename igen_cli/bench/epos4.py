"""Motor backend: maxon EPOS4 drives over CANopen (CiA 301 + CiA 402) with python-canopen on python-can.

The paper's bench drives four motors (two RE-max 24 + GP 22 C gimbals, two EC 45 flat flywheels,
section IV-A) from a real-time computer; the rendering law (eq. 8, integrated) gives the motor
references. Here each motor has an EPOS4 node on one CAN bus:

configure()  NMT pre-operational; check the device type (CiA 402); SDO-write the mode of operation
             0x6060 (8 = cyclic synchronous position CSP, 10 = cyclic synchronous torque CST), the
             interpolation period 0x60C2, the max torque 0x6072 (from the drive current limit),
             heartbeat producer 0x1017 and consumer 0x1016 (the drive watches the host, so a dead
             host stops the drive), the PDO mapping; NMT operational; SYNC producer at the loop rate.
activate()   CiA 402 state machine (canopen's ``State402`` table, nodes are ``BaseNode402``; see
             "CiA 402" below for why we step it ourselves) through controlword 0x6040 / statusword
             0x6041: fault reset -> Shutdown -> Switch on -> Enable operation, with the CSP target set
             to the actual position
             first so nothing jumps; the joint angle is zero at activation (incremental encoders:
             start the device at home).
read()       the newest TPDOs: statusword + actual position 0x6064 (TPDO1, every SYNC), actual
             velocity 0x606C + current (0x6077 torque actual, 0x6078 or EPOS4's 0x30D1.02; TPDO2,
             every ``feedback_every`` SYNCs); heartbeat age -> :class:`HeartbeatLost`; EMCY, fault bit
             or leaving "operation enabled" -> :class:`DriveFault`.
write(cmd)   RPDO1: controlword + target position 0x607A + torque offset 0x60B2 (CSP) or controlword +
             target torque 0x6071 (CST), applied by the drive at the next SYNC.
deactivate() quick stop (controlword 0x0002) by RPDO and SDO: the drive ramps down and disables.
cleanup()    disable voltage, stop SYNC and heartbeat, NMT pre-operational, close the bus.

Unit conversions come from the device (``device.actuators``: gear ratio, efficiency, torque
constant, nominal current, current limit; catalogue igen_cli/data/motors.yaml) and the bench section
(encoder counts per revolution); the velocity unit is read from the drive (0x60A9). Nothing is
hard-coded but the protocol's own units (per mille of rated torque/current, mA).

Bus load: every frame costs ``47 + 8 DLC`` bits plus worst-case stuffing. Four nodes at 1 kHz need
about 0.9 Mbit/s for SYNC, RPDO1 and TPDO1 alone, so TPDO2 (velocity, current) is sent every
``feedback_every`` SYNCs, ``auto`` = the smallest that fits ``max_bus_load`` (see :func:`bus_load`).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

import canopen  # python-canopen; this module is imported only when the epos4 backend is chosen
import numpy as np
from canopen.profiles import p402 as _p402

from ..config.units import rpm_to_rad_s
from ..errors import IgenError, IgenValueError
from .interfaces import DriveFault, HeartbeatLost, MotorBackend, MotorCommand, MotorState

logger = logging.getLogger("igen.bench.epos4")
"""Failures on the shutdown path (each logged, the next step still runs; ``igen run`` writes them to
``run.log`` and shows warnings on the terminal)."""

# --------------------------------------------------------------------------- CiA 402
#
# The CiA 402 state table is canopen's (``canopen.profiles.p402``: ``State402.SW_MASK`` decodes the
# statusword, ``State402.TRANSITIONTABLE`` + ``next_state_indirect`` give the controlword of each
# step towards OPERATION ENABLED, ``OperationMode`` the mode codes), and the nodes are canopen's
# ``BaseNode402``. What we do not use is ``BaseNode402.state = "OPERATION ENABLED"`` (and
# ``reset_from_fault``), for reasons of timing and safety rather than taste:
#
# * it blocks: each step polls the statusword until a deadline (class constants, 0.4 s per step,
#   0.8 s in all, on ``time.monotonic``) and a statusword check waits for a TPDO for up to 0.2 s.
#   Nothing in the 1 kHz loop may wait (``read()`` decodes the statusword the TPDO callback
#   cached), and activation must honour ``options.enable_timeout_s`` on the backend's clock;
# * a step that times out is a bare ``RuntimeError``; we raise :class:`DriveFault` with the state
#   the drive is stuck in and its error code 0x603F, which the loop turns into exit code 14;
# * the CSP target (0x607A) must be set to the actual position between SWITCHED ON and ENABLE
#   OPERATION, or the gimbal jumps to the last target: ``state =`` has no hook between steps;
# * the fault reset acts on a rising edge of bit 7: a second reset needs a falling edge first,
#   which ``state =`` does not send (``reset_from_fault`` carries a FIXME on this);
# * with 0x6040 mapped, its ``controlword`` setter transmits RPDO1, which also carries our
#   targets: we send controlwords by SDO during activation and in RPDO1 with the targets after.
#
# So :func:`_enable` steps through canopen's table itself, by SDO, one controlword at a time.

State402 = _p402.State402
CW_SHUTDOWN, CW_SWITCH_ON = State402.CW_SHUTDOWN, State402.CW_SWITCH_ON
CW_ENABLE_OPERATION = State402.CW_OPERATION_ENABLED
CW_DISABLE_VOLTAGE, CW_QUICK_STOP = State402.CW_DISABLE_VOLTAGE, State402.CW_QUICK_STOP
CW_FAULT_RESET = State402.CW_SWITCH_ON_DISABLED   # 0x0080: transition 15, FAULT -> SWITCH ON DISABLED
SW_FAULT = State402.SW_MASK["FAULT"][1]           # bit 3
MODE_CSP = _p402.OperationMode.CYCLIC_SYNCHRONOUS_POSITION   # 8
MODE_CST = _p402.OperationMode.CYCLIC_SYNCHRONOUS_TORQUE     # 10
MODES = {"csp": MODE_CSP, "cst": MODE_CST}

_AUTOMATIC = ("NOT READY TO SWITCH ON", "FAULT REACTION ACTIVE")   # the drive leaves these by itself


def cia402_state(statusword: int) -> str:
    """The CiA 402 state a statusword encodes (bits 0-3, 5, 6), by canopen's ``State402.SW_MASK``."""
    for name, (mask, value) in State402.SW_MASK.items():
        if statusword & mask == value:
            return name
    return f"UNKNOWN (0x{statusword:04X})"


def next_controlword(state: str) -> int | None:
    """The controlword of the next step from ``state`` towards OPERATION ENABLED, from canopen's
    transition table (None: done, or a state the drive leaves by itself)."""
    if state in _AUTOMATIC:
        return None
    target = State402.next_state_indirect(state)
    return None if target is None else State402.TRANSITIONTABLE.get((state, target))


# --------------------------------------------------------------------------- object dictionary

CURRENT_OBJECTS = {  # name -> (index, subindex, bits)
    "0x6077": (0x6077, 0, 16),  # torque actual value, per mille of rated torque (CiA 402)
    "0x6078": (0x6078, 0, 16),  # current actual value, per mille of rated current (CiA 402)
    "0x30D1.02": (0x30D1, 2, 32),  # EPOS4 current actual value, mA
}


def epos4_object_dictionary():
    """The subset of the EPOS4 object dictionary this backend uses (types and access only), so no
    vendor file is needed; ``options.eds`` may name maxon's EDS/XDD file instead."""
    from canopen import objectdictionary as odm

    od = odm.ObjectDictionary()

    def var(index, name, dtype, access="rw", sub=0, default=0):
        v = odm.ODVariable(name, index, sub)
        v.data_type, v.access_type, v.default = dtype, access, default
        return v

    def record(index, name, members, count_access="ro"):
        r = odm.ODRecord(name, index)
        r.add_member(var(index, "Highest sub-index supported", odm.UNSIGNED8, count_access, 0, len(members)))
        for sub, (mname, dtype, access, default) in enumerate(members, start=1):
            r.add_member(var(index, mname, dtype, access, sub, default))
        od.add_object(r)

    U8, U16, U32, I8, I16, I32 = (odm.UNSIGNED8, odm.UNSIGNED16, odm.UNSIGNED32, odm.INTEGER8,
                                  odm.INTEGER16, odm.INTEGER32)
    od.add_object(var(0x1000, "Device type", U32, "ro", default=0x00020192))
    record(0x1016, "Consumer heartbeat time", [("Consumer heartbeat time 1", U32, "rw", 0)])
    od.add_object(var(0x1017, "Producer heartbeat time", U16))
    for i in range(4):
        for com, mp, cob in ((0x1400, 0x1600, 0x200), (0x1800, 0x1A00, 0x180)):
            kind = "RPDO" if com == 0x1400 else "TPDO"
            record(com + i, f"{kind}{i + 1} communication parameter",
                   [("COB-ID", U32, "rw", 0x80000000 | (cob + 0x100 * i)), ("Transmission type", U8, "rw", 255)])
            record(mp + i, f"{kind}{i + 1} mapping parameter",
                   [(f"Mapped object {k}", U32, "rw", 0) for k in range(1, 9)], count_access="rw")
    record(0x30D1, "Current actual values", [("Current actual value averaged", I32, "ro", 0),
                                             ("Current actual value", I32, "ro", 0)])
    od.add_object(var(0x603F, "Error code", U16, "ro"))
    od.add_object(var(0x6040, "Controlword", U16))
    od.add_object(var(0x6041, "Statusword", U16, "ro"))
    od.add_object(var(0x6060, "Modes of operation", I8))
    od.add_object(var(0x6061, "Modes of operation display", I8, "ro"))
    od.add_object(var(0x6064, "Position actual value", I32, "ro"))
    od.add_object(var(0x606C, "Velocity actual value", I32, "ro"))
    od.add_object(var(0x6071, "Target torque", I16))
    od.add_object(var(0x6072, "Max torque", U16))
    od.add_object(var(0x6075, "Motor rated current", U32))
    od.add_object(var(0x6076, "Motor rated torque", U32))
    od.add_object(var(0x6077, "Torque actual value", I16, "ro"))
    od.add_object(var(0x6078, "Current actual value", I16, "ro"))
    od.add_object(var(0x607A, "Target position", I32))
    od.add_object(var(0x60A9, "SI unit velocity", U32, default=0x00B44700))
    od.add_object(var(0x60B2, "Torque offset", I16))
    record(0x60C2, "Interpolation time period", [("Interpolation time period value", U8, "rw", 1),
                                                 ("Interpolation time index", I8, "rw", -3)])
    return od


def velocity_unit_rpm(si_unit: int) -> float:
    """rpm per velocity unit from 0x60A9 (byte 3: power-of-ten prefix as int8; bytes 2-1: rev/min)."""
    if si_unit & 0x00FFFFFF != 0x00B44700:
        raise IgenValueError(f"0x60A9 = 0x{si_unit:08X} is not a revolutions-per-minute unit")
    prefix = (si_unit >> 24) & 0xFF
    prefix = prefix - 256 if prefix > 127 else prefix
    return 10.0 ** prefix


# --------------------------------------------------------------------------- bus load

def frame_bits(dlc: int) -> int:
    """Bits on the wire of a CAN 2.0A data frame with ``dlc`` bytes: 47 fixed (incl. 3 interframe)
    + 8 DLC + worst-case bit stuffing over the 34 + 8 DLC stuffable bits."""
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


def bus_load(modes, rate_hz: float, bitrate: float, feedback_every: int = 1, current_bits: int = 16,
             heartbeat_ms: float = 50.0) -> float:
    """Fraction of the CAN bit rate used (worst-case stuffing) by SYNC, one RPDO and two TPDOs per
    node and the heartbeats (each node and the host at ``heartbeat_ms / 2``)."""
    bits = frame_bits(0)
    for mode in modes:
        bits += frame_bits(8 if mode == "csp" else 4) + frame_bits(6)
        bits += frame_bits(4 + current_bits // 8) / feedback_every
    per_s = bits * rate_hz + (len(modes) + 1) * frame_bits(1) / (heartbeat_ms / 2e3)
    return per_s / bitrate


# --------------------------------------------------------------------------- backend

@dataclass
class Axis:
    """One motor's drive train and its conversions (joint side <-> drive units)."""

    name: str
    node_id: int
    mode: str
    counts_per_rev: float
    ratio: float
    efficiency: float
    torque_constant_Nm_per_A: float
    rated_current_A: float
    rated_torque_Nm: float
    current_limit_A: float

    @property
    def counts_per_rad(self) -> float:
        """Encoder counts (motor shaft) per joint radian."""
        return self.counts_per_rev * self.ratio / (2 * math.pi)

    @property
    def max_permille(self) -> int:
        """The drive's current limit as per mille of rated torque (0x6072, clip of 0x6071/0x60B2)."""
        limit_Nm = self.current_limit_A * self.torque_constant_Nm_per_A
        return min(32767, int(math.floor(1000 * limit_Nm / self.rated_torque_Nm)))

    def torque_permille(self, tau_joint_Nm: float) -> int:
        """Joint torque -> motor torque (/ ratio efficiency) -> per mille of rated torque, clipped."""
        pm = 1000.0 * tau_joint_Nm / (self.ratio * self.efficiency) / self.rated_torque_Nm
        return int(max(-self.max_permille, min(self.max_permille, round(pm))))


DEFAULT_OPTIONS = {
    "counts_per_rev": None, "mode": None, "rated_torque_Nm": None, "master_node_id": 127,
    "current_object": "0x6077", "velocity_unit_rpm": None, "feedback_every": "auto",
    "max_bus_load": 1.0, "enable_timeout_s": 1.0, "sdo_timeout_s": 0.3, "eds": None,
    "check_motor_data": True,
}


def _per_motor(value, motors, what, cast):
    """A scalar for every motor, or a mapping motor -> value (missing motors: None)."""
    if value is None:
        return {m: None for m in motors}
    if isinstance(value, dict):
        unknown = set(value) - set(motors)
        if unknown:
            raise IgenValueError(f"bench.motors.options.{what}: not motors of this device: {sorted(unknown)}; "
                            f"motors are {', '.join(motors)}")
        return {m: (cast(value[m]) if m in value else None) for m in motors}
    return {m: cast(value) for m in motors}


class Epos4Motors(MotorBackend):
    """The device's motors on EPOS4 drives (motor order = the device's motor order = ``node_ids``)."""

    name = "epos4"

    def __init__(self, config: dict, device, *, clock=time.monotonic):
        opts = {**DEFAULT_OPTIONS, **(config.get("options") or {})}
        unknown = set(opts) - set(DEFAULT_OPTIONS)
        if unknown:
            raise IgenValueError(f"bench.motors.options: unknown keys {sorted(unknown)}; valid are {sorted(DEFAULT_OPTIONS)}")
        motors = list(device.motors)
        if not device.actuators or set(device.actuators) != set(motors):
            raise IgenValueError(f"bench.motors: the epos4 backend needs every motor of {device.name} in the device "
                            "file's motors: section (gear ratio, torque constant, current limit)")
        node_ids = config.get("node_ids")
        if not node_ids or len(node_ids) != len(motors):
            raise IgenValueError(f"bench.motors.node_ids: give one CANopen node id per motor ({', '.join(motors)})")
        if len(set(int(n) for n in node_ids)) != len(node_ids) or int(opts["master_node_id"]) in node_ids:
            raise IgenValueError("bench.motors.node_ids: node ids must be distinct and differ from "
                            f"options.master_node_id ({opts['master_node_id']})")
        if opts["current_object"] not in CURRENT_OBJECTS:
            raise IgenValueError(f"bench.motors.options.current_object: one of {', '.join(CURRENT_OBJECTS)}")
        cpr = _per_motor(opts["counts_per_rev"], motors, "counts_per_rev", float)
        mode = _per_motor(opts["mode"], motors, "mode", str)
        rated = _per_motor(opts["rated_torque_Nm"], motors, "rated_torque_Nm", float)
        self.axes = []
        for m, nid in zip(motors, node_ids):
            act = device.actuators[m]
            md = mode[m] or config.get("mode", "cst")
            if md not in MODES:
                raise IgenValueError(f"bench.motors: mode of {m} must be csp or cst, got {md!r}")
            counts = cpr[m] or float(config.get("encoder_counts_per_rev", 0))
            if counts <= 0:
                raise IgenValueError(f"bench.motors: encoder counts per revolution of {m} must be positive")
            i_n, kt = act.motor["nominal_current_A"], act.motor["torque_constant_Nm_per_A"]
            self.axes.append(Axis(m, int(nid), md, counts, act.ratio, act.efficiency, kt, i_n,
                                  rated[m] or i_n * kt, act.current_limit_A))
        self.interface, self.channel = config.get("interface", "socketcan"), config.get("channel", "can0")
        self.bitrate = int(config.get("bitrate", 1000000))
        self.rate_hz = float(config.get("loop_rate_hz", 1000.0))
        self.heartbeat_ms = float(config.get("heartbeat_ms", 50.0))
        self.opts = opts
        self.clock = clock
        self.current_bits = CURRENT_OBJECTS[opts["current_object"]][2]
        fe = opts["feedback_every"]
        modes = [a.mode for a in self.axes]
        if fe == "auto":
            fe = next((k for k in range(1, 241) if bus_load(modes, self.rate_hz, self.bitrate, k, self.current_bits,
                                                            self.heartbeat_ms) <= opts["max_bus_load"]), None)
            if fe is None:
                base = bus_load(modes, self.rate_hz, self.bitrate, 10 ** 9, self.current_bits, self.heartbeat_ms)
                raise IgenValueError(f"bench.motors: {len(modes)} EPOS4 nodes at {self.rate_hz:g} Hz need "
                                f"{base:.0%} of {self.bitrate / 1e6:g} Mbit/s for SYNC, commands and positions "
                                f"alone (worst-case stuffing; limit options.max_bus_load = {opts['max_bus_load']:g}); "
                                "lower bench.loop_rate_hz or split the drives over two buses")
        self.feedback_every = int(fe)
        if not 1 <= self.feedback_every <= 240:
            raise IgenValueError("bench.motors.options.feedback_every: auto or 1..240 SYNC periods")
        self.bus_load = bus_load(modes, self.rate_hz, self.bitrate, self.feedback_every, self.current_bits,
                                 self.heartbeat_ms)
        n = len(self.axes)
        self._lock = threading.Lock()
        self._sw = np.zeros(n, dtype=np.int64)
        self._pos = np.zeros(n, dtype=np.int64)  # unwrapped counts
        self._pos_raw = [None] * n
        self._vel = np.zeros(n)  # drive velocity units
        self._cur = np.zeros(n)  # current object units
        self._hb_t = [None] * n
        self._hb_state = [None] * n
        self._emcy = [None] * n
        self._home = np.zeros(n, dtype=np.int64)
        self._vel_rpm = [1.0] * n
        self.network = None
        self.nodes = []
        self._master_hb = None
        self._active = False

    # ------------------------------------------------------------------ configure
    def configure(self) -> None:
        """Open the bus and set up every node (see the module docstring); on failure the bus is
        closed again before the error propagates."""
        try:
            self._configure()
        except BaseException:
            self.cleanup()
            raise

    def _configure(self) -> None:
        net = canopen.Network()
        try:
            net.connect(interface=self.interface, channel=self.channel, bitrate=self.bitrate)
        except Exception as exc:  # python-can raises several types (CanError, OSError, ValueError)
            raise IgenError(f"bench.motors: cannot open CAN {self.interface}:{self.channel}: {exc}") from None
        self.network = net
        od = self.opts["eds"] or epos4_object_dictionary()
        for i, ax in enumerate(self.axes):
            node = canopen.BaseNode402(ax.node_id, od)   # a RemoteNode with the CiA 402 profile
            node.sdo.RESPONSE_TIMEOUT = float(self.opts["sdo_timeout_s"])
            net.add_node(node)
            node.nmt.add_heartbeat_callback(lambda state, i=i: self._on_heartbeat(i, state))
            node.emcy.add_callback(lambda err, i=i: self._on_emcy(i, err))
            self.nodes.append(node)
        # the drives consume the host's heartbeat: a dead host makes them stop
        master = int(self.opts["master_node_id"])
        self._master_hb = net.send_periodic(0x700 + master, [0x05], self.heartbeat_ms / 2e3)
        for i, (ax, node) in enumerate(zip(self.axes, self.nodes)):
            try:
                self._configure_node(i, ax, node, master)
            except canopen.SdoCommunicationError as exc:
                raise IgenError(f"bench.motors: EPOS4 node {ax.node_id} ({ax.name}) does not answer on "
                                f"{self.interface}:{self.channel}: {exc}") from None
            except canopen.SdoAbortedError as exc:
                raise IgenError(f"bench.motors: EPOS4 node {ax.node_id} ({ax.name}) refused the setup: {exc}") from None
        for node in self.nodes:
            node.nmt.state = "OPERATIONAL"
        net.sync.start(1.0 / self.rate_hz)

    def _configure_node(self, i, ax: Axis, node, master: int) -> None:
        node.nmt.state = "PRE-OPERATIONAL"
        sdo = node.sdo
        device_type = sdo[0x1000].raw
        if device_type & 0xFFFF != 402:
            raise IgenError(f"bench.motors: node {ax.node_id} is not a CiA 402 drive "
                            f"(device type 0x{device_type:08X})")
        if self.opts["check_motor_data"]:
            rated_mA = sdo[0x6075].raw
            if abs(rated_mA * 1e-3 - ax.rated_current_A) > 0.02 * ax.rated_current_A:
                raise IgenError(f"bench.motors: node {ax.node_id} ({ax.name}) has rated current {rated_mA} mA, the "
                                f"device file's motor {ax.rated_current_A * 1e3:.0f} mA; commission the drive "
                                "with the catalogue motor data or fix the motors: section")
        if self.opts["velocity_unit_rpm"] is not None:
            self._vel_rpm[i] = float(self.opts["velocity_unit_rpm"])
        else:
            try:
                self._vel_rpm[i] = velocity_unit_rpm(sdo[0x60A9].raw)
            except ValueError as exc:
                raise IgenValueError(f"bench.motors: node {ax.node_id}: {exc}; set options.velocity_unit_rpm") from None
        sdo[0x6060].raw = MODES[ax.mode]
        period_ms = 1e3 / self.rate_hz
        if abs(period_ms - round(period_ms)) > 1e-9 or not 1 <= round(period_ms) <= 255:
            raise IgenValueError(f"bench.motors: the EPOS4 interpolation period is whole milliseconds; "
                            f"bench.loop_rate_hz {self.rate_hz:g} gives {period_ms:g} ms")
        sdo[0x60C2][1].raw = int(round(period_ms))
        sdo[0x60C2][2].raw = -3
        sdo[0x6072].raw = ax.max_permille
        sdo[0x1017].raw = max(1, int(round(self.heartbeat_ms / 2)))
        sdo[0x1016][1].raw = (master << 16) | int(round(self.heartbeat_ms))
        self._map_pdos(ax, node)

    def _map_pdos(self, ax: Axis, node) -> None:
        nid = ax.node_id
        for k in range(1, 5):
            for pdo, base in ((node.rpdo[k], 0x200), (node.tpdo[k], 0x180)):
                pdo.clear()
                pdo.cob_id = base + 0x100 * (k - 1) + nid
                pdo.enabled = False
                pdo.trans_type = 1
        r = node.rpdo[1]
        r.add_variable(0x6040)
        if ax.mode == "csp":
            r.add_variable(0x607A)
            r.add_variable(0x60B2)
        else:
            r.add_variable(0x6071)
        r.enabled = True
        t1, t2 = node.tpdo[1], node.tpdo[2]
        t1.add_variable(0x6041)
        t1.add_variable(0x6064)
        t1.enabled = True
        idx, sub, _ = CURRENT_OBJECTS[self.opts["current_object"]]
        t2.add_variable(0x606C)
        t2.add_variable(idx, sub)
        t2.trans_type = self.feedback_every
        t2.enabled = True
        for k in range(1, 5):
            node.rpdo[k].save()
            node.tpdo[k].save()
        i = self.axes.index(ax)
        t1.add_callback(lambda m, i=i: self._on_tpdo1(i, m))
        t2.add_callback(lambda m, i=i: self._on_tpdo2(i, m))

    # ------------------------------------------------------------------ callbacks (bus thread)
    def _on_tpdo1(self, i, pdo_map) -> None:
        sw, raw = pdo_map.map[0].raw, pdo_map.map[1].raw
        with self._lock:
            self._sw[i] = sw
            last = self._pos_raw[i]
            if last is None:
                self._pos[i] = raw
            else:  # unwrap the int32 counter
                self._pos[i] += ((raw - last + 2 ** 31) % 2 ** 32) - 2 ** 31
            self._pos_raw[i] = raw

    def _on_tpdo2(self, i, pdo_map) -> None:
        with self._lock:
            self._vel[i] = pdo_map.map[0].raw
            self._cur[i] = pdo_map.map[1].raw

    def _on_heartbeat(self, i, state) -> None:
        with self._lock:
            self._hb_t[i] = self.clock()
            self._hb_state[i] = state

    def _on_emcy(self, i, err) -> None:
        with self._lock:
            self._emcy[i] = None if err.code & 0xFF00 == 0 else err

    # ------------------------------------------------------------------ activate
    def activate(self) -> None:
        """Fault reset, Shutdown, Switch on, Enable operation on every node (SDO), each within
        ``enable_timeout_s``; the CSP target is set to the actual position before enabling."""
        for i, (ax, node) in enumerate(zip(self.axes, self.nodes)):
            self._enable(i, ax, node)
        now = self.clock()
        with self._lock:
            self._hb_t = [t if t is not None else now for t in self._hb_t]
            self._emcy = [None] * len(self.axes)
        self._active = True
        self.write(MotorCommand(position_rad=np.zeros(len(self.axes)), torque_Nm=np.zeros(len(self.axes))))

    def _enable(self, i, ax: Axis, node) -> None:
        sdo = node.sdo
        deadline = self.clock() + float(self.opts["enable_timeout_s"])
        last_cw = None
        while True:
            sw = sdo[0x6041].raw
            state = cia402_state(sw)
            if state == "OPERATION ENABLED":
                break
            if self.clock() > deadline:
                code = _error_code(sdo)
                raise DriveFault(f"EPOS4 node {ax.node_id} ({ax.name}) did not reach OPERATION ENABLED within "
                                 f"{self.opts['enable_timeout_s']:g} s: stuck in {state}{code}", node=ax.node_id,
                                 state=state)
            cw = next_controlword(state)
            if state == "SWITCHED ON":
                actual = sdo[0x6064].raw
                with self._lock:
                    self._home[i] = actual if self._pos_raw[i] is None else self._pos[i]
                    if self._pos_raw[i] is None:
                        self._pos[i], self._pos_raw[i] = actual, actual
                if ax.mode == "csp":
                    sdo[0x607A].raw = actual
                else:
                    sdo[0x6071].raw = 0
            if cw == CW_FAULT_RESET and last_cw == CW_FAULT_RESET:
                cw = CW_DISABLE_VOLTAGE  # the reset acts on a rising edge of bit 7
            if cw is not None:
                sdo[0x6040].raw = cw
                last_cw = cw
            time.sleep(0.002)
        with self._lock:
            self._sw[i] = sw

    # ------------------------------------------------------------------ cyclic
    def read(self) -> MotorState:
        now = self.clock()
        hb_timeout = self.heartbeat_ms * 1e-3
        with self._lock:
            pos, vel, cur, sw = self._pos - self._home, self._vel.copy(), self._cur.copy(), self._sw.copy()
            hb_t, hb_state, emcy = list(self._hb_t), list(self._hb_state), list(self._emcy)
        faults = []
        for i, ax in enumerate(self.axes):
            if hb_t[i] is None or now - hb_t[i] > hb_timeout:
                age = "never" if hb_t[i] is None else f"{1e3 * (now - hb_t[i]):.0f} ms ago"
                raise HeartbeatLost(f"EPOS4 node {ax.node_id} ({ax.name}): last heartbeat {age} "
                                    f"(consumer time {self.heartbeat_ms:g} ms)", node=ax.node_id)
            if hb_state[i] == 0:
                faults.append(f"{ax.name}: node {ax.node_id} rebooted (boot-up message)")
            if emcy[i] is not None:
                faults.append(f"{ax.name}: EMCY 0x{emcy[i].code:04X} {emcy[i].get_desc()}".rstrip())
            if self._active and sw[i] & SW_FAULT:
                faults.append(f"{ax.name}: statusword 0x{int(sw[i]):04X} fault bit")
            elif self._active and cia402_state(int(sw[i])) != "OPERATION ENABLED":
                faults.append(f"{ax.name}: left OPERATION ENABLED ({cia402_state(int(sw[i]))})")
        if faults and self._active:
            raise DriveFault("; ".join(faults), faults=tuple(faults))
        position = np.array([p / ax.counts_per_rad for p, ax in zip(pos, self.axes)])
        velocity = np.array([rpm_to_rad_s(v * self._vel_rpm[i]) / ax.ratio
                             for i, (v, ax) in enumerate(zip(vel, self.axes))])
        current = np.array([self._current_A(c, ax) for c, ax in zip(cur, self.axes)])
        return MotorState(t=now, position_rad=position, velocity_rad_s=velocity, current_A=current,
                          faults=tuple(faults))

    def _current_A(self, value, ax: Axis) -> float:
        obj = self.opts["current_object"]
        if obj == "0x6077":
            return value / 1000.0 * ax.rated_torque_Nm / ax.torque_constant_Nm_per_A
        if obj == "0x6078":
            return value / 1000.0 * ax.rated_current_A
        return value * 1e-3

    def write(self, cmd: MotorCommand) -> None:
        """One RPDO per node; the drive applies it at the next SYNC."""
        if not self._active:
            return
        for i, (ax, node) in enumerate(zip(self.axes, self.nodes)):
            tau = 0.0 if cmd.torque_Nm is None else float(cmd.torque_Nm[i])
            r = node.rpdo[1]
            r.map[0].raw = CW_ENABLE_OPERATION
            if ax.mode == "csp":
                if cmd.position_rad is None:
                    raise DriveFault(f"{ax.name} is in CSP mode but the command has no position")
                target = int(self._home[i] + round(float(cmd.position_rad[i]) * ax.counts_per_rad))
                r.map[1].raw = _int32(target)
                r.map[2].raw = ax.torque_permille(tau)
            else:
                r.map[1].raw = ax.torque_permille(tau)
            r.transmit()

    # ------------------------------------------------------------------ safe state
    def deactivate(self) -> None:
        """Quick stop on every node, by RPDO (applied at the next SYNC, within one period) and by SDO
        (in case the PDO path is the broken one). Idempotent; never raises."""
        was_active, self._active = self._active, False
        if self.network is None:
            return
        for i, (ax, node) in enumerate(zip(self.axes, self.nodes)):
            try:
                r = node.rpdo[1]
                if r.map:
                    r.map[0].raw = CW_QUICK_STOP
                    if ax.mode == "csp":
                        with self._lock:
                            r.map[1].raw = _int32(int(self._pos[i]))
                        r.map[2].raw = 0
                    else:
                        r.map[1].raw = 0
                    r.transmit()
            except Exception as exc:  # noqa: BLE001 - the next step (SDO quick stop) still runs
                logger.error("motor %s (node %d): quick-stop RPDO failed: %s: %s; trying the SDO next",
                             ax.name, ax.node_id, type(exc).__name__, exc)
        for node in self.nodes:
            try:
                node.sdo.RESPONSE_TIMEOUT = 0.05
                node.sdo[0x6040].raw = CW_QUICK_STOP if was_active else CW_DISABLE_VOLTAGE
            except Exception as exc:  # noqa: BLE001 - every drive gets its quick stop
                logger.error("node %s: quick stop by SDO 0x6040 failed: %s: %s", getattr(node, "id", "?"),
                             type(exc).__name__, exc)

    def cleanup(self) -> None:
        """Disable voltage, stop SYNC (after one last SYNC so pending RPDOs apply) and heartbeats,
        NMT pre-operational, close the bus. Idempotent; never raises."""
        net, self.network = self.network, None
        if net is None:
            return
        self._active = False
        for what, step in (("stop SYNC", lambda: net.sync.stop()), ("last SYNC", lambda: net.sync.transmit())):
            try:
                step()
            except Exception as exc:  # noqa: BLE001 - cleanup goes on
                logger.warning("EPOS4 cleanup: %s failed: %s: %s", what, type(exc).__name__, exc)
        for node in self.nodes:
            for what, action in (("SDO timeout", lambda: setattr(node.sdo, "RESPONSE_TIMEOUT", 0.05)),
                                 ("disable voltage", lambda: node.sdo[0x6040].__setattr__("raw", CW_DISABLE_VOLTAGE)),
                                 ("stop heartbeat consumer", lambda: node.sdo[0x1016][1].__setattr__("raw", 0)),
                                 ("NMT pre-operational", lambda: setattr(node.nmt, "state", "PRE-OPERATIONAL"))):
                try:
                    action()
                except Exception as exc:  # noqa: BLE001 - the other steps and nodes still run
                    logger.warning("EPOS4 cleanup, node %s: %s failed: %s: %s", getattr(node, "id", "?"), what,
                                   type(exc).__name__, exc)
        try:
            if self._master_hb is not None:
                self._master_hb.stop()
        except Exception as exc:  # noqa: BLE001
            logger.warning("EPOS4 cleanup: stopping the master heartbeat failed: %s: %s", type(exc).__name__, exc)
        try:
            net.disconnect()
        except Exception as exc:  # noqa: BLE001
            logger.warning("EPOS4 cleanup: closing the CAN bus failed: %s: %s", type(exc).__name__, exc)
        self.nodes = []

    @property
    def stats(self) -> dict:
        return {"bus_load": self.bus_load, "feedback_every": self.feedback_every,
                "nodes": {ax.name: ax.node_id for ax in self.axes}}


def _int32(counts: int) -> int:
    """An unwrapped count as the drive's wrapping int32 (0x607A, 0x6064)."""
    return ((counts + 2 ** 31) % 2 ** 32) - 2 ** 31


def _error_code(sdo) -> str:
    try:
        code = sdo[0x603F].raw
    except Exception as exc:  # noqa: BLE001 - only decorates a message that is already an error
        logger.debug("reading the error code 0x603F failed: %s: %s", type(exc).__name__, exc)
        return ""
    return f" (error code 0x{code:04X})" if code else ""
