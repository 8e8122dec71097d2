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
