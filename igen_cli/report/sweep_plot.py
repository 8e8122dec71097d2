"""Fig. 4-like PNG of a sweep: peak motor speed and peak motor torque against I_a / basis."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


def plot_sweep(result, path):
    """Two panels like the paper's Fig. 4 ((a) maximum speed, (b) maximum torque), one curve per
    device and motor (and per --param combination). Points that did not complete (singular, solver
    failure, invalid) are drawn as red crosses at their partial peak (or on the axis); points whose
    M12 came within 5x the singularity threshold get a hollow red circle."""
    fig = Figure(figsize=(8, 8.5))
    ax_w, ax_t = fig.subplots(2, 1, sharex=True)
    color = 0
    flagged = False
    thresholds = {id(p.scenario): p.scenario.singularity_threshold for p in result.points if p.scenario}
    for di, dev in enumerate(result.devices):
        combos = result.combos(di)
        for ci, combo in enumerate(combos):
            tag = ", ".join(f"{k}={v:g}" for k, v in combo.items())
            for mi, motor in enumerate(dev.tree.motors):
                label = f"{dev.name} {motor}" + (f" ({tag})" if tag else "")
                style = dict(color=f"C{color % 10}", marker=_MARKERS[di % len(_MARKERS)], ms=4,
                             ls="-" if ci == 0 else "--")
                color += 1
                for ax, metric, scale in ((ax_w, "max_speed_rpm", 1.0), (ax_t, "max_torque_Nm", 1e3)):
                    x, y, status = result.series(di, motor, metric, combo)
                    ok = np.array([s == "ok" for s in status], dtype=bool)
                    yy = np.where(ok, y * scale, np.nan)
                    ax.plot(x, yy, label=label, **style)
                    bad = ~ok
                    if bad.any():
                        flagged = True
                        ax.plot(x[bad], np.nan_to_num(y[bad] * scale), "x", color="r", ms=8, mew=2)
                    near = _near_singular(result, di, combo, thresholds)
                    if near.size:
                        ax.plot(near, np.interp(near, x[ok], yy[ok]) if ok.any() else np.zeros_like(near),
                                "o", mfc="none", mec="r", ms=9)
    basis = f"{result.basis:g} kg m$^2$" if result.basis else "each device's reference inertia"
    ax_w.set_ylabel("maximum motor speed [rpm]")
    ax_t.set_ylabel("maximum motor torque [mN m]")
    ax_t.set_xlabel(f"I_a / I_t  (I_t = {basis})")
    ax_w.set_title("(a) maximum speed")
    ax_t.set_title("(b) maximum torque")
    for ax in (ax_w, ax_t):
        ax.grid(alpha=0.3)
    ax_w.legend(fontsize=7, ncol=2)
    if flagged:
        ax_t.text(0.01, 0.97, "x: point did not complete (singular / solver failure)", color="r",
                  transform=ax_t.transAxes, va="top", fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return Path(path)


def _near_singular(result, di, combo, thresholds):
    """Ratios of ok points whose closest approach to singularity was below 5x the threshold."""
    out = []
    for p, r in zip(result.points, result.results):
        if p.device_index == di and p.params == combo and r.status == "ok" and r.closest_singularity:
            if r.closest_singularity["measure"] < 5 * thresholds.get(id(p.scenario), 0.01):
                out.append(p.ratio)
    return np.array(out)
