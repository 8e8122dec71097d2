"""igen tune: plants, PID discretization and margins, the washout, and the command."""

import json
import math
import shutil
import warnings

import control
import numpy as np
import pytest
from click.testing import CliRunner
from numpy.testing import assert_allclose

from _devices import untuned_text
from igen_cli.commands.main import cli
from igen_cli.device import load_device
from igen_cli.control.plant import MotorPlant
from igen_cli.sim.scenario import Scenario
from igen_cli.sim.simulate import simulate
from igen_cli.control.loop_design import discretize, loop_transfer_function
from igen_cli.control.pid import DiscretePID, PIDGains
from igen_cli.control.washout import BUTTERWORTH as BUTTER
from igen_cli.control.washout import MotorWashout, Washout, default_washout
from igen_cli.control.washout_design import rendered_inertia
from igen_cli.report.tuning_yaml import write_section

# One pytest-xdist worker runs this whole file (``--dist loadgroup``, pyproject.toml): the module-
# scoped ``igen tune`` designs (``tuned``, ``spinning``) are made once, not once in each worker that
# gets some of its tests.
pytestmark = pytest.mark.xdist_group("tune")


def inertia_plant(J=2e-3, b=0.5, drive="current"):
    """A pure inertia: joint torque b * u, no load variation."""
    return MotorPlant("m", drive, b, 1.0, 1e-3, 1.0, 1.0, 0.0, J, J, J, (0.0,), (0.0,), 10.0, 24.0)


# ---------------------------------------------------------------------------------------------- plant + PD


def test_pure_inertia_under_pd_has_the_analytic_poles():
    J, b, kp, kd = 2e-3, 0.5, 40.0, 0.3
    plant = inertia_plant(J, b)
    pd = PIDGains(kp, 0.0, kd, 1e-9, 1e-3, math.inf)
    T = control.feedback(pd.continuous() * plant.transfer_function(), 1)
    wn, zeta = math.sqrt(b * kp / J), b * kd / (2 * math.sqrt(J * b * kp))
    slow = sorted(T.poles(), key=abs)[:2]                  # the filter pole is far away
    expected = np.roots([1, 2 * zeta * wn, wn * wn])
    assert_allclose(sorted(slow, key=lambda p: p.imag), sorted(expected, key=lambda p: p.imag), rtol=1e-5)
    # and the discrete loop at a fast rate maps them through z = exp(s Ts)
    Ts = 1e-5
    pdd = PIDGains(kp, 0.0, kd, 1e-6, Ts, math.inf)
    Tz = control.feedback(loop_transfer_function(pdd, discretize(plant, J, Ts, 0.0)), 1)
    s_poles = np.log(Tz.poles().astype(complex)) / Ts
    near = [p for p in s_poles if 1e-3 * wn < abs(p) < 5 * wn]   # drop the PD's cancelled integrator (z = 1)
    assert_allclose(sorted(near, key=lambda p: p.imag), sorted(expected, key=lambda p: p.imag), rtol=2e-3)


def test_zoh_of_an_inertia_and_the_delay_samples():
    J, b, Ts = 2e-3, 0.5, 1e-3
    dp = discretize(inertia_plant(J, b), J, Ts, 2e-3)
    # ZOH of b/(J s^2) is b Ts^2 (z + 1) / (2 J (z - 1)^2); the 2 ms delay is z^-2
    z = np.exp(1j * 2 * np.pi * np.array([1.0, 10.0, 100.0]) * Ts)
    exact = b * Ts ** 2 * (z + 1) / (2 * J * (z - 1) ** 2) * z ** -2
    assert_allclose(dp.transfer_function()(z), exact, rtol=1e-9)


def test_discrete_pid_runs_its_transfer_function_and_clamps():
    g = PIDGains(3.0, 20.0, 0.05, 2e-3, 1e-3, math.inf)
    e = np.random.default_rng(1).normal(size=300)
    pid = DiscretePID(g)
    u = np.array([pid.step(x) for x in e])
    ref = control.forced_response(g.transfer_function(), T=np.arange(e.size) * 1e-3, U=e).outputs
    assert_allclose(u, np.squeeze(ref), atol=1e-9)
    # saturated: the output never passes the limit and the integrator stops growing (anti-windup)
    clamp = DiscretePID(PIDGains(3.0, 20.0, 0.05, 2e-3, 1e-3, 1.0))
    out = [clamp.step(1.0) for _ in range(2000)]
    assert max(out) == 1.0 and clamp.integral < 1.0


# ---------------------------------------------------------------------------------------------- washout


