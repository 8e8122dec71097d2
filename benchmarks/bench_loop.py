"""Bench loop timing: 1 kHz in real time on the simulated bench, beside a bare paced loop, and the
virtual clock's speed.

    python benchmarks/bench_loop.py                 # 60 s real time (+ 60 s bare) + the virtual-clock run
    python benchmarks/bench_loop.py --seconds 20 --device prototype
    python benchmarks/bench_loop.py --seconds 20 --panel    # with igen run's live panel (off-screen terminal)
    python benchmarks/bench_loop.py --seconds 0       # the virtual-clock run only

Prints, for the real-time run and for a **bare paced loop** of the same length run just before it
(the same ``run_loop``, clock, pacing, scheduler and garbage-collector handling, with a tick that
does nothing: what the machine itself allows), compute per tick p50/p99/max, jitter p99/max,
overruns, and stall events (ticks that started more than 1 ms late), with the load average before
and after. Targets (issue 14): compute p99 <= 150 us, 0 overruns in 60 s on an idle machine. The
overruns the bare loop shows too are the machine's (a descheduled vCPU), not the loop's. Compute
per tick includes the simulated bench (plant RK4 and sensor models), which a hardware run does not
pay: the ``controller`` line splits it into the controller's ``update`` (what a hardware run pays,
besides its backends' I/O) and the rest (the simulated backends' reads and write, the watchdog),
timed per tick by a probe around ``update`` (~0.2 us, counted in the controller's part).

The ``cpu`` line is load-proof(er): the same session's Python loop on the virtual clock (no sleep,
no spin), ``--cpu-seconds`` of bench time, the loop thread's CPU time per tick
(``time.thread_time``), and the controller's part of it. Not a test: figures only.
"""

import argparse
import io
import os
import sys
import tempfile
import time

import numpy as np

from machine import describe

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from _loops import NullBench  # noqa: E402
from igen_cli.bench.spinup import spinup_seconds  # noqa: E402
from igen_cli.bench.backends import bench_config
from igen_cli.bench.log import read_log_dict
from igen_cli.bench.loop import RealClock, run_loop
from igen_cli.bench.session import run_session
from igen_cli.device import load_device
from igen_cli.sim.motion import AxisSine
from igen_cli.sim.scenario import Scenario


def _stall_floor(seconds=3.0):
    """What the machine itself allows an ordinary process: the longest gaps seen by a bare busy loop
    reading the clock (no real-time scheduling)."""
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
    return (f"machine stall floor ({seconds:g} s bare busy loop, ordinary scheduling): {int((gaps > 50e-6).sum())} "
            f"gaps > 50 us, {int((gaps > 1e-3).sum())} > 1 ms, longest {gaps.max() * 1e6:.0f} us")


def bare_paced_loop(seconds, rate_hz):
    """``(LoopResult, stall events)`` of ``run_loop`` at ``rate_hz`` for ``seconds`` on the real
    clock with an empty tick; stall events = ticks that started more than 1 ms late."""
    nothing = NullBench()
    late = [0]

    def on_tick(k, t, row, timing):
        if timing[0] > 1000.0:
            late[0] += 1
    res = run_loop(nothing, nothing, None, nothing, RealClock(), 1.0 / rate_hz, int(round(seconds * rate_hz)),
                   on_tick=on_tick)
    return res, late[0]


class _ControllerProbe:
    """Times ``update`` of the loop's controller every tick (``run_session``'s ``_Looped``):
    wall (``perf_counter``) and thread CPU (``thread_time``) per call, in order."""

    def __init__(self):
        import igen_cli.bench.session as session
        self.cls = getattr(session, "_Looped", None) or session._WithTruth     # main before the compiled step
        self.wall, self.cpu = [], []

    def __enter__(self):
        inner = self.cls.update
        wall, cpu, pc, tt = self.wall, self.cpu, time.perf_counter, time.thread_time

        def update(obj, t, imu, state, ft):
            c0, w0 = tt(), pc()
            r = inner(obj, t, imu, state, ft)
            w1, c1 = pc(), tt()
            wall.append(w1 - w0)
            cpu.append(c1 - c0)
            return r
        self._inner = inner
        self.cls.update = update
        return self

    def __exit__(self, *exc):
        self.cls.update = self._inner


def _split(compute_us, ctrl_s):
    """``controller p50/p99 | sim bench p50/p99`` (us) of a run's ticks."""
    n = min(compute_us.size, ctrl_s.size)
    ctrl = ctrl_s[-n:] * 1e6            # the probe also saw the warm-up's none: the run's last n calls
    rest = compute_us[-n:] - ctrl
    p = np.percentile
    return (f"controller update p50 {p(ctrl, 50):6.1f} p99 {p(ctrl, 99):6.1f} us | simulated backends + watchdog "
            f"p50 {p(rest, 50):6.1f} p99 {p(rest, 99):6.1f} us")


def _load():
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _row(name, timing, ticks, events, load0, load1, scheduler=None):
    t = timing
    return (f"  {name:<18} {ticks:6d} ticks  compute p50 {t['compute_p50_us']:6.1f} p99 {t['compute_p99_us']:6.1f} "
            f"max {t['compute_max_us']:8.1f} us | jitter p99 {t['jitter_p99_us']:7.1f} max {t['jitter_max_us']:8.1f} us"
            f" | overruns {t['overruns']:4d}, stalls > 1 ms {events:3d} | load {load0} -> {load1}"
            + (f" | {scheduler}" if scheduler else ""))


