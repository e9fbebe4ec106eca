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
# Newton stops about sqrt(eps) from a double root (a tangency): roots this close (times the scale) are one.
MERGE_DISTANCE = 1e-6
# At a tangency (the Jacobian block's singular values below SNAP_CONDITION of its largest), solved values
# within SNAP_DISTANCE of 0 (times the scale) are tried at 0 exactly.
SNAP_CONDITION = 1e-6
SNAP_DISTANCE = 1e-6
# Solved values are rounded to a shorter decimal within this many ulps, or to 0 within TIDY_ZERO of the
# scale, where the rounded value fits the constraints better than the unrounded one.
TIDY_ULPS = 10
TIDY_ZERO = 1e-14
# The diagnosis of initial values no state fits: a constraint residual below this (times the scale) is met;
# the bounds it reports are found by this many bisections; a smallest failing set is sought among this many.
FEASIBLE_TOLERANCE = 1e-9
BISECTIONS = 30
FEASIBLE_ITERATIONS = 30
MAX_DIAGNOSED_CONSTRAINTS = 12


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
        if root is not None:
            root = _snapped(model, t, root, columns, p, scale)
            if not any(np.array_equal(root, other) for other in found):
                found.append(root)
    return _merged(model, t, found, p, scale)


def _snapped(model: NumericModel, t: float, root: np.ndarray, columns: Sequence[int], p: np.ndarray, scale: float) -> np.ndarray:
    """A root at a tangency (the block J[:, columns] nearly singular: x = l on a pendulum) with its small values
    set to 0 and the other columns solved again, where that fits the constraints at least as well.

    Newton converges slowly there and stops about sqrt(eps) away: y = -5.96e-8 for y = 0.
    """
    block = model.jacobian_matrix(t, root, p)[:, list(columns)]
    if not np.all(np.isfinite(block)):
        return root
    values = np.linalg.svd(block, compute_uv=False)
    if values.size and values.min() > SNAP_CONDITION * max(1.0, float(values.max())):
        return root
    # as consistent as Newton's own roots: the snapped value is the tangency, Newton's only near it
    best, residual = root, max(_residual(model, t, root, p), 1e-14 * scale)
    for j in columns:
        if root[j] == 0 or abs(root[j]) > SNAP_DISTANCE * scale:
            continue
        trial = best.copy()
        trial[j] = 0.0
        rest = [i for i in columns if i != j]
        solved = _newton(model, t, trial, rest, p) if rest else trial
        if solved is not None and _residual(model, t, solved, p) <= residual:
            best, residual = solved, _residual(model, t, solved, p)
    return best


def _residual(model: NumericModel, t: float, q: np.ndarray, p: np.ndarray) -> float:
    f = model.constraint_values(t, q, p)
    return float(np.abs(f).max(initial=0.0)) if np.all(np.isfinite(f)) else math.inf


def _merged(model: NumericModel, t: float, roots: list[np.ndarray], p: np.ndarray, scale: float) -> list[np.ndarray]:
    """One root for each cluster of roots closer than MERGE_DISTANCE: the member or the mean that fits best.

    Where the constraints are tangent (x = l on a pendulum: y**2 = 0) Newton stops about sqrt(eps) from the
    double root, on either side; their mean is the root itself (y = 0 exactly), not two roots to choose from.
    """
    clusters: list[list[int]] = []  # indices into roots, in the order they were found
    for index, root in enumerate(roots):
        near = [cluster for cluster in clusters if any(np.abs(root - roots[j]).max() <= MERGE_DISTANCE * scale for j in cluster)]
        clusters = [cluster for cluster in clusters if cluster not in near] + [sorted([index, *(j for cluster in near for j in cluster)])]
    chosen = []
    for cluster in sorted(clusters):
        members = [roots[j] for j in cluster]
        options = [*members, np.mean(members, axis=0)] if len(members) > 1 else members
        chosen.append(min(options, key=lambda q: _residual(model, t, q, p)))
    return chosen


