"""``--washout auto``'s stage 3b (issue 10): both gimbals' cutoffs together when one at a time falls
short of the tolerance. A synthetic landscape where no single move helps, and the DGG along an
unseen hand motion that renders within tolerance only with such a pair."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

import igen_cli.control.washout_design as wd
from _motions import vigorous_hand
from test_washout_auto_speed import _fake_device, _FakeScenario, _FakeWashout


def _landscape(monkeypatch, good):
    """A design over the fake device whose candidates are feasible only at a common cutoff of 0.8 Hz
    or above, or with gimbal g1 at <= 0.17 Hz and g2 at >= 0.3 Hz together; the score is 2 at the
    common cutoffs, ``good`` plus the distance (in log cutoff) from g1 0.1 Hz, g2 0.5 Hz in the pair
    region; its wheel term is least at 0.3 Hz at the common cutoffs and at 0.17 Hz in the pair region
    (so stage 3 run again from the pair has something to find). The simulation honours ``give_up``:
    an infeasible trial asked about stops at its first rows, status ``stopped``."""
    monkeypatch.setattr(wd, "default_washout", lambda device, scenario, f, *a: _FakeWashout({m: f for m in
                                                                                             device.tree.motors}))
    monkeypatch.setattr(wd, "matched_start", lambda device, scenario: {m: 0.0 for m in device.tree.motors})

    def feasible(cut):
        return (cut["g1"] >= 0.8 and cut["g2"] >= 0.8) or (cut["g1"] <= 0.17 and cut["g2"] >= 0.3)

    def sim(device, scenario, washout, give_up=None):
        u = 0.5 if feasible(washout.cut) else 1.5
        t, q, dq = np.arange(5.0), np.full((5, 3), u), np.zeros((5, 3))
        if give_up is not None and give_up(t[:2], q[:2], dq[:2]):
            return SimpleNamespace(device=device, success=False, status="stopped", t=t[:2], q=q[:2], dq=dq[:2],
                                   cut=washout.cut)
        return SimpleNamespace(device=device, success=True, status="ok", t=t, q=q, dq=dq, cut=washout.cut)

    def score(r):
        c = r.cut
        if c["g1"] >= 0.8 and c["g2"] >= 0.8:
            return 2.0 + 0.01 * abs(math.log(c["w"] / 0.3))
        return (good + 0.1 * (abs(math.log(c["g1"] / 0.1)) + abs(math.log(c["g2"] / 0.5)))
                + 0.01 * abs(math.log(c["w"] / 0.17)))

    return sim, score


def test_the_pair_stage_finds_what_one_cutoff_at_a_time_cannot(monkeypatch):
    """From the common 0.8 Hz (score 2) every single gimbal move is infeasible; the joint scan of the
    two gimbals' cutoffs finds g1 0.1 Hz, g2 0.5 Hz, and stage 3 run again from it moves the wheel
    from the common region's 0.3 Hz to the pair's own best, 0.17 Hz (score 0.5). The same design
    with every trial run whole (``give_up=False``): the shortcut changes no decision."""
    sim, score = _landscape(monkeypatch, good=0.5)
    d = wd.design_for_motion(_fake_device(), _FakeScenario(), sim, score, dampings=(wd.BUTTERWORTH,), try_none=False)
    cut = {m: round(f.cutoff_hz, 3) for m, f in d.washout.filters.items()}
    assert d.feasible and cut == {"g1": 0.1, "g2": 0.5, "w": 0.17}, cut
    assert d.score == pytest.approx(0.5)
    assert any(c["status"] == "stopped" for c in d.candidates)              # the shortcut was taken
    whole = wd.design_for_motion(_fake_device(), _FakeScenario(), sim, score, dampings=(wd.BUTTERWORTH,),
                                 try_none=False, give_up=False)
    assert {m: f.cutoff_hz for m, f in whole.washout.filters.items()} == {m: f.cutoff_hz for m, f in
                                                                          d.washout.filters.items()}
    assert whole.score == d.score
    stages = [c["stage"] for c in d.candidates]
    first_pair = stages.index("pairs")
    assert "wheels" in stages[first_pair:]                  # stage 3 again after the pairs
    pairs = [c for c in d.candidates if c["stage"] == "pairs"]
    assert all(set(c["cutoffs_hz"]) == {"g1", "g2"} for c in pairs)
    n = len(wd.AUTO_CUTOFFS_HZ)
    assert n * n - 2 * n <= len(pairs) <= n * n            # every pair not tried before (a few were)


def test_no_pair_stage_when_one_at_a_time_is_good_enough(monkeypatch):
    """The same landscape scaled so that the common cutoff already scores within ``good_enough``: no
    pair is simulated (the stage costs up to 81 trials)."""
    sim, score = _landscape(monkeypatch, good=0.5)
    d = wd.design_for_motion(_fake_device(), _FakeScenario(), sim, score, dampings=(wd.BUTTERWORTH,),
                             try_none=False, good_enough=2.5)
    assert "pairs" not in [c["stage"] for c in d.candidates]
    assert {m: round(f.cutoff_hz, 3) for m, f in d.washout.filters.items()}["g1"] >= 0.8


def test_the_dgg_renders_an_unseen_brisk_hand_motion_with_a_pair(tmp_path, capsys):
    """``igen simulate dgg --motion-csv LOG --inertia-ratio 1.5 --washout auto`` along
    ``vigorous_hand(120, seed=1, rms=0.7)``: one cutoff at a time kept a common 0.8 Hz (score 2.6 at
    500 rpm, 1.9 at rest: rendering-error, 13.5 % in band); with the pair stage it renders within
    tolerance, judged by the final render with every check (the verdict in band 0.5-5 Hz and its
    worst 2 s window, every motor inside its limits along that run)."""
    import json

    from click.testing import CliRunner

    from _motions import write_igen_csv
    from igen_cli.commands.main import cli
    t, w = vigorous_hand(120.0, seed=1, rms_rad_s=0.7)
    log = tmp_path / "hand.csv"
    write_igen_csv(log, t, w)
    out = tmp_path / "out"
    r = CliRunner().invoke(cli, ["simulate", "dgg", "--motion-csv", str(log), "--inertia-ratio", "1.5",
                                 "--washout", "auto", "--out", str(out), "--json"])
    s = json.loads((out / "summary.json").read_text())
    assert r.exit_code == 0 and s["status"] == "ok", (s["status"], s["message"])
    v, wd_ = s["verdict"], s["washout_design"]
    assert v["ok"] and v["in_band_error"] <= 0.1 and v["worst_window_in_band_error"] <= 0.1
    assert "pairs" in [c["stage"] for c in wd_["candidates"]]
    cut = s["washout"]
    assert cut["gimbal1"]["cutoff_hz"] < cut["gimbal2"]["cutoff_hz"]     # no common cutoff did it
    assert max(wd_["final_utilisation"].values()) <= 1.0
    # the table: a washout's verdict is over 0.5-5 Hz already, so the separate 0.5-5 Hz row (the same
    # figure, band_0p5_5hz_error == in_band_error) is not repeated
    assert v["band_0p5_5hz_error"] == pytest.approx(v["in_band_error"], rel=1e-12)
    from igen_cli.commands.simulate import _print_summary
    capsys.readouterr()
    _print_summary(s, out)
    table = capsys.readouterr().out
    assert "in band 0.5-5 Hz" in table and "rms error in 0.5-5 Hz" not in table
