"""The nutation damper of the motor references (igen_cli.control.nutation, issue 9).

Its frequency by two routes (closed form and the eigenvalues of eq. 8's linearised free reference
dynamics) per device and wheel speed; the design (on where the mode lies above the band, the damping
ratio it was designed for; weak, its in-band cost bounded, where the corner lies in the band; off and
why where there is no mode); the compiled step against a textbook RK4 of the
damped reference dynamics; a kicked reference that rings forever without the damper and decays with
it; a bench run at 1000 rpm where the mode grows without it; the device-file key's validation."""

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

from igen_cli.bench.backends import bench_config
from igen_cli.bench.log import read_log
from igen_cli.bench.session import run_session
from igen_cli.control import nutation
from igen_cli.control.reference import advance_reference
from igen_cli.device import load_device
from igen_cli.errors import DeviceFileError
from igen_cli.model.fast import FastRenderer
from igen_cli.sim.motion import AxisSine
from igen_cli.sim.precheck import FadedMotion
from igen_cli.sim.scenario import Scenario
from _devices import untuned_text

AUTO = {"mode": "auto", "zeta": 0.02, "corner_ratio": 3.0}


def _renderer(name, ratio=1.0):
    dev = load_device(name)
    return dev, FastRenderer(dev.tree, ratio * np.asarray(dev.reference_inertia, float), threshold=None)


@pytest.mark.parametrize("name", ["dgg", "dgg-tree", "prototype", "flywheels"])
@pytest.mark.parametrize("rpm", [250.0, 500.0, 1000.0, 2000.0, -1000.0, 4000.0])
def test_the_two_routes_to_the_nutation_frequency_agree(name, rpm):
    dev, r = _renderer(name)
    w = rpm * np.pi / 30
    closed, lin = nutation.closed_form_hz(dev.tree, w), nutation.linearised_hz(r, w)
    assert lin == pytest.approx(closed, rel=1e-6, abs=1e-9)
    if name == "flywheels":          # wheels fixed in the frame: no gimbal, no mode
        assert closed == 0.0
    else:
        assert closed > 0 and closed == pytest.approx(nutation.closed_form_hz(dev.tree, 2 * w) / 2, rel=1e-9)


def test_the_dgg_mode_is_the_wheel_momentum_over_its_transverse_inertia():
    dev, r = _renderer("dgg")
    w = 1000 * np.pi / 30
    fw = dev.tree.body("flywheel")
    polar, transverse = np.diag(np.asarray(fw.inertia))[2], np.diag(np.asarray(fw.inertia))[0]
    assert nutation.linearised_hz(r, w) == pytest.approx(polar * w / (2 * np.pi * transverse), rel=1e-9)
    assert nutation.linearised_hz(r, w) == pytest.approx(33.2, abs=0.05)        # issue 9: measured 32.5-33.7 Hz
    assert nutation.linearised_hz(r, 0.0) == 0.0


def test_the_prototype_mode_at_2000_rpm_is_the_issues_5_hz():
    dev, r = _renderer("prototype")
    assert nutation.linearised_hz(r, 2000 * np.pi / 30) == pytest.approx(5.08, abs=0.01)


@pytest.mark.parametrize("rpm", [500.0, 1000.0, 2000.0])
def test_the_design_reaches_its_damping_ratio_above_the_band(rpm):
    dev, r = _renderer("dgg", 1.5)
    w = rpm * np.pi / 30
    d = nutation.design(r, w, AUTO, 5.0)
    assert d.on and d.corner_hz > 5.0
    assert d.corner_hz == pytest.approx(d.frequency_linearised_hz / 3)
    assert d.damping_ratio == pytest.approx(0.02, rel=0.02)
    assert nutation.damping_ratio(r, w, d.nut) == pytest.approx(d.damping_ratio)
    assert abs(nutation.damping_ratio(r, w, nutation.params(dev.tree, 0.0, d.corner_hz))) < 1e-6  # undamped without
    gimbals = [k for k, m in enumerate(dev.tree.motors) if m not in dev.tree.wheels]
    assert np.all(d.nut[0, gimbals] == d.c_per_s) and np.all(np.delete(d.nut[0], gimbals) == 0)
    note = d.note()
    assert note["damping"] == "on" and note["c_per_s"] == d.c_per_s and note["frequency_hz"] > 0


