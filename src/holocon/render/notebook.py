"""Derivations and solutions in Jupyter: Markdown and LaTeX with typeset formulas, pandas and xarray tables.

The sections are those of the text and LaTeX reports (render/sections.py decides what they say,
render/latex.py how a formula is typeset); this module only lays them out for a notebook. Every
formula goes into `$$\\begin{aligned} ... \\end{aligned}$$`, which MathJax (JupyterLab, Notebook,
nbconvert's HTML), KaTeX (VS Code) and pdflatex (nbconvert's PDF) all typeset. There is no HTML
form: a frontend prefers HTML to Markdown and LaTeX, and not every frontend typesets math in HTML.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Any

import sympy

from holocon.model import Derivation, Solution
from holocon.render.latex import TITLES, block_body, block_title, escape, math
from holocon.render.sections import Block, Line, Row, blocks

if TYPE_CHECKING:
    import pandas
    import xarray

TABLE_ROWS = 11  # rows of samples shown in a notebook, as in a terminal; to_pandas() has them all
SIGNIFICANT_DIGITS = 6
_MARKDOWN_SPECIAL = re.compile(r"([\\`*_\[\]<>|$~])")
_TEXT_ESCAPES = {r"\textasciicircum{}": "^", r"\textasciitilde{}": "~", r"\textbar{}": "|", r"\_": "_"}
_ALIGN = re.compile(r"\\begin\{align\*\}\n?(.*?)\n?\\end\{align\*\}", re.DOTALL)


def _untagged(body: str) -> str:
    """The report's right-margin notes (`\\tag*{...}`) as a last aligned column: MathJax and KaTeX refuse tags in aligned."""
    marker = r" \tag*{"
    pieces, start = [], 0
    while (found := body.find(marker, start)) >= 0:
        close = _closing_brace(body, found + len(marker) - 1)
        pieces += [body[start:found], r" && \text{", body[found + len(marker):close], "}"]
        start = close + 1
    return "".join(pieces) + body[start:]


def _closing_brace(text: str, opening: int) -> int:
    """The index of the brace that closes the one at `opening` (escaped braces skipped)."""
    depth = 0
    for index in range(opening, len(text)):
        if text[index - 1] == "\\":
            continue
        depth += {"{": 1, "}": -1}.get(text[index], 0)
        if depth == 0:
            return index
    return len(text) - 1


def _display(body: str) -> str:
    """A display formula every notebook frontend typesets (and pdflatex compiles)."""
    return f"$$\n\\begin{{aligned}}\n{body}\n\\end{{aligned}}\n$$"


def _markdown_text(text: str) -> str:
    """Prose with the characters Markdown (or its math) would interpret escaped."""
    return _MARKDOWN_SPECIAL.sub(r"\\\1", " ".join(text.split()))


def _is_prose(row: Row) -> bool:
    return isinstance(row, Line) and all(isinstance(part, str) for part in row.parts)


def _runs(block: Block) -> Iterator[tuple[bool, tuple[Row, ...]]]:
    """The block's rows in runs: (True, prose rows) and (False, formula rows), in order."""
    run: list[Row] = []
    prose = False
    for row in block.rows:
        if run and _is_prose(row) != prose:
            yield prose, tuple(run)
            run = []
        prose = _is_prose(row)
        run.append(row)
    if run:
        yield prose, tuple(run)


def _formulas(block: Block, rows: tuple[Row, ...], markdown: bool) -> str:
    """Formula rows typeset by the LaTeX report, as display math."""
    body = block_body(Block(block.name, block.title, rows))
    if markdown:
        # MathJax sets \text{...} literally: pdflatex's escapes of prose characters would show
        for escaped, char in _TEXT_ESCAPES.items():
            body = body.replace(escaped, char)
    return "\n".join(_display(_untagged(match.group(1))) for match in _ALIGN.finditer(body))


def _prose_text(rows: tuple[Row, ...]) -> list[str]:
    return ["".join(part for part in row.parts if isinstance(part, str)) for row in rows if isinstance(row, Line)]


def _markdown_title(block: Block) -> str:
    # the LaTeX headings carry inline $math$, which Markdown typesets too
    return TITLES[block.name].replace("--", "–") if block.name in TITLES else _markdown_text(block.title)


def derivation_markdown(derivation: Derivation, sections: Sequence[str] | None = None) -> str:
    """The derivation report as Markdown: a heading per section, prose, and typeset formulas."""
    out = []
    for block in blocks(derivation, sections):
        out.append(f"#### {_markdown_title(block)}")
        for prose, rows in _runs(block):
            if prose:
                out.extend(_markdown_text(text) for text in _prose_text(rows))
            else:
                out.append(_formulas(block, rows, markdown=True))
    return "\n\n".join(out) + "\n"


def derivation_latex(derivation: Derivation, sections: Sequence[str] | None = None) -> str:
    """The derivation report as LaTeX for a notebook: bold headings and prose, display formulas."""
    out = []
    for block in blocks(derivation, sections):
        out.append(_display(rf"&\textbf{{{block_title(block)}}}"))
        for prose, rows in _runs(block):
            if prose:
                out.extend(escape(text) for text in _prose_text(rows))
            else:
                out.append(_formulas(block, rows, markdown=False))
    return "\n\n".join(out) + "\n"


def derivation_text(derivation: Derivation) -> str:
    """The plain-text report (IPython's text/plain form)."""
    from holocon.render.text import render_derivation

    return render_derivation(derivation, styled=False)


# --- solutions --------------------------------------------------------------------------------------


