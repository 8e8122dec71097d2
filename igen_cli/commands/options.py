"""Scenario options shared by ``igen simulate`` and ``igen sweep`` (one definition, one parser)."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import click
import numpy as np

from ..sim.motion import MIN_CUTOFF_HZ, AxisSine, SampledMotion
from ..sim.scenario import LIMITS, METHODS, OPEN_BELOW, Scenario, builtin_scenarios, inertia_matrix, load_scenario
from .types import FiniteRange


def _range(key):
    lo, hi = LIMITS[key]
    return FiniteRange(lo, hi, min_open=key in OPEN_BELOW)


def _scenario(ctx, param, value):
    if value is None:
        return None
    builtin = builtin_scenarios()
    if value in builtin:
        return builtin[value]
    path = Path(value)
    if not path.is_file():
        raise click.BadParameter(f"{value!r} is neither a built-in scenario ({', '.join(builtin)}) nor a file")
    return path


def _floats(text, count=None, name="value"):
    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise click.BadParameter(f"expected comma-separated numbers, got {text!r}") from None
    if count is not None and len(values) not in count:
        raise click.BadParameter(f"expected {' or '.join(map(str, count))} numbers, got {len(values)}")
    if not all(np.isfinite(values)):
        raise click.BadParameter("values must be finite")
    return values


AXIS_MAX = 1e6
"""--axis: a direction; components beyond this are a typo, not an axis."""


def _axis(ctx, param, value):
    if value is None:
        return None
    axis = _floats(value, (3,))
    if not any(axis):
        raise click.BadParameter("the axis must not be zero")
    if max(map(abs, axis)) > AXIS_MAX:
        raise click.BadParameter(f"axis components must be within +-{AXIS_MAX:g} (only the direction matters), "
                                 f"got {value!r}")
    return tuple(axis)


def _inertia(ctx, param, value):
    if value is None:
        return None
    vals = _floats(value, (1, 3, 9))
    try:
        return inertia_matrix(vals[0] if len(vals) == 1 else vals if len(vals) == 3 else np.reshape(vals, (3, 3)))
    except Exception as exc:
        raise click.BadParameter(str(exc)) from None


def _angles(ctx, param, values):
    out = {}
    for item in values:
        name, sep, angle = item.partition("=")
        if not sep:
            raise click.BadParameter(f"expected MOTOR=DEGREES, got {item!r}")
        try:
            value = float(angle)
        except ValueError:
            raise click.BadParameter(f"expected MOTOR=DEGREES, got {item!r}") from None
        if not np.isfinite(value):
            raise click.BadParameter(f"the angle must be a finite number of degrees, got {item!r}")
        out[name.strip()] = float(np.radians(value))
    return out or None


def scenario_options(f=None, *, without=(), rtol_default="1e-10"):
    """Attach the scenario options to a click command (all but the ``without`` parameter names);
    ``rtol_default``: the ``--rtol`` default its help states (a design sweep's differs)."""
    if f is None:
        return functools.partial(scenario_options, without=without, rtol_default=rtol_default)
    opts = [
        click.option("--scenario", "scenario_file", callback=_scenario, metavar="NAME|FILE",
                     help="Built-in scenario (paper-fig3, paper-fig4) or a scenario YAML; options below override it."),
        click.option("--axis", callback=_axis, metavar="X,Y,Z", help="Rotation axis of eq. (9) [2,1,-2]."),
        click.option("--amplitude-deg", type=_range("amplitude_deg"), help="Amplitude A of eq. (9) [60]."),
        click.option("--frequency-hz", type=_range("frequency_hz"), help="Frequency f of eq. (9) [0.4]."),
        click.option("--motion-csv", type=click.Path(exists=True, dir_okay=False, path_type=Path),
                     help="A gyroscope log: igen t,wx,wy,wz, Sensor Logger, phyphox or EuRoC (detected from "
                          "the header), or any CSV with --motion-columns. Checked, low-passed, interpolated."),
        click.option("--motion-columns", metavar="t=COL,x=COL,y=COL,z=COL[,t_unit=ms][,unit=deg/s]",
                     help="Map a log's columns (time units s|ms|us|ns [s], rates rad/s|deg/s [rad/s])."),
        click.option("--motion-rotation", metavar="-y,x,z|9 VALUES|W,X,Y,Z",
                     help="Sensor-to-frame rotation: signed permutation (x=-y,y=x,z=z or -y,x,z), a "
                          "row-major 3x3 matrix or a unit quaternion w,x,y,z."),
        click.option("--motion-cutoff", "motion_cutoff_hz", type=FiniteRange(MIN_CUTOFF_HZ, 1e4),
                     metavar="HZ", help="Low-pass cut-off of the log [15, at most 0.3 x its sample rate]."),
        click.option("--motion-range-dps", type=FiniteRange(0.0, 1e6, min_open=True), metavar="DEG/S",
                     help="The gyro's full scale: samples beyond it are outliers [known for EuRoC]."),
        click.option("--motion-max-gap", "motion_max_gap_s", type=FiniteRange(0.0, 3600.0), metavar="S",
                     help="Longest gap in the log bridged with a warning; a longer one refuses it [0.05]."),
        click.option("--strict", "motion_strict", is_flag=True, default=None,
                     help="Refuse a motion log with any bad sample (outlier, gap, time step, clipping)."),
        click.option("--inertia", callback=_inertia, metavar="I|A,B,C",
                     help="Prescribed inertia I_a in kg m^2: one value, a diagonal A,B,C, or 9 values [6.62e-3]."),
        click.option("--inertia-ratio", type=_range("inertia_ratio"), help="I_a = K x the device's reference inertia."),
        click.option("--wheel-rpm", type=_range("wheel_speed_rpm"), help="Initial flywheel speed [500, or the tuning: section's wheel_speed_rpm where its washout and loops run "
                                                                   "(simulate --washout, run, sweep --bench, tune --use-washout) and no scenario file "
                                                                   "sets one; --washout auto may design for 0 when it is not given]."),
        click.option("--initial-deg", multiple=True, callback=_angles, metavar="MOTOR=DEG",
                     help="Initial angle of a motor (repeatable), e.g. gimbal2=30."),
        click.option("--duration", type=_range("duration_s"), help="Simulated time in s [2.5]."),
        click.option("--rate", type=_range("rate_hz"), help="Output samples per second [1000]."),
        click.option("--method", type=click.Choice(METHODS), help="scipy integrator [DOP853]."),
        click.option("--rtol", type=_range("rtol"), help=f"Relative tolerance [{rtol_default}]."),
        click.option("--atol", type=_range("atol"), help="Absolute tolerance [1e-12]."),
        click.option("--singularity-threshold", type=_range("singularity_threshold"),
                     help="Stop when sigma_min/sigma_max of M12 falls below this [0.01]."),
    ]
    for opt in reversed(opts):
        probe = opt(lambda: None)                     # the parameter's name, to honour ``without``
        if probe.__click_params__[0].name not in without:
            f = opt(f)
    return f


MOTION_LOG_KEYS = ("motion_columns", "motion_rotation", "motion_cutoff_hz", "motion_range_dps",
                   "motion_max_gap_s", "motion_strict")
SCENARIO_KEYS = MOTION_LOG_KEYS + ("scenario_file", "axis", "amplitude_deg", "frequency_hz", "motion_csv", "inertia",
                 "inertia_ratio", "wheel_rpm", "initial_deg", "duration", "rate", "method", "rtol", "atol",
                 "singularity_threshold")


def scenario_from_options(kw) -> Scenario:
    """Build a :class:`Scenario` from a scenario file (if any) and the options that override it."""
    base = load_scenario(kw["scenario_file"]) if kw.get("scenario_file") else Scenario()
    motion = base.motion
    if kw.get("motion_csv"):
        if any(kw.get(k) is not None for k in ("axis", "amplitude_deg", "frequency_hz")):
            raise click.UsageError("--motion-csv replaces the sine motion: drop --axis/--amplitude-deg/--frequency-hz")
        motion = SampledMotion.from_csv(kw["motion_csv"], columns=kw.get("motion_columns"),
                                        rotation=kw.get("motion_rotation"), cutoff_hz=kw.get("motion_cutoff_hz"),
                                        range_rad_s=None if kw.get("motion_range_dps") is None
                                        else np.radians(kw["motion_range_dps"]),
                                        max_gap_s=kw.get("motion_max_gap_s"), strict=bool(kw.get("motion_strict")))
        if kw.get("motion_cutoff_hz") is not None and motion.cutoff_hz < motion.requested_cutoff_hz:
            from ..report.console import message
            message(f"--motion-cutoff {motion.requested_cutoff_hz:g} Hz is above 0.3 x the log's sample rate "
                    f"({motion.grid_rate_hz:g} Hz): the log is smoothed at {motion.cutoff_hz:.3g} Hz",
                    label="warning", style="yellow")
    elif any(kw.get(k) for k in MOTION_LOG_KEYS):
        if isinstance(motion, SampledMotion):
            raise click.UsageError("the --motion-* log options need --motion-csv here (the scenario file's "
                                   "motion: section has the same keys)")
        raise click.UsageError("the --motion-* log options and --strict apply to --motion-csv")
    elif any(kw.get(k) is not None for k in ("axis", "amplitude_deg", "frequency_hz")):
        if not isinstance(motion, AxisSine):
            raise click.UsageError("--axis/--amplitude-deg/--frequency-hz apply to a single-sine motion")
        motion = AxisSine(axis=kw["axis"] or motion.axis,
                          amplitude_rad=np.radians(kw["amplitude_deg"]) if kw.get("amplitude_deg") is not None
                          else motion.amplitude_rad,
                          frequency_hz=kw["frequency_hz"] or motion.frequency_hz, phase_rad=motion.phase_rad)
    if kw.get("inertia") is not None and kw.get("inertia_ratio") is not None:
        raise click.UsageError("give --inertia or --inertia-ratio, not both")
    inertia_ratio = kw.get("inertia_ratio")
    if kw.get("inertia") is not None:
        base = dataclasses.replace(base, inertia_kg_m2=kw["inertia"], inertia_ratio=None)
    duration = kw.get("duration")
    name = None
    if kw.get("motion_csv"):
        name = Path(kw["motion_csv"]).stem
        if duration is None:
            duration = motion.duration
    elif motion is not base.motion or any(kw.get(k) is not None for k in ("inertia", "inertia_ratio", "wheel_rpm",
                                                                             "initial_deg")):
        name = base.name + " (modified)"
    said = motion.smoothing_warning() if isinstance(motion, SampledMotion) else None  # a log of the options or the file
    if said:
        from ..report.console import message
        message(said, label="warning", style="yellow")
    return base.with_(name=name, motion=motion, inertia_ratio=inertia_ratio, wheel_speed_rpm=kw.get("wheel_rpm"),
                      wheel_speed_set=True if kw.get("wheel_rpm") is not None else None,
                      initial_angles_rad=kw.get("initial_deg"), duration_s=duration, rate_hz=kw.get("rate"),
                      method=kw.get("method"), rtol=kw.get("rtol"), atol=kw.get("atol"),
                      singularity_threshold=kw.get("singularity_threshold"))


def pop_scenario_options(kw):
    return {k: kw.pop(k, None) for k in SCENARIO_KEYS}


def with_scenario(f):
    """Decorator: scenario options in, a ``scenario`` keyword out."""
    @scenario_options
    @functools.wraps(f)
    def wrapper(**kw):
        return f(scenario=scenario_from_options(pop_scenario_options(kw)), **kw)
    return wrapper


def require_positive_inertia(scenario, device, command, ratios=()):
    """``igen run`` and ``igen tune`` design loops whose rendering error is relative to eq. 7's
    torque (``rate_loop.error_matrices``: ``E (I_a Y)^-1``), which is zero for ``I_a = 0``: refuse a
    rendered inertia that is not positive definite (exit 2, naming the option) instead of a
    singular-matrix traceback. ``igen simulate`` renders it (the law needs no such design)."""
    own = "--inertia-ratio" if scenario.inertia_ratio is not None else "--inertia"
    for sc, hint in ((scenario, own), *((scenario.with_(inertia_ratio=k), "--check-ratio") for k in ratios)):
        Ia = np.asarray(sc.inertia(device), float)
        if not np.all(np.linalg.eigvalsh(0.5 * (Ia + Ia.T)) > 0):
            raise click.BadParameter(
                f"{command} needs a positive rendered inertia (got principal moments "
                f"{np.round(np.linalg.eigvalsh(0.5 * (Ia + Ia.T)), 9).tolist()} kg m^2): its loop design scores "
                "the rendering error relative to eq. 7's torque, which is zero there; igen simulate renders it",
                param_hint=hint)
