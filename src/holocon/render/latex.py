"""LaTeX report of a derivation: align* sections, or a complete document that compiles with pdflatex."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

import sympy

from holocon.escape import latex_text
from holocon.io.expr import as_expr
from holocon.model import Derivation
from holocon.render import layout, prose
from holocon.render.layout import LINE_EM, QUAD
from holocon.render.sections import (
    Block,
    Entry,
    Label,
    Line,
    Relation,
    UnitMark,
    blocks,
    display_names,
    unit_after_value,
)

NUMBER = re.compile(r"-?\d+(\.\d*)?(e[-+]?\d+)?")

# Headings in LaTeX; a section without an entry gets its plain title, escaped.
TITLES: Mapping[str, str] = {
    "lagrangian": r"Lagrangian $L = (T - V)\, e^{\mu t}$",
    "constraints": r"Constraints $f_k(q, t) = 0$",
    "equations": r"Equations of motion (Euler--Lagrange with multipliers $\lambda_k$)",
    "accelerations": "Accelerations",
    "linear-system": r"Accelerations left implicit: $M \ddot{q} - J^T \Lambda = F$, $J \ddot{q} = -c$",
    "multipliers": r"Multipliers $\lambda_k$",
    "constraint-forces": r"Constraint forces $F_i = \sum_k \lambda_k\, \partial f_k / \partial q_i$",
    "momenta": r"Canonical momenta $p_i = \partial L / \partial \dot{q}_i$",
    "mu-zero": r"Limit $\mu \to 0$",
    "hamiltonian": r"Hamiltonian $H(q, p, t) = \sum_i p_i \dot{q}_i - L$ and Hamilton's equations with multipliers",
    "reduced": "Reduced system in the independent coordinates",
    "energy": r"Energy balance $E = T + V$, $\dot{E} = P_\mu + P_Q + P_f + P_t$",
}

# amssymb and eucal (both amsfonts, like amsmath's fonts) for what sympy prints for names such as xfrak
# (\mathfrak), xscr (\mathscr: Euler script, as mathrsfs's fonts are often missing), beth, eth, hslash, mho.
PREAMBLE = r"""\documentclass[11pt]{article}
\usepackage[utf8]{inputenc}
\usepackage[T1]{fontenc}
\usepackage{amsmath}
\usepackage{amssymb}
\usepackage{textcomp}
\usepackage[mathscr]{eucal}
\usepackage[margin=2cm]{geometry}
\allowdisplaybreaks
\setlength{\emergencystretch}{3em}
\setlength{\parindent}{0pt}
\begin{document}
"""


def escape(text: str) -> str:
    """Prose made safe for LaTeX (holocon.escape.latex_text): specials escaped, characters pdflatex cannot set replaced."""
    return latex_text(text)


def math(expr: sympy.Basic) -> str:
    """sympy's LaTeX with dots for velocities and accelerations (\\dot{\\theta}, \\ddot{y})."""
    names = {symbol: sympy.latex(display) for symbol, display in display_names(expr).items()}
    return sympy.latex(expr, symbol_names=names)


def _lhs(lhs: sympy.Expr | Label | Entry) -> str:
    if isinstance(lhs, Entry):
        # the forcing vector is F in the displayed equation M qdd - J^T Lambda = F
        base = {"forcing": "F", "M dot(q)": r"(M \dot{q})"}.get(lhs.base, lhs.base)
        return f"{base}_{{{', '.join(str(i) if isinstance(i, int) else math(i) for i in lhs.indices)}}}"
    if isinstance(lhs, Label):
        return f"{lhs.base}_{{{math(lhs.index)}}}"
    return math(lhs)


def unit(text: str) -> str:
    """A canonical unit text as LaTeX math (holocon.io.units.unit_latex): \\mathrm{m}/\\mathrm{s}^{2}."""
    from holocon.io.units import unit_latex

    return unit_latex(text)


def _row_lhs(row: Relation) -> str:
    """The left-hand side with the row's unit after it when the value is an expression: \\ddot{y}\\,[\\mathrm{m}/\\mathrm{s}^{2}]."""
    lhs = _lhs(row.lhs)
    return lhs + rf"\,[{unit(row.unit)}]" if row.unit and not unit_after_value(row) else lhs


def _value_unit(row: Relation) -> str:
    """The unit after a number (m = 0.3\\,\\mathrm{kg}), or nothing."""
    return rf"\,{unit(row.unit)}" if row.unit and unit_after_value(row) else ""


def display_lines(expr: sympy.Expr | str, budget: float = LINE_EM, first: float | None = None) -> list[str]:
    """The right-hand side as one display line, or several of at most `budget` em when it is long (render/layout)."""
    if isinstance(expr, str):
        return [expr if NUMBER.fullmatch(expr) else rf"\text{{{escape(expr)}}}"]
    return layout.lines(as_expr(expr), math, budget, first)