def _tidy(values: np.ndarray, indices: Sequence[int], residual: Callable[[np.ndarray], float], scale: float) -> np.ndarray:
    """Solved values rounded to the shortest decimal within TIDY_ULPS ulps (or to 0 within TIDY_ZERO of the
    scale) where the rounded value fits the equations better: y = -0.8, not -0.8000000000000009, but
    sqrt(3)/2 kept to the last digit."""
    values = values.copy()
    allowed = residual(values)
    for i in indices:
        value = float(values[i])
        candidates = [0.0] if abs(value) <= TIDY_ZERO * scale else []
        candidates += [float(f"{value:.{digits}g}") for digits in range(1, 16)]
        for candidate in candidates:
            if candidate == value:
                break
            if candidate and abs(candidate - value) > TIDY_ULPS * math.ulp(value):
                continue
            trial = values.copy()
            trial[i] = candidate
            if residual(trial) < allowed:  # strictly: a rounding the constraints cannot tell apart is not kept
                values, allowed = trial, residual(trial)
                break
    return values


def _describe_constraint(system: SystemInfo, k: int) -> str:
    return f"constraint {k + 1} ({system.constraint_texts[k]} = 0)"


def _project_given(
    model: NumericModel, t: float, guess: np.ndarray, given: Sequence[int], p: np.ndarray, names: Sequence[str],
    overrides: Sequence[str], subset: Sequence[int] | None,
) -> tuple[np.ndarray, str]:
    """Project over-determined positions onto the manifold; refuse if that moves given values beyond rounding,
    saying which constraint cannot be met and which values make it so (_diagnose)."""
    system = model.info
    projected = _newton(model, t, guess, range(model.n), p)
    scale = max(1.0, float(np.abs(guess).max()))
    moved = float(np.abs(projected - guess)[list(given)].max(initial=0.0)) if projected is not None else math.inf
    if moved > PROJECTION_TOLERANCE * scale:
        free = list(subset) if subset else [i for i in range(model.n) if i not in given]
        message, hint, culprits = _diagnose(model, t, guess, free, p, names, overrides, given)
        _refuse(system, message, any(names[i] in overrides for i in culprits), hint, over_determined=subset is None)
    if moved <= 1e-12 * scale:
        return projected, ""  # consistent to double precision already: nothing worth a warning
    note = (
        f"initial values projected onto the constraints (moved by {moved:.2g}): "
        + ", ".join(f"{names[i]} = {projected[i]:.12g}" for i in given)
    )
    return projected, note


def _feasible(
    model: NumericModel, t: float, q: np.ndarray, rows: Sequence[int], free: Sequence[int], p: np.ndarray,
    starts: Sequence[np.ndarray] | None = None,
) -> np.ndarray | None:
    """A state meeting the constraints `rows` by moving only the coordinates `free`, or None if none was found.

    Gauss-Newton (minimum-norm steps) on those constraints from the given state and a few more starts (or
    from `starts`), each also shifted a little: a squared constraint has no slope at 0 (y**2 at y = 0).
    """
    rows, free = list(rows), list(free)
    scale = max(1.0, float(np.abs(q).max(initial=0.0)))
    tolerance = FEASIBLE_TOLERANCE * scale
    if not rows:
        return q
    if not free:
        f = model.constraint_values(t, q, p)[rows]
        return q if np.all(np.isfinite(f)) and np.abs(f).max() <= tolerance else None
    if starts is None:
        starts = [q[free]]
        if len(free) <= 2:
            starts += [np.array(point) for point in itertools.product((-scale, 0.0, scale), repeat=len(free))]
        else:
            rng = np.random.default_rng(11)
            starts += [rng.uniform(-scale, scale, len(free)) for _ in range(8)]
    shift = np.random.default_rng(3).uniform(0.05, 0.15, len(free)) * scale
    for point in [shifted for start in starts for shifted in (np.asarray(start, dtype=float), start + shift)]:
        trial = q.copy()
        trial[free] = point
        best, stalled = math.inf, 0
        with np.errstate(all="ignore"):
            for _ in range(FEASIBLE_ITERATIONS):
                f = model.constraint_values(t, trial, p)[rows]
                if not np.all(np.isfinite(f)):
                    break
                size = float(np.abs(f).max())
                if size <= tolerance:
                    return trial
                # no progress for a few steps: a least-squares minimum above zero, not a solution on the way
                stalled = stalled + 1 if size > 0.9 * best else 0
                best = min(best, size)
                if stalled >= 4:
                    break
                block = model.jacobian_matrix(t, trial, p)[np.ix_(rows, free)]
                if not np.all(np.isfinite(block)):
                    break
                step = np.linalg.lstsq(block, -f, rcond=None)[0]
                if not np.any(step):
                    break
                trial[free] += step
    return None


