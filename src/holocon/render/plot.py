"""Solutions as a PNG: coordinates and multipliers against time, one line style per mu (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from holocon.files import replacing
from holocon.model import Solution

LINE_STYLES = ("-", "--", ":", "-.")


def _short(value: float) -> str:
    return f"{value:.6g}"


def write_plot(solutions: Sequence[Solution], path: Path) -> None:
    """Draw the solutions (several mu overlaid) and write the PNG atomically."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib.figure import Figure  # a bare Figure: no pyplot state, nothing global

    system = solutions[0].system
    multipliers = list(system.multiplier_names)
    figure = Figure(figsize=(10, 7 if multipliers else 4.5), dpi=110, layout="constrained")
    axes = figure.subplots(2 if multipliers else 1, 1, sharex=True, squeeze=False)[:, 0]
    groups = [(axes[0], list(system.coordinate_names), "coordinates")]
    if multipliers:
        groups.append((axes[1], multipliers, "multipliers $\\lambda_k$"))
    palette = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, keys, label in groups:
        for k, key in enumerate(keys):
            for s, solution in enumerate(solutions):
                ax.plot(
                    solution.times, solution.samples[key], LINE_STYLES[s % len(LINE_STYLES)], color=palette[k % len(palette)],
                    label=f"{key}  (mu = {_short(solution.mu)})" if len(solutions) > 1 else key,
                )
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel(f"time {system.time.name}")
    mus = ", ".join(_short(solution.mu) for solution in solutions)
    figure.suptitle(f"{system.title or system.name}\n{system.name}, mu = {mus}", fontsize="medium")
    with replacing(path) as temporary:
        figure.savefig(temporary, format="png")
