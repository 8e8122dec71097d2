"""A design sweep that scales (issue 14, part 4): wall time of a ``--param`` grid against workers.

    python benchmarks/bench_sweep_scale.py [--wheels N] [--full] [--runs serial,local2,dask1,dask2]
                                           [--repeat R] [--no-dask] [--engine auto|scipy] [--profile]

The grid: DGG, the paper's Fig. 4 scenario (``scenarios/paper-fig4.yaml``: eq. 9 motion, 2.5 s,
DOP853 1e-8/1e-10), 20 ratios (0:9.5:0.5, basis 5.11e-3) x ``N`` wheel speeds from 300 rpm in
50 rpm steps; ``--wheels 5`` (default) is 100 points, ``--full`` is 50 wheel speeds = the issue's
1000 points. Times, in one run: serial (``jobs=1``), the local process pool with 2 workers, and
Dask (``distributed.LocalCluster`` with 1 and 2 single-threaded worker processes; the cluster is
started before the clock and kept over the repeats, so the first repeat includes the workers'
loading of igen and of the compiled kernels, the later ones do not). Each run ``--repeat`` times:
best and median wall; the speed-up is the serial best over the run's best. Every executor must
give the same rows (checked). Nothing is asserted on time.

CPU time is this process's and its joined children's (a busy machine inflates wall time, not CPU
time as much); "integrating" is the points' compiled integration (``compiled_ode.integrate``), the
rest is each point's setup, the evaluation of its output grid (peaks, margins, the proofs of the
checked points) and the executor.

``--profile``: where a point's time goes, serially on 60 points (20 ratios x 300, 1500, 2750 rpm):
the grid's set-up, per point its setup (the law's packed tree for its ``I_a``), the integration,
the evaluation of the output grid (checked and unchecked points apart), the reduction to peaks and
margins, and the CSV row; the pickling a process pool adds per task.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import pickle
import resource
import statistics
import time
from pathlib import Path

from machine import describe

from igen_cli.device import load_device
from igen_cli.sim import compiled_ode
from igen_cli.sim import simulate as simulate_module
from igen_cli.sim import sweep as sweep_module
from igen_cli.sim.compiled_ode import integrate
from igen_cli.sim.scenario import load_scenario
from igen_cli.sim.sweep import frange, parse_param, prepare_sweep, run_sweep, sweep

ROOT = Path(__file__).resolve().parents[1]
RUNS = ("serial", "local2", "dask1", "dask2")
NAMES = {"serial": "serial", "local2": "local, 2 workers", "dask1": "dask, 1 worker", "dask2": "dask, 2 workers"}


def _timed(fn, spent, key=0):
    """``fn`` adding its CPU time to ``spent[key]``."""
    def timed(*a, **k):
        c = time.process_time()
        try:
            return fn(*a, **k)
        finally:
            spent[key] = spent.get(key, 0.0) + time.process_time() - c
    return timed


def cpu():
    """CPU seconds of this process and its finished children (the pool's workers, once joined)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def grid(wheels):
    return (frange(0, 9.5, 0.5), (parse_param(f"wheel_speed_rpm=300:{300 + 50 * (wheels - 1)}:50"),))


def profile(dev, sc):
    """The split of a point's time (serial, 60 points), printed."""
    ratios = frange(0, 9.5, 0.5)
    params = (parse_param("wheel_speed_rpm=300,1500,2750"),)
    sweep([dev], sc, ratios[:2], 5.11e-3, (parse_param("wheel_speed_rpm=300"),), jobs=1)   # load the kernels
    c = time.process_time()
    plan = prepare_sweep([dev], sc, ratios, 5.11e-3, params)
    setup_grid = time.process_time() - c
    n = len(plan.points)
    spent = {}
    orig = (compiled_ode.integrate, simulate_module._evaluate, sweep_module.point_result, sweep_module.run_point)

    def evaluate(*a, **k):
        samples = a[7] if len(a) > 7 else k.get("reference_samples")
        key = "evaluate, unchecked" if samples == 0 else "evaluate, checked"
        c = time.process_time()
        try:
            return orig[1](*a, **k)
        finally:
            spent[key] = spent.get(key, 0.0) + time.process_time() - c
            spent[key + " n"] = spent.get(key + " n", 0) + 1

    compiled_ode.integrate = _timed(orig[0], spent, "integration")
    simulate_module._evaluate = evaluate
    sweep_module.point_result = _timed(orig[2], spent, "peaks and margins")
    sweep_module.run_point = _timed(orig[3], spent, "point")
    try:
        c = time.process_time()
        run_sweep(plan, jobs=1)
        total = time.process_time() - c
    finally:
        compiled_ode.integrate, simulate_module._evaluate, sweep_module.point_result, sweep_module.run_point = orig
    c = time.process_time()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    cols = plan.columns()
    for p, r in zip(plan.points, plan.results):
        row = plan.row(p, r, cols)
        w.writerow([row[k] for k in cols])
    csv_s = time.process_time() - c
    tasks = sweep_module.batches(plan.points)
    c = time.process_time()
    for t in tasks:
        pickle.loads(pickle.dumps(t))
    results = [[(p.index, plan.results[p.index]) for p in t] for t in tasks]
    for r in results:
        pickle.loads(pickle.dumps(r))
    pickle_s = time.process_time() - c
    evals = sum(r.nfev for r in plan.results)
    ev = {k: spent.get(k, 0.0) for k in ("evaluate, checked", "evaluate, unchecked")}
    inner = spent["integration"] + sum(ev.values()) + spent["peaks and margins"]
    parts = [("grid set-up (scenarios / devices per --param value)", setup_grid),
             ("point setup (law, packed tree for I_a, initial measure)", spent["point"] - inner),
             ("integration (compiled DOP853)", spent["integration"]),
             (f"evaluation, {spent.get('evaluate, checked n', 0)} checked points (proofs at 100 samples)",
              ev["evaluate, checked"]),
             (f"evaluation, {spent.get('evaluate, unchecked n', 0)} unchecked points", ev["evaluate, unchecked"]),
             ("peaks and margins (point_result)", spent["peaks and margins"]),
             ("CSV rows", csv_s), ("pickling tasks and results (pool / Dask)", pickle_s)]
    print(f"profile: {n} points serially (20 ratios x 300, 1500, 2750 rpm), {evals / n:.0f} evaluations a point, "
          f"{1e6 * spent['integration'] / evals:.3f} us CPU an evaluation")
    print(f"  {'where':62s} {'CPU s':>7s} {'ms/point':>9s} {'share':>6s}")
    whole = total + setup_grid + csv_s + pickle_s
    for name, s in parts:
        print(f"  {name:62s} {s:7.3f} {1e3 * s / n:9.2f} {s / whole:6.0%}")
    print(f"  {'sweep loop outside the points (executor, streaming)':62s} {total - spent['point']:7.3f} "
          f"{1e3 * (total - spent['point']) / n:9.2f} {(total - spent['point']) / whole:6.0%}")
    us, full = kernel_us(dev, plan.points[len(plan.points) // 2].scenario)
    per = 1e6 * spent['integration'] / evals
    print(f"  of an evaluation's {per:.3f} us: the kernel (kernels._packed_law_rows, one state) {us:.3f} us "
          f"({us / per:.0%}), the integrator's own work and the measure once a step the rest "
          f"(kernels._packed_rows, the kernel with the measure: {full:.3f} us)")
    if spent.get("evaluate, checked n") and spent.get("evaluate, unchecked n"):
        print(f"  evaluation a point: checked {1e3 * ev['evaluate, checked'] / spent['evaluate, checked n']:.2f} ms, "
              f"unchecked {1e3 * ev['evaluate, unchecked'] / spent['evaluate, unchecked n']:.2f} ms")


def kernel_us(dev, sc, calls=200_000):
    """CPU microseconds of one call of the rendering law's kernel on one state (DGG), in a compiled
    loop: ``(law, full)``, ``law`` what the integrator's right-hand side calls (``kernels._packed_law_rows``
    with the DGG's sizes, no measure: the floor of an evaluation), ``full`` the kernel with the measure
    (``kernels._packed_rows``, what the integrator calls once a step and ``render_batch`` per state)."""
    import numpy as np
    from numba import njit

    from igen_cli.model.compiled.kernels import _packed_law_rows, _packed_rows

    @njit(cache=True, _nrt=False)
    def loop(full, ti, tf, buf, N, Q, W, QD, DW, QDD, TM, TD, ME, gram, grad):
        s = 0.0
        for i in range(N):
            Q[0, 0] += 1e-9
            if full:
                _packed_rows(ti, tf, Q, W, QD, DW, buf, QDD, TM, TD, ME, gram, grad)
            else:
                _packed_law_rows(ti, tf, Q, W, QD, DW, buf, QDD, TM, TD, gram, grad, 1)
            s += QDD[0, 0]
        return s

    fast = simulate_module.RenderingLaw(dev.tree, sc.inertia(dev)).fast
    n = dev.tree.n_motors
    q0, dq0 = sc.initial_state(dev.tree)
    w, dw = sc.motion(np.array([0.3]))
    args = (fast._ti, fast._tf, np.zeros_like(fast._buf))
    rows = (q0[None, :].copy(), w.reshape(1, 3).copy(), dq0[None, :].copy(), dw.reshape(1, 3).copy(),
            np.empty((1, n)), np.empty((1, n)), np.empty((1, 3)), np.empty(1), np.empty((1, 6)), np.empty(n))
    out = []
    for full in (False, True):
        loop(full, *args, 10, *rows)
        best = float("inf")
        for _ in range(5):
            c = time.process_time()
            loop(full, *args, calls, *rows)
            best = min(best, time.process_time() - c)
        out.append(1e6 * best / calls)
    return tuple(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wheels", type=int, default=5)
    ap.add_argument("--full", action="store_true", help="50 wheel speeds: the issue's 1000 points")
    ap.add_argument("--runs", default=",".join(RUNS), help=f"which of {','.join(RUNS)} [all]")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each executor: best and median [1]")
    ap.add_argument("--no-dask", action="store_true", help="leave out dask1, dask2")
    ap.add_argument("--profile", action="store_true", help="where a point's time goes (serial, 60 points), only")
    ap.add_argument("--engine", choices=("auto", "scipy"), default="auto",
                    help="scipy: the former path (scipy's DOP853 on batches of 8 ratios at sqrt(8)-scaled "
                         "tolerances) for an A/B on the same machine and load")
    args = ap.parse_args(argv)
    if args.engine == "scipy":
        simulate_module.compiled_applies = lambda scenario, engine="auto": False
    dev = load_device("dgg")
    sc = load_scenario(str(ROOT / "scenarios" / "paper-fig4.yaml"))
    print(f"machine: {describe()}")
    if args.profile:
        profile(dev, sc)
        print(f"machine at the end: {describe()}")
        return
    runs = [r.strip() for r in args.runs.split(",") if r.strip()]
    if bad := [r for r in runs if r not in RUNS]:
        ap.error(f"unknown run {bad[0]!r}; choose from {','.join(RUNS)}")
    if args.no_dask:
        runs = [r for r in runs if not r.startswith("dask")]
    ratios, params = grid(50 if args.full else args.wheels)
    n = len(ratios) * len(params[0].values)
    print(f"sweep of {n} points (dgg, paper-fig4, 20 ratios x {len(params[0].values)} wheel speeds, "
          f"{'scipy batches' if args.engine == 'scipy' else 'compiled DOP853, each point alone'}), "
          f"each run {args.repeat}x (best / median wall); "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start")
    sweep([dev], sc, ratios[:1], 5.11e-3, (parse_param("wheel_speed_rpm=300"),), jobs=1)   # load the kernels
    rows, best, cpu_point = {}, {}, []
    for key in runs:
        name = NAMES[key]
        cluster = None
        if key.startswith("dask"):
            try:
                import distributed
            except ImportError:
                print(f"  {name}: distributed not installed")
                continue
            cluster = distributed.LocalCluster(n_workers=int(key[-1]), threads_per_worker=1, processes=True,
                                               dashboard_address=None)
        walls, cpus = [], []
        try:
            for rep in range(args.repeat):
                spent = {}
                if key == "serial":     # in this process: the integrator's own CPU time, for the shares
                    compiled_ode.integrate = _timed(integrate, spent)
                kw = (dict(jobs=1) if key == "serial" else dict(jobs=2) if key == "local2"
                      else dict(executor="dask", scheduler=cluster.scheduler_address))
                t, c = time.perf_counter(), cpu()
                try:
                    res = sweep([dev], sc, ratios, 5.11e-3, params, **kw)
                finally:
                    compiled_ode.integrate = integrate
                walls.append(time.perf_counter() - t)
                cpus.append(cpu() - c)
                rows[name] = res.rows()
                if rep == 0:
                    first, share = walls[0], spent.get(0, 0.0)
        finally:
            if cluster is not None:
                cluster.close()
        wall, med = min(walls), statistics.median(walls)
        best[key] = wall
        cpu_s = cpus[walls.index(wall)] if not key.startswith("dask") else None
        if cpu_s is not None:
            cpu_point.append(1e3 * cpu_s / n)
        # the first repeat's shares (the integrator's CPU time is measured in this process only)
        shares = (f"; integrating {share:.1f} s CPU ({share / cpus[0]:.0%}), setup, evaluating the output grid "
                  f"and the rest {cpus[0] - share:.1f} s ({(cpus[0] - share) / cpus[0]:.0%})") if share else ""
        cpu_txt = (f"CPU {cpu_s:.1f} s = {1e3 * cpu_s / n:.1f} ms/point" if cpu_s is not None
                   else f"first run {first:.1f} s with the workers' start")
        speed = f", x{best['serial'] / wall:.2f} of serial" if "serial" in best and key != "serial" else ""
        print(f"  {name:22s} {wall:7.1f} s wall  {1e3 * wall / n:6.1f} ms/point  ({cpu_txt}{shares}; "
              f"median {med:.1f} s{speed}; {res.stats['nfev'] / n:.0f} evaluations/point; "
              f"{sum(r.status == 'ok' for r in res.results)} ok)", flush=True)
    if rows:
        first_rows = next(iter(rows.values()))
        print("  same rows on every executor:", all(r == first_rows for r in rows.values()))
    if n == 1000 and ("local2" in best or cpu_point):
        # the target; on a shared machine the wall time says more about the load than the
        # sweep, so also the CPU a point over two cores (what two idle cores would take, + the pool)
        wall2 = f"{best['local2']:.1f} s wall ({'met' if best['local2'] < 10 else 'not met'} at this load)" \
            if "local2" in best else "not run"
        est = f"; CPU {min(cpu_point):.1f} ms a point -> ~{min(cpu_point) / 2:.1f} s on two idle cores" if cpu_point else ""
        print(f"  target: 1000 points < 10 s on 2 cores: local, 2 workers {wall2}{est}")
    print(f"  load average at the end: {os.getloadavg()[0]:.1f}")
    print(f"machine at the end: {describe()}")


if __name__ == "__main__":
    main()
