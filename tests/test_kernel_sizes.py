"""The kernels specialised by size (issue 14, part 3) against the generic loop they are inlined from.

``kernels._packed_law_rows`` (the compiled integrator's law) runs its row loop ``_law_loop`` with the
sizes ``N = n + 3`` and ``nb`` of ``kernels.SPECIALISED_SIZES`` (the DGG's) as compile-time constants
(LLVM unrolls and folds the offsets), any other tree through the same loop with the sizes at run
time. Both are the same source, so they must agree
to rounding (fastmath may reassociate the unrolled sums differently) on every tree; the numpy
reference checks of the kernels (``test_fast_kernel.py``) hold for both through this.
"""

import numpy as np
import pytest
from _trees import ALL_TREES, RENDERERS

from igen_cli.device import load_device
from igen_cli.model.compiled import kernels
from igen_cli.model.fast import FastRenderer


def _rows(n, B=6, seed=11):
    rng = np.random.default_rng(seed)
    Q = rng.uniform(-1.2, 1.2, (B, n))
    return Q, rng.normal(size=(B, 3)), 3.0 * rng.normal(size=(B, n)), rng.normal(size=(B, 3))


def _outputs(B, n):
    return np.zeros((B, n)), np.zeros((B, n)), np.zeros((B, 3)), np.zeros((B, 6))


@pytest.mark.parametrize("name", RENDERERS)
def test_specialised_sizes_equal_the_generic_loop(name):
    tree = ALL_TREES[name]()      # every tree that can render (lopsided has 2 motors: M12 of rank 2)
    fr = FastRenderer(tree, np.diag([5e-3, 6e-3, 7e-3]), threshold=None)
    ti, tf, n, nb = fr._ti, fr._tf, tree.n_motors, len(tree.bodies)
    Q, W, QD, DW = _rows(n)
    B = Q.shape[0]
    fast = _outputs(B, n)
    kernels._packed_law_rows(ti, tf, Q, W, QD, DW, np.zeros_like(fr._buf), *fast[:3], fast[3], np.zeros(n),
                             kernels.sized_for(ti, n))
    generic = _outputs(B, n)
    # the loop itself, called from Python: N and nb are run-time arguments (the generic path)
    kernels._law_loop(ti, tf, Q, W, QD, DW, np.zeros_like(fr._buf), *generic[:3], generic[3], np.zeros(n),
                      n + 3, nb)
    for a, b in zip(fast, generic):
        assert np.all(np.isfinite(a))
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


@pytest.mark.parametrize("name", RENDERERS)
def test_packed_rows_is_the_law_then_the_measures(name):
    """``_packed_rows`` (``render_one``'s, ``render_batch``'s and the compiled bench's entry) = the
    generic loop + ``_packed_measures`` (the compiled integrator calls them apart, the loop
    specialised by size, and asks for the measure at the steps' last stages only). To rounding, not
    bit for bit: the kernels are compiled with fastmath's reassociation, so the same loop inlined
    into two callers may sum in two orders (a cold-cache run under pytest-xdist found the geared
    tree 2 of 18 values apart in the last bits; warm, equal)."""
    tree = ALL_TREES[name]()      # every tree that can render (lopsided has 2 motors: M12 of rank 2)
    fr = FastRenderer(tree, np.diag([5e-3, 6e-3, 7e-3]), threshold=None)
    n = tree.n_motors
    Q, W, QD, DW = _rows(n)
    B = Q.shape[0]
    whole = _outputs(B, n)
    measure = np.zeros(B)
    kernels._packed_rows(fr._ti, fr._tf, Q, W, QD, DW, np.zeros_like(fr._buf), *whole[:3], measure, whole[3],
                         np.zeros(n))
    apart = _outputs(B, n)
    kernels._law_loop(fr._ti, fr._tf, Q, W, QD, DW, np.zeros_like(fr._buf), *apart[:3], apart[3], np.zeros(n),
                      n + 3, len(tree.bodies))
    measure2 = np.full(B, np.nan)
    kernels._packed_measures(apart[3], measure2)
    for a, b in zip(whole, apart):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13 * np.abs(b).max())
    np.testing.assert_allclose(measure, measure2, rtol=1e-13)
    assert np.all((measure > 0) & (measure <= 1))


def test_the_sweep_device_gets_a_specialised_size():
    """The DGG (the issue's sweep device) runs the loop with constant sizes; a change of its tree's
    size (or of the list) would silently put it on the generic loop (~1.5x slower a state)."""
    for name in ("dgg", "dgg-tree"):
        tree = load_device(name).tree
        assert (tree.n_motors + 3, len(tree.bodies)) in kernels.SPECIALISED_SIZES, name


def test_the_specialised_version_refuses_other_sizes():
    """Asked for the DGG's sizes with another tree, the kernel writes NaN rather than reading past
    the scratch (``sized_for`` never asks so)."""
    tree = ALL_TREES["device-prototype"]()
    fr = FastRenderer(tree, np.diag([5e-3, 6e-3, 7e-3]), threshold=None)
    n = tree.n_motors
    assert kernels.sized_for(fr._ti, n) is None
    assert kernels.sized_for(FastRenderer(load_device("dgg").tree, np.eye(3) * 5e-3)._ti, 3) == 1
    Q, W, QD, DW = _rows(n)
    out = _outputs(Q.shape[0], n)
    kernels._packed_law_rows(fr._ti, fr._tf, Q, W, QD, DW, np.zeros_like(fr._buf), *out[:3], out[3], np.zeros(n), 1)
    assert np.isnan(out[0]).all() and np.isnan(out[3]).all()