@pytest.mark.parametrize("kind,order", [("angle", 1), ("angle", 2), ("speed", 1), ("speed", 2)])
def test_washout_frequency_response_is_its_transfer_function(kind, order):
    f = MotorWashout("m", kind, order, 0.3, 0.6)
    freqs = np.geomspace(0.01, 30, 50)
    tf = f.transfer_function()
    assert_allclose(f.response(freqs), tf(2j * np.pi * freqs), rtol=1e-12)
    # time domain: q_ddot = q_ddot_r + restoring(q, q_dot) filters the rendering motion by H
    from scipy.integrate import solve_ivp
    wash = Washout(("m",), {"m": f})
    fr, A = 0.5, 1.0
    w = 2 * np.pi * fr
    if kind == "angle":      # rendering angle A sin(w t): q_ddot_r = -A w^2 sin(w t)
        rhs = lambda t, y: [y[1], -A * w * w * np.sin(w * t) + wash.restoring(y[0], y[1], t)[0]]  # noqa: E731
        y0, pick = [0.0, A * w], 0
    else:                    # rendering speed A sin(w t): q_ddot_r = A w cos(w t)
        rhs = lambda t, y: [y[1], A * w * np.cos(w * t) + wash.restoring(y[0], y[1], t)[0]]  # noqa: E731
        y0, pick = [0.0, 0.0], 1
    t = np.linspace(30, 40, 2001)
    sol = solve_ivp(rhs, (0, 40), y0, t_eval=t, rtol=1e-10, atol=1e-12)
    x = sol.y[pick]
    H = f.response(fr)
    model = A * np.abs(H) * np.sin(w * t + np.angle(H))
    assert_allclose(x, model, atol=2e-4 * A)


def test_wheel_order_two_with_speed_needs_time():
    f = MotorWashout("w", "speed", 2, 0.2, nominal_rad_s=10.0)
    wash = Washout(("w",), {"w": f})
    with pytest.raises(Exception, match="needs the time"):
        wash.restoring([0.0], [0.0])
    assert wash.restoring([2.0], [10.0], t=0.2)[0] == pytest.approx(0.0)


def test_rendered_inertia_limits(prototype_like):
    Ia = 1.5 * np.eye(3) * 7e-3
    f = np.array([1e-4, 1e4])
    n = prototype_like.n_motors
    low = rendered_inertia(prototype_like, Ia, np.zeros((2, n)), f)
    high = rendered_inertia(prototype_like, Ia, np.ones((2, n)), f)
    assert_allclose(low.inertia[0].real, low.locked, atol=1e-15)     # own inertia below the cutoff
    assert_allclose(high.inertia[1].real, Ia, atol=1e-12)            # I_a above it


def test_simulate_with_washout_checks_the_modified_law():
    dev = load_device("prototype")
    sc = Scenario().with_(inertia_ratio=2.5, wheel_speed_rpm=0.0, duration_s=1.0)
    bare = simulate(dev, sc)
    wo = simulate(dev, sc, washout=default_washout(dev, sc, 1.0), replay=True)
    assert wo.washout is not None and bare.washout is None
    assert wo.residuals["rendering"] < 1e-9 and wo.replay["omega_error"] < 1e-6
    assert wo.residuals["washout_torque_deviation"] > 0.05   # it does change what the user feels
    assert np.abs(wo.q[:, 1]).max() < np.abs(bare.q[:, 1]).max()


# ---------------------------------------------------------------------------------------------- command


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """igen tune on a copy of the prototype: the paper's motion at 0.5, 1.5 and 2.5 I_t, wheels at rest."""
    tmp = tmp_path_factory.mktemp("tune")
    src = tmp / "proto-untuned.yaml"                       # the built-in without the tuning it ships
    src.write_text(untuned_text("prototype"))
    dev = tmp / "proto.yaml"
    shutil.copy(src, dev)
    res = CliRunner().invoke(cli, ["tune", str(dev), "--inertia-ratio", "0.5", "--check-ratio", "1.5",
                                   "--check-ratio", "2.5", "--wheel-rpm", "0", "--duration", "1.0",
                                   "--write", "--json", "--plot", "--plot-dir", str(tmp / "plots")])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout), dev, src


def test_plots_are_written(tuned):
    report, _, _ = tuned
    from pathlib import Path
    names = sorted(Path(p).name for p in report["plots"])
    assert names == ["bode.png", "inertia.png", "step.png"]
    assert all(Path(p).stat().st_size > 10_000 for p in report["plots"])


