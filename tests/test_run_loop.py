"""igen run: the bench loop on the simulated bench, its log, and a fault-injection test per fault kind."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from _devices import short_config, untuned_text
from igen_cli.bench import interfaces as itf
from igen_cli.bench.backends import bench_config, make_backends
from igen_cli.bench.log import BenchLog, read_log, read_log_dict
from igen_cli.bench.loop import VirtualClock
from igen_cli.bench.plant import Plant
from igen_cli.bench.session import run_session
from igen_cli.commands.main import cli
from igen_cli.device import load_device
from igen_cli.errors import IgenError
from igen_cli.model import dynamics
from igen_cli.sim.motion import AxisSine
from igen_cli.sim.scenario import Scenario


@pytest.fixture(scope="module")
def proto():
    return load_device("prototype")




GENTLE = Scenario().with_(motion=AxisSine(axis=(0, 1, 0), amplitude_rad=np.radians(20), frequency_hz=0.5),
                          inertia_ratio=1.0, wheel_speed_rpm=0.0, duration_s=0.4)


def test_default_run_writes_log_and_summary(tmp_path):
    res = CliRunner().invoke(cli, ["run", "--out", str(tmp_path), "--json"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["status"] == "ok" and s["device"]["name"] == "dgg" and s["bench"]["clock"] == "virtual"
    rate = s["bench"]["loop_rate_hz"]
    expected = round((s["bench"]["calibration_s"] + s["bench"]["spinup_s"] + Scenario().duration_s) * rate)
    assert s["samples"] == s["ticks"] == expected
    # the rendered torque follows the prescribed one at the motion's frequencies
    assert s["rendering"]["relative_rms_error_5hz"] < 0.2
    assert s["rendering"]["rms_prescribed_Nm"] > 1e-3
    cols, data = read_log(tmp_path / "log")
    assert data.shape == (expected, len(cols))
    assert (tmp_path / "log.csv").read_text().splitlines()[0].split(",") == cols
    assert json.loads((tmp_path / "summary.json").read_text())["samples"] == expected


def test_run_is_deterministic(tmp_path, proto):
    a = run_session(proto, GENTLE, tmp_path / "a", config=short_config(proto), seed=3)
    b = run_session(proto, GENTLE, tmp_path / "b", config=short_config(proto), seed=3)
    c = run_session(proto, GENTLE, tmp_path / "c", config=short_config(proto), seed=4)
    da, db, dc = (read_log(tmp_path / k / "log")[1][:, :-3] for k in "abc")   # timing columns differ
    np.testing.assert_array_equal(da, db)
    assert not np.array_equal(da, dc)
    assert a.success and b.success and c.success


def test_bias_is_calibrated(tmp_path, proto):
    r = run_session(proto, GENTLE, tmp_path, config=short_config(proto), seed=1)
    bias = np.asarray(r.summary["estimator"]["gyro_bias_rad_s"])
    true = np.radians(r.summary["sim"]["seed_bias_deg_s"])
    np.testing.assert_allclose(bias, true, atol=2e-3)


FAULTS = [("imu-timeout", itf.ImuTimeout), ("imu-sequence-gap", itf.ImuSequenceGap),
          ("imu-crc-error", itf.ImuCrcError), ("drive-fault", itf.DriveFault),
          ("heartbeat-lost", itf.HeartbeatLost), ("ft-timeout", itf.FtTimeout), ("limit-hit", itf.LimitHit),
          ("overrun-storm", itf.OverrunStorm), ("ft-status", itf.FtStatusError), ("user-abort", itf.UserAbort)]


def test_every_fault_kind_is_tested():
    assert sorted(k for k, _ in FAULTS) == sorted(f.kind for f in itf.FAULTS)
    assert len({f.code for f in itf.FAULTS}) == len(itf.FAULTS)


@pytest.mark.parametrize("kind,exc", FAULTS)
def test_fault_brings_safe_state_and_keeps_the_log(tmp_path, proto, kind, exc):
    t_fault = 0.3
    r = run_session(proto, GENTLE, tmp_path, config=short_config(proto), faults={kind: t_fault})
    s, loop = r.summary, r.loop
    period = 1.0 / s["bench"]["loop_rate_hz"]
    assert loop.status == kind and loop.code == exc.code and s["exit_code"] == exc.code
    assert t_fault - period <= loop.fault_t < t_fault + 0.1
    # safe state (drives disabled, zero current) reached within one period of the detection
    assert s["sim"]["safe_at_s"] is not None
    assert s["sim"]["safe_at_s"] - loop.fault_t <= period + 1e-9 + (1.5 * period if kind == "overrun-storm" else 0)
    # every sample up to the fault is in the log, and nothing after
    d = read_log_dict(tmp_path / "log")
    assert d["t"].size == loop.ticks > 0
    assert d["t"][-1] < loop.fault_t + 1e-9
    if kind != "overrun-storm":
        np.testing.assert_allclose(np.diff(d["t"]), period, atol=1e-9)
        assert d["t"][-1] == pytest.approx(loop.fault_t - period, abs=1e-9)


def test_fault_exit_code_through_the_cli(tmp_path):
    res = CliRunner().invoke(cli, ["run", "prototype", "--duration", "0.3", "--wheel-rpm", "0",
                                   "--inertia-ratio", "1", "--out", str(tmp_path),
                                   "--inject-fault", "drive-fault@1.1", "--json"])
    assert res.exit_code == itf.DriveFault.code
    assert "drive-fault" in res.output


def test_bad_fault_option_is_a_usage_error(tmp_path):
    res = CliRunner().invoke(cli, ["run", "--inject-fault", "meltdown@1", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "KIND@SECONDS" in res.output


def test_hardware_without_bench_section_is_a_clear_error(tmp_path):
    res = CliRunner().invoke(cli, ["run", "--bench", "hardware", "--out", str(tmp_path)])
    assert res.exit_code == 1 and "names no hardware backend" in res.output


def test_bench_section_errors_are_located(tmp_path):
    p = tmp_path / "dev.yaml"
    src = (load_device("dgg").path)
    p.write_text(open(src).read() + "\nbench:\n  imu: {backend: usb}\n")
    with pytest.raises(IgenError, match=r"dev.yaml:\d+:\d+: bench.imu.backend"):
        load_device(str(p))          # the bench: section is validated at load, by bench_config


def test_missing_real_backend_module_is_a_clear_error(tmp_path, monkeypatch):
    import igen_cli.bench.backends as bk
    monkeypatch.setitem(bk.REAL, ("imu", "serial"), ("igen_cli.bench.no_such_module", "X", ""))
    dev = load_device("dgg")
    cfg = bench_config(dev)
    cfg["imu"]["backend"] = "serial"
    with pytest.raises(IgenError, match="no_such_module is missing"):
        make_backends(dev, config=cfg)


def test_plant_matches_reference_forward_dynamics(proto):
    rng = np.random.default_rng(0)
    n = proto.tree.n_motors
    p = Plant(proto.tree, np.zeros(n), 1.0, 0.1, rng.normal(size=n), rng.normal(size=n))
    p.y[4:7] = rng.normal(size=3)
    ta, tm = rng.normal(size=3), rng.normal(size=n)
    dw, ddq = dynamics.forward_dynamics(proto.tree, p.q, p.omega, p.q_dot, ta, tm)
    np.testing.assert_allclose(p.accel(ta, tm), np.concatenate([dw, ddq]), rtol=1e-9, atol=1e-9)


def test_plant_conserves_energy_without_torques(proto):
    """Free device (no hand, no motor torque): RK4 at the loop rate keeps T and the angular momentum."""
    n = proto.tree.n_motors
    p = Plant(proto.tree, np.zeros(n), 0.0, 0.0, np.array([0.3, -0.2, 0, 0]), np.array([1.0, -0.5, 50, 50]))
    p.y[4:7] = [0.5, -1.0, 0.8]
    T0 = dynamics.kinetic_energy(proto.tree, p.q, p.omega, p.q_dot)
    for _ in range(1000):
        p.step(np.zeros(n), np.zeros((3, 3)), 1e-3)
    T1 = dynamics.kinetic_energy(proto.tree, p.q, p.omega, p.q_dot)
    assert abs(T1 - T0) / T0 < 1e-6


def test_log_survives_a_torn_tail(tmp_path):
    log = BenchLog(tmp_path, ["a", "b"], chunk_samples=4)
    for k in range(10):
        log.append([k, 2 * k])
    log.close()
    with open(tmp_path / "samples.f64", "ab") as fh:   # a crash in the middle of a row
        fh.write(b"\x00" * 5)
    cols, data = read_log(tmp_path)
    assert cols == ["a", "b"] and data.shape == (10, 2)
    np.testing.assert_array_equal(data[:, 0], np.arange(10))


def test_chunks_are_on_disk_before_close(tmp_path):
    log = BenchLog(tmp_path, ["a"], chunk_samples=3)
    for k in range(7):
        log.append([k])
    import time
    for _ in range(200):   # the writer thread fsyncs the two full chunks
        if read_log(tmp_path)[1].shape[0] == 6:
            break
        time.sleep(0.01)
    assert read_log(tmp_path)[1].shape[0] == 6
    log.close()
    assert read_log(tmp_path)[1].shape[0] == 7


def test_video_experiment_model_check(tmp_path):
    res = CliRunner().invoke(cli, ["run", "--experiment", "video", "--duration", "1", "--out", str(tmp_path),
                                   "--json", "--amplitude-deg", "20", "--axis", "0,0,1"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["device"]["name"] == "prototype" and s["status"] == "ok"
    g1 = s["motors"]["gimbal1"]["max_angle_deg"]
    assert 45 < g1 < 55
    assert s["model_check"]["relative_rms_error"] < 0.15


def test_plant_fallback_path_agrees_with_the_compiled_one(proto):
    n = proto.tree.n_motors
    args = (proto.tree, np.full(n, 1e-4), 50.0, 0.5, np.array([0.2, -0.1, 0, 0]), np.array([0.5, 0.2, 30, 30]))
    a, b = Plant(*args), Plant(*args)
    assert a.compiled
    b.compiled = False
    from igen_cli.model.fast import FastRenderer
    b._fr = FastRenderer(proto.tree, np.eye(3), threshold=None)
    w = np.array([[0.1, 0.2, 0.3]] * 3)
    for _ in range(20):
        a.step(np.full(n, 1e-3), w, 1e-3)
        b.step(np.full(n, 1e-3), w, 1e-3)
    np.testing.assert_allclose(a.y, b.y, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.tau_hand, b.tau_hand, rtol=1e-9, atol=1e-12)


def test_block_drawn_normals_are_the_per_call_sequence():
    """The sim bench draws its noise in blocks (speed); the numbers and their order are those of one
    ``rng.normal`` call per sample, so a seed means the same run as before the blocks."""
    from igen_cli.bench.simbench import NORMAL_BLOCK, _Normals
    ref = np.random.default_rng(7)
    blocks = _Normals(np.random.default_rng(7))
    sizes = [3, 6] * (NORMAL_BLOCK // 5)          # crosses several block boundaries
    for m in sizes:
        np.testing.assert_array_equal(0.25 * blocks.take(m), ref.normal(0.0, 0.25, m))


def test_realclock_spin_margin_adapts_and_stays_bounded():
    from igen_cli.bench.loop import MAX_SPIN_S, SPIN_S, RealClock
    c = RealClock()
    c.spin_s = 10 * MAX_SPIN_S                     # whatever it was, one call brings it into range
    c.sleep_until(c.now() + 1e-4)
    assert SPIN_S <= c.spin_s <= MAX_SPIN_S
    t = c.now() + 2e-3
    c.sleep_until(t)
    assert c.now() >= t                            # never returns before the deadline


def test_tuned_current_gains_become_torque_gains():
    """igen tune writes current-drive gains (A/rad); the bench commands torque (N m/rad)."""
    from igen_cli.bench.controller import _tuning_gains
    from igen_cli.config.tuning import CONTROLLER_SCHEMA
    act = load_device("prototype").actuators["gimbal1"]
    kt_chain = act.motor["torque_constant_Nm_per_A"] * act.ratio * act.efficiency
    raw = {"kp": 10.0, "ki": 2.0, "kd": 0.5, "derivative_filter_s": 1e-3, "sample_time_s": 1e-3,
           "output_limit": 0.8, "output_unit": "A"}
    entry = CONTROLLER_SCHEMA.validate(raw, ("c",))
    assert _tuning_gains(entry, "gimbal1", act, 1e-3) == pytest.approx(
        (10 * kt_chain, 2 * kt_chain, 0.5 * kt_chain, 1e-3, 0.8 * kt_chain))
    given = CONTROLLER_SCHEMA.validate({**raw, "torque_per_output_Nm": 0.25}, ("c",))
    assert _tuning_gains(given, "gimbal1", act, 1e-3)[0] == pytest.approx(2.5)
    with pytest.raises(IgenError, match="designed for a 1000 Hz loop, the bench runs at 500 Hz"):
        _tuning_gains(entry, "gimbal1", act, 2e-3)
    with pytest.raises(IgenError, match="gains in 'V' cannot be used"):
        _tuning_gains({**entry, "output_unit": "V"}, "gimbal1", act, 1e-3)
    assert _tuning_gains(None, "gimbal1", act, 1e-3) is None


# ------------------------------------------------------------------------------------ review fixes

def _device_with(tmp_path, extra, name="dev.yaml"):
    """A copy of the prototype with ``extra`` YAML text appended (a tuning: or bench: section)."""
    p = tmp_path / name
    p.write_text(untuned_text("prototype") + "\n" + extra)
    return load_device(str(p))


CONTROLLER = ("{kp: 10.0, ki: 2.0, kd: 0.5, derivative_filter_s: 0.001, sample_time_s: 0.001, "
              "output_limit: 1.0, output_unit: A}")


def _controller(cfg, device, **kw):
    from igen_cli.bench.controller import BenchController
    return BenchController(device, np.eye(3) * 5e-3, cfg, **kw)


@pytest.mark.parametrize("tuning,where", [
    (f"tuning:\n  motors:\n    gimbal1:\n      controller: {CONTROLLER[:-1].replace('kp: 10.0', 'kp: abc')}}}\n",
     "tuning.motors.gimbal1.controller.kp: expected a number"),
    ("tuning:\n  gimbal1: {kp: 1.0, kd: 0.1}\n", "tuning.gimbal1: unknown key"),        # old key form
    (f"tuning:\n  motors:\n    gimbal1:\n      controller: {CONTROLLER[:-1]}, tf_s: 0.001}}\n",
     "tuning.motors.gimbal1.controller.tf_s: unknown key"),
    ("tuning:\n  motors:\n    gimbal1:\n      washout: {order: 3, cutoff_hz: 1}\n",
     "tuning.motors.gimbal1.washout.order: must be <= 2"),                            # was swallowed
    ("tuning:\n  motors:\n    gimbal9:\n      washout: {order: 1, cutoff_hz: 1}\n",
     "tuning.motors.gimbal9: not a motor of this device"),
])
def test_bench_refuses_a_bad_tuning_section_with_its_location(tmp_path, tuning, where):
    with pytest.raises(IgenError, match=r"dev.yaml:\d+:\d+: " + where.replace(".", r"\.")):
        _device_with(tmp_path, tuning)       # the tuning: section is validated at load
    res = CliRunner().invoke(cli, ["run", str(tmp_path / "dev.yaml"), "--out", str(tmp_path / "o"), "--json"])
    assert res.exit_code == 1 and "Traceback" not in res.output and where.split(":")[0] in res.output


def test_bench_uses_the_validated_tuning_gains(tmp_path):
    dev = _device_with(tmp_path, f"tuning:\n  motors:\n    gimbal1:\n      controller: {CONTROLLER}\n")
    ctrl = _controller(short_config(dev), dev)
    act = dev.actuators["gimbal1"]
    scale = act.motor["torque_constant_Nm_per_A"] * act.ratio * act.efficiency
    assert ctrl.gain_source == {"gimbal1": "tuning", "gimbal2": "default", "flywheel1": "default",
                                "flywheel2": "default"}
    assert ctrl.gains["gimbal1"]["kp"] == pytest.approx(10 * scale)
    assert ctrl.gains["gimbal1"]["output_limit_Nm"] == pytest.approx(min(1.0 * scale, act.peak_torque_Nm))


def test_order_two_wheel_washout_runs_on_the_bench(tmp_path):
    """The wheel's angle reference moves as home + v_nom (t - t_render): it needs the time (it raised)."""
    dev = _device_with(tmp_path, "tuning:\n  motors:\n    flywheel1:\n      washout: {order: 2, cutoff_hz: 0.5, "
                                 "home_deg: 0, nominal_speed_rpm: 300}\n    gimbal2:\n      washout: {order: 2, "
                                 "cutoff_hz: 0.5}\n")
    sc = GENTLE.with_(wheel_speed_rpm=300.0)
    r = run_session(dev, sc, tmp_path / "o", config=short_config(dev))
    assert r.loop.success, r.loop.message       # the loop ran (a 0.4-s run's verdict is not the subject)
    assert r.summary["washout"] == "washout from the tuning section"
    d = read_log_dict(tmp_path / "o" / "log")
    run = d["phase"] == 2
    assert np.abs(d["dq_ref3"][run] - 300 * np.pi / 30).max() < 3.0   # held near its nominal speed


