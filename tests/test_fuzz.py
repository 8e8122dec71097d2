"""Fuzzing the file readers (issue 11): device files, scenario files, ``tuning:`` and ``bench:``
sections, motion logs. Valid, near-valid (schema-driven: right keys, values out of range, wrong
types, NaN, huge numbers) and hostile (aliases, recursive aliases, deep nesting, binary) inputs.

For each example: a result, or an :class:`~igen_cli.errors.IgenError` whose message is ONE line
naming the file (``file:line:col: key: reason``, or ``file: reason`` where no line applies) - never
another exception (a traceback for the user) - within hypothesis's per-example deadline and a
memory budget measured by tracemalloc. Total wall time is never asserted.

Profiles: the default runs a few seconds of examples (CI); ``HYPOTHESIS_PROFILE=long`` many more:

    HYPOTHESIS_PROFILE=long pytest tests/test_fuzz.py
"""

from __future__ import annotations

import math
import os
import tracemalloc

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from igen_cli.bench.backends import BENCH_SCHEMA, bench_config
from igen_cli.config import loader
from igen_cli.config.schema import Anything, Boolean, Inertia, ListOf, Mapping, Number, String, Vector
from igen_cli.device import builtin_devices, load_device
from igen_cli.errors import IgenError
from igen_cli.sim.motion import SampledMotion
from igen_cli.sim.scenario import SCENARIO_SCHEMA, builtin_scenarios, load_scenario
from igen_cli.sim.washout import CONTROLLER_SCHEMA, MOTOR_TUNING_SCHEMA, TUNING_SCHEMA, WASHOUT_SCHEMA, \
    validate_tuning

PROFILES = {
    "default": dict(max_examples=25, deadline=3000),
    "long": dict(max_examples=1500, deadline=10000),
}
FUZZ = settings(**PROFILES[os.environ.get("HYPOTHESIS_PROFILE", "default")
                           if os.environ.get("HYPOTHESIS_PROFILE") in PROFILES else "default"],
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                       HealthCheck.data_too_large],
                derandomize=False)
MEMORY_BUDGET = 64e6
"""Peak bytes allocated by one example (tracemalloc); a billion-laughs expansion would be GBs."""

DEVICES = {name: path.read_text() for name, path in builtin_devices().items()}
SCENARIOS = {name: path.read_text() for name, path in builtin_scenarios().items()}
load_device("prototype")     # imports and caches outside the deadline of the first example


# --- the oracle ------------------------------------------------------------------------------------

def outcome(path, fn, *args):
    """Run ``fn``: a value, or a one-line IgenError naming ``path``. Anything else fails the test."""
    tracemalloc.start()
    try:
        try:
            return fn(*args)
        except IgenError as exc:
            text = str(exc)
            assert "\n" not in text.strip(), f"multi-line error: {text!r}"
            assert str(path) in text, f"error does not name the file: {text!r}"
            return exc
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak < MEMORY_BUDGET, f"peak {peak / 1e6:.0f} MB"


# --- strategies ------------------------------------------------------------------------------------

WEIRD_FLOATS = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-320, 0.0, -0.0, 1e300])
SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(-10 ** 30, 10 ** 30), WEIRD_FLOATS,
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20), st.sampled_from(["[bold]", "1e-3", "0x1F", "1:2:3", "~", "yes", "2001-13-45", "-.inf"]),
)
HOSTILE = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                        st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                       max_leaves=12)


def near(field, draw, depth=0):
    """A value for a schema ``field``: usually of the right shape (keys of a Mapping, numbers around
    the bounds), sometimes hostile (wrong type, NaN, huge)."""
    if draw(st.integers(0, 9)) == 0 or depth > 6:
        return draw(HOSTILE)
    if isinstance(field, Number):
        lo = field.minimum if field.minimum is not None else -1e3
        hi = field.maximum if field.maximum is not None else 1e3
        return draw(st.one_of(st.floats(lo, hi), st.integers(int(max(lo, -1e6)), int(min(hi, 1e6))),
                              st.sampled_from([lo, hi, lo - 1, hi + 1, 0]), WEIRD_FLOATS))
    if isinstance(field, String):
        return draw(st.sampled_from(list(field.choices)) if field.choices and draw(st.booleans())
                    else st.text(max_size=12))
    if isinstance(field, Boolean):
        return draw(st.booleans())
    if isinstance(field, Vector):
        return draw(st.lists(st.one_of(st.floats(-2, 2), WEIRD_FLOATS), min_size=field.length - 1,
                             max_size=field.length + 1))
    if isinstance(field, Inertia):
        return draw(st.one_of(st.lists(st.floats(-1e-3, 1e-2), min_size=3, max_size=3),
                              st.lists(st.lists(st.floats(-1e-3, 1e-2), min_size=3, max_size=3), min_size=3,
                                       max_size=3), HOSTILE))
    if isinstance(field, Mapping):
        keys = draw(st.lists(st.sampled_from(sorted(field.fields)), unique=True)) if field.fields else []
        out = {k: near(field.fields[k], draw, depth + 1) for k in keys}
        if draw(st.integers(0, 5)) == 0:
            out[draw(st.text(min_size=1, max_size=8))] = draw(HOSTILE)
        return out
    if isinstance(field, ListOf):
        return [near(field.item, draw, depth + 1) for _ in range(draw(st.integers(0, 4)))]
    return draw(HOSTILE)


