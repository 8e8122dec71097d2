"""FastRenderer.render_batch's fast call path (rows passed through as they are) against its general
path (copies, reshapes): the same numbers for every way of handing over the states."""

import numpy as np
import pytest

from igen_cli.device import load_device
from igen_cli.model.compiled.layout import ready_rows
from igen_cli.model.fast import FastRenderer


@pytest.fixture(scope="module")
def fr():
    return FastRenderer(load_device("dgg").tree, np.diag([5e-3, 6e-3, 7e-3]), threshold=None)


def _states(n, B=5, seed=3):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(B, n)), rng.normal(size=(B, 3)), rng.normal(size=(B, n)), rng.normal(size=(B, 3))


def test_ready_rows_only_for_what_the_kernels_take():
    a = np.zeros((4, 3))
    assert ready_rows(4, (a, 3), (a.copy(), 3))
    ro = a.copy()
    ro.setflags(write=False)
    for bad in (np.asfortranarray(np.zeros((4, 3)))[:, :2], a.astype(np.float32), ro, a[:3], a.tolist(),
                np.zeros((4, 3, 1))):
        assert not ready_rows(4, (a, 3), (bad, 3))


def test_every_layout_gives_the_same_result(fr):
    Q, W, QD, DW = _states(fr.n)
    ref = [x.copy() for x in fr.render_batch(Q, W, QD, DW)]
    one = [fr.render_one(Q[i], W[i], QD[i], DW[i]) for i in range(len(Q))]
    for k in range(3):
        np.testing.assert_array_equal(ref[k], np.array([o[k] for o in one]))
    np.testing.assert_array_equal(ref[3], [o[3] for o in one])
    ro = Q.copy()
    ro.setflags(write=False)
    variants = [(np.asfortranarray(Q), W, QD, DW), (ro, W, QD, DW), (Q.tolist(), W, QD, DW),
                (Q.reshape(5, 1, fr.n), W.reshape(5, 1, 3), QD.reshape(5, 1, fr.n), DW.reshape(5, 1, 3))]
    for args in variants:
        got = fr.render_batch(*args)
        for r, g in zip(ref, got):
            np.testing.assert_array_equal(r.reshape(g.shape), g)
    assert fr.render_batch(*variants[-1])[0].shape == (5, 1, fr.n)


def test_wrong_shapes_are_refused_not_read_past(fr):
    Q, W, QD, DW = _states(fr.n)
    with pytest.raises(ValueError):
        fr.render_batch(Q, W[:4], QD, DW)
    with pytest.raises(ValueError):
        fr.render_batch(Q[:, :2], W, QD[:, :2], DW)


# --------------------------------------------------------------------------------------------------
# render_one's call path (issue 14, part 3): numba's dispatcher checks the types, the caller's fresh
# outputs are written by kernels._render_one_out, which runs the same _packed_rows as _render_one


from _trees import ALL_TREES  # noqa: E402
from igen_cli.errors import SingularityError  # noqa: E402
from igen_cli.model.compiled import kernels, specialise  # noqa: E402
from types import SimpleNamespace  # noqa: E402
from igen_cli.model.compiled import renderer as renderer_module  # noqa: E402


@pytest.mark.parametrize("specialise", [False, True])
@pytest.mark.parametrize("name", sorted(ALL_TREES))
def test_render_one_equals_the_shared_kernel_to_the_last_bits(name, specialise):
    """The Python-facing entry and the entry the compiled bench and the ODE use (``_render_one``,
    through ``_render_one_into``) agree to a few ulp: one copy of the maths. Through the kernel
    generated for the tree (``specialise``, the default) to rounding: the same maths unrolled, which
    fastmath may sum in another order (seen: 1.5e-14 of a motor torque that is a difference of
    terms 200 times larger)."""
    tree = ALL_TREES[name]()
    if tree.n_motors < 3:
        pytest.skip("the rendering law needs a rank-3 M12")
    fr = FastRenderer(tree, np.diag([5e-3, 6e-3, 7e-3]), threshold=None, sr_threshold=0.05, sr_damping=0.1,
                      specialise=specialise)
    Q, W, QD, DW = _states(tree.n_motors, B=4, seed=11)
    for k in range(len(Q)):
        got = fr.render_one(Q[k], W[k], QD[k], DW[k])
        ref = kernels._render_one(fr._ti, fr._tf, Q[k].copy(), W[k].copy(), QD[k].copy(), DW[k].copy(),
                                  np.zeros_like(fr._buf))
        n = tree.n_motors
        # the same maths compiled into two callers: LLVM may contract a multiply-add differently at
        # each (seen: 1 ulp on one CPU), so equal to a few ulp, not bit for bit
        if specialise:
            assert fr.specialised is not None
            for a, b in zip(got[:3], (ref[:n], ref[n:2 * n], ref[2 * n:2 * n + 3])):
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(np.abs(b)))
        else:
            np.testing.assert_allclose(np.concatenate(got[:3]), ref[:2 * n + 3], rtol=1e-14, atol=1e-300)
        assert got[3] == pytest.approx(ref[2 * n + 3], rel=1e-14) and type(got[3]) is float


