"""Solutions as a PNG: coordinates and multipliers against time, one line style per mu (matplotlib, Agg).

Curves are drawn from the solution's dense points (Solution.dense: the integrator's dense output, or the
closed form, at PLOT_POINTS times) when it has them, else from its samples. Names are set in mathtext
(theta -> $\\theta$, lambda_1 -> $\\lambda_1$, dot(x) -> $\\dot{x}$). Coordinates whose magnitudes differ by
more than SCALE_RATIO get panels of their own (the spinning hoop's phi grows to hundreds while theta stays
below 1), and `forces` adds a panel of exp(-mu t) lambda_k, the multipliers of the physical constraint
forces (the lambda_k of L = exp(mu t) L0 carry the factor exp(mu t)).
"""

from __future__ import annotations

import contextlib
import math
import re
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from holocon.escape import matplotlib_text
from holocon.io.files import replacing
from holocon.model import Solution

TITLE_WIDTH = 120  # characters of a title set in a figure (a longer one is shortened with ' ...')
LINE_STYLES = ("-", "--", ":", "-.")
SCALE_RATIO = 10.0
GREEK = frozenset({
    "alpha", "beta", "gamma", "delta", "epsilon", "varepsilon", "zeta", "eta", "theta", "vartheta", "iota", "kappa",
    "lambda", "mu", "nu", "xi", "pi", "rho", "sigma", "tau", "upsilon", "phi", "varphi", "chi", "psi", "omega",
    "Gamma", "Delta", "Theta", "Lambda", "Xi", "Pi", "Sigma", "Upsilon", "Phi", "Psi", "Omega",
})
_NAME = re.compile(r"([A-Za-z]+?)_?(\d*)$")


def _short(value: float) -> str:
    return f"{value:.6g}"


def _symbol(name: str) -> str:
    """A name as mathtext without the dollars: theta -> \\theta, lambda_1 -> \\lambda_{1}, x2 -> x_{2}."""
    base, _, subscript = name.partition("_")
    if not subscript:
        match = _NAME.fullmatch(name)
        if match and match.group(2):
            base, subscript = match.group(1), match.group(2)
    body = f"\\{base}" if base in GREEK else (f"\\mathrm{{{base}}}" if len(base) > 1 else base)
    if subscript:
        inner = f"\\{subscript}" if subscript in GREEK else subscript.replace("_", "\\_")
        body += f"_{{{inner}}}"
    return body


def math_label(key: str) -> str:
    """A sample key (q, dot(q), lambda_k) as a mathtext label."""
    if key.startswith("dot(") and key.endswith(")"):
        return f"$\\dot{{{_symbol(key[4:-1])}}}$"
    return f"${_symbol(key)}$"


def unit_text(unit: str) -> str:
    """A canonical unit text as mathtext in brackets for a label (" [$\\mathrm{m}/\\mathrm{s}^{2}$]"), "" for none."""
    if not unit:
        return ""
    from holocon.io.units import unit_latex

    return f" [${unit_latex(unit)}$]"


def panel_label(label: str, keys: Sequence[str], units: Mapping[str, str], scaled: bool = False) -> str:
    """A panel's y label with units: a single curve's name (`theta [rad]`), else `label` and the unit all its curves share.

    Without units the label is `label` as it always was. exp(-mu t) is dimensionless: a scaled curve keeps its unit.
    """
    if not units:
        return label
    shared = {units.get(key, "") for key in keys}
    unit = shared.pop() if len(shared) == 1 else ""
    return (math_label(keys[0]) if len(keys) == 1 and not scaled else label) + unit_text(unit)


def _curve(solution: Solution, key: str) -> tuple[Sequence[float], Sequence[float]]:
    dense = solution.dense
    if dense and key in dense:
        return dense["t"], dense[key]
    return solution.times, solution.samples[key]