def _annotation(row: Relation) -> str:
    # a tag sits at the right margin, or on a line of its own below when the formula leaves no room for it
    parts = []
    if row.tag is not None:
        parts.append(f"$({math(row.tag)})$")
    if row.note:
        parts.append(prose.typeset(row.note))
    return r" \tag*{" + r"\quad ".join(parts) + "}" if parts else ""


def _relation_rows(row: Relation, split: bool, column: float) -> list[str]:
    """The display lines of `lhs = rhs`; `column` is the width of the block's left-hand sides (align* lines them up)."""
    lhs = _row_lhs(row)
    if not split or isinstance(row.lhs, (Label, Entry)):
        room = LINE_EM - column - 1.4
        lines = display_lines(row.rhs, room - QUAD, room)
        lines[-1] += _value_unit(row)
        return [f"{lhs} &= {lines[0]}{_annotation(row)}"] + [rf"&\quad {line}" for line in lines[1:]]
    # a long left-hand side (an equation of motion) gets lines of its own, '=' starts the next one
    left = display_lines(row.lhs, LINE_EM - QUAD)
    if row.unit and not unit_after_value(row):
        left[-1] += rf"\,[{unit(row.unit)}]"
    lines = display_lines(row.rhs, LINE_EM - QUAD, LINE_EM - QUAD - 1.4)
    lines[-1] += _value_unit(row)
    return [f"&{left[0]}", *(rf"&\quad {line}" for line in left[1:]),
            rf"&\quad = {lines[0]}{_annotation(row)}", *(rf"&\quad {line}" for line in lines[1:])]


def _column(block: Block, split: bool) -> float:
    """The width of the left-hand sides in the first column of a block (on the split layout: labels and entries), in em."""
    return max((layout.width(_row_lhs(row)) for row in block.rows
                if isinstance(row, Relation) and (not split or isinstance(row.lhs, (Label, Entry)))), default=0.0)


def _too_wide(row: Relation | Line) -> bool:
    """Whether `lhs = rhs` of a row does not fit on one line with its left-hand side, which is long itself."""
    if not isinstance(row, Relation) or isinstance(row.lhs, (Label, Entry)):
        return False
    left = layout.width(_row_lhs(row))
    return left > LINE_EM / 3 and left + layout.width(display_lines(row.rhs, float("inf"))[0]) + 1.4 > LINE_EM


def _line_row(row: Line) -> str:
    pieces = []
    for part in row.parts:
        if isinstance(part, UnitMark):
            pieces.append(rf"\,[{unit(part.text)}]")
        elif isinstance(part, str):
            pieces.append(rf"\text{{{prose.typeset(part)}}}" if part.strip() else r"\ ")
        elif isinstance(part, tuple):
            pieces.append(", ".join(math(item) for item in part) if part else r"\text{(none)}")
        else:
            pieces.append(math(part))
    return "&" + " ".join(pieces)


def _is_prose(row: Relation | Line) -> bool:
    return isinstance(row, Line) and all(isinstance(part, str) for part in row.parts)


def block_body(block: Block) -> str:
    """A section's content: prose as paragraphs, formulas in align* environments."""
    out: list[str] = []
    math_rows: list[str] = []
    # one long left-hand side puts every row of the section on the split layout: align* sets the
    # column left of & as wide as the widest left-hand side
    split = any(_too_wide(row) for row in block.rows)
    column = _column(block, split)

    def flush() -> None:
        if math_rows:
            out.append("\\begin{align*}\n" + " \\\\\n".join(math_rows) + "\n\\end{align*}")
            math_rows.clear()

    for row in block.rows:
        if _is_prose(row):
            flush()
            out.append(prose.typeset("".join(row.parts)) + "\n")  # type: ignore[arg-type]
        elif isinstance(row, Line):
            math_rows.append(_line_row(row))
        else:
            math_rows.extend(_relation_rows(row, split, column))
    flush()
    return "\n".join(out) + "\n"


def block_title(block: Block) -> str:
    """The LaTeX heading of a section."""
    return TITLES.get(block.name, escape(block.title))


def render_derivation(derivation: Derivation, standalone: bool = False, sections: Sequence[str] | None = None) -> str:
    """The derivation as a LaTeX fragment of align* sections, or a complete document when `standalone`."""
    heading = r"\section*{%s}" if standalone else r"\paragraph{%s}"
    parts = [f"{heading % block_title(block)}\n{block_body(block)}" for block in blocks(derivation, sections)]
    body = "\n".join(parts)
    if not standalone:
        return f"% holocon derivation of {escape(derivation.system.name)}\n{body}"
    return PREAMBLE + body + "\\end{document}\n"
