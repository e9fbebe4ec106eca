"""The C export: C99 functions {prefix}_rhs, {prefix}_multipliers and {prefix}_residuals, needing only <math.h>
(Gaussian elimination with partial pivoting for the mass-matrix form)."""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import TYPE_CHECKING

import sympy

from holocon.render.export.plans import Computation, ExportError, Plan, header_comment

if TYPE_CHECKING:
    from sympy.printing.c import C99CodePrinter


MARK = "Exported by holocon"  # in the second line of every export: how a header holocon wrote is recognised


def c_source(plan: Plan, header: str | None = None) -> str:
    """The C source of a plan: self-contained, or with `header` (a file name) including the header c_header wrote."""
    from sympy.printing.c import C99CodePrinter

    if header is not None and (problem := header_name_problem(header)) is not None:
        raise ExportError(f"the header '{header}': {problem}", "name the file with letters, digits, '-', '_' and '.'")
    printer = C99CodePrinter()
    functions = _explicit_functions(plan, printer) if plan.form == "explicit" else _mass_matrix_functions(plan, printer)
    code = [*([] if header else _enum(plan)), *functions, *_residuals_function(plan, printer)]
    definitions = _macro_definitions(code)
    return "\n".join([*_file_head(plan, header), *([*definitions, ""] if definitions else []), *code]) + "\n"


def header_name_problem(name: str) -> str | None:
    """Why `name` cannot be written in `#include "name"` (a quote, a backslash, a control or non-ASCII character), or None."""
    bad = next((c for c in name if c in '"\\' or not " " <= c <= "~"), None)
    return None if bad is None else f"its name has {bad!r}, which an #include cannot hold"


def c_header(plan: Plan, name: str) -> str:
    """The C header `name` of a plan: the sizes and the three prototypes, include guards, extern "C" for C++."""
    if (problem := header_name_problem(name)) is not None:
        raise ExportError(f"the header '{name}': {problem}", "name the file with letters, digits, '-', '_' and '.'")
    guard = re.sub(r"[^A-Z0-9]+", "_", f"HOLOCON_{plan.prefix}_{name}".upper()).strip("_")
    prefix = plan.prefix
    return "\n".join([
        *header_comment(plan, "c"),
        "//",
        *_summary(plan, name),
        "",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        "",
        *_enum(plan),
        f"int {prefix}_rhs({_SIGNATURE}, double *dstate);",
        f"int {prefix}_multipliers({_SIGNATURE}, double *lam);",
        f"void {prefix}_residuals({_RESIDUALS_SIGNATURE});",
        "",
        "#ifdef __cplusplus",
        "}",
        "#endif",
        "",
        f"#endif /* {guard} */",
    ]) + "\n"


def _summary(plan: Plan, header: str | None) -> list[str]:
    """Comment lines naming the functions, the array sizes and how to compile."""
    n, m, prefix = plan.n, plan.m, plan.prefix
    how = (f"C99 (and C++), needs only <math.h>; #include \"{header}\" and compile the .c, e.g. cc -O2 -c FILE.c (link with -lm)."
           if header else "C99, needs only <math.h>; compile e.g. cc -O2 -c FILE.c (link with -lm).")
    return [
        f"// int  {prefix}_rhs(t, state, mu, p, dstate)         d(state)/dt; returns 0, or 1 if the linear system is singular",
        f"// int  {prefix}_multipliers(t, state, mu, p, lam)    lambda_k; returns 0 or 1 likewise",
        f"// void {prefix}_residuals(t, state, p, pos, vel)     f_k and J dot(q) + df_k/dt",
        f"// Arrays: state[{2 * n}], dstate[{2 * n}], p[{len(plan.parameter_names)}], lam[{m}], pos[{m}], vel[{m}].",
        f"// {how}",
    ]


def _file_head(plan: Plan, header: str | None) -> list[str]:
    """Header comment, a summary of the functions and arrays, the includes."""
    return [
        *header_comment(plan, "c"),
        "//",
        *_summary(plan, header),
        "",
        "#include <math.h>",
        *([f'#include "{header}"'] if header else []),
        "",
    ]


def _enum(plan: Plan) -> list[str]:
    """The sizes as enumeration constants."""
    upper = plan.prefix.upper()
    return [
        (f"enum {{ {upper}_COORDINATES = {plan.n}, {upper}_CONSTRAINTS = {plan.m},"
         f" {upper}_PARAMETERS = {len(plan.parameter_names)} }};"),
        "",
    ]


def _macro_definitions(code: Sequence[str]) -> list[str]:
    """#define for each math macro the code uses (M_PI, M_SQRT2, ...): they are POSIX, not ISO C (-std=c99 hides them)."""
    from sympy.printing.c import get_math_macros

    values = {macro: value for value, macro in reversed(list(get_math_macros().items()))}
    used = sorted(set(re.findall(r"\bM_[A-Z0-9_]+\b", "\n".join(code))) & set(values))
    return [f"#ifndef {macro}\n#define {macro} {sympy.N(values[macro], 21)}\n#endif" for macro in used]


