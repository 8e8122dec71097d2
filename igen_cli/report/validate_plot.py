"""The Fig. 7-style figure of ``igen validate``: prescribed (eq. 7), model (eq. 5) and measured (F/T)
torque per axis, and the spectrum of the model error. matplotlib's object API (a ``Figure`` of its
own, no pyplot state), so it is safe in any process."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_validation(v, path, title=None):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 10))
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 1)
    t = v.t
    for k, a in enumerate("xyz"):
        ax = axes[k]
        ax.plot(t, v.tau_prescribed[:, k] * 1e3, color="k", ls="--", lw=0.8, label="prescribed (eq. 7)")
        ax.plot(t, v.tau_model[:, k] * 1e3, color="C0", label="model (eq. 5)")
        ax.plot(t, v.tau_measured[:, k] * 1e3, color="C3", lw=0.8, label="measured (F/T)")
        ax.set_ylabel(f"tau_{a} [mN m]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, ncol=3)
    axes[2].set_xlabel("t [s]")
    fr = v.summary["frame"]
    axes[0].set_title(title or f"{v.device.name}: model vs measured, relative rms error "
                               f"{fr['raw']['relative_rms_error']:.3g} (band {fr['band']['relative_rms_error']:.3g})")
    ax = axes[3]
    f = v.spectrum_hz
    for k, a in enumerate("xyz"):
        ax.semilogy(f[1:], np.sqrt(v.error_psd[1:, k]) * 1e3, label=f"error {a}")
    ax.set_xlim(0, min(f[-1], 3 * v.summary["reconstruction"]["cutoff_hz"]))
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("error ASD [mN m / sqrt(Hz)]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return Path(path)
