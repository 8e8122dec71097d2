"""The compiled bench's tree kernels (``model/compiled/entries.py``, issue 14): the entries generated
per tree (forward dynamics, inverse dynamics, the one-state law) against the generic kernels they
are traced from, the bench run on them against the bench run on the generic ones, and the fallback.

The generated kernels are the generic ones unrolled (:mod:`igen_cli.model.compiled.specialise`): to
rounding, not bit for bit. Over a bench run the two meet quantisation (the gyro's and the encoders'
counts, the F/T's) where a last-bit difference can flip a count; the runs compared here are short
enough that none does on the built-in devices, and the comparison is every logged column to 1e-9 of
that column's scale (measured: a few 1e-13 to 1e-11; a flipped count would show as 1e-3 or more).
The Python loop and the compiled loop run the same kernels: ``tests/test_fastloop.py`` and
``tests/test_ctrlstep.py`` compare them bit for bit. No time is asserted.
"""

import os
import warnings

import numpy as np
import pytest

from _kernel_inputs import IA, JIT, STEERING, states
from _trees import ALL_TREES, RENDERERS
from igen_cli.bench.log import read_log
from igen_cli.bench.session import run_session
from igen_cli.device import load_device
from igen_cli.model import dynamics
from igen_cli.model.compiled import entries, kernels, specialise
from igen_cli.model.fast import FastDynamics, FastRenderer
from igen_cli.sim.scenario import Scenario

# One pytest-xdist worker runs this whole file (``--dist loadgroup``, pyproject.toml): the bench
# entries generated for each tree and steering (2-7 s each to compile on a cold cache) are compiled
# once, not by both workers at once when two tests of one tree go to different workers.
pytestmark = pytest.mark.xdist_group("bench_kernels")

def _close(got, ref, what, scale, rtol=1e-12):
    """Per state, to ``rtol`` of ``scale`` (one number a state)."""
    err = np.max(np.abs(got - ref).reshape(ref.shape[0], -1), axis=1, initial=0.0)
    assert np.all(err <= rtol * scale), f"{what}: {np.max(err / scale):.3g} relative"


def _generated(entry, ti, tf, n):
    d = entries.dispatcher(entry, ti, tf, n)
    assert d is not entries.GENERIC[entry], f"the generator handles the {entry} entry of every built-in tree"
    return d


@pytest.mark.skipif(not JIT, reason="the generated kernels are compiled code")
@pytest.mark.parametrize("name", RENDERERS)
def test_the_generated_forward_dynamics_equals_the_generic(name):
    """``forward_rows`` (the plant's RK4 stages, the model observer) with the drive trains' inertia
    on M22, several rows in one call; and both against the numpy reference's ``M^-1 (tau - b)``."""
    tree = ALL_TREES[name]()
    n = tree.n_motors
    refl = np.linspace(1e-5, 4e-5, n)
    fd = FastDynamics(tree, motor_inertia=refl)
    ti, tf, _ = fd.kernel.args
    Q, W, QD, _, _ = states(n, 7)
    TAU = np.random.default_rng(3).normal(0.0, 0.05, (7, n + 3))
    got, ref = np.full((7, n + 3), 7.0), np.full((7, n + 3), 7.0)
    _generated("forward", ti, tf, n)(ti, tf, refl, Q, W, QD, TAU, fd.scratch(), got)
    entries.generic_dispatcher("forward")(ti, tf, refl, Q, W, QD, TAU, fd.scratch(), ref)
    M = dynamics.mass_matrix(tree, Q)
    M[:, 3:, 3:] += np.diag(refl)
    numpy = np.linalg.solve(M, (TAU - dynamics.bias(tree, Q, W, QD))[..., None])[..., 0]
    scale = np.max(np.abs(ref), axis=1)
    assert np.all(np.isfinite(ref))
    _close(got, ref, f"{name} forward", scale)
    _close(got, numpy, f"{name} forward vs numpy", scale, 1e-9)


