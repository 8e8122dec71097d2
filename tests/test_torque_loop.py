"""The F/T torque loop (igen_cli/control/torque_loop.py): the law's extra frame torque against the
numpy reference's eq. (5), the tick's arithmetic, the design's margins recomputed by python-control
through its own interconnection, and the model's verdict against the simulated bench (a loop it
calls marginal rings there at its phase crossover; one it passes corrects a plant that is not the
model)."""

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from igen_cli.bench.backends import bench_config
from igen_cli.bench.controller import BenchController
from igen_cli.bench.log import read_log
from igen_cli.bench.session import run_session
from igen_cli.commands.main import cli
from igen_cli.control import torque_loop
from igen_cli.control.estimator import estimate_lag_s
from igen_cli.control.rate_loop import closed_loop
from igen_cli.device import load_device
from igen_cli.errors import IgenError
from igen_cli.model import dynamics
from igen_cli.model.compiled.kernels import _add_frame_torque, _render_one_into
from igen_cli.model.fast import FastRenderer
from igen_cli.sim.scenario import Scenario


@pytest.mark.parametrize("name, steered", [("dgg", False), ("prototype", False), ("prototype", True),
                                            ("flywheels", False)])
def test_the_extra_frame_torque_is_what_eq5_gives_on_the_reference_model(name, steered):
    """q_ddot + M12^+ u: the numpy reference's inverse dynamics (eq. 5, 6) of the corrected
    accelerations give eq. (7)'s torque plus u on the frame and the kernel's motor torques (with the
    prototype's steering too: its null-space motion leaves the frame's torque alone)."""
    from igen_cli.control.steering import Steering

    dev = load_device(name)
    tree, n = dev.tree, dev.tree.n_motors
    Ia = 1.5 * dev.reference_inertia
    r = FastRenderer(tree, Ia, threshold=None, **(Steering.designed(dev).renderer_args() if steered else {}))
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, qd = rng.uniform(-0.6, 0.6, n), rng.normal(0, 3, n)
        om, dom, u = rng.normal(0, 2, 3), rng.normal(0, 5, 3), rng.normal(0, 0.02, 3)
        out = np.empty(3 * n + 10)
        _render_one_into(r._ti, r._tf, q, om, qd, dom, r._buf, out)
        tau_des = out[2 * n:2 * n + 3].copy()
        _add_frame_torque(r._ti, r._tf, r._buf, u, out)
        tau = dynamics.inverse_dynamics(tree, q[None], om[None], qd[None], dom[None], out[None, :n])[0]
        np.testing.assert_allclose(tau[:3], tau_des + u, rtol=1e-9, atol=1e-12 * np.abs(tau_des).max())
        np.testing.assert_allclose(out[n:2 * n], tau[3:], rtol=1e-9, atol=1e-12)


def test_the_tick_tares_delays_integrates_and_clamps():
    dt = 1e-3
    tl = torque_loop.fresh(ki_per_s=10.0, limit_Nm=0.05, delay_ticks=2, dt=dt)      # no low-pass: LP(e) = e
    for x in (0.1, 0.3):                                   # calibration: the tare is their mean
        torque_loop.torque_loop_step(tl, 0, True, np.array([x, 0.0, 0.0]), np.zeros(3))
    np.testing.assert_allclose(tl[5:8], [0.2, 0, 0])
    assert np.all(tl[2:5] == 0.0)
    # the line holds every tick's tared reading: the calibration's (tared as the mean stood then:
    # 0.1 - 0.1, 0.3 - 0.2), then the rendering's
    line = [0.0, 0.1]
    u = 0.0
    for k in range(5):
        x = 0.2 + 0.01 * k
        torque_loop.torque_loop_step(tl, 2, True, np.array([x, 0.0, 0.0]), np.array([0.05, 0.0, 0.0]))
        line.append(x - 0.2)
        u += 10.0 * dt * (0.05 - line[-3])                 # the reading two ticks before this one
        assert tl[2] == pytest.approx(u, rel=1e-12)
    tl[2] = 0.049
    torque_loop.torque_loop_step(tl, 2, True, np.zeros(3) + 0.2, np.array([10.0, -10.0, 0.0]))
    assert tl[2] == 0.05 and tl[3] == -0.05                # clamped at the limit
    off = torque_loop.fresh()
    torque_loop.torque_loop_step(off, 0, True, np.ones(3), np.ones(3))
    torque_loop.torque_loop_step(off, 2, True, np.ones(3), np.ones(3))
    assert np.all(off[2:5] == 0.0)                         # k_i = 0: off
    untared = torque_loop.fresh(ki_per_s=10.0)
    torque_loop.torque_loop_step(untared, 2, True, np.ones(3), np.zeros(3))
    assert np.all(untared[2:5] == 0.0)                     # no F/T sample at rest: idle, never its offset
    with pytest.raises(IgenError, match="does not fit"):
        torque_loop.fresh(delay_ticks=torque_loop.MAX_DELAY_TICKS)


