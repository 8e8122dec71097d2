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

COMPILE_ESTIMATE_S = {"render": 5, "forward": 3, "integrator": 14, "bench": 25, "tree": 4}
"""Seconds to compile each group of kernels from a cold cache, measured with
``benchmarks/bench_coldstart.py`` on the project's 2-vCPU VM, idle: the renderer's group 8.1 s alone,
10.3 s inside a cold ``igen simulate`` when it held the generic law's entries; since ``render_one``
and ``render_batch`` run the kernel generated for the tree (group ``tree``, once per tree structure,
``compiled.specialise``), the renderer's group is the inverse dynamics (and the generic law's entries
only for a tree the generator does not handle): ``FastRenderer(dgg).warmup()`` cold, load 1.7, 7.0 s
CPU of which the DGG's generated kernel 3.8 s (main's 9.1 s; a second tree's kernel 2.3 s); the forward group 3.1 s; the sweep's and simulate's compiled
integrator 14 s CPU since its law is specialised to the DGG's sizes (7.4 s before; docs/performance.md);
the bench's (the simulated bench, the controller's kernels, the compiled tick and loop) 28 s in a
cold ``igen run`` after a cold ``igen simulate``. Two to three times that under load."""

_announced = set()
_reporter = None


def set_reporter(reporter):
    """``reporter(group, estimate_s)`` -> a context manager entered around a compilation (``None``:
    say nothing). Returns the previous one."""
    global _reporter
    old, _reporter = _reporter, reporter
    return old


def needs_compile(dispatchers) -> bool:
    """True when calling any of ``dispatchers`` will compile: no overload in this process and no
    usable entry in numba's on-disk index (missing, or written for another source stamp)."""
    for d in dispatchers:
        if getattr(d, "signatures", None):      # compiled or loaded in this process already
            continue
        cache = getattr(d, "_cache", None)
        cache_file = getattr(cache, "_cache_file", None)
        if cache_file is None:                  # NUMBA_DISABLE_JIT, or a dispatcher without cache
            continue
        try:
            index = cache_file._load_index()   # {} when missing or stale (numba checks the stamp)
        except Exception:  # noqa: BLE001 - an unreadable index means numba will compile
            index = {}
        if not index:
            return True
    return False


@contextmanager
def compiling(dispatchers, group: str):
    """Around a warm-up of ``dispatchers``: the reporter, once per group, when they will compile."""
    if _reporter is None or group in _announced or not needs_compile(dispatchers):
        yield
        return
    _announced.add(group)
    with _reporter(group, COMPILE_ESTIMATE_S.get(group, 10)) or nullcontext():
        yield
