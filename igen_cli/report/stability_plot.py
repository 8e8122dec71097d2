"""Heat map of a stability map, one PNG per device (matplotlib object API, no pyplot state).

Rows: the ``--param`` combinations (e.g. the wheel speeds), columns: the inertia ratios. A cell's
colour is the worst status over the seeds (ok < motors-short < rendering-error < rendering-diverged < limit-hit <
any other fault < error), its text the worst in-band error (percent) and, when a run stopped early,
the time it survived. Cells whose declared motors are insufficient along the bench's motion (the
sweep's margins < 1) are hatched.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

STATUS_ORDER = ("ok", "motors-short", "rendering-error", "rendering-diverged", "limit-hit", "fault", "error")
STATUS_COLORS = ("#3a9e4f", "#b5c944", "#f0a030", "#d62728", "#7b2d8e", "#777777", "#111111")


def _rank(status):
    if status in STATUS_ORDER:
        return STATUS_ORDER.index(status)
    return STATUS_ORDER.index("error") if status in ("invalid",) else STATUS_ORDER.index("fault")


def plot_stability(smap, out_dir) -> list:
    """Write ``stability-<device>.png`` for every device of ``smap``; returns the paths."""
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch, Rectangle
    out_dir = Path(out_dir)
    paths = []
    keys = [p.key for p in smap.params]
    for dev in smap.devices:
        rows = [r for r in smap.rows if r["device"] == dev.name]
        combos = []
        for r in rows:
            c = tuple((r.get("params") or {}).get(k) for k in keys)
            if c not in combos:
                combos.append(c)
        ratios = sorted({r["ratio"] for r in rows})
        rank = np.full((len(combos), len(ratios)), np.nan)
        text = [["" for _ in ratios] for _ in combos]
        hatch = np.zeros(rank.shape, bool)
        for i, c in enumerate(combos):
            for j, k in enumerate(ratios):
                cell = [r for r in rows if r["ratio"] == k and tuple((r.get("params") or {}).get(x) for x in keys) == c]
                if not cell:
                    continue
                rank[i, j] = max(_rank(r["status"]) for r in cell)
                errs = [r["in_band_error"] for r in cell if r.get("in_band_error") is not None]
                label = f"{100 * max(errs):.0f}%" if errs else "-"
                short = [r["survived_s"] for r in cell if r.get("survived_s") is not None
                         and r.get("duration_s") and r["survived_s"] < r["duration_s"] - 0.01]
                if short:
                    label += f"\n{min(short):.1f}s"
                text[i][j] = label
                hatch[i, j] = any(r.get("motors_sufficient") is False for r in cell)
        fig = Figure(figsize=(4.2 + 1.0 * len(ratios), 2.2 + 0.7 * len(combos)))
        ax = fig.add_subplot()
        ax.imshow(rank, cmap=ListedColormap(STATUS_COLORS), vmin=-0.5, vmax=len(STATUS_ORDER) - 0.5,
                  aspect="auto", origin="lower")
        for i in range(len(combos)):
            for j in range(len(ratios)):
                ax.text(j, i, text[i][j], ha="center", va="center", fontsize=8, color="white")
                if hatch[i, j]:
                    ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//", edgecolor="black", lw=0))
        ax.set_xticks(range(len(ratios)), [f"{k:g}" for k in ratios])
        ax.set_yticks(range(len(combos)), [", ".join(f"{v:g}" for v in c if v is not None) or "-" for c in combos])
        ax.set_xlabel("I_a / reference inertia")
        ax.set_ylabel(", ".join(keys) or "")
        ax.set_title(f"{dev.name}: bench verdict, worst of seeds {', '.join(map(str, smap.seeds))}\n"
                     "text: worst in-band error, survived time if stopped", fontsize=9)
        handles = [Patch(color=c, label=s) for s, c in zip(STATUS_ORDER, STATUS_COLORS)]
        handles.append(Patch(facecolor="white", edgecolor="black", hatch="//", label="motors insufficient"))
        ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        fig.tight_layout()
        path = out_dir / f"stability-{dev.name}.png"
        fig.savefig(path, dpi=110)
        paths.append(path)
    return paths
