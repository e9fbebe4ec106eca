"""What a derivation report says, section by section, independent of how it is printed.

Each section function turns a Derivation into a Block (a title and rows) or None when it has
nothing to say; the text and LaTeX renderers only format Blocks. A new section (the canonical
method's Hamiltonian, say) is one more function here, named in SECTIONS.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import sympy

from holocon.errors import UsageError
from holocon.model import Derivation

DERIVATIVE_NAME = re.compile(r"^(dot|ddot)\((\w+)\)$")


@dataclass(frozen=True)
class Label:
    """A symbol with a coordinate subscript, such as p_theta or F_y (printed p_{\\theta} in LaTeX)."""

    base: str
    index: sympy.Symbol


@dataclass(frozen=True)
class Relation:
    """One row `lhs = rhs`, optionally tagged (the coordinate of an equation) and annotated."""

    lhs: sympy.Expr | Label
    rhs: sympy.Expr | str  # a str is shown verbatim (numbers exactly as given, 'not set')
    tag: sympy.Expr | None = None
    note: str = ""


@dataclass(frozen=True)
class Line:
    """A row of prose: text pieces and expressions (a tuple of expressions prints as a list)."""

    parts: tuple[str | sympy.Expr | tuple[sympy.Expr, ...], ...]


Row = Relation | Line


@dataclass(frozen=True)
class Block:
    """One titled section of the report."""

    name: str
    title: str
    rows: tuple[Row, ...]


SectionFunction = Callable[[Derivation], Block | None]


def _number(value: float | None) -> str:
    return "not set" if value is None else repr(float(value))


def system_section(derivation: Derivation) -> Block:
    """Name, title, coordinates, independent coordinates, time, mu, parameters and definitions."""
    system = derivation.system
    rows: list[Row] = []
    if system.title:
        rows.append(Line((system.title,)))
    if system.description.strip():
        rows.append(Line((" ".join(system.description.split()),)))
    rows.append(Line(("source: " + system.source,)))
    rows.append(Line(("coordinates: ", system.coordinates)))
    rows.append(Line(("independent: ", derivation.independent)))
    rows.append(Line(("time: ", system.time)))
    if derivation.mu_value is None:
        rows.append(Line(("time parameter ", system.mu, f" symbolic (file value {_number(system.mu_value)})")))
    else:
        rows.append(Relation(system.mu, _number(derivation.mu_value), note="forced"))
    for parameter in system.parameters:
        rows.append(Relation(parameter.symbol, _number(parameter.value), note=parameter.description))
    for name, expression in system.definitions:
        rows.append(Relation(sympy.Symbol(name), expression, note="definition"))
    return Block("system", f"System {system.name}", tuple(rows))


def lagrangian_section(derivation: Derivation) -> Block:
    """L = L0 exp(mu t) and its parts T and V when the file gave them."""
    system = derivation.system
    rows: list[Row] = [Relation(sympy.Symbol("L"), derivation.lagrangian)]
    if system.kinetic is not None:
        rows.append(Relation(sympy.Symbol("T"), system.kinetic))
    if system.potential is not None:
        rows.append(Relation(sympy.Symbol("V"), system.potential))
    return Block("lagrangian", "Lagrangian L = (T - V) exp(mu t)", tuple(rows))


def constraints_section(derivation: Derivation) -> Block:
    """f_k(q, t) = 0, and the dependent velocities eliminated with the velocity constraints."""
    system = derivation.system
    if not system.constraints:
        return Block("constraints", "Constraints", (Line(("none",)),))
    rows: list[Row] = [
        Relation(constraint, sympy.Integer(0), tag=sympy.Symbol(f"f_{index + 1}"))
        for index, constraint in enumerate(system.constraints)
    ]
    for velocity, expression in derivation.dependent_velocities.items():
        rows.append(Relation(velocity, expression, note="dependent velocity, from the velocity constraints"))
    return Block("constraints", "Constraints f_k(q, t) = 0", tuple(rows))


def equations_section(derivation: Derivation) -> Block:
    """The Euler-Lagrange equations d/dt dL/dqdot - dL/dq = exp(mu t) Q + sum lambda_k df_k/dq."""
    rows = tuple(Relation(e.lhs, e.rhs, tag=e.coordinate) for e in derivation.equations)
    return Block("equations", "Equations of motion d/dt dL/d(dot q) - dL/dq = exp(mu t) Q + sum_k lambda_k df_k/dq", rows)


def accelerations_section(derivation: Derivation) -> Block:
    """ddot(q_i) on the constraint manifold."""
    system = derivation.system
    rows = tuple(Relation(a, value) for a, value in zip(system.accelerations, derivation.accelerations))
    return Block("accelerations", "Accelerations", rows)


def _multiplier_rows(derivation: Derivation, values: Sequence[sympy.Expr]) -> tuple[Row, ...]:
    if not derivation.multiplier_symbols:
        return (Line(("none (no constraints)",)),)
    return tuple(Relation(symbol, value) for symbol, value in zip(derivation.multiplier_symbols, values))


def multipliers_section(derivation: Derivation) -> Block:
    """lambda_k on the constraint manifold."""
    return Block("multipliers", "Multipliers", _multiplier_rows(derivation, derivation.multipliers))


def constraint_forces_section(derivation: Derivation) -> Block:
    """F_i = sum_k lambda_k df_k/dq_i."""
    system = derivation.system
    rows = tuple(Relation(Label("F", q), force) for q, force in zip(system.coordinates, derivation.constraint_forces))
    return Block("constraint-forces", "Constraint forces F_i = sum_k lambda_k df_k/dq_i", rows)


def momenta_section(derivation: Derivation) -> Block:
    """p_i = dL/d dot(q_i)."""
    system = derivation.system
    rows = tuple(Relation(Label("p", q), p) for q, p in zip(system.coordinates, derivation.momenta))
    return Block("momenta", "Canonical momenta p_i = dL/d(dot q_i)", rows)


def mu_zero_section(derivation: Derivation) -> Block:
    """The mu -> 0 limit of accelerations and multipliers, and the check against L0 alone."""
    system = derivation.system
    limit = derivation.mu_zero
    rows: list[Row] = [Relation(a, value) for a, value in zip(system.accelerations, limit.accelerations)]
    if derivation.multiplier_symbols:
        rows.extend(_multiplier_rows(derivation, limit.multipliers))
    verdict = "yes" if limit.agrees_with_natural_lagrangian else "NO"
    rows.append(Line((f"agrees with the natural Lagrangian L0: {verdict}",)))
    return Block("mu-zero", "Limit mu -> 0", tuple(rows))


SECTIONS: Mapping[str, SectionFunction] = {
    "system": system_section,
    "lagrangian": lagrangian_section,
    "constraints": constraints_section,
    "equations": equations_section,
    "accelerations": accelerations_section,
    "multipliers": multipliers_section,
    "constraint-forces": constraint_forces_section,
    "momenta": momenta_section,
    "mu-zero": mu_zero_section,
}


def blocks(derivation: Derivation, sections: Sequence[str] | None = None) -> list[Block]:
    """The report's blocks, all of them in order or only the named sections (in the order given)."""
    names = list(SECTIONS) if sections is None else list(sections)
    unknown = [name for name in names if name not in SECTIONS]
    if unknown:
        raise UsageError(f"unknown section '{unknown[0]}'", "sections: " + ", ".join(SECTIONS))
    built = (SECTIONS[name](derivation) for name in names)
    return [block for block in built if block is not None]


def display_symbol(symbol: sympy.Symbol) -> sympy.Symbol:
    """The Symbol named dot(q)/ddot(q) renamed so that sympy's printers put a dot over q (q1 -> qdot_1)."""
    match = DERIVATIVE_NAME.match(symbol.name)
    if match is None:
        return symbol
    from sympy.printing.conventions import split_super_sub

    modifier, name = match.groups()
    base, supers, subs = split_super_sub(name)
    renamed = base + modifier + "".join("__" + s for s in supers) + "".join("_" + s for s in subs)
    return sympy.Symbol(renamed, **symbol.assumptions0)


def display_names(expr: sympy.Basic) -> dict[sympy.Symbol, sympy.Symbol]:
    """Every velocity/acceleration Symbol in `expr` -> its dotted display Symbol."""
    symbols = expr.free_symbols if isinstance(expr, sympy.Basic) else set()
    return {s: display_symbol(s) for s in symbols if isinstance(s, sympy.Symbol) and DERIVATIVE_NAME.match(s.name)}
