"""One ``igen run`` session: backends + controller + log + loop, then the summary (paper, IV-C).

:func:`run_session` is the numerics behind the command (no printing): it builds the bench from the
device's ``bench:`` section (or ``--bench``), runs :func:`~igen_cli.bench.loop.run_loop`, and turns the
log into a :class:`RunResult` with the rendered-torque error against the prescribed torque (eq. 7),
the model check (F/T against eq. 5), motor peaks, timing statistics and how the run ended.

Experiments of the paper (:data:`EXPERIMENTS`):

* ``fig7``: render 0.5, 1, 1.5 and 2.5 times the device's own inertia with the wheels at 0 rpm, one
  run each (Fig. 7 (a)-(d)), while the (simulated) user moves the device along the scenario motion.
* ``video``: the video's model check: the gimbals follow sinusoids (outer 50 deg at 1 Hz, inner
  35 deg at 0.7 Hz), the wheels spin at 750 rpm, the user moves the device; the F/T torque is
  compared with the model's (eq. 5). No rendering.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from ..config.units import rad_s_to_rpm, rpm_to_rad_s
from ..errors import IgenError
from ..model.jitcache import compiling
from ..serialize import write_csv, write_json
from ..sim.imperfections import dlpf_delay_s
from ..sim.motion import AxisSine
from .backends import bench_config, make_backends
from .controller import BenchController
from .ctrlstep import CompiledStep
from .log import BenchLog, read_log
from .trajectory import SineTrajectory
from .loop import TIMING_COLUMNS, RealClock, VirtualClock, Watchdog, run_loop
from .monitor import DivergenceMonitor
from .spinup import spinup_seconds
from ..sim.precheck import judge_forced
from ..sim.verdict import MEASURED_MOTION_CUTOFF_HZ as MEASURED_CUTOFF_HZ, RENDERING_ERROR_CODE, eq7_along, judge, tolerance_from

RENDERING_ERROR = "rendering-error"
"""Status of a run that completed but rendered outside its tolerance (the verdict); exit code
:data:`~igen_cli.sim.verdict.RENDERING_ERROR_CODE` (21)."""
TRUTH_COLUMNS = [(f"tau_true_{a}", "N m") for a in "xyz"] + [(f"w_true_{a}", "rad/s") for a in "xyz"]
"""Simulated bench only: the plant's true hand-on-frame torque and frame rate, appended to each row."""

FIG7_RATIOS = (0.5, 1.0, 1.5, 2.5)
FIG7_MOTION = AxisSine(axis=(0.0, 1.0, 0.0), amplitude_rad=float(np.radians(10.0)), frequency_hz=0.5)
"""Fig. 7's default hand motion when no motion option is given: about the Y axis (the axis Fig. 7
shows), 10 deg at 0.5 Hz. The eq. (9) default (60 deg about [2, 1, -2]) drives the prototype's
inner gimbal past its 60 deg range at 1.5 and 2.5 I_t without a washout, as the paper found
(section IV-C: "instabilities prevented large amplitude movements")."""
VIDEO_GIMBALS = ((np.radians(50.0), 1.0), (np.radians(35.0), 0.7))   # (amplitude, frequency) outer, inner
VIDEO_WHEEL_RPM = 750.0
EXPERIMENTS = {
    "fig7": "render 0.5, 1, 1.5, 2.5 x the device's inertia, wheels at 0 rpm (Fig. 7)",
    "video": "gimbals follow 50 deg @ 1 Hz and 35 deg @ 0.7 Hz, wheels at 750 rpm; F/T vs eq. 5",
}


VIDEO_FADE_IN_S = 0.5


video_trajectory = SineTrajectory(VIDEO_GIMBALS, VIDEO_FADE_IN_S)
"""Gimbal references ``(q, q_dot, q_ddot)`` of the video (outer gimbal first), faded in over
``VIDEO_FADE_IN_S`` by a smoothstep ``s(t)`` so the drives do not start with a velocity step:
``q = s A sin(w t)`` with its exact derivatives (one compiled kernel,
:func:`igen_cli.bench.trajectory.sine_trajectory`, that the compiled loop calls too)."""


