"""The band need (issue 10, s5): what the full model asks of the motors along a motion's in-band
content alone, the figure --washout auto explains a failed design with (igen_cli.sim.precheck)."""

import math

import numpy as np
import pytest

from _motions import vigorous_hand
from igen_cli.device import load_device
from igen_cli.sim import precheck
from igen_cli.sim.motion import SampledMotion
from igen_cli.sim.scenario import Scenario
from igen_cli.sim.simulate import simulate


def _scenario(seconds=6.0, seed=4, rms=0.7, wheel=500.0):
    t, w = vigorous_hand(seconds, seed=seed, rms_rad_s=rms)
    m = SampledMotion(t, w)
    return Scenario(name="hand", motion=m, inertia_ratio=1.5, duration_s=m.duration, wheel_speed_rpm=wheel)


def test_the_band_need_is_the_full_models_own_peaks_checked_by_a_second_route():
    """The need is the peak of the full law's runs along the stretches (no washout), and the worst
    stretch, integrated again by scipy's stepped DOP853 with every reference check, gives the same
    peaks and renders eq. 7 of that content (the numpy Newton-Euler route): the figure is the model's."""
    dev = load_device("dgg")
    runs = []

    def sim(d, sc, **kw):
        r = simulate(d, sc, **kw)
        runs.append((sc, r))
        return r

    need = precheck.band_capacity(dev, _scenario(), simulate_fn=sim)
    assert need["windows"] == len(runs) >= 3
    k = dev.tree.motors.index("gimbal1")
    peaks = [float(np.abs(r.dq[:, k]).max()) for _, r in runs]
    assert need["motors"]["gimbal1"]["speed_rpm"] == pytest.approx(max(peaks) * 30 / math.pi, rel=1e-12)
    sc, r = runs[int(np.argmax(peaks))]
    check = simulate(dev, sc.with_(rtol=1e-8, atol=1e-10), engine="scipy", reference_samples=400)
    assert check.success and check.residuals["rendering"] < 1e-6
    assert float(np.abs(check.dq[:, k]).max()) == pytest.approx(max(peaks), rel=2e-3)
    # nothing of the DGG's is near a limit along a moderate hand's band (the doc's table)
    assert not need["shortfalls"] and need["min_measure"] > 0.2


def test_a_need_beyond_a_limit_names_the_motor_the_figure_and_the_limit():
    """The prototype at 500 rpm: its exact law along a moderate hand's band takes gimbal 2 past its
    60 deg range (measured: to gimbal lock), said with the figure from the full model."""
    dev = load_device("prototype")
    need = precheck.band_capacity(dev, _scenario(8.0, seed=1))
    travel = [s for s in need["shortfalls"] if s["kind"] == "travel" and s["motor"] == "gimbal2"]
    assert travel and travel[0]["need"] > 60.0 and travel[0]["limit"] == pytest.approx(60.0)
    assert travel[0]["need"] == pytest.approx(need["motors"]["gimbal2"]["travel_deg"])
    text = precheck.describe_shortfall(travel[0], need["band_hz"])
    assert text.startswith("gimbal2 needs ") and "deg of travel in the " in text and text.endswith("range 60 deg")
    assert precheck.limiting(need)                   # travel counts; torque alone would not
    assert all(s["kind"] != "torque" for s in precheck.limiting(need))


def test_the_tolerance_is_spent_on_the_bands_low_end():
    """No tolerance: the whole 0.5-5 Hz band; more tolerance: a higher low edge, never past 5 Hz."""
    dev = load_device("dgg")
    sc = _scenario()
    edges = [precheck.tolerated_low_edge(dev, sc, tol) for tol in (0.0, 0.05, 0.1, 0.3)]
    assert edges[0] == pytest.approx(0.5)
    assert all(a <= b for a, b in zip(edges, edges[1:])) and edges[2] > 0.5 and edges[-1] <= 5.0


def test_washout_auto_explains_only_a_design_that_fails(monkeypatch):
    """A design within tolerance costs no band-need run; one outside it carries the need and says
    whether the motors' limits or the washout fail (the DGG: the washout)."""
    from igen_cli.control.steering import Steering
    from igen_cli.sim import washout
    dev = load_device("dgg")
    calls = []
    real = precheck.band_capacity
    monkeypatch.setattr(precheck, "band_capacity", lambda *a, **k: calls.append(1) or real(*a, **k))
    gentle = _scenario(4.0, seed=2, rms=0.15).with_(rate_hz=200.0)
    d = washout.design_for_motion(dev, gentle, Steering())
    assert d.score <= 1.0 and d.band_need is None and not calls and d.describe()["band_need"] is None
    hard = _scenario(6.0, seed=1, rms=3.0).with_(rate_hz=200.0)
    d = washout.design_for_motion(dev, hard, Steering())
    assert d.score > 1.0 and calls and d.band_need is not None
    assert "fits the motors" in d.message and "the washout, not the device's size" in d.message


