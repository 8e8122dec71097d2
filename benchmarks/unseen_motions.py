"""Issue 10's target on motions no part of igen was tuned to: each built-in device at 1.5 x its
reference inertia, ``igen simulate DEVICE --motion-csv LOG --inertia-ratio 1.5 --washout auto``
and nothing else, the command a user runs (docs/real-motions.md, "The wheel speed (measured)").

The motions are written as igen CSVs from two generators in ``tests/_motions.py``:
``vigorous_hand`` (random sines plus flicks; seed, seconds, rms per axis) and ``hand_with_turns``
(band-limited noise plus a 90 deg turn every 20 s). Per run: status, the design's score at each
wheel speed it designed for (the verdict's worst ratio to its tolerance, <= 1 predicts ok), the
rendered wheel speed, in band 0.5-5 Hz / worst 2 s window / full band, and x real time (wall, CPU).

    python benchmarks/unseen_motions.py [--devices prototype,dgg,flywheels] [--motions NAME,...]
        [--shared] [--out DIR]

``--shared`` adds the shared phone log (``../shared/motions``) when it is there.
"""

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from _motions import hand_with_turns, vigorous_hand, write_igen_csv  # noqa: E402

MOTIONS = {   # name -> (generator, keywords)
    "moderate-120s-s5": (vigorous_hand, dict(duration_s=120, seed=5, rms_rad_s=0.5)),
    "moderate-180s-s3": (vigorous_hand, dict(duration_s=180, seed=3, rms_rad_s=0.5)),
    "brisk-120s-s1": (vigorous_hand, dict(duration_s=120, seed=1, rms_rad_s=0.7)),
    "brisk-120s-s2": (vigorous_hand, dict(duration_s=120, seed=2, rms_rad_s=0.7)),
    "brisk-120s-s3": (vigorous_hand, dict(duration_s=120, seed=3, rms_rad_s=0.7)),
    "brisk-180s-s21": (vigorous_hand, dict(duration_s=180, seed=21, rms_rad_s=0.8)),
    "vigorous-120s-s22": (vigorous_hand, dict(duration_s=120, seed=22, rms_rad_s=1.5)),
    "turns-240s": (hand_with_turns, dict()),
}
SHARED = ROOT.parent / "shared" / "motions" / "iphone-hand-10s-sensorlogger.csv"


def run(device, log, out):
    cmd = [sys.executable, "-c", "from igen_cli.commands.main import cli; cli()", "simulate", device,
           "--motion-csv", str(log), "--inertia-ratio", "1.5", "--washout", "auto", "--out", str(out), "--json"]
    subprocess.run(cmd, capture_output=True, text=True)
    return json.loads((out / "summary.json").read_text())


def row(name, device, s):
    v, wd, t = s.get("verdict") or {}, s.get("washout_design") or {}, s["timing"]
    speeds = wd.get("wheel_speeds") or [{"wheel_speed_rpm": s["scenario"]["wheel_speed_rpm"], "score": wd.get("score"),
                                         "feasible": wd.get("feasible")}]
    said = ", ".join(f"{w['wheel_speed_rpm']:g}: " + (f"{w['score']:.2f}" if w["feasible"] and w["score"] is not None
                                                       else "-") for w in speeds)
    pct = lambda k: f"{100 * v[k]:.1f}" if k in v else "-"   # noqa: E731
    return (f"| {device} | {name} | {s['status']} | {said} | {s['scenario']['wheel_speed_rpm']:g} | "
            f"{pct('in_band_error')} / {pct('worst_window_in_band_error')} / {pct('full_band_error')} | "
            f"{t['x_realtime']:.1f} / {t.get('x_realtime_cpu') or 0:.1f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--devices", default="prototype,dgg,flywheels")
    ap.add_argument("--motions", default=",".join(MOTIONS))
    ap.add_argument("--shared", action="store_true")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    out = a.out or Path(tempfile.mkdtemp(prefix="igen-unseen-"))
    out.mkdir(parents=True, exist_ok=True)
    logs = {}
    for name in a.motions.split(","):
        gen, kw = MOTIONS[name]
        logs[name] = write_igen_csv(out / f"{name}.csv", *gen(**kw))
    if a.shared and SHARED.is_file():
        logs["shared phone log"] = SHARED
    print("| device | motion | status | score per wheel speed (rpm: score) | rendered at (rpm) "
          "| in band / worst window / full band (%) | x real time (wall / CPU) |")
    print("|---|---|---|---|---|---|---|")
    for name, log in logs.items():
        for device in a.devices.split(","):
            s = run(device, log, out / f"{device}-{Path(log).stem}")
            print(row(name, device, s), flush=True)
    print(f"runs in {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