def test_reported_margins_are_reproduced_by_python_control(tuned):
    report, _, _ = tuned
    delay = report["sensing_delay_ms"] * 1e-3
    for m, r in report["motors"].items():
        c, p = r["controller"], r["plant"]
        assert set(c) >= {"kp", "ki", "kd", "derivative_filter_s", "sample_time_s"}
        Ts, Tf = c["sample_time_s"], c["derivative_filter_s"]
        z = control.tf([1, 0], [1], Ts)
        C = c["kp"] + c["ki"] * Ts * z / (z - 1) + c["kd"] * (z - 1) / ((Tf + Ts) * z - Tf)
        for which in ("worst", "nominal"):
            mg = r["margins"][which]
            J = mg["joint_inertia_kg_m2"]
            P = control.c2d(control.tf([p["torque_gain_Nm_per_A"]], [J, 0, 0]), Ts, "zoh")
            L = C * P * z ** -round(delay / Ts)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                gm, pm, _, _, wc, _ = control.stability_margins(L)
            assert 20 * np.log10(gm) == pytest.approx(mg["gain_margin_db"], rel=1e-4), (m, which)
            assert pm == pytest.approx(mg["phase_margin_deg"], rel=1e-4), (m, which)
            assert wc / 2 / np.pi == pytest.approx(mg["crossover_hz"], rel=1e-4), (m, which)
            assert np.all(np.abs(control.feedback(L, 1).poles()) < 1)
        worst = r["margins"]["worst"]
        assert worst["phase_margin_deg"] >= 45 - 1e-6 and abs(worst["gain_margin_db"]) >= 6 - 1e-6
        assert r["tracking"]["max_command"] <= c["output_limit"]
    assert report["success"]


def test_washout_keeps_the_paper_experiments_inside_the_limits(tuned):
    report, _, _ = tuned
    sel = report["washout_selection"]
    assert sel["feasible"]
    assert [p["inertia_ratio"] for p in sel["peaks"]] == [0.5, 1.5, 2.5]
    for p in sel["peaks"]:
        assert p["status"] == "ok"
        for m, v in p["motors"].items():
            assert v["utilisation"] <= 1.0
            assert v["max_speed_rpm"] <= 0.9 * v["speed_limit_rpm"]
            if v["range_deg"] is not None:
                assert v["max_excursion_deg"] <= 0.9 * v["range_deg"] + 1e-9
    assert {"order", "cutoff_hz"} <= set(report["motors"]["gimbal2"]["washout"])
    assert "band_hz" in report["rendered_inertia"]


def test_write_keeps_the_file_and_simulate_uses_it(tuned, tmp_path):
    report, dev, src = tuned
    original, written = open(src).read(), dev.read_text()
    head = original.rstrip("\n")
    assert written.startswith(head) and "\ntuning:\n" in written
    wo = Washout.from_device(load_device(str(dev)))
    assert wo.filters["gimbal2"].cutoff_hz == pytest.approx(report["motors"]["gimbal2"]["washout"]["cutoff_hz"],
                                                            rel=1e-6)
    res = CliRunner().invoke(cli, ["simulate", str(dev), "--washout", "--inertia-ratio", "2.5", "--wheel-rpm", "0",
                                   "--duration", "0.5", "--out", str(tmp_path / "o"), "--json"])
    # 21: the washout-modified torque is outside the rendering verdict's tolerance (reported, not this test's subject)
    assert res.exit_code in (0, 21), res.output
    assert json.loads(res.stdout)["washout"]["gimbal2"]["order"] == 2


def test_write_section_touches_only_its_block():
    """ruamel.yaml's round trip: the comments around the section, the other keys and their order stay."""
    text = "a: 1  # one\n# about tuning\ntuning:\n  # old header\n  old: 1\n\n# about bench\nbench:\n  x: [2, 3]\n"
    out = write_section(text, "tuning", {"new": 2.5, "m": {"k": [1.0, None]}}, ["new header"])
    assert out == ("a: 1  # one\n# about tuning\ntuning:\n  # new header\n  new: 2.5\n  m:\n    k: [1.0, null]\n"
                   "\n# about bench\nbench:\n  x: [2, 3]\n")
    assert write_section("a: 1\n", "tuning", {"n": 1}) == "a: 1\n\ntuning:\n  n: 1\n"
    again = write_section(out, "tuning", {"n": 1})                 # a re-write replaces, never appends
    assert again.count("tuning:") == 1 and "old" not in again and "# about bench" in again


@pytest.mark.parametrize("name", ["prototype", "dgg", "flywheels", "dgg-tree"])
def test_write_section_keeps_a_device_file_and_is_idempotent(name):
    from igen_cli.device import builtin_devices
    text = untuned_text(name) if name != "dgg-tree" else builtin_devices()[name].read_text()
    section = {"loop_rate_hz": 1000.0, "scenario": "paper-fig3", "inertia_band_hz": [0.0377, 17.66],
               "motors": {"m": {"drive": "current", "controller": {"kp": 78.72, "derivative_filter_s": 4.46e-4}}}}
    once = write_section(text, "tuning", section, ["header"])
    assert once.startswith(text + "\ntuning:\n  # header\n  loop_rate_hz: 1000.0\n")
    assert write_section(once, "tuning", section, ["header"]) == once          # a re-write changes nothing


