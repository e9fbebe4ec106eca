"""The Julia export: functions rhs, multipliers and residuals on vectors of Float64 (backslash for the mass-matrix form)."""

from __future__ import annotations

from collections.abc import Sequence

import sympy

from holocon.render.export.plans import Plan, header_comment
from holocon.render.export.scripts import (
    ARGUMENTS,
    Dialect,
    explicit_functions,
    joined,
    linear_system_function,
    residuals_function,
)


def julia_source(plan: Plan) -> str:
    """The Julia source of a plan."""
    dialect = Dialect(_printer(), "", "[", "]", "", frozenset({sympy.E}), _function)  # Julia has pi but no e
    out = [
        *header_comment(plan, "julia"),
        "#",
        "# include(\"FILE.jl\"); then rhs(t, state, mu, p), multipliers(t, state, mu, p) and",
        "# residuals(t, state, p) -> (f, J dot(q) + df/dt), with vectors of Float64.",
        "",
    ]
    out += explicit_functions(plan, dialect) if plan.form == "explicit" else _mass_matrix_functions(plan, dialect)
    out += residuals_function(plan, dialect, "(pos_residual, vel_residual)")
    return joined(out)


def _printer() -> object:
    """sympy's Julia printer, inline, with the two-argument atan for atan2."""
    from sympy.printing.julia import JuliaCodePrinter

    class Printer(JuliaCodePrinter):
        def _print_atan2(self, expr: sympy.Expr) -> str:
            # Julia has no atan2 (since 0.7): the two-argument atan is it
            return f"atan({self._print(expr.args[0])}, {self._print(expr.args[1])})"

    return Printer({"inline": True})


def _function(name: str, arguments: str, result: str, lines: Sequence[str], doc: str) -> list[str]:
    return [f'"""{doc}"""', f"function {name}({arguments})", *lines, f"    return {result}", "end", ""]


def _mass_matrix_functions(plan: Plan, dialect: Dialect) -> list[str]:
    """linear_system, and rhs and multipliers from its solution."""
    n, size = plan.n, plan.size
    out = linear_system_function(plan, dialect)
    out += _function("rhs", ARGUMENTS, f"vcat(state[{n + 1}:{2 * n}], solution[1:{n}])",
                     ["    solution = linear_system(t, state, mu, p)"], "d(state)/dt = [dot(q); ddot(q)] at time t.")
    out += _function("multipliers", ARGUMENTS, f"linear_system(t, state, mu, p)[{n + 1}:{size}] .* exp(mu * t)", [],
                     "lambda_1..lambda_m at time t: Lambda_k exp(mu t).")
    return out
