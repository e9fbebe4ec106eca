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
"""

from __future__ import annotations

import keyword
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import sympy

from holocon import escape
from holocon.symbolic.derive import augmented_matrix
from holocon.errors import HoloconError
from holocon.io.expr import as_expr
from holocon.model import Derivation, System

LANGUAGES = ("python", "c", "fortran", "julia", "octave")
SUFFIXES: Mapping[str, str] = {"python": ".py", "c": ".c", "fortran": ".f90", "julia": ".jl", "octave": ".m"}
COMMENTS: Mapping[str, str] = escape.COMMENT_MARKERS

# Names the generated code itself uses in the scope of the file's names, and keywords or library names of
# any target: one table for all languages, so that every export names a quantity alike.
_INTERNAL = {
    "t", "mu", "state", "p", "dstate", "lam", "pos_residual", "vel_residual", "aug_matrix", "aug_rhs", "solution",
    "info", "dp", "pi", "euler_e", "rhs", "multipliers", "residuals", "linear_system", "solve_linear", "i", "j", "k",
    "n_coordinates", "n_constraints", "n_parameters", "vcat",
}
_C_WORDS = {
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum", "extern", "float",
    "for", "goto", "if", "inline", "int", "long", "register", "restrict", "return", "short", "signed", "sizeof", "static",
    "struct", "switch", "typedef", "union", "unsigned", "void", "volatile", "while", "_bool", "_complex", "pow", "fabs",
    "main", "null", "errno", "nan", "infinity",
}
_FORTRAN_WORDS = {
    "program", "module", "end", "function", "subroutine", "contains", "use", "implicit", "none", "integer", "real",
    "double", "precision", "logical", "character", "complex", "intent", "in", "out", "inout", "dimension", "parameter",
    "then", "call", "stop", "kind", "merge", "dsign", "abs", "sign", "private", "public", "result",
}
_JULIA_WORDS = {
    "baremodule", "begin", "catch", "const", "export", "false", "finally", "global", "import", "let", "local", "macro",
    "quote", "struct", "true", "try", "using", "abstract", "mutable", "primitive", "type", "where", "isa", "zeros",
    "vector", "float64", "e",
}
_OCTAVE_WORDS = {
    "classdef", "elseif", "end_try_catch", "end_unwind_protect", "endclassdef", "endenumeration", "endevents", "endfor",
    "endfunction", "endif", "endmethods", "endparfor", "endproperties", "endswitch", "endwhile", "enumeration",
    "events", "methods", "otherwise", "parfor", "persistent", "properties", "until", "unwind_protect",
    "unwind_protect_cleanup", "inf", "eps", "ans", "exp",
}
_PYTHON_WORDS = {word.lower() for word in keyword.kwlist} | {"math", "np", "numpy", "float", "abs", "len"}
# The C printer's constants (M_PI, M_SQRT2, ...) are macros, which no local name may equal; C99 also reserves
# every identifier with two leading underscores or _ and a capital, which holocon's names cannot start with.
_C_MACROS = {
    "m_e", "m_log2e", "m_log10e", "m_ln2", "m_ln10", "m_pi", "m_pi_2", "m_pi_4", "m_1_pi", "m_2_pi", "m_2_sqrtpi",
    "m_sqrt2", "m_sqrt1_2",
}
RESERVED = frozenset(_INTERNAL | _C_WORDS | _C_MACROS | _FORTRAN_WORDS | _JULIA_WORDS | _OCTAVE_WORDS | _PYTHON_WORDS)
# The names an export gives itself after the system's prefix: C's functions and constants, Fortran's module.
_PREFIXED = ("rhs", "multipliers", "residuals", "linear_system", "solve_linear", "coordinates", "constraints", "parameters")


class ExportError(HoloconError):
    """A system that cannot be exported (an expression no target language can print)."""


@dataclass(frozen=True)
class Computation:
    """Straight-line code: temporaries from sympy.cse, then (array, 0-based index, expression) outputs."""

    temporaries: tuple[tuple[sympy.Symbol, sympy.Expr], ...]
    outputs: tuple[tuple[str, tuple[int, ...], sympy.Expr], ...]

    def free(self) -> set[sympy.Symbol]:
        """The symbols the computation reads that it does not define."""
        defined = {symbol for symbol, _ in self.temporaries}
        used: set[sympy.Symbol] = set()
        for _, expr in self.temporaries:
            used |= expr.free_symbols
        for _, _, expr in self.outputs:
            used |= expr.free_symbols
        return used - defined


@dataclass(frozen=True)
class Plan:
    """What every language prints: the names, and the computations of the three entry points."""

    system: System
    form: str  # "explicit" or "mass_matrix"
    prefix: str  # identifier for C function names and the Fortran module
    state_names: tuple[str, ...]  # identifiers of q_1..q_n, dot(q_1)..dot(q_n)
    parameter_names: tuple[str, ...]
    dynamics: Computation  # explicit: dstate[n + i]; mass_matrix: aug_matrix[i, j] and aug_rhs[i]
    multipliers: Computation | None  # explicit form only (the mass-matrix form takes them from the solve)
    residuals: Computation  # pos_residual[k], vel_residual[k]

    @property
    def n(self) -> int:
        """Coordinates."""
        return len(self.system.coordinates)

    @property
    def m(self) -> int:
        """Constraints."""
        return len(self.system.constraints)

    @property
    def size(self) -> int:
        """Unknowns of the linear system: accelerations and scaled multipliers."""
        return self.n + self.m

    def unpacking(self, computation: Computation) -> list[tuple[str, str, int]]:
        """(identifier, 'state' or 'p', 0-based index) for the state entries and parameters a computation reads."""
        free = {symbol.name for symbol in computation.free()}
        rows = [(name, "state", i) for i, name in enumerate(self.state_names) if name in free]
        rows += [(name, "p", i) for i, name in enumerate(self.parameter_names) if name in free]
        return rows

    def uses(self, computation: Computation, name: str) -> bool:
        """Whether a computation reads the identifier `name` (t, mu, pi, euler_e)."""
        return any(symbol.name == name for symbol in computation.free())


MAX_IDENTIFIER = 63  # characters of a Fortran 2003 name (holocon allows 64, and velocities add "_dot")


def _identifiers(names: Sequence[str], reserved: frozenset[str] = RESERVED) -> list[str]:
    """Each name, with '_' appended until it is no reserved word and differs (ignoring case) from the others.

    A name too long for Fortran, or one that '_' would make so, is cut and numbered instead (the smallest
    number that is free), so every result is an ASCII identifier of at most MAX_IDENTIFIER characters.
    """
    taken = set(reserved)
    result = []
    for index, name in enumerate(names):
        candidate = re.sub(r"[^A-Za-z0-9_]", "_", name)
        if not candidate[:1].isalpha():
            candidate = f"v{candidate}"
        while candidate.lower() in taken and len(candidate) < MAX_IDENTIFIER:
            candidate += "_"
        number = index  # the position first: names cut alike stay apart, and stay put when others change
        stem = candidate[: MAX_IDENTIFIER - 8]
        while len(candidate) > MAX_IDENTIFIER or candidate.lower() in taken:
            candidate, number = f"{stem}_{number}", number + 1
        taken.add(candidate.lower())
        result.append(candidate)
    return result


def _temporaries(taken: set[str]) -> Iterator[sympy.Symbol]:
    """w0, w1, ... skipping identifiers already in use."""
    index = 0
    while True:
        name = f"w{index}"
        index += 1
        if name not in taken:
            yield sympy.Symbol(name, real=True)


def _prepare(expr: sympy.Expr) -> sympy.Expr:
    """sec, csc and cot as quotients (Julia and Octave print them as calls, C and Fortran lack them)."""
    return as_expr(expr).replace(sympy.sec, lambda a: 1 / sympy.cos(a)).replace(
        sympy.csc, lambda a: 1 / sympy.sin(a)).replace(sympy.cot, lambda a: 1 / sympy.tan(a))


def _computation(outputs: Sequence[tuple[str, tuple[int, ...], sympy.Expr]], rename: Mapping, taken: set[str]) -> Computation:
    exprs = [_prepare(expr).xreplace(rename) for _, _, expr in outputs]
    temporaries, reduced = sympy.cse(exprs, symbols=_temporaries(taken), order="none")
    return Computation(tuple(temporaries), tuple((name, index, expr) for (name, index, _), expr in zip(outputs, reduced)))


MAX_PREFIX = 40  # characters: the Fortran module name, and C's {prefix}_linear_system well inside 63


def _prefix(name: str) -> str:
    """An ASCII identifier from the system name for C's function names and the Fortran module: no reserved word."""
    prefix = re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")[:MAX_PREFIX].rstrip("_") or "system"
    prefix = prefix if prefix[0].isalpha() else f"system_{prefix}"[:MAX_PREFIX]
    # Fortran: a module named like one of its procedures (rhs) does not compile
    return prefix if prefix not in RESERVED else f"{prefix}_system"


