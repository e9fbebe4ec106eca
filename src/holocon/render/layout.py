"""Display lines of long formulas: an estimate of the width LaTeX sets, and a breaker that keeps every line within it.

LaTeX's align* does not break a formula; render/latex hands every right-hand side through `lines`, which
breaks a sum between its terms, a product between its factors and a fraction into (1/den) times its
numerator or numerator / denominator, recursively, so that a term longer than a line is broken inside it.
Widths are estimated in em of the 11 pt document (`width`), from the TeX that sympy prints.
"""

from __future__ import annotations

import re
from collections.abc import Callable

import sympy

# the text width of the 11 pt article with 2 cm margins on A4 is 43.9 em; the estimate is rough, so some is kept back
LINE_EM = 38.0
SCRIPT = 0.7  # the size of sub- and superscripts and of the parts of a fraction inside a fraction
QUAD = 1.0  # the indent of a continuation line

Printer = Callable[[sympy.Basic], str]

_TOKEN = re.compile(r"\\[a-zA-Z]+|\\.|[{}^_]|\s+|.")
_OPERATOR_NAMES = frozenset({
    "sin", "cos", "tan", "cot", "sec", "csc", "sinh", "cosh", "tanh", "coth", "exp", "log", "ln", "asin", "acos",
    "atan", "arcsin", "arccos", "arctan", "sign", "min", "max",
})
_ACCENTS = frozenset({"dot", "ddot", "mathrm", "mathit", "mathbf", "operatorname", "text", "mathfrak", "mathscr",
                      "mathcal", "boldsymbol", "hat", "bar", "tilde", "vec", "overline", "sqrt"})
_NOTHING = frozenset({"left", "right", "Bigl", "Bigr", "Big", "bigl", "bigr", "biggl", "biggr", "displaystyle"})
_SPACES = {"quad": 1.0, "qquad": 2.0, ",": 0.17, ";": 0.28, ":": 0.22, " ": 0.33, "!": -0.17}
_WIDE = {"+": 1.22, "-": 1.22, "=": 1.34, "<": 1.34, ">": 1.34, ",": 0.45, "(": 0.39, ")": 0.39, "[": 0.28,
         "]": 0.28, "/": 0.5, "|": 0.28, ".": 0.28, "'": 0.3}


def width(tex: str) -> float:
    """The estimated width, in em, of `tex` set in display math (\\frac: the wider of its parts)."""
    tokens = [token for token in _TOKEN.findall(tex) if not token.isspace()]
    return _group_width(tokens, 0, len(tokens), 1.0)[0]


def _argument(tokens: list[str], start: int) -> tuple[int, int, int]:
    """The span (begin, end) of the group or token at `start`, and the index after it."""
    if start >= len(tokens):
        return start, start, start
    if tokens[start] != "{":
        return start, start + 1, start + 1
    depth = 0
    for index in range(start, len(tokens)):
        depth += {"{": 1, "}": -1}.get(tokens[index], 0)
        if depth == 0:
            return start + 1, index, index + 1
    return start + 1, len(tokens), len(tokens)


def _group_width(tokens: list[str], start: int, end: int, scale: float) -> tuple[float, int]:
    total = 0.0
    index = start
    while index < end:
        token = tokens[index]
        if token in ("^", "_"):
            begin, stop, index = _argument(tokens, index + 1)
            total += _group_width(tokens, begin, stop, scale * SCRIPT)[0]
            continue
        if token == "{":
            begin, stop, index = _argument(tokens, index)
            total += _group_width(tokens, begin, stop, scale)[0]
            continue
        index += 1
        if token == "}":
            continue
        if token.startswith("\\"):
            name = token[1:]
            if name == "frac":
                begin, stop, index = _argument(tokens, index)
                top = _group_width(tokens, begin, stop, scale * (SCRIPT if scale < 1 else 1.0))[0]
                begin, stop, index = _argument(tokens, index)
                bottom = _group_width(tokens, begin, stop, scale * (SCRIPT if scale < 1 else 1.0))[0]
                total += max(top, bottom) + 0.2 * scale
            elif name in _NOTHING:
                if name in ("left", "right") and index < end:
                    total += _WIDE.get(tokens[index], 0.4) * scale if tokens[index] != "." else 0.0
                    index += 1
            elif name in _ACCENTS:
                continue  # the argument that follows is counted
            elif name in _SPACES:
                total += _SPACES[name] * scale
            elif name in _OPERATOR_NAMES:
                total += (0.45 * len(name) + 0.17) * scale
            elif name in ("cdot", "times", "pm", "mp"):
                total += 1.22 * scale
            else:
                total += 0.6 * scale  # a Greek letter or a symbol
            continue
        total += _WIDE.get(token, 0.52) * scale
    return total, index


def _signed(text: str) -> tuple[str, str]:
    """('-', rest) for a printed term starting with a minus sign, else ('+', text)."""
    return ("-", text[1:].lstrip()) if text.startswith("-") else ("+", text)


def lines(expr: sympy.Expr, printer: Printer, budget: float = LINE_EM, first: float | None = None) -> list[str]:
    """`expr` printed as display lines of at most `budget` em (the first of at most `first`), broken where needed.

    A part that cannot be broken (a long function argument, a single power) stays whole on its line.
    """
    first = budget if first is None else first
    whole = printer(expr)
    if width(whole) <= first:
        return [whole]
    if isinstance(expr, sympy.Add):
        return _sum(expr, printer, budget, first)
    if isinstance(expr, sympy.Mul):
        return _product(expr, printer, budget, first)
    if isinstance(expr, sympy.Pow) and isinstance(expr.base, sympy.Add) and expr.exp.is_positive:
        inner = lines(expr.base, printer, budget, first - 1.0)
        return _bracketed(inner, r"\Bigl(", r"\Bigr)^{" + printer(expr.exp) + "}")
    return [whole]


