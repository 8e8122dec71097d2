"""The gimbal orbit of a run without wheel momentum must not be slid by the Omega lead (issue 9,
docs/explanation/estimation.md).

Eq. (8) leaves a 0-rpm device's gimbals on a neutrally stable orbit: whatever perturbs the reference
integration moves the orbit and nothing brings it back. The bench's lead (``Omega + lead Omega_dot``
with the un-led ``Omega_dot``) is such a perturbation, every tick, and it buys nothing without wheel
momentum (it exists for the gyroscopic terms). A reduced model shows it in seconds: the prototype's
reference integrated along eq. (9) from rest, fed the exact motion delayed as the estimate is (a
consistent late input), with the lead the bench would use.
"""

from __future__ import annotations

import numpy as np
import pytest

from igen_cli.bench.session import run_session
from igen_cli.config.bench import bench_config
from igen_cli.control.estimator import RateFilter, cutoff_hz, estimate_lag_s, omega_lead_s
from igen_cli.control.reference import advance_reference
from igen_cli.device import load_device
from igen_cli.model.fast import FastRenderer
from igen_cli.sim.motion import AxisSine
from igen_cli.sim.scenario import Scenario

PERIOD_TICKS = 2500          # eq. (9) at 0.4 Hz, 1 kHz loop
PERIODS = 10


def _orbit_growth_deg_per_period(lead_s, lag_s=5.85e-3):
    """Growth of the two gimbals' orbit extents (max - min per period, summed) in deg per period,
    fitted over periods 2..10 of the prototype at 0 rpm, 0.5 I_t, eq. (9) from rest; the law is fed
    the motion ``lag_s`` late and predicted forward by ``lead_s``."""
    dev = load_device("prototype")
    n = dev.tree.n_motors
    r = FastRenderer(dev.tree, Scenario().with_(inertia_ratio=0.5).inertia(dev), threshold=None).warmup()
    motion = AxisSine(phase_rad=np.pi / 2)            # at rest at t = 0: the reference starts consistent
    dt = 1e-3
    t = np.arange(PERIOD_TICKS * PERIODS) * dt
    w, dw = motion(np.maximum(t - lag_s, 0.0))
    w[t < lag_s], dw[t < lag_s] = 0.0, 0.0
    ref, out, wash = np.zeros((2, n)), np.empty(2 * n + 4), np.zeros((5, n))
    q = np.empty((t.size, 2))
    for k in range(t.size):
        advance_reference(r._ti, r._tf, ref, w[k], dw[k], wash, t[k], dt, r._buf, out, lead_s)
        q[k] = ref[0, :2]
    x = np.degrees(q).reshape(PERIODS, PERIOD_TICKS, 2)
    extent = (x.max(axis=1) - x.min(axis=1)).sum(axis=1)
    return float(np.polyfit(np.arange(1, PERIODS), extent[1:], 1)[0])


def test_the_lead_slides_a_neutral_orbit_and_a_consistent_late_input_does_not():
    """The mechanism (measured: 2.4 deg a period with the 5.85 ms lead, 0.37 without)."""
    led = _orbit_growth_deg_per_period(5.85e-3)
    late = _orbit_growth_deg_per_period(0.0)
    assert led > 1.5
    assert abs(late) < 0.25 * led


def _cfg(device):
    cfg = bench_config(device, "sim")
    cfg["calibration_s"], cfg["spinup_s"] = 0.1, 0.3
    cfg["estimator"] = {"kind": "rate-filter"}      # the rate filter's lead (the model observer takes none)
    return cfg


def test_a_run_without_wheel_momentum_gets_no_automatic_lead():
    """What the bench uses at 0 rpm keeps the orbit's growth at the consistent input's."""
    dev = load_device("prototype")
    cfg = _cfg(dev)
    f = RateFilter(cutoff_hz(cfg), 1.0 / cfg["loop_rate_hz"])
    lead = omega_lead_s(f, cfg, spinning=False)
    assert lead == 0.0
    assert abs(_orbit_growth_deg_per_period(lead)) < 0.6
    assert omega_lead_s(f, cfg, spinning=True) == estimate_lag_s(f, cfg)       # spinning: unchanged
    cfg["omega_lead_ms"] = 3.0                                                  # an explicit lead wins
    assert omega_lead_s(f, cfg, spinning=False) == pytest.approx(3e-3)


