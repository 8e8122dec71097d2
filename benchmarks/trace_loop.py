"""Where a real-time bench loop's time goes, tick by tick: the diagnosis behind issue 14's fixes.

    python benchmarks/trace_loop.py --seconds 20            # DGG, simulated bench, real clock, Python loop

Runs one real-time session with every stage of the tick time-stamped (IMU read, motor read, F/T
read, controller update, motor write, log append, the callbacks), the sleeps counted, the thread's
CPU time, and the events a stall could come from time-stamped beside them: garbage collections
(``gc.callbacks``) and the log writer's ``fsync`` calls. Prints each stage's p50/p99/max, how many
ticks never slept (a loop that spins whole periods as a ``SCHED_FIFO`` thread runs into the
kernel's RT throttling: look for "sched: RT throttling activated" in ``dmesg``), and every tick over
1 ms with the stage that took the time and the events within 60 ms of it. The wrappers cost ~1 us a
stage. Not a test: figures only. Works on older checkouts too (``PYTHONPATH=old/checkout``).
"""

import argparse
import gc
import os
import tempfile
import time

import numpy as np

import igen_cli.bench.session as session
from igen_cli.bench.spinup import spinup_seconds  # noqa: E402
from igen_cli.bench.backends import bench_config
from igen_cli.device import load_device
from igen_cli.sim.motion import AxisSine
from igen_cli.sim.scenario import Scenario

STAGES = ["imu read", "motor read", "F/T read", "update", "motor write", "log append", "callbacks"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--device", default="dgg")
    a = ap.parse_args()
    dev = load_device(a.device)
    cfg = bench_config(dev, "sim")
    n_max = int((cfg["calibration_s"] + spinup_seconds(dev, 0.0, cfg["spinup_s"])[0] + a.seconds) * cfg["loop_rate_hz"]) + 10
    T = np.zeros((n_max, 9))           # tick start, 7 stage ends, sleeps before the tick
    k_now = [0]
    events = []
    pc = time.perf_counter
    real_sleep, real_fsync = time.sleep, os.fsync

    def sleep(s):
        T[k_now[0], 8] += 1
        real_sleep(s)

    def fsync(fd):
        t0 = pc()
        real_fsync(fd)
        events.append((t0, "fsync", pc() - t0))

    def on_gc(phase, info):
        events.append((pc(), f"gc {phase}", info.get("generation")))

    def stamp(obj, name, col):
        f = getattr(obj, name)

        def g(*args, **kw):
            if col == 1:
                T[k_now[0], 0] = pc()
            r = f(*args, **kw)
            T[k_now[0], col] = pc()
            return r
        setattr(obj, name, g)

    original = session.run_loop
    cpu = {}

    def run_loop(imu, motors, ft, controller, clock, period_s, ticks, log=None, **kw):
        if not clock.realtime:
            return original(imu, motors, ft, controller, clock, period_s, ticks, log, **kw)
        stamp(imu, "read", 1)
        stamp(motors, "read", 2)
        if ft is not None:
            stamp(ft, "read", 3)
        stamp(controller, "update", 4)
        stamp(motors, "write", 5)
        stamp(log, "append", 6)
        inner = kw.get("on_tick")

        def on_tick(k, t, row, timing):
            if inner is not None:
                inner(k, t, row, timing)
            T[k, 7] = pc()
            k_now[0] = k + 1
        kw["on_tick"] = on_tick
        time.sleep, os.fsync = sleep, fsync
        cpu["t0"], cpu["w0"] = time.thread_time(), pc()
        try:
            return original(imu, motors, ft, controller, clock, period_s, ticks, log, **kw)
        finally:
            cpu["t1"], cpu["w1"] = time.thread_time(), pc()
            time.sleep, os.fsync = real_sleep, real_fsync

    session.run_loop = run_loop
    motion = AxisSine()
    with tempfile.TemporaryDirectory() as tmp:
        session.run_session(dev, Scenario().with_(motion=motion, inertia_ratio=1.0, wheel_speed_rpm=0.0, duration_s=0.1),
                            f"{tmp}/w", config=dict(cfg), loop="python")
        gc.callbacks.append(on_gc)
        sc = Scenario().with_(motion=motion, inertia_ratio=1.0, wheel_speed_rpm=0.0, duration_s=a.seconds)
        load0 = os.getloadavg()
        r = session.run_session(dev, sc, f"{tmp}/r", config=bench_config(dev, "sim"), realtime=True, csv=False)
        gc.callbacks.remove(on_gc)
    n = k_now[0]
    T = T[:n]
    t = r.summary["timing"]
    print(f"{dev.name}, {n} ticks, status {r.loop.status}; load {load0[0]:.2f} -> {os.getloadavg()[0]:.2f}; "
          f"{r.loop.scheduler}")
    print(f"summary: compute p50 {t['compute_p50_us']:.1f} p99 {t['compute_p99_us']:.1f} max {t['compute_max_us']:.0f} us, "
          f"jitter max {t['jitter_max_us']:.0f} us, overruns {t['overruns']}")
    wall, busy = cpu["w1"] - cpu["w0"], cpu["t1"] - cpu["t0"]
    print(f"loop thread CPU {busy:.1f} s in {wall:.1f} s wall ({busy / wall:.0%}); ticks that never slept: "
          f"{int((T[:, 8] == 0).sum())} of {n}")
    stage = np.diff(T[:, :8], axis=1) * 1e6
    for i, name in enumerate(STAGES):
        print(f"  {name:<12} p50 {np.percentile(stage[:, i], 50):7.1f}  p99 {np.percentile(stage[:, i], 99):7.1f}  "
              f"max {stage[:, i].max():9.1f} us")
    gcs = [e for e in events if e[1] == "gc start" and T[0, 0] < e[0] < T[-1, 7]]   # not the one before the loop
    fs = np.array([e[2] for e in events if e[1] == "fsync"]) * 1e3
    print(f"garbage collections during the loop: {len(gcs)}; log fsyncs {fs.size}: median {np.median(fs) if fs.size else 0:.2f} "
          f"p99 {np.percentile(fs, 99) if fs.size else 0:.1f} max {fs.max(initial=0):.1f} ms")
    slow = np.flatnonzero((T[:, 7] - T[:, 0]) > 1e-3)
    print(f"ticks over 1 ms (start of the IMU read to the end of the callbacks): {slow.size}")
    for k in slow[:30]:
        i = int(np.argmax(stage[k]))
        near = [f"{e[1]} {1e3 * (e[0] - T[k, 0]):+.1f} ms" for e in events if abs(e[0] - T[k, 0]) < 0.06]
        print(f"  tick {k} (t = {T[k, 0] - T[0, 0]:.3f} s): {1e3 * (T[k, 7] - T[k, 0]):.2f} ms, mostly {STAGES[i]} "
              f"({stage[k, i] / 1e3:.2f} ms); near: {', '.join(near[:4]) or 'nothing'}")


if __name__ == "__main__":
    main()
