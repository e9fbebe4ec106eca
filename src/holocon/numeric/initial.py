"""The initial state of a solve: parameter and initial values, made consistent with the constraints.

Dependent coordinates are solved from the constraints (Newton with chosen columns; where several positions
fit, the lowest potential energy wins), dependent velocities from J qd + df/dt = 0. Given values that are
off the manifold by rounding are projected, anything further is refused, naming the constraint.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from holocon.errors import SolveError, SystemFileError, UsageError
from holocon.numeric.model import NumericModel, SystemInfo

if TYPE_CHECKING:
    from holocon.model import System

# Given initial values may be off the manifold by rounding (x = 0.5, y = -0.866 for a unit rod):
# a projection that moves them by at most this fraction of their scale is accepted with a warning.
PROJECTION_TOLERANCE = 1e-3
NEWTON_ITERATIONS = 60


@dataclass(frozen=True)
class InitialState:
    """A consistent initial state and the notes on how it was obtained."""

    q: np.ndarray
    qd: np.ndarray
    warnings: tuple[str, ...] = ()


class InconsistentInitialError(SolveError):
    """Initial values that violate a constraint by more than rounding."""


# ---------------------------------------------------------------------------------------------- input


def _did_you_mean(name: str, known: Sequence[str]) -> str | None:
    from holocon.io.expr import did_you_mean  # sympy: only on the way to an error

    return did_you_mean(name, known)


def check_names(system: System | SystemInfo, parameters: Mapping[str, object], initial: Mapping[str, object]) -> None:
    """Refuse parameter and initial-value names the system does not have, with the closest known name."""
    known = [p.name for p in system.parameters]
    for name in parameters:
        if name not in known:
            hint = _did_you_mean(name, known) or f"the parameters of {system.name} are: {', '.join(known) or 'none'}"
            raise UsageError(f"`parameters` {name}: '{system.name}' has no parameter '{name}'", hint)
    states = [*system.coordinate_names, *(f"dot({name})" for name in system.coordinate_names)]
    for name in initial:
        if name not in states:
            raise UsageError(
                f"`initial` {name}: '{system.name}' has no coordinate or velocity '{name}'",
                _did_you_mean(name, states) or f"use one of: {', '.join(states)}",
            )


def parameter_values(system: System | SystemInfo, overrides: Mapping[str, float] | None = None) -> dict[str, float]:
    """Parameter values from the file, overridden by `overrides`; a parameter with no value is an error."""
    overrides = dict(overrides or {})
    check_names(system, overrides, {})
    values: dict[str, float] = {}
    for parameter in system.parameters:
        value = overrides.get(parameter.name, parameter.value)
        if value is None:
            raise SystemFileError(
                f"parameter '{parameter.name}' has no value",
                system.position(f"parameters.{parameter.name}"),
                f"give it a value in the file, or with `parameters` {parameter.name}=VALUE",
            )
        if not math.isfinite(float(value)):
            raise UsageError(f"parameter '{parameter.name}' must be a finite number, got {value!r}")
        values[parameter.name] = float(value)
    return values


def initial_values(
    system: System | SystemInfo, parameters: Mapping[str, float], overrides: Mapping[str, float] | None = None,
    model: NumericModel | None = None,
) -> dict[str, float]:
    """The file's `initial` values (evaluated with the parameters), overridden by `overrides`.

    With a model whose generated code evaluates them (NumericModel.initial), that code is used, with numpy
    alone; otherwise sympy evaluates the expressions (a SystemInfo is then loaded as a System).
    """
    overrides = dict(overrides or {})
    check_names(system, {}, overrides)
    p = np.array([parameters[parameter.name] for parameter in system.parameters], dtype=float)
    with np.errstate(all="ignore"):
        generated = model.initial_values(p) if model is not None else None
    if generated is None or not all(math.isfinite(value) for value in generated.values()):
        # sympy says precisely what is wrong with a value (not a number, or not finite)
        generated = _evaluate_initial(system.load() if isinstance(system, SystemInfo) else system, parameters)
    values: dict[str, float] = {}
    for key, value in generated.items():
        if not math.isfinite(value):
            raise SystemFileError(f"the initial value of '{key}' is not finite", system.position(f"initial.{key}"))
        values[key] = value
    values.update({key: float(value) for key, value in overrides.items()})
    return values


def _evaluate_initial(system: System, parameters: Mapping[str, float]) -> dict[str, float]:
    import sympy

    from holocon.io.expr import as_expr

    numbers = {p.symbol: sympy.Float(parameters[p.name]) for p in system.parameters}
    values: dict[str, float] = {}
    for key, expr in system.initial.items():
        try:
            values[key] = float(as_expr(expr).xreplace(numbers).evalf())
        except TypeError:
            raise SystemFileError(f"the initial value of '{key}' is not a number", system.position(f"initial.{key}")) from None
    return values


# -------------------------------------------------------------------------------- consistent initial state


def _rank(block: np.ndarray) -> int:
    """Numerical rank, with singular values below 1e-9 of the block's scale counted as zero."""
    return int(np.linalg.matrix_rank(block, tol=1e-9 * max(1.0, np.abs(block).max())))


