"""A sweep as a PNG: a metric against the one swept value, or a heat map over two (matplotlib, Agg)."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from holocon.escape import matplotlib_text
from holocon.io.files import replacing
from holocon.render.plot import TITLE_WIDTH, plain_text

if TYPE_CHECKING:
    from matplotlib.figure import Figure

GREEK = {
    name: chr(code) for name, code in (
        ("alpha", 0x3B1), ("beta", 0x3B2), ("gamma", 0x3B3), ("delta", 0x3B4), ("epsilon", 0x3B5), ("zeta", 0x3B6),
        ("eta", 0x3B7), ("theta", 0x3B8), ("iota", 0x3B9), ("kappa", 0x3BA), ("lambda", 0x3BB), ("mu", 0x3BC),
        ("nu", 0x3BD), ("xi", 0x3BE), ("omicron", 0x3BF), ("pi", 0x3C0), ("rho", 0x3C1), ("sigma", 0x3C3), ("tau", 0x3C4),
        ("upsilon", 0x3C5), ("phi", 0x3C6), ("chi", 0x3C7), ("psi", 0x3C8), ("omega", 0x3C9),
        ("Gamma", 0x393), ("Delta", 0x394), ("Theta", 0x398), ("Lambda", 0x39B), ("Xi", 0x39E), ("Pi", 0x3A0),
        ("Sigma", 0x3A3), ("Phi", 0x3A6), ("Psi", 0x3A8), ("Omega", 0x3A9),
    )
}
SUBSCRIPT_DIGITS = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")
_CALL = re.compile(r"^(max_abs|min|max|dot)\((.+)\)$")
_WORDS = {"constraint_residual": "constraint residual", "velocity_residual": "velocity residual", "energy_drift": "energy drift"}
FAILED_COLOUR = "0.55"  # grey, outside every sequential colour map holocon uses


def readable_name(name: str) -> str:
    """A user name as a label: Greek letters spelled out become letters, digit subscripts become subscripts (lambda_1 -> λ₁)."""
    base, underscore, subscript = name.partition("_")
    base = GREEK.get(base, base)
    if not underscore:
        return base
    if subscript.isdigit():
        return base + subscript.translate(SUBSCRIPT_DIGITS)
    return f"{base}_{GREEK.get(subscript, subscript)}"


def axis_label(column: str, units: Mapping[str, str] | None = None, brackets: bool = False) -> str:
    """A sweep column as an axis label: max_abs(lambda_1) -> max |λ₁|, dot(theta) -> dθ/dt, with the unit where known.

    `units` maps columns to units: the system's canonical units (`brackets`: `x [m]`), or units found in parameter
    descriptions, which only parameters have (`m (kg)`).
    """
    units = units or {}
    if brackets:
        unit = units.get(column, "")
        return axis_label(column) + (f" [{unit}]" if unit else "")
    for prefix in ("parameter.", "coordinate."):  # a user name moved off a reserved column
        column = column.removeprefix(prefix)
    if column.startswith("initial."):  # a swept initial value
        return f"{readable_name(column.removeprefix('initial.'))} at t = 0"
    call = _CALL.match(column)
    if call:
        kind, inner = call.groups()
        name = readable_name(inner)
        text = {"max_abs": f"max |{name}|", "min": f"min {name}", "max": f"max {name}", "dot": f"d{name}/dt"}[kind]
        return text
    if column in _WORDS:
        return _WORDS[column]
    unit = units.get(column)
    return readable_name(column) + (f" ({unit})" if unit else "")


def parameter_units(system: object) -> dict[str, str]:
    """Each parameter's unit: its `unit:`, else one its description ends in, in parentheses ("mass of the bob (kg)")."""
    units = {}
    for parameter in getattr(system, "parameters", ()):
        found = re.search(r"\(([^()]{1,20})\)\s*$", parameter.description or "")
        if getattr(parameter, "unit", ""):
            units[parameter.name] = parameter.unit
        elif found:
            units[parameter.name] = found.group(1)
    return units


