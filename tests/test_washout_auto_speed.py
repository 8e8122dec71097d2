"""``--washout auto``'s speed (issue 10 part 4): the design's trial runs skip the reference checks
but judge the same torque, and its per-motor stages stop where a cutoff no longer helps."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from _motions import vigorous_hand
from igen_cli.control.steering import Steering
from igen_cli.control.washout_design import design_for_motion
from igen_cli.device import load_device
from igen_cli.sim.motion import SampledMotion
from igen_cli.sim.scenario import Scenario
from igen_cli.sim.simulate import simulate
from igen_cli.sim.washout import default_washout


@pytest.mark.parametrize("name", ["dgg", "prototype"])
def test_a_trial_run_judges_the_same_torque_as_a_checked_run(name):
    """``reference_samples=0`` (a trial of the washout design): no numpy reference, no energy
    balance, but the user's torque (eq. 5) and the motor states equal those of a run checked at
    every sample by the numpy reference's independent Newton-Euler route."""
    dev = load_device(name)
    t, w = vigorous_hand(3.0, seed=4, rms_rad_s=0.3)
    m = SampledMotion(t, w)
    sc = Scenario().with_(motion=m, duration_s=m.duration, inertia_ratio=1.5, rate_hz=200.0, rtol=1e-6, atol=1e-8)
    wo = default_washout(dev, sc, 0.3)
    steer = Steering.designed(dev)
    trial = simulate(dev, sc, washout=wo, steering=steer, reference_samples=0)
    full = simulate(dev, sc, washout=wo, steering=steer, reference_samples=None)
    assert trial.success and full.success
    assert trial.stats["reference_samples"] == 0 and "rendering" not in trial.residuals
    assert "energy" not in trial.residuals and full.residuals["rendering"] < 1e-8
    np.testing.assert_array_equal(trial.q, full.q)
    scale = np.abs(full.tau_a).max()
    np.testing.assert_allclose(trial.tau_a, full.tau_a, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(trial.tau_m, full.tau_m, rtol=0, atol=1e-9 * np.abs(full.tau_m).max())
    assert trial.residuals["torque_deviation"] == pytest.approx(full.residuals["torque_deviation"], rel=1e-6)


def _fake_device():
    tree = SimpleNamespace(motors=("g1", "g2", "w"), wheels=("w",), n_motors=3)
    acts = {m: SimpleNamespace(range_rad=1.0, max_speed_rad_s=10.0) for m in tree.motors}
    return SimpleNamespace(name="fake", tree=tree, actuators=acts)


class _FakeScenario:
    rtol, atol, rate_hz = 1e-10, 1e-12, 1000.0

    def with_(self, **kw):
        return self

    def initial_state(self, tree):
        return np.zeros(3), np.array([0.0, 0.0, 50.0])

    def motion(self, t):
        return np.zeros(3), np.zeros(3)

    def inertia(self, device):
        return np.eye(3)


def test_per_motor_stages_stop_where_a_cutoff_no_longer_helps(monkeypatch):
    """A design whose score worsens steadily below each motor's cutoff: the per-motor stages try one
    step down, see it worse and turn; the scan used to go on to the lowest cutoff (6 more runs per
    motor). Every candidate stays feasible (utilisation 0.5); the score is the sum over motors of
    ``|log(f / f_best)|`` with ``f_best`` = 0.8 Hz for the gimbals, 0.3 Hz for the wheel."""
    import igen_cli.control.washout_design as wd
    dev = _fake_device()
    monkeypatch.setattr(wd, "default_washout", lambda device, scenario, f, *a: _FakeWashout({m: f for m in
                                                                                             device.tree.motors}))
    monkeypatch.setattr(wd, "matched_start", lambda device, scenario: {m: 0.0 for m in device.tree.motors})
    best = {"g1": 0.8, "g2": 0.8, "w": 0.3}

    def sim(device, scenario, washout, give_up=None):      # never gives up: every candidate is inside its limits
        return SimpleNamespace(device=device, success=True, status="ok", t=np.arange(5.0),
                               q=np.full((5, 3), 0.5), dq=np.zeros((5, 3)), cut=washout.cut)

    def score(r):
        return sum(abs(math.log(r.cut[m] / best[m])) for m in best)

    d = design_for_motion(dev, _FakeScenario(), sim, score, dampings=(wd.BUTTERWORTH,), try_none=False)
    assert d.feasible and {m: round(f.cutoff_hz, 3) for m, f in d.washout.filters.items()} == best
    per_motor = [c for c in d.candidates if c["stage"] in ("wheels", "gimbals")]
    # wheel: 0.5 (start) -> 0.3 better -> 0.17 worse: stop down; up from 0.5: 0.8 worse. Gimbals:
    # down 0.5 worse; up 1.3 worse (the common stage chose 0.8)
    assert len(per_motor) <= 8, [(c["stage"], c.get("motors"), c.get("cutoff_hz")) for c in per_motor]


class _FakeWashout:
    def __init__(self, cut, damping=None):
        self.cut = dict(cut)
        self.filters = {m: SimpleNamespace(cutoff_hz=f, damping=0.7071, order=2) for m, f in self.cut.items()}

    def with_cutoffs(self, cut):
        return _FakeWashout({**self.cut, **cut})

    def with_dampings(self, d):
        return self


def test_ok_needs_the_final_render_inside_the_motor_limits(tmp_path, monkeypatch):
    """The design judges its trials on a 200 Hz grid at loose tolerances; the final render's own peaks
    are checked too (``washout_design.final_utilisation``): a motor beyond its limit there is
    ``rendering-error`` (exit 21) naming it, never ``ok``."""
    import json

    from click.testing import CliRunner

    import igen_cli.control.washout_design as wd
    from _motions import write_igen_csv
    from igen_cli.commands.main import cli
    t, w = vigorous_hand(4.0, seed=6, rms_rad_s=0.2)
    log = write_igen_csv(tmp_path / "hand.csv", t, w)
    args = ["simulate", "flywheels", "--motion-csv", str(log), "--inertia-ratio", "1.5", "--washout", "auto",
            "--out", str(tmp_path / "out"), "--json"]
    res = CliRunner().invoke(cli, args)
    s = json.loads(res.stdout)
    assert res.exit_code == 0 and s["status"] == "ok"
    assert 0 < max(s["washout_design"]["final_utilisation"].values()) <= 1.0
    real = wd.utilisation

    def final_over(result, lim, home, margin):          # the trials (200 Hz) as they are; the final 1.2 x
        u = real(result, lim, home, margin)
        return {m: 1.2 for m in u} if result.scenario.rate_hz > 200 else u
    monkeypatch.setattr(wd, "utilisation", final_over)
    res = CliRunner().invoke(cli, args)
    s = json.loads(res.stdout)
    assert res.exit_code == 21 and s["status"] == "rendering-error"
    assert "wheel_x to 1.2 x its limit" in s["message"]


def _trial_scenario(device, seconds=6.0, seed=1, rms=0.3):
    t, w = vigorous_hand(seconds, seed=seed, rms_rad_s=rms)
    m = SampledMotion(t, w)
    return Scenario().with_(motion=m, duration_s=m.duration, inertia_ratio=1.5)


@pytest.mark.parametrize("name, cutoff_hz", [("prototype", 0.3), ("prototype", 0.02), ("dgg", 0.3), ("dgg", 0.02),
                                             ("flywheels", 0.1)])
def test_a_trial_judges_the_torque_simulate_computes(name, cutoff_hz):
    """``simulate_trial`` (the design's candidates): the same states as ``simulate`` on the same grid,
    and the user's torque ``tau_7 + M12 r`` where eq. 8 is exact, the law and Newton-Euler where the
    robust inverse damps it, equal to ``simulate(..., reference_samples=0)``'s to rounding (and with
    it the verdict the candidates are ranked by); the damped samples are exercised (the prototype at
    0.02 Hz drifts into them)."""
    from igen_cli.sim.simulate import simulate_trial
    from igen_cli.sim.washout import rendering_score
    from igen_cli.sim.verdict import device_tolerance
    dev = load_device(name)
    sc = _trial_scenario(dev).with_(rtol=1e-3, atol=1e-5, rate_hz=200.0)
    wo = default_washout(dev, sc, cutoff_hz)
    steer = Steering.designed(dev)
    ref = simulate(dev, sc, washout=wo, steering=steer, reference_samples=0)
    trial = simulate_trial(dev, sc, washout=wo, steering=steer)
    assert trial.status == ref.status and np.array_equal(trial.t, ref.t)
    np.testing.assert_array_equal(trial.q, ref.q)
    np.testing.assert_array_equal(trial.dq, ref.dq)
    np.testing.assert_allclose(trial.tau_a, ref.tau_a, rtol=0, atol=1e-12 * np.abs(ref.tau_a).max())
    np.testing.assert_allclose(trial.tau_des, ref.tau_des, rtol=0, atol=1e-12 * np.abs(ref.tau_des).max())
    damped = int((~(ref.measure >= steer.describe()["singularity_robust_inverse"]["sr_threshold"])).sum())
    assert trial.damped_samples >= damped           # never misses one (a few more only cost time)
    if (name, cutoff_hz) == ("prototype", 0.02):
        assert damped > 0
    score = rendering_score(device_tolerance(dev))
    assert score(trial) == pytest.approx(score(ref), rel=1e-9)


def test_a_trial_given_up_keeps_its_peaks_so_far():
    """``give_up`` ends a trial (status ``stopped``) where it says so, with the rows up to there."""
    from igen_cli.sim.simulate import simulate_trial
    dev = load_device("prototype")
    sc = _trial_scenario(dev).with_(rtol=1e-3, atol=1e-5, rate_hz=200.0)
    wo = default_washout(dev, sc, 0.3)
    whole = simulate_trial(dev, sc, washout=wo, steering=Steering.designed(dev))
    seen = []
    part = simulate_trial(dev, sc, washout=wo, steering=Steering.designed(dev),
                          give_up=lambda t, q, dq: seen.append(t[-1]) or t[-1] > 2.0)
    assert whole.success and part.status == "stopped" and not part.success and "given up" in part.message
    assert 2.0 < part.t[-1] < sc.duration_s and part.t[-1] == seen[-1]
    np.testing.assert_array_equal(part.q, whole.q[:part.t.size])


def _whole(steer):
    """The trial the design ran before ``simulate_trial``: ``simulate(..., reference_samples=0)``, whole."""
    def sim(d, s, washout):
        if not washout.active:
            return simulate(d, s, reference_samples=0)
        return simulate(d, s, washout=washout, steering=steer, reference_samples=0)
    return sim


def _common_scan(dev, sc, sim, score):
    """Every common cutoff of ``AUTO_CUTOFFS_HZ`` (none skipped), at the design's search tolerances:
    ``{cutoff: score}`` of those inside every limit."""
    import igen_cli.control.washout_design as wd
    search = sc.with_(rtol=1e-3, atol=1e-5, rate_hz=200.0)
    lim, home = wd.limits(dev), search.initial_state(dev.tree)[0]
    out = {}
    for f in wd.AUTO_CUTOFFS_HZ:
        r = sim(dev, search, default_washout(dev, sc, f))
        if r.success and max(wd.utilisation(r, lim, home, 0.0).values()) <= 1.0:
            out[f] = score(r)
    return out


@pytest.mark.parametrize("name, seconds, seed, rms", [("prototype", 6.0, 1, 0.3), ("dgg", 30.0, 1, 1.0)])
def test_the_faster_search_picks_what_an_exhaustive_one_does(name, seconds, seed, rms):
    """The design as ``--washout auto`` runs it (trials given up once their outcome is known, a
    candidate outside the limits never scored, the torque by ``simulate_trial``) against the same
    search with every trial run whole, evaluated and scored by ``simulate(..., reference_samples=0)``
    (the evaluation the design used before): the same washout, start and score, and never worse than
    the best feasible candidate either search saw. On the prototype's motion also against an
    exhaustive scan of every common cutoff (see the next test for the DGG's)."""
    import igen_cli.control.washout_design as wd
    from igen_cli.sim.washout import design_for_motion as fast_design
    from igen_cli.sim.washout import rendering_score
    from igen_cli.sim.verdict import device_tolerance
    dev = load_device(name)
    sc = _trial_scenario(dev, seconds, seed, rms)
    steer = Steering.designed(dev)
    fast = fast_design(dev, sc, steer)
    score = rendering_score(device_tolerance(dev))
    ref = wd.design_for_motion(dev, sc, _whole(steer), score, give_up=False)
    assert fast.feasible and ref.feasible and len(ref.candidates) >= 10
    assert [c["status"] for c in fast.candidates].count("stopped") >= 1     # the shortcut was taken
    assert fast.describe()["cutoffs_hz"] == ref.describe()["cutoffs_hz"]
    assert fast.describe()["damping"] == ref.describe()["damping"]
    assert fast.initial_rates_rad_s == ref.initial_rates_rad_s
    assert fast.score == pytest.approx(ref.score, rel=1e-9)
    for d in (fast, ref):
        assert fast.score <= min(c["score"] for c in d.candidates if c["feasible"]) * (1 + 1e-9)
    if name == "prototype":
        scan = _common_scan(dev, sc, _whole(steer), score)
        assert scan and fast.score <= min(scan.values()) * (1 + 1e-9)


def test_the_common_stage_finds_the_best_common_cutoff_along_a_brisk_motion():
    """Feasibility is not monotonic in the cutoff: the DGG along ``vigorous_hand(30, seed=1,
    rms=1.0)`` at 1.5 x breaks gimbal 1's speed at 0.3 Hz, not at 0.17 and 0.1 Hz, and a common
    0.1 Hz washout renders 1.4 % in band (worst window 1.9 %). The common stage stopped at the first
    infeasible cutoff and kept 0.63-0.8 Hz (score 1.2, rendering-error); it now tries every cutoff
    (those that break a limit given up early), and the design is no worse than the best of them."""
    from igen_cli.sim.washout import design_for_motion as fast_design
    from igen_cli.sim.washout import rendering_score
    from igen_cli.sim.verdict import device_tolerance
    dev = load_device("dgg")
    sc = _trial_scenario(dev, 30.0, 1, 1.0)
    steer = Steering.designed(dev)
    fast = fast_design(dev, sc, steer)
    scan = _common_scan(dev, sc, _whole(steer), rendering_score(device_tolerance(dev)))
    assert fast.score <= min(scan.values()) * (1 + 1e-9)


def test_the_integrator_gives_the_same_bits_wherever_its_inputs_start_in_memory():
    """The compiled loop's arithmetic does not depend on where numpy put the arrays it is given (the
    initial state, the motion's spline, the washout's gains, the packed tree) or its own scratch: it
    computes in cache-line-aligned arrays (``compiled_ode._aligned``). Before, the same trial came
    out with other last bits now and then (in about one process of three, a run in eight, with the
    allocator's state), which the robust inverse near a singular configuration grew into scores
    1e-10 to 6e-5 apart between two processes. A weak guard: the old code passed this test too in
    the process tried (the allocator's state is not under a test's control); the A/B of the design
    over processes is in docs/performance.md."""
    import igen_cli.sim.compiled_ode as C
    from igen_cli.sim.simulate import RenderingLaw, output_grid

    def shifted(a, by=8):                 # the same values starting ``by`` bytes past a 64-byte boundary
        a = np.ascontiguousarray(a)
        raw = np.zeros(a.nbytes + 128, np.uint8)
        off = (-raw.ctypes.data) % 64 + by
        out = raw[off:off + a.nbytes].view(a.dtype).reshape(a.shape)
        out[...] = a
        return out

    dev = load_device("prototype")
    sc = _trial_scenario(dev).with_(rtol=1e-3, atol=1e-5, rate_hz=200.0)
    wo = default_washout(dev, sc, 0.3)
    law = RenderingLaw(dev.tree, sc.inertia(dev), Steering.designed(dev))
    q0, dq0 = sc.initial_state(dev.tree)
    y0 = np.concatenate([q0, dq0])
    grid = output_grid(sc.duration_s, sc.rate_hz)
    runs, junk = [], []
    for by in (0, 8, 16, 24, 40, 0, 8, 16, 24, 40, 0, 8):
        junk.append(np.empty(3 * len(junk) + 1))        # the allocator's state moves between runs
        packed = tuple(shifted(x, by) if isinstance(x, np.ndarray) else x for x in C.pack_motion(sc.motion))
        r = C.integrate(law.fast, packed, wo, shifted(y0, by), sc.duration_s, sc.rtol, sc.atol, 0.0, False,
                        shifted(grid, by))
        runs.append(r.Y[:r.rows].copy())
    for r in runs[1:]:
        np.testing.assert_array_equal(r, runs[0])