@dataclass
class RunResult:
    device: object
    scenario: object
    experiment: str | None
    inertia_a: np.ndarray
    loop: object
    out_dir: Path
    config: dict
    summary: dict = field(default_factory=dict)
    clock: str = "virtual"

    @property
    def status(self):
        """The loop's fault kind, else the verdict's (``ok``, ``rendering-error``, or ``motors-short``
        for a forced run that held: :func:`~igen_cli.sim.precheck.judge_forced`)."""
        return self.summary.get("status", self.loop.status)

    @property
    def code(self):
        return self.summary.get("exit_code", self.loop.code)

    @property
    def message(self):
        return self.summary.get("message", self.loop.message)

    @property
    def success(self):
        return self.status == "ok"


COMPILED_STEP = True
"""The loop's controller tick: one compiled call (:class:`~igen_cli.bench.ctrlstep.CompiledStep`);
False runs :meth:`BenchController.update`, the reference it is tested against, instead."""


class _Looped:
    """The controller as the loop calls it: its tick as one compiled call
    (:class:`~igen_cli.bench.ctrlstep.CompiledStep`, the same tick as ``BenchController.update``),
    and on the simulated bench the plant's truth appended to each row (:data:`TRUTH_COLUMNS`): the
    verdict judges the torque the hand really felt, so a loop closed on the simulated F/T cannot
    flatter itself. ``ctrl`` is the :class:`BenchController` (whose state the compiled
    virtual-clock loop packs); everything else is the controller's. The row is a reused buffer
    (the loop's log and callbacks copy what they keep)."""

    def __init__(self, ctrl, sim=None, compiled=None):
        self.ctrl = ctrl
        self.plant = sim.plant if sim is not None else None
        truth = TRUTH_COLUMNS if sim is not None else []
        self.columns = ctrl.columns + [c for c, _ in truth]
        self.units = {**ctrl.units, **dict(truth)}
        self._w = len(ctrl.columns)
        compiled = COMPILED_STEP if compiled is None else compiled
        self._step = CompiledStep(ctrl, len(self.columns)) if compiled else None
        self._row = np.zeros(len(self.columns))

    def start(self, state):
        self.ctrl.start(state)

    def update(self, t, imu, state, ft):
        if self._step is None:
            cmd, row = self.ctrl.update(t, imu, state, ft)
            if self.plant is None:
                return cmd, row
            self._row[:self._w] = row
        else:
            cmd, _ = self._step.update(t, imu, state, ft)
            if self.plant is None:
                return cmd, self._step.buffer
            self._row = self._step.buffer
        w, row, plant = self._w, self._row, self.plant
        row[w:w + 3] = plant.tau_hand
        row[w + 3:w + 6] = plant.omega
        return cmd, row

    def __getattr__(self, name):
        return getattr(self.ctrl, name)


class _MonitorBlocks:
    """The divergence monitor's ``on_tick`` for the Python loop, a block at a time: each rendering
    tick's row is copied into a preallocated block, and :meth:`DivergenceMonitor.on_block` runs once
    the monitor's block (0.25 s) is complete, in that tick. The monitor checks only at its block
    ends and its sums do not depend on how the rows are grouped (see ``on_block``), so it fires at
    the same tick with the same message as row by row, and the loop pays ~1 us a tick instead of
    ~30 us (``benchmarks/trace_loop.py``: the callbacks' p50)."""

    def __init__(self, watch, width):
        self.watch = watch
        self.rows = np.empty((watch.block_n, width))
        self.m = 0

    def on_tick(self, k, t, row, timing):
        w = self.watch
        if row[w.i_phase] < 2:          # not rendering: on_block skips these rows
            return
        self.rows[self.m] = row
        self.m += 1
        if self.m >= w.block_n - w._k:  # the monitor's block is complete at this tick
            m, self.m = self.m, 0
            hit = w.on_block(k - m + 1, self.rows[:m])
            if hit is not None:
                raise hit[1]