def test_write_section_keeps_the_files_indentation():
    text = "device:\n    name: x\n    list:\n      - 1\n      - 2\n"
    out = write_section(text, "tuning", {"a": {"b": 1}})
    assert out == text + "\ntuning:\n    a:\n        b: 1\n"
    assert write_section(out, "tuning", {"a": {"b": 2}}) == text + "\ntuning:\n    a:\n        b: 2\n"


def test_errors_are_clear(tmp_path):
    untuned = tmp_path / "untuned.yaml"
    untuned.write_text(untuned_text("prototype"))
    r = CliRunner().invoke(cli, ["simulate", str(untuned), "--washout", "--duration", "0.1", "--out", str(tmp_path)])
    assert r.exit_code == 1 and "no tuning: section" in r.output
    r = CliRunner().invoke(cli, ["tune", "dgg-tree"])      # a device without a motors: section
    assert r.exit_code == 1 and "no motors: section" in r.output
    bad = tmp_path / "bad.yaml"
    bad.write_text(untuned_text("prototype")
                   + "tuning:\n  motors:\n    gimbal1:\n      washout: {order: 3, cutoff_hz: 1}\n")
    r = CliRunner().invoke(cli, ["simulate", str(bad), "--washout", "--out", str(tmp_path)])
    assert r.exit_code == 1 and "tuning.motors.gimbal1.washout.order: must be <= 2" in r.output
    r = CliRunner().invoke(cli, ["tune", "prototype", "--delay-ms", "-1"])
    assert r.exit_code == 2 and "delay-ms" in r.output


# ---------------------------------------------------------------------------------------------- loop start


def _ramp_reference(speed=50.0, accel=0.0, seconds=0.3, Ts=1e-3):
    """A one-motor reference already moving: ``q = speed t + accel t^2 / 2``, no load torque."""
    from igen_cli.control.loop_design import Reference
    t = np.arange(0.0, seconds, Ts)
    col = lambda x: np.asarray(x, float).reshape(-1, 1) * np.ones((t.size, 1))  # noqa: E731
    J = 2e-3
    ddq = col(accel)
    zero3 = np.zeros((t.size, 3))
    return Reference(t, col(speed * t + 0.5 * accel * t * t), col(speed + accel * t), ddq, J * ddq,
                     zero3, zero3, zero3, zero3, None)


@pytest.mark.parametrize("accel", [0.0, 300.0])
def test_loop_starts_in_steady_state_on_a_moving_reference(accel):
    from igen_cli.control.loop_design import simulate_loop
    plant = inertia_plant(J=2e-3, b=0.5)
    g = PIDGains(48.0, 320.0, 1.25, 4e-4, 1e-3, 6.0)
    ref = _ramp_reference(accel=accel)
    q, dq, ddq, i, unsat = simulate_loop(plant, g, ref, 0, 1e-3)
    ff = 2e-3 * accel / 0.5                               # the current the motion needs: J a / b
    # no kick: the command is the feed-forward from the first sample on (an empty delay history
    # made the first measurement a 50 mrad step whose derivative put ~5 A on the drive)
    assert np.abs(unsat - ff).max() < 1e-6 + 1e-3 * abs(ff)
    # in steady state the joint leads the reference by the sensing delay, v * 1 ms
    assert_allclose(q - ref.q[:, 0], 50.0 * 1e-3 + accel * 1e-3 * ref.t + 0.5 * accel * 1e-6, atol=1e-9)


@pytest.fixture(scope="module")
def spinning():
    """tune() with the wheels at 500 rpm (the tester's case), a fixed washout (no cutoff search)."""
    from igen_cli.sim.tune import tune
    dev = load_device("prototype")
    sc = Scenario().with_(wheel_speed_rpm=500.0, duration_s=1.0)
    return tune(dev, sc, washout=default_washout(dev, sc, 1.0))


