"""The figures of ``igen tune --plot`` (matplotlib's object API: no pyplot state, no backend switch)."""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
from matplotlib.figure import Figure

from ..control.loop_design import loop_transfer_function


def plot_tuning(result, out_dir):
    """``bode.png`` (open loops at home), ``step.png`` (closed-loop steps) and, with a rendered-inertia
    response, ``inertia.png`` of an ``igen tune`` result into ``out_dir``; returns the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n = len(result.loops)
    f = np.geomspace(0.1, 0.5 * result.loop_rate_hz, 800)
    fig = Figure(figsize=(8, 7))
    axes = fig.subplots(2, 1, sharex=True)
    fig_s = Figure(figsize=(8, 4))
    ax_s = fig_s.subplots(1, 1)
    for k, (m, lp) in enumerate(result.loops.items()):
        L = loop_transfer_function(lp.gains, lp.discrete)
        z = np.exp(2j * np.pi * f * lp.gains.Ts)
        Lw = L(z)
        axes[0].semilogx(f, 20 * np.log10(np.abs(Lw)), label=m, color=f"C{k}")
        axes[1].semilogx(f, np.degrees(np.unwrap(np.angle(Lw))), color=f"C{k}")
        t = np.arange(0, 0.2, lp.gains.Ts)
        resp = control.step_response(control.feedback(L, 1), T=t)
        ax_s.plot(resp.time * 1e3, np.squeeze(resp.outputs), label=m, color=f"C{k}")
    axes[0].axhline(0, color="k", lw=0.5)
    axes[1].axhline(-180, color="k", lw=0.5)
    axes[0].set_ylabel("|L| [dB]")
    axes[1].set_ylabel("phase L [deg]")
    axes[1].set_xlabel("f [Hz]")
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"{result.device.name}: open loops C P z^-m at home ({n} motors)")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    ax_s.set_xlabel("t [ms]")
    ax_s.set_ylabel("angle / step")
    ax_s.set_title("closed-loop step responses (nominal configuration)")
    ax_s.legend(fontsize=8)
    ax_s.grid(alpha=0.3)
    paths = [out_dir / "bode.png", out_dir / "step.png"]
    fig.tight_layout()
    fig.savefig(paths[0], dpi=110)
    fig_s.tight_layout()
    fig_s.savefig(paths[1], dpi=110)
    ir = result.inertia_response
    if ir is not None:
        fig = Figure(figsize=(8, 4))
        ax = fig.subplots(1, 1)
        ax.loglog(ir.f_hz, np.maximum(ir.error, 1e-6))
        ax.axhline(ir.tolerance, color="r", ls="--", label=f"{ir.tolerance:.0%}")
        if ir.band_hz:
            ax.axvspan(*ir.band_hz, color="g", alpha=0.15, label="within tolerance")
        ax.set_xlabel("f [Hz]")
        ax.set_ylabel("||I(jw) - I_a|| / ||I_a||")
        ax.set_title("rendered inertia: washout x position loops")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3, which="both")
        fig.tight_layout()
        paths.append(out_dir / "inertia.png")
        fig.savefig(paths[-1], dpi=110)
    return paths