def _chain(*callbacks):
    calls = [c for c in callbacks if c is not None]
    if not calls:
        return None
    if len(calls) == 1:
        return calls[0]

    def on_tick(k, t, row, timing):
        for c in calls:
            c(k, t, row, timing)
    return on_tick


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x)))) if np.size(x) else 0.0


def _lowpass(x, rate, cutoff_hz=5.0):
    """Zero-phase 4th-order Butterworth (offline, for the summary): the error at motion frequencies,
    without the sensors' and the estimator's noise."""
    from scipy.signal import butter, sosfiltfilt
    if x.shape[0] < 100:
        return None
    return sosfiltfilt(butter(4, cutoff_hz, fs=rate, output="sos"), x, axis=0)


def run_session(device, scenario, out_dir, *, bench=None, realtime=False, seed=0, faults=None,
                mode="render", trajectory=None, experiment=None, on_tick=None, config=None,
                plant=None, tolerance=None, monitor=True, loop=None, on_block=None, csv=True,
                precheck=None) -> RunResult:
    """Run the bench for ``calibration_s + spinup_s + scenario.duration_s`` and summarize it.

    ``plant``: another :class:`~igen_cli.device.Device` the simulated bench is built from (its
    tree, actuators, sensor settings and ``bench:`` imperfections) while the controller keeps
    ``device``: model error rehearsed (``igen run --plant``); see :func:`plant_config`.
    ``tolerance``: the verdict's (:func:`igen_cli.sim.verdict.tolerance_from`; default the device's
    ``bench.verdict:``). ``monitor``: stop a diverging rendering online (:mod:`.monitor`).

    ``loop``: ``"auto"`` (default; env ``IGEN_BENCH_LOOP``), ``"compiled"`` or ``"python"``: on the
    virtual clock with the simulated bench, ``auto`` runs the ticks in compiled blocks
    (:mod:`igen_cli.bench.fastloop`, the same tick as the Python loop); ``compiled`` refuses a
    session it cannot run that way; the summary's ``timing.loop`` says which ran. ``on_block(k0,
    rows)``: a check over blocks of logged rows (every column, timing included) returning None or
    ``(row index, BenchFault)``, e.g. an online monitor: called at the compiled loop's block ends,
    and tick by tick (one-row blocks) by the Python loop; the run stops after that row's tick.
    ``csv=False`` skips ``log.csv`` (the binary log has the same rows): for long runs in sweeps,
    where writing the CSV (``numpy.savetxt``, ~55 us a row) costs twice the compiled loop.
    ``precheck``: the run's pre-check (:func:`igen_cli.sim.precheck.precheck`), folded into the
    verdict (:func:`~igen_cli.sim.precheck.judge_forced`: a run its motors cannot do is never ``ok``)."""
    scenario.check()                 # a motion log is never extrapolated
    cfg = dict(config or bench_config(device, bench))
    wheel_rad_s = rpm_to_rad_s(scenario.wheel_speed_rpm)
    spin, note = spinup_seconds(device, wheel_rad_s, cfg.get("spinup_s"))
    cfg["spinup_s"], cfg["spinup_note"] = spin, cfg.get("spinup_note") or note    # a resolved config keeps its note
    tree = device.tree
    out_dir = Path(out_dir)
    clock = RealClock() if (realtime or cfg["hardware"]) else VirtualClock()
    rate = cfg["loop_rate_hz"]
    period = 1.0 / rate
    t_render = cfg["calibration_s"] + cfg["spinup_s"]
    ticks = int(round((t_render + scenario.duration_s) * rate))
    q0, _ = scenario.initial_state(tree)
    needs_sim = any(cfg[p]["backend"] == "sim" for p in ("imu", "motors", "ft"))
    if faults and not needs_sim:
        raise IgenError("fault injection needs the simulated bench (--bench sim)")
    last_tick = (ticks - 1) * period
    late = {k: t for k, t in (faults or {}).items() if t > last_tick}
    if late:
        raise IgenError(f"injected fault(s) {late} would never fire: the last tick is at {last_tick:g} s "
                        f"(calibration {cfg['calibration_s']:g} s + spin-up {cfg['spinup_s']:g} s + "
                        f"{scenario.duration_s:g} s)")
    # the bench's kernels load from numba's cache in the warm-ups below (the sim bench's, the
    # controller's, the compiled tick's and loop's); on a cold cache they compile, and the CLI says so
    with compiling(_bench_kernels(), "bench"):
        sim = None
        if needs_sim:
            from .simbench import SimBench
            sim_dev, sim_cfg = (device, cfg) if plant is None else (plant, plant_config(device, cfg, plant))
            sim = SimBench(sim_dev, scenario.motion, clock, sim_cfg, q0=q0, motion_start_s=t_render, seed=seed,
                           faults=faults)
        imu, motors, ft = make_backends(device, bench, sim_bench=sim, config=cfg)
        inertia_a = scenario.inertia(device)
        ctrl = BenchController(device, inertia_a, cfg, wheel_speed_rad_s=wheel_rad_s, mode=mode,
                               trajectory=trajectory, singularity_threshold=scenario.singularity_threshold,
                               motion=scenario.motion, duration_s=scenario.duration_s)
        looped = _Looped(ctrl, sim)
    columns = looped.columns + [c for c, _ in TIMING_COLUMNS]
    units = {**looped.units, **dict(TIMING_COLUMNS)}
    log = BenchLog(out_dir / "log", columns, units, chunk_samples=max(1, int(rate / 10)),
                   meta={"device": device.name, "loop_rate_hz": rate})
    watchdog = Watchdog(cfg["imu"]["timeout_ms"] * 1e-3, int(cfg["imu"]["max_sequence_gap"]),
                        cfg["ft"]["timeout_ms"] * 1e-3 if ft is not None else None,
                        sample_rate_hz=cfg["imu"]["sample_rate_hz"])
    watch = None
    if monitor:
        watch = DivergenceMonitor(columns, rate, ctrl.gimbals, [k for k in range(ctrl.n) if ctrl.wheel[k]],
                                  ctrl.wheel_target, ctrl.max_speed, tree.motors,
                                  "tau_true_" if sim is not None else "tau_ft_" if ft is not None else None,
                                  reference="tau_des_" if mode == "render" else "tau_model_")
    # the monitor first in every Python tick; the compiled blocks run it at their ends (on_block)
    with compiling(_bench_kernels(), "bench"):
        fast, loop_note = _fast_bench(loop, clock, sim, imu, motors, ft, looped, watchdog, on_block,
                                      watch.on_block if watch else None, on_tick)
    watch_tick = None
    if watch is not None:       # the Python loop feeds it a block at a time: the same sums, the same tick
        watch_tick = watch.on_tick if fast is not None else _MonitorBlocks(watch, len(looped.columns)).on_tick
    on_tick = _chain(watch_tick, on_tick)
    if on_block is not None and fast is None:
        from .fastloop import block_check_as_tick
        on_tick = block_check_as_tick(on_block, on_tick)
    res = run_loop(imu, motors, ft, looped, clock, period, ticks, log, watchdog=watchdog,
                   max_overruns_in_a_row=int(cfg["max_overruns_in_a_row"]), on_tick=on_tick, fast=fast)
    result = RunResult(device, scenario, experiment, inertia_a, res, out_dir, cfg,
                       clock="real" if clock.realtime else "virtual")
    result.summary = summarize(result, ctrl, sim, tolerance=tolerance or tolerance_from(cfg["verdict"]))
    result.summary["timing"]["loop"] = "compiled" if fast is not None else "python"
    result.summary["timing"]["loop_note"] = loop_note
    if watch is not None and watch.fired:
        result.summary["divergence"] = watch.fired
    judge_forced(result.summary, precheck)
    if csv:
        cols, data = read_log(out_dir / "log")
        write_csv(out_dir / "log.csv", cols, data)
    write_json(out_dir / "summary.json", result.summary)
    return result


