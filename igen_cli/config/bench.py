"""The ``bench:`` section of a device file: its schema and its reader (defaults filled, ``--bench``
applied). One schema for ``igen run`` (the loop) and ``igen tune`` (the rate and delay the gains are
designed for); base ring, so both may read it (docs/architecture.md)."""

from __future__ import annotations

from ..errors import IgenError, IgenValueError
from .schema import Anything, Field, ListOf, Mapping, Number, SchemaError, String, Vector

IMU_BACKENDS = ("sim", "serial")
MOTOR_BACKENDS = ("sim", "epos4")
FT_BACKENDS = ("sim", "netft", "none")

ENCODER_OBSERVER_MOTORS = ("wheels", "all", "none")
"""Which motors ``bench.encoder_observer.motors`` observes (:mod:`igen_cli.control.joint_observer`)."""

LOOP_RATE_RANGE_HZ = (100.0, 20000.0)
"""Loop rates the bench (``bench.loop_rate_hz``) and ``igen tune --loop-rate-hz`` accept.

100 Hz at least: the band felt as inertia reaches 5 Hz, the position loops need their crossover
about there or above, and a sampled loop needs ~10 samples per period of its crossover and its
rate filter (at most a tenth of the loop rate: ``control.rate_loop.cutoff_choices``). A 10 Hz loop
(igen up to tune15 accepted it) has its Nyquist frequency at the band's edge and renders nothing
in 0.5-5 Hz."""
SENSING_DELAY_RANGE_MS = (0.0, 10.0)
"""Sensing delays the bench (``bench.sensing_delay_ms``) and ``igen tune --delay-ms`` accept.

10 ms is what a 1 kHz-class haptic loop rendering inertia up to the 5 Hz edge of the band felt as
inertia can be designed for: the delay alone shifts the rendered torque by 18 deg there (a 31 %
error before the Omega lead) and holds the position loops' crossover below about 7 Hz (the PID's
phase lead beyond the 45 deg margin, ~25 deg, over ``360 f delay``). Beyond it nothing in band is
rendered, and the bench's linearised loop (``control.rate_loop.closed_loop``), which carries the
line as states, costs as the cube of the delay in ticks (100 ms at 1 kHz: 175 s and 2.3 GB in
``igen tune``); see also :data:`MAX_SENSING_DELAY_TICKS`."""
MAX_SENSING_DELAY_TICKS = 50
"""Longest sensing delay in loop ticks (``sensing_delay_ms x loop_rate_hz / 1000``) the bench and
``igen tune`` accept: 10 ms at 5 kHz, 2.5 ms at 20 kHz. A loop that runs more ticks than that on
one stale sample gains nothing from its rate (run it slower); the linearised loop's cost grows as
the cube of the ticks (50: about a minute and 1 GB in ``igen tune``)."""


def delay_ticks_error(loop_rate_hz: float, sensing_delay_ms: float) -> str | None:
    """Why this rate and delay are refused (:data:`MAX_SENSING_DELAY_TICKS`), or None."""
    ticks = float(sensing_delay_ms) * 1e-3 * float(loop_rate_hz)
    if ticks <= MAX_SENSING_DELAY_TICKS + 1e-9:
        return None
    return (f"a {sensing_delay_ms:g} ms sensing delay is {ticks:.0f} ticks of a {loop_rate_hz:g} Hz loop, more "
            f"than the {MAX_SENSING_DELAY_TICKS} accepted: lower the delay to at most "
            f"{MAX_SENSING_DELAY_TICKS / float(loop_rate_hz) * 1e3:.3g} ms or the loop rate to at most "
            f"{MAX_SENSING_DELAY_TICKS / (float(sensing_delay_ms) * 1e-3):.4g} Hz")

FRICTION = Mapping({
    "coulomb_Nm": Number(default=0.0, minimum=0.0, doc="Coulomb friction torque at the joint"),
    "viscous_Nm_s_per_rad": Number(default=0.0, minimum=0.0, doc="viscous friction at the joint"),
})


class _PerMotor(Field):
    """A mapping motor name -> ``item`` (the names are checked against the device's motors by
    :func:`bench_config`, where the tree is known)."""

    kind = "mapping"

    def __init__(self, item, default={}, doc=""):  # noqa: B006  (validated into a fresh dict)
        super().__init__(default, doc)
        self.item = item

    def validate(self, value, path):
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise SchemaError(path, f"expected a mapping motor name -> entry, got {type(value).__name__} {value!r}")
        return {str(k): self.item.validate(v, tuple(path) + (k,)) for k, v in value.items()}


NUTATION_MODES = ("auto", "off")