def test_spinning_wheels_keep_the_command_near_the_feedforward(spinning):
    from igen_cli.control.loop_design import design_loop
    r = spinning
    for m in ("flywheel1", "flywheel2"):
        t = r.loops[m].tracking
        assert t["max_command"] <= 1.1 * t["feedforward_peak"] + 0.02, (m, t)   # was 6 A, the drive's limit
        assert t["saturated_fraction"] == 0.0
        # the wheel's load M22 is constant and the gyroscopic terms only enter as a disturbance, so
        # the crossover is the one the margins alone allow (it dropped to 14 Hz with the kick)
        alone = design_loop(r.plants[m], 1 / r.loop_rate_hz, r.delay_s)
        assert r.loops[m].shape["crossover_design_hz"] == pytest.approx(
            min(alone.shape["crossover_design_hz"], r.crossover_choice["crossover_cap_hz"]), rel=1e-6)
    assert r.rendered_torque_error < 0.05                 # was ~13 (1300 %)
    assert r.success and not r.failures


def test_success_reflects_the_rendered_torque_error(spinning):
    import dataclasses
    strict = dataclasses.replace(spinning, torque_tolerance=0.1 * spinning.rendered_torque_error)
    assert not strict.success
    assert any("user torque" in f and "tolerance" in f for f in strict.failures)
    s = strict.summary()
    assert s["success"] is False and s["failures"] and set(s["failures"]) <= set(s["warnings"])


def test_command_fails_and_warns_above_the_torque_tolerance(tuned):
    _, dev, _ = tuned                                      # has a tuning: section: reuse its washout
    r = CliRunner().invoke(cli, ["tune", str(dev), "--use-washout", "--inertia-ratio", "0.5", "--wheel-rpm", "0",
                                 "--duration", "0.5", "--max-torque-error", "1e-9"])
    assert r.exit_code == 4, r.output                     # not click's usage-error code 2
    assert "warning" in r.output and "above the 0% tolerance" in r.output
    assert "% of max|tau_des|" in r.output


@pytest.mark.parametrize("option", ["--delay-ms", "--loop-rate-hz", "--margin", "--damping", "--check-ratio",
                                    "--min-cutoff-hz", "--max-cutoff-hz", "--max-torque-error", "--wheel-rpm"])
def test_non_finite_options_are_rejected_with_the_range(option):
    for bad in ("nan", "inf"):
        r = CliRunner().invoke(cli, ["tune", "prototype", option, bad])
        assert r.exit_code == 2, (option, bad, r.output)
        assert option in r.output and "<=" in r.output and "Traceback" not in r.output


def test_write_refuses_a_builtin_device_by_name():
    r = CliRunner().invoke(cli, ["tune", "prototype", "--write"])
    assert r.exit_code == 2 and "built-in device" in r.output and "--out my-prototype.yaml" in r.output
    r = CliRunner().invoke(cli, ["simulate", "prototype", "--washout", "--duration", "0.1"])
    assert r.exit_code == 0 and "has no washout" in r.output and "--washout auto" in r.output


# ---------------------------------------------------------------------------------------------- review fixes


@pytest.mark.parametrize("text", ["2024", "yes", "no", "on", "1e3", "null", "~", "true", ".inf", "0x1f", "-1",
                                  "a: b", "#x", "", "x\"y", "back\\slash", "tab\there", "ünï"])
def test_written_values_read_back_as_written(text):
    from igen_cli.config.loader import parse
    values = {"s": text, "small": 1e-05, "big": 1.5e12, "inf": math.inf, "none": None, "n": 3, "l": [0.1, 2e-7]}
    back = parse(write_section("", "tuning", values)).data["tuning"]   # igen's own loader reads 1e3 as a number
    assert back == values


def _fake_result(scenario_name="fig3"):
    import types
    sc = types.SimpleNamespace(name=scenario_name, inertia_ratio=1.0, wheel_speed_rpm=0.0)
    return types.SimpleNamespace(scenario=sc, summary=lambda: {"igen_version": "test"}, failures=[])


def test_write_checks_a_temporary_file_before_replacing_the_target(tmp_path, monkeypatch):
    import igen_cli.commands.tune as cmd
    from igen_cli.errors import IgenError
    dev_file = tmp_path / "proto.yaml"
    shutil.copy(load_device("prototype").path, dev_file)
    before = dev_file.read_text()
    bad = {"motors": {"gimbal1": {"controller": {"kp": 1.0}}}}          # misses required controller keys
    monkeypatch.setattr(cmd, "tuning_section", lambda result: bad)
    with pytest.raises(IgenError, match=r"tuning\.motors\.gimbal1\.controller: missing required key"):
        cmd._write(load_device(str(dev_file)), _fake_result(), None)
    assert dev_file.read_text() == before                               # untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["proto.yaml"]  # no temporary file left
    good = {"scenario": "2024", "motors": {"gimbal1": {"washout": {"order": 1, "cutoff_hz": 0.5}}}}
    monkeypatch.setattr(cmd, "tuning_section", lambda result: good)
    target = cmd._write(load_device(str(dev_file)), _fake_result(), None)
    assert target == dev_file and load_device(str(dev_file)).sections["tuning"]["scenario"] == "2024"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["proto.yaml"]


