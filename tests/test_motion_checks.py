"""Bad samples in a motion log: each kind detected with its time, the default action, --strict."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from _motions import vigorous_hand, write_igen_csv
from igen_cli.commands.main import cli
from igen_cli.sim.motion_checks import check_samples
from igen_cli.sim.motion_io import MotionLogError, read_log

SHARED = Path("/work/shared/motions/iphone-hand-10s-sensorlogger.csv")
DATA = Path(__file__).parent / "data" / "motions"


def _clean(duration=20.0, rate=200.0, seed=1):
    return vigorous_hand(duration, rate, seed=seed)


def _kinds(issues):
    return [(it["kind"], round(it["t_s"], 6)) for it in issues]


def test_clean_motions_raise_no_issue():
    for seed in range(3):
        t, w = _clean(seed=seed)
        assert 4.5 < np.abs(w).max() < 9 and 1.3 < np.sqrt(np.mean(w * w)) < 1.7   # the helper's promise
        assert check_samples(t, w)[2] == []
    if SHARED.is_file():                                    # a real hand with real knocks and stops
        log = read_log(SHARED)
        assert check_samples(log.t, log.omega, log.lines, log.source)[2] == []


@pytest.mark.parametrize("size", [1e6, 5.0, -2.0])
def test_a_spike_is_dropped_with_its_time(size):
    t, w = _clean()
    w = w.copy()
    w[1234, 1] += size
    t2, w2, issues = check_samples(t, w)
    assert _kinds(issues) == [("outlier", round(t[1234], 6))]
    assert issues[0]["axis"] == "y" and issues[0]["value_rad_s"] == pytest.approx(w[1234, 1])
    assert t2.size == t.size - 1 and t[1234] not in t2


@pytest.mark.parametrize("where, size", [(0, 20.0), (-1, -25.0), (0, 8.0), ("head2", 9.0), ("tail3", -9.0)])
def test_a_spike_that_starts_or_ends_the_log_is_dropped(where, size):
    """The first or last 1-3 samples have a neighbour on one side only: the interior test never saw
    them (a 20 rad/s first sample passed, even with --strict). A spike next to the end is still the
    spike alone: a line through it is no reference for the end sample."""
    t, w = _clean()
    w = w.copy()
    rows = {0: [0], -1: [t.size - 1], "head2": [0, 1], "tail3": [t.size - 3, t.size - 2, t.size - 1]}[where]
    w[rows, 0] = size
    t2, w2, issues = check_samples(t, w)
    assert _kinds(issues) == [("outlier", round(t[k], 6)) for k in rows]
    assert t2.size == t.size - len(rows)
    w = _clean()[1].copy()
    w[1, 2] += 20.0                      # the second sample: only it
    assert _kinds(check_samples(t, w)[2]) == [("outlier", round(t[1], 6))]


def test_a_hand_starting_or_stopping_hard_at_an_end_is_kept():
    """At the ends a spike cannot be told from a hard start or stop by its coming back: the end test
    counts only departures above 1 rad/s in a sample. A quiet log whose last three samples stop at
    30 rad/s^2 from 1 rad/s, and one that starts with a 0.5 rad/s step, raise no issue."""
    rng = np.random.default_rng(4)
    t = np.arange(300) / 100.0
    w = np.zeros((300, 3)) + rng.normal(scale=1e-3, size=(300, 3))
    w[:, 0] += 1.0
    w[-3:, 0] -= 0.3 * np.arange(1, 4)          # 30 rad/s^2 over the last 30 ms
    w[0, 1] += 0.5                              # the log starts on a step
    assert check_samples(t, w)[2] == []


def test_one_bad_sample_is_dropped_even_in_a_short_log():
    """The 1 % rule lets one bad sample be dropped in any log: a 60-row log whose last row was cut
    short was refused (1 of 60)."""
    t, w = _clean(duration=0.3)
    w = w.copy()
    w[-1, 1:] = np.nan
    t2, _, issues = check_samples(t, w)
    assert [it["kind"] for it in issues] == ["non_finite"] and t2.size == t.size - 1
    w[-2, 0] = np.nan
    with pytest.raises(MotionLogError, match="2 of 60 samples are bad"):
        check_samples(t, w)


def test_a_spike_at_the_end_refuses_the_log_with_strict(tmp_path):
    t, w = _clean()
    w = w.copy()
    w[0, 0] = 20.0
    log = write_igen_csv(tmp_path / "m.csv", t, w)
    res = CliRunner().invoke(cli, ["simulate", "flywheels", "--motion-csv", str(log), "--strict", "--out",
                                   str(tmp_path / "o")])
    assert res.exit_code == 1 and "outlier at t = 0.0000 s: x = 20 rad/s" in res.output, res.output


def test_missing_and_non_finite_rates_are_dropped_with_their_line(tmp_path):
    """A nan, an empty cell, a last row cut short (a log stopped mid-write): each a bad sample,
    dropped and said with its line and time, refused by --strict; a short row inside the log is a
    broken file, refused."""
    from igen_cli.sim.motion_io import read_log
    t, w = _clean(duration=5.0)
    rows = open(write_igen_csv(tmp_path / "m.csv", t, w)).read().splitlines()
    cells = lambda k: rows[k].split(",")                                    # noqa: E731
    rows[101] = ",".join(cells(101)[:1] + ["nan"] + cells(101)[2:])
    rows[201] = ",".join(cells(201)[:2] + [""] + cells(201)[3:])
    rows[-1] = ",".join(cells(-1)[:2])
    (tmp_path / "bad.csv").write_text("\n".join(rows) + "\n")
    log = read_log(tmp_path / "bad.csv")
    t2, w2, issues = check_samples(log.t, log.omega, log.lines, log.source)
    assert [(it["kind"], it["line"], it["axes"]) for it in issues] == [
        ("non_finite", 102, "x"), ("non_finite", 202, "y"), ("non_finite", len(rows), "yz")]
    assert [it["t_s"] for it in issues] == pytest.approx([t[100], t[200], t[-1]])
    assert t2.size == t.size - 3 and np.all(np.isfinite(w2))
    with pytest.raises(MotionLogError, match=r"bad\.csv:102: 3 bad-sample issue\(s\) and --strict"):
        check_samples(log.t, log.omega, log.lines, log.source, strict=True)
    w = w.copy()
    w[400:412, 2] = np.nan                  # 12 rows without a rate: a 65 ms hole, said as such
    with pytest.raises(MotionLogError, match=r"gap of 0\.065 s .*; 12 rows there have missing or non-finite"):
        check_samples(t, w)
    rows[301] = "1.5,0.1"
    (tmp_path / "broken.csv").write_text("\n".join(rows) + "\n")
    with pytest.raises(MotionLogError, match=r"broken\.csv:302: expected 4 values"):
        read_log(tmp_path / "broken.csv")


def test_a_three_sample_block_and_the_sensor_range():
    t, w = _clean()
    w = w.copy()
    w[2000:2003, 0] = 40.0
    issues = check_samples(t, w)[2]
    assert _kinds(issues) == [("outlier", round(t[k], 6)) for k in (2000, 2001, 2002)]
    issues = check_samples(t, w, range_rad_s=np.radians(2000))[2]
    assert {it["test"] for it in issues} == {"range"}
    w[3000:3010, 1] = 1e6                # a long corrupt block: beyond any hand-held gyro, known or not
    issues = check_samples(t, w)[2]
    assert [it["t_s"] for it in issues if it.get("test") == "range"] == [t[k] for k in range(3000, 3010)]


def test_gaps_bridged_short_and_refused_long():
    t, w = _clean()
    keep = np.ones(t.size, bool)
    keep[1000:1006] = False                                 # 35 ms: bridged with a warning
    issues = check_samples(t[keep], w[keep])[2]
    assert _kinds(issues) == [("gap", round(t[999], 6))] and issues[0]["duration_s"] == pytest.approx(0.035)
    keep[2000:3000] = False                                 # 5 s: refused, located
    with pytest.raises(MotionLogError, match=r"gap of 5\.005 s after t = 9.995 s"):
        check_samples(t[keep], w[keep], source="log.csv")
    with pytest.raises(MotionLogError, match=r"gap of 5\.005 s after t = 9.995 s.*will not invent"):
        check_samples(t[keep], w[keep], source="log.csv", strict=True)     # not "bridged": it is refused


def test_duplicate_and_backward_times():
    t, w = _clean()
    t = t.copy()
    t[500] = t[499]
    t[800] = t[790]
    t2, _, issues = check_samples(t, w)
    assert _kinds(issues) == [("duplicate_time", round(t[499], 6)), ("non_monotonic", round(t[790], 6))]
    assert issues[1]["back_s"] == pytest.approx(t[799] - t[790]) and np.all(np.diff(t2) > 0)


def test_clipped_stretch():
    t, w = _clean()
    w = w.copy()
    k = int(np.argmax(w[:, 2]))
    w[k - 3:k + 4, 2] = w[k, 2]          # saturated at its peak for 7 samples
    issues = check_samples(t, w)[2]
    assert _kinds(issues) == [("clipped", round(t[k - 3], 6))] and issues[0]["samples"] == 7
    j = int(np.argmin(w[:, 0]))
    w[j - 2:j + 2, 0] = -8.0             # a sensor of full scale 8 rad/s saturating on the negative side
    j -= 2
    issues = check_samples(t, w, range_rad_s=8.0)[2]
    assert ("clipped", round(t[j], 6)) in _kinds(issues)
    assert next(it for it in issues if it["t_s"] == t[j])["samples"] == 4


def test_too_many_outliers_refuse_the_log():
    t, w = _clean()
    w = w.copy()
    w[100::50, 0] += 20.0                # 2 % of the samples
    with pytest.raises(MotionLogError, match=r"more than 1 %"):
        check_samples(t, w, source="log.csv")


def test_cli_warns_refuses_strict_and_never_renders_garbage(tmp_path):
    t, w = vigorous_hand(4.0, 100.0)
    w = w.copy()
    w[150, 2] = 1e6
    path = write_igen_csv(tmp_path / "spike.csv", t, w)
    out = CliRunner().invoke(cli, ["simulate", "flywheels", "--motion-csv", str(path), "--out", str(tmp_path)])
    assert out.exit_code == 0 and "Motion log warnings" in out.output and "1e+06" in out.output
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["motion"]["issues"][0]["kind"] == "outlier" and s["motion"]["issues"][0]["line"] == 152
    assert s["peaks"]["wheel_x"]["max_speed_rpm"] < 5000          # the spike was not rendered
    out = CliRunner().invoke(cli, ["simulate", "flywheels", "--motion-csv", str(path), "--strict",
                                   "--out", str(tmp_path)])
    assert out.exit_code == 1 and "spike.csv:152:" in out.output and "--strict" in out.output
    keep = (t < 1.0) | (t > 3.0)
    path = write_igen_csv(tmp_path / "gap.csv", t[keep], w[keep])
    out = CliRunner().invoke(cli, ["simulate", "flywheels", "--motion-csv", str(path), "--out", str(tmp_path)])
    assert out.exit_code == 1 and "gap of 2.02 s after t = 0.99 s" in out.output
    out = CliRunner().invoke(cli, ["simulate", "flywheels", "--motion-csv", str(path), "--motion-max-gap", "3",
                                   "--duration", "0.5", "--json", "--out", str(tmp_path)])
    assert out.exit_code == 0 and json.loads(out.stdout)["motion"]["issues"][-1]["kind"] == "gap"


def test_log_options_need_a_log(tmp_path):
    out = CliRunner().invoke(cli, ["simulate", "--strict", "--out", str(tmp_path)])
    assert out.exit_code == 2 and "apply to --motion-csv" in out.output
