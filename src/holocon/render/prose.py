"""Prose for LaTeX with its mathematics typeset: units (m/s^2), dot(x) and ddot(x), and Greek names (mu, lambda_k).

Everything else is escaped by holocon.escape.latex_text, so text from a system file cannot reach LaTeX as commands:
the typeset pieces are built from names that match the patterns below, never copied as TeX.
"""

from __future__ import annotations

import re

import sympy

from holocon.escape import latex_text

_GREEK = ("alpha|beta|gamma|delta|epsilon|varepsilon|zeta|eta|theta|vartheta|iota|kappa|lambda|mu|nu|xi|pi|rho|"
          "sigma|tau|upsilon|phi|varphi|chi|psi|omega|Gamma|Delta|Theta|Lambda|Xi|Pi|Sigma|Upsilon|Phi|Psi|Omega")
_SYMBOLS = r"(?:kg|g|mg|m|cm|mm|km|s|ms|min|h|N|J|W|Pa|Hz|rad|deg|K|A|V|C|mol|sr)"
_UNIT = rf"{_SYMBOLS}(?:\^-?\d+)?"
_UNITS = rf"(?:1|{_UNIT})(?:(?:\s*[*/]\s*|\s+){_UNIT})*"
_PIECE = re.compile(
    rf"\((?P<units>{_UNITS})\)"  # units in parentheses: (m/s^2), (kg m^2)
    # outside parentheses only what cannot be a word: a quotient or product of units, or a unit with a power
    rf"|(?<![\w^/*])(?P<bare>{_UNIT}(?:\s*[*/]\s*{_UNIT})+|{_SYMBOLS}\^-?\d+)(?![\w^/*])"
    r"|\b(?P<dots>d?dot)\((?P<name>[A-Za-z]\w*)\)"
    rf"|(?<![\w\\])(?P<greek>(?:{_GREEK})(?:_\w+)?)(?![\w(])"
)
_UNIT_TOKEN = re.compile(r"([A-Za-z]+|1)(?:\^(-?\d+))?|\s*([*/])\s*|\s+")


def units(text: str) -> str:
    """Units such as m/s^2 as math: $\\mathrm{m}/\\mathrm{s}^{2}$ (a space or * is a thin space)."""
    out = []
    for match in _UNIT_TOKEN.finditer(text.strip()):
        name, power, operator = match.groups()
        if name:
            out.append(name if name == "1" else rf"\mathrm{{{name}}}" + (f"^{{{power}}}" if power else ""))
        else:
            out.append("/" if operator == "/" else r"\,")
    return "$" + "".join(out) + "$"


def typeset(text: str) -> str:
    """`text` for LaTeX prose: escaped, with its units, dot(x) names and Greek names set as mathematics."""
    from holocon.render.sections import display_symbol

    out = []
    position = 0
    for match in _PIECE.finditer(text):
        out.append(latex_text(text[position:match.start()]))
        position = match.end()
        if match.group("units"):
            out.append("(" + units(match.group("units")) + ")")
        elif match.group("bare"):
            out.append(units(match.group("bare")))
        elif match.group("dots"):
            symbol = display_symbol(sympy.Symbol(f"{match.group('dots')}({match.group('name')})"))
            out.append(f"${sympy.latex(symbol)}$")
        else:
            out.append(f"${sympy.latex(sympy.Symbol(match.group('greek')))}$")
    out.append(latex_text(text[position:]))
    return "".join(out)