def test_render_one_every_input_type_gives_the_same_result(fr):
    Q, W, QD, DW = _states(fr.n, B=1)
    q, w, qd, dw = Q[0], W[0], QD[0], DW[0]
    ref = fr.render_one(q, w, qd, dw)
    ro = q.copy()
    ro.setflags(write=False)
    strided = np.repeat(q, 2)[::2]
    variants = [(list(q), tuple(w), list(qd), list(dw)), (ro, w, qd, dw), (strided, w, qd, dw),
                (q, w.astype(np.float32), qd, dw),
                (q, w, qd, np.array(dw, dtype=object))]
    for k, args in enumerate(variants):
        got = fr.render_one(*args)
        tol = 1e-6 if k == 3 else 0.0          # float32 omega: rounded on the way in
        for r, g in zip(ref[:3], got[:3]):
            np.testing.assert_allclose(g, r, rtol=tol, atol=0)
    # a float32 or int array reaches the kernel converted, never reinterpreted
    z = np.zeros(fr.n, dtype=np.int64)
    np.testing.assert_array_equal(fr.render_one(z, np.zeros(3, int), z, np.zeros(3, int))[0],
                                  fr.render_one(np.zeros(fr.n), np.zeros(3), np.zeros(fr.n), np.zeros(3))[0])
    # the dispatcher holds exactly one signature: no input type compiled another
    if not hasattr(kernels._render_one_out, "signatures"):
        return                                          # NUMBA_DISABLE_JIT: plain Python
    kernel = fr.specialised.one if fr.specialised is not None else kernels._render_one_out
    assert len(kernel.signatures) == 1
    assert fr._one[0] is kernel
    assert renderer_module._slots(fr.specialised)[0] is fr._one


def test_render_one_returns_fresh_arrays(fr):
    Q, W, QD, DW = _states(fr.n, B=2)
    a = fr.render_one(Q[0], W[0], QD[0], DW[0])
    keep = [x.copy() for x in a[:3]]
    b = fr.render_one(Q[1], W[1], QD[1], DW[1])
    for x, y, z in zip(a[:3], keep, b[:3]):
        np.testing.assert_array_equal(x, y)             # the second call did not overwrite the first
        assert not np.shares_memory(x, z)
    assert not np.shares_memory(a[0], a[1]) and not np.shares_memory(a[1], a[2])


@pytest.mark.parametrize("bad", [0, 1, 2, 3])
def test_render_one_wrong_shapes_are_refused(fr, bad):
    good = [np.zeros(fr.n), np.zeros(3), np.zeros(fr.n), np.zeros(3)]
    for shape in ((fr.n + 1,), (2,), (1, 3), (3, 1), ()):
        args = list(good)
        args[bad] = np.zeros(shape)
        with pytest.raises(ValueError, match="render_one: expected"):
            fr.render_one(*args)


def test_render_one_threshold_set_later_applies():
    tree = load_device("dgg").tree
    fr = FastRenderer(tree, np.diag([5e-3, 6e-3, 7e-3]), threshold=None)
    state = (np.array([0.3, 1.5, 0.7]), np.array([0.5, -1.0, 2.0]), np.array([1.0, 2.0, 300.0]),
             np.array([3.0, 1.0, -2.0]))
    measure = fr.render_one(*state)[3]
    fr.threshold = measure * 1.01
    with pytest.raises(SingularityError):
        fr.render_one(*state)
    fr.threshold = measure
    assert fr.render_one(*state)[3] == measure
    fr.threshold = None
    nan_state = (state[0], np.array([np.nan, 0.0, 0.0]), state[2], state[3])
    assert fr.render_one(*nan_state) is not None                      # no check without a threshold
    fr.threshold = 1e-6
    with pytest.raises(SingularityError):                             # NaN fails the check
        fr.render_one(state[0] * np.nan, *state[1:])


