"""--washout auto's wheel speed (issue 10): where the run's wheel speed is the default and its design
does not render within tolerance, the design is made again with the wheels at rest and the better
one kept and said (igen_cli.sim.washout.design_for_motion, ``wheel_speeds_rpm``)."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from _motions import vigorous_hand, write_igen_csv
from igen_cli.commands.main import cli
from igen_cli.control.steering import Steering
from igen_cli.device import load_device
from igen_cli.sim.motion import SampledMotion
from igen_cli.sim.scenario import Scenario, load_scenario
from igen_cli.sim.washout import design_for_motion

# a moderate hand motion (0.5 rad/s rms per axis, peaks ~2.5 rad/s): the prototype at 1.5 x renders it
# within tolerance with its wheels at rest and not at 500 rpm (docs/real-motions.md, "The wheel speed")
SECONDS, SEED, RMS = 10.0, 4, 0.5


def _scenario(wheel=500.0):
    t, w = vigorous_hand(SECONDS, seed=SEED, rms_rad_s=RMS)
    m = SampledMotion(t, w)
    return Scenario(name="hand", motion=m, inertia_ratio=1.5, duration_s=m.duration, rate_hz=200.0,
                    wheel_speed_rpm=wheel)


@pytest.fixture(scope="module")
def prototype():
    return load_device("prototype")


@pytest.fixture(scope="module")
def chosen(prototype):
    return design_for_motion(prototype, _scenario(), Steering.designed(prototype), wheel_speeds_rpm=(0.0,))


def test_the_wheels_at_rest_are_chosen_where_they_render_and_the_default_speed_does_not(prototype, chosen):
    """Both designs are said, the better kept; the scenario it gives renders with the wheels at rest,
    from the start that design chose."""
    assert chosen.wheel_speed_rpm == 0.0
    (r500, s500), (r0, s0) = [(w["wheel_speed_rpm"], w["score"]) for w in chosen.wheel_speeds]
    assert (r500, r0) == (500.0, 0.0)
    assert s500 > 1.0 >= s0 == chosen.score
    assert all(w["feasible"] for w in chosen.wheel_speeds)
    sims = [w["simulations"] for w in chosen.wheel_speeds]
    assert len(chosen.candidates) == sum(sims)
    assert [c["wheel_speed_rpm"] for c in chosen.candidates] == [500.0] * sims[0] + [0.0] * sims[1]
    sc = chosen.scenario(_scenario())
    q0, dq0 = sc.initial_state(prototype.tree)
    wheels = [k for k, m in enumerate(prototype.tree.motors) if m in prototype.tree.wheels]
    assert sc.wheel_speed_rpm == 0.0
    assert np.allclose(dq0[wheels], [chosen.initial_rates_rad_s.get(prototype.tree.motors[k], 0.0) for k in wheels])
    out = chosen.describe()
    assert out["wheel_speed_rpm"] == 0.0 and [w["wheel_speed_rpm"] for w in out["wheel_speeds"]] == [500.0, 0.0]
    json.dumps(out, allow_nan=False)


def test_where_neither_speed_renders_the_better_is_kept_and_the_message_says_which(prototype):
    """A brisker motion (1 rad/s rms): neither speed renders; the kept one is the lower score, the
    message names the speed it explains and both speeds' figures, and the band need is computed at
    the kept speed (wheels at rest: no 'wheels_at_rest' second need, a matched start is not a spin).
    A speed whose design found no washout inside the limits is JSON-safe (score null)."""
    t, w = vigorous_hand(SECONDS, seed=SEED, rms_rad_s=1.0)
    m = SampledMotion(t, w)
    sc = Scenario(name="brisk", motion=m, inertia_ratio=1.5, duration_s=m.duration, rate_hz=200.0)
    d = design_for_motion(prototype, sc, Steering.designed(prototype), wheel_speeds_rpm=(0.0,))
    scores = {w["wheel_speed_rpm"]: w["score"] for w in d.wheel_speeds}
    assert min(scores.values()) > 1.0 and d.score == min(scores.values())
    kept = min(scores, key=scores.get)
    assert (d.wheel_speed_rpm if d.wheel_speed_rpm is not None else 500.0) == kept
    assert d.message.startswith(f"with the wheels at {kept:g} rpm (the better of the speeds designed for: 500 rpm ")
    assert f"{scores[500.0]:.2f} x the verdict's tolerance" in d.message
    assert d.band_need is not None and ("wheels_at_rest" in d.band_need) == (kept != 0.0)
    d.wheel_speeds[0] = {**d.wheel_speeds[0], "feasible": False, "score": float("inf")}
    out = d.describe()
    assert out["wheel_speeds"][0]["score"] is None
    json.dumps(out, allow_nan=False)


def test_the_chosen_design_is_the_design_made_at_that_speed(prototype, chosen):
    """Second route: designing directly at 0 rpm (no alternative) gives the same washout, start and
    score, and at 500 rpm the score the choice said for it."""
    steer = Steering.designed(prototype)
    at_rest = design_for_motion(prototype, _scenario(0.0), steer)
    assert at_rest.wheel_speeds is None and at_rest.wheel_speed_rpm is None
    assert at_rest.washout.describe() == chosen.washout.describe()
    assert at_rest.initial_rates_rad_s == chosen.initial_rates_rad_s
    assert at_rest.score == chosen.score
    spinning = design_for_motion(prototype, _scenario(500.0), steer)
    assert spinning.score == chosen.wheel_speeds[0]["score"]


def test_a_design_that_renders_at_the_default_speed_keeps_it():
    """The DGG renders this motion at 500 rpm: no other speed is designed for."""
    dgg = load_device("dgg")
    d = design_for_motion(dgg, _scenario(), Steering.designed(dgg), wheel_speeds_rpm=(0.0,))
    assert d.feasible and d.score <= 1.0
    assert d.wheel_speed_rpm is None and d.wheel_speeds is None
    assert {c.get("wheel_speed_rpm") for c in d.candidates} == {None}


def test_a_wheel_speed_given_is_kept(tmp_path):
    """--wheel-rpm (or a scenario file's wheel_speed_rpm) is the user's: igen simulate keeps it and
    renders (here rendering-error, exit 21); without it the wheels at rest render ok, said in a note,
    in the table and in summary.json."""
    t, w = vigorous_hand(SECONDS, seed=SEED, rms_rad_s=RMS)
    log = write_igen_csv(tmp_path / "hand.csv", t, w)
    args = ["simulate", "prototype", "--motion-csv", str(log), "--inertia-ratio", "1.5", "--washout", "auto"]
    free = CliRunner().invoke(cli, args + ["--out", str(tmp_path / "free")])
    assert free.exit_code == 0, free.output
    s = json.loads((tmp_path / "free" / "summary.json").read_text())
    assert s["status"] == "ok" and s["scenario"]["wheel_speed_rpm"] == 0.0
    assert [w["wheel_speed_rpm"] for w in s["washout_design"]["wheel_speeds"]] == [500.0, 0.0]
    assert "nominal speed 0 rpm, not 500" in free.stderr and "--wheel-rpm 500 keeps" in free.stderr
    held = CliRunner().invoke(cli, args + ["--wheel-rpm", "500", "--out", str(tmp_path / "held")])
    assert held.exit_code == 21, held.output
    s = json.loads((tmp_path / "held" / "summary.json").read_text())
    assert s["status"] == "rendering-error" and s["scenario"]["wheel_speed_rpm"] == 500.0
    assert s["washout_design"]["wheel_speeds"] is None


def test_a_scenario_files_wheel_speed_is_kept_by_the_command(tmp_path):
    """--scenario FILE with wheel_speed_rpm and no --wheel-rpm: the file's speed is the user's."""
    t, w = vigorous_hand(SECONDS, seed=SEED, rms_rad_s=RMS)
    log = write_igen_csv(tmp_path / "hand.csv", t, w)
    (tmp_path / "sc.yaml").write_text("wheel_speed_rpm: 500\ninertia_ratio: 1.5\n")
    res = CliRunner().invoke(cli, ["simulate", "prototype", "--scenario", str(tmp_path / "sc.yaml"), "--motion-csv",
                                   str(log), "--washout", "auto", "--out", str(tmp_path / "o")])
    assert res.exit_code == 21, res.output
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["scenario"]["wheel_speed_rpm"] == 500.0 and s["washout_design"]["wheel_speeds"] is None


def test_the_scenario_file_says_whether_it_sets_the_wheel_speed(tmp_path):
    with_key = tmp_path / "a.yaml"
    with_key.write_text("wheel_speed_rpm: 500\n")
    without = tmp_path / "b.yaml"
    without.write_text("duration_s: 1.0\n")
    assert load_scenario(with_key).wheel_speed_set is True
    assert load_scenario(without).wheel_speed_set is False
    assert Scenario().wheel_speed_set is False
