"""Time the paper's Fig. 3 scenario per device, and the same computation through Pinocchio.

    python benchmarks/bench_simulate.py [--repeat 3] [--no-peer]

igen: ``simulate()`` (numba kernel in the integrator's right-hand side; compile excluded, it is done
once and cached). Peer: the same scipy DOP853 integration at the same tolerances, whose right-hand
side solves eq. (8) through Pinocchio's Python bindings (``peers.PinocchioLaw``, written lean).
Prints compute seconds (median), right-hand-side evaluations, and the ratio.
"""

import argparse
import os
import platform
import statistics
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, os.path.dirname(__file__))

from igen_cli.device import load_device  # noqa: E402
from igen_cli.sim.scenario import Scenario  # noqa: E402
from igen_cli.sim.simulate import simulate  # noqa: E402


def machine():
    cpu = "unknown"
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{platform.platform()}, {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def peer_run(device, scenario):
    from peers import PinocchioLaw
    tree = device.tree
    n = tree.n_motors
    law = PinocchioLaw(tree, scenario.inertia(device))
    q0, dq0 = scenario.initial_state(tree)

    def rhs(t, y):
        w, dw = scenario.motion(t)
        return np.concatenate([y[n:], law(y[:n], w, y[n:], dw)])

    start = time.perf_counter()
    sol = solve_ivp(rhs, (0, scenario.duration_s), np.concatenate([q0, dq0]), method=scenario.method,
                    rtol=scenario.rtol, atol=scenario.atol, dense_output=True)
    return time.perf_counter() - start, sol.nfev, sol


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-peer", action="store_true")
    args = ap.parse_args()
    print(machine())
    scenario = Scenario()
    print(f"scenario: paper Fig. 3, {scenario.duration_s} s, DOP853 rtol {scenario.rtol} atol {scenario.atol}")
    for name in ("dgg", "flywheels", "prototype"):
        dev = load_device(name)
        simulate(dev, scenario.with_(duration_s=0.01))      # compile / load the kernel cache
        runs = [simulate(dev, scenario) for _ in range(args.repeat)]
        igen_s = statistics.median(r.stats["compute_s"] for r in runs)
        line = f"{name:10s} igen {igen_s * 1e3:8.1f} ms  ({runs[0].stats['nfev']} rhs evals)"
        if not args.no_peer:
            try:
                peer_s, nfev, sol = peer_run(dev, scenario)
                t = runs[0].t
                dq_err = np.abs(sol.sol(t)[dev.tree.n_motors:].T - runs[0].dq).max()
                line += (f" | pinocchio {peer_s * 1e3:8.1f} ms ({nfev} evals) | ratio {peer_s / igen_s:5.1f}x"
                         f" | max|dq_igen - dq_pin| {dq_err:.2e} rad/s")
            except ImportError:
                line += " | pinocchio not installed"
        print(line, flush=True)


if __name__ == "__main__":
    main()