def _bench_kernels():
    """The compiled kernels a bench run loads (or compiles) in its warm-ups: the compile notice's
    "bench" group (:mod:`igen_cli.model.jitcache`)."""
    from ..control.model_observer import observer_step
    from ..control.torque_loop import torque_loop_step
    from .controller import _feedback
    from .ctrlstep import controller_step
    from .fastloop import _run_block
    from .simbench import _sync_steps
    return (_sync_steps, _feedback, torque_loop_step, observer_step, controller_step, _run_block)


LOOPS = ("auto", "compiled", "python")


def _fast_bench(loop, clock, sim, imu, motors, ft, ctrl, watchdog, on_block=None, monitor=None, replay=None):
    """``(FastBench or None, note)``: the compiled loop when ``loop`` allows it and the session
    can run on it (:func:`~igen_cli.bench.fastloop.fast_loop_unsupported`), else why not."""
    import os
    from .fastloop import LOOP_ENV, FastBench, fast_loop_unsupported
    choice = (loop or os.environ.get(LOOP_ENV) or "auto").strip().lower()
    if choice not in LOOPS:
        raise IgenError(f"bench loop {choice!r} (option --loop or {LOOP_ENV}): expected one of {', '.join(LOOPS)}")
    if choice == "python":
        return None, "python loop requested"
    why = fast_loop_unsupported(clock, sim, motors, imu, ft, ctrl)
    if why is not None:
        if choice == "compiled":
            raise IgenError(f"the compiled bench loop cannot run this session: {why} (use --loop auto or python)")
        return None, f"python loop: {why}"
    kw = {} if monitor is None else {"monitor": monitor, "replay": replay}
    return (FastBench(sim, imu, motors, ft, ctrl, watchdog, on_block=on_block, **kw),
            "compiled blocks of ticks (virtual clock, sim bench)")