def test_tune_reads_loop_rate_and_delay_like_the_bench(tmp_path):
    from igen_cli.errors import IgenError
    from igen_cli.sim.tune import loop_settings
    src = open(load_device("prototype").path).read()
    for key, value in (("loop_rate_hz", 30000), ("sensing_delay_ms", 200), ("loop_rate_hz", 5)):
        p = tmp_path / "dev.yaml"
        p.write_text(src + f"\nbench:\n  {key}: {value}\n")
        with pytest.raises(IgenError, match=rf"dev.yaml:\d+:\d+: bench\.{key}: must be"):
            load_device(str(p))        # the section is validated at load (by bench_config, as loop_settings reads it)
    p.write_text(src + "\nbench:\n  loop_rate_hz: 2000\n  sensing_delay_ms: 2.5\n")
    assert loop_settings(load_device(str(p))) == (2000.0, 2.5e-3)
    for option, bad in (("--loop-rate-hz", "30000"), ("--loop-rate-hz", "5"), ("--delay-ms", "200")):
        r = CliRunner().invoke(cli, ["tune", "prototype", option, bad])
        assert r.exit_code == 2 and option in r.output, (option, r.output)


def test_order_two_wheel_washout_starts_from_the_initial_angle():
    """--initial-deg on a wheel: its order-2 angle reference is q0 + v_nom t, not 0 + v_nom t."""
    dev = load_device("prototype")
    sc = Scenario().with_(initial_angles_rad={"flywheel1": 2.0, "gimbal1": 0.3}, wheel_speed_rpm=300.0)
    wo = default_washout(dev, sc, 0.5, wheel_order=2)
    q0, dq0 = sc.initial_state(dev.tree)
    assert wo.filters["flywheel1"].home_rad == pytest.approx(2.0)
    assert wo.filters["gimbal1"].home_rad == pytest.approx(0.3)
    assert_allclose(wo.restoring(q0, dq0, 0.0), 0.0, atol=1e-12)         # at rest where it starts
    assert_allclose(wo.restoring(q0 + dq0 * 0.7, dq0, 0.7), 0.0, atol=1e-9)


def test_washout_ramp_flag_is_computed_once():
    ramp = Washout(("w",), {"w": MotorWashout("w", "speed", 2, 0.2, nominal_rad_s=10.0)})
    flat = Washout(("w",), {"w": MotorWashout("w", "speed", 1, 0.2, nominal_rad_s=10.0)})
    assert ramp._has_ramp is True and flat._has_ramp is False
    assert flat.restoring([0.0], [10.0])[0] == 0.0                        # order 1: no time needed
    assert_allclose(ramp.gains, [[(2 * np.pi * 0.2) ** 2], [2 * BUTTER * 2 * np.pi * 0.2], [0.0], [10.0], [10.0]])


# ------------------------------------------------------------------- fast loops (tune15 defect 1)


def _dgg_gimbal(drive="current"):
    from igen_cli.control.plant import plants
    return plants(load_device("dgg"), drive)["gimbal1"]


def test_nyquist_stability_agrees_with_the_roots_where_the_roots_are_accurate():
    from igen_cli.control import loop_design as ld
    for drive in ("current", "voltage"):
        p = _dgg_gimbal(drive)
        Ts = 1e-3
        dnom = ld.discretize(p, p.joint_inertia(), Ts, 1e-3)
        w = ld._grid(Ts)
        for alpha in (2.0, 9.0):
            for fc in np.geomspace(1, 200, 8):
                g = ld._gains_at(2 * np.pi * fc, alpha, 16.0, Ts, p.output_limit, dnom)
                num, den = ld.loop_polynomials(g, dnom)
                r = np.abs(np.roots(np.polyadd(den, num))).max()
                if abs(r - 1) > 1e-3:
                    assert ld.nyquist_stable(g, dnom, w) == (r < 1), (drive, alpha, fc, r)


@pytest.mark.parametrize("rate, delay_ms", [(5000, 1.0), (10000, 1.0), (20000, 1.0), (5000, 0.2)])
def test_a_faster_loop_never_makes_the_design_infeasible(rate, delay_ms):
    """At 5 kHz the expanded polynomials of L(z) have four roots within 1e-4 of z = 1: their roots
    and values were noise, the lowest crossover searched looked unstable and every PID shape was
    skipped ("no PID ... meets PM >= 45"). The factored loop and the Nyquist test design it."""
    from igen_cli.control.loop_design import design_loop
    p = _dgg_gimbal()
    slow = design_loop(p, 1 / 2000, delay_ms * 1e-3)
    fast = design_loop(p, 1 / rate, delay_ms * 1e-3)
    assert fast.meets_margins and fast.worst.stable
    assert fast.worst.phase_margin_deg >= 45 - 1e-6 and abs(fast.worst.gain_margin_db) >= 6 - 1e-6
    assert fast.shape["crossover_design_hz"] >= 0.95 * slow.shape["crossover_design_hz"]


