"""The kernels generated per tree structure (``compiled.specialise``, issue 14 part 3) against the
generic kernel they are traced from, and the generator's guards.

``FastRenderer.render_one`` and ``render_batch`` run, for every tree the generator handles, a kernel
generated from the generic law's own source (``kernels._law_loop`` and the per-state kernels it
calls, run on symbolic values with the tree's structure concrete). The physics oracles face it
through the ``compiled`` backend (``law_backend`` in ``test_physics_*``), the numpy reference through
``test_fast_kernel.py``; here: the generated loop equals the generic one to rounding on every tree
and steering, block boundaries included, on states where the measure and the solve are far from
trivial; the renderer really uses it; no device text reaches the source; trees it does not handle
keep the generic kernel. No time is asserted.
"""

import ast
import hashlib
import os
import re

import numpy as np
import pytest

from _kernel_inputs import IA, JIT, STEERING, states
from _trees import ALL_TREES, LOPSIDED, LOPSIDED_MOTORS, RENDERERS
from igen_cli.device import load_device
from igen_cli.model import dynamics, rendering
from igen_cli.model.compiled import kernels, specialise
from igen_cli.model.fast import FastRenderer
from igen_cli.model.tree import Body, RigidBodyTree

# One pytest-xdist worker runs this whole file (``--dist loadgroup``, pyproject.toml): the kernels
# generated for each tree and steering are compiled once, not by both workers at once when two tests
# of one tree go to different workers.
pytestmark = pytest.mark.xdist_group("specialise")

def _torque_scale(tree, Q, W, QD, DW, QDD):
    """Per state, the size of the terms a motor torque (eq. 6) is the difference of: ``M21 Omega_dot``,
    ``M22 q_ddot``, ``b_m`` (the numpy reference's), as ``test_fast_kernel``."""
    M = dynamics.mass_matrix(tree, Q)
    b = dynamics.bias(tree, Q, W, QD)
    terms = [np.einsum("bij,bj->bi", M[:, 3:, :3], DW), np.einsum("bij,bj->bi", M[:, 3:, 3:], QDD), b[:, 3:]]
    return np.max(np.abs(np.concatenate(terms, axis=1)), axis=1)


def _rows(kernel, fr, Q, W, QD, DW):
    B, n = Q.shape
    out = (np.full((B, n), 7.0), np.full((B, n), 7.0), np.full((B, 3), 7.0), np.full(B, 7.0), np.full((B, 6), 7.0))
    kernel(fr._ti, fr._tf, Q, W, QD, DW, np.zeros_like(fr._buf), *out, np.zeros(n))
    return out


def _close(got, ref, what, scale=None, rtol=1e-12):
    """To ``rtol``, per state, against ``scale`` (default: the state's values)."""
    if scale is None:
        scale = np.max(np.abs(ref).reshape(ref.shape[0], -1), axis=1, initial=1e-300)
    err = np.max(np.abs(got - ref).reshape(ref.shape[0], -1), axis=1, initial=0.0)
    assert np.all(err <= rtol * scale), f"{what}: {np.max(err / scale):.3g} relative"


@pytest.mark.parametrize("steer", sorted(STEERING))
@pytest.mark.parametrize("name", RENDERERS)
def test_the_generated_loop_equals_the_generic_loop(name, steer):
    """Every tree (the built-in devices, the concepts from literal parameters, the geared chain)
    with each steering (the exact eq. 8, the singularity-robust inverse, the null-space motion of a
    redundant device): all outputs of the row kernel, Gram rows and measures included. B is two
    blocks of the generated loop and a part (its measure runs a block at a time)."""
    tree = ALL_TREES[name]()
    fr = FastRenderer(tree, IA, threshold=None, **STEERING[steer])
    n = tree.n_motors
    spec = specialise.specialised(fr._ti, fr._tf, n)
    assert spec is not None, "the generator handles every built-in tree"
    blk = fr._buf.shape[0] // 6
    Q, W, QD, DW = states(n, 2 * blk + 3)[:4]
    Q[::7, 1] = 1.45                          # near the DGG's gimbal lock: the robust inverse acts
    got = _rows(spec.packed_rows, fr, Q.copy(), W.copy(), QD.copy(), DW.copy())
    ref = _rows(kernels._packed_rows, fr, Q.copy(), W.copy(), QD.copy(), DW.copy())
    torque = _torque_scale(tree, Q, W, QD, DW, ref[0])
    # the null-space motion's gradient is a forward difference of the measure (step 1e-6): the two
    # kernels' last-bit differences of the measure come out 1e6 larger in it
    rtol = 1e-9 if steer == "null-space" and n > 3 else 1e-12
    for what, a, b in zip(("q_ddot", "tau_m", "tau_des", "measure", "gram"), got, ref):
        assert np.all(np.isfinite(b)), what
        _close(a, b, f"{name} {steer} {what}", torque if what == "tau_m" else None,
               rtol if what in ("q_ddot", "tau_m") else 1e-12)
    assert np.all((got[3] > 0) & (got[3] <= 1))


