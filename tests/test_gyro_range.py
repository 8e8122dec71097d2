"""The gyro's full scale as a requirement of a bench run (igen_cli/sim/precheck.py) and its clipped
readings counted after it (igen_cli/bench/session.py ``gyro_clipped``), issue 9.

Found on a 120-s hand motion (peak 4.9 rad/s) not seen before: the flywheel concept at 0 rpm x0.5,
motors sufficient, ended ``rendering-error`` (worst 2-s window 34.6 % full band) because the 250 deg/s
gyro clipped; at 500 deg/s it rendered 3.6 % full band. The motion predicts it, so the pre-check
says so before the run.
"""

import json
import math

import numpy as np
from click.testing import CliRunner

from igen_cli.bench.log import read_log_dict
from igen_cli.bench.session import gyro_clipped
from igen_cli.commands.main import cli
from igen_cli.config.bench import bench_config
from igen_cli.device import load_device
from igen_cli.sim.motion import AxisSine
from igen_cli.sim.precheck import REFUSED_CODE, gyro_range_check, precheck
from igen_cli.sim.scenario import Scenario


def _eq9_axis_peaks_dps(motion):
    """Second route: eq. (9)'s rate is ``2 pi f A cos(...)`` along the unit axis, so each axis peaks
    at ``2 pi f A |u_k|``."""
    u = np.asarray(motion.axis, float) / np.linalg.norm(motion.axis)
    return np.degrees(2 * math.pi * motion.frequency_hz * motion.amplitude_rad * np.abs(u))


ALLOWANCE_DPS = 3 * 1.0 + 4 * 0.005 * math.sqrt(1000 / 2)    # 3 sigma of bias, 4 of noise at 1 kHz


def _need(peak_dps):
    return 1.05 * peak_dps + ALLOWANCE_DPS


def test_the_margin_is_the_full_scale_over_eq9s_peak_per_axis_with_headroom():
    dev = load_device("dgg")
    sc = Scenario().with_(wheel_speed_rpm=0.0, inertia_ratio=1.0)
    out = gyro_range_check(dev, sc)
    peaks = _eq9_axis_peaks_dps(sc.motion)
    np.testing.assert_allclose(out["peak_deg_s"], peaks, rtol=1e-12)
    assert out["range_deg_s"] == bench_config(dev)["imu"]["gyro_range_deg_s"] == 250
    assert math.isclose(out["margin"], 250 / _need(peaks.max()), rel_tol=1e-12)
    assert out["shortfalls"] == []
    # a motion log is sampled: the same eq. 9 as samples gives the same peaks
    from igen_cli.sim.motion import SampledMotion
    t = np.arange(0.0, 20.0, 1e-3)
    logged = Scenario().with_(motion=SampledMotion(t, sc.motion(t)[0]), duration_s=19.9, wheel_speed_rpm=0.0,
                              inertia_ratio=1.0)
    np.testing.assert_allclose(gyro_range_check(dev, logged)["peak_deg_s"], peaks, rtol=2e-3)


def test_the_peak_is_read_in_the_sensors_axes():
    """A misaligned IMU (``bench.imu.alignment_deg``) reads ``R Omega``: eq. 9 about x alone, seen by
    a gyro turned 30 deg about z, peaks at cos 30 on x and sin 30 on y."""
    dev = load_device("dgg")
    sc = Scenario().with_(motion=AxisSine(axis=(1.0, 0.0, 0.0)), wheel_speed_rpm=0.0, inertia_ratio=1.0)
    cfg = bench_config(dev)
    cfg = {**cfg, "imu": {**cfg["imu"], "alignment_deg": [0.0, 0.0, 30.0]}}
    peak = _eq9_axis_peaks_dps(sc.motion)[0]
    np.testing.assert_allclose(gyro_range_check(dev, sc, cfg)["peak_deg_s"],
                               [peak * math.cos(math.pi / 6), peak * math.sin(math.pi / 6), 0.0], atol=1e-9)