class _Panel:
    """``igen run``'s live panel on an off-screen terminal (``--panel``): its refresh thread and
    the per-tick callback, as on a TTY."""

    def __init__(self, dev):
        import igen_cli.commands.run as run_cmd
        from rich.console import Console
        self._mod = run_cmd
        self._saved = run_cmd.console
        run_cmd.console = Console(file=io.StringIO(), force_terminal=True, width=120)
        self.panel = run_cmd._Live(True, dev)

    def __enter__(self):
        self.panel.__enter__()
        return self.panel

    def __exit__(self, *exc):
        self.panel.__exit__(*exc)
        self._mod.console = self._saved


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="real-time run length [60]; 0 skips it")
    ap.add_argument("--bare-seconds", type=float, default=None,
                    help="bare paced loop length [the real-time run's, calibration and spin-up included]; 0 skips it")
    ap.add_argument("--device", default="dgg")
    ap.add_argument("--virtual-seconds", type=float, default=10.0, help="virtual-clock run length [10]")
    ap.add_argument("--panel", action="store_true", help="run the real-time session with igen run's live panel")
    ap.add_argument("--cpu-seconds", type=float, default=10.0,
                    help="bench seconds of the Python loop on the virtual clock for the CPU-time figure [10]; 0 skips it")
    a = ap.parse_args()
    dev = load_device(a.device)
    print(describe())
    print(_stall_floor())
    cfg = bench_config(dev, "sim")
    rate = cfg["loop_rate_hz"]
    motion = AxisSine()   # eq. (9); I_a = the device's own inertia keeps a long run away from divergence
    with tempfile.TemporaryDirectory() as tmp:
        # warm-up (numba kernels from the cache)
        run_session(dev, Scenario().with_(motion=motion, inertia_ratio=1.0, wheel_speed_rpm=0.0, duration_s=0.1),
                    f"{tmp}/w", config=dict(cfg))
        if a.seconds > 0:
            run_s = cfg["calibration_s"] + spinup_seconds(dev, 0.0, cfg["spinup_s"])[0] + a.seconds    # the session's ticks
            bare_s = run_s if a.bare_seconds is None else a.bare_seconds
            print(f"real time at {rate:.0f} Hz ({dev.name}{', live panel' if a.panel else ''}); "
                  "stalls = ticks starting > 1 ms late")
            if bare_s > 0:
                l0 = _load()
                b, events = bare_paced_loop(bare_s, rate)
                print(_row("bare paced loop", b.timing, b.ticks, events, l0, _load(), b.scheduler))
            sc = Scenario().with_(motion=motion, inertia_ratio=1.0, wheel_speed_rpm=0.0, duration_s=a.seconds)
            l0 = _load()
            with _ControllerProbe() as probe:
                if a.panel:
                    with _Panel(dev) as panel:
                        r = run_session(dev, sc, f"{tmp}/r", config=bench_config(dev, "sim"), realtime=True,
                                        csv=False, on_tick=panel.on_tick)
                else:
                    r = run_session(dev, sc, f"{tmp}/r", config=bench_config(dev, "sim"), realtime=True, csv=False)
            l1 = _load()
            d = read_log_dict(r.out_dir / "log")
            events = int((d["jitter_us"] > 1000).sum())
            print(_row("bench loop", r.summary["timing"], r.loop.ticks, events, l0, l1, r.loop.scheduler)
                  + f" | status {r.loop.status} {r.loop.message}")
            print("    of which " + _split(d["compute_us"], np.array(probe.wall)))
        if a.cpu_seconds > 0:
            sc = Scenario().with_(motion=motion, inertia_ratio=1.0, wheel_speed_rpm=0.0, duration_s=a.cpu_seconds)
            l0 = _load()
            import igen_cli.bench.session as session
            inner, spent = session.run_loop, []

            def timed_loop(*args, **kw):            # the loop's thread CPU, not the bench's build or summary
                c0 = time.thread_time()
                try:
                    return inner(*args, **kw)
                finally:
                    spent.append(time.thread_time() - c0)
            session.run_loop = timed_loop
            try:
                with _ControllerProbe() as probe:
                    r = run_session(dev, sc, f"{tmp}/c", config=bench_config(dev, "sim"), loop="python", csv=False)
            finally:
                session.run_loop = inner
            n = r.loop.ticks
            ctrl = np.array(probe.cpu[-n:])
            d = read_log_dict(r.out_dir / "log")
            print(f"  cpu (Python loop, virtual clock, {n} ticks): loop thread CPU {spent[0] / n * 1e6:.1f} us a tick, "
                  f"of which controller update {ctrl.mean() * 1e6:.1f} (p50 {np.percentile(ctrl, 50) * 1e6:.1f}), "
                  f"simulated bench + loop {(spent[0] / n - ctrl.mean()) * 1e6:.1f} | load {l0} -> {_load()}")
            print("    wall, the same ticks: compute p50 {:.1f} p99 {:.1f} us, of which {}".format(
                np.percentile(d["compute_us"], 50), np.percentile(d["compute_us"], 99),
                _split(d["compute_us"], np.array(probe.wall))))
        sc = Scenario().with_(motion=motion, inertia_ratio=1.0, wheel_speed_rpm=0.0, duration_s=a.virtual_seconds)
        r = run_session(dev, sc, f"{tmp}/v", config=bench_config(dev, "sim"), csv=False)
        t = r.summary["timing"]
        print(f"{dev.name}, virtual clock ({t['loop']} loop), {r.loop.ticks} ticks, status {r.loop.status}: "
              f"compute p50 {t['compute_p50_us']:.1f} us, speed {t['speed_x_realtime']:.1f}x real time")


if __name__ == "__main__":
    main()