@pytest.mark.parametrize("name", RENDERERS)
def test_the_renderer_runs_the_generated_kernel(name):
    """``render_one`` and ``render_batch`` go through the tree's generated kernel and agree with
    each other to rounding (one row function in two compiled entries: a clean install's compile
    gave 1 ulp apart on two trees), and with the generic renderer and the numpy reference."""
    tree = ALL_TREES[name]()
    n = tree.n_motors
    fr = FastRenderer(tree, IA, threshold=None)
    generic = FastRenderer(tree, IA, threshold=None, specialise=False)
    Q, W, QD, DW = states(n, 9, seed=8)[:4]
    got = fr.render_batch(Q, W, QD, DW)
    assert fr.specialised is not None and generic.specialised is None
    if JIT:
        assert fr._rows[0] is fr.specialised.rows
    for k in range(len(Q)):
        one = fr.render_one(Q[k], W[k], QD[k], DW[k])
        for a, b in zip(one, got):      # two entry points of one row function: fastmath may contract each its own way
            np.testing.assert_allclose(a, b[k], rtol=1e-13, atol=1e-13 * float(np.abs(b).max(initial=1.0)))
    if JIT:
        assert fr._one[0] is fr.specialised.one
    ref = rendering.render(tree, Q, W, QD, DW, IA, threshold=None)
    gen = generic.render_batch(Q, W, QD, DW)
    if JIT:
        assert generic._rows[0] is kernels._render_rows_out
    torque = _torque_scale(tree, Q, W, QD, DW, ref.q_ddot)
    for a, b, c in zip(got, gen, (ref.q_ddot, ref.tau_m, ref.tau_des, ref.measure)):
        scale = torque if c is ref.tau_m else None
        a, b, c = (np.reshape(x, (len(Q), -1)) for x in (a, b, c))
        _close(a, b, f"{name} generated vs generic", scale)
        _close(a, c, f"{name} generated vs numpy", scale)


def test_one_kernel_per_structure_not_per_number():
    """The masses, inertias and axes are data: another DGG of other numbers (a sweep point) reuses
    the kernel; a zero where there was a number (a massless body) is another structure, and so is
    a sign the generic code branches on (the steering switched on)."""
    dgg = load_device("dgg").tree
    a = FastRenderer(dgg, IA)
    b = FastRenderer(dgg, 2.0 * IA)
    heavier = RigidBodyTree([Body(**dict(vars(x), mass=x.mass * 1.3 if x.mass else 0.0)) for x in dgg.bodies],
                            dgg.motors, wheels=dgg.wheels)
    c = FastRenderer(heavier, IA)
    sa, sb, sc = (specialise.specialised(f._ti, f._tf, f.n) for f in (a, b, c))
    assert sa is sb is sc
    massless = [Body(**dict(vars(x), mass=0.0)) if i == len(dgg.bodies) - 1 else x
                for i, x in enumerate(dgg.bodies)]
    d = FastRenderer(RigidBodyTree(massless, dgg.motors, wheels=dgg.wheels), IA)
    e = FastRenderer(dgg, IA, sr_threshold=0.05, sr_damping=0.1)
    sd, se = (specialise.specialised(f._ti, f._tf, f.n) for f in (d, e))
    assert sd is not None and se is not None and sd is not sa and se is not sa
    assert specialise.structure_key(a._ti, a._tf) == specialise.structure_key(c._ti, c._tf)