def test_compiled_washout_is_washout_restoring(tmp_path, monkeypatch):
    """The washout folded into the compiled kernel adds exactly Washout.restoring(q_ref, dq_ref, t - t_render)
    to eq. (8)'s accelerations (checked from the log, re-evaluating the law at the logged references);
    an order-2 wheel's angle reference starts from the wheel's angle when rendering starts."""
    from dataclasses import replace

    from igen_cli.model.fast import FastRenderer
    from igen_cli.control.washout import Washout
    from _rk4 import textbook_rk4
    dev = _device_with(tmp_path, "tuning:\n  motors:\n    flywheel1:\n      washout: {order: 2, cutoff_hz: 2, "
                                 "home_deg: 0, nominal_speed_rpm: 300}\n    gimbal1:\n      washout: {order: 2, "
                                 "cutoff_hz: 1, home_deg: 5}\n    gimbal2:\n      washout: {order: 1, cutoff_hz: 1}\n")
    wo = Washout.from_device(dev)
    restoring = Washout.restoring

    def per_tick(*args, **kwargs):
        raise AssertionError("Washout.restoring called in the loop (numpy per tick)")
    monkeypatch.setattr(Washout, "restoring", per_tick)
    cfg = short_config(dev)
    # the oracle is eq. (8) plus the washout: the nutation damper (weak on this prototype at 300 rpm)
    # has its own textbook-RK4 test (tests/test_nutation.py)
    cfg["nutation_damping"] = dict(cfg["nutation_damping"], mode="off")
    cfg["torque_loop"] = dict(cfg["torque_loop"], crossover_hz=None)      # and so has the F/T loop (test_torque_loop.py)
    sc = GENTLE.with_(wheel_speed_rpm=300.0)
    r = run_session(dev, sc, tmp_path / "o", config=cfg)
    assert r.loop.success, r.loop.message
    monkeypatch.setattr(Washout, "restoring", restoring)      # the oracle below is the interpreted term
    d = read_log_dict(tmp_path / "o" / "log")
    fr = FastRenderer(dev.tree, sc.inertia(dev), threshold=None)
    k0 = int(np.flatnonzero(d["phase"] == 2)[0])
    n = dev.tree.n_motors
    col = lambda name, k: np.array([d[f"{name}{i}"][k] for i in range(1, n + 1)])  # noqa: E731
    t_render = cfg["calibration_s"] + cfg["spinup_s"]
    cfg_dt = 1.0 / cfg["loop_rate_hz"]
    lead = r.summary["estimator"]["omega_lead_ms"] * 1e-3     # the run's (designed or the lag: rate_loop.design_lead)
    start = col("q_ref", k0 - 1)[2]
    assert abs(start) > 1.0                               # the wheel turned during the spin-up
    ref = Washout(wo.motors, {**wo.filters, "flywheel1": replace(wo.filters["flywheel1"], home_rad=start)})
    checked = 0
    for k in range(k0, k0 + 200, 7):
        q, qd = col("q_ref", k - 1), col("dq_ref", k - 1)
        dw = np.array([d[f"dw{a}"][k] for a in "xyz"])
        w = np.array([d[f"w{a}"][k] for a in "xyz"]) + lead * dw       # the law's Omega: predicted forward
        (q1, qd1), mean_acc = textbook_rk4(fr, ref, np.array([q, qd]), w, dw, d["t"][k] - t_render, cfg_dt)
        np.testing.assert_allclose(col("ddq_ref", k), mean_acc, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(col("q_ref", k), q1, rtol=1e-12, atol=1e-12)
        checked += 1
    assert checked > 20


def test_gimbal_range_is_travel_from_home(proto):
    """range_deg is travel from the home (start) angle, |q - q_home|, as in the README and igen sweep."""
    cfg = short_config(proto)
    ctrl = _controller(cfg, proto)
    n = proto.tree.n_motors
    start = np.radians([80.0, 50.0, 0.0, 0.0])            # near +-90 / +-60 deg, but that is home
    ctrl.start(itf.MotorState(0.0, start, np.zeros(n), np.zeros(n)))
    ctrl.update(0.0, None, itf.MotorState(0.0, start + np.radians([30.0, 0, 0, 0]), np.zeros(n), np.zeros(n)),
                None)                                     # 110 deg absolute, 30 deg of travel: fine
    with pytest.raises(itf.LimitHit, match="gimbal2: encoder angle"):
        ctrl.update(1e-3, None, itf.MotorState(1e-3, start - np.radians([0, 61.0, 0, 0]), np.zeros(n),
                                               np.zeros(n)), None)


def test_compiled_pid_is_tunes_discrete_pid():
    """The bench's compiled PID is igen tune's DiscretePID sample by sample (anti-windup included),
    so it is the controller PIDGains.transfer_function describes."""
    import control

    from igen_cli.control.pid import DiscretePID, Pid, PIDGains
    dt = 1e-3
    kp, ki, kd, tf, lim = (np.array([2.0, 3.0, 40.0]), np.array([5.0, 0.5, 900.0]), np.array([0.1, 0.2, 0.3]),
                           np.array([1e-3, 2e-3, 5e-4]), np.array([0.5, 1.0, np.inf]))
    rng = np.random.default_rng(0)
    e = np.vstack([np.zeros(3), rng.normal(size=(400, 3)) + np.r_[0.3, -0.2, 0.0]])   # starts at rest
    pid = Pid(kp, ki, kd, tf, dt, lim)
    refs = [DiscretePID(PIDGains(kp[k], ki[k], kd[k], tf[k], dt, lim[k])) for k in range(3)]
    out = np.array([pid(x) for x in e])
    ref = np.array([[r.step(x[k]) for k, r in enumerate(refs)] for x in e])
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12)
    assert np.abs(out[:, 0]).max() == pytest.approx(0.5)         # saturated, and held by anti-windup
    lin = control.forced_response(PIDGains(kp[2], ki[2], kd[2], tf[2], dt, np.inf).transfer_function(),
                                  T=np.arange(e.shape[0]) * dt, U=e[:, 2]).outputs
    np.testing.assert_allclose(out[:, 2], np.squeeze(lin), rtol=1e-9, atol=1e-9)