@pytest.mark.skipif(not JIT, reason="the generated kernels are compiled code")
@pytest.mark.parametrize("name", RENDERERS)
def test_the_generated_inverse_dynamics_equals_the_generic(name):
    """Eq. (5)-(6) (the feed-forward and eq. 5's model torque), scaled by the terms a torque is the
    difference of (as the law's tests)."""
    tree = ALL_TREES[name]()
    n = tree.n_motors
    fr = FastRenderer(tree, IA, threshold=None)
    Q, W, QD, DW, QDD = states(n, 6)
    got, ref = np.full((6, n + 3), 7.0), np.full((6, n + 3), 7.0)
    _generated("inverse", fr._ti, fr._tf, n)(fr._ti, fr._tf, Q, W, QD, DW, QDD, np.zeros_like(fr._buf), got)
    entries.generic_dispatcher("inverse")(fr._ti, fr._tf, Q, W, QD, DW, QDD, np.zeros_like(fr._buf), ref)
    numpy = dynamics.inverse_dynamics(tree, Q, W, QD, DW, QDD)
    M = dynamics.mass_matrix(tree, Q)
    scale = np.max(np.abs(np.concatenate([np.einsum("bij,bj->bi", M, np.concatenate([DW, QDD], 1)),
                                          dynamics.bias(tree, Q, W, QD)], 1)), axis=1)
    _close(got, ref, f"{name} inverse", scale)
    _close(got, numpy, f"{name} inverse vs numpy", scale, 1e-9)


@pytest.mark.skipif(not JIT, reason="the generated kernels are compiled code")
@pytest.mark.parametrize("steer", sorted(STEERING))
@pytest.mark.parametrize("name", RENDERERS)
def test_the_generated_law_equals_the_generic_and_leaves_the_mass_matrix(name, steer):
    """The one-state law (the reference step's stages, the orbit hold): ``q_ddot, tau_m, tau_des``,
    the measure, the Gram entries and the null-space scratch, and the mass matrix it leaves in the
    scratch (``_add_frame_torque`` reads it); then the torque loop's correction on each."""
    tree = ALL_TREES[name]()
    n, N = tree.n_motors, tree.n_motors + 3
    fr = FastRenderer(tree, IA, threshold=None, **STEERING[steer])
    law = _generated("law", fr._ti, fr._tf, n)
    generic = entries.generic_dispatcher("law")
    Q, W, QD, DW, _ = states(n, 8, seed=11)
    Q[::3, 1] = 1.45                          # near the DGG's gimbal lock: the robust inverse acts
    oM = 70 * fr.nb
    rtol = 1e-9 if steer == "null-space" and n > 3 else 1e-12    # a forward difference of the measure
    for k in range(len(Q)):
        outs, Ms = [], []
        for kern in (law, generic):
            buf, out = np.full_like(fr._buf, 3.0), np.full(3 * n + 10, 7.0)
            kern(fr._ti, fr._tf, Q[k].copy(), W[k].copy(), QD[k].copy(), DW[k].copy(), buf, out)
            Ms.append(buf[oM:oM + N * N].copy())
            kernels._add_frame_torque(fr._ti, fr._tf, buf, np.array([0.01, -0.02, 0.005]), out)
            outs.append(out)
        a, b = outs
        assert np.all(np.isfinite(b[:2 * n + 4]))
        scale = np.max(np.abs(b[:2 * n + 3]))
        np.testing.assert_allclose(a[:2 * n + 3], b[:2 * n + 3], rtol=0, atol=rtol * scale)
        np.testing.assert_allclose(a[2 * n + 3:], b[2 * n + 3:], rtol=1e-12, atol=1e-12 * np.max(np.abs(b[2 * n + 4:])))
        np.testing.assert_allclose(Ms[0], Ms[1], rtol=0, atol=1e-13 * np.max(np.abs(Ms[1])))


def test_a_non_positive_pivot_gives_a_row_of_nan_in_both_kernels():
    """The Cholesky solve's pivot check is a select (``kernels._pick``): a matrix that is not positive
    definite still gives NaN for the whole row, as the early return did, and a positive definite
    one its solution."""
    solve = getattr(kernels._cholesky_solve, "py_func", kernels._cholesky_solve)
    for f in (kernels._cholesky_solve, solve):
        bad = np.array([[4.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).ravel()    # second pivot 0
        out = np.zeros((1, 3))
        with np.errstate(divide="ignore", invalid="ignore"):     # the Python form's numpy scalars say so
            f(bad.copy(), 3, np.ones((1, 3)), np.zeros((1, 3)), 0, out)
        assert np.all(np.isnan(out))
        good = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]])
        out = np.zeros((1, 3))
        f(good.ravel().copy(), 3, np.array([[1.0, 2.0, 3.0]]), np.array([[0.5, 0.0, -1.0]]), 0, out)
        np.testing.assert_allclose(out[0], np.linalg.solve(good, [0.5, 2.0, 4.0]), rtol=1e-14)


def _run(tmp_path, name, tag, loop="compiled", duration_s=0.6):
    r = run_session(load_device(name), Scenario().with_(duration_s=duration_s), tmp_path / tag, loop=loop, csv=False)
    cols, data = read_log(tmp_path / tag / "log")
    return r, cols, data