def test_no_device_text_reaches_the_source():
    """Device files are user input: names are never pasted. A tree whose every name is Python code
    generates a source in which none appears, and whose function bodies use only the generator's
    own identifiers (temporaries, indexed reads of the arguments, the kernels' helpers)."""
    evil = ["__import__('os').system('echo hacked')", "x\nimport os", "tf[0]; raise SystemExit", "'''; import sys",
            "GRAM[k, 0] = 1 + EVIL", "EVIL_q0 = Q"]
    names = dict(zip(("frame", "arm", "rotor", "side"), evil))
    motors = dict(zip(LOPSIDED_MOTORS, evil[4:]))
    bodies = [Body(**{**b, "name": names[b["name"]],
                      **({"parent": names[b["parent"]], "motor": motors[b["motor"]]} if "parent" in b else {})})
              for b in LOPSIDED]
    tree = RigidBodyTree(bodies, tuple(motors[m] for m in LOPSIDED_MOTORS))
    fr = FastRenderer(tree, IA)
    text = specialise.source(fr._ti, fr._tf, tree.n_motors)
    for name in evil:
        assert name not in text
    module = ast.parse(text)
    fn = next(node for node in module.body if isinstance(node, ast.FunctionDef) and node.name == "_packed_rows")
    allowed = {"ti", "tf", "Q", "OMEGA", "QDOT", "DOMEGA", "buf", "Q_DDOT", "TAU_M", "TAU_DES", "MEASURE", "GRAM",
               "GRAD", "B", "blk", "k", "k0", "k1", "i", "range", "min", "np", "_ldl3_solve", "_measure",
               "_sr_lambda2", "_measures_of_columns"}
    for node in ast.walk(fn):
        if isinstance(node, ast.Name):
            assert node.id in allowed or re.fullmatch(r"(t|f|q|qd|w|dw)\d+", node.id), node.id
        if isinstance(node, ast.Constant):
            assert isinstance(node.value, (int, float)), node.value
        if isinstance(node, ast.Attribute):
            assert node.attr in {"shape", "nan", "sin", "cos", "sqrt"}, node.attr


def test_the_source_file_is_named_by_its_content_and_is_the_compiled_text():
    fr = FastRenderer(load_device("prototype").tree, IA)
    spec = specialise.specialised(fr._ti, fr._tf, fr.n)
    text = specialise.source(fr._ti, fr._tf, fr.n)
    with open(spec.path, encoding="utf-8") as f:
        assert f.read() == text
    assert os.path.basename(spec.path) == f"igen_tree_{hashlib.sha256(text.encode()).hexdigest()[:24]}.py"
    assert os.path.dirname(spec.path) == specialise.source_dir()


def test_trees_the_generator_does_not_handle_keep_the_generic_kernel(monkeypatch):
    """Beyond :data:`specialise.MAX_BODIES` (or with ``specialise=False``) the renderer runs the
    generic kernel, with the same results."""
    monkeypatch.setattr(specialise, "_BY_KEY", {})
    monkeypatch.setattr(specialise, "MAX_BODIES", 3)
    tree = load_device("dgg").tree
    assert len(tree.bodies) > 3
    fr = FastRenderer(tree, IA, threshold=None)
    Q, W, QD, DW = states(3, 5)[:4]
    got = fr.render_batch(Q, W, QD, DW)
    assert fr.specialised is None
    ref = FastRenderer(tree, IA, threshold=None, specialise=False).render_batch(Q, W, QD, DW)
    for a, b in zip(got, ref):
        np.testing.assert_array_equal(a, b)


def test_a_branch_on_the_state_fails_the_trace():
    t = specialise._Trace()
    x = t.leaf(("Q", 0))
    with pytest.raises(specialise.TraceError):
        bool(x > 0.0)
    with pytest.raises(specialise.TraceError):
        bool(x)
    m = t.leaf(("tf", 5), known=1.0)          # a mass: its sign is part of the key
    assert (m != 0.0) and (m > 0.0)
    with pytest.raises(specialise.TraceError):
        bool(m > 1.0)                          # only signs are decided
    # the folding is exact: 0 x, 1 x, x + 0 are x's own value, nothing else is rewritten
    y = t.leaf(("tf", 6))
    assert (y * 1.0) is y and (0.0 + y) is y and (y - 0.0) is y and (y * 0.0).const == 0.0
    assert (y * 2.0).op == "*"


def test_the_generated_kernel_refuses_a_scratch_too_small():
    """Less than one state's Gram column block in ``buf``: NaN rows, nothing read past it."""
    fr = FastRenderer(load_device("dgg").tree, IA, threshold=None)
    spec = specialise.specialised(fr._ti, fr._tf, 3)
    Q, W, QD, DW = states(3, 4)[:4]
    out = (np.zeros((4, 3)), np.zeros((4, 3)), np.zeros((4, 3)), np.zeros(4), np.zeros((4, 6)))
    spec.packed_rows(fr._ti, fr._tf, Q, W, QD, DW, np.zeros(5), *out, np.zeros(3))
    assert np.isnan(out[0]).all() and np.isnan(out[3]).all()