def test_render_batch_fast_path_refuses_other_types_without_compiling(fr):
    """Lists, 1-D rows, mismatched row counts and read-only rows take the checked path (or its
    ValueError); the batch kernel keeps its one signature."""
    Q, W, QD, DW = _states(fr.n)
    ref = fr.render_batch(Q, W, QD, DW)
    for args in [(Q.tolist(), W.tolist(), QD.tolist(), DW.tolist()), (Q[0], W[0], QD[0], DW[0])]:
        got = fr.render_batch(*args)
        np.testing.assert_array_equal(np.reshape(got[0], (-1, fr.n)), ref[0][:len(np.reshape(got[0], (-1, fr.n)))])
    with pytest.raises(ValueError):
        fr.render_batch(Q, W[:4].copy(), QD, DW)
    with pytest.raises(ValueError):
        fr.render_batch(Q, W, QD, np.zeros((5, 4)))
    empty = fr.render_batch(np.zeros((0, fr.n)), np.zeros((0, 3)), np.zeros((0, fr.n)), np.zeros((0, 3)))
    assert empty[0].shape == (0, fr.n) and empty[3].shape == (0,)
    if hasattr(kernels._render_rows_out, "signatures"):
        kernel = fr.specialised.rows if fr.specialised is not None else kernels._render_rows_out
        assert len(kernel.signatures) == 1
        assert fr._rows[0] is kernel


def test_render_batch_names_the_first_state_below_the_threshold():
    tree = load_device("dgg").tree
    fr = FastRenderer(tree, np.diag([5e-3, 6e-3, 7e-3]), threshold=None)
    B = 6
    Q = np.tile([0.3, 0.2, 0.7], (B, 1))
    Q[[2, 4], 1] = 1.5                                  # near gimbal lock: the measure drops
    W, QD, DW = np.tile([0.5, -1.0, 2.0], (B, 1)), np.tile([1.0, 2.0, 300.0], (B, 1)), np.ones((B, 3))
    measure = fr.render_batch(Q, W, QD, DW)[3]
    fr.threshold = 0.5 * (measure[0] + measure[2])
    with pytest.raises(SingularityError) as e:
        fr.render_batch(Q, W, QD, DW)
    assert e.value.index == 2
    Q[2, 1] = 0.2
    with pytest.raises(SingularityError) as e:
        fr.render_batch(Q, W, QD, DW)
    assert e.value.index == 4
    Q[4, 1] = 0.2
    fr.render_batch(Q, W, QD, DW)                       # none below: renders
    Q[5, 0] = np.nan
    with pytest.raises(SingularityError) as e:          # NaN counts as below
        fr.render_batch(Q, W, QD, DW)
    assert e.value.index == 5


@pytest.mark.parametrize("which", ["generic", "specialised"])
def test_the_python_facing_kernels_refuse_shapes_not_the_trees(fr, which):
    """Checked in the kernels themselves (compiled, an index past the end is not caught): every
    array of the wrong length or row count gives the sentinel, and nothing is written. The generic
    entries and the tree's generated ones (the same source, calling the generated rows)."""
    if which == "specialised":
        spec = specialise.specialised(fr._ti, fr._tf, fr.n)
        kernels = SimpleNamespace(_render_rows_out=spec.rows, _render_one_out=spec.one)
    else:
        from igen_cli.model.compiled import kernels
    n, B = fr.n, 3
    good = [np.zeros((B, n)), np.zeros((B, 3)), np.zeros((B, n)), np.zeros((B, 3))]
    outs = [np.zeros(n), np.zeros((B, 6)), np.zeros((B, n)), np.zeros((B, n)), np.zeros((B, 3)), np.zeros(B)]
    args = [fr._ti, fr._tf, *good, fr._buf, *outs, 0.0]
    assert kernels._render_rows_out(*[a.copy() if isinstance(a, np.ndarray) else a for a in args]) == -1
    for k in list(range(2, 6)) + list(range(7, 13)):
        a = args[k]
        for bad in ([a.shape[0] + 1] + list(a.shape[1:]), [a.shape[0]] + [s + 1 for s in a.shape[1:]]):
            if bad == list(a.shape):
                continue
            trial = list(args)
            trial[k] = np.full(bad, 7.0)
            trial[7:13] = [np.full(o.shape, 7.0) if j != k else trial[k] for j, o in zip(range(7, 13), trial[7:13])]
            assert kernels._render_rows_out(*trial) == -2, (k, bad)
            assert all(np.all(o == 7.0) for o in trial[9:13])          # nothing written
    one = [np.zeros(n), np.zeros(3), np.zeros(n), np.zeros(3)]
    outs1 = [np.zeros(n), np.zeros(n), np.zeros(3)]
    for k in range(4):
        trial = list(one)
        trial[k] = np.zeros(trial[k].shape[0] + 1)
        assert kernels._render_one_out(fr._ti, fr._tf, *trial, fr._buf, np.zeros(7 + n), *outs1) == -1.0
    for k in range(3):
        o = list(outs1)
        o[k] = np.zeros(o[k].shape[0] + 1)
        assert kernels._render_one_out(fr._ti, fr._tf, *one, fr._buf, np.zeros(7 + n), *o) == -1.0
