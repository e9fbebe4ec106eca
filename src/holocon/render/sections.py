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
from holocon.symbolic.derive import implicit_reason

DERIVATIVE_NAME = re.compile(r"^(dot|ddot)\((\w+)\)$")


@dataclass(frozen=True)
class Label:
    """A symbol with a coordinate subscript, such as p_theta or F_y (printed p_{\\theta} in LaTeX)."""

    base: str
    index: sympy.Symbol


@dataclass(frozen=True)
class Entry:
    """An entry of a matrix or vector, such as M[y1,y1] or c[1]: indices are coordinates or constraint numbers."""

    base: str
    indices: tuple[sympy.Symbol | int, ...]


@dataclass(frozen=True)
class Relation:
    """One row `lhs = rhs`, optionally tagged (the coordinate of an equation) and annotated."""

    lhs: sympy.Expr | Label | Entry
    rhs: sympy.Expr | str  # a str is shown verbatim (numbers exactly as given, 'not set')
    tag: sympy.Expr | None = None
    note: str = ""
    unit: str = ""  # canonical unit text of the quantity (System.units), "" when the system gives none


@dataclass(frozen=True)
class UnitMark:
    """A unit in a row of prose, such as the [m] after a coordinate (canonical text, never the file's)."""

    text: str


@dataclass(frozen=True)
class Line:
    """A row of prose: text pieces, expressions (a tuple of expressions prints as a list) and units."""

    parts: tuple[str | sympy.Expr | tuple[sympy.Expr, ...] | UnitMark, ...]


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


NUMBER_TEXT = re.compile(r"-?\d+(\.\d*)?(e[-+]?\d+)?")


def units_of(derivation: Derivation) -> Mapping[str, str]:
    """The system's units (System.units): name or key such as "ddot(x)", "lambda_1" -> canonical text; {} without units."""
    return derivation.system.units


def unit_after_value(row: Relation) -> bool:
    """Whether a row's unit follows its value (m = 0.3 kg) rather than its name (ddot(x) [m/s^2] = ...).

    Only a number takes its unit after it, and not a unit starting with 1 ("0.1 1/s" would read as a product).
    """
    return isinstance(row.rhs, str) and NUMBER_TEXT.fullmatch(row.rhs) is not None and not row.unit.startswith("1")


def _quotient(numerator: str | None, denominator: str | None) -> str:
    """The canonical text of numerator/denominator (a power from an energy, say), "" when either is unknown."""
    if not numerator or not denominator:
        return ""
    from holocon.io.units import parse_unit

    return (parse_unit(numerator) / parse_unit(denominator)).text


def _marked(symbols: Sequence[sympy.Symbol], units: Mapping[str, str]) -> tuple[str | sympy.Expr | UnitMark, ...]:
    """Symbols as a comma-separated list, each followed by its unit where it has one: y [m], theta [rad]."""
    parts: list[str | sympy.Expr | UnitMark] = []
    for position, symbol in enumerate(symbols):
        if position:
            parts.append(", ")
        parts.append(symbol)
        if symbol.name in units:
            parts.append(UnitMark(units[symbol.name]))
    return tuple(parts) if parts else ("(none)",)


def system_section(derivation: Derivation) -> Block:
    """Name, title, coordinates, independent coordinates, time, mu, parameters and definitions."""
    system = derivation.system
    units = units_of(derivation)
    rows: list[Row] = []
    if system.title:
        rows.append(Line((system.title,)))
    if system.description.strip():
        rows.append(Line((" ".join(system.description.split()),)))
    rows.append(Line(("source: " + system.source,)))
    if units:
        # the units of the coordinates and of time belong to the system's description, beside their names
        rows.append(Line(("coordinates: ", *_marked(system.coordinates, units))))
        rows.append(Line(("independent: ", derivation.independent)))
        rows.append(Line(("time: ", *_marked((system.time,), units))))
    else:
        rows.append(Line(("coordinates: ", system.coordinates)))
        rows.append(Line(("independent: ", derivation.independent)))
        rows.append(Line(("time: ", system.time)))
    mu_unit = units.get("mu", "")
    if derivation.mu_value is None:
        mark = (UnitMark(mu_unit),) if mu_unit else ()
        rows.append(Line(("time parameter ", system.mu, *mark, f" symbolic (file value {_number(system.mu_value)})")))
    else:
        rows.append(Relation(system.mu, _number(derivation.mu_value), note="forced", unit=mu_unit))
    for parameter in system.parameters:
        unit = parameter.unit or units.get(parameter.name, "")
        rows.append(Relation(parameter.symbol, _number(parameter.value), note=parameter.description, unit=unit))
    for name, expression in system.definitions:
        rows.append(Relation(sympy.Symbol(name), expression, note="definition", unit=units.get(name, "")))
    return Block("system", f"System {system.name}", tuple(rows))


