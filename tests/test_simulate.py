"""igen simulate: the paper's scenario and random ones, with the built-in proofs (issue 3)."""

import numpy as np
import pytest

from igen_cli.device import load_device
from igen_cli.model import dynamics
from igen_cli.sim.motion import AxisSine, SampledMotion, SineSum
from igen_cli.sim.scenario import Scenario
from igen_cli.sim.simulate import simulate

DEVICES = ("dgg", "flywheels", "prototype")


@pytest.fixture(scope="module")
def devices():
    return {name: load_device(name) for name in DEVICES}


@pytest.mark.parametrize("name", ["dgg", "flywheels"])
def test_paper_scenario(devices, name):
    r = simulate(devices[name], Scenario())
    assert r.success, r.message
    assert r.t[-1] == pytest.approx(2.5) and r.t.size == 2501
    assert r.residuals["rendering"] < 1e-9
    assert r.residuals["energy"] < 1e-6
    # the motion is eq. (9): |Omega| peaks at A 2 pi f
    assert np.linalg.norm(r.omega, axis=1).max() == pytest.approx(np.radians(60) * 2 * np.pi * 0.4, rel=1e-9)


@pytest.mark.parametrize("name", DEVICES)
def test_own_inertia_at_rest_leaves_motors_still(devices, name):
    dev = devices[name]
    q0 = np.zeros(dev.tree.n_motors)
    own = dynamics.locked_inertia(dev.tree, q0)
    r = simulate(dev, Scenario().with_(inertia_kg_m2=own, wheel_speed_rpm=0.0, duration_s=1.0))
    assert r.success
    assert np.abs(r.ddq).max() < 1e-9
    assert np.abs(r.dq).max() < 1e-9
    # the user then feels exactly the rigid device
    np.testing.assert_allclose(r.tau_a, r.tau_des, atol=1e-12)


def _random_scenario(rng, device):
    axis = rng.normal(size=3)
    Ia_axes = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    ref = float(np.trace(device.reference_inertia) / 3)
    Ia = Ia_axes @ np.diag(rng.uniform(0.3, 2.5, 3) * ref) @ Ia_axes.T
    return Scenario().with_(
        name="random", motion=AxisSine(tuple(axis), np.radians(rng.uniform(5, 45)), rng.uniform(0.2, 1.5)),
        inertia_kg_m2=Ia, wheel_speed_rpm=float(rng.uniform(0, 3000)), duration_s=0.8, rate_hz=500.0)


@pytest.mark.parametrize("name", DEVICES)
@pytest.mark.parametrize("seed", [1, 2])
def test_random_scenarios(devices, name, seed):
    rng = np.random.default_rng(seed * 100 + len(name))
    dev = devices[name]
    scenario = _random_scenario(rng, dev)
    r = simulate(dev, scenario, replay=(seed == 1))
    if r.status == "singular":   # allowed, but then it must say where and when
        assert "singular" in r.message and r.failure["t_s"] > 0
        return
    assert r.success, r.message
    assert r.residuals["rendering"] < 1e-9
    assert r.residuals["energy"] < 1e-6
    if r.replay:
        assert r.replay["status"] == "ok"
        assert r.replay["omega_error"] < 1e-6


def test_singularity_stops_and_keeps_samples(devices):
    dev = devices["dgg"]
    r = simulate(dev, Scenario().with_(wheel_speed_rpm=0.0, inertia_kg_m2=0.0,
                                       initial_angles_rad={"gimbal2": np.radians(80)}))
    assert r.status == "singular"
    assert 0.5 < r.failure["t_s"] < 2.5
    assert r.t.size > 100 and r.t[-1] <= r.failure["t_s"]
    # the stop is located where the threshold is crossed, not at a trial point of an overshooting step:
    # the samples reach it and the closest approach is the threshold itself
    assert r.failure["t_s"] - r.t[-1] < 1.0 / r.scenario.rate_hz
    assert r.failure["measure"] == pytest.approx(r.scenario.singularity_threshold, rel=1e-6)
    assert r.measure.min() == pytest.approx(r.scenario.singularity_threshold, rel=0.1)
    assert "gimbal2 = 8" in r.message and "sigma_min/sigma_max" in r.message
    assert np.all(np.isfinite(r.tau_m))


def test_sum_of_sines_and_csv_motion(devices, tmp_path):
    motion = SineSum((AxisSine((1, 0, 0), 0.3, 0.5), AxisSine((0, 1, 1), 0.2, 1.1, 0.4)))
    t = np.linspace(0, 2, 401)
    w, dw = motion(t)
    r = simulate(devices["flywheels"], Scenario().with_(motion=motion, duration_s=1.0))
    assert r.success and r.residuals["rendering"] < 1e-9
    # a noisy IMU log of the same motion: the smoothing spline recovers Omega and its derivative
    rng = np.random.default_rng(0)
    noisy = w + rng.normal(scale=np.radians(0.05), size=w.shape)   # ~0.05 deg/s rms gyro noise
    path = tmp_path / "imu.csv"
    np.savetxt(path, np.column_stack([t, noisy]), delimiter=",", header="t,wx,wy,wz", comments="")
    sampled = SampledMotion.from_csv(path)
    ws, dws = sampled(t[20:-20])
    assert np.abs(ws - w[20:-20]).max() < 5e-3
    assert np.abs(dws - dw[20:-20]).max() < 0.05 * np.abs(dw).max()