def test_fig7_stops_at_a_fault(tmp_path):
    res = CliRunner().invoke(cli, ["run", "--experiment", "fig7", "--duration", "0.2", "--out", str(tmp_path),
                                   "--inject-fault", "drive-fault@1.05", "--json"])
    assert res.exit_code == itf.DriveFault.code
    runs = json.loads((tmp_path / "experiment.json").read_text())["runs"]
    assert len(runs) == 1 and runs[0]["status"] == "drive-fault"


@pytest.mark.parametrize("hardware,expected_runs", [(False, 4), (True, 1)])
def test_fig7_carries_on_after_a_limit_hit_only_on_the_sim_bench(tmp_path, monkeypatch, hardware, expected_runs):
    import types

    import igen_cli.bench.session as session
    calls = []

    def fake(dev, sc, sub, **kw):
        calls.append(sc.inertia_ratio)
        loop = types.SimpleNamespace(status="limit-hit", message="gimbal2 out of range", code=itf.LimitHit.code,
                                     success=False)
        return types.SimpleNamespace(summary={"status": "limit-hit"}, success=False, loop=loop,
                                     status=loop.status, message=loop.message, code=loop.code,
                                     config={"hardware": hardware})
    monkeypatch.setattr(session, "run_session", fake)
    res = CliRunner().invoke(cli, ["run", "--experiment", "fig7", "--out", str(tmp_path), "--json", "--force"])
    assert res.exit_code == itf.LimitHit.code
    assert len(calls) == expected_runs


