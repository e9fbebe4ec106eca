"""LaTeX report of a derivation: align* sections, or a complete document that compiles with pdflatex."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

import sympy

from holocon.escape import latex_text
from holocon.io.expr import as_expr
from holocon.model import Derivation
from holocon.render.sections import Block, Entry, Label, Line, Relation, blocks, display_names

NUMBER = re.compile(r"-?\d+(\.\d*)?(e[-+]?\d+)?")
LINE_LIMIT = 72  # glyphs (estimated by `_width`) on one display line before a long sum is broken
_INVISIBLE = re.compile(r"\\(?:left|right|dot|ddot|Bigl|Bigr|Big|frac|quad)(?![a-zA-Z])|[{}_^\s]")
_COMMAND = re.compile(r"\\[a-zA-Z]+")
_OPERATORS = {"sin", "cos", "tan", "cot", "sec", "csc", "sinh", "cosh", "tanh", "coth", "exp", "log", "ln",
              "asin", "acos", "atan", "arcsin", "arccos", "arctan", "operatorname", "sign"}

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
        base = "F" if lhs.base == "forcing" else lhs.base
        return f"{base}_{{{', '.join(str(i) if isinstance(i, int) else math(i) for i in lhs.indices)}}}"
    if isinstance(lhs, Label):
        return f"{lhs.base}_{{{math(lhs.index)}}}"
    return math(lhs)


def _width(tex: str) -> int:
    """A rough count of the glyphs `tex` sets (commands such as \\theta count as one)."""
    def glyphs(match: re.Match[str]) -> str:
        command = match.group(0)
        if _INVISIBLE.fullmatch(command):
            return command
        return "x" * (len(command) - 1) if command[1:] in _OPERATORS else "x"

    return len(_INVISIBLE.sub("", _COMMAND.sub(glyphs, tex)))


def _sum_lines(add: sympy.Expr, used: int = 0) -> list[str]:
    """The terms of a sum as display lines of about LINE_LIMIT glyphs, `used` of them taken on the first line."""
    lines: list[str] = []
    current = ""
    budget = LINE_LIMIT - used
    for index, term in enumerate(add.as_ordered_terms()):
        text = math(term)
        if index == 0:
            piece = text
        elif text.startswith("-"):
            piece = "- " + text[1:].lstrip()
        else:
            piece = "+ " + text
        if current and _width(current) + _width(piece) > budget:
            lines.append(current)
            current = "{}" + piece  # {} keeps the binary spacing of + and - at a line start
            budget = LINE_LIMIT
        else:
            current = f"{current} {piece}" if current else piece
    lines.append(current)
    return lines


def _factored_lines(expr: sympy.Expr, used: int = 0) -> list[str]:
    """A product or sum as lines: the longest sum among the factors is broken, the rest stays in front."""
    if isinstance(expr, sympy.Add):
        return _sum_lines(expr, used)
    factors = sympy.Mul.make_args(expr)
    sums = [factor for factor in factors if isinstance(factor, sympy.Add)]
    if not sums:
        return [math(expr)]
    longest = max(sums, key=lambda factor: len(math(factor)))
    rest = sympy.Mul(*(factor for factor in factors if factor is not longest))
    prefix = "" if rest == 1 else ("-" if rest == -1 else math(rest) + " ")
    lines = _sum_lines(longest, used + _width(prefix) + 1)
    lines[0] = prefix + r"\Bigl(" + lines[0]
    lines[-1] += r"\Bigr)"
    return lines


def _enclosed(lines: list[str], expr: sympy.Expr) -> list[str]:
    """Lines of a numerator or denominator, bracketed so that a following or leading / is unambiguous."""
    opening, closing = (r"\Bigl(", r"\Bigr)") if isinstance(expr, sympy.Add) else (r"\Bigl[", r"\Bigr]")
    if not isinstance(expr, (sympy.Add, sympy.Mul)):
        return lines
    return [opening + lines[0], *lines[1:-1], lines[-1] + closing] if len(lines) > 1 else [opening + lines[0] + closing]


def display_lines(expr: sympy.Expr | str) -> list[str]:
    """The right-hand side as one display line, or several when it is long (a sum broken between terms)."""
    if isinstance(expr, str):
        return [expr if NUMBER.fullmatch(expr) else rf"\text{{{escape(expr)}}}"]
    whole = math(expr)
    if _width(whole) <= LINE_LIMIT:
        return [whole]
    numerator, denominator = sympy.fraction(as_expr(expr))
    below = math(denominator)
    short = _width(below) <= LINE_LIMIT // 2
    top = _factored_lines(numerator, _width(below) + 2 if short and denominator != 1 else 0)
    if denominator == 1:
        return top
    if short:
        if isinstance(numerator, sympy.Add):
            top = _enclosed(top, numerator)
        top[0] = rf"\frac{{1}}{{{below}}} " + top[0]
        return top
    top = _enclosed(top, numerator)
    bottom = _enclosed(_factored_lines(denominator), denominator)
    return top + [r"\Big/ " + bottom[0], *bottom[1:]]


def _annotation(row: Relation) -> str:
    parts = []
    if row.tag is not None:
        parts.append(f"({math(row.tag)})")
    if row.note:
        parts.append(rf"\text{{{escape(row.note)}}}")
    return " && " + r"\quad ".join(parts) if parts else ""


def _too_wide(row: Relation | Line) -> bool:
    """Whether `lhs = rhs` of a row does not fit on one line with its left-hand side."""
    if not isinstance(row, Relation) or isinstance(row.lhs, (Label, Entry)):
        return False
    left = _width(_lhs(row.lhs))
    return left > LINE_LIMIT // 3 and left + _width(display_lines(row.rhs)[0]) + _width(_annotation(row)) + 4 > LINE_LIMIT


def _relation_rows(row: Relation, split: bool) -> list[str]:
    lines = display_lines(row.rhs)
    lhs = _lhs(row.lhs)
    if not split or isinstance(row.lhs, (Label, Entry)):
        first = f"{lhs} &= {lines[0]}{_annotation(row)}"
        return [first] + [rf"&\quad {line}" for line in lines[1:]]
    # a long left-hand side (an equation of motion) gets lines of its own, '=' starts the next one
    left = display_lines(row.lhs)
    return [f"&{left[0]}", *(rf"&\quad {line}" for line in left[1:]),
            rf"&\quad = {lines[0]}{_annotation(row)}", *(rf"&\quad {line}" for line in lines[1:])]


def _line_row(row: Line) -> str:
    pieces = []
    for part in row.parts:
        if isinstance(part, str):
            pieces.append(rf"\text{{{escape(part)}}}" if part.strip() else r"\ ")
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

    def flush() -> None:
        if math_rows:
            out.append("\\begin{align*}\n" + " \\\\\n".join(math_rows) + "\n\\end{align*}")
            math_rows.clear()

    for row in block.rows:
        if _is_prose(row):
            flush()
            out.append(escape("".join(row.parts)) + "\n")  # type: ignore[arg-type]
        elif isinstance(row, Line):
            math_rows.append(_line_row(row))
        else:
            math_rows.extend(_relation_rows(row, split))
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
