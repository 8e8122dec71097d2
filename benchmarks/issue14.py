"""Issue 14's figures in one run, with the peers (Pinocchio, MuJoCo) where the issue compares them.

    python benchmarks/issue14.py [--skip-sweep] [--skip-coldstart] [--skip-bench] [--bench-seconds S]

Runs, one after the other on this machine (each in its own process, so one's compiled kernels or
imports do not flatter the next):

* ``bench_render.py --quick``: ``FastRenderer.render_one`` (DGG) and ``render_batch`` B=1000 per
  state, with Pinocchio's and MuJoCo's lean one-state cost (skipped with a message when not installed);
* ``bench_coldstart.py``: imports, each kernel group's first call cold and warm, ``igen simulate``
  cold and warm;
* ``bench_sweep_scale.py --no-dask``: a 100-point ``--param`` grid serial and on 2 workers
  (``--full`` of that script is the issue's 1000 points);
* ``bench_bench.py --seconds 20``: the simulated bench on the virtual clock, Python loop and compiled
  loop, x real time on the wall clock and on the CPU (per device; run it under ``taskset -c 1``
  for the issue's one core).

Then the issue's table: figure, today, target, ratio to the peer. Times depend on the machine and
its load (printed); nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def run(script, *args):
    p = subprocess.run([sys.executable, str(HERE / script), *args], capture_output=True, text=True)
    return p.stdout + p.stderr


def grab(text, pattern, default=None):
    m = re.search(pattern, text)
    return float(m.group(1)) if m else default


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-sweep", action="store_true")
    ap.add_argument("--skip-coldstart", action="store_true")
    ap.add_argument("--skip-bench", action="store_true", help="skip the simulated bench (bench_bench.py)")
    ap.add_argument("--bench-seconds", type=float, default=20.0, help="rendering time per bench run [20]")
    args = ap.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"Python {platform.python_version()}, load average {os.getloadavg()[0]:.1f}")
    rows = []
    render = run("bench_render.py", "--quick")
    one = grab(render, r"DGG one state:.*numba ([\d.]+) us")
    batch = grab(render, r"DGG B = 1000:.*numba ([\d.]+) us")
    pin = grab(render, r"DGG one state through Pinocchio: ([\d.]+) us")
    mj = grab(render, r"DGG one state through MuJoCo: ([\d.]+) us")
    peer = lambda v: "" if v is None or one is None else f"{v / one:.1f}x faster than the peer"  # noqa: E731
    rows.append(("render_one, DGG, from Python", f"{one} us", "<= 2 us",
                 "; ".join(x for x in (f"Pinocchio {pin} us: " + peer(pin) if pin else "",
                                       f"MuJoCo {mj} us: " + peer(mj) if mj else "") if x)))
    rows.append(("render_batch B=1000, per state", f"{batch} us", "<= 0.1 us", ""))
    if not args.skip_coldstart:
        cold = run("bench_coldstart.py")
        t_cold = grab(cold, r"simulate \S+, cold cache: ([\d.]+) s")
        t_warm = grab(cold, r"simulate \S+, warm cache: ([\d.]+) s")
        rows.append(("first igen simulate (cold numba cache)", f"{t_cold} s", "<= 3 s or a message",
                     "message: " + ("yes" if "compiling igen's kernels, once" in cold else "NO")))
        rows.append(("igen simulate, warm cache", f"{t_warm} s", "", ""))
    if not args.skip_sweep:
        sweep = run("bench_sweep_scale.py", "--no-dask")
        s1 = grab(sweep, r"serial\s+[\d.]+ s wall\s+([\d.]+) ms/point")
        s2 = grab(sweep, r"local, 2 workers\s+[\d.]+ s wall\s+([\d.]+) ms/point")
        c1 = grab(sweep, r"serial.*?CPU [\d.]+ s = ([\d.]+) ms/point")
        share = grab(sweep, r"serial.*?integrating [\d.]+ s CPU \((\d+)%\)")
        rows.append(("design sweep, per point (1 / 2 workers)", f"{s1} / {s2} ms",
                     "1000 points < 10 s on 2 cores (10 ms/point)",
                     (f"1000 points ~{(s2 or 0):.0f} s; speed-up {s1 / s2:.2f}x" if s1 and s2 else "")
                     + (f"; CPU {c1} ms/point ({share:.0f} % integrating, compiled DOP853)" if c1 else "")))
    if not args.skip_bench:
        bench = run("bench_bench.py", "--seconds", str(args.bench_seconds))
        for name in ("dgg", "prototype", "flywheels"):
            m = re.search(rf"^{name}\s+compiled\s+compiled\s+\S+\s+\d+\s+([\d.]+)\s+[\d.]+\s+([\d.]+)\s+([\d.]+)",
                          bench, re.M)
            p = re.search(rf"^{name}\s+python\s+python\s+\S+\s+\d+\s+([\d.]+)", bench, re.M)
            if m:
                rows.append((f"simulated bench {name}, x real time (wall / CPU)",
                             f"{float(m.group(1)):.0f} / {float(m.group(3)):.0f}x", ">= 100x on one core",
                             f"{float(m.group(2)):.1f} us CPU a tick" + (f"; Python loop {p.group(1)}x" if p else "")))
    print()
    w = max(len(r[0]) for r in rows)
    for name, today, target, note in rows:
        print(f"{name:{w}s}  {today:>14s}  target {target:30s}  {note}")
    print("\nraw output of bench_render.py (summary):")
    print(render[render.find("summary"):] if "summary" in render else render[-1500:])


if __name__ == "__main__":
    main()
