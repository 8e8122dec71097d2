"""Say so, once, when igen's numba kernels are about to be compiled (issue 14, part 2).

Why: the kernels are compiled with ``cache=True``; the first process after ``pip install .`` (or
after ``kernels.py`` changed) compiles them, which took 15-25 s on the project's 2-vCPU VM with
nothing printed: a terminal's progress bar sat at 0.00 s. Later processes load the machine code
from ``__pycache__`` in ~0.3 s. :func:`compiling` wraps a warm-up: when a dispatcher has neither a
compiled overload in this process nor an entry in numba's cache index (or the index is stale), it
writes ``compiling igen's kernels, once: ~N s`` to stderr (also when stderr is piped) before, and
the time it took after. Once per process and group of kernels. ``N`` is :data:`COMPILE_ESTIMATE_S`, measured (see
``docs/performance.md``), not guessed per call.

Library code does not print; this is the one exception the issue asks for, and it goes to stderr
only, so ``--json`` on stdout stays clean. ``IGEN_QUIET_COMPILE=1`` silences it.
"""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager

COMPILE_ESTIMATE_S = {"render": 10, "forward": 3}
"""Seconds to compile each group of kernels from a cold cache, measured with
``benchmarks/bench_coldstart.py`` on the project's 2-vCPU VM, idle: the renderer's group 8.1 s alone,
10.3 s inside a cold ``igen simulate``; the forward group 3.1 s. Two to three times that under load."""

_announced = set()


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
    """Around a warm-up of ``dispatchers``: the one-time message on stderr when they compile."""
    if group in _announced or os.environ.get("IGEN_QUIET_COMPILE") or not needs_compile(dispatchers):
        yield
        return
    _announced.add(group)
    est = COMPILE_ESTIMATE_S.get(group, 8)
    _write(f"compiling igen's kernels, once: ~{est} s (later runs load them from the cache)...")
    start = time.perf_counter()
    try:
        yield
    finally:
        _write(f" done in {time.perf_counter() - start:.1f} s\n")


def _write(text):
    try:
        sys.stderr.write(text)
        sys.stderr.flush()
    except (OSError, ValueError):   # a closed stderr must not stop the run
        pass
