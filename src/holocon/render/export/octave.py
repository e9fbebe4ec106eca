"""The Octave export: a script file defining functions rhs, multipliers and residuals on column vectors
(backslash for the mass-matrix form)."""

from __future__ import annotations

from collections.abc import Sequence

from holocon.render.export.plans import Plan, header_comment
from holocon.render.export.scripts import (
    ARGUMENTS,
    Dialect,
    explicit_functions,
    joined,
    linear_system_function,
    residuals_function,
)


def octave_source(plan: Plan) -> str:
    """The Octave source of a plan."""
    from sympy.printing.octave import OctaveCodePrinter

    dialect = Dialect(OctaveCodePrinter({"inline": True}), ";", "(", ")", ", 1", None, _function)
    out = [
        *header_comment(plan, "octave"),
        "%",
        "% source(\"FILE.m\") (Octave: a script file defining functions); then rhs(t, state, mu, p),",
        "% multipliers(t, state, mu, p) and [f, fdot] = residuals(t, state, p), with column vectors.",
        "1;",
        "",
    ]
    out += explicit_functions(plan, dialect) if plan.form == "explicit" else _mass_matrix_functions(plan, dialect)
    out += residuals_function(plan, dialect, "[pos_residual, vel_residual]")
    return joined(out)


def _function(name: str, arguments: str, result: str, lines: Sequence[str], doc: str) -> list[str]:
    return [f"function {result} = {name}({arguments})", f"  % {doc}", *lines, "end", ""]


def _mass_matrix_functions(plan: Plan, dialect: Dialect) -> list[str]:
    """linear_system, and rhs and multipliers from its solution."""
    n, size = plan.n, plan.size
    out = linear_system_function(plan, dialect)
    out += _function("rhs", ARGUMENTS, "dstate", [
        "    solution = linear_system(t, state, mu, p);",
        f"    dstate = [state({n + 1}:{2 * n})(:); solution(1:{n})];",
    ], "d(state)/dt = [dot(q); ddot(q)] at time t.")
    out += _function("multipliers", ARGUMENTS, "lam", [
        "    solution = linear_system(t, state, mu, p);",
        f"    lam = solution({n + 1}:{size}) * exp(mu * t);",
    ], "lambda_1..lambda_m at time t: Lambda_k exp(mu t).")
    return out
