"""A design sweep that scales (issue 14, part 4): wall time of a ``--param`` grid against workers.

    python benchmarks/bench_sweep_scale.py [--wheels N] [--full] [--no-dask] [--engine auto|scipy]

The grid: DGG, the paper's Fig. 4 scenario (``scenarios/paper-fig4.yaml``: eq. 9 motion, 2.5 s,
DOP853 1e-8/1e-10), 20 ratios (0:9.5:0.5, basis 5.11e-3) x ``N`` wheel speeds from 300 rpm in
50 rpm steps; ``--wheels 5`` (default) is 100 points, ``--full`` is 50 wheel speeds = the issue's
1000 points (run on the process pool only). Times, in one run: serial (``jobs=1``), the local
process pool with 2 workers, and Dask (``distributed.LocalCluster`` with 1 and 2 single-threaded
worker processes). Every executor must give the same rows (checked). Nothing is asserted on time.
CPU time is this process's and its joined children's (a busy machine inflates wall time, not CPU
time as much); "integrating" is the points' integration time (``compute_s``), the rest is each
point's evaluation of its output grid (peaks, residuals), setup and the executor.
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from pathlib import Path

from igen_cli.device import load_device
from igen_cli.sim import compiled_ode
from igen_cli.sim.compiled_ode import integrate
from igen_cli.sim.scenario import load_scenario
from igen_cli.sim.sweep import frange, parse_param, sweep

ROOT = Path(__file__).resolve().parents[1]


def _timed(fn, spent):
    def timed(*a, **k):
        c = time.process_time()
        try:
            return fn(*a, **k)
        finally:
            spent[0] += time.process_time() - c
    return timed


def cpu():
    """CPU seconds of this process and its finished children (the pool's workers, once joined)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def grid(wheels):
    return (frange(0, 9.5, 0.5), (parse_param(f"wheel_speed_rpm=300:{300 + 50 * (wheels - 1)}:50"),))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wheels", type=int, default=5)
    ap.add_argument("--full", action="store_true", help="50 wheel speeds: 1000 points, 2 local workers only")
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--engine", choices=("auto", "scipy"), default="auto",
                    help="scipy: the former path (scipy's DOP853 on batches of 8 ratios at sqrt(8)-scaled "
                         "tolerances) for an A/B on the same machine and load")
    args = ap.parse_args(argv)
    if args.engine == "scipy":
        from igen_cli.sim import simulate as simulate_module
        simulate_module.compiled_applies = lambda scenario, engine="auto": False
    dev = load_device("dgg")
    sc = load_scenario(str(ROOT / "scenarios" / "paper-fig4.yaml"))
    ratios, params = grid(50 if args.full else args.wheels)
    n = len(ratios) * len(params[0].values)
    print(f"sweep of {n} points (dgg, paper-fig4, 20 ratios x {len(params[0].values)} wheel speeds, "
          f"{'scipy batches' if args.engine == 'scipy' else 'compiled DOP853, each point alone'}); "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start")
    runs = [("local, 2 workers", dict(jobs=2))] if args.full else [("serial", dict(jobs=1)),
                                                                    ("local, 2 workers", dict(jobs=2))]
    rows = {}
    for name, kw in runs:
        spent = [0.0]
        if kw.get("jobs") == 1:       # in this process: the integrator's own CPU time, for the shares
            compiled_ode.integrate = _timed(integrate, spent)
        t, c = time.perf_counter(), cpu()
        try:
            res = sweep([dev], sc, ratios, 5.11e-3, params, **kw)
        finally:
            compiled_ode.integrate = integrate
        wall, cpu_s = time.perf_counter() - t, cpu() - c
        rows[name] = res.rows()
        share = (f"; integrating {spent[0]:.1f} s CPU ({spent[0] / cpu_s:.0%}), evaluating the output grid and the "
                 f"rest {cpu_s - spent[0]:.1f} s ({(cpu_s - spent[0]) / cpu_s:.0%})") if spent[0] else ""
        print(f"  {name:22s} {wall:7.1f} s wall  {1e3 * wall / n:6.1f} ms/point  (CPU {cpu_s:.1f} s = "
              f"{1e3 * cpu_s / n:.1f} ms/point{share}; {res.stats['nfev'] / n:.0f} evaluations/point; "
              f"{sum(r.status == 'ok' for r in res.results)} ok)", flush=True)
    if not args.no_dask and not args.full:
        try:
            import distributed
        except ImportError:
            print("  dask: distributed not installed")
        else:
            for workers in (1, 2):
                with distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                              dashboard_address=None) as cluster:
                    t = time.perf_counter()
                    res = sweep([dev], sc, ratios, 5.11e-3, params, executor="dask",
                                scheduler=cluster.scheduler_address)
                    wall = time.perf_counter() - t
                name = f"dask, {workers} worker{'s' if workers > 1 else ''}"
                rows[name] = res.rows()
                print(f"  {name:22s} {wall:7.1f} s wall  {1e3 * wall / n:6.1f} ms/point "
                      "(workers load the compiled kernels from the cache)", flush=True)
    first = next(iter(rows.values()))
    print("  same rows on every executor:", all(r == first for r in rows.values()))
    print(f"  load average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
