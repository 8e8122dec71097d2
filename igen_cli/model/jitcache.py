"""Know, before numba compiles igen's kernels, that it is about to (issue 14, part 2).

Why: the kernels are compiled with ``cache=True``; the first process after ``pip install .`` (or
after ``kernels.py`` changed) compiles them, which took 15-25 s on the project's 2-vCPU VM with
nothing printed: a terminal's progress bar sat at 0.00 s. Later processes load the machine code
from ``__pycache__`` in ~0.3 s. The warm-ups (``FastRenderer.warmup``, ``FastDynamics.warmup``)
run inside :func:`compiling`: when a dispatcher has neither a compiled overload in this process nor
an entry in numba's cache index (or the index is stale), the *reporter* the edge installed
(:func:`set_reporter`; ``igen``'s CLI writes ``compiling igen's kernels, once: ~N s`` to stderr) is
entered around the compilation. Once per process and group of kernels. ``N`` is
:data:`COMPILE_ESTIMATE_S`, measured (``docs/performance.md``), not guessed per call.

The model ring does no I/O and reads no clock: it only decides *whether* and says *what*; the
message and its timing belong to the edge. Without a reporter (the library used from Python)
nothing is said.
"""

from __future__ import annotations

from contextlib import contextmanager, nullcontext

COMPILE_ESTIMATE_S = {"render": 5, "forward": 3, "integrator": 14, "bench": 25, "tree": 4, "bench-tree": 5}
"""Seconds to compile each group of kernels from a cold cache, measured with
``benchmarks/bench_coldstart.py`` on the project's 2-vCPU VM, idle: the renderer's group 8.1 s alone,
10.3 s inside a cold ``igen simulate`` when it held the generic law's entries; since ``render_one``
and ``render_batch`` run the kernel generated for the tree (group ``tree``, once per tree structure,
``compiled.specialise``), the renderer's group is the inverse dynamics (and the generic law's entries
only for a tree the generator does not handle): ``FastRenderer(dgg).warmup()`` cold, load 1.7, 7.0 s
CPU of which the DGG's generated kernel 3.8 s (main's 9.1 s; a second tree's kernel 2.3 s); the forward group 3.1 s; the sweep's and simulate's compiled
integrator 14 s CPU since its law is specialised to the DGG's sizes (7.4 s before; docs/performance.md);
the bench's (the simulated bench, the controller's kernels, the compiled tick and loop) 28 s in a
cold ``igen run`` after a cold ``igen simulate``; the bench's tree kernels generated for a device
(group ``bench-tree``: its forward and inverse dynamics and one-state law,
:mod:`igen_cli.model.compiled.entries`) 3.2 s CPU for the DGG, 5.1 s the prototype, 3.6 s the
flywheels, at load 4-5. Two to three times that under load."""

_announced = set()
_reporter = None


def set_reporter(reporter):
    """``reporter(group, estimate_s)`` -> a context manager entered around a compilation (``None``:
    say nothing). Returns the previous one."""
    global _reporter
    old, _reporter = _reporter, reporter
    return old


def needs_compile(dispatchers, args=None) -> bool:
    """True when calling any of ``dispatchers`` will compile: no overload in this process and no
    usable entry in numba's on-disk index (missing, or written for another source stamp).

    With ``args`` (the call's arguments, one dispatcher): whether *that call* compiles, by its own
    signature. Why: a dispatcher compiles a version per signature, and an index holding another one
    (the integrator's generic version, cached by a prototype run) said "cached" while the DGG's
    sized version compiled for 18 s unannounced."""
    if args is not None:
        (d,) = dispatchers
        try:
            sig = tuple(d.typeof_pyval(a) for a in args)
        except Exception:  # noqa: BLE001 - an argument numba cannot type: asked without it
            return needs_compile(dispatchers)
        if sig in d.overloads:
            return False
        index = _cache_index(d)
        return index is not None and not any(key[0] == sig for key in index)
    for d in dispatchers:
        if getattr(d, "signatures", None):      # compiled or loaded in this process already
            continue
        index = _cache_index(d)
        if index is not None and not index:
            return True
    return False


