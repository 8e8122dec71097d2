"""Time the paper's Fig. 4 sweep (21 ratios x 2 devices: dgg, flywheels) and compare with a peer.

    python benchmarks/bench_sweep.py [--quick] [--peer-points N]

Prints, for the Fig. 4 grid (scenarios/paper-fig4.yaml, ratios 0:10:0.5, basis 5.11e-3):

1. igen sweep serial (jobs=1) and on a local process pool (jobs=2, 'all cores' here);
2. the path igen sweep used before batching: one simulate() per point, serial (igen sweep now
   integrates up to 8 ratios of a device together, igen_cli.sim.simulate.simulate_batch);
3. the "established multibody engine" peer: the same points one by one through Pinocchio (crba and
   nonLinearEffects on a free-flyer model, eq. 8 solved per rhs call, scipy DOP853 at the same
   tolerances), for a few points, extrapolated to the 42 (said so in the output).

Figures go to stdout; nothing is asserted (benchmarks are not tests). The machine is shared with
other work: compare figures from the same run only.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from igen_cli.config.units import rad_s_to_rpm
from igen_cli.device import load_device
from igen_cli.sim.scenario import load_scenario
from igen_cli.sim.sweep import frange, sweep

ROOT = Path(__file__).resolve().parents[1]
BASIS = 5.11e-3
sys.path.insert(0, str(ROOT / "benchmarks"))


# --- the Pinocchio peer ---------------------------------------------------------------------------

def pinocchio_point(tree, scenario, Ia):
    """One point through Pinocchio (peers.PinocchioLaw: crba + nonLinearEffects, eq. 8 solved
    per rhs call), scipy DOP853 at the scenario's tolerances; returns (peak speeds rpm, nfev)."""
    from peers import PinocchioLaw
    peer = PinocchioLaw(tree, Ia)
    n = tree.n_motors
    motion = scenario.motion

    def rhs(t, y):
        w, dw = motion(t)
        return np.concatenate([y[n:], peer(y[:n], w, y[n:], dw)])

    q0, dq0 = scenario.initial_state(tree)
    t_eval = np.arange(0.0, scenario.duration_s + 1e-12, 1.0 / scenario.rate_hz)
    sol = solve_ivp(rhs, (0, scenario.duration_s), np.concatenate([q0, dq0]), method=scenario.method,
                    rtol=scenario.rtol, atol=scenario.atol, t_eval=t_eval)
    return rad_s_to_rpm(np.abs(sol.y[n:]).max(axis=1)), sol.nfev


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="ratios 0:10:2.5 instead of 0:10:0.5")
    ap.add_argument("--peer-points", type=int, default=3, help="points per device through Pinocchio")
    args = ap.parse_args()
    scenario = load_scenario(ROOT / "scenarios" / "paper-fig4.yaml")
    ratios = frange(0, 10, 2.5 if args.quick else 0.5)
    devices = [load_device("dgg"), load_device("flywheels")]
    npts = len(ratios) * len(devices)
    sweep(devices, scenario.with_(duration_s=0.05), (1.0,), basis=BASIS, jobs=1)   # load kernels
    print(f"Fig. 4 grid: {len(ratios)} ratios x {len(devices)} devices = {npts} points, "
          f"{scenario.duration_s} s each, DOP853 rtol {scenario.rtol:g} atol {scenario.atol:g}")

    results = {}
    for jobs in (1, 2):
        t0 = time.perf_counter()
        res = sweep(devices, scenario, ratios, basis=BASIS, jobs=jobs)
        wall = time.perf_counter() - t0
        results[jobs] = res
        print(f"igen sweep --jobs {jobs}: {wall:7.2f} s wall  ({res.stats['cpu_s']:.2f} s integrating, "
              f"{res.stats['nfev']} rhs calls, {res.message or 'all ok'})")
    assert results[1].rows() == results[2].rows()

    from igen_cli.sim.sweep import make_points, run_point
    t0 = time.perf_counter()
    worst = 0.0
    for p in make_points(devices, scenario, ratios, basis=BASIS):
        ref = results[1].results[p.index]
        one = run_point(p.device, p.scenario)
        for m, v in one.motors.items():
            worst = max(worst, abs(v["max_speed_rpm"] - ref.motors[m]["max_speed_rpm"]) / max(v["max_speed_rpm"], 1e-9))
    wall_p = time.perf_counter() - t0
    print(f"one simulate() per point, serial (the path before batching): {wall_p:7.2f} s wall; "
          f"peak speeds agree with the batched sweep to {worst:.1e} relative")

    try:
        import pinocchio  # noqa: F401
    except ImportError:
        print("pinocchio not installed: peer skipped")
        return
    picks = np.linspace(0, len(ratios) - 1, max(1, min(args.peer_points, len(ratios)))).round().astype(int)
    total_pin, worst = 0.0, 0.0
    per_device = []
    for di, dev in enumerate(devices):
        t0 = time.perf_counter()
        for j in picks:
            r = ratios[j]
            peaks, _ = pinocchio_point(dev.tree, scenario, r * BASIS * np.eye(3))
            ref = np.array([results[1].series(di, m, "max_speed_rpm")[1][j] for m in dev.tree.motors])
            worst = max(worst, float(np.max(np.abs(peaks - ref) / np.maximum(ref, 1e-9))))
        per = (time.perf_counter() - t0) / len(picks)
        per_device.append(per)
        total_pin += per * len(ratios)
        print(f"pinocchio peer, {dev.name}: {per:.2f} s per point ({len(picks)} points measured: ratios "
              f"{[ratios[j] for j in picks]})")
    print(f"pinocchio peer, all {npts} points one by one: ~{total_pin:.1f} s (EXTRAPOLATED from the "
          f"measured points per device); peak speeds agree with igen to {worst:.1e} relative")
    best = min(s.stats["wall_s"] for s in results.values())
    print(f"ratio peer / igen sweep (default pool): {total_pin / results[2].stats['wall_s']:.1f}x; "
          f"peer / fastest measured igen path: {total_pin / best:.1f}x")


if __name__ == "__main__":
    main()
