"""Where the first ``igen simulate`` after ``pip install .`` spends its time (issue 14, part 2).

Each measurement is a fresh process with ``NUMBA_CACHE_DIR`` pointing at a new empty directory
(cold: numba compiles) or at the one the cold run filled (warm: numba loads machine code), so the
checkout's own ``__pycache__`` is neither used nor disturbed:

* imports: ``import igen_cli.commands.main`` (what every command pays), with the heaviest
  libraries from ``python -X importtime``;
* each kernel group's first call (``FastRenderer.warmup``, ``FastDynamics.warmup``): the figures
  behind ``jitcache.COMPILE_ESTIMATE_S``;
* the whole ``igen simulate dgg`` (the paper's Fig. 3 scenario) end to end, cold then warm.

    python benchmarks/bench_coldstart.py [--device dgg]

Prints a table; asserts nothing (times depend on the machine and its load).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time

GROUP = """
import time, numpy as np
from igen_cli.device import load_device
from igen_cli.model.fast import FastRenderer, FastDynamics
tree = load_device({dev!r}).tree
t = time.perf_counter(); FastRenderer(tree, np.eye(3) * 5e-3, threshold=None).warmup(); a = time.perf_counter() - t
t = time.perf_counter(); FastDynamics(tree).warmup(); b = time.perf_counter() - t
print(f"render {{a:.3f}} forward {{b:.3f}}")
"""


def _run(cmd, cache, quiet=True):
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    if quiet:
        env["IGEN_QUIET_COMPILE"] = "1"
    t = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    return time.perf_counter() - t, p


def imports(cache):
    _, p = _run([sys.executable, "-X", "importtime", "-c",
                     "import igen_cli.commands.main, igen_cli.commands.simulate"], cache)
    rows = []
    for line in p.stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \|(\s*)(\S+)", line)
        if m:
            rows.append((int(m.group(2)) / 1e6, len(m.group(3)), m.group(4)))
    total = next((t for t, _, name in rows if name == "igen_cli.commands.main"), 0.0) \
        + next((t for t, _, name in rows if name == "igen_cli.commands.simulate"), 0.0)
    top = {}
    for t, _, name in rows:
        root = name.split(".")[0]
        if root in ("scipy", "numba", "matplotlib", "control", "rich", "click", "numpy", "yaml", "pandas"):
            top[root] = max(top.get(root, 0.0), t)
    return total, top


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="dgg")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as cold, tempfile.TemporaryDirectory() as cold2, \
            tempfile.TemporaryDirectory() as out:
        code = GROUP.format(dev=args.device)
        _, p = _run([sys.executable, "-c", code], cold)
        groups_cold = p.stdout.strip() or p.stderr[-400:]
        _, p = _run([sys.executable, "-c", code], cold)
        groups_warm = p.stdout.strip() or p.stderr[-400:]
        imp_total, imp_top = imports(cold)
        sim = ["igen", "simulate", args.device, "--out", out, "--json"]
        t_cold, p_cold = _run(sim, cold2, quiet=False)
        t_warm, p_warm = _run(sim, cold2, quiet=False)
    load = os.getloadavg()[0]
    print(f"cold start of igen ({args.device}); load average {load:.1f} on {os.cpu_count()} CPUs")
    print(f"  import igen_cli.commands.main + .simulate: {imp_total:.2f} s; of which "
          + ", ".join(f"{k} {v:.2f} s" for k, v in sorted(imp_top.items(), key=lambda kv: -kv[1])))
    print(f"  first call of the kernel groups, cold cache: {groups_cold}")
    print(f"  first call of the kernel groups, warm cache: {groups_warm}")
    print(f"  igen simulate {args.device}, cold cache: {t_cold:.2f} s (exit {p_cold.returncode})")
    print(f"  igen simulate {args.device}, warm cache: {t_warm:.2f} s (exit {p_warm.returncode})")
    msg = [ln for ln in p_cold.stderr.splitlines() if "compiling igen" in ln]
    print(f"  stderr of the cold run (piped): {msg[0] if msg else '(no compile message)'}")
    again = [ln for ln in p_warm.stderr.splitlines() if "compiling igen" in ln]
    print(f"  stderr of the warm run: {again[0] if again else '(no compile message)'}")


if __name__ == "__main__":
    main()
