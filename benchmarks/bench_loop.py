"""Bench loop timing: 1 kHz in real time on the simulated bench, and the virtual clock's speed.

    python benchmarks/bench_loop.py                 # 60 s real time + the virtual-clock run
    python benchmarks/bench_loop.py --seconds 10 --device prototype
    python benchmarks/bench_loop.py --seconds 0       # the virtual-clock run only

Prints jitter p50/p99/max, overruns and compute per tick (targets: p99 jitter < 200 us, compute
< 300 us per tick), and the virtual-clock speed as a multiple of real time (target >= 20x). Compute
per tick includes the simulated bench (plant RK4 and sensor models), which a hardware run does not
pay. Not a test: figures only.
"""

import argparse
import tempfile
import time

import numpy as np

from machine import describe
from igen_cli.bench.backends import bench_config
from igen_cli.bench.session import run_session
from igen_cli.device import load_device
from igen_cli.sim.motion import AxisSine
from igen_cli.sim.scenario import Scenario


def _stall_floor(seconds=3.0):
    """What the machine itself allows: the longest gaps seen by a bare busy loop reading the clock.
    A gap here (a preempted or descheduled vCPU) is jitter no loop code can remove."""
    clock = time.perf_counter
    gaps = []
    t_end = clock() + seconds
    last = clock()
    while last < t_end:
        now = clock()
        if now - last > 50e-6:
            gaps.append(now - last)
        last = now
    gaps = np.array(gaps) if gaps else np.zeros(1)
    return (f"machine stall floor ({seconds:g} s bare busy loop): {int((gaps > 50e-6).sum())} gaps > 50 us, "
            f"{int((gaps > 1e-3).sum())} > 1 ms, longest {gaps.max() * 1e6:.0f} us")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="real-time run length [60]; 0 skips it")
    ap.add_argument("--device", default="dgg")
    ap.add_argument("--virtual-seconds", type=float, default=10.0, help="virtual-clock run length [10]")
    a = ap.parse_args()
    dev = load_device(a.device)
    print(describe())
    print(_stall_floor())
    cfg = bench_config(dev, "sim")
    motion = AxisSine()   # eq. (9); I_a = the device's own inertia keeps a long run away from divergence
    with tempfile.TemporaryDirectory() as tmp:
        # warm-up (numba kernels from the cache)
        run_session(dev, Scenario().with_(motion=motion, inertia_ratio=1.0, wheel_speed_rpm=0.0, duration_s=0.1), f"{tmp}/w", config=dict(cfg))
        runs = [("real time", True, a.seconds)] if a.seconds > 0 else []
        for name, realtime, seconds in runs + [("virtual", False, a.virtual_seconds)]:
            sc = Scenario().with_(motion=motion, inertia_ratio=1.0, wheel_speed_rpm=0.0, duration_s=seconds)
            r = run_session(dev, sc, f"{tmp}/{name[0]}", config=bench_config(dev, "sim"), realtime=realtime)
            t = r.summary["timing"]
            print(f"{dev.name}, {name} clock, {r.loop.ticks} ticks at {cfg['loop_rate_hz']:.0f} Hz, "
                  f"status {r.loop.status} {r.loop.message}")
            if realtime:
                print(f"  jitter  p50 {t['jitter_p50_us']:7.1f} us  p99 {t['jitter_p99_us']:7.1f} us  "
                      f"max {t['jitter_max_us']:8.1f} us   (target p99 < 200 us)")
                print(f"  overruns {t['overruns']}   scheduler: {t['scheduler']}")
            print(f"  compute p50 {t['compute_p50_us']:7.1f} us  p99 {t['compute_p99_us']:7.1f} us  "
                  f"max {t['compute_max_us']:8.1f} us   (target < 300 us per tick)")
            print(f"  speed {t['speed_x_realtime']:.1f}x real time" + ("   (target >= 20x)" if not realtime else ""))


if __name__ == "__main__":
    main()