def _logged_columns_agree(cols, a, b, rtol):
    assert a.shape == b.shape and a.shape[0] > 0
    for k, c in enumerate(cols):
        if c == "compute_us":
            continue
        x, y = a[:, k], b[:, k]
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=c)
        ok = ~np.isnan(y)
        scale = max(float(np.max(np.abs(y[ok]), initial=0.0)), 1e-300)
        err = float(np.max(np.abs(x[ok] - y[ok]), initial=0.0))
        assert err <= rtol * scale, f"column {c}: {err / scale:.3g} of its scale"


def _spy(monkeypatch):
    """The kernels the session's plant and controller were handed (their modules' resolvers, wrapped)."""
    from igen_cli.bench import controller, plant
    seen = []
    for mod, name in ((plant, "tree_kernel"), (controller, "tree_kernels")):
        inner = getattr(mod, name)

        def spy(*a, _inner=inner, **kw):
            k = _inner(*a, **kw)
            seen.append(k)
            return k
        monkeypatch.setattr(mod, name, spy)
    return seen


def _dispatchers(seen):
    return [entries.which(k[i:i + 2]) for k in seen for i in range(0, len(k), 2)]


@pytest.mark.skipif(not JIT, reason="the generated kernels are compiled code")
@pytest.mark.parametrize("name", ["dgg", "prototype", "flywheels"])
def test_the_bench_on_the_generated_kernels_equals_the_bench_on_the_generic(tmp_path, monkeypatch, name):
    """The compiled bench block (and the session around it) on each built-in device, once on the
    kernels generated for its trees and once with the generator off (``IGEN_SPECIALISE=0``): the
    same ticks, the same outcome, every logged column to 1e-9 of its scale (module docstring)."""
    seen = _spy(monkeypatch)
    r1, cols, gen = _run(tmp_path, name, "generated")
    assert r1.summary["timing"]["loop"] == "compiled"
    assert seen and not any(d in entries.GENERIC.values() for d in _dispatchers(seen))
    seen.clear()
    monkeypatch.setattr(specialise, "ENABLED", False)
    r2, _, gen0 = _run(tmp_path, name, "generic")
    assert seen and all(d in entries.GENERIC.values() for d in _dispatchers(seen))
    assert (r1.loop.status, r1.loop.ticks) == (r2.loop.status, r2.loop.ticks)
    _logged_columns_agree(cols, gen, gen0, 1e-9)


@pytest.mark.skipif(not JIT, reason="the generated kernels are compiled code")
def test_a_failing_generator_falls_back_to_the_generic_kernels_said_once(tmp_path, monkeypatch):
    """The generator raising (anything but its own TraceError) or numba refusing the generated code:
    one RuntimeWarning, the tree runs the generic kernels, and the bench's run is the generic run's
    bit for bit."""
    tree = load_device("prototype").tree
    fr = FastRenderer(tree, IA)
    monkeypatch.setattr(specialise, "_BY_KEY", {})
    monkeypatch.setattr(specialise, "_FAILED", [])

    def broken(*a):
        raise OSError("read-only cache directory")
    monkeypatch.setattr(specialise, "entry_source", broken)
    with pytest.warns(RuntimeWarning, match="no specialised rendering kernel"):
        tk = entries.tree_kernels(fr._ti, fr._tf, tree.n_motors)
    for e, k in zip(entries.ENTRIES, np.split(tk, 3)):
        assert entries.which(k) is entries.GENERIC[e]
    # numba refusing the generated code (a source that does not type): the same fallback
    monkeypatch.setattr(specialise, "_BY_KEY", {})
    monkeypatch.setattr(specialise, "_FAILED", [])
    monkeypatch.setattr(specialise, "entry_source", lambda entry, ti, tf, n: (
        "from igen_cli.model.jitcache import njit\n\n\ndef _entry(*args):\n    return undefined_name\n\n\n"
        f"_entry = njit(cache=False)(_entry)\n# {entry} {n}\n"))
    with pytest.warns(RuntimeWarning, match="no specialised rendering kernel"):
        k = entries.kernel("forward", fr._ti, fr._tf, tree.n_motors)
    assert entries.which(k) is entries.GENERIC["forward"]
    seen = _spy(monkeypatch)
    said = len(specialise._FAILED)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r1, cols, a = _run(tmp_path, "prototype", "fallback", duration_s=0.3)
    assert seen and all(d in entries.GENERIC.values() for d in _dispatchers(seen))
    assert len(specialise._FAILED) > said               # the run's kernels failed too ...
    assert not [w for w in caught if "no specialised" in str(w.message)]      # ... and nothing more was said
    # the reference: the same session with the bench's entries generic by choice (the renderer's own
    # generated kernel, which the loop designs call, as in the fallback run)
    monkeypatch.setattr(entries, "dispatcher", lambda entry, *a, **kw: entries.generic_dispatcher(entry))
    r2, _, b = _run(tmp_path, "prototype", "generic", duration_s=0.3)
    assert (r1.loop.status, r1.loop.ticks) == (r2.loop.status, r2.loop.ticks)
    for k, c in enumerate(cols):
        if c != "compute_us":
            np.testing.assert_array_equal(a[:, k], b[:, k], err_msg=c)


