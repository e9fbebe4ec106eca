"""Whether a system's equations can be solved for its accelerations and multipliers: independent constraints,
motion left, an invertible [M -J^T; J 0]; each failure named with its place in the file.
"""

from __future__ import annotations

from typing import NoReturn

import sympy

from holocon.errors import SystemFileError, counted
from holocon.model import System
from holocon.symbolic.linear import augmented_matrix
from holocon.symbolic.rank import GenericValues, generic_rank


def check_solvable(system: System, mass: sympy.Matrix, jacobian: sympy.Matrix) -> None:
    """Name the redundant or contradictory constraints, a motionless system, or the coordinate that makes the equations singular."""
    m, n = jacobian.rows, jacobian.cols
    values = GenericValues.of(jacobian)
    if _rank(values, list(range(m)), n) < m:
        _raise_dependent_constraint(system, jacobian, values)
    if m >= n:
        raise SystemFileError(
            f"{counted(m, 'independent constraint')} for {counted(n, 'coordinate')}: every coordinate is fixed, no motion is left",
            system.position(f"constraints.{m - 1}"),
            "a system needs fewer independent constraints than coordinates: remove a constraint or add a coordinate",
        )
    augmented = augmented_matrix(mass, jacobian) if m else mass
    if generic_rank(augmented) < augmented.rows:
        _raise_singular_mass(system, mass, jacobian)


def _rank(values: GenericValues, rows: list[int], n: int) -> int:
    """The generic rank of these rows of J (all n columns)."""
    return values.rank(rows, list(range(n)))


def _numbers(indices: list[int]) -> str:
    """1-based constraint numbers as text: "2", "1 and 3", "1, 2 and 4"."""
    numbers = [str(k + 1) for k in indices]
    return numbers[0] if len(numbers) == 1 else ", ".join(numbers[:-1]) + " and " + numbers[-1]


def _dependence_kind(system: System, jacobian: sympy.Matrix, indices: list[int]) -> str:
    """'redundant' or 'contradictory' where that can be decided exactly, else both words."""
    columns = list(range(jacobian.cols))
    constraints = [system.constraints[k] for k in indices]
    if not jacobian.extract(indices, columns).has(*system.coordinates):  # linear in the coordinates
        solutions = sympy.linsolve(constraints, list(system.coordinates))
        return "contradictory" if solutions == sympy.EmptySet else "redundant"
    if len(indices) == 2:  # the same surface, or two parallel ones: f2 = c f1 + d with numbers c, d
        first, second = constraints
        q = next(q for q in system.coordinates if sympy.diff(first, q) != 0)
        ratio = sympy.cancel(sympy.diff(second, q) / sympy.diff(first, q))
        rest = sympy.simplify(second - ratio * first) if not ratio.has(*system.coordinates) else None
        if rest is not None and not rest.has(*system.coordinates):
            return "redundant" if rest == 0 else "contradictory"
    return "redundant or contradictory"


def _first_dependence(values: GenericValues, m: int, n: int) -> tuple[int, list[int]]:
    """The first constraint that depends on the ones above it, and the fewest of those it depends on."""
    k = next(k for k in range(m) if _rank(values, list(range(k + 1)), n) < k + 1)
    others = list(range(k))
    for j in list(others):
        trial = [i for i in others if i != j]
        if _rank(values, trial + [k], n) < len(trial) + 1:
            others = trial
    return k, others


def _raise_dependent_constraint(system: System, jacobian: sympy.Matrix, values: GenericValues) -> NoReturn:
    """The error for constraints whose Jacobian has generic rank below their number."""
    k, others = _first_dependence(values, jacobian.rows, jacobian.cols)
    if not others:
        raise SystemFileError(
            f"constraint {k + 1} does not restrict the coordinates: its derivatives by the coordinates vanish",
            system.position(f"constraints.{k}"),
            "a constraint f(q, t) = 0 must depend on the coordinates; remove it or fix it",
        )
    group = others + [k]
    kind = _dependence_kind(system, jacobian, group)
    against = ("constraint " if len(others) == 1 else "constraints ") + _numbers(others)
    relation = {"redundant": f"is redundant: it follows from {against}", "contradictory": f"contradicts {against}"}
    raise SystemFileError(
        f"constraint {k + 1} {relation.get(kind, f'is redundant with or contradicts {against}')}"
        f" (the Jacobian of constraints {_numbers(group)} has rank {len(group) - 1} < {len(group)})",
        system.position(f"constraints.{k}"),
        "remove the repeated constraint" if kind == "redundant"
        else "fix the constraints: they cannot all hold at once" if kind == "contradictory"
        else "remove or fix it so that each constraint removes one degree of freedom",
    )


def _raise_singular_mass(system: System, mass: sympy.Matrix, jacobian: sympy.Matrix) -> NoReturn:
    """The error for a singular [M -J^T; J 0]: the coordinates without inertia, where there are such."""
    massless = [i for i in range(mass.rows) if all(value == 0 for value in mass.row(i))]
    free = [i for i in massless if all(value == 0 for value in jacobian.col(i))]
    for index in free:
        q = system.coordinates[index]
        raise SystemFileError(
            f"the mass matrix is singular: the velocity of '{q.name}' appears in no quadratic kinetic term and no constraint fixes '{q.name}'",
            system.position(f"coordinates.{index}"),
            f"give '{q.name}' a kinetic term, add a constraint for it, or remove it",
        )
    if massless:
        quoted = ", ".join(f"'{system.coordinates[i].name}'" for i in massless)
        raise SystemFileError(
            f"the mass matrix is singular: the velocities of {quoted} appear in no quadratic kinetic term and the constraints"
            " do not fix them",
            system.position(f"coordinates.{massless[0]}"),
            "give each of them a kinetic term, or add a constraint that determines it",
        )
    raise SystemFileError(
        "the equations of motion are singular: the mass matrix is not invertible on the constraint manifold",
        system.position("kinetic") or system.position("lagrangian"),
        "check the kinetic energy: every coordinate needs inertia or a constraint",
    )