def plan(derivation: Derivation) -> Plan:
    """The language-independent content of an export of a derivation with mu symbolic."""
    if derivation.mu_value is not None:
        raise ExportError("the export needs the derivation with mu symbolic (mu is an argument of the exported code)")
    system = derivation.system
    q, qd = list(system.coordinates), list(system.velocities)
    n, m = len(q), len(system.constraints)
    prefix = _prefix(system.name)
    # no local name may hide (C) or equal (Fortran) a name the export gives itself from the prefix
    reserved = RESERVED | {prefix} | {f"{prefix}_{suffix}" for suffix in _PREFIXED}
    state_names = tuple(_identifiers([*(s.name for s in q), *(f"{s.name}_dot" for s in q),
                                      *(parameter.name for parameter in system.parameters)], reserved))
    parameter_names, state_names = state_names[2 * n:], state_names[: 2 * n]
    rename: dict[sympy.Basic, sympy.Basic] = {
        symbol: sympy.Symbol(name, real=True) for symbol, name in zip([*q, *qd], state_names)
    }
    rename.update({par.symbol: sympy.Symbol(name, real=True) for par, name in zip(system.parameters, parameter_names)})
    rename[system.time] = sympy.Symbol("t", real=True)
    rename[system.mu] = sympy.Symbol("mu", real=True)
    taken = set(reserved) | {name.lower() for name in (*state_names, *parameter_names)}

    if derivation.form == "explicit":
        dynamics = _computation([("dstate", (n + i,), a) for i, a in enumerate(derivation.accelerations)], rename, taken)
        multipliers = _computation([("lam", (k,), lam) for k, lam in enumerate(derivation.multipliers)], rename, taken)
    else:
        augmented = augmented_matrix(derivation.mass_matrix, derivation.constraint_jacobian)
        entries = [("aug_matrix", (i, j), augmented[i, j]) for i in range(n + m) for j in range(n + m) if augmented[i, j] != 0]
        right = [*derivation.forcing, *(-c for c in derivation.constraint_bias)]
        entries += [("aug_rhs", (i,), value) for i, value in enumerate(right)]
        dynamics, multipliers = _computation(entries, rename, taken), None
    jacobian = derivation.constraint_jacobian
    residual_outputs = [("pos_residual", (k,), f) for k, f in enumerate(system.constraints)]
    residual_outputs += [
        ("vel_residual", (k,), sum((jacobian[k, i] * qd[i] for i in range(n)), sympy.Integer(0)) + sympy.diff(f, system.time))
        for k, f in enumerate(system.constraints)
    ]
    residuals = _computation(residual_outputs, rename, taken)
    return Plan(system, derivation.form, prefix, state_names, parameter_names, dynamics, multipliers, residuals)