@pytest.mark.skipif(not JIT, reason="the generated kernels are compiled code")
@pytest.mark.parametrize("name", ["dgg", "prototype", "flywheels"])
def test_a_non_finite_input_gives_the_generic_kernels_nan(name):
    """The generated code folds ``0 * x`` to 0 (``specialise.KEEP_NAN``): a call with a non-finite
    input (a diverged state) goes to the generic kernel, so its outputs are the generic's bit for bit
    (NaN where the generic's are NaN, finite where they are: a flywheel's angle reaches nothing),
    for each entry and each kind of non-finite value."""
    tree = load_device(name).tree
    n = tree.n_motors
    fr = FastRenderer(tree, IA, threshold=None)
    Q, W, QD, DW, QDD = states(n, 1, seed=2)
    nonfinite = [False, False, False]
    for bad in (np.nan, np.inf, -np.inf):
        for where in range(3):
            q, w, qd = Q.copy(), W.copy(), QD.copy()
            (q, w, qd)[where][0, where % n] = bad
            outs = []
            for law in (_generated("law", fr._ti, fr._tf, n), entries.generic_dispatcher("law")):
                out = np.full(3 * n + 10, 7.0)
                law(fr._ti, fr._tf, q[0].copy(), w[0].copy(), qd[0].copy(), DW[0].copy(), np.zeros_like(fr._buf), out)
                outs.append(out)
            for fwd in (_generated("forward", fr._ti, fr._tf, n), entries.generic_dispatcher("forward")):
                out = np.full((1, n + 3), 7.0)
                fwd(fr._ti, fr._tf, np.full(n, 1e-5), q, w, qd, np.ones((1, n + 3)), np.zeros_like(fr._buf), out)
                outs.append(out.ravel())
            for inv in (_generated("inverse", fr._ti, fr._tf, n), entries.generic_dispatcher("inverse")):
                out = np.full((1, n + 3), 7.0)
                inv(fr._ti, fr._tf, q, w, qd, DW, QDD, np.zeros_like(fr._buf), out)
                outs.append(out.ravel())
            for j, (a, b) in enumerate(zip(outs[0::2], outs[1::2])):
                nonfinite[j] |= not np.all(np.isfinite(b))
                np.testing.assert_array_equal(a, b)
    assert all(nonfinite), "each entry met a state whose generic result is not finite"


def test_stale_generated_files_are_pruned_and_current_ones_kept(tmp_path):
    """Every edit of ``kernels.py`` or the generator makes new files (the fingerprint is in their
    text): the old ones, and numba's cache files beside them, go once they are older than
    ``PRUNE_AGE_S``; the current generator's stay, and so does a young file of another generator
    (a process of another version sharing the directory may be about to compile it)."""
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    keep, other = "0123456789abcdef", "fedcba9876543210"
    files = {"igen_tree_aaa.py": keep, "igen_tree_bbb.py": other, "igen_tree_ccc.py": other}
    for name, fp in files.items():
        (tmp_path / name).write_text(f'"""igen: ...\n\ngenerator {fp}"""\n')
        (cache / (name[:-3] + "._entry-12.py311.nbi")).write_text("index")
    (tmp_path / "notes.txt").write_text("not ours")
    now = os.path.getmtime(tmp_path / "igen_tree_aaa.py") + specialise.PRUNE_AGE_S + 1
    os.utime(tmp_path / "igen_tree_ccc.py", (now - 5, now - 5))          # young
    removed = specialise.prune(str(tmp_path), keep, now=now)
    assert removed == ["igen_tree_bbb.py"]
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_file()) == ["igen_tree_aaa.py", "igen_tree_ccc.py",
                                                                          "notes.txt"]
    assert sorted(p.name for p in cache.iterdir()) == ["igen_tree_aaa._entry-12.py311.nbi",
                                                       "igen_tree_ccc._entry-12.py311.nbi"]


