"""Plots of a sweep's table (experiments/batch/sweep.py): each plotted metric against the axis for
one axis, a heatmap over the two axes of a two-axis grid (a scatter coloured by the metric
for drawn points), the metric against each axis for more.  Only complete points are drawn."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import pyplot, write_figure

#: the metrics plotted (summary phase keys; the last phase's when there are several)
PLOTTED = ("mean_forward_speed", "cost_of_transport")


def _file_name(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in text).strip("_")


def plot_names(sweep) -> list[str]:
    """The files write_sweep_plots may write (moved to previous/ before a rerun)."""
    axes = [a for a in sweep.axes]
    out = []
    for m in PLOTTED:
        if len(axes) == 2:
            out.append(f"{m}_map.png")
        else:
            out += [f"{m}_vs_{_file_name(a.name)}.png" for a in axes]
    return out


def _numeric(values: list) -> np.ndarray | None:
    try:
        return np.array([float(v) for v in values])
    except (TypeError, ValueError):
        return None


def write_sweep_plots(sweep, cols: list[str], rows: list[list], out_dir: Path) -> list[Path]:
    plt = pyplot()
    out_dir = Path(out_dir)
    status = cols.index("status")
    done = [r for r in rows if r[status] == "complete"]
    if not done:
        return []
    axis_cols = [cols.index(c) for c in cols[2:2 + len(sweep.axes)]]
    paths: list[Path] = []
    for metric in PLOTTED:
        found = [i for i, c in enumerate(cols) if c.split(" [")[0].split(".")[-1] == metric]
        if not found:
            continue
        mi = found[-1]  # the last phase's
        y = np.array([float(r[mi]) if r[mi] != "" else np.nan for r in done])
        label = cols[mi]
        basis_col = cols[mi].split(" [")[0] + "_basis"   # cost_of_transport: electrical or mechanical
        if basis_col in cols:
            bases = sorted({r[cols.index(basis_col)] for r in done} - {""})
            if len(bases) > 1:  # points with and without servos: two quantities, not one curve
                continue
            label += f" ({bases[0]})" if bases else ""
        if len(sweep.axes) == 2:
            x0, x1 = (_numeric([r[c] for r in done]) for c in axis_cols)
            if x0 is None or x1 is None:
                continue
            fig, ax = plt.subplots(figsize=(6, 4.5))
            u0, u1 = np.unique(x0), np.unique(x1)
            if sweep.method == "grid" and len(u0) * len(u1) == len(done):
                grid = np.full((len(u1), len(u0)), np.nan)
                for a, b, v in zip(x0, x1, y):
                    grid[np.searchsorted(u1, b), np.searchsorted(u0, a)] = v
                im = ax.pcolormesh(_edges(u0), _edges(u1), grid, shading="flat", cmap="viridis")
            else:
                im = ax.scatter(x0, x1, c=y, cmap="viridis", s=30)
            fig.colorbar(im, ax=ax, label=label)
            ax.set_xlabel(cols[axis_cols[0]])
            ax.set_ylabel(cols[axis_cols[1]])
            ax.set_title(f"{sweep.name}: {metric}", fontsize=9)
            paths.append(write_figure(fig, out_dir / f"{metric}_map.png"))
            continue
        for a, c in zip(sweep.axes, axis_cols):
            x = _numeric([r[c] for r in done])
            if x is None:
                continue
            fig, ax = plt.subplots(figsize=(6, 4))
            if len(sweep.axes) == 1:
                order = np.argsort(x)
                ax.plot(x[order], y[order], "o-")
            else:
                ax.plot(x, y, "o", alpha=0.6)
            ax.set_xlabel(cols[c])
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            ax.set_title(f"{sweep.name}: {metric}", fontsize=9)
            paths.append(write_figure(fig, out_dir / f"{metric}_vs_{_file_name(a.name)}.png"))
    return paths


def _edges(u: np.ndarray) -> np.ndarray:
    """Cell edges around sorted centres u."""
    if len(u) == 1:
        return np.array([u[0] - 0.5, u[0] + 0.5])
    mid = (u[1:] + u[:-1]) / 2
    return np.concatenate([[u[0] - (mid[0] - u[0])], mid, [u[-1] + (u[-1] - mid[-1])]])
