"""Backend selection for ``igen run``, in one place: the device file's ``bench:`` section or ``--bench``.

``bench:`` section (every key optional; validated with located errors)::

    bench:
      loop_rate_hz: 1000          # control loop rate
      sensing_delay_ms: 1.0       # IMU sample -> loop latency (sim bench: serial line + Arduino)
      calibration_s: 0.5          # gyro bias calibration at rest at start-up
      spinup_s: 0.5               # then the flywheels ramp to their speed
      omega_filter_hz: 50         # Omega / Omega_dot estimator cut-off (delay 2 zeta / w = 4.5 ms)
      max_overruns_in_a_row: 10   # overrun storm threshold
      verdict: {in_band_error_pct: 10, full_band_error_pct: 25, in_band_hz: 5, window_s: 2}
      imu:    {backend: serial, url: /dev/ttyACM0, baud: 1000000}
      motors: {backend: epos4, interface: socketcan, channel: can0, node_ids: [1, 2, 3, 4]}
      ft:     {backend: netft, host: 192.168.1.1, port: 49152}

Names: imu ``sim | serial``; motors ``sim | epos4``; ft ``sim | netft | none``.

Real backends live in modules imported lazily (so the sim bench needs neither pyserial nor
python-can): ``igen_cli.bench.imu_serial.SerialImu``, ``igen_cli.bench.epos4.Epos4Motors``,
``igen_cli.bench.netft.NetFt``. Each is constructed as ``Class(config, device)`` where ``config``
is the validated sub-section (a dict with every key below, defaults filled in, plus ``loop_rate_hz``
and ``sensing_delay_ms`` of the bench) and ``device`` the loaded :class:`~igen_cli.device.Device`
(for ``device.actuators``: ratios, torque constants, current limits). Backend-specific extra keys go
under ``options:`` (a free mapping) and are the backend's to validate.
"""

from __future__ import annotations

import importlib

from ..config.schema import Anything, ListOf, Mapping, Number, String
from ..errors import IgenError
from ..sim.verdict import VERDICT_SCHEMA
from .interfaces import BenchFault

IMU_BACKENDS = ("sim", "serial")
MOTOR_BACKENDS = ("sim", "epos4")
FT_BACKENDS = ("sim", "netft", "none")

REAL = {
    ("imu", "serial"): ("igen_cli.bench.imu_serial", "SerialImu", "pyserial"),
    ("motors", "epos4"): ("igen_cli.bench.epos4", "Epos4Motors", "python-can, canopen"),
    ("ft", "netft"): ("igen_cli.bench.netft", "NetFt", ""),
}

LOOP_RATE_RANGE_HZ = (10.0, 20000.0)
"""Loop rates the bench (``bench.loop_rate_hz``) and ``igen tune --loop-rate-hz`` accept."""
SENSING_DELAY_RANGE_MS = (0.0, 100.0)
"""Sensing delays the bench (``bench.sensing_delay_ms``) and ``igen tune --delay-ms`` accept."""

BENCH_SCHEMA = Mapping({
    "loop_rate_hz": Number(default=1000.0, minimum=LOOP_RATE_RANGE_HZ[0], maximum=LOOP_RATE_RANGE_HZ[1],
                           doc="control loop rate"),
    "sensing_delay_ms": Number(default=1.0, minimum=SENSING_DELAY_RANGE_MS[0], maximum=SENSING_DELAY_RANGE_MS[1],
                               doc="IMU sample-to-loop latency (sim: serial line and Arduino)"),
    "calibration_s": Number(default=0.5, minimum=0.0, maximum=60.0, doc="gyro bias calibration at rest"),
    "spinup_s": Number(default=0.5, minimum=0.0, maximum=60.0, doc="flywheel spin-up after calibration"),
    "omega_filter_hz": Number(default=50.0, positive=True, doc="cut-off of the Omega / Omega_dot filter"),
    "max_overruns_in_a_row": Number(default=10, minimum=1, integer=True, doc="more overrun periods in a row -> fault"),
    "verdict": VERDICT_SCHEMA,
    "imu": Mapping({
        "backend": String(default="sim", choices=IMU_BACKENDS, doc="sim | serial"),
        "url": String(default=None, doc="serial port or pyserial URL (e.g. /dev/ttyACM0, loop://)"),
        "baud": Number(default=1000000, positive=True, integer=True, doc="serial baud rate (the firmware's default; 115200 carries at most 677 frames/s)"),
        "sample_rate_hz": Number(default=1000.0, positive=True, maximum=8000.0, doc="gyro output rate"),
        "gyro_range_deg_s": Number(default=250.0, doc="MPU6050 full scale: 250, 500, 1000 or 2000"),
        "dlpf_hz": Number(default=188.0, positive=True, doc="MPU6050 digital low-pass bandwidth"),
        "timeout_ms": Number(default=20.0, positive=True, doc="no new sample for this long -> ImuTimeout"),
        "max_sequence_gap": Number(default=5, minimum=1, integer=True, doc="lost samples tolerated -> ImuSequenceGap"),
        "crc_storm_frames": Number(default=20, minimum=1, integer=True, doc="bad frames in a row -> ImuCrcError"),
        "options": Anything(default=None, doc="backend-specific extras"),
    }, default={}, doc="gyro"),
    "motors": Mapping({
        "backend": String(default="sim", choices=MOTOR_BACKENDS, doc="sim | epos4"),
        "interface": String(default="socketcan", doc="python-can interface (socketcan, pcan, virtual, ...)"),
        "channel": String(default="can0", doc="python-can channel"),
        "bitrate": Number(default=1000000, positive=True, integer=True, doc="CAN bit rate"),
        "node_ids": ListOf(Number(minimum=1, maximum=127, integer=True), default=None, doc="CANopen node id per motor"),
        "mode": String(default="cst", choices=("csp", "cst"), doc="cyclic synchronous position | torque"),
        "heartbeat_ms": Number(default=50.0, positive=True, doc="heartbeat consumer time"),
        "encoder_counts_per_rev": Number(default=2048, positive=True, integer=True,
                                         doc="encoder counts per motor revolution (quadrature)"),
        "options": Anything(default=None, doc="backend-specific extras"),
    }, default={}, doc="drives"),
    "ft": Mapping({
        "backend": String(default="sim", choices=FT_BACKENDS, doc="sim | netft | none"),
        "host": String(default=None, doc="Net F/T address"),
        "port": Number(default=49152, minimum=1, maximum=65535, integer=True, doc="RDT UDP port"),
        "timeout_ms": Number(default=50.0, positive=True, doc="no new sample for this long -> FtTimeout"),
        "options": Anything(default=None, doc="backend-specific extras"),
    }, default={}, doc="force/torque sensor"),
})