def test_a_design_no_pid_meets_exits_4_with_possible_advice(monkeypatch, tmp_path):
    import igen_cli.sim.tune as sim_tune
    from igen_cli.control.loop_design import design_loop
    from igen_cli.errors import DesignNotMetError
    p = _dgg_gimbal()
    with pytest.raises(DesignNotMetError) as exc:
        design_loop(p, 1 / 20000, 1e-3, pm_min=89.0)
    assert "raise the loop rate" not in str(exc.value) and "lower the delay" in str(exc.value)
    with pytest.raises(DesignNotMetError) as exc:
        design_loop(p, 1 / 1000, 1e-3, pm_min=89.0)
    assert "raise the loop rate" in str(exc.value)
    monkeypatch.setattr(sim_tune, "design_loop", lambda *a, **k: design_loop(*a, **{**k, "pm_min": 89.0}))
    out = tmp_path / "t.yaml"
    res = CliRunner().invoke(cli, ["tune", "dgg", "--duration", "0.5", "--out", str(out)])
    assert res.exit_code == 4, res.output
    assert "no PID of the searched family" in res.output and not out.exists()


# ------------------------------------------------- the sensing delay's range (tune15 defect 2)


def test_the_sensing_delay_is_bounded_in_ms_and_in_ticks(tmp_path):
    """--delay-ms 100 took 175 s and 2.3 GB (the rate loop's model carries the line as states):
    refused with the range, and so is a delay of more than 50 ticks at a fast loop."""
    from igen_cli.config.bench import bench_config
    from igen_cli.errors import IgenError
    for args in (["--delay-ms", "100"], ["--delay-ms", "10.5"]):
        r = CliRunner().invoke(cli, ["tune", "dgg", *args, "--duration", "0.5"])
        assert r.exit_code == 2 and "0.0<=x<=10.0" in r.output, r.output
    r = CliRunner().invoke(cli, ["tune", "dgg", "--delay-ms", "10", "--loop-rate-hz", "20000", "--duration", "0.5"])
    assert r.exit_code == 2 and "200 ticks" in r.output and "at most 2.5 ms" in r.output, r.output
    p = tmp_path / "late.yaml"
    p.write_text(open(load_device("dgg").path).read() + "\nbench:\n  sensing_delay_ms: 5\n  loop_rate_hz: 20000\n")
    with pytest.raises(IgenError, match=r"late.yaml:\d+:\d+: bench\.sensing_delay_ms: .*100 ticks"):
        bench_config(load_device(str(p)))


def test_the_loop_design_never_expands_the_delay_into_polynomials(monkeypatch):
    """The position loop's margins and stability cost the same at any delay: the delay is
    exp(-j m w Ts) on the frequency response, stability is Nyquist's; no polynomial root finding."""
    from igen_cli.control import loop_design as ld
    p = _dgg_gimbal()
    monkeypatch.setattr(np, "roots", lambda *a: (_ for _ in ()).throw(AssertionError("np.roots called")))
    d = ld.design_loop(p, 1 / 5000, 10e-3)
    assert d.discrete.m == 50 and d.meets_margins and d.worst.stable
    assert d.shape["crossover_design_hz"] < 10      # a 10 ms delay holds the crossover low


# ------------------------------------------- gain margins of a conditionally stable loop (defect 3)


def test_margins_report_the_upper_and_lower_gain_margins_and_a_settling_time():
    """A 1.2 Hz loop with a slow integral zero (prototype on a hand log: kp 0.069, ki 0.0126) wrote
    gain_margin_db -32.1 and settling 'nan': -32.1 dB is the *lower* gain margin of this
    conditionally stable loop (python-control's nearest to 0 dB; the gain may fall 32 dB), the
    loop is stable and settles, only later than the 2 s the step was followed for."""
    import warnings as _w
    from igen_cli.control import loop_design as ld
    p = _dgg_gimbal()
    Ts = 1e-3
    dp = ld.discretize(p, p.joint_inertia(), Ts, 1e-3)
    g = ld._gains_at(2 * np.pi * 1.18, 9.0, 32.0, Ts, p.output_limit, dp)
    m = ld.margins(g, dp)
    assert m.stable and m.lower_gain_margin_db < -6 < 6 < m.upper_gain_margin_db
    assert m.gain_margin_db in (m.lower_gain_margin_db, m.upper_gain_margin_db)
    assert math.isfinite(m.settling_time_s) and m.settling_time_s > 2.0
    with _w.catch_warnings():
        _w.simplefilter("ignore")
        gms = control.stability_margins(ld.loop_transfer_function(g, dp), returnall=True)[0]
    gdb = 20 * np.log10(np.asarray(gms))
    assert m.lower_gain_margin_db == pytest.approx(gdb[gdb < 0].max(), abs=0.05)
    assert m.upper_gain_margin_db == pytest.approx(gdb[gdb > 0].min(), abs=0.05)