@pytest.mark.skipif(not JIT, reason="the generated kernels are compiled code")
def test_a_generated_bench_kernel_compiles_inside_the_compile_notice(tmp_path, monkeypatch):
    """A bench entry generated for a tree compiles inside ``jitcache.compiling`` under its own group
    (``bench-tree``, named by the CLI), so a cold ``igen run`` says so before it waits."""
    from igen_cli.commands import main
    from igen_cli.model import jitcache
    assert "bench-tree" in jitcache.COMPILE_ESTIMATE_S and "bench-tree" in main.GROUP_NAMES
    groups = []

    def reporter(group, estimate_s):
        groups.append(group)
        return None
    monkeypatch.setattr(jitcache, "_announced", set())
    monkeypatch.setattr(jitcache, "_reporter", reporter)
    monkeypatch.setattr(specialise, "_BY_KEY", {})
    monkeypatch.setattr(specialise, "_BY_SOURCE", {})
    monkeypatch.setattr(specialise, "source_dir", lambda: str(tmp_path))     # new files: numba's index empty
    tree = load_device("flywheels").tree
    fr = FastRenderer(tree, IA)
    k = entries.kernel("inverse", fr._ti, fr._tf, tree.n_motors)
    assert entries.which(k) is not entries.GENERIC["inverse"]
    assert groups == ["bench-tree"]
    assert any(p.name.startswith("igen_tree_") for p in tmp_path.iterdir())


def test_a_pickled_plant_resolves_its_own_kernel():
    """Kernel addresses are a process's own: a pickled plant carries none and resolves the same
    kernel again when unpickled (a copy in another process would otherwise call into memory it does
    not have; ``BenchController`` drops and resolves its ``tree_kernels`` the same way)."""
    import pickle

    from igen_cli.bench.plant import Plant
    tree = load_device("dgg").tree
    n = tree.n_motors
    p = Plant(tree, np.full(n, 1e-5), 50.0, 0.5, np.zeros(n), np.zeros(n))
    state = p.__getstate__()
    assert state["forward"] is None
    q = pickle.loads(pickle.dumps(p))
    assert entries.which(q.forward) is entries.which(p.forward)
    q.step(np.zeros(n), np.zeros((3, 3)), 1e-3)
    p.step(np.zeros(n), np.zeros((3, 3)), 1e-3)
    np.testing.assert_array_equal(q.y, p.y)


def test_no_device_text_reaches_the_bench_entries_source():
    """As the law's generated source (``test_specialise.py``): a tree whose every name is Python code
    generates bench entries in which none appears, and whose function uses only the generator's own
    identifiers (temporaries, indexed reads of the arguments, the generic fallback)."""
    import ast
    import re

    from _trees import LOPSIDED, LOPSIDED_MOTORS
    from igen_cli.model.tree import Body, RigidBodyTree
    evil = ["__import__('os').system('echo hacked')", "x\nimport os", "tf[0]; raise SystemExit", "'''; import sys",
            "OUT[k, 0] = 1 + EVIL", "EVIL_q0 = Q"]
    names = dict(zip(("frame", "arm", "rotor", "side"), evil))
    motors = dict(zip(LOPSIDED_MOTORS, evil[4:]))
    bodies = [Body(**{**b, "name": names[b["name"]],
                      **({"parent": names[b["parent"]], "motor": motors[b["motor"]]} if "parent" in b else {})})
              for b in LOPSIDED]
    tree = RigidBodyTree(bodies, tuple(motors[m] for m in LOPSIDED_MOTORS))
    fr = FastRenderer(tree, IA)
    for entry in entries.ENTRIES:
        text = specialise.entry_source(entry, fr._ti, fr._tf, tree.n_motors)
        for name in evil:
            assert name not in text
        fn = next(node for node in ast.parse(text).body if isinstance(node, ast.FunctionDef))
        args = {a.arg for a in fn.args.args}
        allowed = args | {"k", "r", "c", "z", "range", "np", "_generic", "_ldl3_solve", "_measure", "_sr_lambda2"}
        for node in ast.walk(fn):
            if isinstance(node, ast.Name):
                assert node.id in allowed or re.fullmatch(r"[tfx]\d+", node.id), (entry, node.id)
            if isinstance(node, ast.Constant):
                assert isinstance(node.value, (int, float)) or node.value is None, node.value
            if isinstance(node, ast.Attribute):
                assert node.attr in {"shape", "nan", "sin", "cos", "sqrt"}, node.attr
