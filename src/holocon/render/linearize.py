"""A Linearization (holocon.analysis.linearize) as plain text, LaTeX, or the JSON document of docs/json-output.md."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import sympy

from holocon.io.expr import to_text
from holocon.render.json import _header, _number, dumps
from holocon.render.latex import PREAMBLE, block_body, escape
from holocon.render.latex import math as latex_math
from holocon.render.sections import Block, Entry, Line, Relation
from holocon.render.text import clean_text, plain_block

ROUTES = {
    "reduced": "exact: the reduced Lagrangian in the independent coordinates (dependent ones eliminated)",
    "chart": "numeric: a chart of the independent coordinates, dq = N ds with J N = 0, from holocon's exact derivative matrices",
}
MATRICES = (("mass_matrix", "M"), ("damping_matrix", "C"), ("stiffness_matrix", "K"))


def _g(value: float) -> str:
    return f"{value:.6g}"


def _snapped(values: Sequence[float]) -> list[float]:
    """Rounding noise (below 1e-12 of the largest entry) shown as 0."""
    scale = max((abs(v) for v in values), default=0.0)
    return [0.0 if abs(v) <= 1e-12 * max(1.0, scale) else float(v) for v in values]


def _complex(value: complex) -> str:
    if value.imag == 0:
        return _g(value.real)
    if value.real == 0:
        return f"{_g(value.imag)} i"
    return f"{_g(value.real)} {'+' if value.imag > 0 else '-'} {_g(abs(value.imag))} i"


def _matrix_lines(name: str, rows: Sequence[Sequence[float]]) -> list[str]:
    """A numeric matrix as aligned bracketed rows, `name = ` before the first."""
    flat = _snapped([v for row in rows for v in row])
    width = len(rows[0]) if rows else 0
    cells = [[_g(flat[i * width + j]) for j in range(width)] for i in range(len(rows))]
    column = [max(len(row[j]) for row in cells) for j in range(width)]
    prefix = f"{name} = "
    lines = []
    for i, row in enumerate(cells):
        body = "  ".join(cell.rjust(column[j]) for j, cell in enumerate(row))
        lines.append(("  " + (prefix if i == 0 else " " * len(prefix))) + f"[ {body} ]")
    return lines or [f"  {prefix}[]"]


def _state_labels(result) -> list[sympy.Symbol]:
    system = result.system
    index = [system.coordinate_names.index(name) for name in result.independent]
    return [system.coordinates[i] for i in index] + [system.velocities[i] for i in index]


def _equilibrium_lines(result) -> list[str]:
    values = _snapped(list(result.equilibrium.values()))
    lines = [f"  {name} = {_g(value)}" for name, value in zip(result.equilibrium, values)]
    moving = {name: value for name, value in zip(result.velocities, _snapped(list(result.velocities.values()))) if value}
    if moving:
        lines.append("  moving with the constraints: " + ", ".join(f"dot({name}) = {_g(v)}" for name, v in moving.items()))
    start = ", ".join(f"{name} = {_g(v)}" for name, v in zip(result.start, _snapped(list(result.start.values()))))
    what = "shooting for the periodic orbit" if result.floquet_multipliers is not None else "Newton's method on the equations at rest"
    lines.append(clean_text(f"  {what} from {start}; residual {result.residual:.2g}; at t = {_g(result.time)}"))
    return lines


def _symbolic_rows(result) -> list[str]:
    if not result.symbolic:
        return []
    coordinates = [result.system.coordinates[result.system.coordinate_names.index(name)] for name in result.independent]
    rows: list[Relation] = []
    for key, letter in MATRICES:
        matrix = result.symbolic[key]
        rows += [Relation(Entry(letter, (coordinates[i], coordinates[j])), matrix[i, j]) for i in range(matrix.rows) for j in range(matrix.cols)]
    if "state_matrix" in result.symbolic:
        labels = _state_labels(result)
        matrix = result.symbolic["state_matrix"]
        rows += [Relation(Entry("A", (labels[i], labels[j])), matrix[i, j]) for i in range(matrix.rows) for j in range(matrix.cols)]
    title = "Exactly, mu symbolic" + (" (coordinates as symbols where the equilibrium is not exact)" if any(
        matrix.free_symbols & set(result.system.coordinates) for matrix in result.symbolic.values()) else "")
    return ["", plain_block(Block("symbolic", title, tuple(rows))).rstrip("\n")]


def render_text(result) -> str:
    """The linearization as a plain ASCII report."""
    system = result.system
    header = [clean_text(f"{system.name}: {system.title}" if system.title else system.name)]
    if result.parameters:
        header.append("parameters: " + ", ".join(f"{name} = {_g(value)}" for name, value in result.parameters.items()))
    header.append(f"mu = {_g(result.mu)}")
    floquet = result.floquet_multipliers is not None
    s = ", ".join(result.independent)
    out = ["\n".join(header), ""]
    out.append(_titled("Periodic orbit (state at t = 0)" if floquet else "Equilibrium", _equilibrium_lines(result)))
    linear = [f"  {ROUTES[result.route]}"]
    if floquet:
        linear.append("  the coefficients of the variational equation at t = 0 (they depend on t)")
    for key, letter in MATRICES:
        linear += _matrix_lines(letter, getattr(result, key))
    linear.append(f"  state matrix, d/dt (s, s') = A (s, s') with s = ({s}):")
    linear += _matrix_lines("A", result.state_matrix)
    out.append(_titled(f"Linear equations M s'' + C s' + K s = 0 in s = ({s})", linear + _symbolic_rows(result)))
    if floquet:
        rows = [f"  period of the driving T = {_g(result.period)}"]
        rows += [f"  rho = {_complex(value)}    |rho| = {abs(value):.9g}" for value in result.floquet_multipliers]
        out.append(_titled("Floquet multipliers (eigenvalues of the monodromy matrix)", rows))
    else:
        rows = ["  natural frequencies at mu = 0 (rad/s): " + (", ".join(
            _g(w) if w is not None else f"none (omega**2 = {_g(w2)})" for w, w2 in zip(result.natural_frequencies, result.omega_squared)) or "(none)")]
        rows.append(f"  eigenvalues of A at mu = {_g(result.mu)}: " + (", ".join(_complex(v) for v in result.eigenvalues) or "(none)"))
        rows.append("  damping rates -Re: " + (", ".join(_g(rate) for rate in _snapped(list(result.damping_rates))) or "(none)")
                    + f"    (mu/2 = {_g(result.mu / 2)})")
        out.append(_titled("Modes", rows))
    out.append(_titled("Stability", [f"  {result.verdict}: {result.reason}"]))
    return "\n".join(out)


def _titled(title: str, lines: Sequence[str]) -> str:
    return "\n".join([title, "-" * len(title), *lines]) + "\n"


# --- JSON --------------------------------------------------------------------------------------------


def _pair(value: complex) -> list[float | None]:
    return [_number(value.real), _number(value.imag)]


def _numbers(rows: Sequence[Sequence[float]]) -> list[list[float | None]]:
    return [[_number(v) for v in row] for row in rows]


def document(result) -> dict[str, Any]:
    """The JSON-ready mapping of a linearization (keys in docs/json-output.md, section linearize)."""
    symbolic = result.symbolic or {}
    values = {key: _numbers(getattr(result, key)) for key, _ in (*MATRICES, ("state_matrix", "A"))}

    def shown(key: str) -> list[list[Any]]:
        if key in symbolic:
            matrix = symbolic[key]
            return [[to_text(matrix[i, j]) for j in range(matrix.cols)] for i in range(matrix.rows)]
        return values[key]

    floquet = result.floquet_multipliers is not None
    return {
        **_header("holocon/linearization", result.system),
        "mu": float(result.mu),
        "parameters": {name: _number(value) for name, value in result.parameters.items()},
        "start": {name: _number(value) for name, value in result.start.items()},
        "equilibrium": {name: _number(value) for name, value in result.equilibrium.items()},
        "velocities": {name: _number(value) for name, value in result.velocities.items()},
        "time": result.time,
        "residual": _number(result.residual),
        "independent": list(result.independent),
        "route": result.route,
        "symbolic": bool(symbolic),
        "mass_matrix": shown("mass_matrix"),
        "damping_matrix": shown("damping_matrix"),
        "stiffness_matrix": shown("stiffness_matrix"),
        "state_matrix": shown("state_matrix"),
        "values": values,
        "omega_squared": [_number(v) for v in result.omega_squared],
        "natural_frequencies": [_number(v) if v is not None else None for v in result.natural_frequencies],
        "eigenvalues": [_pair(v) for v in result.eigenvalues],
        "damping_rates": [_number(v) for v in result.damping_rates],
        "stable": result.stable,
        "verdict": result.verdict,
        "reason": result.reason,
        **({"period": _number(result.period), "floquet_multipliers": [_pair(v) for v in result.floquet_multipliers],
            "floquet_moduli": [_number(abs(v)) for v in result.floquet_multipliers]} if floquet else {}),
        "notes": list(result.notes),
    }


def render_json(result, lines: bool = False) -> str:
    """The linearization as JSON text (one line when `lines`)."""
    return dumps(document(result), lines)


# --- LaTeX -------------------------------------------------------------------------------------------


def _latex_numbers(rows: Sequence[Sequence[float]]) -> sympy.ImmutableMatrix:
    flat = _snapped([v for row in rows for v in row])
    width = len(rows[0]) if rows else 0
    return sympy.ImmutableMatrix(len(rows), width, [sympy.Float(_g(v)) if v != int(v) or abs(v) > 1e15 else sympy.Integer(int(v)) for v in flat])


def render_latex(result, standalone: bool = False) -> str:
    """The linearization as LaTeX (align* blocks), or a complete document when `standalone`."""
    system = result.system
    floquet = result.floquet_multipliers is not None
    equilibrium = tuple(
        Relation(symbol, sympy.Float(_g(value)) if value != int(value) else sympy.Integer(int(value)))
        for symbol, value in zip(system.coordinates, _snapped(list(result.equilibrium.values())))
    )
    matrices = []
    symbolic = result.symbolic or {}
    for key, letter in (*MATRICES, ("state_matrix", "A")):
        exact = symbolic.get(key)
        shown = sympy.ImmutableMatrix(exact) if exact is not None else _latex_numbers(getattr(result, key))
        matrices.append(Line((sympy.Symbol(letter), " = ", shown)))
        if exact is not None and exact.free_symbols - {system.mu}:
            matrices.append(Line((" = ", _latex_numbers(getattr(result, key)))))
    if floquet:
        modes = tuple(Line((sympy.Symbol("rho"), " = ", sympy.Float(_g(v.real)) + sympy.I * sympy.Float(_g(v.imag)), f" |rho| = {abs(v):.9g}"))
                      for v in result.floquet_multipliers)
        modes_title = f"Floquet multipliers (period T = {_g(result.period)})"
    else:
        rows = [Line(("natural frequencies at mu = 0 (rad/s): " + (", ".join(_g(w) if w is not None else "none" for w in result.natural_frequencies) or "none"),))]
        rows += [Line((sympy.Symbol("lambda"), " = ", sympy.Float(_g(v.real)) + sympy.I * sympy.Float(_g(v.imag)))) for v in result.eigenvalues]
        modes, modes_title = tuple(rows), f"Eigenvalues of A at mu = {_g(result.mu)}"
    blocks = [
        Block("equilibrium", "Periodic orbit at t = 0" if floquet else "Equilibrium", equilibrium + (Line((f"residual {result.residual:.2g}",)),)),
        Block("linear", f"Linear equations M s'' + C s' + K s = 0 in s = ({', '.join(result.independent)})",
              (Line((ROUTES[result.route],)), *matrices)),
        Block("modes", modes_title, modes),
        Block("stability", "Stability", (Line((f"{result.verdict}: {result.reason}",)),)),
    ]
    coordinates = ", ".join(latex_math(system.coordinates[system.coordinate_names.index(name)]) for name in result.independent)
    titles = {
        "linear": rf"Linear equations $M \ddot{{s}} + C \dot{{s}} + K s = 0$ in $s = ({coordinates})$"
                  + (" at $t = 0$" if floquet else ""),
        "modes": escape(modes_title).replace("mu", r"$\mu$"),
    }
    heading = r"\section*{%s}" if standalone else r"\paragraph{%s}"
    body = "\n".join(f"{heading % titles.get(block.name, escape(block.title))}\n{block_body(block)}" for block in blocks)
    if not standalone:
        return f"% holocon linearization of {escape(system.name)}\n{body}"
    return PREAMBLE + body + "\\end{document}\n"


def sweep_document(point, system) -> dict[str, Any]:
    """One value of a Floquet sweep as JSON: its linearization with "status": "ok", or "status": "failed" and the error."""
    if point.result is not None:
        return {**document(point.result), "status": "ok", "error": None, "hint": None}
    return {
        **_header("holocon/linearization", system),
        "parameters": {point.parameter: _number(point.value)},
        "status": "failed",
        "error": point.error,
        "hint": point.hint,
    }


def sweep_table(points: Sequence, parameter: str) -> str:
    """The sweep as a table: the value, max |rho| and the verdict, or "failed" and the error's message."""
    lines = [f"{parameter:>12}  {'max |rho|':>14}  verdict"]
    for point in points:
        if point.result is None:
            lines.append(f"{point.value:12.6g}  {'-':>14}  failed: {clean_text(point.error or '')}")
        else:
            largest = max(abs(v) for v in point.result.floquet_multipliers)
            lines.append(f"{point.value:12.6g}  {largest:14.9g}  {point.result.verdict}")
    return "\n".join(lines) + "\n"


