"""Why ``--washout auto`` runs its trials in one thread: the compiled integrator beside other threads.

    python benchmarks/bench_design_threads.py [--runs 100] [--device prototype] [--log FILE]

Integrates one washout design trial (the shared log, or a synthetic hand motion, at the design's
tolerances) ``--runs`` times in the main thread with the same inputs, the same arrays, while a
second thread runs, in turn: nothing, the same kind of integration, scipy's ``sosfilt``, and scipy's
``sosfiltfilt`` (what the verdict scoring a trial calls). Prints how many runs differ, bit for bit,
from the first. Measured (2 cores shared, load 3-4): 0 of 100-150 beside nothing, ``sosfilt`` or
another integration, 1-3 of 100 beside ``sosfiltfilt`` (then, near gimbal lock, up to 4e-4 rad
apart), and about one parallel design in five with a candidate differing in its 7th digit even with
the scoring kept apart from the integrations. The cause is not found (the inputs are byte-equal and
64-byte aligned; NUMBA_BOUNDSCHECK finds nothing). Until it is, a design run on threads would not be
the serial one bit for bit, so the design stays serial (docs/performance.md).
"""

import argparse
import os
import sys
import threading
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))

from _motions import vigorous_hand  # noqa: E402
from igen_cli.control.steering import Steering  # noqa: E402
from igen_cli.device import load_device  # noqa: E402
from igen_cli.sim import compiled_ode  # noqa: E402
from igen_cli.sim.motion import SampledMotion  # noqa: E402
from igen_cli.sim.scenario import Scenario  # noqa: E402
from igen_cli.sim.simulate import RenderingLaw, output_grid, simulate_trial  # noqa: E402
from igen_cli.sim.washout import default_washout  # noqa: E402

SHARED = Path("/work/shared/motions/iphone-hand-10s-sensorlogger.csv")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--device", default="prototype")
    ap.add_argument("--log", default=str(SHARED) if SHARED.is_file() else None)
    a = ap.parse_args()
    m = SampledMotion.from_csv(a.log) if a.log else SampledMotion(*vigorous_hand(10.0, seed=1, rms_rad_s=0.3))
    sc = Scenario().with_(motion=m, duration_s=m.duration, inertia_ratio=1.5, rtol=1e-3, atol=1e-5, rate_hz=200.0)
    dev = load_device(a.device)
    steer = Steering.designed(dev)
    law = RenderingLaw(dev.tree, sc.inertia(dev), steer)
    wo, other = default_washout(dev, sc, 1.3), default_washout(dev, sc, 0.3)
    packed = compiled_ode.pack_motion(sc.motion)
    y0 = np.concatenate(sc.initial_state(dev.tree))
    grid = output_grid(sc.duration_s, sc.rate_hz)

    def run():
        return compiled_ode.integrate(law.fast, packed, wo, y0, sc.duration_s, sc.rtol, sc.atol,
                                      sc.singularity_threshold, False, grid).Y.copy()

    from scipy.signal import butter, sosfilt, sosfiltfilt
    sos = butter(4, 5.0, fs=200.0, output="sos")
    x = np.random.default_rng(0).normal(size=(2000, 3))
    beside = {"nothing": None,
              "an integration": lambda: simulate_trial(dev, sc, washout=other, steering=steer),
              "sosfilt": lambda: sosfilt(sos, x, axis=0),
              "sosfiltfilt": lambda: sosfiltfilt(sos, x, axis=0, padlen=600)}
    ref = run()
    print(f"{a.device}, {m.duration:.1f} s, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for name, work in beside.items():
        stop = threading.Event()

        def loop():
            while not stop.is_set():
                work()
        th = threading.Thread(target=loop) if work else None
        if th:
            th.start()
        differ = sum(not np.array_equal(run(), ref) for _ in range(a.runs))
        stop.set()
        if th:
            th.join()
        print(f"  beside {name:15s}: {differ} of {a.runs} runs differ from the first")


if __name__ == "__main__":
    main()