# ------------------------------------------------------------------------------------------------ header


def header_lines(plan: Plan, language: str) -> list[str]:
    """The header comment's lines as plain text (the file's text unescaped; header_comment makes them comments).

    System, title and description, source file, form, state ordering, parameter order and descriptions.
    """
    from holocon import __version__

    system = plan.system
    n, m = plan.n, plan.m
    source = Path(system.source).name if system.source else system.name
    lines = [
        f"{system.name}: {system.title}" if system.title else system.name,
        f"Exported by holocon {__version__} from {source} (holocon export --lang {language}).",
        "",
        *([system.description.strip(), ""] if system.description.strip() else []),
        "Lagrangian L = (T - V) exp(mu t); equations of motion",
        "  d/dt dL/d(dot q) - dL/dq = exp(mu t) Q + sum_k lambda_k df_k/dq,",
        "constraints f_k(q, t) = 0 (index-1 form: J ddot(q) + c = 0).",
        "",
        f"state (length {2 * n}): " + ", ".join(system.coordinate_names + tuple(f"dot({name})" for name in system.coordinate_names)),
        f"parameters p (length {len(system.parameters)}): "
        + (", ".join(f"{par.name} = {'not set' if par.value is None else repr(float(par.value))}" for par in system.parameters) or "none"),
        *(f"  {par.name}: {par.description.strip()}" for par in system.parameters if par.description.strip()),
        f"mu: an argument (the file's value: {float(system.mu_value)!r})",
        f"multipliers (length {m}): " + (", ".join(system.multiplier_names) or "none (no constraints)"),
    ]
    renamed = [
        f"{original} -> {name}"
        for original, name in zip(
            [*system.coordinate_names, *(f"dot({c})" for c in system.coordinate_names), *(par.name for par in system.parameters)],
            [*plan.state_names, *plan.parameter_names],
        )
        if original != name and not original.startswith("dot(")
    ]
    if renamed:
        lines.append("renamed in this code (keyword or name clash): " + ", ".join(renamed))
    lines.append("")
    if plan.form == "explicit":
        lines += [
            "form: explicit accelerations and multipliers, as holocon derives them on the constraint manifold:",
            "  evaluate them at states with f = 0 and J dot(q) + df/dt = 0 (residuals() measures both).",
        ]
    else:
        lines += [
            "form: mass-matrix; at every call [M -J^T; J 0] [ddot(q); Lambda] = [F; -c] is solved",
            "  and lambda_k = Lambda_k exp(mu t). Valid at any state.",
        ]
    return lines


