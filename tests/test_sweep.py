"""igen sweep: grid building, --param, per-point status, executors, margins, CLI (issue 4)."""

import csv
import json

import numpy as np
import pytest
from click.testing import CliRunner
from numpy.testing import assert_allclose

from igen_cli.commands.main import cli
from igen_cli.device import load_device
from igen_cli.errors import IgenError
from igen_cli.sim import sweep as sw
from igen_cli.sim.scenario import Scenario
from igen_cli.sim.simulate import simulate

SHORT = Scenario().with_(duration_s=0.3, rate_hz=200.0, rtol=1e-8, atol=1e-10)
SHORT_OPTS = ["--duration", "0.3", "--rate", "200", "--rtol", "1e-8", "--atol", "1e-10"]


@pytest.fixture(scope="module")
def dgg():
    return load_device("dgg")


@pytest.fixture(scope="module")
def flywheels():
    return load_device("flywheels")


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# --- parsing ----------------------------------------------------------------------------------------

def test_frange_includes_stop_without_drift():
    r = sw.frange(0, 10, 0.5)
    assert len(r) == 21 and r[0] == 0.0 and r[-1] == 10.0 and r[3] == 1.5
    assert sw.parse_values("1, 2,5") == (1.0, 2.0, 5.0)
    for bad in ("1:2", "a,b", "0:1:0", "2:1:0.5", "", "1,inf"):
        with pytest.raises(IgenError):
            sw.parse_values(bad)


def test_key_paths_and_params():
    assert sw.parse_key_path("params.flywheel.inertia_kg_m2[2]") == ("params", "flywheel", "inertia_kg_m2", 2)
    assert sw.parse_key_path("params.flywheels[1].mass_kg") == ("params", "flywheels", 1, "mass_kg")
    for bad in ("params..x", "params.x[", "[2]", "params.x.", "a b"):
        with pytest.raises(IgenError):
            sw.parse_key_path(bad)
    p = sw.parse_param("params.ring.mass_kg=0.08:0.12:0.02")
    assert p.target == "device" and p.values == (0.08, 0.1, 0.12)
    assert sw.parse_param("wheel_speed_rpm=0,500").target == "scenario"
    assert sw.parse_param("initial_deg.gimbal2=10").path == ("initial_deg", "gimbal2")
    for bad in ("nosuchkey=1", "inertia_ratio=1,2", "params.ring.mass_kg", "=1"):
        with pytest.raises(IgenError):
            sw.parse_param(bad)


def test_device_with_revalidates_and_locates(flywheels, dgg):
    same = sw.device_with(flywheels, {("params", "ring", "mass_kg"): 0.102})
    assert_allclose(same.tree.mass, flywheels.tree.mass)
    heavier = sw.device_with(flywheels, {("params", "ring", "mass_kg"): 0.2})
    assert heavier.tree.total_mass == pytest.approx(0.271 + 6 * 0.2)
    assert flywheels.doc.data["params"]["ring"]["mass_kg"] == 0.102        # original untouched
    changed = sw.device_with(dgg, {("params", "flywheel", "inertia_kg_m2", 2): 0.5e-3})
    assert changed.reference_inertia[2, 2] < dgg.reference_inertia[2, 2]
    with pytest.raises(IgenError, match=r"flywheels.yaml:\d+:\d+: params.ring.mass_kg"):
        sw.device_with(flywheels, {("params", "ring", "mass_kg"): -1.0})
    with pytest.raises(IgenError, match="no such key.*mass_kg"):
        sw.device_with(flywheels, {("params", "ring", "mass"): 1.0})
    with pytest.raises(IgenError, match="not a number"):
        sw.device_with(dgg, {("params", "flywheel", "inertia_kg_m2"): 1.0})


# --- numerics -------------------------------------------------------------------------------------

def test_points_equal_simulate_point_by_point(dgg, flywheels):
    res = sw.sweep([dgg, flywheels], SHORT, (0.0, 1.5, 4.0), basis=5.11e-3, jobs=1)
    assert res.success and len(res.points) == 6
    for p, r in zip(res.points, res.results):
        ref = simulate(p.device, SHORT.with_(inertia_kg_m2=p.ratio * 5.11e-3)).peaks()["motors"]
        assert r.motors.keys() == ref.keys()
        for m in ref:
            for k in sw.MOTOR_METRICS:
                # each point alone through the compiled integrator: simulate's run, exactly
                assert r.motors[m][k] == ref[m][k], (p.device_name, p.ratio, m, k)
    # requirements grow with the inertia change; the flywheel concept's own inertia is the basis
    x, y, _ = res.series(1, "wheel_x", "max_torque_Nm")
    assert y[2] > y[1]


