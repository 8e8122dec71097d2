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


@pytest.fixture(scope="module")
def tuned(hand_log, tmp_path_factory):
    """``igen tune prototype --motion-csv LOG --inertia-ratio 1.5 --margin 0 --out FILE --json``."""
    tuned = tmp_path_factory.mktemp("tuned") / "tuned.yaml"
    t = CliRunner().invoke(cli, ["tune", "prototype", "--motion-csv", str(hand_log), "--inertia-ratio", "1.5",
                                 "--margin", "0", "--out", str(tuned), "--json"])
    assert t.exit_code == 0, t.output
    return tuned, _json(t)


def test_tune_on_a_log_writes_the_washout_that_auto_designs(hand_log, tuned, tmp_path):
    """With the same margin (0), ``igen tune prototype --motion-csv LOG`` chooses the cutoffs, the
    damping and the wheel speed of ``--washout auto``; the file it writes carries them with the
    robust inverse, and ``igen simulate FILE --washout`` at the design's wheel speed renders the log
    exactly as the automatic design's final render (which started from rest: tune's design does)."""
    run = CliRunner()
    common = ["--motion-csv", str(hand_log), "--inertia-ratio", "1.5"]
    tuned, ts = tuned
    assert ts["washout_by"] == "render" and "washout_selection" not in ts and ts["washout_design"]["margin"] == 0
    assert ts["steering"]["singularity_robust_inverse"]["sr_threshold"] > 0
    assert not ts["washout_design"]["matched_start"]
    a = run.invoke(cli, ["simulate", "prototype", *common, "--washout", "auto", "--json", "--out",
                         str(tmp_path / "auto")])
    assert a.exit_code == 0, a.output
    auto = _json(a)
    mine, theirs = ts["washout_design"], auto["washout_design"]
    assert mine["cutoffs_hz"] == theirs["cutoffs_hz"] and mine["damping"] == theirs["damping"]
    assert mine["wheel_speed_rpm"] == theirs["wheel_speed_rpm"] and mine["score"] == pytest.approx(theirs["score"])
    assert not theirs["matched_start"]     # else the final render starts elsewhere than the bench's
    rpm = auto["scenario"]["wheel_speed_rpm"]
    assert rpm == 0.0       # the design's: so the run below tests that the file's speed is taken
    import yaml
    section = yaml.safe_load(tuned.read_text())["tuning"]
    assert section["wheel_speed_rpm"] == rpm and section["steering"]["sr_threshold"] > 0
    assert {m: e["washout"]["cutoff_hz"] for m, e in section["motors"].items()} == pytest.approx(mine["cutoffs_hz"])
    s = run.invoke(cli, ["simulate", str(tuned), *common, "--washout", "--json", "--out", str(tmp_path / "file")])
    assert s.exit_code == 0, s.output
    again = _json(s)       # at the file's wheel speed, not the default (no --wheel-rpm given)
    assert again["scenario"]["wheel_speed_rpm"] == rpm and again["status"] == auto["status"] == "ok"
    assert again["scenario"]["wheel_speed_from"] == "tuning.wheel_speed_rpm" and "wheel_speed_from" not in auto["scenario"]
    for k in ("in_band_error", "worst_window_in_band_error", "full_band_error"):
        assert again["verdict"][k] == pytest.approx(auto["verdict"][k], rel=1e-6), k
    spun = run.invoke(cli, ["simulate", str(tuned), *common, "--washout", "--wheel-rpm", "500", "--duration", "3",
                            "--json", "--out", str(tmp_path / "spun")])
    assert _json(spun)["scenario"]["wheel_speed_rpm"] == 500.0      # a speed the user sets is kept


def test_retuning_the_file_keeps_its_wheel_speed_and_steering(hand_log, tuned, tmp_path):
    """``igen tune FILE --use-washout`` re-designs the loops at the speed the file's washout was
    designed at (0 rpm here, not the default 500), with its robust inverse; at another speed
    (``--wheel-rpm``, a ``--schedule-rpm`` entry) the washout holds the wheels at that speed."""
    import yaml

    from igen_cli.control.washout import Washout
    from igen_cli.device import load_device
    from igen_cli.sim.scenario import Scenario
    from igen_cli.sim.tune import tune
    path, ts = tuned
    assert yaml.safe_load(path.read_text())["tuning"]["wheel_speed_rpm"] == 0.0   # the design's choice here
    again = tmp_path / "again.yaml"
    r = CliRunner().invoke(cli, ["tune", str(path), "--motion-csv", str(hand_log), "--inertia-ratio", "1.5",
                                 "--use-washout", "--out", str(again), "--json"])
    assert r.exit_code == 0, r.output
    s = _json(r)
    assert s["washout_by"] == "given" and s["scenario"]["wheel_speed_rpm"] == 0.0
    for part in ("singularity_robust_inverse", "null_space"):    # the file keeps 10 digits
        assert s["steering"][part] == pytest.approx(ts["steering"][part], rel=1e-9)
    section = yaml.safe_load(again.read_text())["tuning"]
    assert section["wheel_speed_rpm"] == 0.0 and section["steering"] == yaml.safe_load(path.read_text())["tuning"]["steering"]
    dev = load_device(str(path))
    spinning = Scenario(duration_s=1.0, wheel_speed_rpm=500.0, wheel_speed_set=True)   # eq. 9, the wheels spinning
    r500 = tune(dev, spinning, washout=Washout.from_device(dev))
    wheels = [m for m in dev.tree.motors if m in dev.tree.wheels]
    assert [r500.washout.filters[m].nominal_rad_s for m in wheels] == pytest.approx([500 * 3.141592653589793 / 30] * 2)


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
    (["--washout-by", "render", "--check-ratio", "2"], "the check ratios need the design by the limits"),
    (["--washout-by", "render", "--min-cutoff-hz", "2", "--max-cutoff-hz", "5"], "none lies in 2-5 Hz"),
    (["--washout-by", "render", "--use-washout"], "give one of them"),
])
def test_render_refuses_what_it_cannot_design(hand_log, options, said):
    r = CliRunner().invoke(cli, ["tune", "prototype", "--motion-csv", str(hand_log), *options])
    assert r.exit_code == 2 and said in r.output, r.output


