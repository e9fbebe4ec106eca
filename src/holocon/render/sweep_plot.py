"""A sweep as a PNG: a metric against the one swept value, or a heat map over two (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from holocon.escape import matplotlib_text
from holocon.io.files import replacing
from holocon.render.plot import TITLE_WIDTH, plain_text


def write_sweep_plot(
    columns: Mapping[str, Sequence], swept: Sequence[str], metric: str, path: Path, *, title: str, grid: bool
) -> None:
    """Draw `metric` against the swept value (a line), or over two swept values (a heat map on a grid, else a scatter)."""
    with plain_text():
        _draw(columns, swept, metric, path, title=title, grid=grid)


def _draw(columns: Mapping[str, Sequence], swept: Sequence[str], metric: str, path: Path, *, title: str, grid: bool) -> None:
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
        ax.set_xlabel(matplotlib_text(swept[0]))
        ax.set_ylabel(matplotlib_text(metric))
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
        figure.colorbar(mesh, ax=ax, label=matplotlib_text(metric))
        ax.set_xlabel(matplotlib_text(swept[0]))
        ax.set_ylabel(matplotlib_text(swept[1]))
    # the last line (the metric's) on its own, all before it (the system's title) as one line; escaped for mathtext
    head, _, tail = title.rpartition("\n")
    lines = [matplotlib_text(line, TITLE_WIDTH) for line in (head, tail) if line]
    ax.set_title("\n".join(lines), fontsize="medium")
    with replacing(path) as temporary:
        figure.savefig(temporary, format="png")
