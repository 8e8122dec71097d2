"""The CSV's torques, recomputed from its states by an independent multibody engine (Pinocchio)."""

import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from igen_cli.commands.main import cli
from igen_cli.device import load_device

pytest.importorskip("pinocchio")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from peers import PinocchioLaw  # noqa: E402


@pytest.mark.parametrize("device,args", [
    ("dgg", ["--axis", "1,-2,0.5", "--amplitude-deg", "40", "--frequency-hz", "0.9", "--wheel-rpm", "2000",
             "--inertia", "4e-3,9e-3,6e-3"]),
    ("flywheels", ["--inertia-ratio", "2.5", "--wheel-rpm", "1200"]),
    ("prototype", ["--inertia-ratio", "1.5", "--wheel-rpm", "800", "--initial-deg", "gimbal2=20"]),
])
def test_csv_torques_agree_with_pinocchio(tmp_path, device, args):
    out = CliRunner().invoke(cli, ["simulate", device, "--out", str(tmp_path), "--duration", "1",
                                   "--rate", "100"] + args)
    assert out.exit_code == 0, out.output
    dev = load_device(device)
    n = dev.tree.n_motors
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(tmp_path / "timeseries.csv", delimiter=",", skiprows=1)
    col = {c: k for k, c in enumerate(header)}
    def cols(*names):
        return data[:, [col[c] for c in names]]
    w, dw = cols("wx", "wy", "wz"), cols("dwx", "dwy", "dwz")
    q, dq, ddq = (cols(*[f"{p}{k}" for k in range(1, n + 1)]) for p in ("q", "dq", "ddq"))
    tau_m = cols(*[f"tau_m{k}" for k in range(1, n + 1)])
    tau_a = cols("tau_a_x", "tau_a_y", "tau_a_z")
    peer = PinocchioLaw(dev.tree, np.eye(3))
    tau = np.array([peer.inverse_dynamics(*row) for row in zip(q, w, dq, dw, ddq)])
    np.testing.assert_allclose(tau[:, :3], tau_a, rtol=0, atol=1e-6 * np.abs(tau_a).max())
    np.testing.assert_allclose(tau[:, 3:], tau_m, rtol=0, atol=1e-6 * np.abs(tau_m).max())


def test_builtin_residual_is_independent_of_the_kernel():
    """``simulate``'s rendering residual recomputes the user's torque by the numpy reference, so a
    kernel that is a consistent model of the *wrong* device (here the wheel's gear ratio doubled in
    its packed tree) is caught, although it agrees with itself exactly."""
    from igen_cli.sim.scenario import Scenario
    from igen_cli.sim.simulate import RenderingLaw, _evaluate

    dev = load_device("dgg")
    scenario = Scenario().with_(duration_s=0.2)
    Ia = scenario.inertia(dev)
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 0.2, 21)
    q = rng.uniform(-1.0, 1.0, (t.size, 3))
    dq = rng.normal(0.0, 2.0, (t.size, 3)) + [0.0, 0.0, 200.0]
    good = _evaluate(dev, scenario, RenderingLaw(dev.tree, Ia), t, q, dq)
    assert good.residuals["rendering"] < 1e-9
    law = RenderingLaw(dev.tree, Ia)
    law.fast._tf[3] = 2.0                   # the wheel's ratio in the kernel's packed tree (tf[:nb])
    law.fast._resolve()                     # the kernel generated for the tree baked the ratio 1: choose again
    bad = _evaluate(dev, scenario, law, t, q, dq)
    assert bad.residuals["rendering"] > 1e-2
    # the kernel against itself would not have seen it
    omega, domega = scenario.motion(t)
    r = law.batch(q, omega, dq, domega)
    own = law.fast.inverse_dynamics_batch(q, omega, dq, domega, r.q_ddot)
    assert np.abs(own[:, :3] - r.tau_des).max() < 1e-9 * np.abs(r.tau_des).max()
