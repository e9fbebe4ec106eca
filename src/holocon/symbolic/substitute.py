"""A system with some parameters replaced by numbers everywhere (derive and report --set)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import sympy

from holocon.errors import UsageError
from holocon.model import System, frozen_mapping


def number(value: float) -> sympy.Expr:
    """`value` as sympy prints it shortest: an Integer for a whole number, else the Float of its shortest repr."""
    return sympy.Integer(int(value)) if float(value).is_integer() and abs(value) < 2**53 else sympy.Float(repr(float(value)))


def with_parameters(system: System, values: Mapping[str, float]) -> System:
    """`system` with the named parameters replaced by `values` in every expression, and as their values.

    The parameters stay listed (with the new values), so that solve and the report's system section still name
    them; the file text gets a comment naming the values, so that caches keyed on it tell the two apart.
    """
    if not values:
        return system
    known = {parameter.name: parameter for parameter in system.parameters}
    unknown = [name for name in values if name not in known]
    if unknown:
        listed = ", ".join(known) or "none"
        raise UsageError(f"`parameters` {unknown[0]}: '{system.name}' has no parameter '{unknown[0]}'", f"its parameters: {listed}")
    mapping = {known[name].symbol: number(value) for name, value in values.items()}

    def put(expr: sympy.Expr | None) -> sympy.Expr | None:
        return None if expr is None else expr.xreplace(mapping)

    parameters = tuple(
        dataclasses.replace(parameter, value=float(values[parameter.name]), description=_noted(parameter.description))
        if parameter.name in values else parameter
        for parameter in system.parameters
    )
    comment = "".join(f"\n# parameter set: {name}={float(value)!r}" for name, value in sorted(values.items()))
    return dataclasses.replace(
        system,
        lagrangian0=put(system.lagrangian0),
        kinetic=put(system.kinetic),
        potential=put(system.potential),
        constraints=tuple(put(f) for f in system.constraints),
        forces=tuple(put(q) for q in system.forces),
        definitions=tuple((name, put(expr)) for name, expr in system.definitions),
        initial=frozen_mapping({name: put(expr) for name, expr in system.initial.items()}),
        parameters=parameters,
        text=system.text + comment if system.text else system.text,
    )


def _noted(description: str) -> str:
    return f"{description}; substituted into the results" if description else "substituted into the results"
