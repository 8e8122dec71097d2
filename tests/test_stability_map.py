"""`igen sweep --bench`: the stability map's CSV, statuses and heat map (issue 9 part 2)."""

from __future__ import annotations

import csv
import json

from click.testing import CliRunner

from igen_cli.bench.stability import COLUMNS
from igen_cli.commands.main import cli


def _csv(path):
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    return rows


def test_bench_map_has_its_columns_statuses_and_both_kinds_of_point(tmp_path):
    res = CliRunner().invoke(cli, ["sweep", "flywheels", "--bench", "--wheel-rpm", "500,2000", "--ratios", "1.5",
                                   "--duration", "2", "--jobs", "1", "--out", str(tmp_path), "--json"])
    assert res.exit_code == 0, res.output
    rows = _csv(tmp_path / "stability.csv")
    header = list(rows[0])
    assert header == [c if c != "params" else "wheel_speed_rpm" for c in COLUMNS]
    by_rpm = {float(r["wheel_speed_rpm"]): r for r in rows}
    assert set(by_rpm) == {500.0, 2000.0}
    good, bad = by_rpm[500.0], by_rpm[2000.0]
    assert good["status"] == "ok" and good["motors_sufficient"] == "True" and float(good["survived_s"]) >= 1.99
    assert bad["status"] == "rendering-error" and bad["exit_code"] == "21"
    assert bad["motors_sufficient"] == "False" and float(bad["min_margin"]) < 1
    assert float(bad["saturated_fraction"]) > 0.1 and bad["judged_on"] == "true_torque+ft"
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["motors_vs_verdict"] == {"sufficient_ok": 1, "sufficient_not_ok": 0, "insufficient_ok": 0,
                                      "insufficient_not_ok": 1, "insufficient_held": 0}
    assert (tmp_path / "stability-flywheels.png").stat().st_size > 1000


def test_bench_map_runs_every_seed(tmp_path):
    res = CliRunner().invoke(cli, ["sweep", "flywheels", "--bench", "--wheel-rpm", "500", "--ratios", "1",
                                   "--duration", "1", "--seeds", "0,3", "--jobs", "1", "--out", str(tmp_path),
                                   "--json"])
    assert res.exit_code == 0, res.output
    rows = _csv(tmp_path / "stability.csv")
    assert [r["seed"] for r in rows] == ["0", "3"]
    assert rows[0]["in_band_error"] != rows[1]["in_band_error"]     # different noise, different numbers


def test_sweep_options_for_the_map_are_checked():
    res = CliRunner().invoke(cli, ["sweep", "flywheels", "--seeds", "0,1"])
    assert res.exit_code == 2 and "--seeds applies to --bench" in res.output
    res = CliRunner().invoke(cli, ["sweep", "flywheels", "--bench", "--basis", "5e-3"])
    assert res.exit_code == 2 and "--basis" in res.output
    res = CliRunner().invoke(cli, ["sweep", "flywheels", "--wheel-rpm", "0,500", "--param", "wheel_speed_rpm=1,2"])
    assert res.exit_code == 2 and "not both" in res.output


def test_a_list_of_wheel_speeds_is_a_sweep_axis(tmp_path):
    res = CliRunner().invoke(cli, ["sweep", "flywheels", "--wheel-rpm", "0,500", "--ratios", "1",
                                   "--duration", "0.2", "--jobs", "1", "--out", str(tmp_path), "--json"])
    assert res.exit_code == 0, res.output
    rows = _csv(tmp_path / "sweep.csv")
    assert [float(r["wheel_speed_rpm"]) for r in rows] == [0.0, 500.0]