def _involves(model: NumericModel, t: float, q: np.ndarray, rows: Sequence[int], i: int, p: np.ndarray) -> bool:
    """Whether the constraints `rows` depend on coordinate i (at the state or at two pseudo-random ones)."""
    rng = np.random.default_rng(5)
    points = [q] + [q + rng.uniform(-0.7, 0.9, size=q.shape) for _ in range(2)]
    with np.errstate(all="ignore"):
        return any(np.any(np.nan_to_num(model.jacobian_matrix(t, point, p)[list(rows), i]) != 0) for point in points)


def _bound(
    model: NumericModel, t: float, q: np.ndarray, rows: Sequence[int], i: int, free: Sequence[int], p: np.ndarray
) -> tuple[str, float] | None:
    """How coordinate i must change for the constraints `rows` to be met moving `free` with it: ('at most' or
    'at least', the bound), ('equal to', the value) where the others determine it, or None if no value does."""
    moved = [*free, i]
    reached = _feasible(model, t, q, rows, moved, p)
    if reached is None:
        return None
    if len(free) < len(rows):  # as many constraints as coordinates moved with i: i is determined
        return "equal to", float(reached[i])
    infeasible, feasible, state = float(q[i]), float(reached[i]), reached
    for _ in range(BISECTIONS):
        middle = 0.5 * (infeasible + feasible)
        trial = q.copy()
        trial[i] = middle
        found = _feasible(model, t, trial, rows, free, p, [state[list(free)], q[list(free)]])
        if found is None:
            infeasible = middle
        else:
            feasible, state = middle, found
    return ("at most" if feasible < q[i] else "at least"), feasible


def _phrase(bound: tuple[str, float]) -> str:
    how, value = bound
    return f"{'' if how == 'equal to' else how + ' '}{value:.6g}"