@pytest.mark.parametrize("key,section", [
    ("bench.motors.node_ids[0]", "bench:\n  motors: {node_ids: [1.5, 2, 3, 4]}\n"),
    ("bench.motors.bitrate", "bench:\n  motors: {bitrate: 1000000.5}\n"),
    ("bench.motors.encoder_counts_per_rev", "bench:\n  motors: {encoder_counts_per_rev: 2048.5}\n"),
    ("bench.imu.baud", "bench:\n  imu: {baud: 115200.5}\n"),
    ("bench.imu.max_sequence_gap", "bench:\n  imu: {max_sequence_gap: 1.5}\n"),
    ("bench.imu.crc_storm_frames", "bench:\n  imu: {crc_storm_frames: 2.5}\n"),
    ("bench.max_overruns_in_a_row", "bench:\n  max_overruns_in_a_row: 1.5\n"),
])
def test_whole_number_bench_keys_refuse_fractions(tmp_path, key, section):
    with pytest.raises(IgenError, match=key.replace(".", r"\.").replace("[", r"\[").replace("]", r"\]")
                       + ": expected an integer"):
        _device_with(tmp_path, section)      # validated at load, by bench_config


def test_one_gyro_sensitivity_table():
    from igen_cli.bench import imu_protocol, simbench
    assert not hasattr(simbench, "GYRO_SENSITIVITY")
    sim = simbench.SimBench(load_device("dgg"), AxisSine(), VirtualClock(), bench_config(load_device("dgg"), "sim"))
    assert sim.lsb == imu_protocol.GYRO_LSB_PER_DPS[imu_protocol.GYRO_RANGES_DPS.index(250)]
