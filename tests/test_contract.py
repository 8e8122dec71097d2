"""Contract test over every registered concept plugin, and the plugin mechanism's isolation."""

import subprocess
import sys

import numpy as np
import pytest

from igen_cli.concepts import Concept
from igen_cli.config.schema import Mapping, Number
from igen_cli.device import builtin_devices, load_device
from igen_cli.model import dynamics, rendering
from igen_cli.model.backend import BACKENDS, get_backend
from igen_cli.model.tree import Body, RigidBodyTree
from igen_cli.registry import Registry, default_registry
from igen_cli.sim.scenario import Scenario
from igen_cli.sim.simulate import simulate

REGISTRY = default_registry()


def _device_for(name):
    for path in builtin_devices().values():
        d = load_device(str(path))
        if d.concept == name:
            return d
    return None


@pytest.mark.parametrize("name", sorted(REGISTRY.concepts))
def test_concept_contract(name):
    concept = REGISTRY.concepts[name]
    assert concept.name == name and concept.description
    assert isinstance(concept.schema, Mapping)
    device = _device_for(name)
    if device is None:
        assert concept.example is not None, f"concept {name} has neither a device file nor an example"
        tree = concept.build(concept.schema.validate(concept.example, ("params",)))
    else:
        tree = device.tree
    assert isinstance(tree, RigidBodyTree) and tree.bodies[0].parent is None
    q = np.zeros(tree.n_motors)
    M = dynamics.mass_matrix(tree, q)
    np.testing.assert_allclose(M, M.T, atol=1e-18)
    assert np.linalg.eigvalsh(M)[0] > 0, "M must be positive definite at home"
    assert rendering.singularity_measure(tree, q) > rendering.DEFAULT_SINGULARITY_THRESHOLD
    # the compiled backend is the same model of this concept's tree (any concept, not only the
    # built-in ones the physics tests know)
    rng = np.random.default_rng(7)
    n = tree.n_motors
    qs, qd, qdd = rng.uniform(-1.0, 1.0, (3, 5, n))
    w, dw = rng.normal(size=(2, 5, 3))
    ref, fast = get_backend("numpy"), get_backend("compiled")
    M_ref = ref.mass_matrix(tree, qs)
    np.testing.assert_allclose(fast.mass_matrix(tree, qs), M_ref, rtol=0, atol=1e-12 * np.abs(M_ref).max())
    tau_ref = ref.inverse_dynamics(tree, qs, w, qd, dw, qdd)
    np.testing.assert_allclose(fast.inverse_dynamics(tree, qs, w, qd, dw, qdd), tau_ref, rtol=0,
                               atol=1e-12 * np.abs(tau_ref).max())
    if device is not None:
        r = simulate(device, Scenario().with_(duration_s=0.2))
        assert r.success and r.residuals["rendering"] < 1e-9


class _Pendulum(Concept):
    name = "pendulum"
    description = "a frame with one wheel (test concept)"
    schema = Mapping({"mass_kg": Number(positive=True)})
    example = {"mass_kg": 1.0}

    def build(self, params):
        return RigidBodyTree([Body("frame", params["mass_kg"], inertia=np.eye(3) * 1e-3),
                              Body("w", 0.1, inertia=np.eye(3) * 1e-4, parent="frame", axis=(0, 0, 1), motor="m")],
                             ("m",))


class _Broken(Concept):
    name = "broken"
    description = "raises"


def _raise():
    raise ImportError("no module named fancy_dependency")


def test_registry_reports_broken_plugins_and_keeps_others():
    from igen_cli.registry import _entry
    reg = Registry([_entry("pendulum", "test", lambda: _Pendulum), _entry("broken", "test", _raise),
                    _entry("notaconcept", "test", lambda: object), _entry("wrongname", "test", lambda: _Pendulum)])
    assert set(reg.concepts) == {"pendulum"}
    errors = {e.name: e.error for e in reg.errors}
    assert "fancy_dependency" in errors["broken"]
    assert "is not an igen_cli.concepts.Concept" in errors["notaconcept"]
    assert "names a concept called 'pendulum'" in errors["wrongname"]
    with pytest.raises(Exception, match="failed to load: ImportError"):
        reg.get("broken")


def test_third_party_concept_through_device_file(tmp_path):
    reg = Registry.from_classes(_Pendulum)
    path = tmp_path / "p.yaml"
    path.write_text("concept: pendulum\nparams:\n  mass_kg: 2.0\n")
    dev = load_device(str(path), registry=reg)
    assert dev.tree.total_mass == pytest.approx(2.1)


def test_model_ring_imports_numpy_only():
    """The model ring, compiled backend and facade included, imports numpy, scipy.linalg and numba
    at most (DESIGN.md)."""
    code = ("import sys, numba, numpy, scipy.linalg; before = set(sys.modules); "   # numba itself imports yaml
            "import igen_cli.model, igen_cli.model.dynamics, igen_cli.model.rendering, "
            "igen_cli.model.backend, igen_cli.model.fast, igen_cli.model.compiled; "
            "new = set(sys.modules) - before; "
            "bad = sorted(m for m in new if m.split('.')[0] in ('click', 'rich', 'yaml', 'serial', 'can', "
            "'matplotlib') or m.startswith(('scipy.integrate', 'igen_cli.sim', 'igen_cli.bench', "
            "'igen_cli.config', 'igen_cli.report', 'igen_cli.commands'))); print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_general_tree_concept_reproduces_the_dgg_plugin():
    """The same device through two concepts (dedicated plugin, written-out tree) is the same model."""
    a, b = load_device("dgg"), load_device("dgg-tree")
    rng = np.random.default_rng(3)
    q, qd, qdd = rng.normal(size=(3, 4, 3))
    w, dw = rng.normal(size=(2, 4, 3))
    np.testing.assert_allclose(dynamics.mass_matrix(a.tree, q), dynamics.mass_matrix(b.tree, q), rtol=0, atol=1e-18)
    np.testing.assert_allclose(dynamics.inverse_dynamics(a.tree, q, w, qd, dw, qdd),
                               dynamics.inverse_dynamics(b.tree, q, w, qd, dw, qdd), rtol=0, atol=1e-16)
    assert a.tree.wheels == b.tree.wheels


def test_model_facade_names_its_backends():
    assert BACKENDS == ("numpy", "compiled")
    for name in BACKENDS:
        assert get_backend(name).name == name
    assert get_backend() is get_backend("compiled")
    from igen_cli.errors import IgenError
    with pytest.raises(IgenError, match="unknown model backend 'numba'"):
        get_backend("numba")


def test_fast_module_keeps_the_public_names():
    """Other rings import these from igen_cli.model.fast; the code lives in model.compiled."""
    from igen_cli.model import compiled, fast
    for name in ("FastRenderer", "FastDynamics", "ForwardKernel", "forward_rows"):
        assert getattr(fast, name) is getattr(compiled, name)
    for cls, methods in ((fast.FastRenderer, ("render_one", "render_batch", "inverse_dynamics_one",
                                              "inverse_dynamics_batch", "warmup")),
                         (fast.FastDynamics, ("forward_one", "forward_batch", "mass_matrix_batch",
                                              "bias_batch", "scratch", "kernel", "warmup"))):
        for m in methods:
            assert hasattr(cls, m), f"{cls.__name__}.{m}"