def _diagnose(
    model: NumericModel, t: float, guess: np.ndarray, free: Sequence[int], p: np.ndarray, names: Sequence[str],
    overrides: Sequence[str], given: Sequence[int],
) -> tuple[str, str | None, list[int]]:
    """Why no state meets the constraints with the fixed values: (message, hint, the values at fault).

    Finds a smallest set of constraints that cannot be met together (dropping one at a time while the rest still
    cannot), the fixed values they involve, whether one of them alone is out of what the constraints allow, and
    the bound each would have to meet with the others kept.
    """
    system = model.info
    n, m = model.n, model.m
    fixed = [i for i in range(n) if i not in free]
    at = f" at t = {t:g}" if t else ""
    rows = list(range(m))
    if _feasible(model, t, guess, rows, free, p) is not None:
        return (f"no initial state meeting the constraints was found near the initial values{at}", None, [i for i in fixed if i in given])
    failing = rows
    if m <= MAX_DIAGNOSED_CONSTRAINTS:
        for k in rows:
            rest = [r for r in failing if r != k]
            if rest and _feasible(model, t, guess, rest, free, p) is None:
                failing = rest
    involved = [i for i in fixed if _involves(model, t, guess, failing, i, p)] or fixed

    def label(i: int) -> str:
        source = "given" if names[i] in overrides else "from the file" if i in given else "not given, so 0"
        return f"{names[i]} = {guess[i]:.6g} ({source})"

    if len(failing) == 1:
        what = _describe_constraint(system, failing[0])
    else:
        what = (f"constraints {', '.join(str(k + 1) for k in failing[:-1])} and {failing[-1] + 1} ("
                + "; ".join(f"{system.constraint_texts[k]} = 0" for k in failing) + ") together")
    for i in involved:
        others = [j for j in range(n) if j != i]
        if _feasible(model, t, guess, failing, others, p) is None:
            bound = _bound(model, t, guess, failing, i, others, p)
            allowed = f": {names[i]} must be {_phrase(bound)}" if bound else ""
            hint = f"give {names[i]} a value {_phrase(bound).replace('at ', 'of at ')}" if bound and bound[0] != "equal to" else None
            return f"the initial value {label(i)} is outside what {what} allows{allowed}{at}", hint, [i]
    listed = [label(i) for i in involved]
    values = listed[0] if len(listed) == 1 else f"{', '.join(listed[:-1])} and {listed[-1]}"
    changes = []
    for i in involved:
        bound = _bound(model, t, guess, rows, i, free, p)
        if bound is not None:
            kept = ", ".join(f"{names[j]} = {guess[j]:.6g}" for j in involved if j != i)
            changes.append(f"with {kept}, {names[i]} must be {_phrase(bound)}" if kept else f"{names[i]} must be {_phrase(bound)}")
    hint = ("change one of them: " if len(involved) > 1 else "") + "; ".join(changes) if changes else None
    return f"the initial values violate {what}: it cannot be met with {values}{at}", hint, involved


def _refuse(system: SystemInfo, message: str, by_caller: bool, hint: str | None = None, over_determined: bool = True) -> None:
    """Refuse inconsistent initial values: the caller's mistake (UsageError) when it gave them, else the file's."""
    fewer = "give fewer initial values: dependent coordinates and velocities are solved from the constraints"
    hint = (f"{hint}; or {fewer}" if over_determined else hint) if hint else fewer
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

    subset = _solvable_subset(model, unknown, preferred, t, q, p)
    roots = _roots(model, t, q, subset, p) if subset else []
    if roots:
        scale = max(1.0, float(np.abs(q).max(initial=0.0)))
        roots = [_tidy(root, subset, lambda trial: _residual(model, t, trial, p), scale) for root in roots]
        energies = [float(model.potential(t, root, p)) for root in roots]
        lowest = min(energies)
        tolerance = 1e-9 * max(1.0, abs(lowest))
        candidates = [root for root, energy in zip(roots, energies) if energy <= lowest + tolerance]
        chosen = min(candidates, key=lambda root: float(np.abs(root[subset] - q[subset]).sum()))
        if len(roots) > 1:
            state = lambda root: ", ".join(f"{names[i]} = {root[i]:.6g}" for i in subset)
            others = "; ".join(state(root) for root in roots if root is not chosen)
            why = f"over {others} (a tie: equal potential energy)" if len(candidates) > 1 else f"(lowest potential energy) over {others}"
            warnings.append(
                f"the constraints allow several initial positions; took {state(chosen)} {why};"
                f" give {', '.join(names[i] for i in subset)} in the initial values to choose"
            )
        q = chosen
    else:
        q, note = _project_given(model, t, q, given, p, names, overrides, subset)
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
        velocity_residual = lambda trial: float(np.abs(jacobian @ trial + rate).max(initial=0.0))
        qd = _tidy(qd, chosen_v, velocity_residual, max(1.0, float(np.abs(qd).max(initial=0.0))))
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
