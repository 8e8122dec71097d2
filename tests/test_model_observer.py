"""The model observer (igen_cli/control/model_observer.py): Omega and Omega_dot of the frame from the
device's forward dynamics, the F/T and the drives' currents, the gyro correcting it.

Second routes: the tick's forward dynamics against the numpy reference (eq. 5-6 solved with the
reflected inertia), its update against the recursion written out; on the simulated bench its
estimate against the plant's true motion; the linearised loop with the observer (its stability and
its rendering error) against the bench; the two bench ticks bit for bit with it on.
"""

import numpy as np
import pytest

from igen_cli.bench.backends import bench_config
from igen_cli.bench.controller import BenchController
from igen_cli.bench.log import read_log
from igen_cli.bench.session import run_session
from igen_cli.control import model_observer as mo_mod
from igen_cli.control.model_observer import (MO_BETA, MO_DOM, MO_FWD, MO_LINE, MO_OM, fresh, gyro_delay_ticks,
                                             observer_step)
from igen_cli.model.compiled.entries import kernel as tree_kernel
from igen_cli.device import drive_torque_constants as torque_per_amp
from igen_cli.control.rate_loop import closed_loop, modes, noise_rms, rendering_error, torque_spectrum
from igen_cli.device import load_device
from igen_cli.errors import IgenError
from igen_cli.model import dynamics
from igen_cli.model.fast import FastRenderer
from igen_cli.sim.motion import AxisSine
from igen_cli.sim.scenario import Scenario


def _cfg(dev, kind="model", bw=None, lp=None, torque_loop=None):
    cfg = bench_config(dev, "sim")
    cfg["estimator"] = {"kind": kind, "bandwidth_hz": bw, "low_pass_hz": lp}
    cfg["torque_loop"] = {**cfg["torque_loop"], "crossover_hz": torque_loop}
    return cfg


