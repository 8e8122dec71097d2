"""Time ``igen simulate`` on motion logs, split into what each stage costs.

    python benchmarks/bench_motion.py [--log FILE ...] [--synthetic-s 60] [--ratio K] [--cutoff HZ]

For each log (default: the shared Sensor Logger log, when present, and a synthetic vigorous hand
motion from ``tests/_motions.py``) and each built-in device: read + bad-sample checks, smoothing
(resample, low-pass, quintic interpolant), the integration (DOP853 at the scenario's default
tolerances), and the output grid + proofs (``simulate`` minus the integration). Prints x real time
for the integrator alone and for the whole (read to summary). The numba kernels are compiled and the
imports done before timing (a fresh CLI process pays ~2-4 s of that once).
"""

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))

from _motions import vigorous_hand, write_igen_csv  # noqa: E402
from igen_cli.device import load_device  # noqa: E402
from igen_cli.sim.motion import SampledMotion  # noqa: E402
from igen_cli.sim.motion_checks import check_samples  # noqa: E402
from igen_cli.sim.motion_io import read_log  # noqa: E402
from igen_cli.sim.scenario import Scenario  # noqa: E402
from igen_cli.sim.simulate import simulate  # noqa: E402

SHARED = Path(__file__).resolve().parents[1] / ".." / ".." / "shared" / "motions" / "iphone-hand-10s-sensorlogger.csv"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--log", action="append", default=[])
    ap.add_argument("--synthetic-s", type=float, default=60.0)
    ap.add_argument("--ratio", type=float, default=None, help="inertia ratio (default: the scenario's I_a)")
    ap.add_argument("--cutoff", type=float, default=None)
    ap.add_argument("--devices", default="flywheels,prototype,dgg")
    a = ap.parse_args()
    logs = list(a.log)
    for p in (SHARED, Path("/work/shared/motions/iphone-hand-10s-sensorlogger.csv")):
        if not a.log and p.is_file():
            logs.append(str(p))
            break
    tmp = tempfile.mkdtemp()
    if a.synthetic_s > 0:
        logs.append(str(write_igen_csv(Path(tmp) / f"vigorous-{a.synthetic_s:g}s.csv", *vigorous_hand(a.synthetic_s))))
    SampledMotion.from_csv(logs[0])             # imports, numba cache
    for name in a.devices.split(","):           # the rendering kernels' compile / cache load, once per process
        simulate(load_device(name), Scenario().with_(duration_s=0.01))
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for path in logs:
        t0 = time.perf_counter()
        log = read_log(path)
        t1 = time.perf_counter()
        t, w, issues = check_samples(log.t, log.omega, log.lines, log.source)
        t2 = time.perf_counter()
        m = SampledMotion(t, w, source=path, cutoff_hz=a.cutoff)
        t3 = time.perf_counter()
        print(f"\n{Path(path).name}: {m.duration:.1f} s, {m.samples} samples at {m.grid_rate_hz:.0f} Hz, "
              f"{len(issues)} issues; read {t1 - t0:.3f} s, checks {t2 - t1:.3f} s, smoothing {t3 - t2:.3f} s "
              f"(cut-off {m.cutoff_hz:g} Hz)")
        for name in a.devices.split(","):
            dev = load_device(name)
            sc = Scenario().with_(name=Path(path).stem, motion=m, duration_s=m.duration, inertia_ratio=a.ratio)
            s0 = time.perf_counter()
            r = simulate(dev, sc)
            total = time.perf_counter() - s0
            integ = r.stats["compute_s"]
            done = float(r.t[-1])
            print(f"  {name:10s} {r.status:8s} {done:6.2f} s rendered; integrate {integ:6.3f} s "
                  f"({r.stats['nfev'] / max(done, 1e-9):5.0f} evaluations per s of motion), output grid + proofs "
                  f"{total - integ:5.3f} s; x real time: integrator {done / integ:5.1f}, whole "
                  f"{done / (total + t3 - t0):5.1f}")


if __name__ == "__main__":
    main()