def scale_groups(solutions: Sequence[Solution], keys: Sequence[str]) -> list[list[str]]:
    """Keys grouped so that magnitudes within a panel differ by at most SCALE_RATIO (largest first, file order within)."""
    magnitude = {
        key: max((abs(v) for s in solutions for v in _curve(s, key)[1] if math.isfinite(v)), default=0.0) for key in keys
    }
    groups: list[list[str]] = []
    tops: list[float] = []
    for key in sorted(keys, key=lambda k: -magnitude[k]):
        size = magnitude[key]
        for group, top in zip(groups, tops):
            if size * SCALE_RATIO >= top or top == 0.0:
                group.append(key)
                break
        else:
            groups.append([key])
            tops.append(size)
    order = {key: i for i, key in enumerate(keys)}
    return [sorted(group, key=order.__getitem__) for group in groups]


def plot_figure(solutions: Sequence[Solution], forces: bool = False) -> Any:
    """The matplotlib Figure of the solutions (several mu overlaid): a panel per coordinate scale, then the multipliers."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib.figure import Figure  # a bare Figure: no pyplot state, nothing global

    system = solutions[0].system
    units = system.units
    multipliers = list(system.multiplier_names)
    panels: list[tuple[list[str], str, bool]] = [
        (group, "coordinates", False) for group in scale_groups(solutions, list(system.coordinate_names))
    ]
    if multipliers:
        panels.append((multipliers, "multipliers $\\lambda_k$", False))
        if forces:
            panels.append((multipliers, "$e^{-\\mu t}\\,\\lambda_k$ (constraint forces)", True))
    figure = Figure(figsize=(10, 2.2 + 2.4 * len(panels)), dpi=110, layout="constrained")
    axes = figure.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    palette = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    colour = {key: palette[k % len(palette)] for k, key in enumerate([*system.coordinate_names, *multipliers])}
    for ax, (keys, label, scaled) in zip(axes, panels):
        for key in keys:
            for s, solution in enumerate(solutions):
                t, values = _curve(solution, key)
                if scaled:
                    values = [v * math.exp(-solution.mu * ti) for ti, v in zip(t, values)]
                name = f"$e^{{-\\mu t}}{math_label(key)[1:-1]}$" if scaled else math_label(key)
                ax.plot(
                    t, values, LINE_STYLES[s % len(LINE_STYLES)], color=colour[key],
                    label=f"{name}  ($\\mu$ = {_short(solution.mu)})" if len(solutions) > 1 else name,
                )
        ax.set_ylabel(panel_label(label, keys, units, scaled))
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    time_name = getattr(system, "time_name", None) or system.time.name
    axes[-1].set_xlabel(f"time {math_label(time_name)}" + unit_text(units.get(time_name, "")))
    mus = ", ".join(_short(solution.mu) for solution in solutions)
    title = matplotlib_text(system.title or system.name, TITLE_WIDTH)
    figure.suptitle(f"{title}\n{matplotlib_text(system.name)}, $\\mu$ = {mus}", fontsize="medium")
    return figure


def write_plot(solutions: Sequence[Solution], path: Path, forces: bool = False, software: str | None = None) -> None:
    """Draw the solutions (several mu overlaid) and write the PNG atomically (`software`: its PNG Software text)."""
    with plain_text():
        figure = plot_figure(solutions, forces)
        with replacing(path) as temporary:
            figure.savefig(temporary, format="png", metadata={"Software": software} if software else None)


@contextlib.contextmanager
def plain_text() -> Iterator[None]:
    """matplotlib settings under which figure text is what holocon wrote: no TeX, quiet about missing glyphs.

    A matplotlibrc with text.usetex would hand titles to LaTeX; a title in a script the font lacks (CJK,
    emoji) is drawn as boxes, which needs no warning per glyph on stderr.
    """
    import matplotlib

    with matplotlib.rc_context({"text.usetex": False, "text.parse_math": True}), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"Glyph \d+ .*missing from", category=UserWarning)
        yield
