"""Defects a new user's trial found (2026-12-24): each ended in a traceback, a hang, a wrong exit
code or a misleading figure. One test each."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from click.testing import CliRunner

from igen_cli.commands.main import cli

SHORT_LOG = "t,wx,wy,wz\n" + "".join(f"{k * 0.01:.2f},0.1,0.2,0.3\n" for k in range(201))   # 2 s


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.mark.parametrize("method", [None, "RK45"])
def test_gimbal_lock_without_a_threshold_stops_instead_of_hanging(tmp_path, method):
    """--singularity-threshold 0 at gimbal lock: DOP853 crawled on with accepted steps of ~1e-300 s
    and never returned (scipy's RK45 too); both now give up after 1000 steps in a row below 1e-12 x
    the duration."""
    args = ["simulate", "--initial-deg", "gimbal2=90", "--singularity-threshold", "0", "--duration", "1",
            "--out", tmp_path]
    res = invoke(*args, *(["--method", method] if method else []))
    assert res.exit_code == 3, res.output
    assert "steps in a row below 1e-12 x the duration" in res.output and "Traceback" not in res.output


@pytest.mark.parametrize("command", ["run", "tune"])
def test_zero_rendered_inertia_is_a_usage_error_for_the_loop_commands(tmp_path, command):
    res = invoke(command, "prototype", "--inertia-ratio", "0", "--wheel-rpm", "0",
                 *(["--duration", "1"] if command == "run" else []), "--out", tmp_path / "o.yaml" if command == "tune"
                 else tmp_path)
    assert res.exit_code == 2 and "positive rendered inertia" in res.output and "Traceback" not in res.output


def test_a_run_too_short_to_judge_is_refused(tmp_path):
    res = invoke("run", "--duration", "0.001", "--out", tmp_path)
    assert res.exit_code == 2 and "cannot be judged" in res.output, res.output


def test_a_run_longer_than_its_log_is_bad_input_not_a_motor_shortfall(tmp_path):
    log = tmp_path / "short.csv"
    log.write_text(SHORT_LOG)
    res = invoke("run", "dgg", "--motion-csv", log, "--duration", "5", "--out", tmp_path / "o")
    assert res.exit_code == 1 and "would extrapolate" in res.output, res.output


def test_a_refused_run_still_prints_its_json(tmp_path):
    res = invoke("run", "flywheels", "--wheel-rpm", "2000", "--inertia-ratio", "2.5", "--duration", "3",
                 "--json", "--out", tmp_path)
    assert res.exit_code == 22
    data = json.loads(res.stdout)
    assert data["status"] == "refused" and not data["precheck"]["run"]["ok"]


def test_ctrl_c_exits_130_with_a_message(tmp_path, monkeypatch):
    import igen_cli.commands.simulate as simulate_cmd

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(simulate_cmd, "simulate", interrupted)
    res = invoke("simulate", "--duration", "1", "--out", tmp_path)
    assert res.exit_code == 130 and "user-abort" in res.output and "Aborted!" not in res.output, res.output


def test_an_output_file_behind_a_file_is_refused_before_the_work(tmp_path):
    (tmp_path / "afile").write_text("")
    res = invoke("tune", "prototype", "--out", tmp_path / "afile" / "x.yaml")
    assert res.exit_code == 1 and "afile is a file, not a folder" in res.output, res.output


def test_the_singular_stop_names_the_measured_angles_and_validate_checks_the_model(tmp_path):
    """The fault said q = [-1.8e31, ...] deg (the reference advanced through the singular law); it
    now gives the encoders' angles. And igen validate read a DGG log as the flywheels, by position."""
    res = invoke("run", "--initial-deg", "gimbal2=90", "--duration", "1", "--force", "--json", "--out", tmp_path / "r")
    s = json.loads(res.stdout)
    assert s["status"] == "limit-hit" and "near a singular configuration at q = [" in s["message"]
    angles = [float(x) for x in s["message"].split("q = [")[1].split("]")[0].split(",")]
    assert abs(angles[1] - 90.0) < 1.0 and all(abs(a) < 1e4 for a in angles), s["message"]
    res = invoke("validate", tmp_path / "r", "--device", "flywheels")
    assert res.exit_code == 1 and "its columns would be read as the wrong motors" in res.output, res.output


def test_identify_writes_a_file_igen_loads(tmp_path):
    """The DGG's massless gimbals came out at -4e-11 kg m^2: the file igen wrote was refused."""
    from igen_cli.device import load_device
    assert invoke("run", "dgg", "--duration", "2", "--out", tmp_path / "r").exit_code == 0
    res = invoke("validate", tmp_path / "r", "--identify", "--out", tmp_path / "ident.yaml")
    assert res.exit_code == 0, res.output
    dev = load_device(str(tmp_path / "ident.yaml"))
    assert dev.tree.motors == load_device("dgg").tree.motors


def test_an_absurd_inertia_is_refused_as_input(tmp_path):
    """--inertia 1e300 reached the integrator (exit 3); --inertia-ratio is capped, --inertia was not."""
    res = invoke("simulate", "--inertia", "1e300", "--out", tmp_path)
    assert res.exit_code == 2 and "within 1000 kg m^2" in res.output, res.output


def test_a_lowered_motion_cutoff_is_said(tmp_path):
    log = tmp_path / "log.csv"
    log.write_text(SHORT_LOG)                   # 100 Hz: at most 30 Hz
    res = CliRunner().invoke(cli, ["simulate", "--motion-csv", str(log), "--motion-cutoff", "1000", "--duration", "1",
                                   "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert "smoothed at 30 Hz" in res.stderr


def test_one_output_sample_is_refused(tmp_path):
    """--rate 1 --duration 0.5 reported '0.000 s, 1 samples, status ok'."""
    res = invoke("simulate", "--rate", "1", "--duration", "0.5", "--out", tmp_path)
    assert res.exit_code == 2 and "one output sample" in res.output, res.output


def test_the_give_up_rule_spares_short_start_up_steps(tmp_path):
    """The rule is steps in a row, not one: a loose rtol against a tight atol starts DOP853 below the
    floor (the first version stopped `--rtol 1e-3 --duration 10` at t = 0), and LSODA and BDF start
    at ~1e-9 s; both then grow their steps."""
    import numpy as np
    from igen_cli.sim.simulate import integrate
    res = invoke("simulate", "--rtol", "1e-4", "--duration", "10", "--out", tmp_path)
    assert res.exit_code == 0, res.output

    def oscillator(t, y):
        return np.array([y[1], -y[0]])
    for method, rtol, atol in (("DOP853", 1e-3, 1e-12), ("LSODA", 1e-6, 1e-9), ("BDF", 1e-6, 1e-9)):
        sol, t_reached, stop, _ = integrate(oscillator, [1.0, 0.0], 600.0, method, rtol, atol)
        assert stop is None and t_reached == 600.0, (method, stop)


def test_a_sweep_cannot_ask_an_inertia_one_simulation_may_not(tmp_path):
    """``igen sweep dgg --ratios 1e9`` crawled at microsecond steps for hours: the ratios share
    --inertia-ratio's range, and a point whose basis x ratio is beyond the I_a limit is invalid (the
    others run, as for a --param value the device rejects)."""
    res = invoke("sweep", "dgg", "--ratios", "1e9", "--out", tmp_path)
    assert res.exit_code == 2 and "within 0..1000" in res.output
    res = invoke("sweep", "dgg", "--ratios", "1,1000", "--basis", "5", "--duration", "0.2", "--out", tmp_path / "b")
    assert res.exit_code == 3 and "Traceback" not in res.output     # that point invalid, the other run
    rows = list(csv.DictReader((tmp_path / "b" / "sweep.csv").open()))
    assert [r["status"] for r in rows] == ["ok", "invalid"]
    (tmp_path / "s.yaml").write_text('name: big\nsweep:\n  ratios: "0,5e9"\n')
    res = invoke("sweep", "dgg", "--scenario", tmp_path / "s.yaml", "--out", tmp_path)
    assert res.exit_code == 1 and "s.yaml:3:3: sweep.ratios" in res.output and "within 0..1000" in res.output
    assert not (tmp_path / "sweep.csv").exists()


def test_a_ratio_times_the_reference_faces_the_inertia_checks():
    from types import SimpleNamespace

    from igen_cli.errors import IgenError
    from igen_cli.sim.scenario import Scenario
    heavy = SimpleNamespace(reference_inertia=10.0 * np.eye(3))
    assert np.allclose(Scenario(inertia_ratio=2.0).inertia(heavy), 20.0 * np.eye(3))
    with pytest.raises(IgenError, match="within 1000 kg m"):
        Scenario(inertia_ratio=200.0).inertia(heavy)


# --- the trial of 2026-12-25 -----------------------------------------------------------------------

def test_a_log_whose_every_sample_is_out_of_range_is_refused_not_a_traceback(tmp_path):
    log = tmp_path / "m.csv"
    log.write_text(SHORT_LOG)
    res = invoke("simulate", "flywheels", "--motion-csv", log, "--motion-range-dps", "0.001", "--out", tmp_path / "o")
    assert res.exit_code != 0 and "Traceback" not in res.output and "201 of 201 samples are bad" in res.output, res.output


def test_resume_refuses_a_damaged_sweep_csv(tmp_path):
    out = tmp_path / "sw"
    args = ["sweep", "dgg", "--ratios", "0.5,1", "--duration", "0.3", "--rate", "200", "--out", out]
    assert invoke(*args).exit_code == 0
    path = out / "sweep.csv"
    good = path.read_text()
    header, first, *rest = good.splitlines()
    col = header.split(",").index("max_speed_rpm_1")
    for cell, why in (("abc", "column max_speed_rpm_1: 'abc' is not a finite number"),
                      ("nan", "column max_speed_rpm_1: 'nan' is not a finite number")):
        cells = first.split(",")
        cells[col] = cell
        path.write_text("\n".join([header, ",".join(cells), *rest]) + "\n")
        res = invoke(*args, "--resume")
        assert res.exit_code != 0 and why in res.output and "Traceback" not in res.output, res.output
    cells = first.split(",")
    cells[header.split(",").index("status")] = "bogus"
    path.write_text("\n".join([header, ",".join(cells), *rest]) + "\n")
    res = invoke(*args, "--resume")
    assert res.exit_code != 0 and "status 'bogus' is none of" in res.output, res.output
    path.write_text(good)
    assert invoke(*args, "--resume").exit_code == 0


def test_a_run_a_fault_stopped_is_not_a_verdict_ok(tmp_path):
    """Rendered within tolerance until a fault stopped it (the fig7 experiment's 2.5 I_t run at its
    gimbal range): ``rendering.ok`` is False, ``within_tolerance`` says how the part went."""
    res = invoke("run", "prototype", "--duration", "1", "--inject-fault", "drive-fault@1.9", "--json", "--out", tmp_path)
    s = json.loads(res.stdout)
    assert s["status"] != "ok" and res.exit_code != 0
    r = s["rendering"]
    assert r["complete"] is False and r["ok"] is False and "within_tolerance" in r


@pytest.mark.parametrize("option, value", [("--rtol", "1e-3"), ("--atol", "1e-4")])
def test_tolerances_that_give_wrong_peaks_are_refused(tmp_path, option, value):
    """RK45 at rtol 1e-2 put Fig. 3's gimbal 1 at 114 rpm (44.3 converged) with every residual passing."""
    res = invoke("simulate", option, value, "--out", tmp_path)
    assert res.exit_code == 2 and "is not in the range" in res.output, res.output


@pytest.mark.parametrize("section, key", [("bench", {"loop_rat_hz": 1000}), ("tuning", {"motorz": {}})])
@pytest.mark.parametrize("command", [["devices", "show"], ["simulate", "--duration", "0.1"], ["sweep", "--ratios", "1"]])
def test_a_misspelt_bench_or_tuning_key_fails_every_command(tmp_path, section, key, command):
    """Loading the device validates both sections (their readers moved to the base ring), so a typo
    there no longer passes the commands that do not use the section."""
    import yaml
    from igen_cli.device import resolve
    data = yaml.safe_load(resolve("dgg").read_text())
    path = tmp_path / "d.yaml"
    path.write_text(yaml.safe_dump({"concept": data["concept"], "params": data["params"], section: key}))
    res = invoke(*command[:1 if command[0] != "devices" else 2], path, *command[1 if command[0] != "devices" else 2:],
                 *(["--out", tmp_path / "o"] if command[0] != "devices" else []))
    assert res.exit_code != 0 and f"{section}.{next(iter(key))}: unknown key" in res.output, res.output


@pytest.mark.parametrize("keys, why", [(("axial_inertia_kg_m2", "transverse_inertia_kg_m2"),
                                          "inertia 1e+308 kg m^2 is beyond 1000"),
                                         (("mass_kg",), "mass 1e+308 kg is beyond 10000")])
def test_an_overflowing_body_is_refused_at_load(tmp_path, keys, why):
    """A finite 1e308 passed every check and made the mass matrix inf: 'initial configuration is
    singular ... measure nan' (an inertia), 'total mass inf kg' and a simulate 'ok' (a mass)."""
    import yaml
    from igen_cli.device import resolve
    data = yaml.safe_load(resolve("flywheels").read_text())
    data["params"]["ring"].update({k: 1e308 for k in keys})
    path = tmp_path / "d.yaml"
    path.write_text(yaml.safe_dump({"concept": data["concept"], "params": data["params"]}))
    res = invoke("simulate", path, "--out", tmp_path / "o")
    assert res.exit_code != 0 and why in res.output and "a unit slip?" in res.output, res.output


def test_a_cutoff_that_erases_the_motion_is_refused_and_one_inside_the_band_is_said(tmp_path):
    """--motion-cutoff 0.001 filtered a 1 Hz motion away (max tau_des 3.8e-15 N m) and said ok."""
    t = np.arange(0, 4.0, 0.005)
    log = tmp_path / "m.csv"
    log.write_text("t,wx,wy,wz\n" + "".join(f"{a:.3f},{np.sin(2 * np.pi * a):.6f},0.1,0.0\n" for a in t))
    res = invoke("simulate", "flywheels", "--motion-csv", log, "--motion-cutoff", "0.001", "--out", tmp_path / "a")
    assert res.exit_code == 2 and "0.5<=x" in res.output, res.output
    res = invoke("simulate", "flywheels", "--motion-csv", log, "--motion-cutoff", "3", "--duration", "1",
                 "--out", tmp_path / "b")
    assert res.exit_code == 0 and "inside the 0.5-5 Hz band a hand feels as inertia" in res.output, res.output
    scenario = tmp_path / "s.yaml"
    scenario.write_text(f"motion: {{type: csv, path: {log}, cutoff_hz: 0.1}}\n")
    res = invoke("simulate", "flywheels", "--scenario", scenario, "--out", tmp_path / "c")
    assert res.exit_code != 0 and "cutoff_hz" in res.output and "must be >= 0.5" in res.output, res.output


def test_one_column_for_two_axes_an_empty_value_and_a_limit_at_its_edge(tmp_path):
    log = tmp_path / "m.csv"
    log.write_text(SHORT_LOG)
    res = invoke("simulate", "--motion-csv", log, "--motion-columns", "t=t,x=wx,y=wx,z=wz", "--out", tmp_path / "a")
    assert res.exit_code != 0 and "column 'wx' is given for x and y" in res.output, res.output
    res = invoke("sweep", "dgg", "--ratios", "1,,2", "--out", tmp_path / "b")
    assert res.exit_code == 2 and "item 2 is empty" in res.output, res.output
    res = invoke("simulate", "--rate", "1e6", "--duration", "1", "--out", tmp_path / "c")
    assert "is 1,000,001, above the limit of 1,000,000" in res.output, res.output      # was "1e+06 ... of 1e+06"


def test_simulate_says_when_the_declared_motors_cannot_do_it(tmp_path):
    """The DGG at 0 rpm: eq. 8 asks gimbal 1 for 6665 rpm (its motor: ~207), and simulate said only ok."""
    res = invoke("simulate", "dgg", "--wheel-rpm", "0", "--json", "--out", tmp_path)
    assert res.exit_code == 0
    short = json.loads(res.stdout)["motor_shortfalls"]
    assert any(s["motor"] == "gimbal1" and s["margin_kind"] == "speed_margin" and s["margin"] < 0.05 for s in short)
    assert "asks more than the declared motors" in res.output
    res = invoke("simulate", "dgg", "--json", "--out", tmp_path / "b")        # Fig. 3 at 500 rpm: within them
    assert json.loads(res.stdout)["motor_shortfalls"] == []


def test_washout_auto_says_when_the_declared_motors_cannot_do_it(tmp_path):
    """``--washout auto`` keeps range and speed in its design, not the peak torque: the flywheels at
    1.5 x along a brisk hand motion need more than their motors' catalogue peak, and the run said
    only ``ok`` (the shortfall check ran only without a design). The margin is the catalogue peak
    over the torque the joint needs, ``tau_m + J_rotor q_ddot``, recomputed from ``timeseries.csv``."""
    from _motions import vigorous_hand, write_igen_csv
    from igen_cli.device import load_device
    t, w = vigorous_hand(10.0, seed=2, rms_rad_s=1.5)
    log = write_igen_csv(tmp_path / "hand.csv", t, w)
    res = invoke("simulate", "flywheels", "--motion-csv", log, "--inertia-ratio", "1.5", "--washout", "auto",
                 "--json", "--out", tmp_path / "out")
    s = json.loads(res.stdout)
    assert res.exit_code == 0 and s["status"] == "ok", s["message"]
    torque = [e for e in s["motor_shortfalls"] if e["margin_kind"] == "peak_torque_margin"]
    assert torque and "asks more than the declared motors" in res.output
    acts = load_device("flywheels").actuators
    data = np.genfromtxt(tmp_path / "out" / "timeseries.csv", delimiter=",", names=True)
    for e in torque:
        k = s["motor_index"][e["motor"]]          # 1-based, the CSV columns' numbering
        a = acts[e["motor"]]
        need = np.abs(data[f"tau_m{k}"] + a.reflected_inertia_kg_m2 * data[f"ddq{k}"]).max()
        assert e["margin"] == pytest.approx(a.peak_torque_Nm / need, rel=1e-6)
    table = invoke("simulate", "flywheels", "--motion-csv", log, "--inertia-ratio", "1.5", "--washout", "auto",
                   "--out", tmp_path / "table").output
    assert "declared motors" in table and "SHORT" in table
    plain = invoke("simulate", "flywheels", "--duration", "0.5", "--out", tmp_path / "plain").output
    assert "declared motors" in plain and "within them" in plain
