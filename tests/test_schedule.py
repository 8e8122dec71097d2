"""Loops designed at several wheel speeds (tuning.schedule, igen tune --schedule-rpm), the bench running
the design nearest its wheel speed: the wheels' momentum couples the gimbal loops gyroscopically."""

import pytest

from _devices import untuned_text
from igen_cli.bench.session import run_session
from igen_cli.config.tuning import loops_at_wheel_speed, validate_tuning
from igen_cli.device import load_device
from igen_cli.errors import DeviceFileError
from igen_cli.sim.scenario import Scenario


def _section(main_rpm, *speeds):
    c = lambda kp: {"controller": {"kp": kp}, "margins": None, "washout": None, "drive": "current"}
    return {"wheel_speed_rpm": main_rpm, "motors": {"g": c(1.0)},
            "schedule": {float(s): {"g": c(float(s))} for s in speeds}}


@pytest.mark.parametrize("run_rpm, design", [(0, 500), (500, 500), (1000, 500), (1250, 2000), (1500, 2000),
                                             (2000, 2000), (5000, 2000), (-2000, 2000)])
def test_the_bench_takes_the_design_nearest_its_wheel_speed_and_the_faster_on_a_tie(run_rpm, design):
    entries, rpm = loops_at_wheel_speed(_section(500.0, 2000), run_rpm)
    assert rpm == design and entries["g"]["controller"]["kp"] == (1.0 if design == 500 else 2000.0)


def test_a_section_without_its_design_speed_is_one_design():
    sec = _section(None, 2000)
    assert loops_at_wheel_speed(sec, 2000) == (sec["motors"], None)


def test_a_bad_schedule_is_located_in_the_file(tmp_path):
    p = tmp_path / "dgg.yaml"
    text = open(load_device("dgg").path).read().replace("  schedule:\n    '2000':", "  schedule:\n    fast:")
    p.write_text(text)
    with pytest.raises(DeviceFileError, match=r"tuning\.schedule\.fast: expected a wheel speed in rpm") as exc:
        validate_tuning(load_device(str(p)))
    assert exc.value.line == text.splitlines().index("    fast:") + 1
    p.write_text(untuned_text("dgg") + "tuning:\n  wheel_speed_rpm: 500\n  motors: {}\n  schedule:\n"
                 "    '2000':\n      gimbal9: {controller: {kp: 1, derivative_filter_s: 0, sample_time_s: 0.001, "
                 "output_limit: 1, output_unit: A}}\n")
    with pytest.raises(DeviceFileError, match="gimbal9: not a motor of this device"):
        validate_tuning(load_device(str(p)))


def test_the_dgg_at_2000_rpm_renders_within_tolerance_on_its_2000_rpm_loops(tmp_path):
    """The DGG ships loops designed at 500 and 2000 rpm. At 2000 rpm the 500-rpm loops rendered
    16-41 % in band (60 s, simulated bench): a short run on the 2000-rpm design is within the
    verdict's tolerance, and a run at 500 rpm keeps the 500-rpm design."""
    dev = load_device("dgg")
    fast = run_session(dev, Scenario().with_(wheel_speed_rpm=2000.0, inertia_ratio=1.5, duration_s=3.0),
                       tmp_path / "fast").summary
    assert {m: fast["motors"][m]["gains_from"] for m in dev.tree.motors} == \
        dict.fromkeys(dev.tree.motors, "tuning (2000 rpm design)")
    assert fast["status"] == "ok", fast["message"]
    judge = fast["rendering"]["judges"]["true_torque"]
    assert judge["in_band_error"] < 0.10 and judge["full_band_error"] < 0.20
    slow = run_session(dev, Scenario().with_(duration_s=0.2), tmp_path / "slow").summary
    assert slow["motors"]["gimbal1"]["gains_from"] == "tuning (500 rpm design)"


@pytest.mark.parametrize("edit, reason", [
    (lambda t: t.replace("  wheel_speed_rpm: 500.0\n", ""), "a schedule needs tuning.wheel_speed_rpm"),
    (lambda t: t[:t.index("  schedule:")] + "  schedule: [2000]\n", "expected a mapping of wheel speed"),
    (lambda t: t.replace("  schedule:\n    '2000':", "  schedule:\n    '500':"), "a second design at 500 rpm"),
])
def test_a_schedule_that_cannot_be_read_as_meant_is_refused(tmp_path, edit, reason):
    """A schedule without the main design's speed would be ignored, and two designs at one speed
    would keep the last: both refused, located in the file, never a traceback."""
    p = tmp_path / "dgg.yaml"
    p.write_text(edit(open(load_device("dgg").path).read()))
    with pytest.raises(DeviceFileError, match=reason):
        validate_tuning(load_device(str(p)))