def test_checked_and_unchecked_points_give_the_plain_rows(dgg, flywheels, monkeypatch):
    """The sweep's path (batches of BATCH_POINTS, the proofs on the first point of each, none on the
    others) writes the CSV rows of the plain path: every point a full simulate run with every
    proof (reference at every sample), one point per task."""
    params = (sw.parse_param("wheel_speed_rpm=400,700"),)
    fast = sw.sweep([dgg, flywheels], SHORT, (0.0, 1.0, 2.5), basis=5.11e-3, params=params, jobs=1)
    assert fast.stats["checked_points"] == 4            # one batch per device and wheel speed
    assert 0 < fast.stats["max_residuals"]["rendering"] < 1e-9
    plain = sw.prepare_sweep([dgg, flywheels], SHORT, (0.0, 1.0, 2.5), basis=5.11e-3, params=params)
    plain.results = [sw.run_point(p.device, p.scenario, reference_samples=None) for p in plain.points]
    assert all(r.residuals["rendering"] < 1e-9 for r in plain.results)
    assert fast.rows() == plain.rows()
    monkeypatch.setattr(sw, "BATCH_POINTS", 1)          # one point a task: every point checked
    single = sw.sweep([dgg, flywheels], SHORT, (0.0, 1.0, 2.5), basis=5.11e-3, params=params, jobs=2)
    assert single.stats["checked_points"] == 12 and single.rows() == fast.rows()


def test_failed_point_never_stops_the_sweep(dgg):
    params = (sw.parse_param("initial_deg.gimbal2=0,90"),)
    res = sw.sweep([dgg], SHORT, (1.0, 2.0), basis=5.11e-3, params=params, jobs=1)
    status = [r.status for r in res.results]
    assert status == ["ok", "ok", "singular", "singular"]
    assert not res.success and "2 of 4" in res.message
    assert "singular" in res.results[2].message and res.results[2].failure["t_s"] == 0.0
    assert res.summary()["status_counts"] == {"ok": 2, "singular": 2}


def test_invalid_param_value_is_a_point_status(flywheels):
    params = (sw.parse_param("params.ring.mass_kg=-1,0.102"),)
    res = sw.sweep([flywheels], SHORT, (1.0,), params=params, jobs=1)
    assert [r.status for r in res.results] == ["invalid", "ok"]
    assert "params.ring.mass_kg" in res.results[0].message


def test_process_pool_identical_to_serial(dgg, flywheels):
    a = sw.sweep([dgg, flywheels], SHORT, (0.5, 3.0), basis=5.11e-3, jobs=1)
    b = sw.sweep([dgg, flywheels], SHORT, (0.5, 3.0), basis=5.11e-3, jobs=2)
    assert a.rows() == b.rows()