def lagrangian_section(derivation: Derivation) -> Block:
    """L = L0 exp(mu t) and its parts T and V when the file gave them."""
    system = derivation.system
    energy = units_of(derivation).get("energy", "")
    rows: list[Row] = [Relation(sympy.Symbol("L"), derivation.lagrangian, unit=energy)]
    if system.kinetic is not None:
        rows.append(Relation(sympy.Symbol("T"), system.kinetic, unit=energy))
    if system.potential is not None:
        rows.append(Relation(sympy.Symbol("V"), system.potential, unit=energy))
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
    units = units_of(derivation)
    for velocity, expression in derivation.dependent_velocities.items():
        rows.append(Relation(velocity, expression, note="dependent velocity, from the velocity constraints",
                             unit=units.get(velocity.name, "")))
    return Block("constraints", "Constraints f_k(q, t) = 0", tuple(rows))


def equations_section(derivation: Derivation) -> Block:
    """The Euler-Lagrange equations d/dt dL/dqdot - dL/dq = exp(mu t) Q + sum lambda_k df_k/dq."""
    rows = tuple(Relation(e.lhs, e.rhs, tag=e.coordinate) for e in derivation.equations)
    return Block("equations", "Equations of motion d/dt dL/d(dot q) - dL/dq = exp(mu t) Q + sum_k lambda_k df_k/dq", rows)


def implicit_note(derivation: Derivation) -> str:
    """Why accelerations and multipliers are not shown solved (the mass-matrix form), and how to get them."""
    return f"accelerations left implicit: {implicit_reason(derivation)} (use --explicit to solve them symbolically)"


def is_implicit(derivation: Derivation) -> bool:
    """Whether the derivation is in the mass-matrix form (accelerations and multipliers not solved)."""
    return derivation.form == "mass_matrix"


def scaled_multiplier(symbol: sympy.Symbol) -> sympy.Symbol:
    """Lambda_k = lambda_k exp(-mu t), the unknown of the linear system, for the multiplier symbol lambda_k."""
    return sympy.Symbol("L" + symbol.name[1:], real=True)


def linear_system_section(derivation: Derivation) -> Block:
    """The mass-matrix form: nonzero entries of M, forcing, J and c of M qdd - J^T Lambda = forcing, J qdd = -c."""
    system = derivation.system
    q = system.coordinates
    grow = sympy.exp(derivation.mu * system.time)
    units = units_of(derivation)
    rows: list[Row] = [Line((implicit_note(derivation),))]
    rows.extend(Relation(lam, scaled_multiplier(lam) * grow, unit=units.get(lam.name, "")) for lam in derivation.multiplier_symbols)
    mass, jacobian = derivation.mass_matrix, derivation.constraint_jacobian
    rows.extend(
        Relation(Entry("M", (q[i], q[j])), mass[i, j]) for i in range(mass.rows) for j in range(mass.cols) if mass[i, j] != 0
    )
    rows.extend(Relation(Entry("forcing", (qi,)), f) for qi, f in zip(q, derivation.forcing) if f != 0)
    rows.extend(
        Relation(Entry("J", (k + 1, q[i])), jacobian[k, i])
        for k in range(jacobian.rows) for i in range(jacobian.cols) if jacobian[k, i] != 0
    )
    rows.extend(Relation(Entry("c", (k + 1,)), c) for k, c in enumerate(derivation.constraint_bias) if c != 0)
    rows.append(Line(("entries not listed are 0",)))
    title = "Accelerations left implicit: M ddot(q) - J^T Lambda = forcing, J ddot(q) = -c"
    return Block("linear-system", title, tuple(rows))