@pytest.mark.parametrize("rpm, lead_ms", [(0.0, 0.0), (500.0, None)])
def test_the_bench_reports_the_lead_it_used(tmp_path, rpm, lead_ms):
    dev = load_device("prototype")
    cfg = _cfg(dev)
    sc = Scenario().with_(wheel_speed_rpm=rpm, inertia_ratio=0.5, duration_s=0.2)
    s = run_session(dev, sc, tmp_path / "r", config=cfg, csv=False).summary
    # the rate filter the run chose (bench.omega_filter_hz unset: control/rate_loop.py)
    expect = (estimate_lag_s(RateFilter(s["estimator"]["cutoff_hz"], 1e-3), cfg) * 1e3 if lead_ms is None
              else lead_ms)
    assert s["estimator"]["omega_lead_ms"] == pytest.approx(expect)


def _extents_deg(eps, phase_deg, duration_s):
    """The gimbals' (min, max) over the first and the last 10 s of the exact law (eq. 8, the compiled
    integrator) along eq. (9) plus ``eps`` of its amplitude about a perpendicular axis at
    ``phase_deg``, faded in from rest as on the bench (momentum deficit zero); None if it stopped."""
    from igen_cli.sim.motion import SineSum
    from igen_cli.sim.precheck import FadedMotion
    from igen_cli.sim.simulate import simulate
    base = AxisSine()
    u = np.array(base.axis, float) / np.linalg.norm(base.axis)
    v = np.cross(u, [0.0, 0.0, 1.0])
    v /= np.linalg.norm(v)
    motion = SineSum((base, AxisSine(axis=tuple(v), amplitude_rad=eps * base.amplitude_rad,
                                     phase_rad=np.radians(phase_deg))))
    sc = Scenario(motion=FadedMotion(motion), inertia_ratio=0.5, wheel_speed_rpm=0.0, duration_s=duration_s,
                  rate_hz=100.0)
    r = simulate(load_device("prototype"), sc, reference_samples=0)
    if r.status != "ok":
        return None, r.t[-1]
    q = np.degrees(r.q[:, :2])
    first, last = q[r.t < 10.0], q[r.t > duration_s - 10.0]
    return (np.r_[first.min(0), first.max(0)], np.r_[last.min(0), last.max(0)]), r.t[-1]


def test_the_orbit_walk_is_the_motions_enclosed_area():
    """Why a 0-rpm orbit walks on the bench although eq. (9) alone keeps it periodic: with no wheel
    momentum eq. (8) holds the momentum deficit ``M11 Omega + M12 q_dot - I_a Omega`` at zero, a
    velocity-level constraint, so the gimbals follow ``g_dot = B(g) Omega``, a driftless system.
    Along a rotation about one fixed axis (eq. 9, or eq. 9 plus an in-phase component: another
    fixed axis) they go back and forth along one curve, periodic; a motion that encloses area (an
    off-axis component in quadrature) moves them across curves by the Lie bracket every period.
    2 % in quadrature stops the law singular within seconds; 0.05 %, the bench's size (the hand's
    spring-damper never moves the frame exactly about one axis), reproduces the bench's walk (gimbal
    1 from -14..57 to -29..78 deg in 400 s; the bench, seed 0: -31..77 deg at 432 s)."""
    (start, end), t_end = _extents_deg(0.0, 0.0, 120.0)
    np.testing.assert_allclose(end, start, atol=0.01)            # one fixed axis: periodic (1e-5 deg measured)
    (start, end), t_end = _extents_deg(0.02, 0.0, 120.0)
    np.testing.assert_allclose(end, start, atol=0.05)            # in phase: still one fixed axis
    extents, t_end = _extents_deg(0.02, 90.0, 120.0)
    assert extents is None and t_end < 30.0                      # in quadrature: singular within seconds
    (start, end), _ = _extents_deg(0.0005, -90.0, 120.0)
    # 0.05 %: gimbal 1's orbit spreads (+3.9 deg at its top, -3.6 at its bottom, in 110 s), gimbal 2's top too
    assert end[2] - start[2] > 2.0 and start[0] - end[0] > 2.0 and end[3] - start[3] > 2.0
