"""Solutions as tables: rich in a terminal, aligned plain text when piped, LaTeX; the closed form above them."""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from holocon.escape import latex_text, one_line
from holocon.model import Solution

if TYPE_CHECKING:
    import sympy

TERMINAL_ROWS = 11


@lru_cache(maxsize=1)
def _printer() -> object:
    # sympy only where an expression is printed: a cached solve's closed form comes printed already
    from sympy.printing.str import StrPrinter

    class ShortPrinter(StrPrinter):
        """sympy's str printer with floats shortened to 6 significant digits, for people."""

        def _print_Float(self, expr: sympy.Float) -> str:
            return _short(float(expr))

    return ShortPrinter({"order": None})


def _short(value: float, digits: int = 6) -> str:
    if math.isnan(value):
        return "nan"
    if value == 0:
        return "0"
    return f"{value:.{digits}g}"


def short_expression(expr: sympy.Expr) -> str:
    """An expression with its numbers printed to 6 significant digits (a cached PrintedExpression as stored)."""
    if hasattr(expr, "short"):
        return expr.short
    return _printer().doprint(expr)


def latex_expression(expr: sympy.Expr) -> str:
    """An expression as LaTeX with its numbers shortened to 6 significant digits (a PrintedExpression as stored).

    A cached PrintedExpression's LaTeX is used only if it passes the same check as the cache's (nothing but the
    commands sympy's printer emits, balanced braces): a damaged entry is set as escaped text, never as LaTeX.
    """
    if hasattr(expr, "latex"):
        from holocon.numeric.model import UnsafeSource, check_printed_latex

        try:
            return check_printed_latex(expr.latex)
        except UnsafeSource:
            return rf"\text{{{latex_text(str(expr.text))}}}"
    import sympy

    return sympy.latex(expr.xreplace({f: sympy.Float(_short(float(f))) for f in expr.atoms(sympy.Float)}))


def row_indices(count: int, rows: int | None) -> list[int]:
    """`rows` sample indices spread evenly over `count` samples, both ends included (all when rows is None)."""
    if rows is None or rows >= count:
        return list(range(count))
    return sorted({round(float(i)) for i in np.linspace(0, count - 1, max(rows, 2))})


def columns(solutions: Sequence[Solution]) -> list[tuple[str, int, str]]:
    """(header, solution index, sample key) per column after t; with several mu only coordinates and multipliers."""
    first = solutions[0]
    system = first.system
    if len(solutions) == 1:
        return [(key, 0, key) for key in first.samples]
    keys = list(system.coordinate_names) + list(system.multiplier_names)
    return [(f"{key} (mu={_short(solution.mu)})", index, key) for key in keys for index, solution in enumerate(solutions)]


def header_lines(solutions: Sequence[Solution]) -> list[str]:
    """System, parameters, initial state and the closed form of each solution, as plain lines."""
    first = solutions[0]
    system = first.system
    # one_line: a title's escape sequences (OSC 52, clear screen) and line breaks must not act on a terminal
    lines = [one_line(f"{system.name}: {system.title}" if system.title else system.name)]
    units = system.units
    lines.append("parameters: " + (", ".join(_value(name, value, units) for name, value in first.parameters.items()) or "none"))
    lines.append("initial: " + ", ".join(_value(name, value, units) for name, value in first.initial.items()))
    for solution in solutions:
        lines.append("")
        if solution.closed_form is None:
            note = solution.diagnostics.get("closed_form_note", "")
            lines.append(f"mu = {_short(solution.mu)}: no closed form" + (f" ({one_line(note)})" if note else "") + "; numerical solution")
        else:
            lines.append(f"mu = {_short(solution.mu)}: closed form")
            for name, expr in solution.closed_form.items():
                lines.append(f"  {one_line(name)}(t) = {one_line(short_expression(expr))}")
    return lines


def _value(name: str, value: float, units: Mapping[str, str]) -> str:
    """`name = value`, followed by the name's unit where the system gives one (l = 0.8 m)."""
    unit = units.get(name, "")
    return f"{name} = {_short(value)}" + (f" {unit}" if unit and unit != "1" else "")  # no "m = 2 1"


def diagnostic_lines(solutions: Sequence[Solution]) -> list[str]:
    """One line of diagnostics per solution."""
    lines = []
    for solution in solutions:
        d = solution.diagnostics
        parts = [f"method {d.get('method')}"]
        check = d.get("numeric_check")
        if isinstance(check, dict):
            parts.append(f"{check['method']} check: {check['rhs_evaluations']} rhs evaluations")
        elif "rhs_evaluations" in d:
            parts.append(f"{d['rhs_evaluations']} rhs evaluations")
        if "closed_form_max_relative_deviation" in d:
            parts.append(f"numeric vs closed form {float(d['closed_form_max_relative_deviation']):.1e}")
        residual = check if isinstance(check, dict) else d
        if "max_constraint_residual" in residual:
            parts.append(
                f"constraint residuals {float(residual['max_constraint_residual']):.1e} (positions),"
                f" {float(residual['max_velocity_constraint_residual']):.1e} (velocities)"
            )
        if "energy_relative_drift" in d:
            parts.append(f"energy drift {float(d['energy_relative_drift']):.1e}")
        lines.append(f"mu = {_short(solution.mu)}: " + "; ".join(parts))
        if "stiffness_note" in d:
            lines.append(f"mu = {_short(solution.mu)}: note: {one_line(str(d['stiffness_note']))}")
    return lines