def _bracketed(inner: list[str], opening: str, closing: str) -> list[str]:
    if len(inner) == 1:
        return [opening + inner[0] + closing]
    return [opening + inner[0], *inner[1:-1], inner[-1] + closing]


Piece = str | Callable[[float], list[str]]  # a piece of a line, or lines made to fit a first line of the given room


def _join(pieces: list[Piece], budget: float, first: float, glue: str) -> list[str]:
    """Pieces packed onto lines; a piece starting a continuation line gets `glue` in front.

    A piece that is itself several lines continues the current line when enough of it is left, else starts a new one.
    """
    out: list[str] = []
    current = ""
    room = first

    def joined(head: str) -> str:
        return f"{glue}{head}" if current == glue else f"{current} {head}".strip()

    for piece in pieces:
        left = room - width(current) - 0.3
        if isinstance(piece, str):
            if current and current != glue and width(piece) > left:
                out.append(current)
                current, room = glue, budget
            current = joined(piece)
            continue
        if current and current != glue and left < 0.4 * budget:
            out.append(current)
            current, room = glue, budget
            left = budget - width(glue)
        made = piece(left)
        current = joined(made[0])
        if len(made) > 1:
            out.append(current)
            out.extend(made[1:-1])
            current, room = made[-1], budget
    out.append(current)
    return out


def _sum(expr: sympy.Add, printer: Printer, budget: float, first: float) -> list[str]:
    """A sum broken between terms; a term too long for a line is broken inside it."""
    pieces: list[Piece] = []
    for index, term in enumerate(expr.as_ordered_terms()):
        sign, text = _signed(printer(term))
        negated = sign == "-"
        lead = ("- " if negated else "") if index == 0 else f"{sign} "
        if width(lead + text) <= budget:
            pieces.append(lead + text)
            continue

        def broken(room: float, lead: str = lead, part: sympy.Expr = -term if negated else term) -> list[str]:
            inner = lines(part, printer, budget, room - width(lead))
            return [lead + inner[0], *inner[1:]]

        pieces.append(broken)
    # {} keeps the binary spacing of + and - at a line start
    return _join(pieces, budget, first, "{}")


def _product(expr: sympy.Mul, printer: Printer, budget: float, first: float) -> list[str]:
    """A fraction as (1/den) times the broken numerator, or numerator / denominator; a product between factors."""
    sign = ""
    if expr.could_extract_minus_sign():
        sign, expr = "- ", -expr
    numerator, denominator = sympy.fraction(expr)
    if denominator != 1:
        below = printer(denominator)
        if width(below) <= budget / 2:
            coefficient, rest = numerator.as_coeff_Mul()
            front = rf"\frac{{{printer(coefficient) if coefficient != 1 else '1'}}}{{{below}}} "
            if rest == 1:
                return [sign + front]
            inner = lines(rest, printer, budget, first - width(sign + front) - 1.0)
            if isinstance(rest, sympy.Add) and len(inner) > 1:
                inner = _bracketed(inner, r"\Bigl(", r"\Bigr)")
            elif isinstance(rest, sympy.Add):
                inner = [rf"\left({inner[0]}\right)"]
            return [sign + front + inner[0], *inner[1:]]
        top = _enclosed(numerator, lines(numerator, printer, budget, first - width(sign) - 1.0))
        bottom = _enclosed(denominator, lines(denominator, printer, budget, budget - 2.0))
        return [sign + top[0], *top[1:], r"\Big/ " + bottom[0], *bottom[1:]]
    pieces: list[Piece] = []
    for factor in expr.as_ordered_factors():
        text = printer(factor)
        if isinstance(factor, sympy.Add):
            text = rf"\left({text}\right)"
        if width(text) <= budget / 2:
            pieces.append(text)
            continue

        def broken(room: float, factor: sympy.Expr = factor) -> list[str]:
            if isinstance(factor, sympy.Add):
                return _bracketed(lines(factor, printer, budget - 1.0, room - 1.0), r"\Bigl(", r"\Bigr)")
            return lines(factor, printer, budget, room)

        pieces.append(broken)
    # a product continued on the next line is marked with a times sign
    out = _join(pieces, budget, first - width(sign), r"{}\times ")
    out[0] = sign + out[0]
    return out


def _enclosed(expr: sympy.Expr, inner: list[str]) -> list[str]:
    """The lines of a numerator or denominator, bracketed when they are a sum or product next to '/'."""
    if not isinstance(expr, (sympy.Add, sympy.Mul)):
        return inner
    return _bracketed(inner, r"\Bigl(", r"\Bigr)") if isinstance(expr, sympy.Add) else _bracketed(inner, r"\Bigl[", r"\Bigr]")


def tex_lines(tex: str, budget: float = LINE_EM, first: float | None = None) -> list[str]:
    """Printed TeX (no sympy expression at hand) broken before its top-level + and -, lines of at most `budget` em."""
    first = budget if first is None else first
    if width(tex) <= first:
        return [tex]
    terms: list[str] = []
    depth = 0
    current = ""
    for token in _TOKEN.findall(tex):
        if token in ("{", r"\left"):
            depth += 1
        elif token in ("}", r"\right"):
            depth -= 1
        if depth == 0 and token in ("+", "-") and current.strip():
            terms.append(current.strip())
            current = ""
        current += token
    terms.append(current.strip())
    out: list[str] = []
    line, room = "", first
    for term in terms:
        if line and width(line) + width(term) + 0.3 > room:
            out.append(line)
            line, room = "{}", budget
        line = f"{line}{term}" if line == "{}" else f"{line} {term}".strip()
    out.append(line)
    return out