def _model(name="dgg", rpm=500.0, ratio=1.5, kind="rate-filter"):
    """The loop the torque loop is designed on, with the rate filter's estimate or the model
    observer's (igen_cli.control.model_observer: current, the F/T compared without delay)."""
    dev = load_device(name)
    Ia = ratio * dev.reference_inertia
    cfg = bench_config(dev, "sim")
    cfg["estimator"] = {"kind": kind}
    c = BenchController(dev, Ia, cfg, wheel_speed_rad_s=rpm * np.pi / 30)
    mo = c._mo if c.model_observer_on else None
    assert (mo is not None) == (kind == "model")
    model = closed_loop(dev, Ia, c.cfg, c.wheel_target, c.pid.params, lead_s=c.omega_lead_s, mo=mo)
    decay = 2 * np.pi * c.nutation.frequency_hz * c.nutation.damping_ratio if c.nutation.on else 0.0
    return model, 0 if mo is not None else int(round(estimate_lag_s(c.filter, c.cfg) / c.dt)), decay


@pytest.mark.parametrize("kind", ["rate-filter", "model"])
@pytest.mark.parametrize("crossover", [1.0, 3.0])
def test_the_gain_margin_is_the_gain_at_which_the_closed_loop_goes_unstable(crossover, kind):
    """A second route to python-control's margins: the gain margin (``stability_margins`` of each
    axis's frequency response) is the factor on ``k_i`` at which the loop closed on all three axes
    (its eigenvalues, :func:`closed_modes`) first grows; the crossover lies where it was asked."""
    from scipy.optimize import brentq

    model, D, decay = _model(kind=kind)
    d = torque_loop.design(model, crossover, delay_ticks=D, neutral_decay_per_s=decay)
    assert max(d.crossover_found_hz) == pytest.approx(crossover, rel=0.01)
    assert d.meets and d.growth_per_s < 0

    def growth(gain_db):
        return torque_loop.closed_modes(model, d.ki_per_s * 10 ** (gain_db / 20), D, crossover)[0]

    critical_db = brentq(growth, 0.0, 40.0, xtol=1e-3)
    # within 0.4 dB, and below: the per-axis view leaves out the axes' coupling, which costs the loop
    # closed on all three 0.12 dB (1 Hz) and 0.27 dB (3 Hz) of its margin
    assert critical_db == pytest.approx(min(d.gain_margin_db), abs=0.4)
    assert critical_db <= min(d.gain_margin_db) + 0.02
    assert torque_loop.design(model, crossover, delay_ticks=D, neutral_decay_per_s=decay, points=8000).gain_margin_db == \
        pytest.approx(d.gain_margin_db, abs=0.02)                   # the grid is fine enough


def test_the_open_loop_response_is_python_controls():
    """One solve a frequency for the three axes and both outputs (torque_loop.open_loop) against
    python-control's frequency_response of each part, the F/T line as z^-D."""
    import control

    model, D, _ = _model()
    w = 2 * np.pi * np.geomspace(0.01, 450.0, 40)
    r = torque_loop.open_loop(model, D, w)
    for axis in range(3):
        B = model.torque_in[:, axis:axis + 1]
        part = [np.squeeze(control.frequency_response(control.ss(model.A, B, C[axis:axis + 1], 0.0, model.dt), w).complex)
                for C in (model.torque_des, model.torque_hand)]
        ref = -(part[0] - np.exp(-1j * w * model.dt * D) * part[1])
        np.testing.assert_allclose(r[axis], ref, rtol=1e-9)


