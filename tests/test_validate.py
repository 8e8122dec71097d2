"""igen validate (Fig. 7 offline), --identify, and igen run --plant: tests where the truth is known.

The simulated bench runs the paper's video experiment (gimbals on sines, wheels at 750 rpm) once on
the prototype itself and once on a plant that is not the model (``TRUTH``): the validation error of
the nominal model must be at the noise floor on the first and several times larger on the second;
the identification from the second must recover what the excitation can identify, say what it
cannot, and bring the error back to the floor with the file it writes.
"""

import json

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from igen_cli.bench.backends import bench_config
from igen_cli.commands.main import cli
from igen_cli.device import load_device
from igen_cli.errors import IgenError
from igen_cli.control.gyro_dlpf import dlpf_setting
from igen_cli.sim.imperfections import Imperfections, friction_torque, rotation

# One pytest-xdist worker runs this whole file (``--dist loadgroup``, pyproject.toml): the two bench
# runs of the ``runs`` fixture (module scope) are made once, not once in each worker that gets some of
# its tests.
pytestmark = pytest.mark.xdist_group("validate")

DURATION = "2.5"
TRUE_DELAY_MS = 3.0                      # the prototype's 1 ms + 2 ms
TRUE_ALIGNMENT_DEG = (0.0, 2.0, 0.0)
TRUE_COULOMB, TRUE_VISCOUS = 3e-3, 2e-4  # on gimbal1
FRAME_MASS = 0.498 * 1.1                 # +10 %
GIMBAL2_COM = [0.002, 0.004, -0.003]     # 4 mm offset in y
FT_OFFSET, FT_SCALE = [2e-3, -1e-3, 0.5e-3], 1.02


def _truth(path):
    d = load_device("prototype").doc.data
    d = json.loads(json.dumps(d))
    d["name"] = "prototype-true"
    d["params"]["frame"]["mass_kg"] = FRAME_MASS
    d["params"]["gimbal2"]["com_m"] = GIMBAL2_COM
    d["bench"] = {"sensing_delay_ms": TRUE_DELAY_MS, "imu": {"alignment_deg": list(TRUE_ALIGNMENT_DEG)},
                  "ft": {"offset_Nm": FT_OFFSET, "scale": FT_SCALE},
                  "motors": {"friction": {"gimbal1": {"coulomb_Nm": TRUE_COULOMB,
                                                      "viscous_Nm_s_per_rad": TRUE_VISCOUS}}}}
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path


def _run(out, *extra):
    res = CliRunner().invoke(cli, ["run", "prototype", "--experiment", "video", "--duration", DURATION,
                                   "--out", str(out), "--json", *extra])
    assert res.exit_code == 0, res.output
    return out / "video"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("validate")
    truth = _truth(base / "true.yaml")
    return {"nominal": _run(base / "nominal"), "perturbed": _run(base / "perturbed", "--plant", str(truth)),
            "truth": truth, "base": base}