class _OnOffAuto(String):
    """``auto``, ``on`` or ``off``; YAML's bare ``on``/``off`` (booleans) are taken as written."""

    def validate(self, value, path):
        if isinstance(value, bool):
            value = "on" if value else "off"
        return super().validate(value, path)


class _NutationDamping(Field):
    """``bench.nutation_damping``: ``auto`` (default: designed from the model per wheel speed,
    :mod:`igen_cli.control.nutation`), ``off`` (YAML's bare ``off``/``false`` too), or a mapping
    ``{zeta: .., corner_ratio: ..}`` (auto with those parameters). Validated into
    ``{"mode": "auto" | "off", "zeta": .., "corner_ratio": ..}``."""

    kind = "string or mapping"
    FIELDS = Mapping({
        "zeta": Number(default=0.02, positive=True, maximum=0.5,
                       doc="damping ratio of the nutation pole (linearised at home)"),
        "corner_ratio": Number(default=3.0, minimum=1.5, maximum=100.0,
                               doc="nutation frequency / the damper's high-pass corner"),
    }, default={})

    def validate(self, value, path):
        if value is None or value is True:
            value = "auto"
        if value is False:
            value = "off"
        if isinstance(value, str):
            if value not in NUTATION_MODES:
                raise SchemaError(path, f"must be auto, off or a mapping {{zeta, corner_ratio}}; got {value!r}")
            return {"mode": value, **self.FIELDS.validate({}, path)}
        if isinstance(value, dict):
            return {"mode": "auto", **self.FIELDS.validate(value, path)}
        raise SchemaError(path, f"must be auto, off or a mapping {{zeta, corner_ratio}}; got "
                                f"{type(value).__name__} {value!r}")


class _TorqueLoopCrossover(Field):
    """``bench.torque_loop.crossover_hz``: a crossover in Hz (> 0), ``auto`` (the highest of
    :data:`igen_cli.control.torque_loop.CROSSOVER_CHOICES_HZ` whose design meets the margins, where
    :func:`igen_cli.control.torque_loop.orbit_held`; else off) or ``off`` (YAML's ``off``/``false``
    too). Validated into a float, ``"auto"`` or None (off)."""

    kind = "number, auto or off"

    def validate(self, value, path):
        if value is None or value is False or value == "off":
            return None
        if value == "auto" or value is True:
            return "auto"
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not (value > 0 and value < float("inf")):
                raise SchemaError(path, f"must be a crossover > 0 Hz, auto or off; got {value!r}")
            return float(value)
        raise SchemaError(path, f"must be a crossover > 0 Hz, auto or off; got {type(value).__name__} {value!r}")


VERDICT_SCHEMA = Mapping({
    "in_band_error_pct": Number(default=10.0, positive=True, maximum=1e4,
                                doc="tolerated in-band relative rms error, percent"),
    "full_band_error_pct": Number(default=25.0, positive=True, maximum=1e4,
                                  doc="tolerated full-band relative rms error, percent"),
    "in_band_hz": Number(default=5.0, positive=True, maximum=100.0, doc="upper edge of the band felt as inertia"),
    "window_s": Number(default=2.0, positive=True, maximum=3600.0, doc="length of the sliding windows judged"),
    "min_prescribed_Nm": Number(default=1e-3, positive=True, doc="floor of the reference rms"),
}, default={}, doc="the rendering verdict's tolerance")
"""``bench.verdict:`` of a device file (and the keys ``--tolerance`` sets)."""