def _heavy(tmp_path):
    dev = load_device("dgg")
    p = tmp_path / "heavy.yaml"
    p.write_text(Path(dev.path).read_text().replace("inertia_kg_m2: [1.882e-3, 1.882e-3, 1.882e-3]",
                                                    "inertia_kg_m2: [2.26e-3, 2.26e-3, 2.26e-3]"))
    return load_device(str(p))


def _run(tmp_path, name, crossover, duration=10.0, plant=None, seed=0, kind="rate-filter"):
    dev = load_device("dgg")
    cfg = bench_config(dev, "sim")
    cfg["torque_loop"] = {**cfg["torque_loop"], "crossover_hz": crossover}
    cfg["estimator"] = {"kind": kind}
    r = run_session(dev, Scenario().with_(duration_s=duration, inertia_ratio=1.5), tmp_path / name, seed=seed,
                    config=cfg, csv=False, plant=plant)
    return r


def test_the_loop_corrects_a_plant_heavier_than_its_model(tmp_path):
    """DGG at 500 rpm, 1.5 I_t, its frame 20 % heavier than the device file says: eq. 8 alone renders
    ~11 % off in band (rendering-error); the loop at 3 Hz brings it within 3 %, the correction's rms
    the model's error (~11 % of eq. 7's torque)."""
    heavy = _heavy(tmp_path)
    off = _run(tmp_path, "off", None, plant=heavy).summary
    on = _run(tmp_path, "on", 3.0, plant=heavy).summary
    assert off["status"] == "rendering-error"
    assert off["rendering"]["judges"]["true_torque"]["in_band_error"] > 0.08
    assert on["status"] == "ok", on["message"]
    assert on["rendering"]["judges"]["true_torque"]["in_band_error"] < 0.03
    tl = on["bench"]["torque_loop"]
    assert tl["on"] and tl["meets_margins"] and 0.07 < tl["correction_rms_of_prescribed"] < 0.15
    assert off["bench"]["torque_loop"] == {"on": False, "chosen_by": "off"}


def test_a_loop_the_model_calls_marginal_rings_on_the_bench_at_its_phase_crossover(tmp_path, monkeypatch):
    """Forced past the margins (crossover 40 Hz: the model's gain margin ~0 dB, a growing mode), the
    bench's correction oscillates at the model's phase crossover and the verdict fails; 10 Hz (10
    dB, 62 deg) holds."""
    monkeypatch.setattr(torque_loop.Design, "meets", property(lambda self: True))
    bad = _run(tmp_path, "bad", 40.0, duration=3.0)
    good = _run(tmp_path, "good", 10.0, duration=3.0)
    tb, tg = bad.summary["bench"]["torque_loop"], good.summary["bench"]["torque_loop"]
    assert min(tb["gain_margin_db"]) < 1.0 and tb["growth_per_s"] > 0
    assert min(tg["gain_margin_db"]) > 6.0 and tg["growth_per_s"] < 0
    assert bad.summary["status"] == "rendering-error"
    assert good.summary["status"] == "ok"
    cols, data = read_log(bad.out_dir / "log")
    u = data[data[:, 1] == 2, cols.index("tau_loop_x")][-1000:]
    spec = np.abs(np.fft.rfft((u - u.mean()) * np.hanning(u.size)))
    f = np.fft.rfftfreq(u.size, bad.config["loop_rate_hz"] ** -1)
    wpc = [w for w in tb["phase_crossover_hz"] if np.isfinite(w)]
    assert f[np.argmax(spec[1:]) + 1] == pytest.approx(min(wpc), rel=0.1)


def test_a_design_without_margins_is_refused_with_its_figures():
    dev = load_device("dgg")
    cfg = bench_config(dev, "sim")
    cfg["torque_loop"] = {**cfg["torque_loop"], "crossover_hz": 60.0}
    with pytest.raises(IgenError, match=r"bench.torque_loop.crossover_hz: 60 Hz leaves .* dB of gain margin"):
        BenchController(dev, 1.5 * dev.reference_inertia, cfg, wheel_speed_rad_s=500 * np.pi / 30)