def test_the_bench_runs_a_tuning_at_the_speed_it_was_designed_at(hand_log, tuned, tmp_path):
    """``igen run FILE`` without ``--wheel-rpm`` spins the wheels to ``tuning.wheel_speed_rpm`` (0 here:
    the design's), as ``igen simulate FILE --washout`` does, and says so."""
    path, _ = tuned
    r = CliRunner().invoke(cli, ["run", str(path), "--motion-csv", str(hand_log), "--inertia-ratio", "1.5",
                                 "--duration", "3", "--out", str(tmp_path / "run")])
    assert r.exit_code in (0, 21), r.output          # rendered or not: the speed is the question here
    assert "the wheels at 0 rpm" in r.output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["scenario"]["wheel_speed_rpm"] == 0.0
    assert summary["scenario"]["wheel_speed_from"] == "tuning.wheel_speed_rpm"


def test_tune_says_when_the_bench_will_not_render_its_washout(tmp_path):
    """The bench judges in band below 5 Hz, ``igen simulate --washout`` over 0.5-5 Hz: ``igen tune``
    predicts the bench's verdict on the model along the bench's motion and warns when it fails. The
    README's tuning (the prototype at 1.5 x, wheels at rest, the paper's 0.4 Hz motion, washouts at
    ~0.43 Hz) is one: the prediction and the simulated bench's true-torque verdict agree within 2
    points, both outside the 10 % tolerance."""
    path = tmp_path / "p.yaml"
    scenario = ["--inertia-ratio", "1.5", "--duration", "3"]
    t = CliRunner().invoke(cli, ["tune", "prototype", *scenario, "--wheel-rpm", "0", "--out", str(path), "--json"])
    assert t.exit_code == 0, t.output
    predicted = _json(t)["bench_verdict_predicted"]
    assert not predicted["ok"] and any("igen run is predicted to report rendering-error" in w for w in _json(t)["warnings"])
    r = CliRunner().invoke(cli, ["run", str(path), *scenario, "--out", str(tmp_path / "run")])
    assert r.exit_code == 21, r.output       # rendering-error, as predicted
    bench = json.loads((tmp_path / "run" / "summary.json").read_text())["rendering"]["judges"]["true_torque"]
    assert predicted["in_band_error"] > 0.1 and abs(bench["in_band_error"] - predicted["in_band_error"]) < 0.02
    # the same file with a tolerance of 30 % in band (bench.verdict): predicted ok, no warning, and the
    # bench agrees; the prediction reads the tolerance the bench reads
    loose = tmp_path / "loose.yaml"
    loose.write_text(path.read_text() + "\nbench:\n  verdict: {in_band_error_pct: 30, full_band_error_pct: 40}\n")
    t2 = CliRunner().invoke(cli, ["tune", str(loose), *scenario, "--use-washout", "--json"])
    assert t2.exit_code == 0, t2.output
    p2 = _json(t2)["bench_verdict_predicted"]
    assert p2["ok"] and "said" not in p2 and p2["tolerance"]["in_band_error"] == 0.3
    assert not any("igen run" in w for w in _json(t2)["warnings"])
    r2 = CliRunner().invoke(cli, ["run", str(loose), *scenario, "--out", str(tmp_path / "run2")])
    assert r2.exit_code == 0, r2.output
    # a scenario file that sets another speed keeps it, and the note says the tuning was designed at 0 rpm
    r3 = CliRunner().invoke(cli, ["simulate", str(path), "--scenario", "paper-fig3", "--washout", "--duration", "0.5",
                                  "--out", str(tmp_path / "sim3")])
    assert "designed with the wheels at 0 rpm" in r3.output and "spins them to 500 rpm" in r3.output, r3.output