def _cache_index(dispatcher):
    """numba's on-disk index of ``dispatcher`` (``{}`` when missing, stale or unreadable), or None
    when it has no cache (NUMBA_DISABLE_JIT, a dispatcher without ``cache=True``)."""
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    if cache_file is None:
        return None
    try:
        return cache_file._load_index()   # {} when missing or stale (numba checks the stamp)
    except Exception:  # noqa: BLE001 - an unreadable index means numba will compile
        return {}


@contextmanager
def compiling(dispatchers, group: str, args=None):
    """Around a warm-up of ``dispatchers`` (with ``args``, one call of one dispatcher): the reporter,
    once per group, when they will compile (:func:`needs_compile`)."""
    if _reporter is None or group in _announced or not needs_compile(dispatchers, args):
        yield
        return
    _announced.add(group)
    with _reporter(group, COMPILE_ESTIMATE_S.get(group, 10)) or nullcontext():
        yield


# --------------------------------------------------------------------------------------------------
# the on-disk cache, keyed on every kernel source

import hashlib
import os

PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
"""``igen_cli/``: the sources whose kernels :class:`_KernelSources` caches."""

_roots = [PACKAGE_DIR]
_digests = {}
_installed = False


def sources_digest(root) -> str:
    """SHA-256 over every ``.py`` file under ``root`` (``__pycache__`` left out): its path relative
    to ``root`` and its bytes. Every file, not only those that define kernels: numba freezes the
    module-level constants a kernel reads into its machine code (the bench's block reads
    ``control/sensors.py``'s F/T counts and velocity-observer cut-off, a file without a kernel).
    Once per process and root (~5 ms for igen's package)."""
    if root not in _digests:
        h = hashlib.sha256()
        for d, dirs, files in os.walk(root):
            dirs[:] = sorted(x for x in dirs if x != "__pycache__")
            for name in sorted(files):
                if name.endswith(".py"):
                    path = os.path.join(d, name)
                    with open(path, "rb") as f:
                        h.update(os.path.relpath(path, root).encode() + b"\0" + f.read() + b"\0")
        _digests[root] = h.hexdigest()
    return _digests[root]


def _root_of(py_file):
    path = os.path.abspath(py_file)
    return next((r for r in _roots if path.startswith(r + os.sep)), None)


class _KernelSources:
    """Mixin for numba's source-file cache locators: for a kernel under one of igen's roots, the
    cache's source stamp is numba's (a hash of the defining file) *and* the digest of every source
    of that root (:func:`sources_digest`).

    Why: numba invalidates a cached kernel when its own file changes, not when a kernel it calls
    (and compiles into itself) changes in another file. The bench's compiled block calls the
    controller's tick, the reference step, the observers, the plant, the tree kernels: after an edit
    to ``orbit_hold.py`` a source checkout kept running the old hold inside the cached block, with
    nothing said. With this stamp an edit to any igen source recompiles every igen kernel once
    (the compile notice says so); an installed release is the same for all."""

    @classmethod
    def from_function(cls, py_func, py_file):
        if _root_of(py_file) is None:
            return None
        return super().from_function(py_func, py_file)

    def get_source_stamp(self):
        return super().get_source_stamp(), sources_digest(_root_of(self._py_file))


def install_locator(root=None):
    """Put :class:`_KernelSources` ahead of numba's own locators (once), and add ``root`` (a
    directory) to the sources it keys (igen's package always). Kernels decorated *after* this
    call use it: igen's modules decorate through :func:`njit`."""
    global _installed
    if root is not None:
        root = os.path.abspath(root)
        if root not in _roots:
            _roots.append(root)
    if _installed:
        return
    _installed = True
    from numba.core import caching
    try:        # numba's private API (0.59-0.68): without it, numba's own keys, and a warning
        bases = (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator, caching.UserWideCacheLocator)
        caching.CacheImpl._locator_classes[:0] = [type("Igen" + b.__name__, (_KernelSources, b), {})
                                                  for b in bases]
    except AttributeError as exc:
        import warnings
        warnings.warn(f"igen: numba's cache locators have changed ({exc}); cached kernels are keyed on their "
                      "own file only: after editing igen's sources, delete its __pycache__ *.nbi files",
                      RuntimeWarning, stacklevel=2)


def njit(*args, **kwargs):
    """numba's ``njit``, after :func:`install_locator`: every igen kernel is decorated by this."""
    install_locator()
    from numba import njit as numba_njit
    return numba_njit(*args, **kwargs)