def test_the_loop_needs_the_ft_sensor_and_says_where(tmp_path):
    dev = load_device("dgg")
    p = tmp_path / "noft.yaml"
    p.write_text(Path(dev.path).read_text() + "\nbench:\n  ft: {backend: none}\n  torque_loop: {crossover_hz: 2}\n")
    noft = load_device(str(p))
    with pytest.raises(IgenError, match=r"noft.yaml:\d+:\d+: bench.torque_loop.crossover_hz: .*F/T"):
        BenchController(noft, dev.reference_inertia, bench_config(noft), wheel_speed_rad_s=50.0)
    cfg = bench_config(noft)
    cfg["torque_loop"] = {**cfg["torque_loop"], "crossover_hz": "auto"}
    c = BenchController(noft, dev.reference_inertia, cfg, wheel_speed_rad_s=50.0)
    assert c.torque_loop is None and "no F/T" in c.torque_loop_note
    hw = bench_config(dev)
    hw["ft"] = {**hw["ft"], "backend": "netft"}
    c = BenchController(dev, dev.reference_inertia, hw, wheel_speed_rad_s=50.0)
    assert c.torque_loop is None and "real F/T" in c.torque_loop_note     # auto: never on an uncalibrated frame
    run = CliRunner()
    for bad in ("0", "500", "-1", "nan", "fast"):
        res = run.invoke(cli, ["run", "dgg", "--torque-loop-hz", bad, "--duration", "1"])
        assert res.exit_code == 2 and "--torque-loop-hz" in res.output and "(0, 500) Hz" in res.output, bad
    res = run.invoke(cli, ["run", "dgg", "--torque-loop-hz", "60", "--duration", "1", "--out", str(tmp_path / "r")])
    assert res.exit_code == 1 and "--torque-loop-hz: 60 Hz leaves the F/T torque loop" in res.output


def test_igen_run_reports_the_loop(tmp_path):
    res = CliRunner().invoke(cli, ["run", "dgg", "--inertia-ratio", "1.5", "--duration", "2", "--torque-loop-hz", "3",
                                   "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    assert "F/T torque loop" in res.output and "crossover 3 Hz" in res.output


def test_igen_tune_designs_the_loop_a_run_takes(tmp_path):
    """igen tune reports the torque loop by the bench's own rule (control.torque_loop.for_run): the DGG's
    at 3 Hz with its margins; the prototype at 500 rpm none (its nutation mode at 1.27 Hz weakly damped: the
    correction would walk the gimbals' orbit)."""
    res = CliRunner().invoke(cli, ["tune", "dgg", "--use-washout", "--out", str(tmp_path / "d.yaml")])
    assert res.exit_code == 0, res.output
    assert "F/T torque loop: crossover 3 Hz" in res.output
    # off a terminal (CliRunner) the progress is each stage once, as a line
    assert "tuning: reference trajectory\n" in res.stderr and res.stderr.count("tuning: loop gimbal1\n") == 1
    dev = load_device("prototype")
    c = BenchController(dev, dev.reference_inertia, bench_config(dev, "sim"), wheel_speed_rad_s=500 * np.pi / 30)
    assert c.torque_loop is None and "1.27 Hz is only weakly damped" in c.torque_loop_note


@pytest.mark.parametrize("name, rpm, on, why", [
    ("prototype", 0.0, False, "nothing to hold it"),       # no wheel momentum: the neutral orbit
    ("prototype", 1000.0, False, "only weakly damped"),     # the damper capped inside the band
    ("dgg", 0.0, False, "nothing to hold it"),
    ("dgg", 1000.0, True, "meets the margins"),             # a damper at full strength holds the orbit
    ("flywheels", 0.0, True, "meets the margins"),          # no gimbals, no orbit
])
def test_auto_stays_off_where_the_gimbals_orbit_has_nothing_to_hold_it(name, rpm, on, why):
    """The 600-s map with the loop on everywhere: the prototype at 0 rpm reached gimbal 2's range
    after 9-158 s, at 1000 rpm after 236-560 s, the DGG at 0 rpm its gimbal speed limit after
    17-40 s; where auto keeps it (the DGG spinning, the flywheel concept) every point held."""
    dev = load_device(name)
    c = BenchController(dev, dev.reference_inertia, bench_config(dev, "sim"), wheel_speed_rad_s=rpm * np.pi / 30)
    assert (c.torque_loop is not None) == on and why in c.torque_loop_note