@st.composite
def mutated(draw, text):
    """A valid YAML document with a few values replaced, deleted or added."""
    data = yaml.safe_load(text)

    def walk(node, depth=0):
        if isinstance(node, dict) and node and depth < 8:
            key = draw(st.sampled_from(sorted(node, key=str)))
            action = draw(st.integers(0, 5))
            if action == 0:
                del node[key]
            elif action == 1:
                node[key] = draw(HOSTILE)
            elif action == 2:
                node[draw(st.text(min_size=1, max_size=6))] = draw(HOSTILE)
            else:
                walk(node[key], depth + 1)
        elif isinstance(node, list) and node and depth < 8:
            k = draw(st.integers(0, len(node) - 1))
            if draw(st.booleans()):
                node[k] = draw(HOSTILE)
            else:
                walk(node[k], depth + 1)
    for _ in range(draw(st.integers(0, 3))):
        walk(data)
    return yaml.safe_dump(data, sort_keys=False)


@st.composite
def hostile_yaml(draw, head="concept: dgg\n"):
    """Aliases (wide, deep, recursive), deep nesting, binary, broken syntax."""
    kind = draw(st.integers(0, 6))
    if kind == 0:      # billion laughs of random width and depth
        width, depth = draw(st.integers(2, 12)), draw(st.integers(2, 12))
        lines = ["params:", "  a0: &a0 [" + ", ".join(["x"] * width) + "]"]
        lines += [f"  a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]" for i in range(1, depth)]
        return head + "\n".join(lines) + "\n"
    if kind == 1:      # recursive aliases
        return head + draw(st.sampled_from(["params: &a {x: *a}\n", "params: &a [1, [2, *a]]\n",
                                            "params: {p: &b {q: [*b]}}\n"]))
    if kind == 2:      # deep nesting, flow or block
        n = draw(st.integers(1, 3000))
        if draw(st.booleans()):
            return head + "params: " + "[" * n + "]" * n + "\n"
        n = min(n, 300)
        return head + "params:\n" + "".join("  " * (i + 1) + f"k{i}:\n" for i in range(n)) + "  " * (n + 1) + "1\n"
    if kind == 3:      # binary
        return draw(st.binary(max_size=200))
    if kind == 4:      # many aliases
        n = draw(st.integers(1, 3000))
        return head + "x: &x 1\nparams: [" + ", ".join(["*x"] * n) + "]\n"
    if kind == 5:      # huge numbers, tags, merge keys, duplicate keys
        return head + draw(st.sampled_from([
            "params: {x: " + "9" * 5000 + "}\n", "params: !!python/object:os.system {}\n",
            "params: {<<: {a: 1}}\n", "params: {a: 1, a: 2}\n", "params: {x: 1e99999}\n",
            "params: !!binary aGVsbG8=\n", "params: {x: !!float nan}\n", "params: {? [a, b] : 1}\n",
            "--- a\n--- b\n"]))
    return draw(st.text(max_size=200))


def _write(tmp_path_factory, content, name="f.yaml"):
    path = tmp_path_factory.mktemp("fuzz") / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8", errors="surrogatepass")
    return path


def _device(path):
    dev = load_device(str(path))
    bench_config(dev)
    validate_tuning(dev)
    return dev


# --- device files ----------------------------------------------------------------------------------

@FUZZ
@given(data=st.data())
def test_fuzz_device_files(tmp_path_factory, data):
    text = data.draw(st.one_of(
        st.sampled_from(sorted(DEVICES.values())),
        st.sampled_from(sorted(DEVICES.values())).flatmap(mutated),
        hostile_yaml(),
    ))
    try:
        path = _write(tmp_path_factory, text)
    except UnicodeEncodeError:
        return
    outcome(path, _device, path)


