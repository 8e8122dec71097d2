"""The flywheels' spin-up lasts long enough for the wheel motors to do it (igen_cli/bench/spinup.py).

A 0.5 s ramp to 2000 rpm asked the DGG's flywheel motor for 0.39 N m of its 0.22 N m: the wheel
started rendering 38 rad/s behind, and the wheel loop's catch-up was felt as 336 % in-band error.
"""

import math

import numpy as np
import pytest
from click.testing import CliRunner

from _devices import untuned_text
from igen_cli.bench.log import read_log
from igen_cli.bench.session import run_session
from igen_cli.bench.spinup import MIN_SPINUP_S, TORQUE_SHARE, ramp_torques, spinup_seconds
from igen_cli.commands.main import cli
from igen_cli.device import load_device
from igen_cli.errors import IgenError
from igen_cli.model import mass_matrix
from igen_cli.sim.scenario import Scenario

W2000 = 2000 * math.pi / 30


def test_the_ramps_torque_is_the_wheels_inertia_times_the_cosine_ramps_peak_acceleration():
    dev = load_device("dgg")
    k = dev.tree.motors.index("flywheel")
    J = mass_matrix(dev.tree, np.zeros(dev.tree.n_motors))[3 + k, 3 + k] + \
        dev.actuators["flywheel"].reflected_inertia_kg_m2
    # the ramp q_dot = w (1 - cos(pi t/T)) / 2, differentiated numerically at its steepest (t = T/2)
    T, h = 0.7, 1e-6
    qd = lambda t: W2000 * (1 - math.cos(math.pi * t / T)) / 2
    assert ramp_torques(dev, W2000, T)["flywheel"] == pytest.approx(J * (qd(T / 2 + h) - qd(T / 2 - h)) / (2 * h),
                                                                     rel=1e-6)


@pytest.mark.parametrize("name", ["dgg", "prototype", "flywheels"])
@pytest.mark.parametrize("rpm", [0, 500, 2000])
def test_the_automatic_spinup_asks_each_wheel_motor_for_at_most_its_share(name, rpm):
    dev = load_device(name)
    w = rpm * math.pi / 30
    T, note = spinup_seconds(dev, w, None)
    assert T >= MIN_SPINUP_S and note.startswith("automatic")
    asked = ramp_torques(dev, w, T)
    share = max(asked[m] / dev.actuators[m].peak_torque_Nm for m in asked)
    assert share <= TORQUE_SHARE + 1e-12
    assert T == MIN_SPINUP_S or share == pytest.approx(TORQUE_SHARE)    # and no longer than it must be


def test_a_spinup_the_motor_cannot_drive_is_refused_with_the_figure(tmp_path):
    dev = load_device("dgg")
    with pytest.raises(IgenError, match=r"asks 0\.3\d+ N m of its 0\.22\d* N m peak; give at least 0\.8\d* s"):
        spinup_seconds(dev, W2000, 0.5)
    assert spinup_seconds(dev, W2000, 1.0) == (1.0, "set in bench.spinup_s")     # feasible: kept as asked
    with pytest.raises(IgenError) as exc:
        spinup_seconds(dev, W2000, 0.5)
    given = float(str(exc.value).split("give at least ")[1].split(" s")[0])
    assert spinup_seconds(dev, W2000, given)[0] == given          # the time the refusal gives is accepted
    with pytest.raises(IgenError, match="give at least"):
        spinup_seconds(dev, W2000, 0.0)                              # no ramp at all to 2000 rpm: refused
    assert spinup_seconds(dev, 0.0, 0.0)[0] == 0.0                   # wheels at rest: nothing to spin up
    p = tmp_path / "dgg-fast-spinup.yaml"
    p.write_text(untuned_text("dgg") + "bench:\n  spinup_s: 0.5\n")
    res = CliRunner().invoke(cli, ["run", str(p), "--wheel-rpm", "2000", "--duration", "0.5", "--out",
                                   str(tmp_path / "out")])
    assert res.exit_code == 1 and "Traceback" not in res.output
    assert "dgg-fast-spinup.yaml:" in res.output and "bench.spinup_s" in res.output and "give at least" in res.output


def test_the_wheel_starts_rendering_at_its_speed_without_saturating(tmp_path):
    """The DGG at 2000 rpm: rendering starts with the flywheel within 1 % of its speed, and neither the
    spin-up nor the first rendering second saturates a drive on more than 1 % of the ticks."""
    dev = load_device("dgg")
    r = run_session(dev, Scenario().with_(wheel_speed_rpm=2000.0, duration_s=1.0), tmp_path / "run")
    cols, d = read_log(tmp_path / "run" / "log")
    c = {name: k for k, name in enumerate(cols)}
    assert r.summary["bench"]["spinup_s"] == pytest.approx(spinup_seconds(dev, W2000, None)[0])
    assert r.summary["bench"]["spinup"].startswith("automatic: flywheel")
    first = int(np.argmax(d[:, c["phase"]] == 2))
    k = dev.tree.motors.index("flywheel") + 1
    assert d[first, c[f"dq{k}"]] == pytest.approx(W2000, rel=0.01)
    peak = dev.actuators["flywheel"].peak_torque_Nm
    assert np.mean(np.abs(d[:, c[f"tau_cmd{k}"]]) >= peak * (1 - 1e-9)) < 0.01
