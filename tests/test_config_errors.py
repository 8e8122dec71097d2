"""Config tests: each malformed device or scenario file gives its exact file:line:col: key: reason."""

import pytest
from click.testing import CliRunner

from igen_cli.commands.main import cli
from igen_cli.device import load_device
from igen_cli.errors import DeviceFileError
from igen_cli.sim.scenario import load_scenario

GOOD = """\
concept: dgg
params:
  frame:
    mass_kg: 0.271
    inertia_kg_m2: [1.882e-3, 1.882e-3, 1.882e-3]
  flywheel:
    mass_kg: 0.204
    inertia_kg_m2: [0.286e-3, 0.286e-3, 0.570e-3]
"""

CASES = [
    ("mass_kg: 0.271", "mass_kg: -0.271", "4:5: params.frame.mass_kg: must be >= 0.0, got -0.271"),
    ("mass_kg: 0.271", "mass_kg: heavy", "4:5: params.frame.mass_kg: expected a number, got str 'heavy'"),
    ("mass_kg: 0.271", "mass_kg: 0.271\n    colour: red",
     "5:5: params.frame.colour: unknown key; expected one of mass_kg, inertia_kg_m2"),
    ("[0.286e-3, 0.286e-3, 0.570e-3]", "[0.1e-3, 0.1e-3, 0.570e-3]",
     "8:5: params.flywheel.inertia_kg_m2: breaks the triangle inequality I1 + I2 >= I3 "
     "(principal moments [0.0001, 0.0001, 0.00057])"),
    ("[0.286e-3, 0.286e-3, 0.570e-3]", "[[1e-3, 2e-3, 0], [2e-3, 1e-3, 0], [0, 0, 1e-3]]",
     "8:5: params.flywheel.inertia_kg_m2: not positive semi-definite (principal moments [-0.001, 0.001, 0.003])"),
    ("[0.286e-3, 0.286e-3, 0.570e-3]", "[[1e-3, 2e-4, 0], [1e-4, 1e-3, 0], [0, 0, 1e-3]]",
     "8:5: params.flywheel.inertia_kg_m2: not symmetric"),
    ("[0.286e-3, 0.286e-3, 0.570e-3]", "[0.286e-3, 0.286e-3]",
     "8:5: params.flywheel.inertia_kg_m2: expected [Ixx, Iyy, Izz] or a 3x3 list of numbers"),
    ("concept: dgg", "concept: dgx", "1:1: concept: unknown concept 'dgx'; available: dgg, flywheels, offset_mass"),
    ("concept: dgg", "concept: dgg\nmass: 3", "2:1: mass: unknown key; expected one of"),
    ("  flywheel:", "  frame:", "6:3: params.frame: duplicate key (first at line 3)"),
    ("    mass_kg: 0.204\n", "", "6:3: params.flywheel: missing required key 'mass_kg'"),
    ("[1.882e-3, 1.882e-3, 1.882e-3]", "[1.882e-3, 1.882e-3, 1.882e-3", "invalid YAML"),
]


@pytest.mark.parametrize("old,new,expected", CASES)
def test_device_error_is_located(tmp_path, old, new, expected):
    path = tmp_path / "dev.yaml"
    assert old in GOOD
    path.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(DeviceFileError) as exc:
        load_device(str(path))
    assert str(exc.value).startswith(f"{path}:") and expected in str(exc.value)


def test_good_file_loads(tmp_path):
    path = tmp_path / "dev.yaml"
    path.write_text(GOOD)
    assert load_device(str(path)).tree.total_mass == pytest.approx(0.475)


def test_cli_reports_one_line_without_traceback(tmp_path):
    path = tmp_path / "dev.yaml"
    path.write_text(GOOD.replace("mass_kg: 0.271", "mass_kg: -1"))
    result = CliRunner().invoke(cli, ["devices", "show", str(path)])
    assert result.exit_code == 1
    assert "Traceback" not in result.output
    assert f"{path}:4:5: params.frame.mass_kg: must be >= 0.0, got -1" in result.output.replace("\n", "")


