"""Capacity or control? The exploratory study behind docs/real-motions.md "Capacity or control"
(issue 10, s5); the figure igen reports is igen_cli.sim.precheck.band_capacity (2 s stretches from
rest, the exact law, the tolerance spent on the band's low end), not these routes.

For each device x motion (tests/_motions.py::vigorous_hand, 120 s, seeds 1-3; never the shared log):

* ``raw``: the full nonlinear law (eq. 8, steering on as --washout auto has it) along the whole
  motion with no washout: what the motion asks with nothing re-homing the motors (drift included);
* ``band``: the same law along the motion's 0.5-5 Hz content alone (the verdict's zero-phase
  band-pass), momentum-matched start, no washout: what rendering the band exactly needs, the
  figure an ideal band-pass washout could not go below;
* ``band90``: the same at 0.9 x I_a (the band rendered 10 % short, the tolerance spent as a uniform
  scale-down); ``band@F`` / ``band90@F``: with a washout at F Hz on every motor (the prototype's exact
  law runs away along the band at 500 rpm, with a 0.05-0.1 Hz washout too);
* :func:`shaped`: the law along a causally high-passed motion, the user's torque at the real one
  (the "band-pass before the law" structure);

Each reports per motor the peak travel (and the travel after a 0.1 Hz zero-phase high-pass of q, the
drift an ideal washout would remove), peak speed, peak torque, and the closest sigma_min/sigma_max.

    python benchmarks/motion_capacity.py [--devices dgg,prototype] [--seeds 1,2,3] [--duration 120]
        [--routes raw,band,band90,band@0.1]
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _motions import vigorous_hand  # noqa: E402

from igen_cli.control.steering import Steering  # noqa: E402
from igen_cli.control.washout_design import limits, matched_start  # noqa: E402
from igen_cli.device import load_device  # noqa: E402
from igen_cli.sim.motion import SampledMotion  # noqa: E402
from igen_cli.sim.scenario import Scenario  # noqa: E402
from igen_cli.sim.simulate import simulate  # noqa: E402
from igen_cli.sim.verdict import band_error  # noqa: E402


def bandpass(t, w, band=(0.5, 5.0)):
    from scipy.signal import butter, sosfiltfilt
    rate = 1.0 / (t[1] - t[0])
    sos = butter(4, band, btype="band", fs=rate, output="sos")
    return sosfiltfilt(sos, w, axis=0, padlen=min(len(t) - 1, int(3 * rate / band[0])))


def highpass(t, x, fc=0.1):
    from scipy.signal import butter, sosfiltfilt
    rate = 1.0 / (t[1] - t[0])
    sos = butter(2, fc, btype="high", fs=rate, output="sos")
    return sosfiltfilt(sos, x, axis=0, padlen=min(len(t) - 1, int(3 * rate / fc)))


def needs(device, r):
    lim = limits(device)
    home = r.q[0]
    out = {}
    for k, m in enumerate(device.tree.motors):
        rng, vmax = lim[m]
        e = {"speed_rpm": float(np.abs(r.dq[:, k]).max() * 30 / math.pi), "limit_rpm": vmax * 30 / math.pi,
             "torque_Nm": float(np.abs(r.tau_m[:, k]).max())}
        if m not in device.tree.wheels:
            e["travel_deg"] = float(np.degrees(np.abs(r.q[:, k] - home[k]).max()))
            e["travel_hp_deg"] = float(np.degrees(np.abs(highpass(r.t, r.q[:, k] - home[k])).max()))
            e["range_deg"] = None if rng is None else math.degrees(rng)
        a = device.actuators.get(m)
        e["torque_limit_Nm"] = getattr(a, "peak_torque_Nm", None)
        out[m] = e
    return out


def run(device, t, w, ratio, label, steering, band_only, washout_hz=None):
    from igen_cli.control.washout import default_washout
    wf = bandpass(t, w) if band_only else w
    motion = SampledMotion(t, wf, source=label)
    sc = Scenario(name=label, motion=motion, inertia_ratio=ratio, duration_s=motion.duration, rate_hz=200.0,
                  rtol=1e-6, atol=1e-8)
    sc = sc.with_(initial_rates_rad_s=matched_start(device, sc))
    t0 = time.process_time()
    wo = None if washout_hz is None else default_washout(device, sc, washout_hz)
    r = simulate(device, sc, steering=steering, washout=wo, reference_samples=0)
    return {"status": r.status, "t_end": float(r.t[-1]), "cpu_s": time.process_time() - t0,
            "min_measure": float(r.measure.min()), "band_err": band_error(r.t, r.tau_a, r.tau_des),
            "motors": needs(device, r)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--devices", default="dgg,prototype")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--rms", default="0.7,1.5")
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--routes", default="raw,band,band90")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    rows = []
    for name in a.devices.split(","):
        dev = load_device(name)
        st = Steering.designed(dev)
        for rms in (float(x) for x in a.rms.split(",")):
            for seed in (int(s) for s in a.seeds.split(",")):
                t, w = vigorous_hand(a.duration, seed=seed, rms_rad_s=rms)
                for route in a.routes.split(","):
                    ratio = 1.5 * (0.9 if "90" in route else 1.0)
                    hz = float(route.split("@")[1]) if "@" in route else None
                    res = run(dev, t, w, ratio, f"{name}-{rms}-{seed}-{route}", st, not route.startswith("raw"), hz)
                    row = {"device": name, "rms": rms, "seed": seed, "route": route, **res}
                    rows.append(row)
                    g = {m: (round(v.get("travel_deg", 0)), round(v.get("travel_hp_deg", 0)), round(v["speed_rpm"]),
                             round(v["torque_Nm"], 3)) for m, v in res["motors"].items()}
                    print(f"{name:9s} rms {rms} seed {seed} {route:6s} {res['status']:8s} "
                          f"mu_min {res['min_measure']:.3f} band {res['band_err']:.3f} cpu {res['cpu_s']:.1f} "
                          f"(travel, travel_hp, rpm, Nm) {g}", flush=True)
    if a.out:
        Path(a.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()


def shaped(device, t, w, ratio, fc, steering, order=2, margin=0.0):
    """The law run along a causally high-passed motion Omega_s = HP(Omega) (Butterworth, ``order``,
    ``fc``), the user's torque evaluated at the real motion: the 'band-pass before the law' structure."""
    from scipy.signal import butter, sosfilt
    from igen_cli.control.washout_design import utilisation
    from igen_cli.model.rendering import desired_torque
    rate = 1.0 / (t[1] - t[0])
    sos = butter(order, fc, btype="high", fs=rate, output="sos")
    ws = sosfilt(sos, w, axis=0)
    real = SampledMotion(t, w, source="real")
    motion = SampledMotion(t, ws, source="shaped")
    sc = Scenario(name="shaped", motion=motion, inertia_ratio=ratio, duration_s=motion.duration, rate_hz=200.0,
                  rtol=1e-6, atol=1e-8)
    r = simulate(device, sc, steering=steering, reference_samples=0)
    from igen_cli.sim.simulate import RenderingLaw
    law = RenderingLaw(device.tree, sc.inertia(device), steering)
    W, DW = real(r.t)
    tau = law.fast.inverse_dynamics_batch(r.q, W, r.dq, DW, r.ddq)
    Ia = sc.inertia(device)
    t7 = np.einsum("ij,tj->ti", Ia, DW) + np.cross(W, np.einsum("ij,tj->ti", Ia, W))
    u = utilisation(r, limits(device), r.q[0], margin)
    return {"status": r.status, "band_err": band_error(r.t, tau[:, :3], t7), "util": u,
            "min_measure": float(r.measure.min()), "motors": needs(device, r)}