def _validate(*args):
    res = CliRunner().invoke(cli, ["validate", *map(str, args), "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def test_nominal_model_is_at_the_noise_floor(runs):
    v = _validate(runs["nominal"])["validation"]
    assert v["device"]["name"] == "prototype"
    assert v["frame"]["raw"]["relative_rms_error"] < 0.006
    assert v["frame"]["band"]["relative_rms_error"] < 0.003
    assert all(e < 0.01 for e in v["frame"]["raw"]["per_axis_relative_rms_error"])
    # the gimbals' rows (eq. 6 + reflected inertia) against the drives' torques
    assert v["motors"]["gimbal1"]["relative_rms_error"] < 0.01
    spec = v["error_spectrum"]
    assert len(spec["psd_Nm2_per_Hz"]) == 3 and len(spec["psd_Nm2_per_Hz"][0]) == len(spec["frequency_hz"])


def test_plant_that_is_not_the_model_shows(runs):
    nominal = _validate(runs["nominal"])["validation"]
    perturbed = _validate(runs["perturbed"])["validation"]
    assert perturbed["frame"]["raw"]["relative_rms_error"] > 3 * nominal["frame"]["raw"]["relative_rms_error"]
    # friction on gimbal1 shows in its row
    assert perturbed["motors"]["gimbal1"]["relative_rms_error"] > 5 * nominal["motors"]["gimbal1"]["relative_rms_error"]
    # the summary says which plant ran
    s = json.loads((runs["perturbed"] / "summary.json").read_text())
    assert s["sim"]["plant"] == str(runs["truth"])


def test_the_truth_file_as_model_brings_the_error_back(runs):
    """Validating with the truth file itself (its bench: keys correct the log) is the floor."""
    v = _validate(runs["perturbed"], "--device", runs["truth"])["validation"]
    assert v["frame"]["raw"]["relative_rms_error"] < 0.006
    assert v["motors"]["gimbal1"]["relative_rms_error"] < 0.01


@pytest.fixture(scope="module")
def identified(runs):
    out = runs["base"] / "identified.yaml"
    return _validate(runs["perturbed"], "--identify", "--out", out), out


def _param(r, name):
    return next(p for p in r["identification"]["parameters"] if p["name"] == name)


def test_identify_recovers_what_the_motion_identifies(identified):
    r, out = identified
    ident = r["identification"]
    # the sensing delay: the truth is 3 ms plus the simulated DLPF's, the register map's 1.9 ms at 188 Hz
    true_delay = TRUE_DELAY_MS * 1e-3 + dlpf_setting(188.0).delay_s
    assert abs(_param(r, "sensing delay total (s)")["estimate"] - true_delay) < 0.4e-3
    # the 2 deg IMU misalignment about y
    al = [np.degrees(_param(r, f"imu.alignment_{a}_rad")["estimate"]) for a in "xyz"]
    assert abs(al[1] - 2.0) < 0.4 and abs(al[0]) < 0.6 and abs(al[2]) < 0.6
    # gimbal1's friction at the speeds the run had (Coulomb and viscous trade against each other)
    c, v = _param(r, "gimbal1.coulomb_Nm")["estimate"], _param(r, "gimbal1.viscous_Nm_s_per_rad")["estimate"]
    speeds = np.array([0.2, 0.5, 1.0])
    np.testing.assert_allclose(friction_torque(speeds, c, v), friction_torque(speeds, TRUE_COULOMB, TRUE_VISCOUS),
                               rtol=0.15)
    # the F/T scale (fixed against the drives' currents) and offset
    kappa = _param(r, "ft.kappa (1/scale)")
    assert abs(1 / kappa["estimate"] - FT_SCALE) < 0.002 and kappa["identifiable"] == "yes"
    for k, a in enumerate("xyz"):
        assert abs(_param(r, f"ft.offset_{a} / scale (N m)")["estimate"] / kappa["estimate"] - FT_OFFSET[k]) < 1e-4
    # identifiable inertias within 2 %
    for e in ident["parameters"]:
        if e["identifiable"] == "yes" and e["name"].endswith(("Ixx_kg_m2", "Iyy_kg_m2", "Izz_kg_m2")):
            assert abs(e["estimate"] / e["prior"] - 1) < 0.02, e
    assert ident["condition_number"] > ident["condition_number_identifiable"] > 1


def test_identify_says_what_it_cannot_identify(identified):
    """Frame mass +10 % and a 4 mm centre-of-mass offset change eq. 5 by ~0.02 % here (they enter
    only through m |c - c_system|^2): below the log's noise floor, so they are reported as not
    identifiable, with the motion that would help, and left at the device file's values."""
    r, _ = identified
    for name, prior in (("frame.mass_kg", 0.498), ("gimbal2.com_y_m", 0.0)):
        p = _param(r, name)
        assert p["identifiable"] == "no" and p["ci95"] is None
        assert abs(p["estimate"] - prior) < 2e-3 * max(abs(prior), 0.5)
    advice = r["identification"]["not_identifiable_advice"]
    assert any(a.startswith("frame.mass_kg:") for a in advice)


def test_identified_file_loads_and_the_error_drops(identified):
    r, out = identified
    before = r["validation"]["frame"]["raw"]["relative_rms_error"]
    after = r["validation_after"]["frame"]["raw"]["relative_rms_error"]
    assert after < before / 3
    assert r["validation_after"]["frame"]["band"]["relative_rms_error"] < r["validation"]["frame"]["band"]["relative_rms_error"] / 5
    res = CliRunner().invoke(cli, ["devices", "show", str(out), "--json"])
    assert res.exit_code == 0, res.output
    dev = load_device(str(out))
    assert dev.concept == "tree" and dev.tree.motors == load_device("prototype").tree.motors
    imp = Imperfections.from_config(bench_config(dev, "sim"), dev.tree.motors)
    assert imp.coulomb_Nm[0] > 1e-3 and abs(np.degrees(imp.imu_alignment_rad[1]) - 2.0) < 0.4
    assert abs(imp.ft_scale - FT_SCALE) < 0.002 and np.allclose(imp.ft_offset_Nm, FT_OFFSET, atol=1e-4)


def test_plot_and_csv_input(runs, tmp_path):
    res = CliRunner().invoke(cli, ["validate", str(runs["nominal"]), "--plot"])
    assert res.exit_code == 0, res.output
    assert (runs["nominal"] / "validate.png").stat().st_size > 10_000
    # the log.csv alone, with the device named
    v = _validate(runs["nominal"] / "log.csv", "--device", "prototype")["validation"]
    assert v["frame"]["raw"]["relative_rms_error"] < 0.006


def test_user_errors_are_messages(runs, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,phase\n0,0\n0.001,0\n")
    res = CliRunner().invoke(cli, ["validate", str(bad), "--device", "prototype"])
    assert res.exit_code == 1 and "lacks the column" in res.output and "Traceback" not in res.output
    res = CliRunner().invoke(cli, ["validate", str(tmp_path / "missing")])
    assert res.exit_code == 1 and "no such run directory" in res.output
    res = CliRunner().invoke(cli, ["validate", str(runs["nominal"]), "--out", str(tmp_path / "x.yaml")])
    assert res.exit_code == 2
    res = CliRunner().invoke(cli, ["validate", str(runs["nominal"] / "log.csv")])
    assert res.exit_code == 1 and "--device" in res.output


def test_plant_keys_are_validated_with_locations(tmp_path):
    d = json.loads(json.dumps(load_device("prototype").doc.data))
    d["bench"] = {"motors": {"friction": {"gimbal9": {"coulomb_Nm": 0.1}}}}
    p = tmp_path / "f.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    with pytest.raises(IgenError, match=r"f\.yaml:\d+:\d+: bench\.motors\.friction\.gimbal9"):
        bench_config(load_device(str(p)))
    d["bench"] = {"imu": {"alignment_deg": [0, 2]}}
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    with pytest.raises(IgenError, match=r"bench\.imu\.alignment_deg"):
        bench_config(load_device(str(p)))
    d["bench"] = {"motors": {"friction": {"gimbal1": {"coulomb_Nm": -1}}}}
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    with pytest.raises(IgenError, match=r"coulomb_Nm: must be >= 0"):
        bench_config(load_device(str(p)))


def test_plant_with_other_motors_is_refused(tmp_path):
    res = CliRunner().invoke(cli, ["run", "prototype", "--plant", "dgg", "--duration", "0.2", "--out", str(tmp_path)])
    assert res.exit_code == 1 and "motors" in res.output and "Traceback" not in res.output


def test_rotation_is_rodrigues():
    R = rotation(np.radians([0.0, 2.0, 0.0]))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(R[0, 2], np.sin(np.radians(2.0)), rtol=1e-12)
