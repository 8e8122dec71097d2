"""numpydoc sections on the public API of igen_cli.sim and igen_cli.bench.interfaces.

A small structural check (no numpydoc dependency): every listed callable has a ``Parameters``
section naming each of its parameters (``a, b : type`` lines count for both) and a ``Returns``
section unless it returns nothing; every listed data class has an ``Attributes`` section naming
each field.
"""

import dataclasses
import inspect
import re

import pytest

from igen_cli.bench import interfaces
from igen_cli.sim import identify, imperfections, motion, motion_checks, motion_io, scenario, simulate, validate

FUNCTIONS = [
    simulate.simulate, simulate.simulate_batch,
    scenario.frange, scenario.parse_values, scenario.inertia_matrix, scenario.load_scenario,
    scenario.Scenario.inertia, scenario.Scenario.initial_state,
    motion.unit, motion.band_kept_hz, motion.SampledMotion.from_csv,
    imperfections.rotation, imperfections.friction_basis, imperfections.friction_torque,
    imperfections.dlpf_delay_s,
    motion_io.read_log, motion_io.parse_columns, motion_io.sensor_rotation,
    motion_checks.check_samples,
    validate.reconstruct, validate.model_torque, validate.validate,
    identify.identify, identify.report,
    interfaces.ImuBackend.read, interfaces.MotorBackend.read, interfaces.MotorBackend.write,
    interfaces.ForceTorqueBackend.read,
]
CLASSES = [simulate.SimResult, scenario.Scenario, imperfections.Imperfections, interfaces.ImuSample,
           interfaces.MotorState, interfaces.MotorCommand, interfaces.FtSample]
PARAMETER_CLASSES = [motion.AxisSine, motion.SineSum, interfaces.BenchFault]


def sections(doc):
    """``{title: [lines]}`` of a numpydoc docstring (a title line followed by a dashes line)."""
    lines = inspect.cleandoc(doc or "").splitlines()
    out, current = {}, None
    for k, line in enumerate(lines):
        if k + 1 < len(lines) and re.fullmatch(r"-{3,}", lines[k + 1].strip()) and line.strip():
            current = line.strip()
            out[current] = []
        elif current and not re.fullmatch(r"-{3,}", line.strip()):
            out[current].append(line)
    return out


def documented_names(lines):
    names = set()
    for line in lines:
        if line and not line.startswith(" "):
            head = line.split(" : ")[0]
            names |= {n.strip().lstrip("*") for n in head.split(",")}
    return names


def _id(obj):
    return getattr(obj, "__qualname__", repr(obj))


@pytest.mark.parametrize("fn", FUNCTIONS, ids=_id)
def test_function_has_numpydoc_sections(fn):
    sec = sections(fn.__doc__)
    params = [p for p in inspect.signature(fn).parameters if p not in ("self", "cls")]
    if params:
        assert "Parameters" in sec, f"{_id(fn)}: no Parameters section"
        missing = set(params) - documented_names(sec["Parameters"])
        assert not missing, f"{_id(fn)}: parameters not documented: {sorted(missing)}"
    ret = inspect.signature(fn).return_annotation
    if ret not in (None, "None"):
        assert "Returns" in sec, f"{_id(fn)}: no Returns section"


@pytest.mark.parametrize("cls", CLASSES, ids=_id)
def test_data_class_has_attributes_section(cls):
    sec = sections(cls.__doc__)
    assert "Attributes" in sec, f"{cls.__name__}: no Attributes section"
    missing = {f.name for f in dataclasses.fields(cls)} - documented_names(sec["Attributes"])
    assert not missing, f"{cls.__name__}: fields not documented: {sorted(missing)}"


@pytest.mark.parametrize("cls", PARAMETER_CLASSES, ids=_id)
def test_class_documents_its_parameters(cls):
    sec = sections(cls.__doc__)
    assert "Parameters" in sec
    params = [p for p in inspect.signature(cls).parameters]
    missing = set(params) - documented_names(sec["Parameters"])
    assert not missing, f"{cls.__name__}: parameters not documented: {sorted(missing)}"