def bench_config(device, bench_option: str | None = None) -> dict:
    """The validated ``bench:`` section of ``device`` (defaults filled), with ``--bench`` applied.

    ``bench_option``: None (the file decides), ``"sim"`` (every backend simulated) or ``"hardware"``
    (the file's backends; an error if the file names none).
    """
    raw = (device.sections or {}).get("bench")
    if device.doc is not None:
        cfg = device.doc.validate(BENCH_SCHEMA, raw or {}, ("bench",))
    else:  # a device built in code
        from ..config.schema import SchemaError
        try:
            cfg = BENCH_SCHEMA.validate(raw or {}, ("bench",))
        except SchemaError as exc:
            raise IgenError(str(exc)) from None
    if cfg["imu"]["gyro_range_deg_s"] not in (250, 500, 1000, 2000):
        msg = "MPU6050 full scale must be 250, 500, 1000 or 2000 deg/s"
        if device.doc is not None:
            raise device.doc.error(("bench", "imu", "gyro_range_deg_s"), msg)
        raise IgenError(msg)
    if bench_option == "sim":
        for part in ("imu", "motors", "ft"):
            if cfg[part]["backend"] != "none":
                cfg[part]["backend"] = "sim"
    elif bench_option == "hardware":
        if all(cfg[p]["backend"] in ("sim", "none") for p in ("imu", "motors", "ft")):
            raise IgenError(f"--bench hardware: the bench: section of {device.path} names no hardware "
                            "backend (imu: serial, motors: epos4, ft: netft)")
    elif bench_option is not None:
        raise IgenError(f"--bench must be sim or hardware, got {bench_option!r}")
    cfg["hardware"] = any(cfg[p]["backend"] not in ("sim", "none") for p in ("imu", "motors", "ft"))
    return cfg


def _real(part, name, config, device):
    module, cls, packages = REAL[(part, name)]
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name == module:
            raise IgenError(f"bench {part} backend {name!r} is not available: module {module} is missing "
                            "from this installation") from None
        raise IgenError(f"bench {part} backend {name!r} needs the package {exc.name!r}"
                        + (f" ({packages})" if packages else "") + "; install it to use real hardware") from None
    try:
        klass = getattr(mod, cls)
    except AttributeError:
        raise IgenError(f"bench {part} backend {name!r}: {module} has no class {cls}") from None
    try:
        return klass(config, device)
    except BenchFault:
        raise
    except IgenError as exc:   # a configuration the backend refuses: say where it is in the device file
        if getattr(device, "doc", None) is None:
            raise
        raise device.doc.error(("bench", part), str(exc)) from None


def make_backends(device, bench_option: str | None = None, sim_bench=None, config=None):
    """``(imu, motors, ft)`` backends for ``device`` (``ft`` is None for ``ft: {backend: none}``).

    The simulated parts share one plant: ``sim_bench`` (a :class:`~igen_cli.bench.simbench.SimBench`)
    must be given when any part is ``sim``. ``config`` is :func:`bench_config`'s result (computed here
    if omitted).
    """
    cfg = config or bench_config(device, bench_option)
    out = []
    for part in ("imu", "motors", "ft"):
        name = cfg[part]["backend"]
        sub = {**cfg[part], "loop_rate_hz": cfg["loop_rate_hz"], "sensing_delay_ms": cfg["sensing_delay_ms"]}
        if name == "none":
            out.append(None)
        elif name == "sim":
            if sim_bench is None:
                raise IgenError(f"bench {part} backend 'sim' needs a simulated bench")
            out.append(sim_bench.backend(part))
        else:
            out.append(_real(part, name, sub, device))
    return tuple(out)