@pytest.mark.parametrize("name, rpm, why", [
    ("dgg", 0.0, "wheels at rest"),
    ("flywheels", 2000.0, "fewer than two gimbals"),
])
def test_the_damper_is_off_where_there_is_no_mode(name, rpm, why):
    dev, r = _renderer(name)
    d = nutation.design(r, rpm * np.pi / 30, AUTO, 5.0)
    assert not d.on and why in d.reason and d.note()["damping"] == "off"
    assert not np.any(d.nut)


@pytest.mark.parametrize("name, rpm", [("prototype", 2000.0), ("prototype", 1000.0), ("dgg", 250.0)])
def test_inside_the_band_the_damper_is_weak_its_cost_bounded(name, rpm):
    """Corner inside the band (prototype 5.08 / 2.54 Hz -> 1.69 / 0.85 Hz; DGG 250 rpm 8.3 -> 2.8 Hz):
    ``c`` capped so that ``c |HP2(f)| / (2 pi f)`` stays at or below 1 % over the band: checked on a
    dense grid with scipy's Butterworth high-pass (the second route to the cap's closed form)."""
    from scipy.signal import freqs
    dev, r = _renderer(name)
    w = rpm * np.pi / 30
    d = nutation.design(r, w, AUTO, 5.0)
    assert d.on and d.corner_hz < 5.0 and "rendering band" in d.reason and "weak" in d.reason
    f = np.geomspace(1e-3, 5.0, 20001)
    b, a = butter(2, 2 * np.pi * d.corner_hz, "high", analog=True)
    hp = np.abs(freqs(b, a, 2 * np.pi * f)[1])
    cost = d.c_per_s * hp / (2 * np.pi * f)
    assert cost.max() == pytest.approx(nutation.IN_BAND_COST, rel=1e-4)
    assert 0.002 < d.damping_ratio < 0.02                  # weak, but a decay: about 0.004
    assert nutation.damping_ratio(r, w, d.nut) == pytest.approx(d.damping_ratio)


def test_off_in_the_device_file_is_off():
    _, r = _renderer("dgg")
    d = nutation.design(r, 1000 * np.pi / 30, dict(AUTO, mode="off"), 5.0)
    assert not d.on and "nutation_damping: off" in d.reason and d.frequency_hz > 30


