"""Code export: the index-1 right-hand side, the multipliers and the constraint residuals of a derivation as
self-contained Python, C, Fortran, Julia or Octave source, printed by sympy's code printers after sympy.cse.

Every export has the same three entry points, with the state s = [q_1..q_n, dot(q_1)..dot(q_n)] in the order
of the file's coordinates and the parameters p in the order of the file's parameters:

    rhs(t, s, mu, p)          ds/dt = [dot(q), ddot(q)]
    multipliers(t, s, mu, p)  lambda_1..lambda_m (the sign convention of holocon's equations of motion)
    residuals(t, s, p)        f_k(q, t) and J dot(q) + df_k/dt

An explicit derivation gives the accelerations and multipliers as formulas (valid on the constraint manifold,
where holocon writes them); the mass-matrix form assembles [M -J^T; J 0] [ddot(q); Lambda] = [F; -c] and solves
it (numpy.linalg.solve, Gaussian elimination with partial pivoting in C and Fortran, backslash in Julia and
Octave), with lambda_k = Lambda_k exp(mu t). Identifiers are the file's names, renamed with a trailing '_'
where a name would clash with a keyword, a name the generated code uses, or (Fortran ignores case) another name.

The package: plans.py holds what every language prints (names, cse computations, header); python.py, c.py,
fortran.py, julia.py and octave.py print it (the last two share scripts.py).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from holocon.model import Derivation
from holocon.render.export.c import c_source
from holocon.render.export.fortran import fortran_source
from holocon.render.export.julia import julia_source
from holocon.render.export.octave import octave_source
from holocon.render.export.plans import (
    COMMENTS,
    LANGUAGES,
    MAX_IDENTIFIER,
    RESERVED,
    SUFFIXES,
    Computation,
    ExportError,
    Plan,
    header_comment,
    header_lines,
    plan,
)
from holocon.render.export.python import python_source

__all__ = [
    "COMMENTS", "EMITTERS", "LANGUAGES", "MAX_IDENTIFIER", "RESERVED", "SUFFIXES", "Computation", "ExportError", "Plan",
    "export_code", "header_comment", "header_lines", "plan",
]

EMITTERS: Mapping[str, Callable[[Plan], str]] = {
    "python": python_source,
    "c": c_source,
    "fortran": fortran_source,
    "julia": julia_source,
    "octave": octave_source,
}


def export_code(derivation: Derivation, language: str) -> str:
    """The source code of the right-hand side, multipliers and residuals of a derivation (mu symbolic) in `language`."""
    if language not in EMITTERS:
        raise ExportError(f"unknown language '{language}'", f"use one of: {', '.join(LANGUAGES)}")
    return EMITTERS[language](plan(derivation))
