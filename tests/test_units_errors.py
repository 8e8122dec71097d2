"""One place for unit conversions (config/units.py) and error classes that say what they are."""

import math

import numpy as np
import pytest

from igen_cli.config import units
from igen_cli.config.schema import Mapping, Number, SchemaError, Vector
from igen_cli.errors import DeviceFileError, IgenError, IgenValueError, ModelError
from igen_cli.sim.scenario import parse_values


def test_rpm_round_trip_and_values():
    assert units.rpm_to_rad_s(60.0) == pytest.approx(2 * math.pi, rel=1e-15)   # 1 rev/s
    assert units.rad_s_to_rpm(2 * math.pi) == pytest.approx(60.0, rel=1e-15)
    w = np.array([0.0, 100.0, -750.0])
    np.testing.assert_allclose(units.rad_s_to_rpm(units.rpm_to_rad_s(w)), w, rtol=1e-15)
    assert units.deg_to_rad(180.0) == pytest.approx(math.pi, rel=1e-15)
    assert units.rad_to_deg(math.pi / 2) == pytest.approx(90.0, rel=1e-15)


def test_bit_identical_to_the_former_hand_written_conversions():
    """Routing through units.py changed no output bit: same operations in the same order."""
    for v in (0.1, 500.0, 2999.999, 1e-7, 12345.678):
        assert units.rpm_to_rad_s(v) == v * np.pi / 30
        assert units.rad_s_to_rpm(v) == v * 30 / np.pi
        assert units.deg_to_rad(v) == v * math.pi / 180


def test_schema_scale_takes_a_unit_name():
    s = Mapping({"speed_rpm": Number(scale="rpm"), "range_deg": Number(scale="deg", default=90),
                 "axis_deg": Vector(scale="deg"), "mass_kg": Number()})
    out = s.validate({"speed_rpm": 30, "axis_deg": [180, 0, 90], "mass_kg": 2}, ())
    assert out["speed_rpm"] == pytest.approx(math.pi)
    assert out["range_deg"] == pytest.approx(math.pi / 2)       # the default is in the file's unit too
    np.testing.assert_allclose(out["axis_deg"], [math.pi, 0, math.pi / 2])
    assert out["mass_kg"] == 2.0 and isinstance(out["mass_kg"], float)
    with pytest.raises(IgenValueError, match="unknown unit 'furlong'"):
        Number(scale="furlong")
    with pytest.raises(IgenValueError, match="positive factor"):
        Number(scale=0)


def test_device_range_deg_goes_through_the_schema(tmp_path):
    from igen_cli.device import load_device
    dev = load_device("prototype")                 # gimbal1: range_deg 90, gimbal2: 60
    assert dev.actuators["gimbal1"].range_rad == 90 * math.pi / 180
    assert dev.actuators["gimbal2"].range_rad == 60 * math.pi / 180


def test_error_classes_say_what_they_are():
    for cls in (SchemaError, DeviceFileError, ModelError):
        assert issubclass(cls, IgenValueError)
    assert issubclass(IgenValueError, IgenError) and issubclass(IgenValueError, ValueError)
    with pytest.raises(SchemaError) as e:
        Number(positive=True).validate(-1, ("params", "mass_kg"))
    assert isinstance(e.value, IgenError) and str(e.value) == "params.mass_kg: must be positive, got -1"
    with pytest.raises(IgenValueError, match="range stop 0 is below start 1"):   # its own message
        parse_values("1:0:1")
    with pytest.raises(IgenValueError, match="range step must be > 0"):
        parse_values("0:1:0")
    with pytest.raises(ValueError):
        parse_values("a,b")


def test_protocol_value_errors_are_igen_value_errors():
    from igen_cli.bench import imu_protocol
    with pytest.raises(IgenValueError, match="gyro full scale"):
        imu_protocol.gyro_fs_sel_for(300)


def test_package_is_typed():
    """PEP 561: py.typed in the package and in its package-data (so a wheel ships it)."""
    import tomllib
    from pathlib import Path

    import igen_cli
    assert (Path(igen_cli.__file__).parent / "py.typed").is_file()
    root = Path(__file__).parents[1]          # the checkout (igen_cli may be installed, not editable)
    data = tomllib.loads((root / "pyproject.toml").read_text())
    assert "py.typed" in data["tool"]["setuptools"]["package-data"]["igen_cli"]


@pytest.mark.parametrize("value", [float("inf"), float("-inf"), [1.0, float("nan"), 2.0]])
def test_a_non_finite_inertia_is_refused_before_any_arithmetic(value):
    """The fuzzer's .inf: refused with the message, and without numpy's 'invalid value' warning
    (inf times the identity's zeros was computed first)."""
    import warnings

    from igen_cli.errors import IgenValueError
    from igen_cli.sim.scenario import inertia_matrix
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(IgenValueError, match="inertia must be"):
            inertia_matrix(value)