def accelerations_section(derivation: Derivation) -> Block:
    """ddot(q_i) on the constraint manifold, or the linear system they solve in the mass-matrix form."""
    if is_implicit(derivation):
        return linear_system_section(derivation)
    system = derivation.system
    values = _abbreviated(derivation, "accelerations", system.coordinate_names, derivation.accelerations)
    rows = _acceleration_rows(derivation, values)
    return Block("accelerations", "Accelerations", rows + _definitions_note(derivation, values))


def _abbreviated(derivation: Derivation, group: str, names: Sequence[str], values: Sequence[sympy.Expr]) -> tuple[sympy.Expr, ...]:
    """The results of one group ("accelerations", "mu_zero.multipliers", ...) in their forms through the definitions,
    where the derivation has shorter ones (Derivation.abbreviated)."""
    shorter = derivation.abbreviated
    return tuple(shorter.get(f"{group}.{name}", value) for name, value in zip(names, values))


def _definitions_note(derivation: Derivation, values: Sequence[sympy.Expr]) -> tuple[Row, ...]:
    """A line naming the definitions the values are written in (their expressions are in the system section)."""
    used = set().union(*(value.free_symbols for value in values)) if values else set()
    names = {symbol.name for symbol in used}
    written = tuple(
        sympy.Symbol(name, real=True) for name, _ in derivation.system.definitions if name in names or f"dot({name})" in names
    )
    if not written:
        return ()
    rates = " and their time derivatives" if any(name.startswith("dot(") for name in names) else ""
    return (Line(("written with the definitions ", written, f" of the system section{rates}")),)


def _acceleration_rows(derivation: Derivation, values: Sequence[sympy.Expr]) -> tuple[Row, ...]:
    units = units_of(derivation)
    return tuple(Relation(a, value, unit=units.get(a.name, "")) for a, value in zip(derivation.system.accelerations, values))


def _multiplier_rows(derivation: Derivation, values: Sequence[sympy.Expr]) -> tuple[Row, ...]:
    if not derivation.multiplier_symbols:
        return (Line(("none (no constraints)",)),)
    units = units_of(derivation)
    return tuple(Relation(symbol, value, unit=units.get(symbol.name, ""))
                 for symbol, value in zip(derivation.multiplier_symbols, values))


def multipliers_section(derivation: Derivation) -> Block:
    """lambda_k on the constraint manifold."""
    if is_implicit(derivation) and derivation.multiplier_symbols:
        return Block("multipliers", "Multipliers", (Line((implicit_note(derivation),)),))
    values = _abbreviated(derivation, "multipliers", derivation.system.multiplier_names, derivation.multipliers)
    return Block("multipliers", "Multipliers", _multiplier_rows(derivation, values) + _definitions_note(derivation, values))


def constraint_forces_section(derivation: Derivation) -> Block:
    """F_i = sum_k lambda_k df_k/dq_i."""
    system = derivation.system
    if is_implicit(derivation):
        # in the multiplier symbols they are the right-hand sides of the equations of motion already
        rows: tuple[Row, ...] = (Line((implicit_note(derivation),)),)
    else:
        values = _abbreviated(derivation, "constraint_forces", system.coordinate_names, derivation.constraint_forces)
        units = units_of(derivation)
        rows = tuple(Relation(Label("F", q), force, unit=units.get(f"Q({q.name})", ""))
                     for q, force in zip(system.coordinates, values)) + _definitions_note(derivation, values)
    return Block("constraint-forces", "Constraint forces F_i = sum_k lambda_k df_k/dq_i", rows)


def momenta_section(derivation: Derivation) -> Block:
    """p_i = dL/d dot(q_i)."""
    system = derivation.system
    units = units_of(derivation)
    rows = tuple(Relation(Label("p", q), p, unit=units.get(f"p({q.name})", ""))
                 for q, p in zip(system.coordinates, derivation.momenta))
    return Block("momenta", "Canonical momenta p_i = dL/d(dot q_i)", rows)


def mu_zero_section(derivation: Derivation) -> Block:
    """The mu -> 0 limit of accelerations and multipliers, and the check against L0 alone."""
    system = derivation.system
    limit = derivation.mu_zero
    accelerations = _abbreviated(derivation, "mu_zero.accelerations", system.coordinate_names, limit.accelerations)
    multipliers = _abbreviated(derivation, "mu_zero.multipliers", system.multiplier_names, limit.multipliers)
    rows: list[Row] = list(_acceleration_rows(derivation, accelerations))
    if is_implicit(derivation):
        rows.append(Line((implicit_note(derivation),)))
    elif derivation.multiplier_symbols:
        rows.extend(_multiplier_rows(derivation, multipliers))
    rows.extend(_definitions_note(derivation, accelerations + multipliers))
    verdict = "yes" if limit.agrees_with_natural_lagrangian else "NO"
    rows.append(Line((f"agrees with the natural Lagrangian L0: {verdict}",)))
    return Block("mu-zero", "Limit mu -> 0", tuple(rows))