def test_a_motion_beyond_the_full_scale_is_a_shortfall_that_names_the_range_that_fits():
    dev = load_device("dgg")
    fast = AxisSine(frequency_hz=1.2)                  # x and z peak at 301.6 deg/s
    sc = Scenario().with_(motion=fast, wheel_speed_rpm=0.0, inertia_ratio=1.0)
    chk = precheck(dev, sc)
    assert not chk["ok"]
    (s,) = [s for s in chk["shortfalls"] if s["motor"] == "bench.imu"]
    assert math.isclose(s["margin"], 250 / _need(_eq9_axis_peaks_dps(fast).max()), rel_tol=1e-12)
    assert "set bench.imu.gyro_range_deg_s: 500" in s["detail"] and "axis x" in s["detail"]
    assert "bench.imu gyro_range_margin 0.78" in chk["message"]
    # the headroom: at 0.99 Hz the peak (248.8 deg/s) is inside the full scale, but the bias, the
    # noise and the frame's overshoot are not (without it a seed-1 run clipped 57 samples and said ok)
    near = Scenario().with_(motion=AxisSine(frequency_hz=0.99), wheel_speed_rpm=0.0, inertia_ratio=1.0)
    assert _eq9_axis_peaks_dps(near.motion).max() < 250 and not precheck(dev, near)["ok"]
    # the run's own configuration decides: at 500 deg/s the same motion fits
    cfg = bench_config(dev)
    cfg = {**cfg, "imu": {**cfg["imu"], "gyro_range_deg_s": 500.0}}
    assert precheck(dev, sc, cfg)["gyro"]["shortfalls"] == []
    # beyond the largest full scale, the message says so instead of naming a setting
    beyond = Scenario().with_(motion=AxisSine(frequency_hz=9.0), wheel_speed_rpm=0.0, inertia_ratio=1.0)
    assert "largest full scale, 2000 deg/s" in gyro_range_check(dev, beyond)["shortfalls"][0]["detail"]


def test_clipped_readings_are_those_at_the_rails_of_the_counts():
    lsb = 131.0                                        # FS_SEL 0: +-250 deg/s
    top, bottom = math.radians(32767 / lsb), math.radians(-32768 / lsb)
    below = math.radians(32766 / lsb)
    t = np.arange(6) * 1e-3
    d = {"t": t, "gyro_x": np.array([0.0, top, below, 0.0, 0.0, 0.0]),
         "gyro_y": np.zeros(6), "gyro_z": np.array([0.0, 0.0, 0.0, bottom, top, 0.0])}
    run = np.array([True] * 5 + [False])
    out = gyro_clipped(d, run, 250)
    assert out == {"samples": 3, "fraction": 3 / 5, "first_t_s": t[1], "axes": ["x", "z"]}
    assert gyro_clipped(d, run, 500)["samples"] == 0    # the same rates are inside +-500 deg/s


def test_a_device_without_motors_is_checked_for_its_gyro_alone():
    dev = load_device("dgg-tree")
    assert not dev.actuators
    slow = precheck(dev, Scenario().with_(wheel_speed_rpm=0.0, duration_s=2.0))
    assert not slow["checked"] and slow["ok"]
    fast = precheck(dev, Scenario().with_(motion=AxisSine(frequency_hz=1.2), wheel_speed_rpm=0.0, duration_s=2.0))
    assert fast["checked"] and not fast["ok"] and fast["status"] is None     # eq. 8 was not integrated
    assert [s["margin_kind"] for s in fast["shortfalls"]] == ["gyro_range_margin"]


def test_a_run_that_renders_nothing_still_has_its_gyro_checked(tmp_path):
    out = CliRunner().invoke(cli, ["run", "--experiment", "video", "--frequency-hz", "1.2", "--duration", "1",
                                   "--out", str(tmp_path)])
    assert out.exit_code == REFUSED_CODE, out.output
    assert "bench.imu gyro_range_margin" in out.output


def test_igen_run_refuses_a_motion_the_gyro_cannot_read_and_counts_the_clipped_samples_when_forced(tmp_path):
    args = ["run", "dgg", "--wheel-rpm", "0", "--inertia-ratio", "1", "--frequency-hz", "1.2", "--duration", "3"]
    refused = CliRunner().invoke(cli, args + ["--out", str(tmp_path / "a")])
    assert refused.exit_code == REFUSED_CODE, refused.output
    assert "bench.imu gyro_range_margin 0.78" in refused.output and "gyro_range_deg_s: 500" in refused.output
    forced = CliRunner().invoke(cli, args + ["--out", str(tmp_path / "b"), "--force"])
    s = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert s["status"] in ("motors-short", "rendering-error") and s["precheck"]["forced"], forced.output
    clip = s["rendering"]["limits"]["gyro_clipped"]
    assert clip["samples"] > 0 and set(clip["axes"]) <= {"x", "z"} and "gyro at its full scale" in forced.output
    assert f"the gyro read its full scale on {clip['samples']} samples" in s["message"]
    # second route: the simulated gyro clips where the frame's true rate (plus its bias) passes the
    # full scale, and nowhere else
    d = read_log_dict(tmp_path / "b" / "log")
    run = d["phase"] == 2
    w_true = np.column_stack([d[f"w_true_{a}"][run] for a in "xyz"])
    full = math.radians(250.0)
    margin = math.radians(5.0)                         # bias (sigma 1 deg/s), noise, the DLPF's lag
    assert clip["samples"] >= int((np.abs(w_true) > full + margin).any(axis=1).sum()) > 0
    assert clip["samples"] <= int((np.abs(w_true) > full - margin).any(axis=1).sum())
