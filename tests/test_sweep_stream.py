"""A sweep streamed to its CSV as points finish, and --resume (issue 14, part 4)."""

import csv

import pytest
from click.testing import CliRunner

import igen_cli.sim.sweep as sw
from igen_cli.commands.main import cli

REAL_RUN_BATCH = sw.run_batch
OPTS = ["--duration", "0.3", "--rate", "200", "--rtol", "1e-8", "--atol", "1e-10", "-j", "1"]
GRID = ["dgg", "--ratios", "0.5,1,2", "--param", "wheel_speed_rpm=400,600,800", "--basis", "5.11e-3"]


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    res = CliRunner().invoke(cli, ["sweep", *GRID, *OPTS, "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    return _csv(out / "sweep.csv")


def _interrupt_after(monkeypatch, n_batches, calls):
    real = REAL_RUN_BATCH

    def run_batch(points):
        if len(calls) >= n_batches:
            raise KeyboardInterrupt
        calls.append([p.index for p in points])
        return real(points)
    monkeypatch.setattr(sw, "run_batch", run_batch)


def test_killed_sweep_keeps_its_points_and_resumes(tmp_path, monkeypatch, full):
    calls = []
    _interrupt_after(monkeypatch, 1, calls)
    res = CliRunner().invoke(cli, ["sweep", *GRID, *OPTS, "--out", str(tmp_path), "--json"])
    assert res.exit_code != 0
    kept = _csv(tmp_path / "sweep.csv")
    assert kept[0] == full[0]
    assert len(kept) == 1 + len(calls[0]) and 0 < len(calls[0]) < 9   # streamed: the finished batch
    assert all(row in full for row in kept[1:])
    # a row cut by the kill is dropped and its point run again
    with open(tmp_path / "sweep.csv", "a") as fh:
        fh.write("dgg,2.0,0.0102,")
    ran = []
    _interrupt_after(monkeypatch, 100, ran)
    res = CliRunner().invoke(cli, ["sweep", *GRID, *OPTS, "--out", str(tmp_path), "--json", "--resume"])
    assert res.exit_code == 0, res.output
    again = sorted(i for b in ran for i in b)
    assert not set(again) & set(calls[0]) and len(again) == 9 - len(calls[0])
    assert _csv(tmp_path / "sweep.csv") == full          # grid order, the same numbers


def test_resume_of_a_finished_sweep_runs_nothing(tmp_path, monkeypatch, full):
    with open(tmp_path / "sweep.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(full)
    ran = []
    _interrupt_after(monkeypatch, 100, ran)
    res = CliRunner().invoke(cli, ["sweep", *GRID, *OPTS, "--out", str(tmp_path), "--json", "--resume"])
    assert res.exit_code == 0, res.output
    assert ran == [] and _csv(tmp_path / "sweep.csv") == full
    assert '"resumed_points": 9' in res.output


def test_resume_refuses_another_sweeps_csv(tmp_path, full):
    with open(tmp_path / "sweep.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(full)
    other = ["dgg", "--ratios", "0.5,1,3", "--param", "wheel_speed_rpm=400,600,800", "--basis", "5.11e-3"]
    res = CliRunner().invoke(cli, ["sweep", *other, *OPTS, "--out", str(tmp_path), "--resume"])
    assert res.exit_code == 1 and "not a point of this sweep" in res.output and "Traceback" not in res.output
    res = CliRunner().invoke(cli, ["sweep", "flywheels", "--ratios", "1", *OPTS, "--out", str(tmp_path), "--resume"])
    assert res.exit_code == 1 and "columns differ" in res.output


def test_on_result_streams_every_point_once(dgg=None):
    from igen_cli.device import load_device
    seen = []
    params = (sw.parse_param("params.ring.mass_kg=-1,0.102"),)
    res = sw.sweep([load_device("flywheels")], sw.Scenario().with_(duration_s=0.2, rate_hz=100.0), (1.0, 2.0),
                   params=params, jobs=1, on_result=lambda p, r: seen.append((p.index, r.status)))
    assert sorted(seen) == sorted((i, r.status) for i, r in enumerate(res.results))
    assert {s for _, s in seen} == {"invalid", "ok"}


def test_resume_refuses_rows_of_other_scenario_options(tmp_path):
    """sweep-scenario.json, written at the start, holds the scenario the rows were computed with: a
    resume at another tolerance (or duration, motion, ...) is refused instead of mixing them."""
    res = CliRunner().invoke(cli, ["sweep", "dgg", "--ratios", "1", *OPTS, "--out", str(tmp_path)])
    assert res.exit_code == 0 and (tmp_path / "sweep-scenario.json").exists()
    other = [o if o != "1e-8" else "1e-9" for o in OPTS]
    res = CliRunner().invoke(cli, ["sweep", "dgg", "--ratios", "1,2", *other, "--out", str(tmp_path), "--resume"])
    said = " ".join(res.output.split())
    assert res.exit_code == 2 and "other scenario options (integrator:" in said and "'rtol': 1e-08" in said
    assert len(_csv(tmp_path / "sweep.csv")) == 2                      # untouched
    res = CliRunner().invoke(cli, ["sweep", "dgg", "--ratios", "1,2", *OPTS, "--out", str(tmp_path), "--resume"])
    assert res.exit_code == 0 and len(_csv(tmp_path / "sweep.csv")) == 3