def header_comment(plan: Plan, language: str) -> list[str]:
    """header_lines as whole comment lines of `language` that nothing in them can end early (escape.comment_lines)."""
    return [line for text in header_lines(plan, language) for line in escape.comment_lines(text, language)]


# ------------------------------------------------------------------------------------------------ python


def _python_tuple(texts: Sequence[str]) -> str:
    """A tuple literal of escape.python_string literals."""
    return "(" + "".join(f"{escape.python_string(text)}, " for text in texts).rstrip(" ") + ")"


def _python(plan: Plan) -> str:
    from sympy.printing.pycode import PythonCodePrinter

    printer = PythonCodePrinter({"fully_qualified_modules": True, "standard": "python3"})
    n, m, size = plan.n, plan.m, plan.size
    system = plan.system
    # The file's text only in # comments (from line 3: lines 1 and 2 may declare the encoding) and in
    # escape.python_string literals; the docstring is holocon's own text.
    out = ["# Generated by holocon (holocon export --lang python).", "#", *header_comment(plan, "python")]
    out += [
        '"""rhs(t, state, mu, p) -> d(state)/dt; multipliers(t, state, mu, p) -> lambda;',
        "residuals(t, state, p) -> (f, J dot(q) + df/dt). Needs numpy only (the comments above name the system).",
        '"""',
        "",
        "import math",
        "",
        "import numpy as np",
        "",
        f"NAME = {escape.python_string(system.name)}",
        f"TITLE = {escape.python_string(system.title)}",
        f"SOURCE = {escape.python_string(Path(system.source).name if system.source else '')}",
        f"STATE = {_python_tuple([*system.coordinate_names, *(f'dot({c})' for c in system.coordinate_names)])}",
        f"PARAMETERS = {_python_tuple([par.name for par in system.parameters])}",
        f"MULTIPLIERS = {_python_tuple(system.multiplier_names)}",
        f"PARAMETER_VALUES = {tuple(None if par.value is None else float(par.value) for par in system.parameters)!r}",
        f"MU = {float(system.mu_value)!r}",
        "",
    ]

    def body(computation: Computation) -> list[str]:
        lines = [f"    {name} = {source}[{index}]" for name, source, index in plan.unpacking(computation)]
        for symbol, expr in computation.temporaries:
            lines.append(f"    {symbol.name} = {printer.doprint(expr)}")
        for array, index, expr in computation.outputs:
            lines.append(f"    {array}[{', '.join(map(str, index))}] = {printer.doprint(expr)}")
        return lines

    if plan.form == "explicit":
        out += [
            "",
            "def rhs(t, state, mu, p):",
            '    """d(state)/dt = [dot(q), ddot(q)] at time t (a state on the constraint manifold)."""',
            f"    dstate = np.empty({2 * n})",
            f"    dstate[:{n}] = state[{n}:]",
            *body(plan.dynamics),
            "    return dstate",
            "",
            "",
            "def multipliers(t, state, mu, p):",
            '    """lambda_1..lambda_m at time t (a state on the constraint manifold)."""',
            f"    lam = np.empty({m})",
            *body(plan.multipliers),  # type: ignore[arg-type]
            "    return lam",
        ]
    else:
        out += [
            "",
            "def linear_system(t, state, mu, p):",
            '    """[ddot(q), Lambda]: the solution of [M -J^T; J 0] x = [F; -c] (numpy.linalg.solve)."""',
            f"    aug_matrix = np.zeros(({size}, {size}))",
            f"    aug_rhs = np.empty({size})",
            *body(plan.dynamics),
            "    return np.linalg.solve(aug_matrix, aug_rhs)",
            "",
            "",
            "def rhs(t, state, mu, p):",
            '    """d(state)/dt = [dot(q), ddot(q)] at time t."""',
            "    solution = linear_system(t, state, mu, p)",
            f"    return np.concatenate((np.asarray(state, dtype=float)[{n}:], solution[:{n}]))",
            "",
            "",
            "def multipliers(t, state, mu, p):",
            '    """lambda_1..lambda_m at time t: Lambda_k exp(mu t)."""',
            f"    return linear_system(t, state, mu, p)[{n}:] * math.exp(mu * t)",
        ]
    out += [
        "",
        "",
        "def residuals(t, state, p):",
        '    """(f_k(q, t), J dot(q) + df_k/dt): both vanish on the constraint manifold."""',
        f"    pos_residual = np.empty({m})",
        f"    vel_residual = np.empty({m})",
        *body(plan.residuals),
        "    return pos_residual, vel_residual",
    ]
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------------------------------------ C


