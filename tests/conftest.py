"""Shared fixtures: the paper's two concepts and a prototype-like offset-mass device (see _trees)."""

import os
import sys

# One BLAS thread a process: the suite runs one pytest-xdist worker per core already, and OpenBLAS's
# own threads (one per core by default) spin-wait between calls, so each worker's idle BLAS threads
# took the other worker's core. Measured on the 2-core VM, the suite on a cold kernel cache:
# 632 -> 470 s wall, 1234 -> 911 s CPU (on a warm one 611 -> 410 s CPU); test_fastloop.py alone in one
# process 100 -> 55 s CPU for the same 55-60 s wall. Set here, in the controller's first import of
# this file, the workers (and any subprocess a test starts) inherit it before they import numpy; a
# value set by the caller is kept.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
if "numpy" in sys.modules:      # too late for this process's BLAS (a plugin imported numpy first)
    import warnings
    warnings.warn("tests/conftest.py: numpy was imported before OPENBLAS_NUM_THREADS=1 was set", stacklevel=1)

import pytest

# The tests read tables as a wide page shows them. pytest-xdist's workers (the suite runs on every
# core) set COLUMNS=80, which rich would wrap at; igen's consoles read it when first imported.
os.environ["COLUMNS"] = "200"

from _trees import TREES


@pytest.fixture(scope="session")
def paper_dgg():
    return TREES["dgg"]()


@pytest.fixture(scope="session")
def paper_flywheels():
    return TREES["flywheels"]()


@pytest.fixture(scope="session")
def prototype_like():
    return TREES["offset_mass"]()


@pytest.fixture(scope="session", params=sorted(TREES))
def any_tree(request):
    """Each of the three trees in turn: ``(name, tree)``."""
    return request.param, TREES[request.param]()


@pytest.fixture(scope="session", params=["numpy", "compiled"])
def backend(request):
    """Each model backend in turn (``igen_cli.model.backend``): every physics oracle runs on the
    numpy reference and on the compiled production path."""
    from igen_cli.model.backend import BACKENDS, get_backend
    assert request.param in BACKENDS
    return get_backend(request.param)


@pytest.fixture(scope="session", params=["numpy", "compiled", "compiled-generic"])
def law_backend(request):
    """Each implementation of the rendering law in turn: the reference, the compiled production path
    (the kernel generated for the tree, ``compiled.specialise``) and the compiled generic kernel
    (trees the generator does not handle, the compiled integrator's and bench's loop)."""
    from igen_cli.model.backend import LAW_BACKENDS, get_backend
    assert request.param in LAW_BACKENDS
    return get_backend(request.param)


@pytest.fixture(scope="module", autouse=True)
def _frozen_heap():
    """The objects alive when a test file starts (modules, collected tests, earlier fixtures) moved to
    the collector's permanent generation, so that ``gc.collect()`` scans only what came after. The
    bench loop collects once before each run (``bench/loop.py``): in a test process that has imported
    numba, scipy, sympy and the tests that took ~150 ms a run (test_fastloop.py alone in one process:
    93 runs, 13.6 s of its 55 s; 44 s with this). The loop's own collector handling (off while
    ticking, restored after) is unchanged. Cycles that are garbage when a file starts are collected
    first; one frozen earlier that becomes garbage later stays until the worker exits (memory only)."""
    import gc
    gc.collect()
    gc.freeze()
    yield
