"""A scenario: the frame motion, the inertia to render, initial motor state, and the integrator.

Built from a scenario YAML file (``scenarios/paper-fig3.yaml``) and/or command-line options (options
win). ``Scenario()`` with no arguments is the paper's Fig. 3 scenario (section III, eq. 9).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..config import loader
from ..config.schema import Anything, ListOf, Mapping, Number, String, Vector
from ..config.units import rpm_to_rad_s
from ..errors import IgenError, IgenValueError
from ..model.rendering import DEFAULT_SINGULARITY_THRESHOLD
from .motion import AxisSine, SampledMotion, SineSum
from .motion_io import parse_columns, sensor_rotation

PAPER_INERTIA = 6.62e-3
"""Section III: a solid cube of the same size with twice the devices' mass, kg m^2 per axis."""

METHODS = ("DOP853", "RK45", "Radau", "BDF", "LSODA")

LIMITS = {
    "amplitude_deg": (0.0, 3600.0), "frequency_hz": (0.0, 100.0), "wheel_speed_rpm": (-1e5, 1e5),
    "duration_s": (0.0, 3600.0), "rate_hz": (1.0, 1e6), "rtol": (1e-14, 1e-4), "atol": (1e-16, 1e-5),
    "singularity_threshold": (0.0, 1.0), "inertia_ratio": (0.0, 1000.0),
}
"""Valid ranges of the scenario values, shared by the scenario file and the command-line options.

The tolerances stop at rtol 1e-4 / atol 1e-5: the gimbals' rates carry eq. (8)'s undamped nutation,
whose error accumulates over the run, so a looser tolerance gives peaks that are wrong, not rough,
while every residual passes (measured on Fig. 3's DGG: gimbal 1 at 114 rpm with RK45 at rtol 1e-2,
40 rpm with DOP853, against 44.3 converged; Fig. 4's 10 I_t point 1165 against 261 rpm). At the
bounds every built-in device's Fig. 3 peaks are within 0.4 % of the converged ones and Fig. 4's
10 I_t within 1.2 %, with DOP853, RK45 and LSODA."""
OPEN_BELOW = ("frequency_hz", "duration_s")
"""Keys whose lower bound is excluded."""


def ratios_problem(ratios):
    """Why a sweep's inertia ratios are refused (None: they are not): the range of
    ``--inertia-ratio`` (:data:`LIMITS`), so a sweep cannot ask what one simulation may not (a
    ratio of 1e9 made the integrator crawl for hours at microsecond steps)."""
    lo, hi = LIMITS["inertia_ratio"]
    bad = [k for k in ratios if not lo <= k <= hi]
    if bad:
        return f"inertia ratios must be within {lo:g}..{hi:g} (I_a = k x basis), got {bad[0]:g}"
    return None


def limited(key, doc):
    """A scenario-file number field with the shared range of ``key``."""
    lo, hi = LIMITS[key]
    return Number(default=None, minimum=None if key in OPEN_BELOW else lo, positive=key in OPEN_BELOW,
                  maximum=hi, doc=doc)