def test_a_design_that_violates_its_margins_says_which_and_exits_4(monkeypatch, tmp_path):
    import igen_cli.sim.tune as sim_tune
    from igen_cli.control import loop_design as ld

    def too_wide(plant, Ts, delay_s, ref=None, k=0, **kw):      # a crossover the margins do not allow
        d = ld.design_loop(plant, Ts, delay_s, ref, k, **kw)
        wc = 2 * np.pi * 2.5 * d.shape["crossover_design_hz"]
        g = ld._gains_at(wc, d.shape["alpha"], d.shape["beta"], Ts, plant.output_limit, d.discrete)
        return ld._finish(plant, g, d.shape, d.sampled, d.discrete, ref, k, delay_s, 45.0, 6.0)

    monkeypatch.setattr(sim_tune, "design_loop", too_wide)
    monkeypatch.setattr(sim_tune, "choose_crossover", lambda device, loops, ref, delay: (loops, None))
    out = tmp_path / "t.yaml"
    res = CliRunner().invoke(cli, ["tune", "dgg", "--duration", "0.5", "--out", str(out)])
    assert res.exit_code == 4, res.output
    assert "gimbal1: margins not met at joint inertia" in res.output
    assert any(w in res.output for w in ("phase margin", "upper gain margin", "unstable"))
    text = out.read_text()
    assert "TARGET MISSED (igen tune exit 4): gimbal1: margins not met" in text and "meets: false" in text


# ------------------------------------------------- the rate filter at a slow loop (tune15 defect 4)


def test_rate_filter_cutoffs_stay_below_nyquist_and_no_mode_is_not_a_decay():
    """--loop-rate-hz 10 printed 'rate filter: 50 Hz' (ten times Nyquist) and 'decays at inf/s
    (0 Hz)': the loop's modes were looked for from a fixed 20 Hz, above the 5 Hz Nyquist, and none
    found read as an infinite decay."""
    from igen_cli.commands.tune import _gyro_loop
    from igen_cli.control.rate_loop import CUTOFF_CHOICES_HZ, cutoff_choices, loop_mode_min_hz
    assert cutoff_choices(1000) == CUTOFF_CHOICES_HZ == cutoff_choices(500)
    for rate in (100, 200, 300):
        c = cutoff_choices(rate)
        assert max(c) <= 0.1 * rate + 1e-9 and min(c) > 0 and max(c) < 0.5 * rate
        assert loop_mode_min_hz(1 / rate) == pytest.approx(0.4 * max(c))
    assert loop_mode_min_hz(1e-3) == 20.0
    none = {"growth_per_s": -math.inf, "frequency_hz": math.nan, "modes_from_hz": 4.0, "met": True,
            "margin_per_s": 20.0}
    text = _gyro_loop(none)
    assert "inf" not in text and "no oscillatory mode" in text and "4 Hz" in text
    assert "GROWS at +61.7/s" in _gyro_loop({**none, "growth_per_s": 61.7, "frequency_hz": 1.2, "met": False})


def test_a_loop_slower_than_100_hz_is_refused_with_the_reason(tmp_path):
    r = CliRunner().invoke(cli, ["tune", "dgg", "--loop-rate-hz", "10"])
    assert r.exit_code == 2 and "100.0<=x<=20000.0" in r.output, r.output
    h = CliRunner().invoke(cli, ["tune", "--help"])
    assert "renders nothing in band" in " ".join(h.output.split())


def test_a_100_hz_design_takes_a_rate_filter_below_nyquist():
    from igen_cli.sim.tune import tune
    dev = load_device("dgg")
    res = tune(dev, Scenario().with_(duration_s=0.5), loop_rate_hz=100.0)
    rf = res.rate_filter
    assert rf["cutoff_hz"] <= 10.0 + 1e-9 and all(t["cutoff_hz"] <= 10.0 + 1e-9 for t in rf["tried"])
    assert rf["modes_from_hz"] == pytest.approx(4.0)