def _momentum_rate_unit(units: Mapping[str, str], coordinate: sympy.Symbol, time: str) -> str:
    """The unit of dot(p_q): the momentum's over time."""
    return _quotient(units.get(f"p({coordinate.name})"), units.get(time))


def _implicit_legendre_rows(transform, name: str, mass_shown: bool, units: Mapping[str, str], time: str) -> list[Row]:
    """The implicit form of a Legendre transform: M dot(q) = p exp(-mu t) - a, H and dot(p) at those velocities."""
    q = transform.coordinates
    mass = transform.mass_matrix
    where = "M as in the linear system above" if mass_shown else "M the entries below"
    explanation = (
        f"implicit form ({transform.reason}): the velocities dot(q) are the solution of M dot(q) = p exp(-mu t) - a,"
        f" {where}, a = dL0/d(dot q) at dot(q) = 0; {name} and dot(p) are written in q, p, t and these velocities"
    )
    rows: list[Row] = [Line((explanation,))]
    if not mass_shown:
        rows.extend(
            Relation(Entry("M", (q[i], q[j])), mass[i, j]) for i in range(mass.rows) for j in range(mass.cols) if mass[i, j] != 0
        )
    rows.extend(Relation(Entry("M dot(q)", (qi,)), rhs) for qi, rhs in zip(q, transform.velocity_rhs))
    rows.append(Relation(sympy.Symbol(name), transform.hamiltonian, note="p.dot(q) - L at M dot(q) = p exp(-mu t) - a",
                         unit=units.get("energy", "")))
    for e in transform.equations:
        rows.append(Relation(sympy.Symbol(f"dot({e.momentum.name})"), e.momentum_rate, tag=e.coordinate,
                             unit=_momentum_rate_unit(units, e.coordinate, time)))
    return rows


def _legendre_rows(
    transform, note: str, name: str, mass_shown: bool = False, units: Mapping[str, str] | None = None, time: str = ""
) -> list[Row]:
    """Velocities in canonical variables, the Hamiltonian `name` and Hamilton's equations of a holocon.symbolic.canonical.Legendre."""
    if transform is None:
        return [Line((note,))]
    units = units or {}
    if getattr(transform, "implicit", False):
        return _implicit_legendre_rows(transform, name, mass_shown, units, time)
    rows: list[Row] = [
        Relation(sympy.Symbol(f"dot({q.name})"), v, note="from the momenta", unit=units.get(f"dot({q.name})", ""))
        for q, v in zip(transform.coordinates, transform.velocities)
    ]
    rows.append(Relation(sympy.Symbol(name), transform.hamiltonian, unit=units.get("energy", "")))
    for e in transform.equations:
        rows.append(Relation(sympy.Symbol(f"dot({e.coordinate.name})"), e.coordinate_rate, tag=e.coordinate, note="dH/dp",
                             unit=units.get(f"dot({e.coordinate.name})", "")))
        rows.append(Relation(sympy.Symbol(f"dot({e.momentum.name})"), e.momentum_rate, tag=e.coordinate,
                             unit=_momentum_rate_unit(units, e.coordinate, time)))
    return rows


def _mass_shown(derivation: Derivation, transform) -> bool:
    """Whether an implicit transform's M is the derivation's, printed already in the linear-system section."""
    mass = getattr(transform, "mass_matrix", None)
    return is_implicit(derivation) and mass is not None and mass.shape == derivation.mass_matrix.shape \
        and mass == derivation.mass_matrix