@dataclass(frozen=True)
class Scenario:
    """Everything a simulation needs besides the device. SI units; angles in radians.

    Immutable; :meth:`with_` makes a changed copy. ``Scenario()`` is the paper's Fig. 3 run.

    Attributes
    ----------
    name : str
        The scenario's name (its file's stem).
    motion : AxisSine, SineSum or SampledMotion
        The prescribed frame motion Omega(t) (frame B).
    inertia_kg_m2 : float, sequence or array_like
        I_a (eq. 7): one value (isotropic), ``[a, b, c]`` or 3x3 [kg m^2]; ignored when
        ``inertia_ratio`` is set.
    inertia_ratio : float or None
        I_a as this multiple of the device's reference inertia.
    wheel_speed_rpm : float
        Initial speed of every wheel [rpm] (the YAML key's unit; converted by :meth:`initial_state`).
    wheel_speed_set : bool
        The wheel speed was given (``--wheel-rpm`` or the scenario file's ``wheel_speed_rpm``), not
        the default: ``--washout auto`` keeps it (otherwise it may choose the wheels at rest).
    wheel_speed_from : str or None
        Where a speed that was not given came from: ``"tuning.wheel_speed_rpm"`` when a run takes
        its tuning's design speed (:func:`igen_cli.sim.washout.at_tuned_wheel_speed`); in the
        summary's ``scenario`` only then.
    initial_angles_rad : dict of str to float
        Initial motor angles by motor name [rad] (others start at 0).
    initial_rates_rad_s : dict of str to float
        Initial motor rates by motor name [rad/s], added to the wheels' speed (others at rest);
        ``--washout auto`` sets them to the momentum-matched start
        (:func:`igen_cli.control.washout_design.matched_start`).
    duration_s, rate_hz : float
        Simulated time [s] and output sample rate [Hz].
    method : str
        scipy solver (one of :data:`METHODS`).
    rtol, atol : float
        Solver tolerances.
    singularity_threshold : float
        The run stops where sigma_min / sigma_max of M12 falls below it (eq. 8).
    locate, file_motors, sweep_ratios, sweep_basis_kg_m2
        Where the values came from (for located errors) and ``igen sweep``'s defaults.
    """

    name: str = "paper-fig3"
    motion: object = field(default_factory=AxisSine)
    inertia_kg_m2: object = PAPER_INERTIA       # number, [a, b, c] or 3x3; ignored if inertia_ratio set
    inertia_ratio: float | None = None          # times the device's reference inertia
    wheel_speed_rpm: float = 500.0
    wheel_speed_set: bool = False               # given by the user or the file, not the default
    wheel_speed_from: str | None = None         # where a speed not given came from ("tuning.wheel_speed_rpm")
    initial_angles_rad: dict = field(default_factory=dict)   # motor name -> angle
    initial_rates_rad_s: dict = field(default_factory=dict)  # motor name -> rate added at t = 0
    duration_s: float = 2.5
    rate_hz: float = 1000.0
    method: str = "DOP853"
    rtol: float = 1e-10
    atol: float = 1e-12
    singularity_threshold: float = DEFAULT_SINGULARITY_THRESHOLD
    locate: object = None                       # Document.error of the scenario file, for located errors
    file_motors: frozenset = frozenset()        # motor names the file's initial_angles_deg gives
    sweep_ratios: tuple | None = None          # igen sweep's --ratios, from the file's sweep: section
    sweep_basis_kg_m2: float | None = None      # igen sweep's --basis

    def with_(self, **changes):
        """A copy with the given fields replaced (``None`` values are ignored)."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})

    def inertia(self, device) -> np.ndarray:
        """The prescribed I_a (eq. 7) for a device.

        Parameters
        ----------
        device : igen_cli.device.Device
            Gives the reference inertia when ``inertia_ratio`` is set.

        Returns
        -------
        numpy.ndarray, shape (3, 3)
            I_a [kg m^2].
        """
        if self.inertia_ratio is not None:       # the product faces the same checks as a given I_a
            return inertia_matrix(self.inertia_ratio * np.asarray(device.reference_inertia, dtype=float))
        return inertia_matrix(self.inertia_kg_m2)

    def initial_state(self, tree):
        """The initial motor state.

        Parameters
        ----------
        tree : igen_cli.model.tree.RigidBodyTree
            Gives the motor names and which motors are wheels.

        Returns
        -------
        q0, q_dot0 : numpy.ndarray, shape (n,)
            Angles [rad] from ``initial_angles_rad``; speeds [rad/s]: wheels at
            ``wheel_speed_rpm``, the others at rest.

        Raises
        ------
        igen_cli.errors.IgenValueError
            An initial angle for a motor the tree does not have (located in the scenario file
            when it came from one).
        """
        unknown = sorted(set(self.initial_angles_rad) - set(tree.motors))
        if unknown:
            reason = f"initial angle for unknown motor(s) {unknown}; motors are {list(tree.motors)}"
            if self.locate is not None and unknown[0] in self.file_motors:
                raise self.locate(("initial_angles_deg", unknown[0]), reason)
            raise IgenValueError(reason)
        q0 = np.array([self.initial_angles_rad.get(m, 0.0) for m in tree.motors], dtype=float)
        dq0 = np.array([(rpm_to_rad_s(self.wheel_speed_rpm) if m in tree.wheels else 0.0)
                        + self.initial_rates_rad_s.get(m, 0.0) for m in tree.motors])
        return q0, dq0

    def check(self):
        """Raise if the scenario asks for more than its motion can give (a log has an end)."""
        span = getattr(self.motion, "duration", None)
        if span is not None and self.duration_s > span * (1 + 1e-9):
            raise IgenError(f"the motion log {self.motion.source} covers {span:g} s; the duration "
                            f"{self.duration_s:g} s would extrapolate it (use --duration <= {span:g})")

    def describe(self, device=None):
        out = {"name": self.name, "motion": self.motion.describe(),
               "wheel_speed_rpm": self.wheel_speed_rpm,
               **({"wheel_speed_from": self.wheel_speed_from} if self.wheel_speed_from else {}),
               "initial_angles_deg": {k: float(np.degrees(v)) for k, v in self.initial_angles_rad.items()},
               **({"initial_rates_rpm": {k: float(v * 30.0 / np.pi) for k, v in self.initial_rates_rad_s.items()}}
                  if self.initial_rates_rad_s else {}),
               "duration_s": self.duration_s, "rate_hz": self.rate_hz,
               "integrator": {"method": self.method, "rtol": self.rtol, "atol": self.atol},
               "singularity_threshold": self.singularity_threshold}
        if self.inertia_ratio is not None:
            out["inertia_ratio"] = self.inertia_ratio
        if device is not None:
            out["inertia_kg_m2"] = self.inertia(device)
        return out


def frange(start: float, stop: float, step: float) -> tuple:
    """``START:STOP:STEP`` with STOP included (``0:10:0.5`` -> 21 values), free of float drift.

    Parameters
    ----------
    start, stop, step : float
        Finite bounds, ``stop >= start``, ``step > 0``.

    Returns
    -------
    tuple of float
        At most 100000 values, each rounded to 12 decimals.

    Raises
    ------
    igen_cli.errors.IgenValueError
        Non-finite bounds, a step <= 0, ``stop < start`` or too many values.
    """
    if not all(map(math.isfinite, (start, stop, step))):
        raise IgenValueError("range bounds and step must be finite")
    if step <= 0:
        raise IgenValueError(f"range step must be > 0, got {step:g}")
    if stop < start:
        raise IgenValueError(f"range stop {stop:g} is below start {start:g}")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    if n > 100000:
        raise IgenValueError(f"range {start:g}:{stop:g}:{step:g} has {n} values (at most 100000)")
    return tuple(float(round(start + k * step, 12)) for k in range(n))


def parse_values(text: str) -> tuple:
    """Parse a list of values as the CLI and scenario files write it.

    Parameters
    ----------
    text : str
        ``V1,V2,...`` or ``START:STOP:STEP`` (see :func:`frange`).

    Returns
    -------
    tuple of float
        The finite values.

    Raises
    ------
    igen_cli.errors.IgenValueError
        Text that is neither form, no values, or a non-finite value.
    """
    text = text.strip().replace(" ", "")
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise ValueError
        else:
            items = text.split(",")
            values = tuple(float(v) for v in items if v != "")
    except ValueError:
        raise IgenValueError(f"expected V1,V2,... or START:STOP:STEP, got {text!r}") from None
    if ":" in text:
        return frange(*parts)     # outside the try: its own messages (a ValueError too) stay
    if values and "" in items:    # "1,,2": a value left out, not a list of two
        raise IgenValueError(f"expected V1,V2,... or START:STOP:STEP, got {text!r}: item {items.index('') + 1} "
                             "is empty")
    if not values:
        raise IgenValueError("no values given")
    if not all(map(math.isfinite, values)):
        raise IgenValueError(f"values must be finite, got {text!r}")
    return values


def builtin_scenarios() -> dict:
    """Built-in scenario names (``paper-fig3``, ``paper-fig4``) -> paths."""
    return loader.builtin_files("igen_scenarios")


MAX_INERTIA_KG_M2 = 1e3
"""The largest I_a entry accepted (kg m^2): a million times a hand-held device's; 1e300 reached the
integrator and stopped there (exit 3) instead of being refused as input."""


def inertia_matrix(value) -> np.ndarray:
    """An inertia I_a as a 3x3 matrix.

    Parameters
    ----------
    value : float, sequence of 3 floats or array_like, shape (3, 3)
        One value (isotropic), ``[a, b, c]`` (diagonal) or a full 3x3 [kg m^2].

    Returns
    -------
    numpy.ndarray, shape (3, 3)

    Raises
    ------
    igen_cli.errors.IgenValueError
        Another shape, a non-finite entry, or a matrix that is not symmetric positive
        semi-definite.
    """
    try:
        I = np.asarray(value, dtype=float)
    except (TypeError, ValueError):      # a mapping, a ragged list, a word: a message, not a traceback
        raise IgenValueError(f"inertia must be one value, a,b,c or a 3x3 matrix; got {value!r:.80}") from None
    if not np.all(np.isfinite(I)):        # before expanding: inf x the identity's zeros is nan (and a warning)
        raise IgenValueError(f"inertia must be one value, a,b,c or a 3x3 matrix; got {np.asarray(value).tolist()}")
    if I.ndim == 0:
        I = I * np.eye(3)
    elif I.shape == (3,):
        I = np.diag(I)
    if I.shape != (3, 3):
        raise IgenValueError(f"inertia must be one value, a,b,c or a 3x3 matrix; got {np.asarray(value).tolist()}")
    if not np.allclose(I, I.T, atol=1e-12):
        raise IgenValueError("inertia must be symmetric")
    if np.linalg.eigvalsh(I)[0] < -1e-12:
        raise IgenValueError(f"inertia must be positive semi-definite; eigenvalues {np.linalg.eigvalsh(I).tolist()}")
    if np.abs(I).max() > MAX_INERTIA_KG_M2:
        raise IgenValueError(f"inertia must be within {MAX_INERTIA_KG_M2:g} kg m^2 per entry (a hand-held device's is "
                             f"about 1e-3; the largest here is {np.abs(I).max():g}: a unit slip?)")
    return I


_SINE = {"axis": Vector(default=None, doc="rotation axis, frame coordinates (any length)"),
         "amplitude_deg": limited("amplitude_deg", "A of eq. (9)"),
         "frequency_hz": limited("frequency_hz", "f of eq. (9)"),
         "phase_deg": Number(default=0.0, doc="phase of the sine")}

SCENARIO_SCHEMA = Mapping({
    "name": String(default=None, doc="scenario name (default: the file name)"),
    "description": String(default="", doc="one line"),
    "motion": Mapping({
        "type": String(default="sine", choices=("sine", "sines", "csv"), doc="sine | sines | csv"),
        **_SINE,
        "components": ListOf(Mapping(_SINE), default=None, min_length=1, doc="for type sines"),
        "path": String(default=None, doc="for type csv: a gyroscope log (README: Motion logs), relative to this file"),
        "columns": Anything(default=None, doc="for type csv: t=COL,x=COL,y=COL,z=COL[,t_unit=..][,unit=..] "
                                              "or a mapping with those keys"),
        "rotation": Anything(default=None, doc="for type csv: sensor-to-frame rotation (-y,x,z; 3x3; "
                                               "quaternion w,x,y,z)"),
        "cutoff_hz": Number(default=None, minimum=0.5, maximum=1e4, doc="for type csv: low-pass cut-off [15]"),
        "range_deg_s": Number(default=None, positive=True, doc="for type csv: the gyro's full scale"),
        "max_gap_s": Number(default=None, minimum=0.0, maximum=3600.0, doc="for type csv: longest gap bridged [0.05]"),
        "strict": Anything(default=None, doc="for type csv: true refuses a log with any bad sample"),
    }, default={}, doc="the frame motion (eq. 9 by default)"),
    "inertia_kg_m2": Anything(default=None, doc="I_a: one value, [a, b, c] or 3x3"),
    "inertia_ratio": limited("inertia_ratio", "I_a as a multiple of the device's reference inertia"),
    "wheel_speed_rpm": limited("wheel_speed_rpm", "initial speed of every flywheel motor"),
    "initial_angles_deg": Anything(default=None, doc="motor name -> initial angle"),
    "duration_s": limited("duration_s", "simulated time"),
    "rate_hz": limited("rate_hz", "output samples per second"),
    "integrator": Mapping({
        "method": String(default=None, choices=METHODS, doc="scipy solve_ivp method"),
        "rtol": limited("rtol", "relative tolerance"),
        "atol": limited("atol", "absolute tolerance"),
    }, default={}, doc="scipy integrator"),
    "singularity_threshold": limited("singularity_threshold", "stop when sigma_min/sigma_max of M12 falls below"),
    "sweep": Mapping({
        "ratios": String(default=None, doc="START:STOP:STEP or K1,K2,... (igen sweep --ratios), each within 0..1000"),
        "basis_kg_m2": Number(default=None, positive=True, doc="basis of the ratios (igen sweep --basis)"),
    }, default={}, doc="defaults for igen sweep"),
})


def _sine(spec, base: AxisSine) -> AxisSine:
    return AxisSine(axis=tuple(spec["axis"]) if spec.get("axis") is not None else base.axis,
                    amplitude_rad=np.radians(spec["amplitude_deg"]) if spec.get("amplitude_deg") is not None
                    else base.amplitude_rad,
                    frequency_hz=spec["frequency_hz"] if spec.get("frequency_hz") is not None else base.frequency_hz,
                    phase_rad=np.radians(spec.get("phase_deg") or 0.0))


def load_scenario(path) -> Scenario:
    """Load a scenario YAML file.

    Parameters
    ----------
    path : str or pathlib.Path
        The file (``scenarios/paper-fig3.yaml`` is an example).

    Returns
    -------
    Scenario

    Raises
    ------
    igen_cli.errors.DeviceFileError
        A value that breaks the schema, located as ``file:line:col: key.path: reason``.
    """
    path = Path(path)
    doc = loader.load(path)
    data = doc.validate(SCENARIO_SCHEMA)
    m = data["motion"]
    for k, spec in [((), m)] + [(("components", i), c) for i, c in enumerate(m["components"] or [])]:
        if spec.get("axis") is not None and not any(spec["axis"]):
            raise doc.error(("motion",) + k + ("axis",), "axis is zero")
    log_keys = ("columns", "rotation", "cutoff_hz", "range_deg_s", "max_gap_s", "strict")
    if m["type"] != "csv":
        extra = [k for k in log_keys if m.get(k) is not None]
        if extra:
            raise doc.error(("motion", extra[0]), f"{extra[0]} applies to type csv only")
    if m["type"] == "sine":
        if m["components"] is not None or m["path"] is not None:
            raise doc.error(("motion",), "type sine takes axis, amplitude_deg, frequency_hz, phase_deg")
        motion = _sine(m, AxisSine())
    elif m["type"] == "sines":
        if not m["components"]:
            raise doc.error(("motion",), "type sines needs a list of components")
        motion = SineSum(tuple(_sine(c, AxisSine()) for c in m["components"]))
    else:
        if not m["path"]:
            raise doc.error(("motion",), "type csv needs path")
        if m.get("strict") is not None and not isinstance(m["strict"], bool):
            raise doc.error(("motion", "strict"), "expected true or false")
        log = (path.parent / m["path"]) if not Path(m["path"]).is_absolute() else Path(m["path"])
        if not log.is_file():
            raise doc.error(("motion", "path"), f"no such file: {log}")
        for key in ("columns", "rotation"):
            if m.get(key) is not None:
                try:
                    (parse_columns if key == "columns" else sensor_rotation)(m[key])
                except IgenError as exc:
                    raise doc.error(("motion", key), str(exc)) from None
        motion = SampledMotion.from_csv(log, columns=m.get("columns"), rotation=m.get("rotation"),
                                        cutoff_hz=m.get("cutoff_hz"),
                                        range_rad_s=None if m.get("range_deg_s") is None
                                        else math.radians(m["range_deg_s"]),
                                        max_gap_s=m.get("max_gap_s"), strict=bool(m.get("strict")))
    if data["inertia_kg_m2"] is not None and data["inertia_ratio"] is not None:
        raise doc.error(("inertia_ratio",), "give inertia_kg_m2 or inertia_ratio, not both")
    inertia = PAPER_INERTIA
    if data["inertia_kg_m2"] is not None:
        try:
            inertia = inertia_matrix(data["inertia_kg_m2"])
        except IgenError as exc:
            raise doc.error(("inertia_kg_m2",), str(exc)) from None
    angles = data["initial_angles_deg"] or {}
    if not isinstance(angles, dict):
        raise doc.error(("initial_angles_deg",), "expected a mapping of motor name -> angle in degrees")
    for name, v in angles.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise doc.error(("initial_angles_deg", name), f"expected a finite angle in degrees, got {v!r}")
    integ = data["integrator"]
    ratios = None
    if data["sweep"]["ratios"] is not None:
        try:
            ratios = parse_values(data["sweep"]["ratios"])
        except IgenError as exc:
            raise doc.error(("sweep", "ratios"), str(exc)) from None
        why = ratios_problem(ratios)
        if why:
            raise doc.error(("sweep", "ratios"), why)
    base = Scenario()
    return base.with_(name=data["name"] or path.stem, motion=motion, inertia_kg_m2=inertia,
                      inertia_ratio=data["inertia_ratio"], wheel_speed_rpm=data["wheel_speed_rpm"],
                      wheel_speed_set=data["wheel_speed_rpm"] is not None,
                      initial_angles_rad={k: float(np.radians(v)) for k, v in angles.items()},
                      duration_s=data["duration_s"] or (motion.duration if isinstance(motion, SampledMotion)
                                                        else None),
                      rate_hz=data["rate_hz"], method=integ["method"], rtol=integ["rtol"], atol=integ["atol"],
                      singularity_threshold=data["singularity_threshold"],
                      sweep_ratios=ratios, sweep_basis_kg_m2=data["sweep"]["basis_kg_m2"],
                      locate=doc.error, file_motors=frozenset(angles))