def _log_scale(sizes: Sequence[float]) -> bool:
    """Whether multiplier moduli span enough decades (or sit far enough from 1) that a linear axis would flatten them."""
    positive = [v for v in sizes if v > 0]
    if not positive:
        return False
    return max(positive) / min(min(positive), 1.0) > LOG_RANGE


FLAT_RANGE = 1e-6  # max |rho| varying less than this (relative) is drawn as a flat line, not magnified
LOG_RANGE = 30.0  # max |rho| over min(min |rho|, 1) above this: a logarithmic axis


def plot_sweep(points: Sequence, parameter: str, path, title: str = "") -> None:
    """max |Floquet multiplier| against a swept parameter, failed values marked, written as a PNG (matplotlib, Agg)."""
    from holocon.io.files import replacing

    figure = sweep_figure(points, parameter, title)
    with replacing(path) as temporary:
        figure.savefig(temporary, format="png")


def sweep_figure(points: Sequence, parameter: str, title: str = ""):
    """The matplotlib Figure plot_sweep saves (a bare Figure, no pyplot state)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib.figure import Figure

    done = [point for point in points if point.result is not None]
    failed = [point for point in points if point.result is None]
    if not done:
        raise ValueError("no value of the sweep has a result to plot")
    largest = [max(abs(v) for v in point.result.floquet_multipliers) for point in done]
    if any(not math.isfinite(v) for v in largest):
        raise ValueError("a Floquet multiplier is not finite")
    figure = Figure(figsize=(8, 4.5), dpi=110, layout="constrained")
    ax = figure.subplots()
    # the line breaks at a failed value (nan), so that it does not suggest a value there
    ordered = sorted(points, key=lambda point: point.value)
    ax.plot([point.value for point in ordered],
            [max(abs(v) for v in point.result.floquet_multipliers) if point.result is not None else math.nan for point in ordered],
            "-", color="0.6", linewidth=1)
    colours = {"stable": "tab:green", "marginal": "tab:blue", "unstable": "tab:red"}
    for verdict, colour in colours.items():
        shown = [(point.value, size) for point, size in zip(done, largest) if point.result.verdict == verdict]
        if shown:
            ax.plot(*zip(*shown), "o", markersize=3.5, color=colour, label=verdict)
    if _log_scale(largest):
        ax.set_yscale("log")
    elif max(largest) - min(largest) <= FLAT_RANGE * max(largest):
        # integration noise (1e-12) on a flat curve would fill the axis: show the level, not the noise
        middle = (max(largest) + min(largest)) / 2
        ax.set_ylim(middle * 0.9, middle * 1.1)
    ax.axhline(1.0, color="gray", linestyle="--", linewidth=1)
    for point in failed:
        ax.axvline(point.value, color="black", linestyle=":", linewidth=0.8, alpha=0.6)
    if failed:
        # at |rho| = 1 on the axis, where every verdict changes: a failed value has no multiplier to place it
        ax.plot([point.value for point in failed], [1.0] * len(failed), "x", markersize=7, color="black",
                label=f"failed ({len(failed)} of {len(points)})")
    ax.set_xlabel(parameter)
    ax.set_ylabel("max |Floquet multiplier|" + (" (log scale)" if ax.get_yscale() == "log" else ""))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    first = done[0].result
    system = first.system
    where = ", ".join(f"{name} = {_g(v)}" for name, v in first.start.items())
    ax.set_title(title or f"{system.title or system.name}\n{system.name}: periodic orbit from {where}, mu = {_g(first.mu)}", fontsize="medium")
    return figure
