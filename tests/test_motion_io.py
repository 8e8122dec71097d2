"""Motion logs as they come: every layout read from a small real sample, units, axes, messages."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from igen_cli.commands.main import cli
from igen_cli.sim.motion import SampledMotion, band_kept_hz
from igen_cli.sim.motion_io import MotionLogError, parse_columns, read_log, sensor_rotation

DATA = Path(__file__).parent / "data" / "motions"
SHARED = Path("/work/shared/motions/iphone-hand-10s-sensorlogger.csv")


def _reference():
    """The fixture's motion as the Sensor Logger file holds it: seconds_elapsed and x, y, z."""
    rows = [line.split(",") for line in (DATA / "sensorlogger-Gyroscope.csv").read_text().splitlines()[1:]]
    t = np.array([float(r[1]) for r in rows])
    return t - t[0], np.array([[float(r[4]), float(r[3]), float(r[2])] for r in rows])


@pytest.mark.parametrize("name,fmt,columns,tol", [
    ("sensorlogger-Gyroscope.csv", "sensorlogger", None, 0.0),
    ("phyphox-Gyroscope.csv", "phyphox", None, 1e-8),
    ("phyphox-deg-semicolon.csv", "phyphox", None, 1e-8),
    ("euroc-imu0-data.csv", "euroc", None, 1e-6),
    ("generic-ms-dps.csv", "columns", "t=timestamp_ms,x=gyro_x_dps,y=gyro_y_dps,z=gyro_z_dps,t_unit=ms,unit=deg/s",
     1e-9),
])
def test_each_layout_reads_the_same_motion(name, fmt, columns, tol):
    log = read_log(DATA / name, columns=columns)
    t, w = _reference()
    assert log.layout.format == fmt
    assert log.t.shape == t.shape and log.lines[0] == 2
    # times within 1 us (EuRoC's ns stamps against Sensor Logger's float seconds), rates within 1e-8 rel
    np.testing.assert_allclose(log.t, t, atol=1e-6 if fmt in ("euroc", "columns", "phyphox") else 0)
    np.testing.assert_allclose(log.omega, w, rtol=tol, atol=tol)


def test_euroc_ns_stamps_are_differenced_exactly():
    log = read_log(DATA / "euroc-imu0-data.csv")
    assert log.t[1] == (1760565906258652200 - 1760565906248623000) * 1e-9
    assert log.layout.range_rad_s == pytest.approx(math.radians(1000))


def test_sensor_logger_gives_exactly_the_motion_of_its_igen_conversion(tmp_path):
    src = SHARED if SHARED.is_file() else DATA / "sensorlogger-Gyroscope.csv"
    rows = [line.split(",") for line in src.read_text().splitlines()[1:]]
    conv = tmp_path / "converted.csv"
    conv.write_text("t,wx,wy,wz\n" + "".join(f"{r[1]},{r[4]},{r[3]},{r[2]}\n" for r in rows))
    a, b = SampledMotion.from_csv(src), SampledMotion.from_csv(conv)
    assert a.describe()["format"] == "sensorlogger" and b.describe()["format"] == "igen"
    t = np.linspace(0, a.duration, 997)
    for x, y in zip(a(t), b(t)):
        assert np.array_equal(x, y)
    assert np.array_equal(a(0.37)[0], b(0.37)[0]) and np.array_equal(a(0.37)[1], b(0.37)[1])


@pytest.mark.parametrize("text,expected", [
    ("x=-y,y=x,z=z", [[0, -1, 0], [1, 0, 0], [0, 0, 1]]),
    ("-y,x,z", [[0, -1, 0], [1, 0, 0], [0, 0, 1]]),
    ("0,-1,0,1,0,0,0,0,1", [[0, -1, 0], [1, 0, 0], [0, 0, 1]]),
    (f"{math.cos(math.pi / 4)},0,0,{math.sin(math.pi / 4)}", [[0, -1, 0], [1, 0, 0], [0, 0, 1]]),  # 90 deg about z
    ([[1, 0, 0], [0, 1, 0], [0, 0, 1]], np.eye(3)),
])
def test_rotation_forms_agree(text, expected):
    np.testing.assert_allclose(sensor_rotation(text), expected, atol=1e-12)


@pytest.mark.parametrize("text,message", [
    ("-x,y,z", "a reflection"),
    ("x,x,z", "not orthonormal"),
    ("1,0,0,0,1,0,0,0,1.01", "not orthonormal"),
    ("1,0,0,0.1", "unit norm"),
    ("x=y,y=x", "each frame axis once"),
    ("1,2", "got 2 values"),
    ("up,x,z", "signed permutation"),
])
def test_bad_rotations_are_refused(text, message):
    with pytest.raises(MotionLogError, match=message):
        sensor_rotation(text)