@pytest.mark.parametrize("old,new,expected", [
    ("0.0715", "-0.01", "params.ring.offset_m: must be >= 0.0, got -0.01"),
    ("0.143e-3", "0.1e-3", "params: ring: axial inertia 0.000285 > 2 x transverse 0.0001 breaks the triangle"),
])
def test_flywheels_errors(tmp_path, old, new, expected):
    from igen_cli.device import builtin_devices
    text = builtin_devices()["flywheels"].read_text()
    path = tmp_path / "fw.yaml"
    path.write_text(text.replace(old, new))
    with pytest.raises(DeviceFileError) as exc:
        load_device(str(path))
    assert expected in str(exc.value)


@pytest.mark.parametrize("old,new,expected", [
    ("com_m: [0.0, 0.0, 0.018]", "com_m: [0.0, 0.018]", "params.flywheels[0].com_m: expected a list of 3 numbers"),
    ("gimbal1: {motor: maxon-remax24-11w-24v", "gimbal9: {motor: maxon-remax24-11w-24v",
     "motors.gimbal9: not a motor of this device"),
    ("gearhead: maxon-gp22c-29, current_limit_A: 1.0, range_deg: 90", "gearhead: gp99",
     "motors.gimbal1.gearhead: unknown gearhead"),
])
def test_prototype_errors(tmp_path, old, new, expected):
    from igen_cli.device import builtin_devices
    text = builtin_devices()["prototype"].read_text()
    assert old in text
    path = tmp_path / "p.yaml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(DeviceFileError) as exc:
        load_device(str(path))
    assert expected in str(exc.value)


def test_non_unit_axis_in_scenario_is_fine_but_zero_axis_is_not(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("motion:\n  axis: [0, 0, 0]\n")
    with pytest.raises(DeviceFileError, match=r"s.yaml:2:3: motion.axis: axis is zero"):
        load_scenario(path)
    path.write_text("motion:\n  axis: [0, 2, 0]\n  frequency_hz: -1\n")
    with pytest.raises(DeviceFileError, match=r"s.yaml:3:3: motion.frequency_hz: must be positive"):
        load_scenario(path)


def test_unit_axis_required_in_tree():
    from igen_cli.config.schema import SchemaError, Vector
    with pytest.raises(SchemaError, match="norm is 2"):
        Vector(unit=True).validate([0, 2, 0], ("axis",))
    with pytest.raises(SchemaError, match="axis is zero"):
        Vector(unit=True).validate([0, 0, 0], ("axis",))


TREE = """\
concept: tree
params:
  bodies:
    - {name: frame, mass_kg: 0.3, inertia_kg_m2: [2e-3, 2e-3, 2e-3]}
    - {name: wheel, parent: frame, axis: [0, 0, 1], motor: m1, mass_kg: 0.1, inertia_kg_m2: [1e-4, 1e-4, 2e-4]}
    - {name: ring, parent: frame, axis: [1, 0, 0], motor: m2, mass_kg: 0.1, inertia_kg_m2: [2e-4, 1e-4, 1e-4]}
"""


@pytest.mark.parametrize("old,new,expected", [
    ("axis: [0, 0, 1]", "axis: [0, 0, 2]", "5:36: params.bodies[1].axis: axis must be a unit vector, its norm is 2"),
    ("axis: [0, 0, 1]", "axis: [0, 0, 0]", "5:36: params.bodies[1].axis: axis is zero"),
    ("name: ring", "name: wheel", "6:8: params.bodies[2].name: duplicate name 'wheel' (also item 1)"),
    ("parent: frame, axis: [1", "parent: nowhere, axis: [1",
     "6:20: params.bodies[2].parent: 'nowhere' is not a body listed before 'ring'"),
    ("axis: [1, 0, 0], ", "", "6:7: params.bodies[2]: body 'ring' needs parent, axis and motor"),
    ("mass_kg: 0.3", "mass_kg: -0.3", "4:21: params.bodies[0].mass_kg: must be >= 0.0, got -0.3"),
    ("ring, parent", "ring, parent", ""),
])
def test_tree_concept_errors(tmp_path, old, new, expected):
    path = tmp_path / "t.yaml"
    assert old in TREE
    path.write_text(TREE.replace(old, new, 1))
    if not expected:   # the unmodified file is valid
        assert load_device(str(path)).tree.motors == ("m1", "m2")
        return
    with pytest.raises(DeviceFileError) as exc:
        load_device(str(path))
    assert expected in str(exc.value), str(exc.value)
