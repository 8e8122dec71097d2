"""CLI tests with click's CliRunner: exit codes, output, files and error messages."""

import csv
import json

import numpy as np
import pytest
from click.testing import CliRunner

from igen_cli.commands.main import cli
from igen_cli.report.outputs import timeseries_columns


@pytest.fixture()
def run():
    runner = CliRunner()
    def invoke(*args):
        return runner.invoke(cli, [str(a) for a in args], catch_exceptions=False)
    return invoke


def test_help_and_version(run):
    assert run("--help").exit_code == 0
    assert "igen" in run("--version").output
    for cmd in ("simulate", "sweep", "tune", "run", "devices", "plugins"):
        out = run(cmd, "--help")
        assert out.exit_code == 0 and "Examples" in out.output


def test_plugins_lists_builtins(run):
    out = run("plugins", "--json")
    entries = {e["name"]: e for e in json.loads(out.stdout)}
    assert {"dgg", "flywheels", "offset_mass"} <= set(entries)
    assert all(entries[n]["loaded"] for n in ("dgg", "flywheels", "offset_mass"))
    assert "mass_kg" in run("plugins", "--schema").output


def test_devices_list(run):
    out = run("devices")
    assert out.exit_code == 0
    for name in ("dgg", "flywheels", "prototype"):
        assert name in out.output


@pytest.mark.parametrize("name,mass,inertia", [
    ("flywheels", 0.883, [5.11e-3] * 3),
    ("dgg", 0.475, [2.168e-3, 2.168e-3, 2.452e-3]),
    ("prototype", 1.392, None),
])
def test_devices_show_json(run, name, mass, inertia):
    out = run("devices", "show", name, "--json")
    assert out.exit_code == 0
    data = json.loads(out.stdout)
    assert data["mass_kg"] == pytest.approx(mass, rel=1e-9)
    I = np.array(data["inertia_kg_m2"])
    assert I.shape == (3, 3)
    if inertia:
        np.testing.assert_allclose(np.diag(I), inertia, rtol=1e-3)
    assert len(data["motors"]) == (4 if name == "prototype" else 3)


def test_devices_show_table(run):
    out = run("devices", "show", "prototype")
    assert out.exit_code == 0 and "flywheel2" in out.output and "1.392" in out.output


def test_unknown_device(run):
    out = run("devices", "show", "nope")
    assert out.exit_code == 1 and "built-in devices are" in out.output and "Traceback" not in out.output


def test_simulate_default_writes_files(run, tmp_path):
    out = run("simulate", "--out", tmp_path, "--plot")
    assert out.exit_code == 0, out.output
    rows = list(csv.reader((tmp_path / "timeseries.csv").open()))
    assert rows[0] == [c for c, _ in timeseries_columns(3)]
    assert len(rows) == 1 + 2501
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["device"]["name"] == "dgg" and summary["status"] == "ok"
    assert summary["residuals"]["rendering"] < 1e-9 and summary["residuals"]["energy"] < 1e-6
    assert summary["units"]["tau_m1"] == "N m" and summary["units"]["q3"] == "rad"
    assert set(summary["peaks"]) == {"gimbal1", "gimbal2", "flywheel"}
    assert (tmp_path / "plot.png").stat().st_size > 10000
    # the CSV's torques are consistent with its states: tau_des from eq. (7)
    data = np.loadtxt(tmp_path / "timeseries.csv", delimiter=",", skiprows=1)
    w, dw, tau_des = data[:, 1:4], data[:, 4:7], data[:, -3:]
    Ia = np.array(summary["scenario"]["inertia_kg_m2"])
    np.testing.assert_allclose(tau_des, dw @ Ia.T + np.cross(w, w @ Ia.T), atol=1e-12)


def test_simulate_json_and_options(run, tmp_path):
    out = run("simulate", "flywheels", "--out", tmp_path, "--json", "--inertia", "5e-3,6e-3,7e-3",
              "--axis", "0,1,0", "--amplitude-deg", "30", "--duration", "0.5", "--rate", "200")
    assert out.exit_code == 0
    s = json.loads(out.stdout)
    assert s["samples"] == 101
    np.testing.assert_allclose(np.diag(s["scenario"]["inertia_kg_m2"]), [5e-3, 6e-3, 7e-3])
    assert s["scenario"]["motion"]["axis"] == [0.0, 1.0, 0.0]


def test_simulate_scenario_file(run, tmp_path):
    out = run("simulate", "--scenario", "scenarios/paper-fig3.yaml", "--out", tmp_path, "--json", "--duration", "0.2")
    assert out.exit_code == 0
    s = json.loads(out.stdout)
    assert s["scenario"]["name"] == "paper-fig3" and s["t_end_s"] == pytest.approx(0.2)


@pytest.mark.parametrize("args,message", [
    (["--rate", "0"], "1.0<=x<=1000000.0"),
    (["--duration", "-1"], "0.0<x<=3600.0"),
    (["--axis", "0,0,0"], "the axis must not be zero"),
    (["--axis", "1,2"], "expected 3 numbers"),
    (["--inertia", "1,2,3,4"], "expected 1 or 3 or 9 numbers"),
    (["--inertia", "-1"], "positive semi-definite"),
    (["--inertia", "1", "--inertia-ratio", "2"], "not both"),
    (["--initial-deg", "gimbal9=3"], "unknown motor"),
    (["--method", "Euler"], "'Euler' is not one of"),
])
def test_simulate_bad_options(run, tmp_path, args, message):
    out = CliRunner().invoke(cli, ["simulate", "--out", str(tmp_path)] + args)
    assert out.exit_code in (1, 2), out.output
    assert message in out.output and "Traceback" not in out.output