def _c(plan: Plan) -> str:
    from sympy.printing.c import C99CodePrinter, get_math_macros

    printer = C99CodePrinter()
    n, m, size = plan.n, plan.m, plan.size
    prefix = plan.prefix
    out = [*header_comment(plan, "c"), "//"]
    out += [
        f"// int  {prefix}_rhs(t, state, mu, p, dstate)         d(state)/dt; returns 0, or 1 if the linear system is singular",
        f"// int  {prefix}_multipliers(t, state, mu, p, lam)    lambda_k; returns 0 or 1 likewise",
        f"// void {prefix}_residuals(t, state, p, pos, vel)     f_k and J dot(q) + df_k/dt",
        f"// Arrays: state[{2 * n}], dstate[{2 * n}], p[{len(plan.parameter_names)}], lam[{m}], pos[{m}], vel[{m}].",
        "// C99, needs only <math.h>; compile e.g. cc -O2 -c FILE.c (link with -lm).",
        "",
        "#include <math.h>",
        "",
    ]
    macros_at = len(out)
    out += [
        (f"enum {{ {prefix.upper()}_COORDINATES = {n}, {prefix.upper()}_CONSTRAINTS = {m},"
         f" {prefix.upper()}_PARAMETERS = {len(plan.parameter_names)} }};"),
        "",
    ]

    def body(computation: Computation, arguments: Sequence[str]) -> list[str]:
        read = {source for _, source, _ in plan.unpacking(computation)} | {array for array, _, _ in computation.outputs}
        read |= {name for name in ("t", "mu") if plan.uses(computation, name)}
        lines = [f"    (void){name};" for name in arguments if name not in read]
        lines += [f"    const double {name} = {source}[{index}];" for name, source, index in plan.unpacking(computation)]
        for symbol, expr in computation.temporaries:
            lines.append(f"    const double {symbol.name} = {printer.doprint(expr)};")
        for array, index, expr in computation.outputs:
            lines.append(f"    {array}{''.join(f'[{i}]' for i in index)} = {printer.doprint(expr)};")
        return lines

    signature = "double t, const double *state, double mu, const double *p"
    if plan.form == "explicit":
        out += [
            f"int {prefix}_rhs({signature}, double *dstate)",
            "{",
            *body(plan.dynamics, ("t", "mu", "p")),
            f"    for (int i = 0; i < {n}; ++i) dstate[i] = state[{n} + i];",
            "    return 0;",
            "}",
            "",
            f"int {prefix}_multipliers({signature}, double *lam)",
            "{",
            *body(plan.multipliers, ("t", "mu", "p", "state", "lam")),  # type: ignore[arg-type]
            "    return 0;",
            "}",
        ]
    else:
        out += [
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
            f"/* [ddot(q), Lambda] of [M -J^T; J 0] x = [F; -c] into solution[{size}]; 1 if singular. */",
            f"static int {prefix}_linear_system({signature}, double *solution)",
            "{",
            f"    double aug_matrix[{size}][{size}] = {{{{0.0}}}};",
            f"    double aug_rhs[{size}];",
            *body(plan.dynamics, ("t", "mu", "p", "state")),
            f"    if ({prefix}_solve_linear(aug_matrix, aug_rhs)) return 1;",
            f"    for (int i = 0; i < {size}; ++i) solution[i] = aug_rhs[i];",
            "    return 0;",
            "}",
            "",
            f"int {prefix}_rhs({signature}, double *dstate)",
            "{",
            f"    double solution[{size}];",
            f"    if ({prefix}_linear_system(t, state, mu, p, solution)) return 1;",
            f"    for (int i = 0; i < {n}; ++i) {{ dstate[i] = state[{n} + i]; dstate[{n} + i] = solution[i]; }}",
            "    return 0;",
            "}",
            "",
            f"int {prefix}_multipliers({signature}, double *lam)",
            "{",
            f"    double solution[{size}];",
            f"    if ({prefix}_linear_system(t, state, mu, p, solution)) return 1;",
            f"    for (int k = 0; k < {m}; ++k) lam[k] = solution[{n} + k] * exp(mu * t);",
            "    return 0;",
            "}",
        ]
    out += [
        "",
        f"void {prefix}_residuals(double t, const double *state, const double *p, double *pos_residual, double *vel_residual)",
        "{",
        *body(plan.residuals, ("t", "state", "p", "pos_residual", "vel_residual")),
        "}",
    ]
    # The printer's math macros (M_PI, M_SQRT2, ...) are POSIX, not ISO C: -std=c99 on glibc hides them.
    values = {macro: value for value, macro in reversed(list(get_math_macros().items()))}
    used = sorted(set(re.findall(r"\bM_[A-Z0-9_]+\b", "\n".join(out[macros_at:]))) & set(values))
    definitions = [f"#ifndef {macro}\n#define {macro} {sympy.N(values[macro], 21)}\n#endif" for macro in used]
    out[macros_at:macros_at] = [*definitions, ""] if definitions else []
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------------------------------------ Fortran


