"""What every exported language prints: the identifiers, the straight-line computations of the three entry points
(sympy.cse) and the header comment. The language modules beside this one only print a Plan.
"""

from __future__ import annotations

import keyword
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import sympy

from holocon import escape
from holocon.errors import HoloconError
from holocon.io.expr import as_expr
from holocon.model import Derivation, System
from holocon.symbolic.linear import augmented_matrix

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
        *(f"  {par.name}: " + " ".join(filter(None, (par.description.strip(), f"[{par.unit}]" if par.unit else "")))
          for par in system.parameters if par.description.strip() or par.unit),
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


# ------------------------------------------------------------------------------------------------ constants


CONSTANT_NAMES = {sympy.pi: "pi", sympy.E: "euler_e"}


def named_constants(computation: Computation, which: frozenset = frozenset(CONSTANT_NAMES)) -> Computation:
    """pi and/or E as the named constants pi and euler_e, for printers that would declare them themselves or misname E."""
    atoms: set[sympy.Basic] = set()
    for expr in [*(e for _, e in computation.temporaries), *(e for _, _, e in computation.outputs)]:
        atoms |= expr.atoms(sympy.NumberSymbol)
    unknown = [atom for atom in atoms if atom not in CONSTANT_NAMES]
    if unknown:
        raise ExportError(f"the constant {unknown[0]} has no export", "write it as a number or a parameter")
    constants = {atom: sympy.Symbol(CONSTANT_NAMES[atom], real=True) for atom in atoms if atom in which}
    if not constants:
        return computation
    return Computation(
        tuple((symbol, expr.xreplace(constants)) for symbol, expr in computation.temporaries),
        tuple((array, index, expr.xreplace(constants)) for array, index, expr in computation.outputs),
    )