def test_the_measure_of_columns_is_the_measure():
    """``kernels._measures_of_columns`` (the generated kernels' vectorised pass over a block's Gram
    entries as columns) and ``_packed_measures`` (over ``(B, 6)`` rows) are one function: to a few
    ulp (fastmath may contract the inlined copy differently), and both ``eigh``'s to rounding, also
    with repeated eigenvalues and rank deficiency."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(200, 3, 5))
    G = np.einsum("bij,bkj->bik", A, A)
    R = np.linalg.qr(rng.normal(size=(6, 3, 3)))[0]
    for lam in ([1, 1, 0.3], [1, 0.3, 0.3], [2, 2, 2], [1, 0.5, 0], [1, 1e-8, 1e-9], [0, 0, 0]):
        G = np.concatenate([G, np.einsum("bij,j,bkj->bik", R, np.array(lam, float), R)])
    rows = np.ascontiguousarray(np.stack([G[:, 0, 0], G[:, 0, 1], G[:, 0, 2], G[:, 1, 1], G[:, 1, 2], G[:, 2, 2]], 1))
    a, b = np.empty(len(G)), np.empty(len(G))
    kernels._packed_measures(rows, a)
    kernels._measures_of_columns(np.ascontiguousarray(rows.T).reshape(-1), len(G), len(G), b, 0)
    np.testing.assert_allclose(b, a, rtol=1e-14, atol=1e-15)
    ev = np.linalg.eigvalsh(G)
    ref = np.sqrt(np.maximum(ev[:, 0], 0.0) / np.where(ev[:, 2] > 0, ev[:, 2], 1.0))
    ref[np.all(G == 0, axis=(1, 2))] = 0.0
    np.testing.assert_allclose(a, ref, rtol=0, atol=1e-7)      # sqrt of lambda_min's rounding at rank 2
    full = np.min(ev, axis=1) > 1e-6 * np.max(ev, axis=1)
    np.testing.assert_allclose(a[full], ref[full], rtol=1e-12)


def test_the_cubic_root_of_the_measure_is_cos_arccos_over_three():
    """``kernels._measure``'s ``cos(arccos(s) / 3)`` by two Newton steps from a fitted cubic: within
    a few ulp of numpy's on ``[0, 1]``."""
    s = np.linspace(0.0, 1.0, 100001)
    f = kernels._CUBIC_ROOT_FIT
    c = f[0] + s * (f[1] + s * (f[2] + s * f[3]))
    for _ in range(2):
        c = c - (4.0 * c ** 3 - 3.0 * c - s) / (12.0 * c * c - 3.0)
    ref = np.cos(np.arccos(s) / 3.0)
    assert np.max(np.abs(c - ref) / np.spacing(ref)) <= 4


def test_a_renderer_pickles_and_copies_without_its_kernels():
    """A generated module's dispatchers live in one process: a pickled or copied renderer resolves
    its own on first use, with the same results."""
    import copy
    import pickle
    fr = FastRenderer(load_device("dgg").tree, IA, threshold=None)
    Q, W, QD, DW = states(3, 4)[:4]
    ref = fr.render_batch(Q, W, QD, DW)
    for other in (pickle.loads(pickle.dumps(fr)), copy.deepcopy(fr)):
        assert other.specialised is None
        got = other.render_batch(Q, W, QD, DW)
        assert other.specialised is fr.specialised
        for a, b in zip(got, ref):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("where", ["generator", "cache directory", "numba"])
def test_a_failure_to_make_the_specialised_kernel_falls_back_to_the_generic_one(monkeypatch, tmp_path, where):
    """A tracer that meets something it does not know, a cache directory it cannot write, numba
    refusing the generated code: the renderer renders with the generic kernel (the same numbers),
    and says so once; it never fails the user's command."""
    monkeypatch.setattr(specialise, "_BY_KEY", {})
    monkeypatch.setattr(specialise, "_BY_SOURCE", {})
    monkeypatch.setattr(specialise, "_FAILED", [])
    if where == "generator":
        def broken(*a, **k):
            raise ValueError("a construct the tracer does not know")
        monkeypatch.setattr(specialise, "trace", broken)
    elif where == "cache directory":
        def unwritable():
            raise PermissionError(13, "read-only", str(tmp_path))
        monkeypatch.setattr(specialise, "source_dir", unwritable)
    else:
        real = specialise._load

        class Refuses:
            def compile(self, sig):
                raise RuntimeError("numba refused the generated code")

            def disable_compile(self):
                pass

        def refused(text):
            spec = real(text)
            fake = specialise.Specialised.__new__(specialise.Specialised)
            fake.path, fake.packed_rows = spec.path, spec.packed_rows
            fake.rows = fake.one = Refuses()
            fake.dispatchers = (fake.rows, fake.one)
            return fake
        monkeypatch.setattr(specialise, "_load", refused)
    tree = load_device("dgg").tree
    Q, W, QD, DW = states(3, 5)[:4]
    with pytest.warns(RuntimeWarning, match="generic"):
        got = FastRenderer(tree, IA, threshold=None).render_batch(Q, W, QD, DW)
    ref = FastRenderer(tree, IA, threshold=None, specialise=False).render_batch(Q, W, QD, DW)
    for a, b in zip(got, ref):
        np.testing.assert_array_equal(a, b)
