"""PNG plots (matplotlib's object API: a ``Figure`` renders with the Agg canvas by itself, so no
global backend switch and no pyplot state)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..config.units import rad_s_to_rpm


def plot_simulation(result, path):
    """Like the paper's Fig. 3: rendered (eq. 5) against prescribed (eq. 7) torque per axis, plus
    motor speeds and torques."""
    fig = Figure(figsize=(8, 9))
    axes = fig.subplots(3, 1, sharex=True)
    t = result.t
    for k, (axis, color) in enumerate(zip("xyz", ("C0", "C1", "C2"))):
        axes[0].plot(t, result.tau_a[:, k] * 1e3, color=color, label=f"rendered {axis} (eq. 5)")
        axes[0].plot(t, result.tau_des[:, k] * 1e3, color="k", ls="--", lw=0.8,
                     label="prescribed (eq. 7)" if k == 0 else None)
    axes[0].set_ylabel("torque on frame [mN m]")
    axes[0].legend(fontsize=8, ncol=2)
    axes[0].set_title(f"{result.device.name}: rendering {np.diag(result.inertia_a).round(6).tolist()} kg m^2")
    for k, m in enumerate(result.device.tree.motors):
        axes[1].plot(t, rad_s_to_rpm(result.dq[:, k]), label=m)
        axes[2].plot(t, result.tau_m[:, k] * 1e3, label=m)
    axes[1].set_ylabel("motor speed [rpm]")
    axes[2].set_ylabel("motor torque [mN m]")
    axes[2].set_xlabel("t [s]")
    for ax in axes[1:]:
        ax.legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    if result.status != "ok":
        for ax in axes:
            ax.axvline(t[-1], color="r", ls=":")
        axes[0].text(t[-1], 0, f" {result.status}", color="r")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return Path(path)