def column_units(solutions: Sequence[Solution]) -> list[str]:
    """The unit of t and of each column after it ("" where the system gives none)."""
    system = solutions[0].system
    units = system.units
    time = getattr(system, "time_name", None) or system.time.name
    return [units.get(time, "")] + [units.get(key, "") for _, _, key in columns(solutions)]


def _with_unit(header: str, unit: str) -> str:
    # the unit goes after the name, before a "(mu=...)" suffix: "x [m] (mu=0.1)"
    if not unit:
        return header
    label, space, rest = header.partition(" (mu=")
    return f"{label} [{unit}]" + (space + rest if space else "")


def _cells(solutions: Sequence[Solution], rows: int | None, digits: int, units: bool = True) -> tuple[list[str], list[list[str]]]:
    spec = columns(solutions)
    times = solutions[0].times
    headers = ["t"] + [header for header, _, _ in spec]
    if units:
        headers = [_with_unit(header, unit) for header, unit in zip(headers, column_units(solutions))]
    body = []
    for i in row_indices(len(times), rows):
        body.append([_short(times[i], digits)] + [_short(solutions[index].samples[key][i], digits) for _, index, key in spec])
    return headers, body


def render_table(solutions: Sequence[Solution], styled: bool, rows: int | None = None, width: int | None = None) -> str:
    """The header, closed form, a table of the samples and the diagnostics: rich when styled, else plain text."""
    if not styled:
        return render_plain(solutions, rows)
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    stream = io.StringIO()
    # markup and emoji off, and every cell a Text: names and titles are shown, never read as rich markup ([bold])
    console = Console(file=stream, force_terminal=True, width=width or 120, highlight=False, markup=False, emoji=False)
    lines = header_lines(solutions)
    console.print(Text(lines[0], style="bold"))
    for line in lines[1:]:
        console.print(Text(line, style="cyan" if line.startswith("  ") else ""))
    headers, body = _cells(solutions, TERMINAL_ROWS if rows is None else rows, 6)
    table = Table(show_edge=False, header_style="bold")
    for header in headers:
        table.add_column(Text(one_line(header)), justify="right")
    for row in body:
        table.add_row(*(Text(cell) for cell in row))
    console.print()
    console.print(table)
    console.print()
    for line in diagnostic_lines(solutions):
        console.print(Text(line, style="dim"))
    return stream.getvalue()


def render_plain(solutions: Sequence[Solution], rows: int | None = None) -> str:
    """Plain text: header lines, an aligned table (all samples unless `rows`), diagnostics."""
    headers, body = _cells(solutions, rows, 10)
    widths = [max(len(row[j]) for row in [headers] + body) for j in range(len(headers))]
    table = [" ".join(cell.rjust(width) for cell, width in zip(row, widths)).rstrip() for row in [headers] + body]
    return "\n".join(header_lines(solutions) + [""] + table + [""] + diagnostic_lines(solutions)) + "\n"


def render_latex(solutions: Sequence[Solution], rows: int | None = None) -> str:
    """The closed forms as LaTeX equations and a tabular of the samples (TERMINAL_ROWS rows unless `rows`)."""
    out = []
    for solution in solutions:
        out.append(f"% {latex_text(solution.system.name)}, mu = {_short(solution.mu)}")
        if solution.closed_form is not None:
            out.append("\\begin{align*}")
            entries = []
            for name, expr in solution.closed_form.items():
                entries.append(f"  {_latex_name(name)}(t) &= {latex_expression(expr)}")
            out.append(" \\\\\n".join(entries))
            out.append("\\end{align*}")
    headers, body = _cells(solutions, TERMINAL_ROWS if rows is None else rows, 6, units=False)
    out.append("\\begin{tabular}{" + "r" * len(headers) + "}")
    out.append(" & ".join(f"${_latex_name(h, unit)}$" for h, unit in zip(headers, column_units(solutions))) + " \\\\ \\hline")
    out.extend(" & ".join(row) + " \\\\" for row in body)
    out.append("\\end{tabular}")
    return "\n".join(out) + "\n"


def _latex_name(name: str, unit: str = "") -> str:
    import sympy

    label, _, rest = name.partition(" (mu=")
    if label.startswith("dot(") and label.endswith(")"):
        text = f"\\dot{{{sympy.latex(sympy.Symbol(label[4:-1]))}}}"
    else:
        text = sympy.latex(sympy.Symbol(label))
    # the unit is the canonical text of the system's units, set by unit_latex (never the file's own string)
    if unit:
        from holocon.io.units import unit_latex

        text += f"\\ [{unit_latex(unit)}]"
    return text + (f"\\ (\\mu={rest[:-1]})" if rest else "")

