"""igen: design, simulate and drive hand-held inertia generators."""

import time as _time

__version__ = "0.1.0"

STARTED = _time.perf_counter()
"""When igen was first imported: ``igen simulate``'s ``timing.process_s`` counts from here (the
imports of scipy, numba and the CLI, and reading the motion log, which its ``total_s`` leaves out)."""
