"""The rendering verdict (issue 9 part 1), the online divergence monitor and the pre-run check."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from _devices import untuned_text
from igen_cli.bench.log import read_log
from igen_cli.bench.monitor import RenderingDiverged
from igen_cli.bench.session import RENDERING_ERROR_CODE, run_session
from igen_cli.commands.main import cli
from igen_cli.device import load_device
from igen_cli.sim.precheck import REFUSED_CODE, FadedMotion, precheck
from igen_cli.sim.scenario import Scenario
from igen_cli.sim.verdict import default_tolerance, judge


def _run(args, tmp_path):
    res = CliRunner().invoke(cli, ["run", *args, "--out", str(tmp_path), "--json"])
    summary = json.loads((tmp_path / "summary.json").read_text()) if (tmp_path / "summary.json").exists() else None
    return res, summary


# ------------------------------------------------------------------ judge (numerics)

def _signal(T=60.0, rate=200.0):
    t = np.arange(0.0, T, 1.0 / rate)
    ref = np.column_stack([np.sin(2 * np.pi * 0.4 * t), np.cos(2 * np.pi * 0.4 * t), 0.5 * np.sin(2 * np.pi * 1.1 * t)]) * 0.02
    return t, ref


def test_judge_accepts_a_small_error_and_refuses_a_gain_error():
    t, ref = _signal()
    good = judge(t, 1.03 * ref, ref)
    assert good["ok"] and good["in_band_error"] == pytest.approx(0.03, rel=1e-2)
    bad = judge(t, 1.3 * ref, ref)
    assert not bad["ok"] and any("in_band_error" in f for f in bad["failed"])


def test_a_failure_just_above_the_tolerance_reads_as_one():
    """A 10.04 % error is said so, not "10.0% > 10%" (a bench run's worst window, issue 10)."""
    t, ref = _signal()
    bad = judge(t, 1.1004 * ref, ref)
    said = next(f for f in bad["failed"] if f.startswith("in_band_error"))
    assert said == "in_band_error 10.04% > 10%", said


def test_judge_windows_catch_ten_bad_seconds_in_sixty():
    """50 s rendered within 2 %, 10 s 40 % off: the whole-run ratios stay under a 20 % tolerance,
    the 2-s windows over the bad seconds do not."""
    t, ref = _signal()
    rendered = ref * 1.02
    bad = (t > 30) & (t < 40)
    rendered[bad] = ref[bad] * 1.4
    tol = {**default_tolerance(), "in_band_error": 0.2, "full_band_error": 0.2}
    out = judge(t, rendered, ref, tol)
    assert out["in_band_error"] < 0.2 and out["full_band_error"] < 0.2
    assert not out["ok"] and out["worst_window_in_band_error"] > 0.3
    assert 28.0 <= out["worst_window_t_s"] <= 40.0


def test_judge_reports_vibration_above_10_hz():
    t, ref = _signal()
    buzz = 0.004 * np.sin(2 * np.pi * 40 * t)[:, None] * np.ones(3)
    out = judge(t, ref + buzz, ref)
    assert out["vibration_rms_Nm"] == pytest.approx(0.004 / np.sqrt(2), rel=0.05)
    assert out["in_band_error"] < 0.01          # 40 Hz is out of band


def test_faded_motion_starts_at_rest_with_exact_derivative():
    from igen_cli.sim.motion import AxisSine
    m = FadedMotion(AxisSine())
    t = np.linspace(0, 1.0, 2001)
    w, dw = m(t)
    assert np.allclose(w[0], 0) and np.allclose(dw[0], 0)
    np.testing.assert_allclose(np.gradient(w, t, axis=0)[5:-5], dw[5:-5], atol=2e-2)
    np.testing.assert_allclose(w[t >= 0.3], AxisSine()(t[t >= 0.3])[0])


# ------------------------------------------------------------------ bench runs (seconds each)

def test_flywheels_at_2000_rpm_and_2_5_It_is_not_ok(tmp_path):
    """The issue's worst defect: drives saturated, six times the wrong torque, reported ok. Now the
    pre-check refuses it, and forced it ends as a rendering-error judged on the true torque."""
    args = ["flywheels", "--wheel-rpm", "2000", "--inertia-ratio", "2.5", "--duration", "3"]
    res, _ = _run(args, tmp_path / "refused")
    assert res.exit_code == REFUSED_CODE, res.output
    assert "peak_torque_margin" in res.output
    res, s = _run(args + ["--force"], tmp_path / "forced")
    # judged after the run (rendering-error) or stopped in the safe state while it diverges (the
    # spin-up now brings the wheels to speed: the torque error then grows until the monitor stops it)
    assert (res.exit_code, s["status"]) in ((RENDERING_ERROR_CODE, "rendering-error"), (20, "rendering-diverged")), \
        res.output
    assert s["status"] == "rendering-error" or s["safe_state_s"] is not None
    r = s["rendering"]
    assert r["judged_on"] == ["true_torque", "ft"] and not r["ok"]
    assert r["judges"]["true_torque"]["in_band_error"] > 1.0
    assert r["limits"]["saturated_ticks_fraction"] > 0.1
    assert s["precheck"]["forced"] and not s["precheck"]["ok"]


def test_a_forced_run_that_held_is_not_ok(tmp_path):
    """Where the motors are short along the motion, never ok: the phone log on the flywheels at 0 rpm
    x0.5 (wheel_y's peak-torque margin 0.92) rendered within the tolerance on every seed of the
    map, its peaks clipped on 0.3 % of the ticks, and was reported ok. The same here on eq. 9, the
    drives' current limit cut to 0.40 A (margins 0.94): within tolerance, clipped, motors-short."""
    from igen_cli.sim.precheck import MOTORS_SHORT, MOTORS_SHORT_CODE
    dev = tmp_path / "weak.yaml"
    dev.write_text(open(load_device("flywheels").path).read().replace("current_limit_A: 6.0", "current_limit_A: 0.40"))
    args = [str(dev), "--wheel-rpm", "0", "--inertia-ratio", "0.5", "--duration", "3"]
    res, _ = _run(args, tmp_path / "refused")
    assert res.exit_code == REFUSED_CODE, res.output
    res, s = _run(args + ["--force"], tmp_path / "forced")
    assert (res.exit_code, s["status"]) == (MOTORS_SHORT_CODE, MOTORS_SHORT), res.output
    assert s["rendering"]["ok"], s["rendering"]          # the rendering held: only the pre-check fails it
    assert s["rendering"]["limits"]["saturated_ticks_fraction"] > 0
    assert s["precheck"]["forced"] and s["precheck"]["shortfalls"][0]["margin_kind"] == "peak_torque_margin"
    assert "wheel_x peak_torque_margin 0.94" in s["message"]
    # the stability map's row of the same point: motors-short, counted as held
    from igen_cli.bench.stability import StabilityMap, run_bench_point
    from igen_cli.sim.sweep import make_points
    from igen_cli.device import load_device as load
    weak = load(str(dev))
    pts = make_points([weak], Scenario(wheel_speed_rpm=0.0, duration_s=3.0), [0.5])
    row = run_bench_point(pts[0], 0)
    assert (row["status"], row["motors_sufficient"]) == (MOTORS_SHORT, False), row
    assert row["limiting_margin"].endswith(":peak_torque_margin") and row["min_margin"] < 1
    smap = StabilityMap(pts, (0,), [row], [weak], (), {})
    assert smap.summary()["motors_vs_verdict"]["insufficient_held"] == 1
    assert json.loads((tmp_path / "forced" / "summary.json").read_text())["status"] == MOTORS_SHORT


def test_a_good_run_stays_ok(tmp_path):
    res, s = _run(["flywheels", "--wheel-rpm", "500", "--inertia-ratio", "1.5", "--duration", "5"], tmp_path)
    assert res.exit_code == 0, res.output
    r = s["rendering"]
    assert s["status"] == "ok" and r["ok"] and s["precheck"]["ok"]
    for j in r["judges"].values():
        assert j["in_band_error"] < 0.1 and j["full_band_error"] < 0.25
    assert r["limits"]["saturated_ticks_fraction"] == 0.0


def test_tolerance_from_the_device_file_and_the_option(tmp_path):
    text = open(load_device("flywheels").path).read()
    dev = tmp_path / "fw.yaml"
    dev.write_text(text + "\nbench:\n  verdict: {in_band_error_pct: 0.5}\n")
    args = [str(dev), "--wheel-rpm", "500", "--inertia-ratio", "1.5", "--duration", "3"]
    res, s = _run(args, tmp_path / "strict")
    assert res.exit_code == RENDERING_ERROR_CODE and s["rendering"]["tolerance"]["in_band_error"] == 0.005
    res, s = _run(args + ["--tolerance", "20,40"], tmp_path / "loose")
    assert res.exit_code == 0, res.output
    assert s["rendering"]["tolerance"]["full_band_error"] == 0.4


def test_a_bad_verdict_key_is_located(tmp_path):
    text = open(load_device("flywheels").path).read()
    dev = tmp_path / "fw.yaml"
    dev.write_text(text + "\nbench:\n  verdict: {in_band_error_pct: -3}\n")
    res = CliRunner().invoke(cli, ["run", str(dev), "--duration", "0.5", "--out", str(tmp_path / "o")])
    assert res.exit_code == 1
    assert "fw.yaml:" in res.output and "bench.verdict.in_band_error_pct" in res.output
    res = CliRunner().invoke(cli, ["run", "flywheels", "--tolerance", "abc"])
    assert res.exit_code == 2 and "IN_BAND_PCT" in res.output


def _destabilised(tmp_path):
    """The flywheel concept with absurd wheel PIDs (kp 0.01 A/rad, ki 5 A/(rad s)): the wheels'
    loops oscillate with a growing amplitude."""
    ctrl = ("{kp: 0.01, ki: 5, kd: 0.0, derivative_filter_s: 0.0005, sample_time_s: 0.001, "
            "output_limit: 6.0, output_unit: A}")
    text = untuned_text("flywheels") + "\ntuning:\n  motors:\n" + "".join(
        f"    {m}:\n      controller: {ctrl}\n" for m in ("wheel_x", "wheel_y", "wheel_z"))
    path = tmp_path / "fw-bad.yaml"
    path.write_text(text)
    return load_device(str(path))


def test_divergence_is_detected_online_and_the_log_keeps_every_sample(tmp_path):
    dev = _destabilised(tmp_path)
    sc = Scenario().with_(wheel_speed_rpm=500.0, inertia_ratio=1.5, duration_s=10.0)
    r = run_session(dev, sc, tmp_path / "o")
    assert r.status == RenderingDiverged.kind and r.code == RenderingDiverged.code == 20
    assert r.loop.safe_state_s is not None and r.summary["sim"]["safe_at_s"] is not None
    assert r.summary["divergence"]["what"] == "torque_error"
    assert r.loop.fault_t < 1.0 + 10.0 - 1.0          # well before the end of the run
    cols, data = read_log(tmp_path / "o" / "log")
    assert data.shape[0] == r.loop.ticks + 1           # every tick, the detecting one included
    assert data[-1, cols.index("t")] == pytest.approx(r.loop.fault_t)


def _monitor_rows(err_growth, des_growth, m=9000, seed=3, offset=0.0):
    cols = ["t", "phase", "dq1", "dq2", "dq3", "wx", "wy", "wz", "tau_des_x", "tau_des_y", "tau_des_z",
            "tau_true_x", "tau_true_y", "tau_true_z"]
    rng = np.random.default_rng(seed)
    rows = rng.normal(scale=0.1, size=(m, len(cols)))
    rows[:, 0] = np.arange(m) * 1e-3
    rows[:, 1] = 2
    des = 0.05 * rng.normal(size=(m, 3)) * np.exp(des_growth * rows[:, :1])
    rows[:, 8:11] = des
    rows[:, 11:14] = des + 0.6 * 0.05 * rng.normal(size=(m, 3)) * np.exp(err_growth * rows[:, :1]) + offset
    return cols, rows


def _fires(cols, rows):
    from igen_cli.bench.monitor import DivergenceMonitor
    mon = DivergenceMonitor(cols, 1000.0, [0, 1], [2], np.zeros(3), np.full(3, 1e3), ["a", "b", "c"], "tau_true_")
    return mon.on_block(0, rows)


def test_the_monitor_takes_an_error_that_grows_with_the_motion_for_no_divergence():
    """A hand moving ever more vigorously (the prescribed torque and the error both growing at
    +0.8/s, the error 0.6 of it: a phone log's last seconds, where eq. 7 at the estimated motion
    trails the true one) is no divergence; the same error under a steady prescribed torque is."""
    assert _fires(*_monitor_rows(0.8, 0.8)) is None
    hit = _fires(*_monitor_rows(0.8, 0.0))
    assert hit is not None and "relative to the prescribed torque" in str(hit[1])


def test_the_monitor_takes_a_steady_error_under_a_slowing_hand_for_no_divergence():
    """A steady error (an F/T offset of 30 mN m) while the hand slows down (the prescribed torque
    decaying at 1/s): the relative error rises tenfold, the error does not: no divergence."""
    assert _fires(*_monitor_rows(0.0, -1.0, offset=0.03)) is None


def test_the_monitor_catches_a_slow_growth_that_drags_the_prescribed_torque_along():
    """An instability seen in the estimated motion raises eq. 7's torque with the error (both at
    +0.5/s, the error 0.3 of it): flat relative to the prescribed, but no hand speeds up for 12 s
    on end: the long window fires, before the 20 s are out."""
    cols, rows = _monitor_rows(0.5, 0.5, m=20000)
    rows[:, 11:14] = rows[:, 8:11] * 1.3             # the error 0.3 of the prescribed torque, both growing
    hit = _fires(cols, rows)
    assert hit is not None and "over 12 s" in str(hit[1]) and hit[0] < 20000


def test_the_monitor_leaves_a_good_run_alone(tmp_path):
    dev = load_device("prototype")
    sc = Scenario().with_(wheel_speed_rpm=0.0, inertia_ratio=1.0, duration_s=8.0)
    r = run_session(dev, sc, tmp_path / "o")
    assert r.loop.status == "ok" and "divergence" not in r.summary


def test_precheck_uses_the_bench_motion():
    """Along the faded-in motion the prototype at 1000 rpm, 2.0 I_t cannot stay in gimbal2's range."""
    dev = load_device("prototype")
    sc = Scenario().with_(wheel_speed_rpm=1000.0, inertia_ratio=2.0, duration_s=3.0)
    out = precheck(dev, sc)
    assert out["checked"] and not out["ok"]
    assert any(s["motor"] == "gimbal2" and s["margin_kind"] == "range_margin" for s in out["shortfalls"])


def test_simulate_judges_the_washout_modified_torque(tmp_path):
    """Without a washout the law renders eq. 7 exactly (ok); a stiff 3 Hz washout moves the user's
    torque ~30 % away from it: a rendering-error (exit 21), said in the summary."""
    text = untuned_text("prototype") + (
        "\ntuning:\n  motors:\n    gimbal1:\n      washout: {order: 2, cutoff_hz: 3}\n"
        "    gimbal2:\n      washout: {order: 2, cutoff_hz: 3}\n")
    dev = tmp_path / "proto.yaml"
    dev.write_text(text)
    args = ["simulate", str(dev), "--wheel-rpm", "0", "--inertia-ratio", "1.5", "--json"]
    res = CliRunner().invoke(cli, args + ["--out", str(tmp_path / "plain")])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["verdict"]["ok"] and s["verdict"]["in_band_error"] < 1e-6
    res = CliRunner().invoke(cli, args + ["--washout", "--out", str(tmp_path / "wash")])
    assert res.exit_code == RENDERING_ERROR_CODE
    s = json.loads((tmp_path / "wash" / "summary.json").read_text())
    assert s["status"] == "rendering-error" and s["verdict"]["in_band_error"] > 0.1


def test_the_precheck_motion_is_the_simulated_hands_motion():
    """The pre-check's faded-in motion is the one the simulated bench's hand follows (same fade)."""
    from igen_cli.bench import simbench
    from igen_cli.bench.backends import bench_config
    from igen_cli.bench.loop import VirtualClock
    from igen_cli.sim.motion import AxisSine
    from igen_cli.sim.precheck import FADE_IN_S
    assert simbench.FADE_IN_S == FADE_IN_S
    dev = load_device("flywheels")
    bench = simbench.SimBench(dev, AxisSine(), VirtualClock(), bench_config(dev, "sim"), motion_start_s=1.0)
    t = np.linspace(1.0, 2.0, 101)
    np.testing.assert_allclose(bench._wref_many(t), FadedMotion(AxisSine())(t - 1.0)[0], atol=1e-12)


def test_the_monitor_judges_the_video_model_check_against_eq5_not_a_zero_prescription(tmp_path):
    """The video experiment prescribes no torque (tau_des = 0): judged against eq. 7 the monitor saw
    the whole hand torque as an error growing past its floor and stopped every run longer than
    ~3.5 s as 'diverged'; against the model's eq. 5 (what the verdict judges) a 10 s run is ok."""
    res = CliRunner().invoke(cli, ["run", "--experiment", "video", "--duration", "10", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    s = json.loads((tmp_path / "video" / "summary.json").read_text())
    assert s["status"] == "ok" and "divergence" not in s


def test_precheck_applies_the_devices_washout_as_the_bench_does(tmp_path):
    """The bench adds the tuning: section's washout to eq. 8; the pre-check predicted the travel
    without it and refused tuned runs that stay in range. With a washout on the gimbals the predicted
    range margin of the same run must rise (the washout pulls them home)."""
    dev = load_device("prototype")
    p = tmp_path / "washed.yaml"
    p.write_text(untuned_text(dev.name) + "\ntuning:\n  motors:\n    gimbal1:\n      washout: {order: 2, cutoff_hz: 0.5}\n"
                 "    gimbal2:\n      washout: {order: 2, cutoff_hz: 0.5}\n")
    sc = Scenario().with_(wheel_speed_rpm=1000.0, inertia_ratio=2.0, duration_s=3.0)
    plain = precheck(dev, sc)["motors"]["gimbal2"]["range_margin"]
    washed = precheck(load_device(str(p)), sc)["motors"]["gimbal2"]["range_margin"]
    assert plain < 1.0 < washed


def test_verdict_does_not_depend_on_the_sampling_rate():
    """The zero-phase filters pad by seconds, not samples: the same error judged at 1 kHz and at
    200 Hz gives the same in-band ratio (scipy's default padding gave 8.4 % and 5.9 % on a washout run)."""
    from igen_cli.sim.verdict import band_error, default_tolerance, judge
    t = np.arange(0.0, 10.0, 1e-3)
    ref = np.column_stack([np.sin(2 * np.pi * f * t + k) for k, f in enumerate((0.7, 1.3, 2.9))]) * 0.1
    err = np.column_stack([0.5 * np.cos(2 * np.pi * 0.2 * t), 0.3 * t / 10, np.sin(2 * np.pi * 0.9 * t)]) * 0.01
    tol = {**default_tolerance(), "in_band_low_hz": 0.5}
    fine, coarse = judge(t, ref + err, ref, tol), judge(t[::5], (ref + err)[::5], ref[::5], tol)
    for key in ("in_band_error", "worst_window_in_band_error"):
        assert coarse[key] == pytest.approx(fine[key], rel=0.01), key
    assert band_error(t[::5], (ref + err)[::5], ref[::5]) == pytest.approx(band_error(t, ref + err, ref), rel=0.01)
    # one band filter: a washout run's in-band ratio over 0.5-5 Hz is band_error's (they differed by
    # ~1 % relative when band_error used scipy's band-pass design, not the verdict's cascade)
    assert band_error(t, ref + err, ref) == pytest.approx(fine["in_band_error"], rel=1e-12)
