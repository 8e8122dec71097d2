"""Issue 11: hostile files, interrupts and resource limits end in a clear message, in bounded time
and memory, with nothing lost. One test (at least) per row of the issue's table; each failed on
main 9b61096."""

import json
import logging
import re
import signal
import subprocess
import sys
import tracemalloc
import warnings

import pytest
from click.testing import CliRunner

from igen_cli.commands.main import cli
from igen_cli.config import limits, loader
from igen_cli.device import builtin_devices
from igen_cli.errors import DeviceFileError, format_below

LAUGHS = "\n".join(["concept: dgg", "params:", "  a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
                   + [f"  a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 9)]) + "\n"


def invoke(*args, **kw):
    return CliRunner().invoke(cli, [str(a) for a in args], **kw)


def one_line_error(out, where):
    """The output is one located ``error:`` line, no traceback."""
    lines = [ln for ln in out.output.splitlines() if ln.strip()]
    assert "Traceback" not in out.output, out.output
    assert len(lines) == 1 and lines[0].startswith("error: ") and where in lines[0], out.output
    return lines[0]


# --- YAML loader limits -----------------------------------------------------------------------------

def test_billion_laughs_refused_with_location_in_bounded_memory(tmp_path):
    path = tmp_path / "laughs.yaml"
    path.write_text(LAUGHS)
    assert len(LAUGHS) < 600
    tracemalloc.start()
    try:
        with pytest.raises(DeviceFileError, match=r"laughs.yaml:\d+:\d+: params\.a\d: expands to more than "
                                                  r"\d+ values .*limit yaml_nodes"):
            loader.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20e6      # 10^9 values expanded would be gigabytes


def test_billion_laughs_in_devices_dir_marks_it_and_lists_the_others(tmp_path):
    (tmp_path / "laughs.yaml").write_text(LAUGHS)
    (tmp_path / "rec.yaml").write_text("concept: dgg\nparams: &a {x: *a}\n")
    (tmp_path / "good.yaml").write_text(builtin_devices()["flywheels"].read_text())
    (tmp_path / "broken.yaml").write_text("concept: [\n")
    out = invoke("devices", "--dir", tmp_path)
    assert out.exit_code == 0, out.output
    # the description is the last column: its wrapped lines, box and blanks taken out, read on
    text = re.sub(r"[\s│]", "", out.output)
    for name in ("laughs", "rec", "broken"):
        assert name in text
    assert "INVALID" in text and "limityaml_nodes" in text and "recursiveYAMLalias" in text
    assert "Threeflywheelaxes" in text       # the good file is listed with its description


@pytest.mark.parametrize("text, where, reason", [
    ("params: &a {x: *a}\n", ":1:9: params.x:", "recursive YAML alias"),
    ("params: &a [1, *a]\n", ":1:9: params[1]:", "recursive YAML alias"),
    ("concept: dgg\nparams: " + "{a: " * 3000 + "1" + "}" * 3000 + "\n", ":2:", "nested deeper than 64"),
    ("concept: dgg\nparams: " + "[" * 100000 + "]" * 100000 + "\n", ":2:", "nested deeper than 64"),
    ("x: [" + ", ".join(["*a"] * 2000) + "]\nb: &a 1\n", ":1:", "more than 1000 YAML aliases"),
    ("b: &a 1\nx: [" + ", ".join(["*a"] * 2000) + "]\n", ":2:", "more than 1000 YAML aliases"),
    ("x: " + "9" * 5000 + "\n", ":1:4: x:", "cannot read the value"),
])
def test_hostile_yaml_is_one_located_line(tmp_path, text, where, reason):
    path = tmp_path / "d.yaml"
    path.write_text(text)
    out = invoke("devices", "show", path)
    assert out.exit_code == 1
    line = one_line_error(out, f"{path}{where}")
    assert reason in line


def test_yaml_size_cap_before_reading(tmp_path, monkeypatch):
    path = tmp_path / "big.yaml"
    path.write_text("concept: dgg\n" + "#" * 2000 + "\n")
    monkeypatch.setenv("IGEN_LIMIT_YAML_BYTES", "1000")
    with pytest.raises(DeviceFileError, match="larger than 1000 bytes.*IGEN_LIMIT_YAML_BYTES"):
        loader.load(path)
    monkeypatch.setenv("IGEN_LIMIT_YAML_BYTES", "1e6")
    with pytest.raises(DeviceFileError, match="missing required key 'params'|params"):
        from igen_cli.device import load_device
        load_device(str(path))


def test_limit_env_var_must_be_a_positive_number(monkeypatch):
    monkeypatch.setenv("IGEN_LIMIT_SAMPLES", "lots")
    with pytest.raises(limits.LimitError, match="IGEN_LIMIT_SAMPLES='lots'"):
        limits.limit("samples")


# --- output sizes, --out ---------------------------------------------------------------------------

def test_simulate_output_size_refused_up_front(tmp_path, monkeypatch):
    import igen_cli.commands.simulate as cmd
    monkeypatch.setattr(cmd, "simulate", lambda *a, **k: pytest.fail("computed before refusing"))
    out = invoke("simulate", "--rate", "1e6", "--duration", "20", "--out", tmp_path)
    assert out.exit_code == 1
    line = one_line_error(out, "")
    assert "20,000,001" in line and "limit of 1,000,000" in line and "IGEN_LIMIT_SAMPLES" in line and "--rate" in line


def test_sample_limit_overridable(tmp_path, monkeypatch):
    monkeypatch.setenv("IGEN_LIMIT_SAMPLES", "100")
    out = invoke("simulate", "--duration", "0.2", "--out", tmp_path)      # 201 samples
    assert out.exit_code == 1 and "limit of 100" in out.output
    monkeypatch.setenv("IGEN_LIMIT_SAMPLES", "1000")
    out = invoke("simulate", "--duration", "0.2", "--out", tmp_path, "--json")
    assert out.exit_code == 0, out.output


def test_sweep_grid_and_run_log_limits(tmp_path, monkeypatch):
    monkeypatch.setenv("IGEN_LIMIT_GRID_POINTS", "40")
    out = invoke("sweep", "dgg", "flywheels", "--ratios", "0:10:0.5", "--out", tmp_path)
    assert out.exit_code == 1 and "grid" in out.output and "42" in out.output and "limit of 40" in out.output
    out = invoke("run", "--duration", "3000", "--out", tmp_path)
    assert out.exit_code == 1
    line = one_line_error(out, "")
    assert "bench log" in line and "--duration" in line and "IGEN_LIMIT_SAMPLES" in line


def test_motion_log_size_cap_before_reading(tmp_path, monkeypatch):
    csv = tmp_path / "m.csv"
    csv.write_text("t,wx,wy,wz\n" + "".join(f"{k * 0.01},0,0,0\n" for k in range(200)))
    monkeypatch.setenv("IGEN_LIMIT_MOTION_BYTES", "100")
    out = invoke("simulate", "--motion-csv", csv, "--out", tmp_path / "o")
    assert out.exit_code == 1
    assert "m.csv: the motion log is" in one_line_error(out, "") and "IGEN_LIMIT_MOTION_BYTES" in out.output


def test_empty_out_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for command in ("simulate", "run", "sweep"):
        args = [command] + (["dgg"] if command == "sweep" else []) + ["--out", ""]
        out = invoke(*args)
        assert out.exit_code == 2 and "empty path" in out.output, out.output
    assert list(tmp_path.iterdir()) == []


def test_unwritable_out_refused_before_work(tmp_path, monkeypatch):
    import igen_cli.commands.simulate as cmd
    monkeypatch.setattr(cmd, "simulate", lambda *a, **k: pytest.fail("computed before the --out check"))
    blocker = tmp_path / "file"
    blocker.write_text("")
    out = invoke("simulate", "--out", blocker / "sub")
    assert out.exit_code == 1 and "cannot write there" in one_line_error(out, "--out")


@pytest.mark.skipif(sys.platform == "win32" or __import__("os").geteuid() == 0,
                    reason="root writes into read-only directories")
def test_read_only_out_refused_before_work(tmp_path, monkeypatch):
    import igen_cli.commands.simulate as cmd
    monkeypatch.setattr(cmd, "simulate", lambda *a, **k: pytest.fail("computed before the --out check"))
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    out = invoke("simulate", "--out", ro / "x")
    assert out.exit_code == 1 and "Permission denied" in out.output


# --- rich markup -----------------------------------------------------------------------------------

def test_markup_in_file_names_and_messages_is_printed_literally(tmp_path):
    path = tmp_path / "neg[bold]mass.yaml"
    path.write_text("concept: dgg\nparams: {x: [1}\n")
    out = invoke("devices", "show", path)
    assert "neg[bold]mass.yaml:2:" in out.output
    out = invoke("devices", "--dir", tmp_path)
    assert "neg[bold]mass" in out.output
    csv = tmp_path / "m[ns].csv"
    csv.write_text("t [ns],wx,wy,wz\n0,0,0,0\n")
    out = invoke("simulate", "--motion-csv", csv, "--out", tmp_path / "o")
    assert "m[ns].csv" in out.output and "t [ns]" in out.output, out.output


def test_table_escapes_every_cell():
    from rich.console import Console
    from igen_cli.report.console import table
    c = Console(width=200, record=True)
    c.print(table("t [red]x[/red]", ["a[b]"], [("[bold]y[/bold]",)]))
    text = c.export_text()
    assert "t [red]x[/red]" in text and "[bold]y[/bold]" in text and "a[b]" in text


# --- igen run options ------------------------------------------------------------------------------

@pytest.mark.parametrize("option", ["--rate", "--method", "--rtol", "--atol"])
def test_run_does_not_offer_integrator_options(option, tmp_path):
    out = invoke("run", option, "1", "--out", tmp_path)
    assert out.exit_code == 2 and "No such option" in out.output


@pytest.mark.parametrize("experiment, args", [("fig7", ["--inertia", "1e-3"]), ("fig7", ["--inertia-ratio", "2"]),
                                              ("fig7", ["--wheel-rpm", "100"]), ("video", ["--wheel-rpm", "100"])])
def test_experiment_refuses_options_it_sets(tmp_path, experiment, args):
    out = invoke("run", "--experiment", experiment, *args, "--out", tmp_path)
    assert out.exit_code == 2 and f"--experiment {experiment} sets {args[0]}" in out.output


@pytest.mark.parametrize("doc", ["README.md", "docs/guide/run.md"])
def test_docs_say_what_the_fig7_example_shows(doc):
    import pathlib
    text = (pathlib.Path(__file__).parents[1] / doc).read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("igen run --experiment fig7 "))
    assert "exit 17" in line and "limit-hit" in line      # igen run --experiment fig7 --force: 2.5 I_t hits its range


# --- numbers in messages ---------------------------------------------------------------------------

def test_huge_axis_is_a_clean_range_error(tmp_path):
    code = ("import warnings, sys; warnings.simplefilter('error');"
            "from igen_cli.commands.main import cli; cli()")
    proc = subprocess.run([sys.executable, "-W", "error", "-c", code, "simulate", "--axis", "1e300,1e300,0",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "within +-1e+06" in proc.stderr and "Warning" not in proc.stderr and "Traceback" not in proc.stderr


def test_unit_axis_does_not_overflow():
    from igen_cli.sim.motion import unit
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        u = unit([1e300, 1e300, 0.0])
    assert u == pytest.approx([2 ** -0.5, 2 ** -0.5, 0.0])


def test_comparison_has_enough_digits():
    assert format_below(0.0099999999, 0.01) == "0.0099999999 < 0.01"
    assert format_below(0.005, 0.01) == "0.005 < 0.01"
    text = format_below(0.01 - 1e-15, 0.01)
    a, b = (float(x) for x in text.split(" < "))
    assert a < b


def test_singular_stop_message_is_a_trustworthy_comparison(tmp_path):
    out = invoke("simulate", "--out", tmp_path, "--wheel-rpm", "0", "--inertia", "0", "--initial-deg", "gimbal2=80")
    assert out.exit_code == 3
    summary = json.loads((tmp_path / "summary.json").read_text())
    text = " ".join(out.output.split())
    shown = text.split("sigma_min/sigma_max = ")[1].split(".")[0] + "." + \
        text.split("sigma_min/sigma_max = ")[1].split(".")[1].split(" ")[0]
    assert float(shown) < summary["scenario"]["singularity_threshold"], text


# --- scenario file ---------------------------------------------------------------------------------

def test_negative_sweep_ratios_in_a_scenario_file_are_located(tmp_path):
    sc = tmp_path / "s.yaml"
    sc.write_text("name: s\nsweep:\n  ratios: \"-1,0.5\"\n")
    out = invoke("sweep", "dgg", "--scenario", sc, "--out", tmp_path / "o")
    assert out.exit_code == 1
    assert "must be within 0..1000" in one_line_error(out, f"{sc}:3:3: sweep.ratios:")


# --- Ctrl-C during the shutdown --------------------------------------------------------------------

def test_second_ctrl_c_during_shutdown_secures_everything(tmp_path, monkeypatch):
    """First Ctrl-C at t = 0.7 s; a second one while the log is closed and a third while log.csv is
    written: the safe state is reached, log.csv and summary.json are written, exit 130."""
    import igen_cli.bench.session as session
    from igen_cli.bench.ctrlstep import CompiledStep
    from igen_cli.bench.log import BenchLog
    update, close, write_csv = CompiledStep.update, BenchLog.close, session.write_csv
    before = signal.getsignal(signal.SIGINT)    # default_int_handler, or SIG_IGN in a background job
    pressed = []

    def ctrl_c():
        pressed.append(1)
        signal.raise_signal(signal.SIGINT)

    def update_(self, t, *a):
        if t >= 0.7 and not pressed:
            ctrl_c()
        return update(self, t, *a)

    def close_(self):
        ctrl_c()
        return close(self)

    def write_csv_(*a, **k):
        ctrl_c()
        return write_csv(*a, **k)

    monkeypatch.setenv("IGEN_BENCH_LOOP", "python")       # the patched update is the Python loop's tick
    monkeypatch.setattr(CompiledStep, "update", update_)  # (the controller's, as one compiled call)
    monkeypatch.setattr(BenchLog, "close", close_)
    monkeypatch.setattr(session, "write_csv", write_csv_)
    out = invoke("run", "--duration", "0.5", "--out", tmp_path)
    assert len(pressed) == 3
    assert out.exit_code == 130, out.output
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "user-abort" and s["exit_code"] == 130 and s["safe_state_s"] is not None
    assert (tmp_path / "log.csv").read_text().count("\n") == s["samples"] + 1
    assert "Ctrl-C again" in (tmp_path / "run.log").read_text()
    assert signal.getsignal(signal.SIGINT) is before    # restored


def test_failing_deactivate_is_logged_and_the_others_still_run(caplog):
    from igen_cli.bench.loop import _deactivate_all
    calls = []

    class Ok:
        def deactivate(self):
            calls.append(type(self).__name__)

    class Broken:
        def deactivate(self):
            raise OSError("bus gone")

    class Imu(Ok):
        pass
    motors, imu = Broken(), Imu()
    with caplog.at_level(logging.WARNING, logger="igen.bench"):
        _deactivate_all(motors, [motors, imu])
    assert calls == ["Imu"]
    assert any("deactivate of Broken failed" in r.getMessage() and r.exc_info for r in caplog.records)


def test_bench_logs_to_run_log_and_warns_on_the_terminal(tmp_path, monkeypatch):
    from igen_cli.bench.simbench import SimImu

    def cleanup(self):
        raise RuntimeError("port vanished")
    monkeypatch.setattr(SimImu, "cleanup", cleanup)
    out = invoke("run", "--duration", "0.2", "--out", tmp_path, "--json")
    assert out.exit_code == 0, out.output
    log = (tmp_path / "run.log").read_text()
    assert "cleanup of SimImu failed" in log and "port vanished" in log
    assert "warning: cleanup of SimImu failed (RuntimeError: port vanished)" in out.stderr


def test_netft_xml_is_parsed_by_defusedxml():
    from igen_cli.bench.netft import parse_calibration
    bomb = ('<?xml version="1.0"?><!DOCTYPE l [<!ENTITY a "aaaaaaaaaa">'
            '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">]><netft><cfgcpf>&b;</cfgcpf></netft>')
    with pytest.raises(ValueError):
        parse_calibration(bomb)
    import defusedxml
    with pytest.raises(defusedxml.DefusedXmlException):
        parse_calibration(bomb)
