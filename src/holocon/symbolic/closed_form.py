"""Closed-form motion: where the constraints are linear in the dependent coordinates they are eliminated,
the reduced Euler-Lagrange equations are formed, and sympy's dsolve is called only when they are linear with
constant coefficients (dsolve on nonlinear equations has unbounded cost).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import sympy

from holocon.budget import stage
from holocon.io.expr import exact_number
from holocon.model import System, frozen_mapping
from holocon.numeric.initial import InitialState
from holocon.symbolic.calculus import pythagorean
from holocon.symbolic.derive import (
    Kinematics,
    choose_manifold,
    euler_lagrange,
    lagrange_expressions,
    reduce_to_independent,
)

MAX_CLOSED_FORM_COORDINATES = 3


@dataclass(frozen=True)
class ClosedForm:
    """Closed-form q(t) (and lambda_k(t) where they follow), or why there is none."""

    expressions: Mapping[str, sympy.Expr] | None
    reason: str = ""


def find_closed_form(system: System, mu: float, parameters: Mapping[str, float], state: InitialState) -> ClosedForm:
    """q(t) for every coordinate (and lambda_k(t)) where the reduced equations are linear with constant coefficients."""
    kin = Kinematics.of(system)
    t = system.time
    n, m = len(kin.q), len(system.constraints)
    jacobian = sympy.Matrix(list(system.constraints)).jacobian(list(kin.q)) if m else sympy.zeros(0, n)
    manifold = choose_manifold(system, kin, jacobian)
    dependent = dict(manifold.dependent_coordinates)
    if m and len(dependent) != m:
        return ClosedForm(None, "the constraints cannot be solved explicitly for the dependent coordinates")
    independent = list(manifold.independent)
    if len(independent) > MAX_CLOSED_FORM_COORDINATES:
        return ClosedForm(None, f"more than {MAX_CLOSED_FORM_COORDINATES} independent coordinates")
    numbers = {p.symbol: exact_number(parameters[p.name]) for p in system.parameters}
    numbers[system.mu] = exact_number(mu)
    index = {q: i for i, q in enumerate(kin.q)}
    reduction = reduce_to_independent(system, independent, dependent)
    ind_qd, ind_qdd = list(reduction.kinematics.qd), list(reduction.kinematics.qdd)
    equations = [
        pythagorean(sympy.expand((e - force).xreplace(numbers)))
        for e, force in zip(lagrange_expressions(reduction.lagrangian0, reduction.kinematics, system.mu), reduction.forces)
    ]
    state_symbols = independent + ind_qd + ind_qdd
    for equation in equations:
        if not equation.is_polynomial(*state_symbols) or sympy.Poly(equation, *state_symbols).total_degree() > 1:
            return ClosedForm(None, "the reduced equations of motion are nonlinear")
        if any(sympy.diff(equation, s).has(t) for s in state_symbols):
            return ClosedForm(None, "the reduced equations of motion have time-dependent coefficients")
    functions = {q: sympy.Function(q.name)(t) for q in independent}
    replace = {}
    for q, qd, qdd in zip(independent, ind_qd, ind_qdd):
        replace.update({qdd: functions[q].diff(t, 2), qd: functions[q].diff(t), q: functions[q]})
    odes = [sympy.Eq(equation.xreplace(replace), 0) for equation in equations]
    targets = [functions[q] for q in independent]
    ics = {}
    for q in independent:
        i = index[q]
        ics[functions[q].subs(t, 0)] = exact_number(state.q[i])
        ics[functions[q].diff(t).subs(t, 0)] = exact_number(state.qd[i])
    with stage("finding the closed form"):
        try:
            if len(odes) == 1:
                # The check above already proved linearity with constant coefficients; naming the hint makes
                # dsolve classify once (a full classify_ode tries every hint and costs seconds).
                solved = _dsolve_linear(odes[0], targets[0], ics)
                if solved is None:
                    return ClosedForm(None, "sympy does not classify the reduced equation as linear with constant coefficients")
            else:
                solved = sympy.dsolve(odes, targets, ics=ics)
        except (NotImplementedError, ValueError, TypeError) as error:
            return ClosedForm(None, f"sympy's dsolve could not solve the reduced equations ({error})")
    solved = solved if isinstance(solved, list) else [solved]
    paths = {eq.lhs: eq.rhs for eq in solved}
    if any(functions[q] not in paths for q in independent) or any(rhs.has(*functions.values()) for rhs in paths.values()):
        return ClosedForm(None, "sympy's dsolve gave no explicit solution")
    values = {q: paths[functions[q]] for q in independent}
    for q, expr in dependent.items():
        values[q] = expr.xreplace(numbers).xreplace(values)
    result = {q.name: _tidy_closed(values[q]) for q in kin.q}
    result.update(_closed_multipliers(system, kin, jacobian, manifold, numbers, values))
    return ClosedForm(frozen_mapping({name: _numeric(expr) for name, expr in result.items()}))


def _dsolve_linear(ode: sympy.Eq, function: sympy.Expr, ics: dict) -> sympy.Eq | None:
    """dsolve with the constant-coefficient hint that matches (homogeneous first), or None."""
    for hint in ("nth_linear_constant_coeff_homogeneous", "nth_linear_constant_coeff_undetermined_coefficients",
                 "nth_linear_constant_coeff_variation_of_parameters"):
        try:
            return sympy.dsolve(ode, function, hint=hint, ics=ics)
        except ValueError as error:
            if "match hint" in str(error):
                continue
            raise
    return None


def _closed_multipliers(system, kin, jacobian, manifold, numbers, values) -> dict[str, sympy.Expr]:
    """lambda_k(t) from the rows of the dependent coordinates: J_S^T Lambda = E_S - Q_S, lambda = Lambda exp(mu t)."""
    m = len(system.constraints)
    if not m:
        return {}
    t = system.time
    rows = [i for i, q in enumerate(kin.q) if q not in manifold.independent]
    paths = {}
    for i, q in enumerate(kin.q):
        paths[kin.qdd[i]] = sympy.diff(values[q], t, 2)
        paths[kin.qd[i]] = sympy.diff(values[q], t)
    for i, q in enumerate(kin.q):
        paths[q] = values[q]
    equations = euler_lagrange(system, kin, system.mu)
    rhs = sympy.Matrix([(equations[i] - system.forces[i]).xreplace(numbers).xreplace(paths) for i in rows])
    block = jacobian.extract(list(range(m)), rows).T.xreplace(numbers).xreplace(paths)
    if block.det() == 0:
        return {}
    scaled = block.LUsolve(rhs)
    grow = sympy.exp(numbers[system.mu] * t)
    return {name: _tidy_closed(grow * scaled[k]) for k, name in enumerate(system.multiplier_names)}


def _tidy_closed(expr: sympy.Expr) -> sympy.Expr:
    """A sum of terms with their exponentials merged: c1*t + c0 + c2*exp(k*t) reads best for these solutions."""
    return sympy.powsimp(sympy.expand(expr), combine="exp")


def _numeric(expr: sympy.Expr) -> sympy.Expr:
    """Every number as a double-precision Float (inside exp too), so that JSON and tables show numbers."""
    return sympy.nfloat(expr, n=17)


def evaluate_on(expr: sympy.Expr, t: sympy.Symbol, times: np.ndarray) -> np.ndarray:
    """A closed-form expression of t evaluated at the given times, as a float array."""
    # dummify: the time variable's name (any name a file may choose, say `power`) never meets numpy's in the namespace
    function = sympy.lambdify(t, expr, modules="numpy", dummify=True)
    return np.broadcast_to(np.asarray(function(times), dtype=float), times.shape).copy()
