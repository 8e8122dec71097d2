"""Would a better linear washout render what the second-order one cannot? (issue 10; the study
behind docs/real-motions.md, "Capacity or control", the causal-filter bound.)

One gimbal of a device with its wheels at rest, linearised at home: the exact law (eq. 8) moves
it by ``x(t) = K_k theta(t)``, ``K = M12^+ (I_a - M11)`` and ``theta`` the integral of Omega. A
washout ``x_w = x - g * x`` (``g`` causal: the part returned home) leaves the gimbal's own torque
short by ``M12[:, k] (x_ddot - x_w_ddot)``; the figure is that shortfall's 0.5-5 Hz content relative
to the gimbal's own (its *share* of the verdict's in-band error, not the verdict itself). Three
washouts, each the best that keeps ``max |x_w|`` inside the gimbal's range:

* ``order 2``: the family igen designs, ``s^2 / (s^2 + 2 zeta w_c s + w_c^2)``, over 40 cutoffs
  (0.02-2 Hz) and 7 damping ratios (0.2-2), chosen for the motion itself;
* ``FIR in-sample``: the causal FIR ``g`` of ``--memory`` seconds that minimises
  ``|in-band shortfall|^2 + lambda |x_w|^2`` on the motion itself, lambda scanned, the best of those
  inside the range: a filter of 400 free taps fitted to *this* recording (it fits the realisation;
  an rms penalty, so not the exact optimum under the peak constraint: on seed 1 it is worse than the
  second-order filter);
* ``FIR fitted on seed j``: the same filter fitted on another motion of the same generator, applied
  to this one (what such a filter keeps on a motion it was not fitted to).

    python benchmarks/washout_headroom.py [--device prototype] [--gimbal gimbal2] [--seeds 1,2,3]
        [--rms 0.7] [--duration 120] [--memory 8]

Prints one row per motion. Figures on the project's machine (prototype, gimbal2, 60 deg, 0.7 rad/s,
120 s, memory 8 s) are in docs/real-motions.md.
"""

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.linalg import solve, toeplitz
from scipy.signal import bilinear, butter, lfilter, sosfiltfilt

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _motions import vigorous_hand  # noqa: E402

from igen_cli.control.washout_design import limits  # noqa: E402
from igen_cli.device import load_device  # noqa: E402
from igen_cli.model import dynamics  # noqa: E402
from igen_cli.sim.motion import SampledMotion  # noqa: E402
from igen_cli.sim.verdict import WASHOUT_BAND_HZ  # noqa: E402

FS = 50.0          # Hz: the study's grid (the band ends at 5 Hz)


class Motion:
    """One motion's gimbal angle under the exact law and the FIR's operators on it."""

    def __init__(self, t, omega, K_k, taps):
        m = SampledMotion(t, omega)
        tt = np.arange(0.0, m.duration, 1.0 / FS)
        x = (np.cumsum(np.asarray(m(tt)[0]), 0) / FS) @ K_k
        self.x = x - x[0]
        self.sos = butter(4, WASHOUT_BAND_HZ, btype="band", fs=FS, output="sos")
        self.X = toeplitz(self.x, np.r_[self.x[0], np.zeros(taps - 1)])       # X g = g * x (causal)
        self.Y = self.band(self.d2(self.X))                                  # Y g = the in-band shortfall
        self.y = self.band(self.d2(self.x))

    def d2(self, v):
        return np.gradient(np.gradient(v, 1.0 / FS, axis=0), 1.0 / FS, axis=0)

    def band(self, v):
        return sosfiltfilt(self.sos, v, axis=0)

    def share(self, xw):
        """The in-band shortfall of washed-out angle ``xw``, relative to the exact law's."""
        return float(np.linalg.norm(self.band(self.d2(xw)) - self.y) / np.linalg.norm(self.y))

    def fir(self, lam):
        """The FIR ``g`` minimising ``|Y g|^2 + lam' |x - X g|^2`` (``lam`` relative to the two norms)."""
        w = lam * (np.linalg.norm(self.y) / np.linalg.norm(self.x)) ** 2
        return solve(self.Y.T @ self.Y + w * (self.X.T @ self.X), w * (self.X.T @ self.x), assume_a="pos")

    def with_fir(self, g):
        return float(np.linalg.norm(self.Y @ g) / np.linalg.norm(self.y)), float(np.abs(self.x - self.X @ g).max())


def order2(mo, rng):
    best = (np.inf, None)
    for fc in np.geomspace(0.02, 2.0, 40):
        for z in (0.2, 0.35, 0.5, 0.707, 1.0, 1.4, 2.0):
            wc = 2 * np.pi * fc
            b, a = bilinear([1.0, 0.0, 0.0], [1.0, 2 * z * wc, wc * wc], FS)
            xw = lfilter(b, a, mo.x)
            if np.abs(xw).max() <= rng:
                best = min(best, (mo.share(xw), (float(fc), z)))
    return best


def best_fir(mo, filters, rng):
    """The best share among ``filters`` that keep this motion inside ``rng`` (None if none does)."""
    ok = [e for e, peak in (mo.with_fir(g) for g in filters) if peak <= rng]
    return min(ok) if ok else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="prototype")
    ap.add_argument("--gimbal", default="gimbal2")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--rms", type=float, default=0.7)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--ratio", type=float, default=1.5)
    ap.add_argument("--memory", type=float, default=8.0, help="FIR memory in s")
    a = ap.parse_args()
    dev = load_device(a.device)
    tree = dev.tree
    k = tree.motors.index(a.gimbal)
    rng = limits(dev)[a.gimbal][0]
    M = dynamics.mass_matrix(tree, np.zeros(len(tree.motors)))
    K = np.linalg.pinv(M[:3, 3:]) @ (a.ratio * np.asarray(dev.reference_inertia, float) - M[:3, :3])
    seeds = [int(s) for s in a.seeds.split(",")]
    taps = int(a.memory * FS)
    motions = {s: Motion(*vigorous_hand(duration_s=a.duration, seed=s, rms_rad_s=a.rms), K[k], taps) for s in seeds}
    lams = np.geomspace(1.0, 3000.0, 30)
    filters = {s: [mo.fir(lam) for lam in lams] for s, mo in motions.items()}
    print(f"{a.device} {a.gimbal} (range {np.degrees(rng):.0f} deg), wheels at rest, {a.ratio:g} x, "
          f"vigorous_hand({a.duration:g} s, rms {a.rms:g} rad/s); in-band shortfall share, best inside the range")
    print(f"{'seed':>4} {'exact peak deg':>14} {'order 2':>8} {'(f_c, zeta)':>14} {'FIR in-sample':>13}  FIR fitted on")
    for s, mo in motions.items():
        e2, how = order2(mo, rng)
        own = best_fir(mo, filters[s], rng)
        other = ", ".join(f"seed {j}: {best_fir(mo, filters[j], rng) or float('nan'):.3f}" for j in seeds if j != s)
        print(f"{s:>4} {np.degrees(np.abs(mo.x).max()):14.0f} {e2:8.3f} {str(how and (round(how[0], 3), how[1])):>14} "
              f"{own if own is not None else float('nan'):13.3f}  {other}")


if __name__ == "__main__":
    main()
