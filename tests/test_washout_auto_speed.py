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