TUNING_PART = {"tuning": Mapping({**TUNING_SCHEMA.fields, "motors": Anything()})}


@st.composite
def tuning_section(draw):
    section = near(Mapping({k: f for k, f in TUNING_SCHEMA.fields.items() if k != "motors"}), draw)
    if not isinstance(section, dict):
        return section                  # a hostile section as a whole
    motors = {}
    for name in draw(st.lists(st.sampled_from(["gimbal1", "gimbal2", "flywheel1", "flywheel2", "nope"]),
                              unique=True, max_size=4)):
        entry = near(Mapping({k: f for k, f in MOTOR_TUNING_SCHEMA.fields.items()
                              if k not in ("controller", "washout")}), draw)
        if not isinstance(entry, dict):
            motors[name] = entry
            continue
        if draw(st.booleans()):
            entry["controller"] = near(CONTROLLER_SCHEMA, draw)
        if draw(st.booleans()):
            entry["washout"] = near(WASHOUT_SCHEMA, draw)
        motors[name] = entry
    section["motors"] = motors if draw(st.integers(0, 6)) else draw(HOSTILE)
    return section


@FUZZ
@given(data=st.data())
def test_fuzz_bench_and_tuning_sections(tmp_path_factory, data):
    base = yaml.safe_load(DEVICES["prototype"])
    if data.draw(st.booleans()):
        base["bench"] = near(BENCH_SCHEMA, data.draw)
    if data.draw(st.booleans()):
        base["tuning"] = data.draw(tuning_section())
    path = _write(tmp_path_factory, yaml.safe_dump(base, sort_keys=False))
    outcome(path, _device, path)


# --- scenario files --------------------------------------------------------------------------------

@st.composite
def near_scenario(draw):
    return yaml.safe_dump(near(SCENARIO_SCHEMA, draw), sort_keys=False)


@FUZZ
@given(data=st.data())
def test_fuzz_scenario_files(tmp_path_factory, data):
    text = data.draw(st.one_of(
        st.sampled_from(sorted(SCENARIOS.values())).flatmap(mutated),
        near_scenario(),
        hostile_yaml(head="name: s\n"),
    ))
    try:
        path = _write(tmp_path_factory, text)
    except UnicodeEncodeError:
        return
    outcome(path, load_scenario, path)


# --- motion logs -----------------------------------------------------------------------------------

CELL = st.one_of(st.floats(-1e3, 1e3).map(repr), st.integers(-10, 10).map(str),
                 st.sampled_from(["nan", "inf", "-inf", "1e309", "", "x", "[ns]", "0x10", "1e-3", " 1 "]))


@st.composite
def motion_log(draw):
    kind = draw(st.integers(0, 4))
    if kind == 0:
        return draw(st.binary(max_size=300))
    header = draw(st.sampled_from(["t,wx,wy,wz", "t,wx,wy,wz,extra", "t [s],wx,wy,wz", "wx,wy,wz", "", "t;wx;wy;wz"]))
    n = draw(st.integers(0, 60))
    if kind == 1:     # valid: increasing time, finite values
        t = 0.0
        rows = []
        for _ in range(n):
            t += draw(st.floats(1e-4, 0.1))
            rows.append(",".join([repr(t)] + [repr(draw(st.floats(-10, 10))) for _ in range(3)]))
    else:
        rows = [",".join(draw(st.lists(CELL, min_size=0, max_size=6))) for _ in range(n)]
    return "\n".join([header] + rows) + draw(st.sampled_from(["\n", "", "\r\n", "\n\n\n"]))


@settings(FUZZ, deadline=None if FUZZ.deadline is None else 4 * FUZZ.deadline)   # a spline fit per log
@given(text=motion_log())
def test_fuzz_motion_logs(tmp_path_factory, text):
    path = _write(tmp_path_factory, text, "m.csv")
    result = outcome(path, SampledMotion.from_csv, path)
    if not isinstance(result, IgenError):
        omega, domega = result(result.t0 + 0.5 * result.duration)
        assert omega.shape == (3,) or omega.shape[-1] == 3


# --- the loader itself, on raw text ----------------------------------------------------------------

@FUZZ
@given(text=st.one_of(hostile_yaml(head=""), st.text(max_size=300)))
def test_fuzz_loader_raw_text(text):
    if isinstance(text, bytes):
        text = text.decode("latin-1")
    result = outcome("<fuzz>", loader.parse, text, "<fuzz>")
    if not isinstance(result, IgenError):
        assert isinstance(result.marks, dict)