def _full_row_rank(block: np.ndarray) -> bool:
    """Whether the block's rank (_rank) is its number of rows.

    A row of zeros says no without the SVD: the 100-chain's first velocity subsets (the first links' columns)
    leave the last rows empty, and 201 SVDs of 100 x 100 blocks were 0.2 s of its start-up.
    """
    return bool(block.any(axis=1).all()) and _rank(block) == block.shape[0]


def _numeric_full_rank(model: NumericModel, columns: Sequence[int], t: float, base: np.ndarray, free: Sequence[int], p: np.ndarray) -> bool:
    """Whether J[:, columns] has full row rank at one of a few pseudo-random values of the free coordinates."""
    rng = np.random.default_rng(20261213)
    for _ in range(3):
        q = base.copy()
        q[list(free)] = rng.uniform(-1.3, 1.7, size=len(free))
        block = model.jacobian_matrix(t, q, p)[:, list(columns)]
        if np.all(np.isfinite(block)) and _full_row_rank(block):
            return True
    return False


def _first_full_rank(
    unknown: Sequence[int], preferred: Sequence[int], m: int, full_rank: Callable[[list[int]], bool]
) -> list[int] | None:
    """The first m of the unknown indices (preferred ones first, at most 201 subsets tried) whose block has rank m."""
    if len(unknown) < m:
        return None
    ordered = [i for i in preferred if i in unknown] + [i for i in unknown if i not in preferred]
    for count, subset in enumerate(itertools.combinations(ordered, m)):
        if count > 200:
            break
        if full_rank(list(subset)):
            return list(subset)
    return None


def _solvable_subset(model: NumericModel, unknown: Sequence[int], preferred: Sequence[int], t: float, base: np.ndarray, p: np.ndarray) -> list[int] | None:
    """m of the unknown coordinates whose Jacobian block is generically invertible, preferring `preferred`."""
    return _first_full_rank(unknown, preferred, model.m, lambda subset: _numeric_full_rank(model, subset, t, base, unknown, p))


def _newton(model: NumericModel, t: float, q: np.ndarray, columns: Sequence[int], p: np.ndarray) -> np.ndarray | None:
    """Gauss-Newton on f(q, t) = 0 moving only `columns` (minimum-norm steps); None if it does not converge."""
    q = q.copy()
    columns = list(columns)
    for _ in range(NEWTON_ITERATIONS):
        f = model.constraint_values(t, q, p)
        if not np.all(np.isfinite(f)):
            return None
        scale = max(1.0, float(np.abs(q).max(initial=0.0)))
        if np.abs(f).max() <= 1e-14 * scale:
            return q
        block = model.jacobian_matrix(t, q, p)[:, columns]
        if not np.all(np.isfinite(block)):
            return None
        step = np.linalg.lstsq(block, -f, rcond=None)[0]
        q[columns] += step
        if np.abs(step).max() <= 1e-15 * scale:
            break
    f = model.constraint_values(t, q, p)
    return q if np.all(np.isfinite(f)) and np.abs(f).max() <= 1e-11 * max(1.0, float(np.abs(q).max())) else None


def _roots(model: NumericModel, t: float, guess: np.ndarray, columns: Sequence[int], p: np.ndarray) -> list[np.ndarray]:
    """Distinct solutions for `columns` from several starting points (the constraints may allow several)."""
    scale = max(1.0, float(np.abs(guess).max(initial=0.0)))
    levels = sorted({0.0, 1.0, -1.0, scale, -scale})
    if len(columns) <= 4:
        starts = [np.array(point) for point in itertools.product(levels, repeat=len(columns))]
    else:
        rng = np.random.default_rng(7)
        starts = [np.zeros(len(columns))] + [rng.uniform(-scale, scale, len(columns)) for _ in range(300)]
    found: list[np.ndarray] = []
    for start in starts:
        q = guess.copy()
        q[list(columns)] = start
        root = _newton(model, t, q, columns, p)
        if root is not None and not any(np.abs(root - other).max() <= 1e-7 * scale for other in found):
            found.append(root)
    return found


def _describe_constraint(system: SystemInfo, k: int) -> str:
    return f"constraint {k + 1} ({system.constraint_texts[k]} = 0)"