_CONSTANT_NAMES = {sympy.pi: "pi", sympy.E: "euler_e"}


def _named_constants(computation: Computation, which: frozenset = frozenset(_CONSTANT_NAMES)) -> Computation:
    """pi and/or E as the named constants pi and euler_e, for printers that would declare them themselves or misname E."""
    atoms: set[sympy.Basic] = set()
    for expr in [*(e for _, e in computation.temporaries), *(e for _, _, e in computation.outputs)]:
        atoms |= expr.atoms(sympy.NumberSymbol)
    unknown = [atom for atom in atoms if atom not in _CONSTANT_NAMES]
    if unknown:
        raise ExportError(f"the constant {unknown[0]} has no export", "write it as a number or a parameter")
    constants = {atom: sympy.Symbol(_CONSTANT_NAMES[atom], real=True) for atom in atoms if atom in which}
    if not constants:
        return computation
    return Computation(
        tuple((symbol, expr.xreplace(constants)) for symbol, expr in computation.temporaries),
        tuple((array, index, expr.xreplace(constants)) for array, index, expr in computation.outputs),
    )


def _fortran(plan: Plan) -> str:
    from sympy.printing.fortran import FCodePrinter

    class Printer(FCodePrinter):
        def _print_sign(self, expr: sympy.Expr) -> str:
            # sympy's prints merge(cmplx(0d0, 0d0), ...) for real arguments, which gfortran refuses
            argument = self._print(expr.args[0])
            return f"merge(0d0, sign(1d0, {argument}), {argument} == 0d0)"

    printer = Printer({"source_format": "free", "standard": 2003, "name_mangling": False})
    n, m, size = plan.n, plan.m, plan.size
    prefix = plan.prefix
    count = len(plan.parameter_names)
    out = header_comment(plan, "fortran")
    out += [
        "!",
        f"! use {prefix}; then call rhs(t, state, mu, p, dstate, info), multipliers(t, state, mu, p, lam, info)",
        "! (info = 0, or 1 if the linear system is singular) and residuals(t, state, p, pos_residual, vel_residual).",
        "! Fortran 2003, real(kind(1.0d0)) throughout.",
        "",
        f"module {prefix}",
        "  implicit none",
        "  private",
        "  public :: rhs, multipliers, residuals",
        "  integer, parameter :: dp = kind(1.0d0)",
        f"  integer, parameter, public :: n_coordinates = {n}, n_constraints = {m}, n_parameters = {count}",
        "contains",
    ]

    def assign(target: str, expr: sympy.Expr) -> list[str]:
        return ["    " + line for line in printer.doprint(expr, assign_to=sympy.Symbol(target)).splitlines()]

    def body(computation: Computation) -> list[str]:
        computation = _named_constants(computation)
        locals_ = [name for name, _, _ in plan.unpacking(computation)] + [symbol.name for symbol, _ in computation.temporaries]
        lines = [f"    real(dp), parameter :: {name} = {value}" for name, value in (
            ("pi", "3.14159265358979323846264338327950288_dp"), ("euler_e", "2.71828182845904523536028747135266250_dp"),
        ) if plan.uses(computation, name)]
        declaration = ""
        for name in locals_:  # lines well inside free form's 132 characters
            if declaration and len(declaration) + len(name) > 100:
                lines.append(declaration)
                declaration = ""
            declaration = f"{declaration}, {name}" if declaration else f"    real(dp) :: {name}"
        lines += [declaration] if declaration else []
        lines += [f"    {name} = {source}({index + 1})" for name, source, index in plan.unpacking(computation)]
        for symbol, expr in computation.temporaries:
            lines += assign(symbol.name, expr)
        for array, index, expr in computation.outputs:
            lines += assign(f"{array}({', '.join(str(i + 1) for i in index)})", expr)
        return lines

    arguments = [
        "    real(dp), intent(in) :: t, mu",
        f"    real(dp), intent(in) :: state({2 * n}), p({count})",
    ]
    if plan.form == "explicit":
        out += [
            "",
            "  subroutine rhs(t, state, mu, p, dstate, info)",
            *arguments,
            f"    real(dp), intent(out) :: dstate({2 * n})",
            "    integer, intent(out) :: info",
            *body(plan.dynamics),
            f"    dstate(1:{n}) = state({n + 1}:{2 * n})",
            "    info = 0",
            "  end subroutine rhs",
            "",
            "  subroutine multipliers(t, state, mu, p, lam, info)",
            *arguments,
            f"    real(dp), intent(out) :: lam({m})",
            "    integer, intent(out) :: info",
            *body(plan.multipliers),  # type: ignore[arg-type]
            "    info = 0",
            "  end subroutine multipliers",
        ]
    else:
        out += [
            "",
            "  ! Gaussian elimination with partial pivoting: a x = b, x returned in b; info = 1 if a is singular.",
            "  subroutine solve_linear(a, b, info)",
            f"    real(dp), intent(inout) :: a({size}, {size}), b({size})",
            "    integer, intent(out) :: info",
            f"    real(dp) :: row({size}), swap, factor",
            "    integer :: i, k, pivot",
            "    info = 0",
            f"    do k = 1, {size}",
            f"      pivot = k - 1 + maxloc(abs(a(k:{size}, k)), dim=1)",
            "      if (.not. (abs(a(pivot, k)) > 0.0_dp)) then",
            "        info = 1",
            "        return",
            "      end if",
            "      if (pivot /= k) then",
            "        row = a(k, :)",
            "        a(k, :) = a(pivot, :)",
            "        a(pivot, :) = row",
            "        swap = b(k)",
            "        b(k) = b(pivot)",
            "        b(pivot) = swap",
            "      end if",
            f"      do i = k + 1, {size}",
            "        factor = a(i, k) / a(k, k)",
            f"        a(i, k + 1:{size}) = a(i, k + 1:{size}) - factor * a(k, k + 1:{size})",
            "        b(i) = b(i) - factor * b(k)",
            "      end do",
            "    end do",
            f"    do i = {size}, 1, -1",
            f"      b(i) = (b(i) - sum(a(i, i + 1:{size}) * b(i + 1:{size}))) / a(i, i)",
            "    end do",
            "  end subroutine solve_linear",
            "",
            "  ! [ddot(q), Lambda] of [M -J^T; J 0] x = [F; -c]",
            "  subroutine linear_system(t, state, mu, p, aug_rhs, info)",
            *arguments,
            f"    real(dp), intent(out) :: aug_rhs({size})",
            "    integer, intent(out) :: info",
            f"    real(dp) :: aug_matrix({size}, {size})",
        ]
        dynamics_body = body(plan.dynamics)
        declarations = [line for line in dynamics_body if line.startswith("    real(dp)")]
        statements = [line for line in dynamics_body if not line.startswith("    real(dp)")]
        out += [
            *declarations,
            "    aug_matrix = 0.0_dp",
            *statements,
            "    call solve_linear(aug_matrix, aug_rhs, info)",
            "  end subroutine linear_system",
            "",
            "  subroutine rhs(t, state, mu, p, dstate, info)",
            *arguments,
            f"    real(dp), intent(out) :: dstate({2 * n})",
            "    integer, intent(out) :: info",
            f"    real(dp) :: solution({size})",
            "    call linear_system(t, state, mu, p, solution, info)",
            f"    dstate(1:{n}) = state({n + 1}:{2 * n})",
            f"    dstate({n + 1}:{2 * n}) = solution(1:{n})",
            "  end subroutine rhs",
            "",
            "  subroutine multipliers(t, state, mu, p, lam, info)",
            *arguments,
            f"    real(dp), intent(out) :: lam({m})",
            "    integer, intent(out) :: info",
            f"    real(dp) :: solution({size})",
            "    call linear_system(t, state, mu, p, solution, info)",
            f"    lam = solution({n + 1}:{size}) * exp(mu * t)",
            "  end subroutine multipliers",
        ]
    out += [
        "",
        "  subroutine residuals(t, state, p, pos_residual, vel_residual)",
        "    real(dp), intent(in) :: t",
        f"    real(dp), intent(in) :: state({2 * n}), p({count})",
        f"    real(dp), intent(out) :: pos_residual({m}), vel_residual({m})",
        *body(plan.residuals),
        "  end subroutine residuals",
        "",
        f"end module {prefix}",
    ]
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------------------------------------ Julia, Octave