def test_axes_and_units_round_trip(tmp_path):
    """A frame motion written as a rotated sensor's deg/s, ms log comes back in the frame's rad/s."""
    t = np.linspace(0, 2, 401)
    w_frame = np.column_stack([0.5 * np.sin(2 * np.pi * t), 0.3 * np.cos(3 * t), -0.2 + 0 * t])
    R = sensor_rotation("x=-y,y=z,z=-x")                 # Omega_B = R omega_S
    w_sensor = w_frame @ R                                # omega_S = R^T Omega_B
    path = tmp_path / "log.csv"
    np.savetxt(path, np.column_stack([t * 1e3, np.degrees(w_sensor)]), delimiter=",",
               header="ms,gx,gy,gz", comments="", fmt="%.17g")
    m = SampledMotion.from_csv(path, columns="t=ms,x=gx,y=gy,z=gz,t_unit=ms,unit=deg/s", rotation="x=-y,y=z,z=-x")
    ws, _ = m(t[60:-60])               # away from the filter's edge transients (0.3 s)
    np.testing.assert_allclose(ws, w_frame[60:-60], atol=1e-5)
    assert m.describe()["rotation"] == R.tolist()


def test_smoothing_keeps_the_band_and_reports_it():
    assert band_kept_hz(15.0, 0.99) == pytest.approx(8.45, abs=0.01)
    t = np.arange(0, 4, 0.005)
    for f in (0.5, 2.0, 5.0):
        w = np.column_stack([np.sin(2 * np.pi * f * t)] * 3)
        m = SampledMotion(t, w)
        ws, dws = m(t[200:-200])
        assert np.abs(ws - w[200:-200]).max() < 1e-3
        assert np.abs(dws[:, 0] - 2 * np.pi * f * np.cos(2 * np.pi * f * t[200:-200])).max() < 2e-3 * 2 * np.pi * f
    # 40 Hz (vibration) is removed
    w = np.column_stack([np.sin(2 * np.pi * 40 * t)] * 3)
    assert np.abs(SampledMotion(t, w)(t[200:-200])[0]).max() < 1e-3


def test_unknown_header_lists_the_layouts_with_brackets_kept(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("stamp [us],gx [dps],gy,gz\n" + "".join(f"{k},0,0,0\n" for k in range(10)))
    out = CliRunner().invoke(cli, ["simulate", "--motion-csv", str(path), "--out", str(tmp_path)])
    text = out.output.replace("\n", "")
    assert out.exit_code == 1
    assert "stamp [us],gx [dps]" in text and "#timestamp [ns],w_RS_S_x [rad s^-1]" in text
    assert "--motion-columns t=COL" in text and "Sensor Logger" in text and "phyphox" in text


def test_columns_errors():
    with pytest.raises(MotionLogError, match="missing z"):
        parse_columns("t=a,x=b,y=c")
    with pytest.raises(MotionLogError, match="t_unit must be one of"):
        parse_columns("t=a,x=b,y=c,z=d,t_unit=min")
    with pytest.raises(MotionLogError, match="no column 'nope'"):
        read_log(DATA / "generic-ms-dps.csv", columns="t=nope,x=gyro_x_dps,y=gyro_y_dps,z=gyro_z_dps")


def test_cli_reads_every_layout_and_reports_the_format(tmp_path):
    for name, extra in [("sensorlogger-Gyroscope.csv", []), ("euroc-imu0-data.csv", ["--motion-rotation", "-y,x,z"]),
                        ("generic-ms-dps.csv", ["--motion-columns", "t=timestamp_ms,x=gyro_x_dps,y=gyro_y_dps,"
                                                "z=gyro_z_dps,t_unit=ms,unit=deg/s"])]:
        out = CliRunner().invoke(cli, ["simulate", "flywheels", "--motion-csv", str(DATA / name), "--json",
                                       "--out", str(tmp_path)] + extra)
        assert out.exit_code == 0, out.output
        s = json.loads(out.stdout)
        assert s["motion"]["format"] == name.split("-")[0].replace("generic", "columns")
        assert s["motion"]["issues"] == [] and s["status"] == "ok"


def test_scenario_file_motion_keys(tmp_path):
    (tmp_path / "s.yaml").write_text(f"motion:\n  type: csv\n  path: {DATA / 'generic-ms-dps.csv'}\n"
                                     "  columns: {t: timestamp_ms, x: gyro_x_dps, y: gyro_y_dps, z: gyro_z_dps, "
                                     "t_unit: ms, unit: deg/s}\n  rotation: -y,x,z\n  cutoff_hz: 10\n")
    out = CliRunner().invoke(cli, ["simulate", "flywheels", "--scenario", str(tmp_path / "s.yaml"), "--json",
                                   "--out", str(tmp_path)])
    assert out.exit_code == 0, out.output
    m = json.loads(out.stdout)["motion"]
    assert m["format"] == "columns" and m["smoothing"]["cutoff_hz"] == 10 and m["rotation"][0] == [0, -1, 0]
    (tmp_path / "s.yaml").write_text(f"motion:\n  type: csv\n  path: {DATA / 'euroc-imu0-data.csv'}\n"
                                     "  rotation: -x,y,z\n")
    out = CliRunner().invoke(cli, ["simulate", "--scenario", str(tmp_path / "s.yaml"), "--out", str(tmp_path)])
    assert out.exit_code == 1 and "s.yaml:4:" in out.output and "motion.rotation" in out.output \
        and "reflection" in out.output
