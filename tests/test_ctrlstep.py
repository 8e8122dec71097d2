"""The controller's tick as one compiled call (igen_cli/bench/ctrlstep.py) against its reference,
``BenchController.update``, tick for tick.

Both run the Python loop (the real-time path's tick, here on the virtual clock) on the same seed:
every logged column but the wall-clock ``compute_us`` equal bit for bit (NaN equal to NaN), for
each built-in device, the video's trajectory mode, a washout, and the faults the controller raises
(a limit, the singularity stop) at the same tick with the same message. And the step allocates
nothing but the command it returns. (``tests/test_fastloop.py`` compares the same Python loop,
hence this step, with the compiled virtual-clock loop.)
"""

import tracemalloc

import numpy as np
import pytest

from _devices import short_config, untuned_text
from igen_cli.bench import session
from igen_cli.bench.backends import bench_config
from igen_cli.bench.controller import BenchController
from igen_cli.bench.ctrlstep import CompiledStep
from igen_cli.bench.interfaces import FtSample, ImuSample, MotorState
from igen_cli.bench.log import read_log
from igen_cli.bench.session import VIDEO_WHEEL_RPM, run_session, video_trajectory
from igen_cli.device import load_device
from igen_cli.sim.scenario import Scenario

SHORT = Scenario().with_(duration_s=0.6)
WASHOUT = ("tuning:\n  motors:\n    flywheel1:\n      washout: {order: 2, cutoff_hz: 2, home_deg: 0, "
           "nominal_speed_rpm: 300}\n    gimbal1:\n      washout: {order: 2, cutoff_hz: 1, home_deg: 5}\n"
           "    gimbal2:\n      washout: {order: 1, cutoff_hz: 1}\n")


def _both(tmp_path, monkeypatch, device, scenario, **kw):
    out = {}
    for step in ("python", "compiled"):
        monkeypatch.setattr(session, "COMPILED_STEP", step == "compiled")
        r = run_session(device, scenario, tmp_path / step, loop="python", csv=False, **kw)
        cols, data = read_log(tmp_path / step / "log")
        out[step] = (r, cols, data)
    return out


def _assert_same(out):
    (rp, cols, dp), (rc, _, dc) = out["python"], out["compiled"]
    assert dp.shape == dc.shape and dp.shape[0] > 0
    for k, c in enumerate(cols):
        if c != "compute_us":
            np.testing.assert_array_equal(dc[:, k], dp[:, k], err_msg=f"column {c}")
    a, b = rp.loop, rc.loop
    assert (a.status, a.message, a.code, a.ticks, a.fault_t) == (b.status, b.message, b.code, b.ticks, b.fault_t)
    assert rp.summary["torque_saturated_ticks"] == rc.summary["torque_saturated_ticks"]
    np.testing.assert_array_equal(rp.summary["estimator"]["gyro_bias_rad_s"], rc.summary["estimator"]["gyro_bias_rad_s"])


@pytest.mark.parametrize("name", ["dgg", "prototype", "flywheels"])
def test_the_torque_loop_step_equals_the_python_update(tmp_path, monkeypatch, name):
    """The F/T torque loop on (tare, delay line, integrator, the law's extra frame torque)."""
    dev = load_device(name)
    cfg = bench_config(dev, "sim")
    cfg["torque_loop"] = {**cfg["torque_loop"], "crossover_hz": 2.0}
    out = _both(tmp_path, monkeypatch, dev, SHORT, seed=5, config=cfg)
    _assert_same(out)
    col = out["compiled"][1].index("tau_loop_x")
    assert np.any(out["compiled"][2][:, col] != 0.0)


@pytest.mark.parametrize("name, rpm", [("dgg", 0.0), ("prototype", 0.0), ("flywheels", 500.0)])
@pytest.mark.parametrize("kind", ["model", "rate-filter"])
def test_the_estimators_step_equals_the_python_update(tmp_path, monkeypatch, name, rpm, kind):
    """The model observer (igen_cli.control.model_observer) on, and the rate filter alone."""
    dev = load_device(name)
    cfg = bench_config(dev, "sim")
    cfg["estimator"] = {"kind": kind, "bandwidth_hz": 10.0, "low_pass_hz": 100.0}
    out = _both(tmp_path, monkeypatch, dev, SHORT.with_(wheel_speed_rpm=rpm, inertia_ratio=0.5), seed=6, config=cfg)
    _assert_same(out)
    assert out["compiled"][0].summary["estimator"]["kind"] == kind