def test_dask_identical_to_local(dgg, flywheels):
    distributed = pytest.importorskip("distributed")
    local = sw.sweep([dgg, flywheels], SHORT, (0.5, 3.0), basis=5.11e-3, jobs=1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        remote = sw.sweep([dgg, flywheels], SHORT, (0.5, 3.0), basis=5.11e-3, executor="dask",
                          scheduler=cluster.scheduler_address)
    assert remote.rows() == local.rows()
    assert remote.stats["executor"] == "dask"
    with pytest.raises(IgenError, match="--scheduler"):
        sw.sweep([dgg], SHORT, (1.0,), executor="dask")


MOTORS = """
motors:
  gimbal1: {motor: maxon-remax24-11w-24v, gearhead: maxon-gp22c-29, current_limit_A: 1.0, range_deg: 90}
  gimbal2: {motor: maxon-remax24-11w-24v, gearhead: maxon-gp22c-29, current_limit_A: 1.0, range_deg: 60}
  flywheel: {motor: maxon-ec45flat-70w-24v, current_limit_A: 6.0}
"""


@pytest.fixture(scope="module")
def dgg_with_motors(tmp_path_factory, dgg):
    path = tmp_path_factory.mktemp("dev") / "dgg-motors.yaml"
    path.write_text(open(dgg.path).read().split("\nmotors:")[0] + MOTORS)   # with gimbal ranges
    return load_device(str(path))


def test_margins_and_renderable_range(dgg_with_motors):
    dev = dgg_with_motors
    res = sw.sweep([dev], SHORT, (1.0, 4.0, 40.0), basis=5.11e-3, jobs=1)
    r = res.results[0]
    act = dev.actuators["flywheel"]
    fw = r.motors["flywheel"]
    assert fw["speed_margin"] == pytest.approx(act.max_speed_rad_s / (fw["max_speed_rpm"] * np.pi / 30))
    assert fw["required_torque_Nm"] >= fw["max_torque_Nm"] * (1 - 1e-12)    # rotor inertia adds torque
    assert fw["range_margin"] is None and r.motors["gimbal1"]["range_margin"] > 1
    assert r.within_limits is True
    assert res.results[2].within_limits is False                          # 40 I_t is beyond these motors
    (entry,) = res.renderable()
    assert entry["min_ratio"] == 1.0 and entry["max_ratio"] in (1.0, 4.0)
    assert entry["limiting"]["margin"] < 1
    cols = res.columns()
    assert "speed_margin_3" in cols and "range_margin_1" in cols


# --- CLI ------------------------------------------------------------------------------------------

def test_cli_param_sweep_in_csv_and_plot(tmp_path):
    out = tmp_path / "o"
    result = CliRunner().invoke(cli, ["sweep", "flywheels", "--ratios", "1,3", "--param",
                                      "params.ring.mass_kg=0.08,0.12", "--param", "wheel_speed_rpm=0,500",
                                      "--out", str(out), "--plot", "-j", "1", *SHORT_OPTS])
    assert result.exit_code == 0, result.output
    rows = _csv(out / "sweep.csv")
    assert len(rows) == 8
    assert list(rows[0])[:5] == ["device", "ratio", "inertia", "params.ring.mass_kg", "wheel_speed_rpm"]
    assert {r["params.ring.mass_kg"] for r in rows} == {"0.08", "0.12"}
    assert {r["status"] for r in rows} == {"ok"}
    # the parameter changes the answer: heavier rings, other peaks
    light = [r for r in rows if r["params.ring.mass_kg"] == "0.08" and r["ratio"] == "3.0"]
    heavy = [r for r in rows if r["params.ring.mass_kg"] == "0.12" and r["ratio"] == "3.0"]
    assert light[0]["max_torque_1"] != heavy[0]["max_torque_1"]
    assert (out / "sweep.png").stat().st_size > 10000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["params"][0]["key"] == "params.ring.mass_kg" and summary["points"] == 8
    assert "Overall peaks" in result.output


def test_cli_json_and_failed_points_exit_code(tmp_path):
    result = CliRunner().invoke(cli, ["sweep", "dgg", "--ratios", "1", "--param", "initial_deg.gimbal2=0,90",
                                      "--json", "--out", str(tmp_path), "-j", "1", *SHORT_OPTS])
    assert result.exit_code == 3
    data = json.loads(result.stdout)
    assert data["status_counts"] == {"ok": 1, "singular": 1}
    assert data["failures"][0]["params"] == {"initial_deg.gimbal2": 90.0}


@pytest.mark.parametrize("args, message", [
    (["dgg", "--param", "params.nope=1"], "no such key"),
    (["dgg", "--param", "bogus=1"], "unknown parameter"),
    (["dgg", "--ratios", "0:1"], "START:STOP:STEP"),
    (["dgg", "--ratios", "-1:1:1"], "inertia ratios must be within 0..1000"),
    (["dgg", "--inertia-ratio", "2"], "--ratios"),
    (["dgg", "--executor", "dask"], "--scheduler"),
    (["dgg", "--basis", "-1"], "basis"),
    (["nosuchdevice"], "no such device"),
])
def test_cli_bad_input_is_a_message(tmp_path, args, message):
    result = CliRunner().invoke(cli, ["sweep", *args, "--out", str(tmp_path), "-j", "1", *SHORT_OPTS])
    assert result.exit_code != 0
    assert message in result.output
    assert "Traceback" not in result.output


def test_a_design_sweep_integrates_at_its_own_tolerance_unless_asked(tmp_path):
    """SWEEP_RTOL by default; --rtol, or the scenario file's integrator.rtol, wins (summary.json says which)."""
    from igen_cli.sim.sweep import SWEEP_RTOL

    def rtol_of(*args):
        out = tmp_path / str(len(list(tmp_path.iterdir())))
        res = CliRunner().invoke(cli, ["sweep", "dgg", "--ratios", "1", "--duration", "0.2", "--out", str(out),
                                       *map(str, args)])
        assert res.exit_code == 0, res.output
        return json.loads((out / "summary.json").read_text())["scenario"]["integrator"]["rtol"]

    assert rtol_of() == SWEEP_RTOL
    assert rtol_of("--rtol", "1e-10") == 1e-10
    (tmp_path / "s.yaml").write_text("name: tight\nintegrator:\n  rtol: 1.0e-11\n")
    assert rtol_of("--scenario", tmp_path / "s.yaml") == 1e-11
    assert rtol_of("--rtol", "1e-6") == 1e-6
