"""A sweep as a PNG: a metric against the one swept value, or a heat map over two (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from holocon.files import replacing


def write_sweep_plot(
    columns: Mapping[str, Sequence], swept: Sequence[str], metric: str, path: Path, *, title: str, grid: bool
) -> None:
    """Draw `metric` against the swept value (a line), or over two swept values (a heat map on a grid, else a scatter)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import numpy as np
    from matplotlib.figure import Figure  # a bare Figure: no pyplot state, nothing global

    values = np.array(columns[metric], dtype=float)
    figure = Figure(figsize=(8, 5.5), dpi=110, layout="constrained")
    ax = figure.subplots()
    if len(swept) == 1:
        x = np.array(columns[swept[0]], dtype=float)
        order = np.argsort(x, kind="stable")
        ax.plot(x[order], values[order], "o-", markersize=3)
        ax.set_xlabel(swept[0])
        ax.set_ylabel(metric)
        ax.grid(True, alpha=0.3)
    else:
        x = np.array(columns[swept[0]], dtype=float)
        y = np.array(columns[swept[1]], dtype=float)
        xs, ys = np.unique(x), np.unique(y)
        if grid and len(xs) * len(ys) == len(values) and len(xs) > 1 and len(ys) > 1:
            image = np.full((len(ys), len(xs)), np.nan)
            image[np.searchsorted(ys, y), np.searchsorted(xs, x)] = values
            mesh = ax.pcolormesh(xs, ys, np.ma.masked_invalid(image), shading="nearest")
        else:
            mesh = ax.scatter(x, y, c=values, s=12)
        figure.colorbar(mesh, ax=ax, label=metric)
        ax.set_xlabel(swept[0])
        ax.set_ylabel(swept[1])
    ax.set_title(title, fontsize="medium")
    with replacing(path) as temporary:
        figure.savefig(temporary, format="png")
