"""The smoothing lets the integrator take long steps on a real-looking log (counted, never timed)."""

from _motions import vigorous_hand
from igen_cli.device import load_device
from igen_cli.sim.motion import SampledMotion
from igen_cli.sim.scenario import Scenario
from igen_cli.sim.simulate import simulate


def test_a_noisy_vigorous_log_needs_few_evaluations():
    # the former GCV smoothing spline needed ~8500-11000 right-hand sides per second of such a motion
    # at the default tolerances; low-passed and quintic, ~1000 (flywheels)
    t, w = vigorous_hand(6.0, 200.0, seed=3)
    m = SampledMotion(t, w)
    r = simulate(load_device("flywheels"), Scenario().with_(motion=m, duration_s=m.duration))
    assert r.success and r.residuals["rendering"] < 1e-9
    assert r.stats["nfev"] / m.duration < 2500
