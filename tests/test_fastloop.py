"""The compiled virtual-clock bench (igen_cli/bench/fastloop.py) against the Python loop, tick for tick.

Both loops run on the same seed and every logged column but the wall-clock ``compute_us`` must be
equal bit for bit (NaN equal to NaN): for each built-in device, render mode and the video's
trajectory mode, with and without a washout in ``tuning:``; a limit the loop runs into by itself,
the watchdog, and every injected fault kind fire at the same tick with the same message.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from _devices import untuned_text
from igen_cli.bench import interfaces as itf
from igen_cli.bench.backends import bench_config
from igen_cli.bench.log import read_log
from igen_cli.bench.session import VIDEO_WHEEL_RPM, run_session, video_trajectory
from igen_cli.commands.main import cli
from igen_cli.device import load_device
from igen_cli.errors import IgenError
from igen_cli.sim.scenario import Scenario

SHORT = Scenario().with_(duration_s=0.6)          # eq. 9 motion, 500 rpm: 1.6 s of bench in all
WASHOUT = ("tuning:\n  motors:\n    flywheel1:\n      washout: {order: 2, cutoff_hz: 2, home_deg: 0, "
           "nominal_speed_rpm: 300}\n    gimbal1:\n      washout: {order: 2, cutoff_hz: 1, home_deg: 5}\n"
           "    gimbal2:\n      washout: {order: 1, cutoff_hz: 1}\n")


def _both(tmp_path, device, scenario, **kw):
    """Run the Python and the compiled loop; returns their results and logs (the binary logs, which
    ``log.csv`` is written from after the loop: no CSV is written, test_run_loop checks it)."""
    out = {}
    for loop in ("python", "compiled"):
        r = run_session(device, scenario, tmp_path / loop, loop=loop, csv=False, **kw)
        cols, data = read_log(tmp_path / loop / "log")
        out[loop] = (r, cols, data)
    return out


def _assert_close(a, b, where):
    """Equal structures, numbers to 1e-12 (a filter or an FFT over equal arrays may round differently
    with the arrays' memory alignment)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            _assert_close(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple, np.ndarray)) and np.asarray(a).dtype.kind in "fiub":
        np.testing.assert_allclose(np.asarray(b, float), np.asarray(a, float), rtol=1e-12, atol=1e-15, err_msg=where)
    elif isinstance(a, float) and isinstance(b, float):
        assert b == pytest.approx(a, rel=1e-12, abs=1e-15), where
    else:
        assert a == b, where


def _assert_same(out):
    (rp, cols, dp), (rc, _, dc) = out["python"], out["compiled"]
    assert rp.summary["timing"]["loop"] == "python" and rc.summary["timing"]["loop"] == "compiled"
    keep = [k for k, c in enumerate(cols) if c != "compute_us"]
    assert dp.shape == dc.shape and dp.shape[0] > 0
    for k in keep:      # column by column, to name the first that differs
        np.testing.assert_array_equal(dc[:, k], dp[:, k], err_msg=f"column {cols[k]}")
    a, b = rp.loop, rc.loop
    assert (a.status, a.message, a.code, a.ticks, a.fault_t) == (b.status, b.message, b.code, b.ticks, b.fault_t)
    sp, sc = rp.summary, rc.summary
    for key in ("torque_saturated_ticks", "samples", "t_end_s", "status"):
        assert sp[key] == sc[key], key
    for key in ("rendering", "model_check"):    # figures computed from equal logs: equal to rounding
        _assert_close(sp[key], sc[key], key)
    assert sp["sim"]["safe_at_s"] == sc["sim"]["safe_at_s"]
    np.testing.assert_array_equal(sp["estimator"]["gyro_bias_rad_s"], sc["estimator"]["gyro_bias_rad_s"])


@pytest.mark.parametrize("name", ["dgg", "prototype", "flywheels"])
def test_render_mode_agrees_tick_for_tick(tmp_path, name):
    out = _both(tmp_path, load_device(name), SHORT, seed=2)
    _assert_same(out)
    assert out["compiled"][0].success


@pytest.mark.parametrize("name", ["dgg", "prototype", "flywheels"])
def test_video_trajectory_mode_agrees_tick_for_tick(tmp_path, name):
    sc = SHORT.with_(wheel_speed_rpm=VIDEO_WHEEL_RPM)
    _assert_same(_both(tmp_path, load_device(name), sc, mode="trajectory", trajectory=video_trajectory))


def _with_washout(tmp_path):
    p = tmp_path / "washed.yaml"
    p.write_text(untuned_text("prototype") + "\n" + WASHOUT)
    return load_device(str(p))


def test_washout_agrees_tick_for_tick(tmp_path):
    dev = _with_washout(tmp_path)
    out = _both(tmp_path, dev, SHORT.with_(inertia_ratio=1.5), seed=1)
    _assert_same(out)
    assert "washout from the tuning section" in out["compiled"][0].summary["washout"]


def test_the_nutation_damper_agrees_tick_for_tick(tmp_path):
    """The damper's high-pass state advances with the references in both loops (DGG, 1000 rpm: on)."""
    out = _both(tmp_path, load_device("dgg"), SHORT.with_(wheel_speed_rpm=1000.0, inertia_ratio=0.5), seed=3)
    _assert_same(out)
    for loop in ("python", "compiled"):
        assert out[loop][0].summary["bench"]["nutation"]["damping"] == "on"


@pytest.mark.parametrize("name, rpm", [("dgg", 0.0), ("prototype", 0.0), ("flywheels", 500.0)])
def test_the_model_observer_agrees_tick_for_tick(tmp_path, name, rpm):
    """The model observer's state (estimate, beta, the gyro's delay line) advances alike in both
    loops, on a plant that is not the model (the frame's inertia 10 % off): the observer's beta
    has something to absorb."""
    dev = load_device(name)
    cfg = bench_config(dev, "sim")
    cfg["estimator"] = {"kind": "model", "bandwidth_hz": 10.0, "low_pass_hz": 100.0}
    text = Path(dev.path).read_text()
    heavy = tmp_path / "heavy.yaml"
    heavy.write_text(text.replace("mass_kg: 0.498", "mass_kg: 0.55") if name == "prototype" else
                     text.replace("inertia_kg_m2: [1.882e-3, 1.882e-3, 1.882e-3]", "inertia_kg_m2: [2.07e-3, 2.07e-3, 2.07e-3]"))
    out = _both(tmp_path, dev, SHORT.with_(wheel_speed_rpm=rpm, inertia_ratio=0.5), seed=8, config=cfg,
                plant=load_device(str(heavy)))
    _assert_same(out)
    for loop in ("python", "compiled"):
        assert out[loop][0].summary["estimator"]["kind"] == "model"


def test_the_orbit_hold_agrees_tick_for_tick(tmp_path):
    """The orbit hold's attitude, its slow mean (captured within the run: short constants), the
    error against the attitude's configuration and the deficit-keeping shifts advance alike in both
    loops (prototype at rest, where auto turns it on; igen_cli.control.orbit_hold)."""
    dev = load_device("prototype")
    cfg = bench_config(dev, "sim")
    cfg["orbit_hold"] = {"mode": "on", "time_constant_s": 2.0, "attitude_mean_s": 0.02, "evaluate_every_s": 0.01,
                         "shift_every_s": 0.003, "geodesic_steps": 3}
    out = _both(tmp_path, dev, SHORT.with_(wheel_speed_rpm=0.0, inertia_ratio=0.5), seed=4, config=cfg)
    _assert_same(out)
    for loop in ("python", "compiled"):
        hold = out[loop][0].summary["bench"]["orbit_hold"]
        assert hold["on"] and hold["evaluate_every_ticks"] == 10 and hold["shift_every_ticks"] == 3
        assert abs(hold["gimbals"]["gimbal2"]["last_correction_deg_s"]) > 0.0
    assert out["python"][0].summary["bench"]["orbit_hold"] == out["compiled"][0].summary["bench"]["orbit_hold"]


def test_the_torque_loop_agrees_tick_for_tick(tmp_path):
    """The F/T torque loop's tare, delay line and integrator advance alike in both loops, on a plant
    that is not the model (a frame 20 % heavier: the loop has something to correct)."""
    dev = load_device("dgg")
    cfg = bench_config(dev, "sim")
    cfg["torque_loop"] = {**cfg["torque_loop"], "crossover_hz": 3.0}
    heavy = tmp_path / "heavy.yaml"
    heavy.write_text(Path(dev.path).read_text().replace("inertia_kg_m2: [1.882e-3, 1.882e-3, 1.882e-3]",
                                                  "inertia_kg_m2: [2.26e-3, 2.26e-3, 2.26e-3]"))
    out = _both(tmp_path, dev, SHORT.with_(inertia_ratio=1.5), seed=4, config=cfg, plant=load_device(str(heavy)))
    _assert_same(out)
    for loop in ("python", "compiled"):
        s = out[loop][0].summary["bench"]["torque_loop"]
        assert s["on"] and s["correction_rms_Nm"] > 0
    assert out["python"][0].summary["bench"]["torque_loop"]["final_correction_Nm"] == \
        out["compiled"][0].summary["bench"]["torque_loop"]["final_correction_Nm"]


def test_a_limit_the_loop_runs_into_fires_at_the_same_tick(tmp_path):
    # the prototype with gimbal 2's range cut to 3 deg: the rendering law drives it there
    p = tmp_path / "narrow.yaml"
    p.write_text(open(load_device("prototype").path).read().replace("range_deg: 60", "range_deg: 3"))
    out = _both(tmp_path, load_device(str(p)), SHORT.with_(duration_s=3.0))
    _assert_same(out)
    r = out["compiled"][0]
    assert r.loop.status == "limit-hit" and "gimbal2" in r.loop.message and r.loop.fault_t > 1.0


@pytest.mark.parametrize("angle_deg", [89.9, 90.0])
def test_the_singularity_stop_fires_at_the_same_tick(tmp_path, angle_deg):
    # the DGG started at its gimbal lock (inner gimbal at 90 deg): the law's measure is below threshold
    sc = SHORT.with_(initial_angles_rad={"gimbal2": np.radians(angle_deg)})
    out = _both(tmp_path, load_device("dgg"), sc)
    _assert_same(out)
    r = out["compiled"][0]
    assert r.loop.status == "limit-hit" and "singularity" in r.loop.message


def test_the_watchdog_fires_at_the_same_tick(tmp_path):
    dev = load_device("prototype")
    cfg = bench_config(dev, "sim")
    cfg["imu"]["sample_rate_hz"] = 250.0      # a sample every 4 ticks, a 2.5 ms staleness limit
    cfg["imu"]["timeout_ms"] = 2.5
    out = _both(tmp_path, dev, SHORT, config=cfg)
    _assert_same(out)
    assert out["compiled"][0].loop.status == "imu-timeout"


FAULT_KINDS = [f.kind for f in itf.FAULTS]


@pytest.mark.parametrize("kind", FAULT_KINDS)
@pytest.mark.parametrize("t_fault", [0.2503, 1.2])     # calibration; rendering, after a compiled block
def test_injected_faults_fire_at_the_same_tick(tmp_path, kind, t_fault):
    out = _both(tmp_path, load_device("prototype"), SHORT, faults={kind: t_fault})
    _assert_same(out)
    r = out["compiled"][0]
    assert r.loop.status == kind
    assert t_fault - 1e-3 <= r.loop.fault_t < t_fault + 0.1


def _speed_guard(limit_rad_s=0.05):
    """A stand-in for the divergence monitor: stop when gimbal 1's reference speed exceeds a
    limit. ``on_tick`` form (per tick, raises) and ``on_block`` form (over a block, returns the row)."""
    def over(rows, cols):
        return np.abs(rows[:, cols.index("dq_ref1")]) > limit_rad_s

    def fault(t):
        return itf.LimitHit(f"guard: gimbal 1 reference speed over {limit_rad_s} rad/s at t = {t:.3f} s")
    return over, fault


def test_a_per_tick_callback_fault_stops_at_the_same_tick(tmp_path):
    dev = load_device("prototype")
    cols = run_session(dev, SHORT.with_(duration_s=0.01), tmp_path / "c", loop="python").summary["units"]
    cols = list(cols)
    over, fault = _speed_guard()

    def on_tick(k, t, row, timing):
        if over(row[None], cols)[0]:
            raise fault(t)
    out = _both(tmp_path, dev, SHORT, on_tick=on_tick)
    _assert_same(out)
    r = out["compiled"][0]
    assert r.loop.status == "limit-hit" and "guard" in r.loop.message and 1.0 < r.loop.fault_t < 1.6


def test_a_block_check_stops_at_the_exact_tick(tmp_path):
    dev = load_device("prototype")
    cols = list(run_session(dev, SHORT.with_(duration_s=0.01), tmp_path / "c", loop="python").summary["units"])
    over, fault = _speed_guard()
    calls = {"python": 0, "compiled": 0}

    def checker(loop):
        def on_block(k0, rows):
            calls[loop] += 1
            hit = np.flatnonzero(over(rows, cols))
            return None if hit.size == 0 else (int(hit[0]), fault(rows[hit[0], 0]))
        return on_block
    out = {}
    for loop in ("python", "compiled"):
        r = run_session(dev, SHORT, tmp_path / loop, loop=loop, on_block=checker(loop), csv=False)
        out[loop] = (r, *read_log(tmp_path / loop / "log"))
    _assert_same(out)
    assert calls["compiled"] <= 2 < calls["python"]          # block ends vs every tick
    assert out["compiled"][0].loop.status == "limit-hit"


def test_the_compiled_loop_ran_in_blocks(tmp_path):
    dev = load_device("dgg")
    r = run_session(dev, SHORT, tmp_path, loop="compiled")
    assert r.summary["timing"]["loop"] == "compiled"
    cols, data = read_log(tmp_path / "log")
    assert data.shape[0] == r.loop.ticks == 1600
    assert np.all(data[:, cols.index("jitter_us")] == 0)


def test_the_blocks_controller_tick_is_the_one_compiled_definition():
    """One copy of the controller's tick in compiled code: the block calls
    ``ctrlstep.controller_step`` (the real-time loop's) and none of the tick's own kernels (the
    estimator, the reference steps, the PIDs and limits, eq. 5's model torque)."""
    import inspect

    from igen_cli.bench import ctrlstep, fastloop
    src = inspect.getsource(fastloop._run_block.py_func)
    assert src.count("controller_step(") == 1
    assert fastloop.controller_step is ctrlstep.controller_step
    for kernel in ("svf_step", "spinup_reference", "trajectory_reference", "advance_reference", "_feedback",
                   "pid_step", "_packed_inverse_rows", "_inverse_dynamics"):
        assert kernel not in src, kernel


def test_no_csv_on_request(tmp_path):
    r = run_session(load_device("dgg"), SHORT.with_(duration_s=0.05), tmp_path, csv=False)
    assert r.loop.success and (tmp_path / "log" / "samples.f64").exists() and not (tmp_path / "log.csv").exists()


def test_loop_choice_from_the_environment_and_refusals(tmp_path, monkeypatch):
    dev = load_device("dgg")
    monkeypatch.setenv("IGEN_BENCH_LOOP", "python")
    assert run_session(dev, SHORT.with_(duration_s=0.05), tmp_path / "a").summary["timing"]["loop"] == "python"
    monkeypatch.setenv("IGEN_BENCH_LOOP", "fast")
    with pytest.raises(IgenError, match="expected one of auto, compiled, python"):
        run_session(dev, SHORT.with_(duration_s=0.05), tmp_path / "b")
    monkeypatch.delenv("IGEN_BENCH_LOOP")
    with pytest.raises(IgenError, match="trajectory without a compiled kernel"):
        run_session(dev, SHORT.with_(duration_s=0.05), tmp_path / "c", loop="compiled", mode="trajectory",
                    trajectory=lambda t: video_trajectory(t))
    r = run_session(dev, SHORT.with_(duration_s=0.05), tmp_path / "d", mode="trajectory",
                    trajectory=lambda t: video_trajectory(t))
    assert r.summary["timing"]["loop"] == "python" and "trajectory" in r.summary["timing"]["loop_note"]


def test_cli_loop_option(tmp_path):
    res = CliRunner().invoke(cli, ["run", "dgg", "--duration", "3", "--loop", "python", "--out", str(tmp_path),
                                   "--json"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["timing"]["loop"] == "python"
    res = CliRunner().invoke(cli, ["run", "dgg", "--duration", "3", "--out", str(tmp_path), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["timing"]["loop"] == "compiled"
    res = CliRunner().invoke(cli, ["run", "dgg", "--duration", "0.2", "--loop", "compiled", "--realtime",
                                   "--out", str(tmp_path)])
    assert res.exit_code == 1 and "cannot run this session: the real-time clock" in res.output
    assert "Traceback" not in res.output


def test_steering_in_the_bench_renders_through_gimbal_lock_where_the_exact_law_stops(tmp_path):
    """tuning.steering switches the bench's law to the singularity-robust inverse (through the packed
    tree, so both loops get it): started at gimbal lock the run goes on, the two loops agree, and
    the summary says the inverse was on; without it the same start stops on the singularity."""
    p = tmp_path / "dgg-steered.yaml"
    p.write_text(untuned_text("dgg")
                 + "\ntuning:\n  motors: {}\n  steering: {sr_threshold: 0.05, sr_damping: 0.03}\n")
    sc = SHORT.with_(initial_angles_rad={"gimbal2": np.radians(90.0)})
    out = _both(tmp_path, load_device(str(p)), sc)
    _assert_same(out)
    r = out["compiled"][0]
    assert r.loop.status != "limit-hit" or "singularity" not in r.loop.message
    assert r.summary["steering"]["singularity_robust_inverse"]["sr_threshold"] == 0.05
    plain = run_session(load_device("dgg"), sc, tmp_path / "plain")
    assert plain.loop.status == "limit-hit" and "singularity" in plain.loop.message


def test_the_divergence_monitor_fires_at_the_same_tick_in_both_loops(tmp_path):
    """The monitor runs tick by tick in the Python loop and over each block's rows in the compiled
    one (DivergenceMonitor.on_block): a diverging run (the flywheel concept with absurd wheel PIDs)
    stops at the same tick with the same message and the same logs."""
    ctrl = ("{kp: 0.01, ki: 5, kd: 0.0, derivative_filter_s: 0.0005, sample_time_s: 0.001, "
            "output_limit: 6.0, output_unit: A}")
    p = tmp_path / "fw-bad.yaml"
    p.write_text(untuned_text("flywheels") + "\ntuning:\n  motors:\n" + "".join(
        f"    {m}:\n      controller: {ctrl}\n" for m in ("wheel_x", "wheel_y", "wheel_z")))
    out = _both(tmp_path, load_device(str(p)), Scenario().with_(wheel_speed_rpm=500.0, inertia_ratio=1.5,
                                                                duration_s=10.0))
    _assert_same(out)
    r = out["compiled"][0]
    assert r.loop.status == "rendering-diverged" and r.summary["divergence"] == out["python"][0].summary["divergence"]


def test_the_monitor_is_the_same_over_any_blocks():
    """DivergenceMonitor.on_block over blocks of any length gives the per-tick check's sums and
    fires at the same row with the same message (the compiled loop's blocks vs the Python ticks)."""
    from igen_cli.bench.monitor import DivergenceMonitor
    cols = ["t", "phase", "dq1", "dq2", "dq3", "wx", "wy", "wz", "tau_des_x", "tau_des_y", "tau_des_z",
            "tau_true_x", "tau_true_y", "tau_true_z"]
    rng = np.random.default_rng(3)
    m = 9000
    rows = rng.normal(size=(m, len(cols)))
    rows[:, 0] = np.arange(m) * 1e-3
    rows[:, 1] = np.where(np.arange(m) < 700, 1, 2)
    rows[:, 11:14] *= np.exp(0.8 * rows[:, :1])       # a torque error growing at +0.8/s

    def monitor():
        return DivergenceMonitor(cols, 1000.0, [0, 1], [2], np.zeros(3), np.full(3, 50.0), ["a", "b", "c"], "tau_true_")

    def run(sizes):
        mon, k = monitor(), 0
        for n in sizes:
            hit = mon.on_block(k, rows[k:k + n])
            if hit is not None:
                return k + hit[0], str(hit[1]), (mon._des2_total, mon._n_total, list(mon.err), list(mon.rel),
                                                 list(mon.gim))
            k += n
        return None
    ref = run([1] * m)
    assert ref is not None and ref[0] > 3000
    assert run([1000] * 9) == ref
    assert run(list(rng.integers(1, 700, size=200))) == ref
    mon = monitor()
    with pytest.raises(Exception, match="rendering diverged"):
        for k in range(m):
            mon.on_tick(k, rows[k, 0], rows[k], (0.0, 0.0, 0))


def test_the_log_writer_keeps_every_chunk_when_it_batches_fsyncs(tmp_path):
    """The compiled loop hands the log writer chunks faster than a disk fsyncs; the writer writes
    every chunk waiting in its queue at one fsync: every row, in order, whatever the batching."""
    from igen_cli.bench.log import BenchLog
    rows = np.random.default_rng(0).normal(size=(10_007, 5))
    log = BenchLog(tmp_path / "log", list("abcde"), chunk_samples=10)
    for k in range(0, rows.shape[0], 997):
        log.extend(rows[k:k + 997])
    log.close()
    cols, data = read_log(tmp_path / "log")
    assert cols == list("abcde")
    np.testing.assert_array_equal(data, rows)
