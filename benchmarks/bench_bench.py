"""The simulated bench on the virtual clock: x real time per device, Python loop vs compiled loop.

    python benchmarks/bench_bench.py                      # dgg, prototype, flywheels, 60 s each
    python benchmarks/bench_bench.py --seconds 20 --devices dgg
    taskset -c 1 python benchmarks/bench_bench.py         # one core (a shared machine: see the load)

For each device and loop (``igen run DEVICE --duration S --loop python|compiled``, eq. 9 motion,
500 rpm, the device's default rendered inertia): the summary's ``timing.speed_x_realtime`` (bench
time over the loop's wall time), the loop's CPU time per tick (``time.process_time`` around the
session's loop, so a busy machine's waiting is left out) and the x real time that CPU time would
give on an idle core (without the garbage collection ``run_loop`` runs before its first tick, as
its wall time), and the compiled block kernel's own CPU time per tick (``block us/tick``:
the compiled loop without Python's work at block ends). Target (issue 14): >= 100x real time on
one core. Prints the machine and its
load average: on a shared machine the wall-clock figures mean little without it. Not a test.
"""

import argparse
import os
import tempfile
import time

from machine import describe
from igen_cli.bench import loop as loop_mod
from igen_cli.bench.session import run_session
from igen_cli.device import load_device
from igen_cli.sim.scenario import Scenario


def _load():
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


class _TimedGC:
    """``gc`` for ``loop.py``, timing its ``collect()``: ``run_loop`` collects once before its first
    tick (outside its wall time); the CPU figure leaves it out too (0.06-0.14 s, i.e. several us a
    tick of a 20 s run)."""

    def __init__(self, gc):
        self._gc, self.cpu_s = gc, 0.0

    def collect(self, *a):
        c0 = time.process_time()
        try:
            return self._gc.collect(*a)
        finally:
            self.cpu_s += time.process_time() - c0

    def __getattr__(self, name):
        return getattr(self._gc, name)


def _timed_run_loop():
    """Wrap ``run_loop`` to add the loop's CPU time (without the collection before its first tick)
    to its result (``cpu_s``)."""
    inner = loop_mod.run_loop
    timed_gc = loop_mod.gc = _TimedGC(loop_mod.gc)

    def run_loop(*a, **kw):
        c0, g0 = time.process_time(), timed_gc.cpu_s
        res = inner(*a, **kw)
        res.cpu_s = time.process_time() - c0 - (timed_gc.cpu_s - g0)
        return res
    return run_loop


def _timed_blocks():
    """Wrap the compiled block kernel to add up its CPU time (this thread) and ticks: the tick's
    compiled part, without Python's work at block ends (packing, the log, the monitor)."""
    from igen_cli.bench import fastloop
    inner = fastloop._run_block
    acc = {"cpu": 0.0, "ticks": 0}

    def run_block(nt, *a):
        c0 = time.thread_time()
        r = inner(nt, *a)
        acc["cpu"] += time.thread_time() - c0
        acc["ticks"] += int(r[0])
        return r
    fastloop._run_block = run_block
    return acc


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="rendering time per run [60]")
    ap.add_argument("--devices", default="dgg,prototype,flywheels")
    a = ap.parse_args()
    import igen_cli.bench.session as session
    session.run_loop = _timed_run_loop()
    blocks = _timed_blocks()
    print(describe())
    print(f"load average before: {_load()}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.devices.split(","):
            dev = load_device(name)
            for loop in ("python", "compiled"):      # warm-up: kernels from the cache (or compiled)
                run_session(dev, Scenario().with_(duration_s=0.05), f"{tmp}/w", loop=loop)
            for loop in ("python", "compiled"):
                blocks.update(cpu=0.0, ticks=0)
                r = run_session(dev, Scenario().with_(duration_s=a.seconds), f"{tmp}/{name}-{loop}", loop=loop)
                t = r.summary["timing"]
                cpu_tick = r.loop.cpu_s / max(r.loop.ticks, 1)
                blk = blocks["cpu"] / blocks["ticks"] * 1e6 if blocks["ticks"] else float("nan")
                rows.append((name, loop, t["loop"], r.loop.status, r.loop.ticks, t["speed_x_realtime"],
                             r.loop.wall_s, cpu_tick * 1e6, r.loop.period_s / cpu_tick, blk, _load()))
    print(f"\n{'device':10} {'loop':9} {'ran':9} {'status':10} {'ticks':>7} {'x real time':>12} {'wall s':>8} "
          f"{'cpu us/tick':>12} {'x rt on cpu':>12} {'block us/tick':>14}  load average")
    for name, loop, ran, status, ticks, speed, wall, cpu_us, cpu_x, blk, load in rows:
        print(f"{name:10} {loop:9} {ran:9} {status:10} {ticks:7d} {speed:12.1f} {wall:8.2f} {cpu_us:12.1f} "
              f"{cpu_x:12.1f} {blk:14.1f}  {load}")
    by = {(r[0], r[1]): r for r in rows}
    for name in a.devices.split(","):
        p, c = by[(name, "python")], by[(name, "compiled")]
        print(f"{name}: compiled / python = {c[5] / p[5]:.1f}x on the wall clock, {p[7] / c[7]:.1f}x in CPU time"
              f"   (target >= 100x real time: {'met' if c[5] >= 100 else 'not met'} on the wall clock here)")


if __name__ == "__main__":
    main()