def test_simulate_singular_exit_code_and_partial_files(run, tmp_path):
    out = CliRunner().invoke(cli, ["simulate", "--out", str(tmp_path), "--wheel-rpm", "0", "--inertia", "0",
                                   "--initial-deg", "gimbal2=80"])
    assert out.exit_code == 3
    assert "near a singular configuration" in out.output and "t = 1." in out.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "singular" and summary["failure"]["t_s"] > 1
    assert summary["samples"] > 1000


def test_simulate_initially_singular(tmp_path):
    out = CliRunner().invoke(cli, ["simulate", "--out", str(tmp_path), "--initial-deg", "gimbal2=90"])
    assert out.exit_code == 3 and "initial configuration is singular" in out.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "singular" and summary["samples"] == 1


@pytest.mark.parametrize("args,message", [
    (["--wheel-rpm", "nan"], "'nan' is not a finite number in the range -100000.0<=x<=100000.0"),
    (["--duration", "inf"], "inf is not in the range 0.0<x<=3600.0"),
    (["--initial-deg", "gimbal1=nan"], "finite number of degrees"),
    (["--singularity-threshold", "nan"], "not a finite number"),
    (["--scenario", "nope"], "neither a built-in scenario (paper-fig3, paper-fig4) nor a file"),
])
def test_non_finite_and_unknown_inputs_are_refused(tmp_path, args, message):
    out = CliRunner().invoke(cli, ["simulate", "--out", str(tmp_path)] + args)
    assert out.exit_code == 2 and message in out.output and "Traceback" not in out.output


def test_unwritable_output_is_a_message(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    out = CliRunner().invoke(cli, ["simulate", "--out", str(blocker / "sub"), "--duration", "0.05"])
    assert out.exit_code == 1 and "error:" in out.output and "Traceback" not in out.output


def test_builtin_scenario_by_name(tmp_path):
    out = CliRunner().invoke(cli, ["simulate", "--scenario", "paper-fig3", "--duration", "0.05", "--out",
                                   str(tmp_path), "--json"])
    assert out.exit_code == 0 and json.loads(out.stdout)["scenario"]["name"] == "paper-fig3"


@pytest.mark.parametrize("rows,message", [
    (["t,wx,wy,wz"], "need at least 8 samples"),
    (["t,wx,wy,wz", "0,0,0,0", "0.1,a,0,0"], "m.csv:3: non-numeric value"),
    (["t,wx,wy,wz", "0,0,0,0", "0.1,0,0", "0.2,0,0,0"], "m.csv:3: expected 4 values t,wx,wy,wz, got 3"),
    (["t,wx,wy,wz", "0,0,0,0", "0.1,nan,0,0"], "m.csv:3: missing or non-finite rate (x) at t = 0.1 s"),
    (["t,wx,wy,wz", "0,0,0,0", "inf,0,0,0"], "m.csv:3: non-finite time"),
    (["t,wx,wy,wz"] + [f"{k * 0.1},0,0,0" for k in range(6)] + ["0.2,0,0,0"], "m.csv:8: time must increase"),
    (["time,x,y,z", "0,0,0,0"], "m.csv:1: unknown motion log layout"),
])
def test_motion_csv_errors_name_the_line(tmp_path, rows, message):
    path = tmp_path / "m.csv"
    path.write_text("\n".join(rows) + "\n")
    out = CliRunner().invoke(cli, ["simulate", "--motion-csv", str(path), "--out", str(tmp_path)])
    assert out.exit_code == 1 and message in out.output.replace("\n", ""), out.output


def test_motion_csv_is_not_extrapolated(tmp_path):
    path = tmp_path / "m.csv"
    t = np.linspace(0, 1, 101)
    np.savetxt(path, np.column_stack([t, 0.3 * np.sin(t), 0 * t, 0.2 * np.cos(t)]), delimiter=",",
               header="t,wx,wy,wz", comments="")
    out = CliRunner().invoke(cli, ["simulate", "--motion-csv", str(path), "--duration", "2", "--out", str(tmp_path)])
    assert out.exit_code == 1 and "covers 1 s" in out.output
    out = CliRunner().invoke(cli, ["simulate", "--motion-csv", str(path), "--out", str(tmp_path), "--json"])
    assert out.exit_code == 0 and json.loads(out.stdout)["t_end_s"] == pytest.approx(1.0)


def test_scenario_file_values_have_the_option_ranges(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("integrator:\n  rtol: 1\n")
    out = CliRunner().invoke(cli, ["simulate", "--scenario", str(path), "--out", str(tmp_path)])
    assert out.exit_code == 1 and "s.yaml:2:3: integrator.rtol: must be <= 0.0001, got 1" in out.output
    path.write_text("initial_angles_deg:\n  gimbal9: 3\n")
    out = CliRunner().invoke(cli, ["simulate", "--scenario", str(path), "--out", str(tmp_path)])
    assert out.exit_code == 1 and "s.yaml:2:3: initial_angles_deg.gimbal9: initial angle for unknown motor" in \
        out.output.replace("\n", "")