def _script(plan: Plan, language: str) -> str:
    """Julia and Octave: 1-based arrays, functions returning new vectors, backslash for the linear system."""
    julia = language == "julia"
    if julia:
        from sympy.printing.julia import JuliaCodePrinter

        class Printer(JuliaCodePrinter):
            def _print_atan2(self, expr: sympy.Expr) -> str:
                # Julia has no atan2 (since 0.7): the two-argument atan is it
                return f"atan({self._print(expr.args[0])}, {self._print(expr.args[1])})"

        printer = Printer({"inline": True})
    else:
        from sympy.printing.octave import OctaveCodePrinter

        printer = OctaveCodePrinter({"inline": True})
    n, m, size = plan.n, plan.m, plan.size
    end = ";" if not julia else ""
    out = header_comment(plan, language)
    if julia:
        out += [
            "#",
            "# include(\"FILE.jl\"); then rhs(t, state, mu, p), multipliers(t, state, mu, p) and",
            "# residuals(t, state, p) -> (f, J dot(q) + df/dt), with vectors of Float64.",
            "",
        ]
    else:
        out += [
            "%",
            "% source(\"FILE.m\") (Octave: a script file defining functions); then rhs(t, state, mu, p),",
            "% multipliers(t, state, mu, p) and [f, fdot] = residuals(t, state, p), with column vectors.",
            "1;",
            "",
        ]

    def body(computation: Computation) -> list[str]:
        if julia:
            computation = _named_constants(computation, frozenset({sympy.E}))  # Julia has pi but no e
        lines = ["    euler_e = exp(1.0)"] if julia and plan.uses(computation, "euler_e") else []
        lines += [f"    {name} = {source}[{index + 1}]" if julia else f"    {name} = {source}({index + 1});"
                  for name, source, index in plan.unpacking(computation)]
        for symbol, expr in computation.temporaries:
            lines.append(f"    {symbol.name} = {printer.doprint(expr)}{end}")
        for array, index, expr in computation.outputs:
            where = ", ".join(str(i + 1) for i in index)
            lines.append(f"    {array}[{where}] = {printer.doprint(expr)}" if julia else f"    {array}({where}) = {printer.doprint(expr)};")
        return lines

    def function(name: str, arguments: str, result: str, lines: Sequence[str], doc: str) -> list[str]:
        if julia:
            return [f'"""{doc}"""', f"function {name}({arguments})", *lines, f"    return {result}", "end", ""]
        return [f"function {result} = {name}({arguments})", f"  % {doc}", *lines, "end", ""]

    zeros = (lambda k: f"zeros({k})") if julia else (lambda k: f"zeros({k}, 1)")
    arguments = "t, state, mu, p"
    if plan.form == "explicit":
        out += function("rhs", arguments, "dstate", [
            f"    dstate = {zeros(2 * n)}{end}",
            f"    dstate[1:{n}] = state[{n + 1}:{2 * n}]" if julia else f"    dstate(1:{n}) = state({n + 1}:{2 * n});",
            *body(plan.dynamics),
        ], "d(state)/dt = [dot(q); ddot(q)] at time t (a state on the constraint manifold).")
        out += function("multipliers", arguments, "lam", [f"    lam = {zeros(m)}{end}", *body(plan.multipliers)],  # type: ignore[arg-type]
                        "lambda_1..lambda_m at time t (a state on the constraint manifold).")
    else:
        out += function("linear_system", arguments, "solution", [
            f"    aug_matrix = zeros({size}, {size}){end}",
            f"    aug_rhs = {zeros(size)}{end}",
            *body(plan.dynamics),
            f"    solution = aug_matrix \\ aug_rhs{end}",
        ], "[ddot(q); Lambda]: the solution of [M -J^T; J 0] x = [F; -c].")
        if julia:
            out += function("rhs", arguments, f"vcat(state[{n + 1}:{2 * n}], solution[1:{n}])",
                            ["    solution = linear_system(t, state, mu, p)"], "d(state)/dt = [dot(q); ddot(q)] at time t.")
            out += function("multipliers", arguments, f"linear_system(t, state, mu, p)[{n + 1}:{size}] .* exp(mu * t)", [],
                            "lambda_1..lambda_m at time t: Lambda_k exp(mu t).")
        else:
            out += function("rhs", arguments, "dstate", [
                "    solution = linear_system(t, state, mu, p);",
                f"    dstate = [state({n + 1}:{2 * n})(:); solution(1:{n})];",
            ], "d(state)/dt = [dot(q); ddot(q)] at time t.")
            out += function("multipliers", arguments, "lam", [
                "    solution = linear_system(t, state, mu, p);",
                f"    lam = solution({n + 1}:{size}) * exp(mu * t);",
            ], "lambda_1..lambda_m at time t: Lambda_k exp(mu t).")
    residual_lines = [f"    pos_residual = {zeros(m)}{end}", f"    vel_residual = {zeros(m)}{end}", *body(plan.residuals)]
    out += function("residuals", "t, state, p", "(pos_residual, vel_residual)" if julia else "[pos_residual, vel_residual]",
                    residual_lines, "(f_k(q, t), J dot(q) + df_k/dt): both vanish on the constraint manifold.")
    return "\n".join(out).rstrip("\n") + "\n"


EMITTERS: Mapping[str, Callable[[Plan], str]] = {
    "python": _python,
    "c": _c,
    "fortran": _fortran,
    "julia": lambda plan: _script(plan, "julia"),
    "octave": lambda plan: _script(plan, "octave"),
}


def export_code(derivation: Derivation, language: str) -> str:
    """The source code of the right-hand side, multipliers and residuals of a derivation (mu symbolic) in `language`."""
    if language not in EMITTERS:
        raise ExportError(f"unknown language '{language}'", f"use one of: {', '.join(LANGUAGES)}")
    return EMITTERS[language](plan(derivation))