def plant_config(device, cfg, plant) -> dict:
    """The simulated bench's configuration for a plant that is not the model: ``plant``'s own
    ``bench:`` section (its sensors, delay, friction, misalignment, F/T offset and scale) at the
    controller's loop rate. The plant must have the controller's motors, in the same order."""
    if plant is None:
        return cfg
    if tuple(plant.tree.motors) != tuple(device.tree.motors):
        raise IgenError(f"--plant {plant.path}: its motors {list(plant.tree.motors)} are not the device's "
                        f"{list(device.tree.motors)} (same names, same order)")
    if cfg["hardware"]:
        raise IgenError("--plant needs the simulated bench (--bench sim)")
    pcfg = bench_config(plant, "sim")
    pcfg["loop_rate_hz"] = cfg["loop_rate_hz"]
    return pcfg


def summarize(result, ctrl, sim=None, tolerance=None) -> dict:
    """Summary of a run from its log: errors against the prescribed torque and the model, the
    rendering verdict (:func:`verdict`), peaks, timing."""
    cols, data = read_log(result.out_dir / "log")
    d = {c: data[:, k] for k, c in enumerate(cols)}
    dev, loop, cfg = result.device, result.loop, result.config
    run = d["phase"] == 2 if data.size else np.zeros(0, bool)
    xyz = "xyz"
    ft = np.column_stack([d[f"tau_ft_{a}"][run] for a in xyz]) if run.any() else np.zeros((0, 3))
    des = np.column_stack([d[f"tau_des_{a}"][run] for a in xyz]) if run.any() else np.zeros((0, 3))
    mod = np.column_stack([d[f"tau_model_{a}"][run] for a in xyz]) if run.any() else np.zeros((0, 3))
    corr = np.column_stack([d[f"tau_loop_{a}"][run] for a in xyz]) if run.any() else np.zeros((0, 3))
    rendering = None
    if ctrl.mode == "render" and run.any():
        rendering = {"rms_error_Nm": _rms(ft - des), "rms_prescribed_Nm": _rms(des),
                     "relative_rms_error": _rms(ft - des) / max(_rms(des), 1e-12),
                     "per_axis_rms_error_Nm": [_rms(ft[:, k] - des[:, k]) for k in range(3)],
                     "max_prescribed_Nm": float(np.abs(des).max())}
        lp_ft, lp_des = _lowpass(ft, cfg["loop_rate_hz"]), _lowpass(des, cfg["loop_rate_hz"])
        if lp_ft is not None:
            rendering["relative_rms_error_5hz"] = _rms(lp_ft - lp_des) / max(_rms(lp_des), 1e-12)
    model = None
    if run.any():
        model = {"rms_error_Nm": _rms(ft - mod), "rms_measured_Nm": _rms(ft),
                 "relative_rms_error": _rms(ft - mod) / max(_rms(ft), 1e-12)}
        lp_ft, lp_mod = _lowpass(ft, cfg["loop_rate_hz"]), _lowpass(mod, cfg["loop_rate_hz"])
        if lp_ft is not None:
            model["relative_rms_error_5hz"] = _rms(lp_ft - lp_mod) / max(_rms(lp_ft), 1e-12)
    judged = verdict(d, run, ctrl, cfg, result.inertia_a, tolerance, ft_present=ft_present(cfg))
    limits = limit_use(d, run, ctrl, loop.ticks, cfg["imu"]["gyro_range_deg_s"])
    status, message, code = loop.status, loop.message, loop.code
    if judged is not None:
        judged["limits"] = limits
        # a run a fault stopped rendered only part of its motion: within tolerance up to there is
        # not a verdict of the run (``ok`` needs both)
        judged["complete"] = status == "ok"
        judged["within_tolerance"] = judged["ok"]
        judged["ok"] = judged["ok"] and judged["complete"]
        if ctrl.mode == "render":
            rendering = {**(rendering or {}), **judged}
        else:
            model = {**(model or {}), **judged}
        if status == "ok" and not judged["ok"]:
            status, code = RENDERING_ERROR, RENDERING_ERROR_CODE
            what = "rendered torque" if ctrl.mode == "render" else "model check (F/T vs eq. 5)"
            message = (f"{what} outside its tolerance, judged on {' and '.join(judged['judged_on'])}: "
                       + "; ".join(f"{j}: {', '.join(v['failed'])}" for j, v in judged["judges"].items()
                                   if v["failed"]))
    clip = limits["gyro_clipped"]
    if clip["samples"]:             # within tolerance all the same: said, so an ok is not read as a clean one
        message = ((message + "; ") if message else "") + (
            f"the gyro read its full scale on {clip['samples']} samples ({clip['fraction']:.2%}, axes "
            f"{', '.join(clip['axes'])}, first at t = {clip['first_t_s']:.3f} s)")
    motors = {}
    for k, m in enumerate(dev.tree.motors):
        i = k + 1
        motors[m] = {"max_angle_deg": float(np.degrees(np.abs(d[f"q{i}"]).max(initial=0.0))) if m not in dev.tree.wheels else None,
                     "max_speed_rpm": float(rad_s_to_rpm(np.abs(d[f"dq{i}"]).max(initial=0.0))),
                     "max_current_A": float(np.abs(d[f"i{i}"]).max(initial=0.0)),
                     "max_torque_Nm": float(np.abs(d[f"tau_cmd{i}"]).max(initial=0.0)),
                     "rms_tracking_error_deg": float(np.degrees(_rms(d[f"q_ref{i}"][run] - d[f"q{i}"][run]))),
                     "gains": ctrl.gains[m], "gains_from": ctrl.gain_source[m]}
    out = {
        "igen_version": __version__,
        "device": {"name": dev.name, "concept": dev.concept, "path": dev.path, "motors": list(dev.tree.motors)},
        "experiment": result.experiment,
        "scenario": result.scenario.describe(dev),
        "inertia_a_kg_m2": result.inertia_a,
        "bench": {"imu": cfg["imu"]["backend"], "motors": cfg["motors"]["backend"], "ft": cfg["ft"]["backend"],
                  "clock": result.clock,
                  "loop_rate_hz": cfg["loop_rate_hz"], "calibration_s": cfg["calibration_s"],
                  "spinup_s": cfg["spinup_s"], "spinup": cfg.get("spinup_note"), "sensing_delay_ms": cfg["sensing_delay_ms"],
                  "nutation": ctrl.nutation.note(),
                  "orbit_hold": ctrl.orbit_hold_summary(),
                  "torque_loop": ({"on": False, "chosen_by": ctrl.torque_loop_note} if ctrl.torque_loop is None else
                                  {"on": True, "chosen_by": ctrl.torque_loop_note, **ctrl.torque_loop.describe(),
                                   "correction_rms_Nm": _rms(corr), "correction_max_Nm": float(np.abs(corr).max(initial=0)),
                                   "correction_rms_of_prescribed": _rms(corr) / max(_rms(des), 1e-12),
                                   "final_correction_Nm": ctrl.torque_correction.tolist(), "ft_tare_Nm": ctrl.ft_tare.tolist()})},
        "estimator": {"kind": "model" if ctrl.model_observer_on else "rate-filter", "chosen_by": ctrl.estimator_note,
                      "model_observer": ctrl.observer_design.describe() if ctrl.observer_design else None,
                      "filter": "2nd-order state-variable filter (Butterworth, zeta 0.707) with derivative",
                      "cutoff_hz": ctrl.filter.cutoff_hz,
                      "cutoff": ctrl.rate_filter_choice, "delay_ms": ctrl.filter.delay_s * 1e3,
                      "omega_lead_ms": ctrl.omega_lead_s * 1e3, "lead": ctrl.lead_design,
                      "gyro_bias_rad_s": ctrl.bias,
                      "encoder_observer": {**ctrl.cfg["encoder_observer"], "observed": [
                          m for m, on in zip(dev.tree.motors, ctrl.observer[3]) if on], "cutoff": ctrl.observer_choice}},
        "washout": ctrl.washout_note,
        "steering": ctrl.steering.describe() if ctrl.steering is not None else None,
        "status": status, "message": message, "exit_code": code, "loop_status": loop.status,
        "fault_t_s": loop.fault_t, "safe_state_s": loop.safe_state_s,
        "samples": int(data.shape[0]), "ticks": loop.ticks, "t_end_s": float(d["t"][-1]) if data.size else 0.0,
        "rendering": rendering, "model_check": model, "motors": motors,
        "torque_saturated_ticks": ctrl.saturated_ticks, "limits": limits,
        "timing": {**loop.timing, "scheduler": loop.scheduler, "wall_s": loop.wall_s, "bench_s": loop.bench_s,
                   "speed_x_realtime": loop.bench_s / loop.wall_s if loop.wall_s > 0 else None},
        "units": ctrl.units, "log": str(result.out_dir / "log"), "csv": str(result.out_dir / "log.csv"),
    }
    if sim is not None:
        out["sim"] = {"seed_bias_deg_s": np.asarray(sim.gyro_bias), "safe_at_s": sim.safe_at,
                      "faults_injected": sim.faults,
                      "plant": sim.device.path if sim.device is not dev else None}
    return out