def hamiltonian_section(derivation: Derivation) -> Block | None:
    """H(q, p, t) = sum p dot(q) - L and Hamilton's equations dot(p) = -dH/dq + exp(mu t) Q + sum lambda_k df_k/dq."""
    if derivation.canonical is None:
        return None
    hamiltonian = derivation.canonical.hamiltonian
    units = units_of(derivation)
    rows = _legendre_rows(hamiltonian.transform, hamiltonian.note, "H", _mass_shown(derivation, hamiltonian.transform),
                          units, derivation.system.time.name)
    if hamiltonian.transform is not None and hamiltonian.note:
        rows.append(Line((hamiltonian.note,)))  # e.g. why the multipliers are not in canonical variables
    for symbol, value in zip(derivation.multiplier_symbols, hamiltonian.multipliers):
        rows.append(Relation(symbol, value, note="in canonical variables", unit=units.get(symbol.name, "")))
    return Block("hamiltonian", "Hamiltonian H(q, p, t) = sum p dot(q) - L; Hamilton's equations with multipliers", tuple(rows))


def reduced_section(derivation: Derivation) -> Block | None:
    """The reduced Lagrangian, equations, accelerations and Hamiltonian in the independent coordinates, or why not."""
    if derivation.canonical is None:
        return None
    reduced = derivation.canonical.reduced
    title = "Reduced system in the independent coordinates"
    if not reduced.available:
        return Block("reduced", title, (Line((reduced.note,)),))
    units = units_of(derivation)
    rows: list[Row] = [Relation(q, value, note="from the constraints", unit=units.get(q.name, ""))
                       for q, value in reduced.dependent.items()]
    rows.append(Relation(sympy.Symbol("L_red"), reduced.lagrangian, unit=units.get("energy", "")))
    rows.extend(Relation(e.lhs, e.rhs, tag=e.coordinate) for e in reduced.equations)
    system = derivation.system
    index = {q: i for i, q in enumerate(system.coordinates)}
    rows.extend(Relation(system.accelerations[index[q]], a, unit=units.get(system.accelerations[index[q]].name, ""))
                for q, a in zip(reduced.independent, reduced.accelerations))
    if reduced.equations and not reduced.accelerations:
        rows.append(Line((reduced.note,)))  # why the accelerations are missing
    if reduced.hamiltonian is not None:
        rows.extend(Relation(Label("p", q), p, unit=units.get(f"p({q.name})", ""))
                    for q, p in zip(reduced.hamiltonian.coordinates, reduced.hamiltonian.momenta))
    rows.extend(_legendre_rows(reduced.hamiltonian, reduced.hamiltonian_note, "H_red", _mass_shown(derivation, reduced.hamiltonian),
                               units, system.time.name))
    return Block("reduced", title, tuple(rows))


def energy_section(derivation: Derivation) -> Block | None:
    """E = T + V, dE/dt split into the powers of mu, forces and constraints, and h with dh/dt."""
    if derivation.canonical is None:
        return None
    energy = derivation.canonical.energy
    title = "Energy balance E = T + V; dE/dt = P_mu + P_Q + P_f + P_t"
    if not getattr(energy, "available", True):
        return Block("energy", title, (Line((energy.note,)),))
    units = units_of(derivation)
    joules = units.get("energy", "")
    watts = _quotient(joules, units.get(derivation.system.time.name))
    rows: list[Row] = [
        Relation(sympy.Symbol("E"), energy.energy, note=energy.source, unit=joules),
        Relation(sympy.Symbol("dot(E)"), energy.rate, note="dE/dt along the motion", unit=watts),
        Relation(sympy.Symbol("P_mu"), energy.dissipation, note="power dissipated through mu", unit=watts),
        Relation(sympy.Symbol("P_Q"), energy.forces, note="power of the forces", unit=watts),
        Relation(sympy.Symbol("P_f"), energy.constraints, note="power of the time-dependent constraints", unit=watts),
        Relation(sympy.Symbol("P_t"), energy.explicit_time, note="explicit time dependence of L0", unit=watts),
    ]
    if energy.remainder != 0:
        rows.append(Relation(sympy.Symbol("P_other"), energy.remainder, note="d/dt(E - h0): T not quadratic in the velocities",
                             unit=watts))
    rows.append(Relation(sympy.Symbol("h"), energy.energy_function, note="energy function", unit=joules))
    rows.append(Relation(sympy.Symbol("dot(h)"), energy.energy_function_rate,
                         note="-dL/dt at fixed state, plus the work of forces and constraints", unit=watts))
    return Block("energy", title, tuple(rows))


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
    "hamiltonian": hamiltonian_section,
    "reduced": reduced_section,
    "energy": energy_section,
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