def test_washout_auto_renders_without_a_washout_where_eq8_alone_stays_inside_the_limits(tmp_path):
    """The design's first trial is eq. 8 with no washout: the flywheels (no range, wheels far below
    their speed limit) keep it and render eq. 7 exactly after one simulation; the DGG along a
    vigorous hand leaves its limits without one (its gimbals past their speed, or into gimbal lock where
    the exact law's trial stops) and the scan goes on."""
    import json

    from click.testing import CliRunner

    from _motions import write_igen_csv
    from igen_cli.commands.main import cli
    from igen_cli.control.steering import Steering
    from igen_cli.sim import washout
    t, w = vigorous_hand(6.0, seed=3, rms_rad_s=0.7)
    log = write_igen_csv(tmp_path / "hand.csv", t, w)
    res = CliRunner().invoke(cli, ["simulate", "flywheels", "--motion-csv", str(log), "--inertia-ratio", "1.5",
                                   "--washout", "auto", "--out", str(tmp_path / "out"), "--json"])
    s = json.loads(res.stdout)
    assert res.exit_code == 0 and s["status"] == "ok", s.get("message")
    wd = s["washout_design"]
    assert wd["cutoffs_hz"] == {} and [c["stage"] for c in wd["candidates"]] == ["none"] and s["washout"] is None
    assert s["verdict"]["band_0p5_5hz_error"] < 1e-6 and max(wd["final_utilisation"].values()) < 1.0
    d = washout.design_for_motion(load_device("dgg"), _scenario(6.0, seed=1, rms=1.5).with_(rate_hz=200.0),
                                  Steering())
    assert d.candidates[0]["stage"] == "none" and not d.candidates[0]["feasible"] and len(d.candidates) > 1
    assert d.candidates[0]["status"] == "singular" or max(d.candidates[0]["utilisation"].values()) > 1.0


def test_the_need_leaves_out_what_lies_below_the_band():
    """A slow hand rotation (0.1 Hz, 60 deg) is the washout's to remove: its band need is nil, while
    the same law along the unfiltered motion turns the prototype's gimbals by tens of degrees."""
    from igen_cli.sim.motion import AxisSine
    dev = load_device("prototype")
    sc = Scenario(name="slow", motion=AxisSine(axis=(1.0, 1.0, 1.0), amplitude_rad=math.radians(60.0),
                                               frequency_hz=0.1), inertia_ratio=1.5, duration_s=6.0,
                  wheel_speed_rpm=0.0)
    need = precheck.band_capacity(dev, sc)
    assert need["band_hz"][0] >= 0.5 and not need["shortfalls"]
    assert max(e["travel_deg"] for m, e in need["motors"].items() if "travel_deg" in e) < 1.0
    raw = simulate(dev, sc.with_(rate_hz=200.0), reference_samples=0)
    assert np.degrees(np.abs(raw.q[:, :2]).max()) > 10.0


def test_a_band_beyond_a_spinning_devices_gimbals_is_tried_with_the_wheels_at_rest():
    """The prototype's wheels at 500 rpm couple its gimbals gyroscopically: along a moderate hand's
    band its exact law leaves gimbal 2's range; with the wheels at rest the same content fits, and
    the explanation says so (a hint the user can act on: --wheel-rpm 0)."""
    from igen_cli.control.washout_design import MotionDesign
    from igen_cli.sim import washout
    from igen_cli.sim.verdict import device_tolerance
    dev = load_device("prototype")
    sc = _scenario(8.0, seed=1)
    d = MotionDesign(None, False, math.inf, [], "")
    washout.explain_with_band_need(d, dev, sc, device_tolerance(dev))
    assert precheck.limiting(d.band_need) and "asks beyond the motors" in d.message
    rest = d.band_need["wheels_at_rest"]
    assert not precheck.limiting(rest) and rest["motors"]["gimbal2"]["travel_deg"] < 60.0
    assert "with the wheels at rest (--wheel-rpm 0) the same content fits the motors" in d.message
    assert f"gimbal2 at most {rest['motors']['gimbal2']['travel_deg']:.0f} of 60 deg" in d.message