def _textbook_damped_rk4(r, nut, ref, om, dom, dt):
    """RK4 by the textbook over the state (q, v, x1, x2): q' = v, v' = eq. 8 - c y, x1' = x2,
    x2' = y = v - wc^2 x1 - bw x2 for the damped motors (no washout)."""
    c, wc2, bw = nut[0], nut[1], nut[2]

    def f(s):
        q, v, x1, x2 = s
        y = v - wc2 * x1 - bw * x2
        a = np.asarray(r.render_one(q, om + f.s * dom, v, dom)[0]) - c * y
        on = c != 0                        # undamped motors: no filter state
        return np.array([v, a, x2 * on, y * on])
    s0 = np.array([ref[0], ref[1], nut[3], nut[4]])
    f.s = 0.0
    k1 = f(s0)
    f.s = dt / 2
    k2 = f(s0 + dt / 2 * k1)
    k3 = f(s0 + dt / 2 * k2)
    f.s = dt
    k4 = f(s0 + dt * k3)
    return s0 + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_the_compiled_step_is_textbook_rk4_of_the_damped_references():
    dev, r = _renderer("dgg", 1.5)
    n = dev.tree.n_motors
    rng = np.random.default_rng(3)
    nut = nutation.design(r, 1000 * np.pi / 30, AUTO, 5.0).fresh()
    nut[3:] = rng.normal(scale=0.01, size=(2, n)) * (nut[0] != 0)
    ref = np.array([rng.normal(scale=0.3, size=n), rng.normal(scale=2.0, size=n)])
    om, dom, dt = rng.normal(size=3), rng.normal(size=3), 1e-3
    expected = _textbook_damped_rk4(r, nut, ref, om, dom, dt)
    got, got_nut, out = ref.copy(), nut.copy(), np.empty(2 * n + 4)
    advance_reference(r._ti, r._tf, got, om, dom, np.zeros((5, n)), 0.0, dt, r._buf, out, 0.0, got_nut)
    np.testing.assert_allclose(got, expected[:2], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(got_nut[3:], expected[2:], rtol=1e-12, atol=1e-16)
    np.testing.assert_array_equal(got_nut[:3], nut[:3])
    # off (zeros) is eq. (8) bit for bit, and so is no damper array at all
    a, b = ref.copy(), ref.copy()
    advance_reference(r._ti, r._tf, a, om, dom, np.zeros((5, n)), 0.0, dt, r._buf, out, 0.0, np.zeros((5, n)))
    advance_reference(r._ti, r._tf, b, om, dom, np.zeros((5, n)), 0.0, dt, r._buf, out, 0.0)
    np.testing.assert_array_equal(a, b)


def _kicked_nutation(nut, seconds=2.0, rate=1000.0, kick_rad_s=0.5, name="dgg", ratio=0.5, rpm=1000.0,
                     band_hz=(25.0, 45.0)):
    """The DGG at 1000 rpm, references alone along eq. (9) (true Omega, 0.3 s fade-in, no bench),
    gimbal 1's reference rate kicked by ``kick_rad_s`` at 0.5 s: the 25-45 Hz rms of the gimbals'
    rates in the last 0.25 s over the 0.25 s after the kick (or another device, speed and band)."""
    dev, r = _renderer(name, ratio)
    tree, n, dt = dev.tree, dev.tree.n_motors, 1.0 / rate
    wheel = np.array([m in tree.wheels for m in tree.motors])
    ref = np.array([np.zeros(n), np.where(wheel, rpm * np.pi / 30, 0.0)])
    nut = nut.copy()
    motion, steps, wash, out = FadedMotion(AxisSine(), 0.3), int(seconds * rate), np.zeros((5, n)), np.empty(2 * n + 4)
    rates = np.empty((steps, int((~wheel).sum())))
    for k in range(steps):
        t = k * dt
        w, dw = motion(float(t))
        if k == int(0.5 * rate):
            ref[1, 0] += kick_rad_s
        advance_reference(r._ti, r._tf, ref, w, dw, wash, t, dt, r._buf, out, 0.0, nut)
        rates[k] = ref[1][~wheel]
    band = sosfiltfilt(butter(4, list(band_hz), "band", fs=rate, output="sos"), rates, axis=0)
    m, k0 = int(0.25 * rate), int(0.55 * rate)
    return float(np.sqrt(np.mean(band[-m:] ** 2)) / np.sqrt(np.mean(band[k0:k0 + m] ** 2)))


def test_a_kicked_reference_rings_without_the_damper_and_decays_with_it():
    dev, r = _renderer("dgg", 0.5)
    d = nutation.design(r, 1000 * np.pi / 30, AUTO, 5.0)
    assert _kicked_nutation(np.zeros_like(d.nut)) > 0.8          # undamped: 1.2 s later, as rung
    # damped at zeta w_n = 4.2/s: exp(-4.2 x 1.2) = 0.006 (and the check can tell: 0.8 above)
    assert _kicked_nutation(d.nut) < 0.02


def test_the_weak_damper_still_takes_the_prototypes_mode_down():
    """Prototype at 2000 rpm, 2.5 I_t (its 600-s map point that rang at 7 Hz from 250 s): kicked, the
    mode (5-7 Hz along the motion) rings on undamped; with the weak damper (zeta ~0.004, 0.13/s) it
    has fallen to exp(-0.13 x 20) ~ 7 % 20 s later."""
    dev, r = _renderer("prototype", 2.5)
    d = nutation.design(r, 2000 * np.pi / 30, AUTO, 5.0)
    kw = dict(seconds=21.0, name="prototype", ratio=2.5, rpm=2000.0, band_hz=(3.5, 9.0))
    assert _kicked_nutation(np.zeros_like(d.nut), **kw) > 0.6
    assert _kicked_nutation(d.nut, **kw) < 0.2


def _bench_nutation(mode, seconds=4.0):
    """A DGG bench run at 1000 rpm, 0.5 I_t (eq. 9, seed 0): the 25-45 Hz rms of the gimbals'
    reference rates in the last second of rendering and in its first."""
    dev = load_device("dgg")
    cfg = bench_config(dev, "sim")
    cfg["calibration_s"], cfg["spinup_s"] = 0.1, 0.5
    cfg["nutation_damping"] = dict(cfg["nutation_damping"], mode=mode)
    sc = Scenario().with_(duration_s=seconds, wheel_speed_rpm=1000.0, inertia_ratio=0.5)
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        res = run_session(dev, sc, tmp, config=cfg, seed=0, csv=False)
        cols, d = read_log(f"{tmp}/log")
    t, run = d[:, cols.index("t")], d[:, cols.index("phase")] == 2
    x = d[:, [cols.index("dq_ref1"), cols.index("dq_ref2")]]
    band = sosfiltfilt(butter(4, [25.0, 45.0], "band", fs=1000.0, output="sos"), x, axis=0)
    t0, t1 = t[run][0], t[run][-1]
    first, last = (t >= t0 + 0.25) & (t < t0 + 1.25), t >= t1 - 1.0
    return res, float(np.sqrt(np.mean(band[first] ** 2))), float(np.sqrt(np.mean(band[last] ** 2)))


def test_on_the_bench_the_mode_grows_without_the_damper_and_not_with_it():
    on, on_first, on_last = _bench_nutation("auto")
    off, off_first, off_last = _bench_nutation("off")
    assert on.summary["bench"]["nutation"]["damping"] == "on"
    assert off.summary["bench"]["nutation"]["damping"] == "off"
    assert off_last > 3.0 * off_first                 # measured 0.037 -> 0.131 rad/s (seed 0)
    assert on_last < 0.3 * off_last                   # held at the noise's level: 0.010 -> 0.012 rad/s


def _device_with(tmp_path, bench_text):
    p = tmp_path / "dgg-nut.yaml"
    p.write_text(untuned_text("dgg") + "bench:\n" + bench_text)
    return load_device(str(p))


@pytest.mark.parametrize("text, expected", [
    ("  nutation_damping: auto\n", {"mode": "auto", "zeta": 0.02, "corner_ratio": 3.0}),
    ("  nutation_damping: off\n", {"mode": "off", "zeta": 0.02, "corner_ratio": 3.0}),     # YAML's bare off
    ("  nutation_damping: 'off'\n", {"mode": "off", "zeta": 0.02, "corner_ratio": 3.0}),
    ("  nutation_damping: {zeta: 0.05}\n", {"mode": "auto", "zeta": 0.05, "corner_ratio": 3.0}),
    ("  nutation_damping: {zeta: 0.01, corner_ratio: 4}\n", {"mode": "auto", "zeta": 0.01, "corner_ratio": 4.0}),
    ("  loop_rate_hz: 1000\n", {"mode": "auto", "zeta": 0.02, "corner_ratio": 3.0}),       # the default
])
def test_the_device_file_key(tmp_path, text, expected):
    assert bench_config(_device_with(tmp_path, text), "sim")["nutation_damping"] == expected


@pytest.mark.parametrize("text, where, says", [
    ("  nutation_damping: on\n", "bench.nutation_damping", None),           # YAML's on is true: auto
    ("  nutation_damping: maybe\n", "bench.nutation_damping", "must be auto, off or a mapping"),
    ("  nutation_damping: 3\n", "bench.nutation_damping", "must be auto, off or a mapping"),
    ("  nutation_damping: {zeta: -1}\n", "bench.nutation_damping.zeta", "must be positive"),
    ("  nutation_damping: {zeta: 0.02, corner: 3}\n", "bench.nutation_damping.corner", "unknown key"),
    ("  nutation_damping: {corner_ratio: 1}\n", "bench.nutation_damping.corner_ratio", "must be >= 1.5"),
])
def test_the_device_file_key_is_validated_with_its_line(tmp_path, text, where, says):
    if says is None:
        assert bench_config(_device_with(tmp_path, text), "sim")["nutation_damping"]["mode"] == "auto"
        return
    with pytest.raises(DeviceFileError) as e:      # at load: the bench: section is validated there
        bench_config(_device_with(tmp_path, text), "sim")
    msg = str(e.value)
    assert where in msg and says in msg
    line = untuned_text("dgg").count("\n") + 2      # "bench:" then the key's line
    assert f"dgg-nut.yaml:{line}:" in msg