def _number(value: float) -> str:
    return f"{value:.{SIGNIFICANT_DIGITS}g}"


def _name(name: str) -> str:
    """A sample's name typeset: y, \\dot{y}, \\lambda_{1}."""
    return math(sympy.Symbol(name))


def _assignments(values: dict[str, float]) -> str:
    return ", ".join(f"{_name(name)} = {_number(value)}" for name, value in values.items())


def _time_name(solution: Solution) -> str:
    # a solve from the code cache carries a SystemInfo (plain names) instead of the System
    return getattr(solution.system, "time_name", None) or solution.system.time.name


def _closed_form(solution: Solution) -> str:
    """The closed form at the numbers used, its floats shortened as in the LaTeX table."""
    from holocon.render.table import latex_expression

    time = _name(_time_name(solution))
    rows = [rf"{_name(name)}({time}) &= {latex_expression(expr)}" for name, expr in solution.closed_form.items()]
    return _display(" \\\\\n".join(rows))


def _method_line(solution: Solution) -> str:
    """The solve report's line on the method: closed form, or none and why."""
    from holocon.render.table import header_lines

    return next(line for line in header_lines([solution]) if line.startswith("mu = "))


def _table(solution: Solution, rows: int) -> tuple[list[str], list[list[str]]]:
    """Typeset column names and the formatted cells of `rows` samples spread over the whole time span."""
    from holocon.render.table import columns, row_indices

    spec = columns([solution])
    headers = [_name(_time_name(solution))] + [_name(key) for _, _, key in spec]
    body = [
        [_number(solution.times[i])] + [_number(solution.samples[key][i]) for _, _, key in spec]
        for i in row_indices(len(solution.times), rows)
    ]
    return headers, body


def _diagnostics(solution: Solution) -> str:
    from holocon.render.table import diagnostic_lines

    return diagnostic_lines([solution])[0]


def _title(solution: Solution) -> str:
    system = solution.system
    return f"{system.name}: {system.title}" if system.title else system.name


def solution_markdown(solution: Solution, rows: int = TABLE_ROWS) -> str:
    """The solve report as Markdown: system, parameters, initial state, closed form, samples, diagnostics."""
    headers, body = _table(solution, rows)
    out = [
        f"#### {_markdown_text(_title(solution))}",
        f"parameters: ${_assignments(dict(solution.parameters))}$" if solution.parameters else "parameters: none",
        f"initial: ${_assignments(dict(solution.initial))}$",
        _markdown_text(_method_line(solution)),
    ]
    if solution.closed_form is not None:
        out.append(_closed_form(solution))
    table = ["| " + " | ".join(f"${h}$" for h in headers) + " |", "|" + "---:|" * len(headers)]
    table.extend("| " + " | ".join(row) + " |" for row in body)
    out.append("\n".join(table))
    if rows < len(solution.times):
        out.append(f"{len(body)} of {len(solution.times)} samples; `to_pandas()` has them all")
    out.append(_markdown_text(_diagnostics(solution)))
    return "\n\n".join(out) + "\n"


def solution_latex(solution: Solution, rows: int = TABLE_ROWS) -> str:
    """The solve report as LaTeX for a notebook: the closed form and an array of samples, typeset."""
    headers, body = _table(solution, rows)
    parameters = _assignments(dict(solution.parameters)) if solution.parameters else r"\text{none}"
    out = [
        _display(rf"&\textbf{{{escape(_title(solution))}}} \\ &\text{{parameters: }} {parameters} \\ "
                 rf"&\text{{initial: }} {_assignments(dict(solution.initial))}"),
        escape(_method_line(solution)),
    ]
    if solution.closed_form is not None:
        out.append(_closed_form(solution))
    array = [r"\begin{array}{" + "r" * len(headers) + "}", " & ".join(headers) + r" \\ \hline"]
    array.extend(" & ".join(row) + r" \\" for row in body)
    array.append(r"\end{array}")
    out.append("$$\n" + "\n".join(array) + "\n$$")
    out.append(escape(_diagnostics(solution)))
    return "\n\n".join(out) + "\n"


def solution_text(solution: Solution, rows: int = TABLE_ROWS) -> str:
    """The plain-text solve report (IPython's text/plain form)."""
    from holocon.render.table import render_plain

    return render_plain([solution], rows)


def _attributes(solution: Solution) -> dict[str, Any]:
    """What the samples are of: the system, mu, the method and every parameter value."""
    system = solution.system
    attributes: dict[str, Any] = {
        "system": system.name, "title": system.title, "mu": float(solution.mu),
        "method": str(solution.diagnostics.get("method", "")),
    }
    attributes.update({f"parameter_{name}": float(value) for name, value in solution.parameters.items()})
    return attributes


def solution_frame(solution: Solution) -> pandas.DataFrame:
    """One row per sample, indexed by time; a column per coordinate, velocity dot(q) and multiplier."""
    import pandas as pd

    index = pd.Index(solution.times, name=_time_name(solution))
    frame = pd.DataFrame({name: list(values) for name, values in solution.samples.items()}, index=index)
    frame.attrs.update(_attributes(solution))
    return frame


def solution_dataset(solution: Solution) -> xarray.Dataset:
    """The samples as an xarray Dataset along the time dimension, with the system, mu and parameters as attributes."""
    import numpy as np
    import xarray as xr

    time = _time_name(solution)
    variables = {name: (time, np.asarray(values, dtype=float)) for name, values in solution.samples.items()}
    return xr.Dataset(variables, coords={time: np.asarray(solution.times, dtype=float)}, attrs=_attributes(solution))
