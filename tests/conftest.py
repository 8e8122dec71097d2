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


# --------------------------------------------------------------------------------------------------
# A cold numba cache (CI: a fresh clone compiles every kernel) under pytest-xdist: the kernels nearly
# every test needs (the compiled integrator in its DGG-sized and generic versions, the compiled bench
# block and controller, the built-in devices' generated tree kernels) are compiled once, shared out
# between the workers, before the first test. Without it both workers met them in their first tests
# at the same time and each compiled them: 87 s CPU of the suite's 378 s of compiling twice
# (measured, 2 cores; compiled_ode.run 4 times for its 2 versions, the bench block twice). Each
# worker claims the next task nobody took (a file created exclusively), then waits until every task
# is done, and the later calls load the machine code from numba's on-disk cache. The tasks are
# ordinary short runs of igen (nothing of a test's is skipped: a test still compiles, or loads, what
# it calls). Only for a whole-suite run under xdist on a cold cache: one file, a warm cache or one
# process compile as before; IGEN_TEST_WARMUP=0 turns it off.

WARMUP_MIN_ITEMS = 300
"""Fewer collected tests than this (a file or a few): no shared warm-up."""
WARMUP_TIMEOUT_S = 900.0
"""How long a worker waits for the other workers' tasks (a busy 2-core VM: ~120 s)."""


def _warm_simulate(name, tmp):
    from igen_cli.device import load_device
    from igen_cli.sim.scenario import Scenario
    from igen_cli.sim.simulate import simulate
    simulate(load_device(name), Scenario(duration_s=0.05))


def _warm_bench(name, tmp):
    from igen_cli.bench.session import run_session
    from igen_cli.device import load_device
    from igen_cli.sim.scenario import Scenario
    run_session(load_device(name), Scenario().with_(duration_s=0.05), tmp / name, csv=False)


WARMUP_TASKS = (("simulate-dgg", _warm_simulate, "dgg"), ("bench-dgg", _warm_bench, "dgg"),
                ("simulate-prototype", _warm_simulate, "prototype"), ("bench-prototype", _warm_bench, "prototype"),
                ("bench-flywheels", _warm_bench, "flywheels"), ("simulate-flywheels", _warm_simulate, "flywheels"))
"""``(name, function, device)``, the dearest first (single process, cold: 35, 55, 17, 10, 8, 3 s)."""


def _cold_cache():
    from igen_cli.bench import fastloop
    from igen_cli.model import jitcache
    from igen_cli.sim import compiled_ode
    return jitcache.needs_compile((compiled_ode.run, fastloop._run_block))


@pytest.fixture(scope="session", autouse=True)
def _kernels_compiled_once_between_the_workers(request, tmp_path_factory):
    if (int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) < 2 or os.environ.get("IGEN_TEST_WARMUP") == "0"
            or len(request.session.items) < WARMUP_MIN_ITEMS or not _cold_cache()):
        return
    import time

    from igen_cli.model import jitcache
    shared = tmp_path_factory.getbasetemp().parent / "kernel-warmup"      # one directory for the run's workers
    shared.mkdir(exist_ok=True)
    mine = tmp_path_factory.mktemp("warmup")
    reporter = jitcache.set_reporter(None)         # no compile notice on a worker's stderr
    try:
        for name, task, device in WARMUP_TASKS:
            try:
                os.close(os.open(shared / f"{name}.claimed", os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            except FileExistsError:
                continue                           # another worker's
            try:
                task(device, mine)
            except Exception as e:  # noqa: BLE001 - the tests that call the same code fail on it
                import warnings
                warnings.warn(f"kernel warm-up {name}: {e!r}", stacklevel=1)
            finally:
                (shared / f"{name}.done").touch()
    finally:
        jitcache.set_reporter(reporter)
    deadline = time.monotonic() + WARMUP_TIMEOUT_S
    while (not all((shared / f"{name}.done").exists() for name, *_ in WARMUP_TASKS)
           and time.monotonic() < deadline):
        time.sleep(0.2)
