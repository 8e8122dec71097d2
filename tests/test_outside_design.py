"""What ``igen simulate --washout auto`` does outside the washout design, done once (issue 10): the
reference's Jacobians shared by its three uses, a device file scanned and parsed once, no compiled
kernel loaded for a number the numpy reference gives (the same results, bit for bit)."""

from importlib import resources

import numpy as np
import pytest
import yaml

from _motions import vigorous_hand
from igen_cli.config import loader
from igen_cli.device import load_device
from igen_cli.errors import DeviceFileError
from igen_cli.model import dynamics, rendering
from igen_cli.sim.motion import AxisSine, SampledMotion
from igen_cli.sim.scenario import Scenario
from igen_cli.sim.simulate import simulate, simulate_trial


@pytest.mark.parametrize("name", ["dgg", "prototype", "flywheels"])
def test_the_reference_with_its_jacobians_passed_in_gives_the_same_arrays(name):
    """``jac=dynamics.jacobians(tree, kin)`` (what ``simulate``'s evaluation computes once for the
    reference's mass matrix, bias and Newton-Euler) changes no bit of what they return."""
    tree = load_device(name).tree
    rng = np.random.default_rng(3)
    q, dq, ddq = (rng.normal(size=(50, tree.n_motors)) for _ in range(3))
    w, dw = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    kin = dynamics.kinematics(tree, q)
    jac = dynamics.jacobians(tree, kin)
    assert np.array_equal(dynamics.mass_matrix(tree, q, kin, jac), dynamics.mass_matrix(tree, q))
    assert np.array_equal(dynamics.bias(tree, q, w, dq, kin, jac), dynamics.bias(tree, q, w, dq))
    assert np.array_equal(dynamics.inverse_dynamics(tree, q, w, dq, dw, ddq, kin, jac),
                          dynamics.inverse_dynamics(tree, q, w, dq, dw, ddq))


def _shipped_yaml():
    files = []
    for package in ("igen_devices", "igen_scenarios", "igen_cli.data"):
        try:
            root = resources.files(package)
        except ModuleNotFoundError:
            continue
        files += [p for p in root.rglob("*.yaml")] if hasattr(root, "rglob") else \
            [p for p in root.iterdir() if p.name.endswith(".yaml")]
    return files


def _graph(node):
    if node is None:
        return None
    if isinstance(node, yaml.MappingNode):
        value = [(_graph(k), _graph(v)) for k, v in node.value]
    elif isinstance(node, yaml.SequenceNode):
        value = [_graph(x) for x in node.value]
    else:
        value = node.value
    return (type(node).__name__, node.tag, value, node.start_mark.line, node.start_mark.column,
            getattr(node, "style", None))


def test_a_yaml_file_is_composed_from_the_events_its_prescan_walked():
    """The node graph built from the events ``_prescan`` kept (``_Replay``) is ``yaml.compose``'s:
    tags, values, styles and positions, for every YAML file igen ships."""
    files = _shipped_yaml()
    assert len(files) >= 3
    for path in files:
        text = path.read_text()
        assert _graph(loader._compose(loader._prescan(text, str(path)))) == \
            _graph(yaml.compose(text, Loader=yaml.SafeLoader)), path


@pytest.mark.parametrize("text, where", [("a: *nowhere\n", (1, 4)), ("a: [1, 2\nb: 3\n", None),
                                         ("a: 1\n  b: 2\n", (2, 4))])
def test_a_broken_yaml_file_is_still_refused_where_it_breaks(text, where):
    """The composer's own errors (an undefined alias) and the parser's (an open flow sequence, a bad
    indentation) come out as before: a ``DeviceFileError`` at the line and column PyYAML names."""
    with pytest.raises(DeviceFileError) as err:
        loader.parse(text, "broken.yaml")
    try:
        yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        expected = (exc.problem_mark.line + 1, exc.problem_mark.column + 1)
    assert (err.value.line, err.value.column) == expected
    if where is not None:
        assert expected == where


def _scenario(seconds=4.0, **kw):
    t, w = vigorous_hand(seconds, seed=5, rms_rad_s=0.3)
    m = SampledMotion(t, w)
    return Scenario().with_(motion=m, duration_s=m.duration, inertia_ratio=1.5, rtol=1e-3, atol=1e-5,
                            rate_hz=200.0, **kw)


@pytest.mark.parametrize("name", ["dgg", "prototype", "flywheels"])
def test_a_no_washout_trial_integrates_as_simulate_without_loading_the_renderers_kernels(name):
    """The design's no-washout trial (the exact law): the states ``simulate`` gives, with the
    renderer's own kernels never warmed for it (only the integrator reads its packed tree)."""
    dev = load_device(name)
    sc = _scenario()
    trial = simulate_trial(dev, sc)
    ref = simulate(dev, sc, reference_samples=0)
    assert not trial._law.warmed
    assert trial.status == ref.status and np.array_equal(trial.t, ref.t)
    np.testing.assert_array_equal(trial.q, ref.q)
    np.testing.assert_array_equal(trial.dq, ref.dq)


def test_a_trial_started_at_gimbal_lock_stops_there_as_simulate_does():
    """M12's conditioning at t = 0 by the numpy reference (a trial whose kernels are not loaded):
    the DGG started at gimbal lock is ``singular`` at once in the trial as in ``simulate`` (the
    conditioning it reports equal to rounding)."""
    dev = load_device("dgg")
    sc = _scenario(seconds=2.0, initial_angles_rad={"gimbal2": np.pi / 2})
    q0 = sc.initial_state(dev.tree)[0]
    assert rendering.singularity_measure(dev.tree, q0) < sc.singularity_threshold
    trial, ref = simulate_trial(dev, sc), simulate(dev, sc, reference_samples=0)
    assert trial.status == ref.status == "singular"
    assert trial.t.size == ref.t.size == 1 and "initial configuration is singular" in trial.message
    # the conditioning said is the reference's (0 here) rather than the kernel's (1.5e-17): rounding
    assert trial.failure["q_deg"] == ref.failure["q_deg"]
    assert trial.failure["measure"] < 1e-12 and ref.failure["measure"] < 1e-12


@pytest.mark.parametrize("motion", [AxisSine(), SampledMotion(*vigorous_hand(5.0, seed=9))])
def test_the_matched_start_reads_the_motion_at_t0_as_the_scalar_call_does(motion):
    """``matched_start`` evaluates ``Omega(0)`` at an array of one time (numpy's evaluation, no
    compiled kernel loaded for one sample): the scalar call's value, bit for bit."""
    a = np.asarray(motion(0.0)[0], float)
    b = np.asarray(motion(np.zeros(1))[0], float)[0]
    assert np.array_equal(a, b)