def ft_present(cfg):
    return cfg["ft"]["backend"] != "none"


def verdict(d, run, ctrl, cfg, inertia_a, tolerance, ft_present=True):
    """The rendering verdict of a logged run (:func:`igen_cli.sim.verdict.judge`), or None when
    there is nothing to judge (no rendering phase, or no torque measured).

    Render mode: the torque the hand feels against eq. (7) along the motion the frame made.
    On the simulated bench two judges, both must pass: ``true_torque`` (the plant's hand-on-frame
    torque against eq. 7 at the plant's true rate, differentiated exactly) and ``ft`` (the
    simulated F/T against eq. 7 at the *measured* motion: bias-corrected gyro, zero-phase
    low-passed at 30 Hz and shifted by the sensing delay plus the DLPF's group delay). On hardware
    ``ft`` alone. Trajectory mode (the video's model check): the same judges against the model's
    torque (eq. 5, ``tau_model``) instead of eq. 7, since nothing is rendered."""
    if not run.any():
        return None
    t = d["t"][run]
    xyz = "xyz"
    col = lambda name: np.column_stack([d[f"{name}{a}"][run] for a in xyz])  # noqa: E731
    judges = {}
    render = ctrl.mode == "render"
    if "tau_true_x" in d:
        ref = (eq7_along(inertia_a, t, col("w_true_"), cutoff_hz=MEASURED_CUTOFF_HZ) if render
               else col("tau_model_"))
        judges["true_torque"] = judge(t, col("tau_true_"), ref, tolerance)
    if ft_present:
        if render:
            delay = cfg["sensing_delay_ms"] * 1e-3 + dlpf_delay_s(cfg["imu"]["dlpf_hz"])
            gyro = col("gyro_") - np.asarray(ctrl.bias)
            ref = eq7_along(inertia_a, t, gyro, cutoff_hz=MEASURED_CUTOFF_HZ, delay_s=delay)
        else:
            ref = col("tau_model_")
        judges["ft"] = judge(t, col("tau_ft_"), ref, tolerance)
    if not judges:
        return None
    first = next(iter(judges.values()))
    return {"ok": all(j["ok"] for j in judges.values()), "judged_on": list(judges),
            "reference": "eq. 7 along the frame's motion" if render else "eq. 5 (the model's torque)",
            "in_band_error": max(j.get("in_band_error", np.inf) for j in judges.values()),
            "full_band_error": max(j.get("full_band_error", np.inf) for j in judges.values()),
            "vibration_rms_Nm": max(j.get("vibration_rms_Nm", 0.0) for j in judges.values()),
            "tolerance": first["tolerance"], "judges": judges}