def _body(plan: Plan, printer: C99CodePrinter, computation: Computation, arguments: Sequence[str]) -> list[str]:
    """A function body: (void) for the arguments it does not read, then its locals, temporaries and outputs."""
    read = {source for _, source, _ in plan.unpacking(computation)} | {array for array, _, _ in computation.outputs}
    read |= {name for name in ("t", "mu") if plan.uses(computation, name)}
    lines = [f"    (void){name};" for name in arguments if name not in read]
    lines += [f"    const double {name} = {source}[{index}];" for name, source, index in plan.unpacking(computation)]
    for symbol, expr in computation.temporaries:
        lines.append(f"    const double {symbol.name} = {printer.doprint(expr)};")
    for array, index, expr in computation.outputs:
        lines.append(f"    {array}{''.join(f'[{i}]' for i in index)} = {printer.doprint(expr)};")
    return lines


_SIGNATURE = "double t, const double *state, double mu, const double *p"
_RESIDUALS_SIGNATURE = "double t, const double *state, const double *p, double *pos_residual, double *vel_residual"


def _explicit_functions(plan: Plan, printer: C99CodePrinter) -> list[str]:
    """rhs and multipliers from the explicit formulas."""
    n, prefix = plan.n, plan.prefix
    return [
        f"int {prefix}_rhs({_SIGNATURE}, double *dstate)",
        "{",
        *_body(plan, printer, plan.dynamics, ("t", "mu", "p")),
        f"    for (int i = 0; i < {n}; ++i) dstate[i] = state[{n} + i];",
        "    return 0;",
        "}",
        "",
        f"int {prefix}_multipliers({_SIGNATURE}, double *lam)",
        "{",
        *_body(plan, printer, plan.multipliers, ("t", "mu", "p", "state", "lam")),  # type: ignore[arg-type]
        "    return 0;",
        "}",
    ]


def _solve_linear_function(prefix: str, size: int) -> list[str]:
    """{prefix}_solve_linear: Gaussian elimination with partial pivoting on a size x size system."""
    return [
        "/* Gaussian elimination with partial pivoting: a x = b, x returned in b; 1 if a is singular. */",
        f"static int {prefix}_solve_linear(double a[{size}][{size}], double b[{size}])",
        "{",
        f"    for (int k = 0; k < {size}; ++k) {{",
        "        int pivot = k;",
        "        double largest = fabs(a[k][k]);",
        f"        for (int i = k + 1; i < {size}; ++i) {{",
        "            if (fabs(a[i][k]) > largest) { largest = fabs(a[i][k]); pivot = i; }",
        "        }",
        "        if (!(largest > 0.0)) return 1;",
        "        if (pivot != k) {",
        f"            for (int j = 0; j < {size}; ++j) {{ double swap = a[k][j]; a[k][j] = a[pivot][j]; a[pivot][j] = swap; }}",
        "            double swap = b[k]; b[k] = b[pivot]; b[pivot] = swap;",
        "        }",
        f"        for (int i = k + 1; i < {size}; ++i) {{",
        "            double factor = a[i][k] / a[k][k];",
        f"            for (int j = k + 1; j < {size}; ++j) a[i][j] -= factor * a[k][j];",
        "            b[i] -= factor * b[k];",
        "        }",
        "    }",
        f"    for (int i = {size} - 1; i >= 0; --i) {{",
        "        double sum = b[i];",
        f"        for (int j = i + 1; j < {size}; ++j) sum -= a[i][j] * b[j];",
        "        b[i] = sum / a[i][i];",
        "    }",
        "    return 0;",
        "}",
        "",
    ]


def _mass_matrix_functions(plan: Plan, printer: C99CodePrinter) -> list[str]:
    """solve_linear and linear_system (assembles [M -J^T; J 0]), and rhs and multipliers from its solution."""
    n, m, size, prefix = plan.n, plan.m, plan.size, plan.prefix
    return [
        *_solve_linear_function(prefix, size),
        f"/* [ddot(q), Lambda] of [M -J^T; J 0] x = [F; -c] into solution[{size}]; 1 if singular. */",
        f"static int {prefix}_linear_system({_SIGNATURE}, double *solution)",
        "{",
        f"    double aug_matrix[{size}][{size}] = {{{{0.0}}}};",
        f"    double aug_rhs[{size}];",
        *_body(plan, printer, plan.dynamics, ("t", "mu", "p", "state")),
        f"    if ({prefix}_solve_linear(aug_matrix, aug_rhs)) return 1;",
        f"    for (int i = 0; i < {size}; ++i) solution[i] = aug_rhs[i];",
        "    return 0;",
        "}",
        "",
        f"int {prefix}_rhs({_SIGNATURE}, double *dstate)",
        "{",
        f"    double solution[{size}];",
        f"    if ({prefix}_linear_system(t, state, mu, p, solution)) return 1;",
        f"    for (int i = 0; i < {n}; ++i) {{ dstate[i] = state[{n} + i]; dstate[{n} + i] = solution[i]; }}",
        "    return 0;",
        "}",
        "",
        f"int {prefix}_multipliers({_SIGNATURE}, double *lam)",
        "{",
        f"    double solution[{size}];",
        f"    if ({prefix}_linear_system(t, state, mu, p, solution)) return 1;",
        f"    for (int k = 0; k < {m}; ++k) lam[k] = solution[{n} + k] * exp(mu * t);",
        "    return 0;",
        "}",
    ]


def _residuals_function(plan: Plan, printer: C99CodePrinter) -> list[str]:
    """{prefix}_residuals: the constraints and their time derivatives."""
    return [
        "",
        f"void {plan.prefix}_residuals({_RESIDUALS_SIGNATURE})",
        "{",
        *_body(plan, printer, plan.residuals, ("t", "state", "p", "pos_residual", "vel_residual")),
        "}",
    ]