def _project_given(
    model: NumericModel, t: float, guess: np.ndarray, given: Sequence[int], p: np.ndarray, names: Sequence[str], by_caller: bool
) -> tuple[np.ndarray, str]:
    """Project over-determined positions onto the manifold; refuse if that moves given values beyond rounding."""
    system = model.info
    residual = model.constraint_values(t, guess, p)
    worst = int(np.argmax(np.abs(residual)))
    projected = _newton(model, t, guess, range(model.n), p)
    scale = max(1.0, float(np.abs(guess).max()))
    moved = float(np.abs(projected - guess)[list(given)].max(initial=0.0)) if projected is not None else math.inf
    if moved > PROJECTION_TOLERANCE * scale:
        _refuse(system, f"the initial values violate {_describe_constraint(system, worst)}: residual {residual[worst]:.3g} at t = {t:g}"
                + (f"; the nearest consistent state is {moved:.3g} away" if math.isfinite(moved) else "; no consistent state was found near them"),
                by_caller)
    if moved <= 1e-12 * scale:
        return projected, ""  # consistent to double precision already: nothing worth a warning
    note = (
        f"initial values projected onto the constraints (moved by {moved:.2g}): "
        + ", ".join(f"{names[i]} = {projected[i]:.12g}" for i in given)
    )
    return projected, note


def _refuse(system: SystemInfo, message: str, by_caller: bool) -> None:
    """Refuse inconsistent initial values: the caller's mistake (UsageError) when it gave them, else the file's."""
    hint = "give fewer initial values: dependent coordinates and velocities are solved from the constraints"
    if by_caller:
        raise UsageError(message, hint)
    position = system.position("initial")
    raise SystemFileError(message, position, hint) if position else InconsistentInitialError(message, hint)


def consistent_initial_state(
    model: NumericModel, p: np.ndarray, values: Mapping[str, float], overrides: Sequence[str] = (), t: float = 0.0
) -> InitialState:
    """Initial q and qd on the constraint manifold: given values kept, missing independent ones 0, dependent ones solved.

    Where the constraints allow several positions, the one of lowest potential energy is taken (a warning
    says so). Given values that over-determine the state are projected if that moves them by at most
    PROJECTION_TOLERANCE of their scale, else refused, naming the violated constraint: as the caller's UsageError
    when `overrides` (the names of the values the caller gave, not the file) includes one of them.
    """
    system = model.info
    names = system.coordinate_names
    n, m = model.n, model.m
    q = np.array([values.get(name, 0.0) for name in names], dtype=float)
    qd = np.array([values.get(f"dot({name})", 0.0) for name in names], dtype=float)
    if not m:
        return InitialState(q, qd)
    warnings: list[str] = []
    given = [i for i, name in enumerate(names) if name in values]
    unknown = [i for i in range(n) if i not in given]
    independent = system.independent_names
    preferred = [i for i, name in enumerate(names) if independent is not None and name not in independent]
    positions_by_caller = any(names[i] in overrides for i in given)

    subset = _solvable_subset(model, unknown, preferred, t, q, p)
    roots = _roots(model, t, q, subset, p) if subset else []
    if roots:
        energies = [float(model.potential(t, root, p)) for root in roots]
        lowest = min(energies)
        tolerance = 1e-9 * max(1.0, abs(lowest))
        candidates = [root for root, energy in zip(roots, energies) if energy <= lowest + tolerance]
        chosen = min(candidates, key=lambda root: float(np.abs(root[subset] - q[subset]).sum()))
        if len(roots) > 1:
            others = "; ".join(", ".join(f"{names[i]} = {root[i]:.6g}" for i in subset) for root in roots if root is not chosen)
            warnings.append(
                f"the constraints allow several initial positions; took {', '.join(f'{names[i]} = {chosen[i]:.6g}' for i in subset)}"
                f" (lowest potential energy) over {others}; give {', '.join(names[i] for i in subset)} in the initial values to choose"
            )
        q = chosen
    else:
        q, note = _project_given(model, t, q, given, p, names, positions_by_caller)
        if note:
            warnings.append(note)

    jacobian = model.jacobian_matrix(t, q, p)
    rate = model.rate_values(t, q, p)
    given_v = [i for i, name in enumerate(names) if f"dot({name})" in values]
    unknown_v = [i for i in range(n) if i not in given_v]
    chosen_v = _first_full_rank(unknown_v, (subset or []) + preferred, m, lambda cols: _full_row_rank(jacobian[:, cols]))
    if chosen_v is not None:
        others = [i for i in range(n) if i not in chosen_v]
        qd[chosen_v] = np.linalg.solve(jacobian[:, chosen_v], -(rate + jacobian[:, others] @ qd[others]))
    else:
        residual = jacobian @ qd + rate
        correction = np.linalg.lstsq(jacobian, residual, rcond=None)[0]
        moved = float(np.abs(correction)[given_v].max(initial=0.0))
        scale = max(1.0, float(np.abs(qd).max()))
        if moved > PROJECTION_TOLERANCE * scale:
            worst = int(np.argmax(np.abs(residual)))
            _refuse(system, f"the initial velocities violate the time derivative of {_describe_constraint(system, worst)}:"
                    f" residual {residual[worst]:.3g} at t = {t:g}", any(f"dot({names[i]})" in overrides for i in given_v))
        qd = qd - correction
        if moved > 1e-12 * scale:
            warnings.append(
                f"initial velocities projected onto the velocity constraints (moved by {moved:.2g}): "
                + ", ".join(f"dot({names[i]}) = {qd[i]:.12g}" for i in given_v)
            )
    return InitialState(q, qd, tuple(warnings))
