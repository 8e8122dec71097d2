"""``igen tune`` on a motion log designs the washout as ``igen simulate --washout auto`` does
(``--washout-by render``, issue 10): one algorithm, so the file it writes renders the log as the
automatic design does. And what it refuses before any simulation."""

import json

import pytest
from click.testing import CliRunner

from _motions import vigorous_hand, write_igen_csv
from igen_cli.commands.main import cli


def _json(result):
    return json.loads(result.output[result.output.index("{"):])


@pytest.fixture(scope="module")
def hand_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("tune_render") / "hand.csv"
    t, w = vigorous_hand(duration_s=8.0, seed=41, rms_rad_s=0.5)
    write_igen_csv(path, t, w)
    return path


def test_tune_on_a_log_writes_the_washout_that_auto_designs(hand_log, tmp_path):
    """With the same margin (0), ``igen tune prototype --motion-csv LOG`` chooses the cutoffs, the
    damping and the wheel speed of ``--washout auto``; the file it writes carries them with the
    robust inverse, and ``igen simulate FILE --washout`` at the design's wheel speed renders the log
    exactly as the automatic design's final render."""
    run = CliRunner()
    common = ["--motion-csv", str(hand_log), "--inertia-ratio", "1.5"]
    tuned = tmp_path / "tuned.yaml"
    t = run.invoke(cli, ["tune", "prototype", *common, "--margin", "0", "--out", str(tuned), "--json"])
    assert t.exit_code == 0, t.output
    ts = _json(t)
    assert "washout_selection" not in ts and ts["steering"]["singularity_robust_inverse"]["sr_threshold"] > 0
    a = run.invoke(cli, ["simulate", "prototype", *common, "--washout", "auto", "--json", "--out",
                         str(tmp_path / "auto")])
    assert a.exit_code == 0, a.output
    auto = _json(a)
    mine, theirs = ts["washout_design"], auto["washout_design"]
    assert mine["cutoffs_hz"] == theirs["cutoffs_hz"] and mine["damping"] == theirs["damping"]
    assert mine["wheel_speed_rpm"] == theirs["wheel_speed_rpm"] and mine["score"] == pytest.approx(theirs["score"])
    assert not theirs["matched_start"]     # else the final render starts elsewhere than the bench's
    rpm = auto["scenario"]["wheel_speed_rpm"]
    import yaml
    section = yaml.safe_load(tuned.read_text())["tuning"]
    assert section["wheel_speed_rpm"] == rpm and section["steering"]["sr_threshold"] > 0
    assert {m: e["washout"]["cutoff_hz"] for m, e in section["motors"].items()} == pytest.approx(mine["cutoffs_hz"])
    s = run.invoke(cli, ["simulate", str(tuned), *common, "--washout", "--wheel-rpm", f"{rpm:g}", "--json", "--out",
                         str(tmp_path / "file")])
    assert s.exit_code == 0, s.output
    again = _json(s)
    assert again["status"] == auto["status"] == "ok"
    for k in ("in_band_error", "worst_window_in_band_error", "full_band_error"):
        assert again["verdict"][k] == pytest.approx(auto["verdict"][k], rel=1e-6), k


def test_a_washout_that_does_not_render_fails_the_tuning():
    """The design by the rendering that finds no washout within the verdict's tolerance, or none
    inside the limits, is a failure of the tuning (exit 4), said with its figure."""
    from types import SimpleNamespace

    from igen_cli.control.washout import Washout
    from igen_cli.control.washout_design import MotionDesign
    from igen_cli.sim.tune import TuneResult

    def result(design):
        return TuneResult(SimpleNamespace(name="x"), None, 1000.0, 1e-3, {}, {}, Washout([], {}), None, None, None,
                          None, design=design)

    short = result(MotionDesign(Washout([], {}), True, 1.6, [], "gimbal2 at most 71 of 60 deg"))
    assert not short.success
    assert short.failures == ["washout: the best washout found renders this motion at 1.6 x the rendering verdict's "
                              "tolerance (its worst ratio: in band 0.5-5 Hz, full band, worst windows); gimbal2 at "
                              "most 71 of 60 deg"]
    none = result(MotionDesign(Washout([], {}), False, float("inf"), [], "no washout cutoff in 0.02-1.3 Hz ..."))
    assert none.failures == ["washout: no washout cutoff in 0.02-1.3 Hz ..."]
    assert result(MotionDesign(Washout([], {}), True, 0.9, [])).success


@pytest.mark.parametrize("options, said", [
    (["--washout-by", "render", "--check-ratio", "2"], "--check-ratio needs --washout-by limits"),
    (["--washout-by", "render", "--min-cutoff-hz", "2", "--max-cutoff-hz", "5"], "none lies in 2-5 Hz"),
])
def test_render_refuses_what_it_cannot_design(hand_log, options, said):
    r = CliRunner().invoke(cli, ["tune", "prototype", "--motion-csv", str(hand_log), *options])
    assert r.exit_code == 2 and said in r.output, r.output