@pytest.mark.parametrize("name", ["dgg", "prototype", "flywheels"])
def test_the_ticks_acceleration_is_eq5_solved_and_its_update_the_recursion(name):
    dev = load_device(name)
    tree, n = dev.tree, dev.tree.n_motors
    rng = np.random.default_rng(7)
    refl = np.array([a.reflected_inertia_kg_m2 if (a := dev.actuators.get(m)) else 0.0 for m in tree.motors])
    kt = torque_per_amp(dev)
    r = FastRenderer(tree, np.eye(3) * 5e-3, threshold=None)
    D, dt, bw, T = 3, 1e-3, 7.0, 1e-3
    mo = fresh(n, kt, bw, D, dt)
    q, qd = rng.normal(0, 0.6, n), rng.normal(0, 20, n)
    om0, beta0 = rng.normal(0, 1, 3), rng.normal(0, 0.1, 3)
    hist = rng.normal(0, 1, (mo_mod.MAX_DELAY_TICKS, 3))
    mo[MO_OM:MO_OM + 3], mo[MO_BETA:MO_BETA + 3] = om0, beta0
    mo[MO_LINE:MO_LINE + 3 * mo_mod.MAX_DELAY_TICKS] = hist.ravel()
    y, tau_ft, tare, cur = rng.normal(0, 1, 3), rng.normal(0, 0.05, 3), rng.normal(0, 0.01, 3), rng.normal(0, 0.5, n)
    om, dom = np.empty(3), np.empty(3)
    observer_step(mo, r._ti, r._tf, tree_kernel("forward", r._ti, r._tf, n), refl, r._buf, 2, y, q, qd, cur, tau_ft,
                  tare, om, dom)
    # eq. (5)-(6) solved by the numpy reference, the drive trains' inertia on M22
    M = dynamics.mass_matrix(tree, q) + np.diag(np.concatenate([np.zeros(3), refl]))
    b = dynamics.bias(tree, q, om0, qd)
    acc = np.linalg.solve(M, np.concatenate([tau_ft - tare, kt * cur]) - b)
    np.testing.assert_allclose(mo[MO_FWD + 3 + n:MO_FWD + 6 + n], acc[:3], rtol=1e-9, atol=1e-9)
    w = 2 * np.pi * bw
    e = y - hist[(0 - D) % mo_mod.MAX_DELAY_TICKS]          # the head was 0: D ticks ago
    expect = acc[:3] + beta0 + 2 * mo_mod.DAMPING * w * e
    np.testing.assert_allclose(om, om0, rtol=0, atol=0)
    np.testing.assert_allclose(dom, expect, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(mo[MO_OM:MO_OM + 3], om0 + T * expect, rtol=1e-12, atol=1e-12)   # consistent
    np.testing.assert_allclose(mo[MO_BETA:MO_BETA + 3], beta0 + T * w * w * e, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(mo[MO_LINE:MO_LINE + 3], om0)      # this tick's estimate joins the line


def test_a_low_pass_filters_the_derivative_and_calibration_holds_at_the_gyro():
    dev = load_device("dgg")
    n = dev.tree.n_motors
    r = FastRenderer(dev.tree, np.eye(3) * 5e-3, threshold=None)
    mo = fresh(n, torque_per_amp(dev), 5.0, 3, 1e-3, low_pass_hz=100.0)
    om, dom = np.empty(3), np.empty(3)
    y = np.array([0.1, -0.2, 0.3])
    fwd = tree_kernel("forward", r._ti, r._tf, n)
    observer_step(mo, r._ti, r._tf, fwd, np.zeros(n), r._buf, 0, y, np.zeros(n), np.zeros(n), np.zeros(n),
                  np.zeros(3), np.zeros(3), om, dom)
    np.testing.assert_array_equal(om, y)
    np.testing.assert_array_equal(dom, 0.0)
    assert np.all(mo[MO_LINE:MO_LINE + 3 * mo_mod.MAX_DELAY_TICKS].reshape(-1, 3) == y)
    tau = np.array([0.01, 0.0, 0.0])           # a torque step: the derivative rises by alpha a tick
    observer_step(mo, r._ti, r._tf, fwd, np.zeros(n), r._buf, 1, y, np.zeros(n), np.zeros(n), np.zeros(n), tau,
                  np.zeros(3), om, dom)
    acc = dynamics.forward_dynamics(dev.tree, np.zeros(n), y, np.zeros(n), tau, np.zeros(n))[0]
    alpha = 1 - np.exp(-2 * np.pi * 100.0 * 1e-3)
    np.testing.assert_allclose(dom, alpha * acc, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(mo[MO_DOM:MO_DOM + 3], dom)


def test_the_estimate_follows_the_frames_true_motion_far_closer_than_the_rate_filter(tmp_path):
    """On the simulated bench (flywheels, 500 rpm, 0.5 I_t, a 2 Hz eq. 9 motion): Omega_dot of the
    estimate against the plant's (the derivative of its true rate), and Omega. The rate filter's
    trail them by 7 ms, an error of ``2 pi f lag`` = 8.8 % of the signal at 2 Hz (measured 9.1 and
    8.7 %); the observer's are current (1.7 and 0.26 %)."""
    dev = load_device("flywheels")
    sc = Scenario().with_(wheel_speed_rpm=500.0, inertia_ratio=0.5, duration_s=3.0,
                          motion=AxisSine(axis=(2.0, 1.0, -2.0), amplitude_rad=np.radians(8.0), frequency_hz=2.0))
    err = {}
    for kind in ("rate-filter", "model"):
        out = tmp_path / kind
        s = run_session(dev, sc, out, config=_cfg(dev, kind, bw=10.0, lp=100.0), csv=False).summary
        assert s["status"] == "ok", s["message"]
        assert s["estimator"]["kind"] == kind
        cols, data = read_log(out / "log")
        c = {k: i for i, k in enumerate(cols)}
        d = data[data[:, c["phase"]] == 2]
        t = d[:, c["t"]]
        w_true = d[:, [c["w_true_x"], c["w_true_y"], c["w_true_z"]]]
        dw_true = np.gradient(w_true, t, axis=0)[5:-5]
        dw = d[:, [c["dwx"], c["dwy"], c["dwz"]]][5:-5]
        w = d[:, [c["wx"], c["wy"], c["wz"]]]
        rel = lambda a, b: np.sqrt(np.mean(np.sum((a - b) ** 2, 1)) / np.mean(np.sum(b ** 2, 1)))   # noqa: E731
        err[kind] = (rel(dw, dw_true), rel(w, w_true))
    assert err["rate-filter"][0] > 0.06 and err["rate-filter"][1] > 0.06      # 2 pi 2 Hz 7 ms = 8.8 %
    assert err["model"][0] < 0.03 and err["model"][1] < 0.01


EQ9 = (AxisSine(), 30.0)
"""The paper's eq. 9 motion and a run's length, as ``for_run`` takes them."""


def _spectrum(inertia_a, f_hz=0.4, duration_s=30.0):
    """Eq. (7)'s torque spectrum along an eq. 9 motion (the paper's at 0.4 Hz by default)."""
    return torque_spectrum(inertia_a, AxisSine(frequency_hz=f_hz), duration_s, 1000.0)


def _point(name, rpm, ratio):
    dev = load_device(name)
    sc = Scenario().with_(wheel_speed_rpm=rpm, inertia_ratio=ratio)
    ctrl = BenchController(dev, sc.inertia(dev), _cfg(dev, "rate-filter"), wheel_speed_rad_s=rpm * np.pi / 30)
    return dev, sc, ctrl


def test_the_models_nyquist_mode_is_the_benchs(tmp_path, monkeypatch):
    """The prototype at 2000 rpm and 1.5 I_t: without a low-pass the drives' torque reaches the
    model's acceleration within a tick with a gain above one, and the linearised loop has a mode at
    Nyquist (500 Hz) growing at ~+280/s; the bench with that observer leaves its tolerance within
    seconds. With a 200 Hz low-pass the model's loop decays and the bench renders."""
    dev, sc, ctrl = _point("prototype", 2000.0, 1.5)
    n = dev.tree.n_motors
    dt = ctrl.dt
    D = gyro_delay_ticks(ctrl.cfg)
    worst = {}
    for lp in (None, 200.0):
        model = closed_loop(dev, sc.inertia(dev), ctrl.cfg, ctrl.wheel_target, ctrl.pid.params, lead_s=0.0,
                            mo=fresh(n, torque_per_amp(dev), 10.0, D, dt, lp))
        worst[lp] = modes(model)[0]
    assert worst[None].growth_per_s > 100 and worst[None].frequency_hz == pytest.approx(500.0, abs=1.0)
    assert worst[200.0].growth_per_s < 0.05
    run = Scenario().with_(wheel_speed_rpm=2000.0, inertia_ratio=1.5, duration_s=4.0)
    with monkeypatch.context() as m:       # the design would refuse it: forced, as a user's file could not
        m.setattr(mo_mod, "design", lambda *a, **k: (mo_mod.Design(10.0, None, D, *[0.0] * 9), []))
        bad = run_session(dev, run, tmp_path / "none", config=_cfg(dev, "model"), csv=False).summary
    good = run_session(dev, run, tmp_path / "lp", config=_cfg(dev, "model", bw=10.0, lp=200.0), csv=False).summary
    assert bad["status"] != "ok"
    assert good["status"] == "ok", good["message"]
    assert good["rendering"]["judges"]["true_torque"]["in_band_error"] < 0.02


@pytest.mark.parametrize("f_hz", [1.0, 2.0])
def test_the_models_rendering_error_with_the_observer_is_the_benchs(tmp_path, f_hz):
    """:func:`rendering_error` with the observer in the tick and the F/T sampling the hand (the
    closed loop's sampled hand input) against the bench's in-band error (prototype, 1000 rpm, I_t,
    an eq. 9 motion at 1 and 2 Hz, the torque loop off), within 0.5 points."""
    dev, sc, ctrl = _point("prototype", 1000.0, 1.0)
    n = dev.tree.n_motors
    D = gyro_delay_ticks(ctrl.cfg)
    axis = (2.0, 1.0, -2.0)
    model = closed_loop(dev, sc.inertia(dev), ctrl.cfg, ctrl.wheel_target, ctrl.pid.params, lead_s=0.0,
                        mo=fresh(n, torque_per_amp(dev), 10.0, D, ctrl.dt, 100.0))
    predicted = rendering_error(model, sc.inertia(dev), [f_hz], axis=axis)[0]
    run = Scenario().with_(wheel_speed_rpm=1000.0, inertia_ratio=1.0, duration_s=4.0,
                           motion=AxisSine(axis=axis, amplitude_rad=np.radians(10.0 / f_hz), frequency_hz=f_hz))
    s = run_session(dev, run, tmp_path / "run", config=_cfg(dev, "model", bw=10.0, lp=100.0), csv=False).summary
    assert s["status"] == "ok", s["message"]
    assert s["rendering"]["judges"]["true_torque"]["in_band_error"] == pytest.approx(predicted, abs=0.005)


def test_auto_keeps_the_rate_filter_where_the_model_says_the_observer_grows():
    """The DGG at 1000 rpm: every observer leaves its nutation-frequency mode growing (+4.5 to +11/s
    at 33 Hz, the rate filter's is neutral): auto keeps the filter and says why; kind: model refuses."""
    dev, sc, ctrl = _point("dgg", 1000.0, 1.5)
    cfg = _cfg(dev, "auto")
    c = BenchController(dev, sc.inertia(dev), cfg, wheel_speed_rad_s=1000 * np.pi / 30)
    assert not c.model_observer_on and "as damped as the rate filter" in c.estimator_note
    with pytest.raises(IgenError, match="kind: model"):
        BenchController(dev, sc.inertia(dev), _cfg(dev, "model"), wheel_speed_rad_s=1000 * np.pi / 30)


def test_auto_takes_the_observer_where_it_renders_better_and_the_lead_goes():
    dev, sc, _ = _point("prototype", 0.0, 0.5)
    c = BenchController(dev, sc.inertia(dev), _cfg(dev, "auto"), wheel_speed_rad_s=0.0)
    d = c.observer_design
    assert c.model_observer_on and d is not None
    assert d.score < d.filter_score and d.growth_per_s <= max(d.filter_growth_per_s, 0) + 0.01
    assert c.omega_lead_s == 0.0


def test_where_there_is_no_observer():
    dev = load_device("prototype")
    Ia = Scenario().with_(inertia_ratio=0.5).inertia(dev)
    for kind, ft, why in (("rate-filter", "sim", "kind: rate-filter"), ("auto", "none", "no F/T"),
                          ("auto", "netft", "real F/T")):
        cfg = _cfg(dev, kind)
        cfg["ft"] = {**cfg["ft"], "backend": ft}
        state, note, design = mo_mod.for_run(dev, Ia, cfg, np.zeros(4), np.zeros((5, 4)), 0.0, *EQ9)
        assert state[0] == 0.0 and design is None and why in note
    state, note, _ = mo_mod.for_run(dev, Ia, _cfg(dev), np.zeros(4), np.zeros((5, 4)), 0.0, *EQ9,
                                   mode="trajectory")
    assert state[0] == 0.0 and "model check" in note
    cfg = _cfg(dev, "model")
    cfg["ft"] = {**cfg["ft"], "backend": "none"}
    with pytest.raises(IgenError, match="needs the F/T"):
        mo_mod.for_run(dev, Ia, cfg, np.zeros(4), np.zeros((5, 4)), 0.0, *EQ9)
    with pytest.raises(IgenError, match="does not fit"):
        fresh(4, None, 5.0, mo_mod.MAX_DELAY_TICKS, 1e-3)


def test_the_linearised_tick_holds_the_gyros_delay_for_any_length():
    """The observer's past estimates in the linearised tick: as many as the gyro's delay, none at 0
    (one more would shift every later state: a spurious mode, six rows of eq. 7's torque)."""
    dev, sc, ctrl = _point("prototype", 1000.0, 1.0)
    n = dev.tree.n_motors
    base = closed_loop(dev, sc.inertia(dev), ctrl.cfg, ctrl.wheel_target, ctrl.pid.params, lead_s=0.0)
    for D in (0, 1, 3):
        model = closed_loop(dev, sc.inertia(dev), ctrl.cfg, ctrl.wheel_target, ctrl.pid.params, lead_s=0.0,
                            mo=fresh(n, torque_per_amp(dev), 10.0, D, ctrl.dt, 100.0))
        assert model.torque_des.shape[0] == 3
        assert model.A.shape[0] == base.A.shape[0] + 9 + 3 * D + n      # Omega_hat, its derivative, beta, D past, torques
        assert modes(model)[0].growth_per_s < 0.05


def test_a_gyro_later_than_the_line_keeps_the_rate_filter_or_is_refused_where_set(tmp_path):
    dev = load_device("prototype")
    Ia = Scenario().with_(inertia_ratio=0.5).inertia(dev)
    cfg = _cfg(dev, "auto")
    cfg["sensing_delay_ms"] = 300.0
    state, note, design = mo_mod.for_run(dev, Ia, cfg, np.zeros(4), np.zeros((5, 4)), 0.0, *EQ9)
    assert state[0] == 0.0 and design is None and "ticks late" in note
    p = tmp_path / "late.yaml"
    from pathlib import Path
    # late through the DLPF (18.6 ms at 5 Hz: 372 ticks at 20 kHz); the line itself is bounded
    # (bench.sensing_delay_ms <= 10 ms and 50 ticks)
    p.write_text(Path(dev.path).read_text() + "\nbench:\n  sensing_delay_ms: 1\n  loop_rate_hz: 20000\n"
                                              "  imu: {dlpf_hz: 5}\n  estimator: {kind: model}\n")
    late = load_device(str(p))
    with pytest.raises(IgenError, match=r"late.yaml:\d+:\d+: .*ticks late"):
        mo_mod.for_run(late, Ia, bench_config(late, "sim"), np.zeros(4), np.zeros((5, 4)), 0.0, *EQ9)


def test_a_design_is_cached_by_everything_it_reads():
    dev, sc, ctrl = _point("prototype", 0.0, 0.5)
    args = (dev, sc.inertia(dev), ctrl.cfg, ctrl.wheel_target, ctrl.pid.params, 0.0, _spectrum(sc.inertia(dev)))
    mo_mod._DESIGNS.clear()
    first, tried = mo_mod.design(*args)
    assert len(mo_mod._DESIGNS) == 1
    again, _ = mo_mod.design(*args)
    assert again == first == mo_mod._design(*args, mo_mod.BANDWIDTH_CHOICES_HZ, mo_mod.LOW_PASS_CHOICES_HZ)[0]
    mo_mod.design(dev, sc.inertia(dev) * 1.01, *args[2:])                       # another point: designed anew
    mo_mod.design(*args[:2], {**ctrl.cfg, "sensing_delay_ms": 2.0}, *args[3:])  # another sensor chain
    mo_mod.design(*args[:6], _spectrum(sc.inertia(dev), 1.0))                   # another motion
    assert len(mo_mod._DESIGNS) == 4


def test_the_estimator_option(tmp_path):
    """``igen run --estimator``: the kind the summary reports; ``model`` where the design finds no
    observer is refused at the option (exit 1, the figures), never a traceback."""
    import json

    from click.testing import CliRunner

    from igen_cli.commands.main import cli
    run = CliRunner()
    res = run.invoke(cli, ["run", "prototype", "--wheel-rpm", "0", "--inertia-ratio", "0.5", "--duration", "0.5",
                           "--estimator", "rate-filter", "--json", "--out", str(tmp_path / "rf")])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["estimator"]["kind"] == "rate-filter"
    res = run.invoke(cli, ["run", "dgg", "--wheel-rpm", "1000", "--inertia-ratio", "1.5", "--duration", "0.5",
                           "--estimator", "model", "--out", str(tmp_path / "m")])
    assert res.exit_code == 1 and "--estimator: model: none of" in res.output and "Traceback" not in res.output
    res = run.invoke(cli, ["run", "dgg", "--estimator", "kalman", "--duration", "0.5"])
    assert res.exit_code == 2 and "--estimator" in res.output
    res = run.invoke(cli, ["run", "prototype", "--wheel-rpm", "0", "--inertia-ratio", "0.5", "--duration", "0.5",
                           "--estimator", "model", "--tolerance", "4,12", "--json", "--out", str(tmp_path / "tol")])
    scored = json.loads(res.stdout)["estimator"]["model_observer"]["scored_on_tolerance"]
    assert scored == {"in_band_error": pytest.approx(0.04), "full_band_error": pytest.approx(0.12)}   # the run's


def test_the_motions_spectrum_is_its_power_and_a_still_one_is_floored():
    """:func:`torque_spectrum` integrates to eq. (7)'s mean square (Welch alone leaves out 15 % of a
    0.4 Hz sine's), reads at least 10 s of a short run's motion, and a still motion's prediction is
    floored like the judge's reference (no division by zero)."""
    from igen_cli.control.rate_loop import predicted_errors
    from igen_cli.control.sensors import measurement_noise
    from igen_cli.model.rendering import desired_torque
    dev, sc, ctrl = _point("prototype", 0.0, 0.5)
    Ia = sc.inertia(dev)
    f, S = _spectrum(Ia, duration_s=20.0)
    t = np.arange(0.0, 20.0, 1e-3)
    tau = desired_torque(Ia, *AxisSine()(t))
    assert np.real(np.trace(S, axis1=1, axis2=2)).sum() * (f[1] - f[0]) == pytest.approx(np.mean(np.sum(tau ** 2, 1)))
    assert _spectrum(Ia, duration_s=0.1).f_hz[1] <= 1 / 8.0          # >= 8 s segments, not 0.1 s
    still = torque_spectrum(Ia, lambda t: (np.zeros((np.size(t), 3)),) * 2, 2.0, 1000.0)
    model = closed_loop(dev, Ia, ctrl.cfg, ctrl.wheel_target, ctrl.pid.params, lead_s=ctrl.omega_lead_s)
    e = predicted_errors(model, Ia, still, measurement_noise(dev, ctrl.cfg, False))
    assert all(np.isfinite(e)) and max(e) < 1.0      # the noise over the 1 mN m floor


def test_the_noise_the_linearised_loop_passes_is_the_benchs_full_band(tmp_path, monkeypatch):
    """:func:`noise_rms` with the sensors' datasheet noise (``control.sensors``) predicts the bench's
    full-band error where noise makes it (the prototype at 0 rpm x0.5 along eq. 9, 10 s, no low-pass:
    the 5 Hz observer ~2.3 %, the 20 Hz one ~7.5 %, measured 2.3 / 7.5 % at 30 s); within 25 %."""
    from igen_cli.control.rate_loop import predicted_errors
    from igen_cli.control.sensors import measurement_noise
    dev, sc, ctrl = _point("prototype", 0.0, 0.5)
    Ia = sc.inertia(dev)
    D = gyro_delay_ticks(ctrl.cfg)
    run = Scenario().with_(wheel_speed_rpm=0.0, inertia_ratio=0.5, duration_s=10.0)
    spectrum = _spectrum(Ia, duration_s=10.0)
    got = {}
    for bw in (5.0, 20.0):
        model = closed_loop(dev, Ia, ctrl.cfg, ctrl.wheel_target, ctrl.pid.params, lead_s=0.0,
                            mo=fresh(dev.tree.n_motors, torque_per_amp(dev), bw, D, ctrl.dt, None))
        noise = noise_rms(model, measurement_noise(dev, ctrl.cfg, True))
        predicted = predicted_errors(model, Ia, spectrum, measurement_noise(dev, ctrl.cfg, True))[1]
        with monkeypatch.context() as m:     # this observer, as no file can ask (no low-pass; the 20 Hz
            # one is predicted to render worse than the rate filter, which kind: model refuses)
            m.setattr(mo_mod, "design", lambda *a, bw=bw, **k: (mo_mod.Design(bw, None, D, *[0.0] * 9), []))
            s = run_session(dev, run, tmp_path / f"bw{bw:g}", config=_cfg(dev, "model"), csv=False).summary
        got[bw] = (predicted, s["rendering"]["judges"]["true_torque"]["full_band_error"], noise)
    for bw, (predicted, measured, noise) in got.items():
        assert predicted == pytest.approx(measured, rel=0.25), (bw, got)
    assert got[20.0][2] > 2.5 * got[5.0][2]          # the wider observer passes more of the gyro's noise


def test_a_jerky_motion_gets_the_observer_its_prediction_ranks_first(tmp_path):
    """The flywheels at 500 rpm x0.5 along a synthetic hand motion (``tests/_motions``, 8 s): the
    design's choice scores below the 10 Hz observer with a 50 Hz low-pass (whose lag a jerky motion's
    full band pays), and the bench agrees: the choice renders with less error in band and over the
    whole band."""
    from _motions import vigorous_hand, write_igen_csv

    from igen_cli.sim.motion import SampledMotion
    dev, sc, ctrl = _point("flywheels", 500.0, 0.5)
    t, w = vigorous_hand(duration_s=8.5, rate_hz=200.0, seed=3, rms_rad_s=0.6)
    motion = SampledMotion.from_csv(write_igen_csv(tmp_path / "hand.csv", t, w))
    run = Scenario().with_(wheel_speed_rpm=500.0, inertia_ratio=0.5, duration_s=8.0, motion=motion)
    auto = run_session(dev, run, tmp_path / "auto", config=_cfg(dev, "auto"), csv=False)
    lagged = run_session(dev, run, tmp_path / "lp50", config=_cfg(dev, "model", bw=10.0, lp=50.0), csv=False)
    a, b = (r.summary["rendering"]["judges"]["true_torque"] for r in (auto, lagged))
    chosen = auto.summary["estimator"]["model_observer"]
    assert auto.summary["estimator"]["kind"] == "model" and chosen["low_pass_hz"] != 50.0, auto.summary["estimator"]
    assert a["in_band_error"] < b["in_band_error"] and a["full_band_error"] < b["full_band_error"], (a, b)
    other = lagged.summary["estimator"]["model_observer"]
    assert max(chosen["predicted_in_band_error"] / 0.10, chosen["predicted_full_band_error"] / 0.25) < \
        max(other["predicted_in_band_error"] / 0.10, other["predicted_full_band_error"] / 0.25)
