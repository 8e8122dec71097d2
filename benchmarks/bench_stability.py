"""The stability map of the built-in devices (issue 9): simulated-bench runs judged by the verdict.

    python benchmarks/bench_stability.py                      # short: 10 s per point, seed 0
    python benchmarks/bench_stability.py --duration 600 --seeds 0,1,2   # the real study
    python benchmarks/bench_stability.py --devices prototype --rpm 2000 --ratios 1.5 --motion-csv LOG

Prints one table per device (rows: wheel speed, columns: inertia ratio; cell: status, in-band
error, survived time, and `*` where the declared motors are insufficient along the bench's motion),
then writes stability.csv, summary.json and the heat maps to --out (the same as
`igen sweep DEVICE --bench ...`). Not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SHORT = {"ok": "ok", "motors-short": "SHORT", "rendering-error": "REND", "rendering-diverged": "DIV", "limit-hit": "LIM"}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--devices", default="flywheels,prototype,dgg")
    ap.add_argument("--rpm", default="0,500,1000,2000")
    ap.add_argument("--ratios", default="0.5,1,1.5,2,2.5")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--motion-csv", default=None)
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--out", default="igen-stability")
    a = ap.parse_args(argv)

    from igen_cli.bench.stability import stability_map
    from igen_cli.report.outputs import write_stability
    from igen_cli.device import load_device
    from igen_cli.report.stability_plot import plot_stability
    from igen_cli.sim.motion import SampledMotion
    from igen_cli.sim.scenario import Scenario
    from igen_cli.sim.sweep import parse_param

    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    sc = Scenario().with_(duration_s=a.duration)
    if a.motion_csv:
        sc = sc.with_(motion=SampledMotion.from_csv(a.motion_csv), name=Path(a.motion_csv).stem)
    devs = [load_device(d) for d in a.devices.split(",")]
    ratios = [float(r) for r in a.ratios.split(",")]
    seeds = [int(s) for s in a.seeds.split(",")]
    t0 = time.perf_counter()
    smap = stability_map(devs, sc, ratios, (parse_param(f"wheel_speed_rpm={a.rpm}"),), seeds, jobs=a.jobs)
    wall = time.perf_counter() - t0
    out = Path(a.out)
    summary = write_stability(smap, out)
    plot_stability(smap, out)
    print(f"# {len(smap.rows)} runs of {a.duration:g} s ({sc.name}), seeds {a.seeds}, {wall:.0f} s wall\n")
    for dev in devs:
        print(f"## {dev.name}  (cell: status in-band%/full% [survived s] ; * = motors insufficient, m = min margin)")
        print("| rpm \\ k | " + " | ".join(f"{k:g}" for k in ratios) + " |")
        print("|---" * (len(ratios) + 1) + "|")
        for rpm in [float(x) for x in a.rpm.split(",")]:
            cells = []
            for k in ratios:
                rows = [r for r in smap.rows if r["device"] == dev.name and r["ratio"] == k
                        and r["params"].get("wheel_speed_rpm") == rpm]
                parts = []
                for r in rows:
                    s = SHORT.get(r["status"], r["status"])
                    e = (f" {100 * r['in_band_error']:.0f}/{100 * r['full_band_error']:.0f}"
                         if r.get("in_band_error") is not None else "")
                    surv = (f" [{r['survived_s']:.1f}s]" if r.get("survived_s") is not None
                            and r["survived_s"] < a.duration - 0.01 else "")
                    star = "*" if r.get("motors_sufficient") is False else ""
                    m = f" m{r['min_margin']:.2f}" if r.get("min_margin") is not None else ""
                    parts.append(f"{star}{s}{e}{surv}{m}")
                cells.append("; ".join(parts))
            print(f"| {rpm:g} | " + " | ".join(cells) + " |")
        print()
    print(f"motors vs verdict: {summary['motors_vs_verdict']}")
    print(f"wrote {out / 'stability.csv'} and the heat maps in {out}")


if __name__ == "__main__":
    main()