@pytest.mark.parametrize("name", ["dgg", "prototype", "flywheels"])
def test_render_mode_step_equals_the_python_update(tmp_path, monkeypatch, name):
    out = _both(tmp_path, monkeypatch, load_device(name), SHORT, seed=3)
    _assert_same(out)
    assert out["compiled"][0].loop.status == "ok"


def test_trajectory_mode_step_equals_the_python_update(tmp_path, monkeypatch):
    sc = SHORT.with_(wheel_speed_rpm=VIDEO_WHEEL_RPM)
    _assert_same(_both(tmp_path, monkeypatch, load_device("prototype"), sc, mode="trajectory",
                       trajectory=video_trajectory))


def test_washout_step_equals_the_python_update(tmp_path, monkeypatch):
    p = tmp_path / "washed.yaml"
    p.write_text(untuned_text("prototype") + "\n" + WASHOUT)
    _assert_same(_both(tmp_path, monkeypatch, load_device(str(p)), SHORT.with_(inertia_ratio=1.5), seed=1))


def test_a_limit_fires_at_the_same_tick_with_the_same_message(tmp_path, monkeypatch):
    p = tmp_path / "narrow.yaml"
    p.write_text(open(load_device("prototype").path).read().replace("range_deg: 60", "range_deg: 3"))
    out = _both(tmp_path, monkeypatch, load_device(str(p)), SHORT.with_(duration_s=3.0))
    _assert_same(out)
    r = out["compiled"][0]
    assert r.loop.status == "limit-hit" and "gimbal2" in r.loop.message


def test_the_singularity_stop_fires_at_the_same_tick(tmp_path, monkeypatch):
    sc = SHORT.with_(initial_angles_rad={"gimbal2": np.radians(90.0)})
    out = _both(tmp_path, monkeypatch, load_device("dgg"), sc)
    _assert_same(out)
    assert out["compiled"][0].loop.status == "limit-hit" and "singularity" in out["compiled"][0].loop.message


def _peak_bytes(update, ctrl):
    """Memory traced at the peak, and left at the end, over 1000 rendering ticks of ``update`` (after
    one pass through every phase: the first rendering tick anchors the washout once)."""
    n = ctrl.n
    state = MotorState(t=0.0, position_rad=np.zeros(n), velocity_rad_s=np.zeros(n), current_A=np.zeros(n))
    imu = ImuSample(seq=1, t=0.0, gyro_rad_s=np.array([0.01, -0.02, 0.005]))
    ft = FtSample(t=0.0, force_N=np.zeros(3), torque_Nm=np.array([1e-3, 0.0, -1e-3]), seq=1)
    ctrl.start(state)
    dt = ctrl.dt
    for k in range(250):                                  # calibration, spin-up, first rendering ticks
        update(k * dt, imu, state, ft)
    assert ctrl.phase(250 * dt) == 2
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        for k in range(250, 1250):
            cmd, row = update(k * dt, imu if k % 2 else None, state, ft if k % 3 else None)
        assert np.isfinite(row[:-1]).all()
        del cmd, row
        now, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak - base, now - base


def test_the_step_allocates_nothing_but_its_command():
    """At the peak: one tick's command (two n-vectors and the MotorCommand, ~1.3 kB with the one
    being replaced), against the Python update's temporaries (~20 small arrays a tick, ~3.7 kB);
    nothing left behind."""
    dev = load_device("prototype")
    cfg = short_config(dev)
    make = lambda: BenchController(dev, 1.5 * dev.reference_inertia, cfg, wheel_speed_rad_s=50.0)  # noqa: E731
    ref = make()
    ref_peak, _ = _peak_bytes(ref.update, ref)
    ctrl = make()
    peak, left = _peak_bytes(CompiledStep(ctrl).update, ctrl)
    assert peak < 0.5 * ref_peak, f"{peak} bytes at the peak over 1000 ticks (the Python update: {ref_peak})"
    assert left < 512, f"{left} bytes left after 1000 ticks"