def write_sweep_plot(
    columns: Mapping[str, Sequence], swept: Sequence[str], metric: str, path: Path, *, title: str, grid: bool,
    units: Mapping[str, str] | None = None, brackets: bool = False,
) -> None:
    """Draw `metric` against the swept value (a line), or over two swept values (a heat map on a grid, else a scatter).

    Failed runs (status other than "ok", or no value of the metric) are marked: a grey cell or an x, with a legend entry.
    """
    with plain_text():
        figure = sweep_figure(columns, swept, metric, title=title, grid=grid, units=units or {}, brackets=brackets)
        with replacing(path) as temporary:
            figure.savefig(temporary, format="png")


def _failed(columns: Mapping[str, Sequence], values: Sequence[float]) -> list[bool]:
    status = columns.get("status")
    return [(status is not None and status[i] != "ok") or not math.isfinite(value) for i, value in enumerate(values)]


def sweep_figure(columns: Mapping[str, Sequence], swept: Sequence[str], metric: str, *, title: str, grid: bool,
                 units: Mapping[str, str], brackets: bool = False) -> Figure:
    """The matplotlib Figure write_sweep_plot saves (a bare Figure, no pyplot state)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import numpy as np
    from matplotlib import colormaps
    from matplotlib.figure import Figure  # a bare Figure: no pyplot state, nothing global
    from matplotlib.patches import Patch

    values = np.array(columns[metric], dtype=float)
    failed = np.array(_failed(columns, list(values)), dtype=bool)
    values = np.where(failed, np.nan, values)
    label = f"failed ({int(failed.sum())} of {len(values)})"
    figure = Figure(figsize=(8, 5.5), dpi=110, layout="constrained")
    ax = figure.subplots()
    if len(swept) == 1:
        x = np.array(columns[swept[0]], dtype=float)
        order = np.argsort(x, kind="stable")
        ax.plot(x[order], values[order], "o-", markersize=3)  # nan breaks the line at a failed run
        if failed.any():
            # on the axis, not at a value: a failed run has none
            ax.plot(x[failed], np.zeros(int(failed.sum())), "x", color="black", markersize=7, transform=ax.get_xaxis_transform(),
                    clip_on=False, label=label)
            for position in x[failed]:
                ax.axvline(position, color="black", linestyle=":", linewidth=0.8, alpha=0.5)
            ax.legend(loc="best", fontsize="small")
        ax.set_xlabel(matplotlib_text(axis_label(swept[0], units, brackets)))
        ax.set_ylabel(matplotlib_text(axis_label(metric, units, brackets)))
        ax.grid(True, alpha=0.3)
    else:
        x = np.array(columns[swept[0]], dtype=float)
        y = np.array(columns[swept[1]], dtype=float)
        xs, ys = np.unique(x), np.unique(y)
        colours = colormaps["viridis"].with_extremes(bad=FAILED_COLOUR)
        if grid and len(xs) * len(ys) == len(values) and len(xs) > 1 and len(ys) > 1:
            image = np.full((len(ys), len(xs)), np.nan)
            image[np.searchsorted(ys, y), np.searchsorted(xs, x)] = values
            mesh = ax.pcolormesh(xs, ys, np.ma.masked_invalid(image), shading="nearest", cmap=colours)
            if failed.any():
                ax.plot(x[failed], y[failed], "x", color="black", markersize=6)
        else:
            mesh = ax.scatter(x[~failed], y[~failed], c=values[~failed], s=12, cmap=colours)
            if failed.any():
                ax.plot(x[failed], y[failed], "x", color="black", markersize=6)
        if failed.any():
            ax.legend(handles=[Patch(facecolor=FAILED_COLOUR, edgecolor="black", label=label)], loc="upper right",
                      fontsize="small", framealpha=0.9)
        figure.colorbar(mesh, ax=ax, label=matplotlib_text(axis_label(metric, units, brackets)))
        ax.set_xlabel(matplotlib_text(axis_label(swept[0], units, brackets)))
        ax.set_ylabel(matplotlib_text(axis_label(swept[1], units, brackets)))
    # the last line (the metric's) on its own, all before it (the system's title) as one line; escaped for mathtext
    head, _, tail = title.rpartition("\n")
    lines = [matplotlib_text(line, TITLE_WIDTH) for line in (head, tail) if line]
    ax.set_title("\n".join(lines), fontsize="medium")
    return figure