def limit_use(d, run, ctrl, ticks, gyro_range_deg_s):
    """How close the run came to its limits: saturated ticks, gimbal travel over range, wheel speed
    over limit (peaks over the whole run), the closest singularity (min sigma ratio of M12), and the
    gyro's readings at its full scale (:func:`gyro_clipped`)."""
    out = {"saturated_ticks_fraction": ctrl.saturated_ticks / max(1, ticks), "gimbal_travel_over_range": {},
           "wheel_speed_over_limit": {}, "min_singularity_measure": None,
           "gyro_clipped": gyro_clipped(d, run, gyro_range_deg_s)}
    if not d["t"].size:
        return out
    for k, m in enumerate(ctrl.tree.motors):
        q, dq = d[f"q{k + 1}"], d[f"dq{k + 1}"]
        if ctrl.wheel[k]:
            out["wheel_speed_over_limit"][m] = float(np.abs(dq).max() / ctrl.max_speed[k])
        elif np.isfinite(ctrl.range[k]):
            out["gimbal_travel_over_range"][m] = float(np.abs(q - q[0]).max() / ctrl.range[k])
    meas = d["measure"][run] if run.any() else np.zeros(0)
    meas = meas[np.isfinite(meas)]
    out["min_singularity_measure"] = float(meas.min()) if meas.size else None
    return out


def gyro_clipped(d, run, range_deg_s):
    """The logged gyro readings at the rails of its int16 counts while rendering:
    ``{"samples", "fraction", "first_t_s", "axes"}``. A clipped reading is a wrong Omega fed to the
    estimator where the frame turns fastest (the pre-check, :func:`igen_cli.sim.precheck.
    gyro_range_check`, says so before the run when the motion predicts it); read off the log, so the
    real IMU's readings are counted the same way."""
    from ..control.sensors import gyro_lsb
    lsb = gyro_lsb(range_deg_s)
    rail = np.radians((32767 - 0.5) / lsb)          # 32767 counts up, -32768 down: both past this
    g = np.column_stack([d[f"gyro_{a}"][run] for a in "xyz"]) if run.any() else np.zeros((0, 3))
    at = np.abs(g) >= rail
    rows = at.any(axis=1)
    t = d["t"][run]
    return {"samples": int(rows.sum()), "fraction": float(rows.mean()) if rows.size else 0.0,
            "first_t_s": float(t[rows][0]) if rows.any() else None,
            "axes": ["xyz"[k] for k in range(3) if at[:, k].any()]}