BENCH_SCHEMA = Mapping({
    "loop_rate_hz": Number(default=1000.0, minimum=LOOP_RATE_RANGE_HZ[0], maximum=LOOP_RATE_RANGE_HZ[1],
                           doc="control loop rate"),
    "sensing_delay_ms": Number(default=1.0, minimum=SENSING_DELAY_RANGE_MS[0], maximum=SENSING_DELAY_RANGE_MS[1],
                               doc="IMU sample-to-loop latency (sim: serial line and Arduino); at most 50 loop ticks "
                                   "(10 ms at 5 kHz, 2.5 ms at 20 kHz): igen_cli.config.bench.SENSING_DELAY_RANGE_MS says why"),
    "calibration_s": Number(default=0.5, minimum=0.0, maximum=60.0, doc="gyro bias calibration at rest"),
    "spinup_s": Number(default=None, minimum=0.0, maximum=60.0,
                       doc="flywheel spin-up after calibration (default: the shortest in which the wheel motors "
                           "reach the run's speed on half their peak torque, at least 0.5 s; igen_cli.bench.spinup)"),
    "omega_filter_hz": Number(default=None, positive=True,
                              doc="cut-off of the Omega / Omega_dot filter (default: chosen per run from the linearised "
                                  "loop through the gyro, igen_cli.control.rate_loop.choose_cutoff: the highest of "
                                  "50 .. 25 Hz (scaled to at most a tenth of the loop rate) whose loop decays at 20/s "
                                  "or faster with its lead)"),
    "omega_lead_ms": Number(default=None, minimum=0.0, maximum=100.0,
                            doc="the Omega fed to eq. 8 predicted this far ahead with the estimated Omega_dot "
                                "(default, for a run that spins its flywheels: designed per run on the linearised "
                                "loop, igen_cli.control.rate_loop.design_lead, about 0.9 ms short of the estimate's "
                                "lag at 1 kHz; 0 for one that does not; 0: off)"),
    "encoder_observer": Mapping({
        "motors": String(default="wheels", choices=ENCODER_OBSERVER_MOTORS,
                         doc="motors whose PID sees the observer's position instead of the encoder's"),
        "cutoff_hz": Number(default=None, positive=True, maximum=1000.0,
                            doc="bandwidth of the estimation error (both poles) (default: designed per run on "
                                "the linearised loop, igen_cli.control.joint_observer.design_cutoff: 1, 2 or 4 Hz, "
                                "the counts' quantization against the drives' torque error; 4 Hz where no "
                                "observed motor spins)"),
    }, default={}, doc="encoder observer (igen_cli.control.joint_observer)"),
    "nutation_damping": _NutationDamping(
        default="auto", doc="damper of the references' nutation mode (igen_cli.control.nutation): auto (designed from "
                            "the model at the run's wheel speed; weak, its in-band cost capped at 1 %, where its "
                            "corner lies in the rendering band), off, or {zeta: damping ratio, default 0.02, "
                            "corner_ratio: mode / high-pass corner, default 3} (auto with those)"),
    "orbit_hold": Mapping({
        "mode": _OnOffAuto(default="auto", choices=("auto", "on", "off"),
                           doc="auto (on where no flywheel spins and the motion is periodic, eq. 9 or sines on the simulated bench: the gimbals' orbit is eq. 8's neutral one and walks slowly), on, off"),
        "time_constant_s": Number(default=20.0, minimum=1.0, maximum=10000.0,
                                  doc="T: the gimbals' error against the attitude's configuration decays at 1/T"),
        "attitude_mean_s": Number(default=10.0, minimum=0.0, maximum=10000.0,
                                  doc="the attitude estimate's slow mean (two low-pass stages of this time constant) "
                                      "held where it settled, from 8 times it on, against the gyro's residual bias "
                                      "(0: not held)"),
        "evaluate_every_s": Number(default=0.25, positive=True, maximum=10.0,
                                   doc="period of the error's evaluation (the correction is held in between)"),
        "shift_every_s": Number(default=0.05, positive=True, maximum=10.0,
                                doc="period of the correction's shifts of the gimbal references (each with the "
                                    "velocity that keeps the momentum deficit)"),
        "geodesic_steps": Number(default=8, minimum=1, maximum=32, integer=True,
                                 doc="RK4 steps of the attitude's configuration along the geodesic (4 laws each, "
                                     "in one tick: 8 cost ~70 us on the VM, 32 ~0.3 ms of a 1-ms period)"),
    }, default={}, doc="orbit hold of the gimbals without wheel momentum (igen_cli.control.orbit_hold): the "
                       "gimbal references pulled, on the walk's time scale, to eq. 8's configuration of the frame's "
                       "attitude, against the walk of a motion that encloses area"),
    "torque_loop": Mapping({
        "crossover_hz": _TorqueLoopCrossover(
            default="auto", doc="crossover of the F/T torque loop (igen_cli.control.torque_loop: the measured user "
                               "torque's error against eq. 7 integrated and asked of the law on top of it; k_i "
                               "designed on the linearised loop, refused without 45 deg / 6 dB margins): Hz (below "
                               "Nyquist), auto (the highest of 3, 2, 1, 0.5 Hz that meets them; off where the gimbals' "
                               "orbit has nothing to hold it: no wheel momentum or a weak nutation damper; off without "
                               "an F/T and on a real one) or off"),
        "limit_Nm": Number(default=0.05, positive=True, doc="largest correction per axis (the integrator's clamp)"),
    }, default={}, doc="F/T torque loop (igen_cli.control.torque_loop)"),
    "estimator": Mapping({
        "kind": String(default="auto", choices=("auto", "model", "rate-filter"),
                       doc="Omega and Omega_dot from: model (the device's forward dynamics driven by the F/T and the "
                           "drives' currents, the gyro correcting it; igen_cli.control.model_observer), rate-filter "
                           "(the differentiated gyro alone), or auto (model on the simulated F/T; the rate filter "
                           "without an F/T and on a real one, whose frame the bench: section does not calibrate)"),
        "bandwidth_hz": Number(default=None, positive=True, maximum=100.0,
                               doc="the model observer's bandwidth, below which the gyro corrects the model "
                                   "(default: designed on the linearised loop, one of 5, 10, 20 Hz)"),
        "low_pass_hz": Number(default=None, positive=True, maximum=10000.0,
                              doc="its Omega_dot's first-order low-pass (default: designed, 50 Hz, 100 Hz or none)"),
    }, default={}, doc="the Omega / Omega_dot estimator"),
    "max_overruns_in_a_row": Number(default=10, minimum=1, integer=True, doc="more overrun periods in a row -> fault"),
    "verdict": VERDICT_SCHEMA,
    "imu": Mapping({
        "backend": String(default="sim", choices=IMU_BACKENDS, doc="sim | serial"),
        "url": String(default=None, doc="serial port or pyserial URL (e.g. /dev/ttyACM0, loop://)"),
        "baud": Number(default=1000000, positive=True, integer=True, doc="serial baud rate (the firmware's default; 115200 carries at most 677 frames/s)"),
        "sample_rate_hz": Number(default=1000.0, positive=True, maximum=8000.0, doc="gyro output rate"),
        "gyro_range_deg_s": Number(default=250.0, doc="MPU6050 full scale: 250, 500, 1000 or 2000"),
        "dlpf_hz": Number(default=188.0, positive=True, doc="MPU6050 digital low-pass bandwidth (the nearest DLPF_CFG; its register-map delay, 1.9 ms at 188 Hz, is modelled)"),
        "timeout_ms": Number(default=20.0, positive=True, doc="no new sample for this long -> ImuTimeout"),
        "max_sequence_gap": Number(default=5, minimum=1, integer=True, doc="lost samples tolerated -> ImuSequenceGap"),
        "crc_storm_frames": Number(default=20, minimum=1, integer=True, doc="bad frames in a row -> ImuCrcError"),
        "alignment_deg": Vector(default=[0.0, 0.0, 0.0], doc="IMU axes relative to the frame's, rotation vector (deg)"),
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
        "friction": _PerMotor(FRICTION, doc="per motor: coulomb_Nm, viscous_Nm_s_per_rad (joint side)"),
        "options": Anything(default=None, doc="backend-specific extras"),
    }, default={}, doc="drives"),
    "ft": Mapping({
        "backend": String(default="sim", choices=FT_BACKENDS, doc="sim | netft | none"),
        "host": String(default=None, doc="Net F/T address"),
        "port": Number(default=49152, minimum=1, maximum=65535, integer=True, doc="RDT UDP port"),
        "timeout_ms": Number(default=50.0, positive=True, doc="no new sample for this long -> FtTimeout"),
        "offset_Nm": Vector(default=[0.0, 0.0, 0.0], doc="torque reading at zero torque"),
        "scale": Number(default=1.0, positive=True, doc="torque reading / true torque"),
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
        try:
            cfg = BENCH_SCHEMA.validate(raw or {}, ("bench",))
        except SchemaError as exc:
            raise IgenValueError(str(exc)) from None
    why = delay_ticks_error(cfg["loop_rate_hz"], cfg["sensing_delay_ms"])
    if why:
        if device.doc is not None:
            raise device.doc.error(("bench", "sensing_delay_ms"), why)
        raise IgenValueError(why)
    if cfg["imu"]["gyro_range_deg_s"] not in (250, 500, 1000, 2000):
        msg = "MPU6050 full scale must be 250, 500, 1000 or 2000 deg/s"
        if device.doc is not None:
            raise device.doc.error(("bench", "imu", "gyro_range_deg_s"), msg)
        raise IgenValueError(msg)
    unknown = sorted(set(cfg["motors"]["friction"]) - set(device.tree.motors))
    if unknown:
        msg = f"friction for {unknown}: not motors of this device ({', '.join(device.tree.motors)})"
        if device.doc is not None:
            raise device.doc.error(("bench", "motors", "friction", unknown[0]), msg)
        raise IgenValueError(msg)
    if bench_option == "sim":
        for part in ("imu", "motors", "ft"):
            if cfg[part]["backend"] != "none":
                cfg[part]["backend"] = "sim"
    elif bench_option == "hardware":
        if all(cfg[p]["backend"] in ("sim", "none") for p in ("imu", "motors", "ft")):
            raise IgenError(f"--bench hardware: the bench: section of {device.path} names no hardware "
                            "backend (imu: serial, motors: epos4, ft: netft)")
    elif bench_option is not None:
        raise IgenValueError(f"--bench must be sim or hardware, got {bench_option!r}")
    cfg["hardware"] = any(cfg[p]["backend"] not in ("sim", "none") for p in ("imu", "motors", "ft"))
    return cfg
