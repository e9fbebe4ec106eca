"""The initial state of a solve: parameter and initial values, made consistent with the constraints.

Dependent coordinates are solved from the constraints (Newton with chosen columns; where several positions
fit, the lowest potential energy wins), dependent velocities from J qd + df/dt = 0. Given values that are
off the manifold by rounding are projected, anything further is refused, naming the constraint.
"""

from __future__ import annotations

import ast
import itertools
import math
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from holocon.errors import HoloconError, SolveError, SystemFileError, UsageError
from holocon.numeric.model import NumericModel, SystemInfo, plain

if TYPE_CHECKING:
    from holocon.model import System

# Given initial values may be off the manifold by rounding (x = 0.5, y = -0.866 for a unit rod):
# a projection that moves them by at most this fraction of their scale is accepted with a warning.
PROJECTION_TOLERANCE = 1e-3
# Given velocities whose residual J qd + df/dt would move none of them by more than this fraction of their
# scale are consistent to rounding: projected without a warning, or kept as they are where the velocities not
# given take the rest (_completed_velocities).
VELOCITY_ROUNDING = 1e-12
# positions a whole number of turns apart agree to rounding of the angle (about 1e-16 of its size per operation)
SAME_STATE_TOLERANCE = 1e-9
NEWTON_ITERATIONS = 60
MAX_SUBSETS = 201  # the subsets of m unknowns tried for an invertible block, in order (preferred ones first)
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
ROOT_TOLERANCE = 1e-11  # |f| of an accepted Newton root, relative to its scale
# The diagnosis of initial values no state fits: a constraint residual below this (times the scale) is met;
# the bounds it reports are found by this many bisections; a smallest failing set is sought among this many.
FEASIBLE_TOLERANCE = 1e-9
BISECTIONS = 30
FEASIBLE_ITERATIONS = 30
MAX_DIAGNOSED_CONSTRAINTS = 12
# consistent_initial_states runs at most about this many Jacobian entries of Newton problems at once
BATCH_NEWTON_CELLS = 2_000_000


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
    """The first m of the unknown indices (preferred ones first, at most MAX_SUBSETS tried) whose block has rank m."""
    if len(unknown) < m:
        return None
    for count, subset in enumerate(itertools.combinations(_ordered(unknown, preferred), m)):
        if count >= MAX_SUBSETS:
            break
        if full_rank(list(subset)):
            return list(subset)
    return None


def _ordered(unknown: Sequence[int], preferred: Sequence[int]) -> list[int]:
    """The unknown indices, preferred ones first: _first_full_rank takes its subsets of m in this order."""
    return [i for i in preferred if i in unknown] + [i for i in unknown if i not in preferred]


def _solvable_subset(model: NumericModel, unknown: Sequence[int], preferred: Sequence[int], t: float, base: np.ndarray, p: np.ndarray) -> list[int] | None:
    """m of the unknown coordinates whose Jacobian block is generically invertible, preferring `preferred`."""
    return _first_full_rank(unknown, preferred, model.m, lambda subset: _numeric_full_rank(model, subset, t, base, unknown, p))


def _newton(model: NumericModel, t: float, q: np.ndarray, columns: Sequence[int], p: np.ndarray) -> np.ndarray | None:
    """Gauss-Newton on f(q, t) = 0 moving only `columns` (minimum-norm steps); None if it does not converge."""
    found = _newton_iterations(model, t, q, columns, p)
    if found is None:
        return None
    root, f = found
    return root if _small_for_its_terms(f, model.jacobian_matrix(t, root, p), root) else None


def _small_for_its_terms(f: np.ndarray, jacobian: np.ndarray, q: np.ndarray) -> np.ndarray | bool:
    """Whether every |f_k| <= ROOT_TOLERANCE max(1, sum_i |df_k/dq_i q_i|), per state for stacked arguments.

    Newton's own tests scale by the largest |q|, which grows without bound where it runs off to infinity along
    a flattening constraint (y - 1/x = 0 with y given: x -> -1e15, f still 2); sum_i |df_k/dq_i q_i| is the size
    of the constraint's terms where they are powers of q, and stays small there.
    """
    with np.errstate(all="ignore"):
        terms = np.abs(jacobian * q[..., None, :]).sum(axis=-1)
        return np.all(np.abs(f) <= ROOT_TOLERANCE * np.maximum(1.0, terms), axis=-1)


def _newton_iterations(
    model: NumericModel, t: float, q: np.ndarray, columns: Sequence[int], p: np.ndarray,
) -> tuple[np.ndarray, np.ndarray] | None:
    """_newton's iterations under its scaled tests: the root and f there, or None."""
    q = q.copy()
    columns = list(columns)
    for _ in range(NEWTON_ITERATIONS):
        f = model.constraint_values(t, q, p)
        if not np.all(np.isfinite(f)):
            return None
        scale = max(1.0, float(np.abs(q).max(initial=0.0)))
        if np.abs(f).max() <= 1e-14 * scale:
            return q, f
        block = model.jacobian_matrix(t, q, p)[:, columns]
        if not np.all(np.isfinite(block)):
            return None
        step = np.linalg.lstsq(block, -f, rcond=None)[0]
        q[columns] += step
        if np.abs(step).max() <= 1e-15 * scale:
            break
    f = model.constraint_values(t, q, p)
    return (q, f) if np.all(np.isfinite(f)) and np.abs(f).max() <= ROOT_TOLERANCE * max(1.0, float(np.abs(q).max())) else None


def _scale(q: np.ndarray) -> float:
    """The scale of a state: its largest magnitude, at least 1."""
    return max(1.0, float(np.abs(q).max(initial=0.0)))


def _starts(guess: np.ndarray, columns: Sequence[int]) -> list[np.ndarray]:
    """The starting values of `columns` from which _roots runs Newton (a grid of levels, or pseudo-random points)."""
    scale = _scale(guess)
    levels = sorted({0.0, 1.0, -1.0, scale, -scale})
    if len(columns) <= 4:
        return [np.array(point) for point in itertools.product(levels, repeat=len(columns))]
    rng = np.random.default_rng(7)
    return [np.zeros(len(columns))] + [rng.uniform(-scale, scale, len(columns)) for _ in range(300)]


def _roots(model: NumericModel, t: float, guess: np.ndarray, columns: Sequence[int], p: np.ndarray) -> list[np.ndarray]:
    """Distinct solutions for `columns` from several starting points (the constraints may allow several)."""
    scale = _scale(guess)
    found: list[np.ndarray] = []
    for start in _starts(guess, columns):
        q = guess.copy()
        q[list(columns)] = start
        root = _newton(model, t, q, columns, p)
        if root is not None:
            root = _snapped(model, t, root, columns, p, scale)
            root = _wrapped(model, t, root, guess, columns, p)
            if not any(np.array_equal(root, other) for other in found):
                found.append(root)
    return _merged(model, t, found, p, scale)


def _wrapped(model: NumericModel, t: float, root: np.ndarray, centre: np.ndarray, columns: Sequence[int], p: np.ndarray) -> np.ndarray:
    """root with each column that acts as an angle turned back to within half a turn of centre."""
    # Newton from a far start lands on the same assembly whole turns away: one position, not several to choose
    # from. A column acts as an angle where a whole number of turns changes neither the constraint values, the
    # potential nor the accelerations (tested, so that no coordinate is assumed to be one).
    wrapped = root
    for j in columns:
        turns = round(float(wrapped[j] - centre[j]) / (2 * math.pi))
        if turns == 0:
            continue
        trial = wrapped.copy()
        trial[j] -= turns * 2 * math.pi
        if _same_state(model, t, wrapped, trial, p):
            wrapped = trial
    return wrapped


def _same_state(model: NumericModel, t: float, q: np.ndarray, other: np.ndarray, p: np.ndarray) -> bool:
    """Whether two positions are physically one: equal constraint values, potential and accelerations (to rounding)."""
    ones = np.ones(model.n)
    try:
        with np.errstate(all="ignore"):
            pairs = [
                (model.constraint_values(t, q, p), model.constraint_values(t, other, p)),
                (np.atleast_1d(model.potential(t, q, p)), np.atleast_1d(model.potential(t, other, p))),
                (np.concatenate(model.accelerations(t, q, ones, 0.0, p)), np.concatenate(model.accelerations(t, other, ones, 0.0, p))),
            ]
    except (ArithmeticError, ValueError, TypeError, np.linalg.LinAlgError):
        return False  # a singular position or one Python cannot evaluate: not shown to be the same, so kept apart
    scale = _scale(q)
    return all(
        np.all(np.isfinite(a)) and np.all(np.isfinite(b))
        and bool(np.all(np.abs(a - b) <= SAME_STATE_TOLERANCE * scale * np.maximum(1.0, np.abs(a))))
        for a, b in pairs
    )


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


def _clusters(roots: Sequence[np.ndarray], scale: float) -> list[list[int]]:
    """The roots' indices grouped where they lie closer than MERGE_DISTANCE (transitively), clusters in sorted order."""
    if not roots:
        return []
    stacked = np.array(roots)
    near = np.abs(stacked[:, None, :] - stacked[None, :, :]).max(axis=2, initial=0.0) <= MERGE_DISTANCE * scale
    # the transitive closure: each index joins the smallest index it reaches, until nothing changes
    label = np.arange(len(roots))
    while True:
        reached = np.where(near, label[None, :], len(roots)).min(axis=1)
        joined = np.minimum(label, reached)
        joined = joined[joined]
        if np.array_equal(joined, label):
            break
        label = joined
    clusters: dict[int, list[int]] = {}
    for index, first in enumerate(label.tolist()):
        clusters.setdefault(first, []).append(index)
    return sorted(clusters.values())


def _merged(model: NumericModel, t: float, roots: list[np.ndarray], p: np.ndarray, scale: float) -> list[np.ndarray]:
    """One root for each cluster of roots closer than MERGE_DISTANCE: the member or the mean that fits best.

    Where the constraints are tangent (x = l on a pendulum: y**2 = 0) Newton stops about sqrt(eps) from the
    double root, on either side; their mean is the root itself (y = 0 exactly), not two roots to choose from.
    """
    chosen = []
    for cluster in _clusters(roots, scale):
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
        for candidate in _tidy_candidates(float(values[i]), scale):
            trial = values.copy()
            trial[i] = candidate
            if residual(trial) < allowed:  # strictly: a rounding the constraints cannot tell apart is not kept
                values, allowed = trial, residual(trial)
                break
    return values


def _tidy_candidates(value: float, scale: float, far: Sequence[bool] = ()) -> list[float]:
    """The roundings of one value _tidy tries, in its order: 0 near 0, then 1 to 15 significant digits, those
    within TIDY_ULPS ulps, up to the first that is the value itself.

    far[d - 1]: the rounding to d digits is farther than TIDY_ULPS ulps for certain (_far_roundings), so the
    test below would skip it: it is skipped without being formatted.
    """
    tried = []
    near_zero = abs(value) <= TIDY_ZERO * scale
    for digits in range(0 if near_zero else 1, 16):
        if not near_zero and digits <= len(far) and far[digits - 1]:
            continue
        candidate = 0.0 if digits == 0 else float(f"{value:.{digits}g}")
        if candidate == value:
            break
        if candidate and abs(candidate - value) > TIDY_ULPS * math.ulp(value):
            continue
        tried.append(candidate)
    return tried


# _far_roundings looks at the roundings to 1 to FAR_DIGITS digits: beyond 14, no rounding is ever far enough
FAR_DIGITS = 14


def _far_roundings(values: Sequence[float]) -> np.ndarray:
    """(values, FAR_DIGITS): whether the rounding of each value to d digits lies more than TIDY_ULPS ulps from it
    for certain.

    From the value's 17 significant digits (within half a unit of the 17th): its distance to the nearest decimal
    of d digits is the tail after the d-th digit, to within that half unit. An ulp is less than 22.2 units of
    the 17th digit, and the rounded decimal is within an ulp of its float: a tail more than (TIDY_ULPS + 2) * 23
    units from either end is farther than TIDY_ULPS ulps.
    """
    usable = [math.isfinite(value) and value != 0.0 for value in values]
    # "d.dddddddddddddddd" (the 18 characters before the exponent) of each value, read as one array of digits
    text = "".join([f"{abs(value):.16e}"[:18] if ok else "0.0000000000000000" for value, ok in zip(values, usable)])
    characters = np.frombuffer(text.encode("ascii"), dtype=np.uint8).reshape(len(usable), 18)
    digits = characters[:, [0, *range(2, 18)]].astype(np.int64) - ord("0")
    digits17 = digits @ 10 ** np.arange(16, -1, -1, dtype=np.int64)
    widths = 10 ** (17 - np.arange(1, FAR_DIGITS + 1, dtype=np.int64))
    tails = digits17[:, None] % widths[None, :]
    far = np.minimum(tails, widths[None, :] - tails) > (TIDY_ULPS + 2) * 23
    far[~np.array(usable, dtype=bool)] = False
    return far


def _tidy_candidate_pairs(values: Sequence[float], scales: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """The roundings _tidy_candidates(values[k], scales[k]) tries, of every k: (the k of each, the rounding), by k
    and in _tidy_candidates' order. Only the roundings _far_roundings cannot rule out are formatted."""
    count = len(values)
    array, scale = np.asarray(values, dtype=float).reshape(count), np.asarray(scales, dtype=float).reshape(count)
    with np.errstate(all="ignore"):
        magnitude = np.abs(array)
        near_zero = magnitude <= TIDY_ZERO * scale
        # where np.spacing is math.ulp: finite values below the largest binade (whose ulp numpy takes as inf)
        plain = np.isfinite(array) & ~near_zero & (magnitude < 1e300)
    owners: list[int] = []
    found: list[float] = []
    order: list[int] = []  # the number of digits of each rounding (0 for 0): _tidy_candidates' order
    for k in np.flatnonzero(~plain).tolist():  # near 0 (0 is tried first), not finite, or huge: one at a time
        listed = _tidy_candidates(values[k], scales[k])
        owners += [k] * len(listed)
        found += listed
        order += range(len(listed))
    picked = np.flatnonzero(plain)
    settled = np.zeros(count, dtype=bool)
    open_ = ~_far_roundings([values[k] for k in picked.tolist()])
    for row, column in zip(*(index.tolist() for index in np.nonzero(open_))):  # in order of k, then of digits
        k = int(picked[row])
        if settled[k]:
            continue
        value = values[k]
        candidate = float(f"{value:.{column + 1}g}")
        if candidate == value:
            settled[k] = True
        elif not candidate or abs(candidate - value) <= TIDY_ULPS * math.ulp(value):
            owners.append(k)
            found.append(candidate)
            order.append(column + 1)
    # the roundings to FAR_DIGITS + 1 to 15 digits are never ruled out: formatted for every value not settled
    for digits in range(FAR_DIGITS + 1, 16):
        rest = picked[~settled[picked]]
        rounded = np.array([float(f"{values[k]:.{digits}g}") for k in rest.tolist()], dtype=float)
        exact = rounded == array[rest]
        settled[rest[exact]] = True
        with np.errstate(all="ignore"):
            near = ~exact & ((rounded == 0) | (np.abs(rounded - array[rest]) <= TIDY_ULPS * np.spacing(magnitude[rest])))
        owners += rest[near].tolist()
        found += rounded[near].tolist()
        order += [digits] * int(near.sum())
    owner = np.array(owners, dtype=np.intp)
    sequence = np.lexsort((np.array(order, dtype=np.intp), owner)) if owners else np.zeros(0, dtype=np.intp)
    return owner[sequence], np.array(found, dtype=float)[sequence]


def _nearest_state(
    model: NumericModel, t: float, guess: np.ndarray, p: np.ndarray, projected: np.ndarray | None
) -> np.ndarray | None:
    """A state on the constraints near `guess`: the independent coordinates kept where Newton can, else `projected`."""
    dependent = _declared_dependent(model.info)
    kept = _newton(model, t, guess, dependent, p) if dependent else None
    return kept if kept is not None else projected


def _describe_constraint(system: SystemInfo, k: int) -> str:
    return f"constraint {k + 1} ({system.constraint_texts[k]} = 0)"


def _project_given(
    model: NumericModel, t: float, guess: np.ndarray, given: Sequence[int], p: np.ndarray, names: Sequence[str],
    overrides: Sequence[str], subset: Sequence[int] | None, hints: bool = True,
) -> tuple[np.ndarray, str]:
    """Project over-determined positions onto the manifold; refuse if that moves given values beyond rounding,
    saying which constraint cannot be met and which values make it so (_diagnose; without `hints`, the refusal
    keeps its message but not the hint's searches: the bounds to change a value to, a consistent state nearby)."""
    system = model.info
    scale = max(1.0, float(np.abs(guess).max()))
    shift = lambda state: float(np.abs(state - guess)[list(given)].max(initial=0.0)) if state is not None else math.inf
    columns = _projection_columns(model, t, guess, p) if subset is None else None
    # moving only m coordinates keeps the others exactly as written (x = 0.2 stays 0.2, y takes the rounding)
    projected = _newton(model, t, guess, columns, p) if columns else None
    if shift(projected) > PROJECTION_TOLERANCE * scale:
        projected = _newton(model, t, guess, range(model.n), p)
    moved = shift(projected)
    if moved > PROJECTION_TOLERANCE * scale:
        free = list(subset) if subset else [i for i in range(model.n) if i not in given]
        message, hint, culprits = _diagnose(model, t, guess, free, p, names, overrides, given, hints)
        nearest = _nearest_state(model, t, guess, p, projected) if hint is None and hints else None
        if nearest is not None:
            # Guessed values (a loop's dependent angles, to pick its assembly) are the usual cause: a consistent
            # state near them, to the digits the projection needs, can be pasted into the file.
            state = ", ".join(f"{names[i]} = {nearest[i]:.16g}" for i in given)
            hint = f"use the consistent state nearby, {state}"
        _refuse(system, message, any(names[i] in overrides for i in culprits), hint, over_determined=subset is None)
    if moved <= 1e-12 * scale:
        return projected, ""  # consistent to double precision already: nothing worth a warning
    note = (
        f"initial values projected onto the constraints (moved by {moved:.2g}): "
        + ", ".join(f"{names[i]} = {projected[i]:.12g}" for i in given)
    )
    return projected, note


def _projection_columns(model: NumericModel, t: float, q: np.ndarray, p: np.ndarray) -> list[int] | None:
    """The m coordinates a projection of over-determined values moves: the declared dependent ones where their
    block is invertible, else those the constraints are most sensitive to (QR with column pivoting), so that
    the move is small; None where the Jacobian at q has no invertible block."""
    import scipy.linalg

    with np.errstate(all="ignore"):
        jacobian = model.jacobian_matrix(t, q, p)
    if not np.isfinite(jacobian).all():
        return None
    dependent = _declared_dependent(model.info)
    if dependent and _full_row_rank(jacobian[:, dependent]):
        return dependent
    pivots = scipy.linalg.qr(jacobian, mode="r", pivoting=True)[1]
    columns = sorted(int(i) for i in pivots[: model.m])
    return columns if _full_row_rank(jacobian[:, columns]) else None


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
    overrides: Sequence[str], given: Sequence[int], hints: bool = True,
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
    for i in involved if hints else ():  # the bounds are the hint's alone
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
    model: NumericModel, p: np.ndarray, values: Mapping[str, float], overrides: Sequence[str] = (), t: float = 0.0,
    hints: bool = True,
) -> InitialState:
    """Initial q and qd on the constraint manifold: given values kept, missing independent ones 0, dependent ones solved.

    Where the constraints allow several positions, the one of lowest potential energy is taken (a warning
    says so). Given values that over-determine the state are projected if that moves them by at most
    PROJECTION_TOLERANCE of their scale, else refused, naming the violated constraint: as the caller's UsageError
    when `overrides` (the names of the values the caller gave, not the file) includes one of them. Without `hints`
    a refusal of the positions has the same message but a shorter hint (no searches for the values that would do).
    """
    q, qd, given, unknown, preferred = _layout(model, values)
    if not model.m:
        return _unconstrained(model, p, t, q, qd)
    subset = _solvable_subset(model, unknown, preferred, t, q, p)
    roots = _roots(model, t, q, subset, p) if subset else []
    return _finish(model, p, values, overrides, t, q, qd, given, preferred, subset, roots, hints=hints)


def _declared_dependent(system: SystemInfo) -> list[int]:
    """The coordinates the file's `independent:` leaves dependent (none where it has no `independent:`)."""
    independent = system.independent_names
    return [i for i, name in enumerate(system.coordinate_names) if independent is not None and name not in independent]


def _layout(model: NumericModel, values: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray, list[int], list[int], list[int]]:
    """q and qd from the values (0 where not given), the given and unknown coordinates, and the dependent ones."""
    names = model.info.coordinate_names
    q = np.array([values.get(name, 0.0) for name in names], dtype=float)
    qd = np.array([values.get(f"dot({name})", 0.0) for name in names], dtype=float)
    given = [i for i, name in enumerate(names) if name in values]
    unknown = [i for i in range(model.n) if i not in given]
    return q, qd, given, unknown, _declared_dependent(model.info)


def _group_layouts(model: NumericModel, values: Sequence[Mapping[str, float]]) -> list[tuple[np.ndarray, np.ndarray, list[int], list[int], list[int]]]:
    """_layout of each of values (all with the same names): q and qd of each, the index lists shared."""
    if not values:
        return []
    first = _layout(model, values[0])
    names = model.info.coordinate_names
    q = np.array([[given.get(name, 0.0) for name in names] for given in values], dtype=float).reshape(len(values), model.n)
    dots = [f"dot({name})" for name in names]
    qd = np.array([[given.get(name, 0.0) for name in dots] for given in values], dtype=float).reshape(len(values), model.n)
    return [(q[k].copy(), qd[k].copy(), *first[2:]) for k in range(len(values))]


def _finish(
    model: NumericModel, p: np.ndarray, values: Mapping[str, float], overrides: Sequence[str], t: float, q: np.ndarray,
    qd: np.ndarray, given: Sequence[int], preferred: Sequence[int], subset: list[int] | None, roots: list[np.ndarray],
    tidied: tuple[list[np.ndarray], list[float]] | None = None, hints: bool = True,
) -> InitialState:
    """consistent_initial_state from its position roots on: the choice among them (or the projection), then the velocities.

    tidied: the roots already tidied (_tidy) and their potential energies, as consistent_initial_states makes them.
    """
    q, warnings = _positions(model, p, overrides, t, q, given, subset, roots, tidied, hints)
    return _velocities(model, p, values, overrides, t, q, qd, subset, preferred, warnings)


def _in_constraints(model: NumericModel, t: float, q: np.ndarray, i: int, p: np.ndarray) -> bool:
    """Whether moving coordinate i changes the constraint values (a finite move: at y = 0, y**2 has no slope)."""
    moved = q.copy()
    moved[i] += 0.5 * _scale(q)
    with np.errstate(all="ignore"):
        return not np.array_equal(model.constraint_values(t, q, p), model.constraint_values(t, moved, p))


def _several_positions(zeroed: Sequence[str], chosen: str, others: Sequence[str], tie: bool, solved: Sequence[str]) -> str:
    """The warning of a position chosen among several roots: the one taken, over which and why, and how to choose."""
    listed = "; ".join(others)
    why = f"over {listed} (a tie: equal potential energy)" if tie else f"(lowest potential energy) over {listed}"
    held = f" with {', '.join(f'{name} = 0' for name in zeroed)} (not given)" if zeroed else ""
    return (f"the constraints allow several initial positions{held}; took {chosen} {why};"
            f" give {', '.join(solved)} in the initial values to choose")


def _positions(
    model: NumericModel, p: np.ndarray, overrides: Sequence[str], t: float, q: np.ndarray, given: Sequence[int],
    subset: list[int] | None, roots: list[np.ndarray], tidied: tuple[list[np.ndarray], list[float]] | None, hints: bool = True,
) -> tuple[np.ndarray, list[str]]:
    """_finish's positions: the root of lowest potential energy (or the given values projected), with the warnings."""
    system = model.info
    names = system.coordinate_names
    warnings: list[str] = []
    if roots:
        if tidied is None:
            scale = max(1.0, float(np.abs(q).max(initial=0.0)))
            roots = [_tidy(root, subset, lambda trial: _residual(model, t, trial, p), scale) for root in roots]
            energies = [float(model.potential(t, root, p)) for root in roots]
        else:
            roots, energies = tidied
        lowest = min(energies)
        tolerance = 1e-9 * max(1.0, abs(lowest))
        candidates = [root for root, energy in zip(roots, energies) if energy <= lowest + tolerance]
        chosen = min(candidates, key=lambda root: float(np.abs(root[subset] - q[subset]).sum()))
        if len(roots) > 1:
            state = lambda root: ", ".join(f"{names[i]} = {root[i]:.6g}" for i in subset)
            # the coordinates set to 0 decide which positions there are: a user who meant one of them to be solved
            # (a pendulum's height left out) sees why the choice looks odd
            zeroed = [names[i] for i in range(model.n) if i not in given and i not in subset and _in_constraints(model, t, chosen, i, p)]
            warnings.append(_several_positions(zeroed, state(chosen), [state(root) for root in roots if root is not chosen],
                                               len(candidates) > 1, [names[i] for i in subset]))
        q = chosen
    else:
        q, note = _project_given(model, t, q, given, p, names, overrides, subset, hints)
        if note:
            warnings.append(note)
    return q, warnings


def _velocity_unknowns(model: NumericModel, values: Mapping[str, float]) -> tuple[list[int], list[int]]:
    """The coordinates whose velocities are given, and the others."""
    names = model.info.coordinate_names
    given_v = [i for i, name in enumerate(names) if f"dot({name})" in values]
    return given_v, [i for i in range(model.n) if i not in given_v]


def _velocities(
    model: NumericModel, p: np.ndarray, values: Mapping[str, float], overrides: Sequence[str], t: float, q: np.ndarray,
    qd: np.ndarray, subset: list[int] | None, preferred: Sequence[int], warnings: list[str],
    measured: tuple[np.ndarray, np.ndarray, bool] | None = None,
) -> InitialState:
    """_finish's velocities at the positions q: dependent ones solved (_completed_velocities where no m of them
    have an invertible block), given ones kept where those can meet the constraints, else projected or refused.

    measured: J and df/dt at q and whether the first velocity subset has full rank, as consistent_initial_states
    evaluates them for many runs together.
    """
    system = model.info
    names = system.coordinate_names
    n, m = model.n, model.m
    jacobian, rate, first_full = measured if measured is not None else (model.jacobian_matrix(t, q, p), model.rate_values(t, q, p), False)
    given_v, unknown_v = _velocity_unknowns(model, values)
    order = (subset or []) + list(preferred)
    if first_full:  # the first subset _first_full_rank tries, known to have full rank
        chosen_v: list[int] | None = _ordered(unknown_v, order)[:m]
    else:
        chosen_v = _first_full_rank(unknown_v, order, m, lambda cols: _full_row_rank(jacobian[:, cols]))
    if chosen_v is not None:
        others = [i for i in range(n) if i not in chosen_v]
        qd[chosen_v] = np.linalg.solve(jacobian[:, chosen_v], -(rate + jacobian[:, others] @ qd[others]))
        velocity_residual = lambda trial: float(np.abs(jacobian @ trial + rate).max(initial=0.0))
        qd = _tidy(qd, chosen_v, velocity_residual, max(1.0, float(np.abs(qd).max(initial=0.0))))
    elif (completed := _completed_velocities(jacobian, rate, qd, given_v, unknown_v)) is not None and completed[1]:
        qd = completed[0]
    else:
        # from the unknown velocities that fit best, where there are any: what is left is the given ones' own
        # inconsistency, which the projection then moves (or the refusal names), not the zeros of the unknown ones
        as_given, qd = qd, completed[0] if completed is not None else qd
        residual = jacobian @ qd + rate
        correction = np.linalg.lstsq(jacobian, residual, rcond=None)[0]
        moved = float(np.abs(correction)[given_v].max(initial=0.0))
        scale = max(1.0, float(np.abs(qd).max()))
        if moved > PROJECTION_TOLERANCE * scale:
            worst = int(np.argmax(np.abs(residual)))
            _refuse(system, f"the initial velocities violate the time derivative of {_describe_constraint(system, worst)}:"
                    f" residual {residual[worst]:.3g} at t = {t:g}", any(f"dot({names[i]})" in overrides for i in given_v),
                    _consistent_velocities(model, jacobian, rate, as_given, given_v, unknown_v, order))
        qd = qd - correction
        if moved > VELOCITY_ROUNDING * scale:
            warnings.append(
                f"initial velocities projected onto the velocity constraints (moved by {moved:.2g}): "
                + ", ".join(f"dot({names[i]}) = {qd[i]:.12g}" for i in given_v)
            )
    note = _inertia_warning(model, p, t, q, qd, jacobian)
    return InitialState(q, qd, tuple([*warnings, note] if note else warnings))


def _completed_velocities(
    jacobian: np.ndarray, rate: np.ndarray, qd: np.ndarray, given_v: Sequence[int], unknown_v: Sequence[int],
) -> tuple[np.ndarray, bool] | None:
    """qd with the velocities not given solved as well as they can be, the given ones kept to the bit, where no m
    of the unknown ones have an invertible block; and whether they meet J qd + df/dt = 0 with the given ones (then
    the state is kept). None where no unknown velocity is in a constraint or least squares fails.

    Among the unknown velocities that fit, the smallest in the least-squares sense (the minimum-norm solution
    over the unknown columns J involves; the others stay 0). They fit where what is left of the residual is
    one the projection would pass without a word: removing it would move no given velocity by more than
    VELOCITY_ROUNDING of the scale.
    """
    columns = [i for i in unknown_v if jacobian[:, i].any()]
    if not columns:
        return None  # nothing to cancel the residual with: the projection decides
    others = [i for i in range(len(qd)) if i not in columns]
    trial = qd.copy()
    try:
        with np.errstate(all="ignore"):
            trial[columns] = np.linalg.lstsq(jacobian[:, columns], -(rate + jacobian[:, others] @ qd[others]), rcond=None)[0]
        if not np.isfinite(trial).all():
            return None
        velocity_residual = lambda values: float(np.abs(jacobian @ values + rate).max(initial=0.0))
        # the rounding the solved branch applies, for the same reason (0.8, not 0.8000000000000002); it takes a
        # rounding only where the residual drops, so the solution stays the least-squares one to within 10 ulps
        trial = _tidy(trial, columns, velocity_residual, max(1.0, float(np.abs(trial).max(initial=0.0))))
        left = np.linalg.lstsq(jacobian, jacobian @ trial + rate, rcond=None)[0]
    except np.linalg.LinAlgError:
        return None  # least squares did not converge: the projection decides
    moved = float(np.abs(left)[list(given_v)].max(initial=0.0))
    return trial, moved <= VELOCITY_ROUNDING * max(1.0, float(np.abs(qd).max(initial=0.0)))


def _consistent_velocities(
    model: NumericModel, jacobian: np.ndarray, rate: np.ndarray, qd: np.ndarray, given_v: Sequence[int], unknown_v: Sequence[int],
    order: Sequence[int],
) -> str | None:
    """The hint for given velocities that violate J qd + df/dt = 0: m velocities solved, the others kept (the
    velocities not given first, then the given ones of the solved coordinates, then the rest), to 16 digits, so
    that pasted they are a consistent state; None where no such choice has an invertible block."""
    names = model.info.coordinate_names
    candidates = [*unknown_v, *_ordered(given_v, order)]
    columns = _first_full_rank(candidates, candidates, model.m, lambda cols: _full_row_rank(jacobian[:, cols]))
    if columns is None or not any(i in given_v for i in columns):
        return None
    others = [i for i in range(model.n) if i not in columns]
    solved = qd.copy()
    with np.errstate(all="ignore"):
        solved[columns] = np.linalg.solve(jacobian[:, columns], -(rate + jacobian[:, others] @ qd[others]))
    if not np.isfinite(solved[columns]).all():
        return None
    # the solved velocities not given are listed too, so that pasted the state is the one shown (left out, they
    # would be solved again, as the smallest that fit: a consistent state too, but not this one)
    values = ", ".join(f"dot({names[i]}) = {solved[i]:.16g}" for i in sorted(columns))
    return f"use {values}, consistent with the other initial values"


def _unconstrained(model: NumericModel, p: np.ndarray, t: float, q: np.ndarray, qd: np.ndarray) -> InitialState:
    """The initial state of a system without constraints: the values as given, with the inertia warning."""
    note = _inertia_warning(model, p, t, q, qd, np.zeros((0, model.n)))
    return InitialState(q, qd, (note,) if note else ())


def _inertia_warning(model: NumericModel, p: np.ndarray, t: float, q: np.ndarray, qd: np.ndarray, jacobian: np.ndarray) -> str | None:
    """A warning where the kinetic energy is negative for some velocities the constraints allow (a sign typo
    makes oscillations grow exponentially), naming the coordinate where one alone carries it."""
    n = model.n
    try:
        with np.errstate(all="ignore"):
            values = model.dynamics_values(t, q.tolist(), qd.tolist(), 0.0, plain(p))
    except (ArithmeticError, ValueError):
        return None  # the integrator reports a state it cannot evaluate, with its own message
    rows, columns = np.divmod(model.nonzero, n + model.m)
    inside = rows < n
    mass = np.zeros((n, n))
    mass[rows[inside], columns[inside]] = values[: len(model.nonzero)][inside]
    if not np.isfinite(mass).all():
        return None
    mass = (mass + mass.T) / 2
    try:
        np.linalg.cholesky(mass)
        return None  # positive definite: the common case, settled by one factorization
    except np.linalg.LinAlgError:
        pass
    # only velocities the constraints allow matter: a coordinate without inertia that they fix is fine
    basis = np.eye(n)
    if model.m:
        _, singular, right = np.linalg.svd(jacobian)
        rank = int((singular > 1e-12 * max(1.0, float(singular.max(initial=0.0)))).sum())
        basis = right[rank:].T
    if not basis.shape[1]:
        return None
    eigenvalues, vectors = np.linalg.eigh(basis.T @ mass @ basis)
    if eigenvalues[0] >= -1e-12 * max(1.0, float(np.abs(eigenvalues).max())):
        return None
    direction = basis @ vectors[:, 0]
    direction = direction / direction[int(np.argmax(np.abs(direction)))]
    names = model.info.coordinate_names
    moving = [i for i in range(n) if abs(direction[i]) > 1e-9]
    where = (
        f"for motion along {names[moving[0]]} alone" if len(moving) == 1
        else "for some velocities (" + ", ".join(f"dot({names[i]}) = {direction[i]:.3g}" for i in moving) + ")"
    )
    checked = "the kinetic terms of 'lagrangian'" if "lagrangian" in model.info.positions else "'kinetic'"
    return (
        f"the kinetic energy is negative {where} at the initial state (the mass matrix is not positive definite),"
        f" so a motion that should oscillate may grow exponentially: check the sign of {checked}"
    )


# ----------------------------------------------------------------------------- many initial states at once
# consistent_initial_state of a batch of runs, its Newton iterations, roundings, energies and velocity inputs
# done together: the generated functions on arrays of states (each `**` as C pow per element, _batch_function)
# and the least-squares steps as one stacked LAPACK call. Every operation is the one the single-run code does,
# elementwise, so the states are the same to the bit; a run for which this path cannot vouch (a non-finite
# value, where the single-run code could raise; a tangency, which _snapped resolves; a failing least-squares
# solve) is computed by consistent_initial_state itself.


def consistent_initial_states(
    model: NumericModel, ps: Sequence[np.ndarray], values: Sequence[Mapping[str, float]],
    overrides: Sequence[Sequence[str]], t: float = 0.0, hints: bool = True,
) -> list[InitialState | HoloconError]:
    """consistent_initial_state of each run (parameters ps[r], values[r], overrides[r]): its state or the HoloconError it
    raises (`hints` as there: a sweep reports an error's message alone)."""
    results: list[InitialState | HoloconError | None] = [None] * len(values)
    if not model.m:
        for r, (p, given) in enumerate(zip(ps, values)):
            try:
                results[r] = _unconstrained(model, p, t, *_layout(model, given)[:2])
            except HoloconError as error:
                results[r] = error
        return results  # type: ignore[return-value]
    evaluate = _Evaluator(model, t)
    groups: dict[frozenset[str], list[int]] = {}
    for r, given in enumerate(values):
        groups.setdefault(frozenset(given), []).append(r)
    for members in groups.values():
        layouts = _group_layouts(model, [values[r] for r in members])
        found = _batch_roots(evaluate, members, layouts, ps)
        tidied = _batch_tidied(evaluate, found, {r: layout[0] for r, layout in zip(members, layouts)}, ps) if found else {}
        placed = _batch_positions(evaluate, found, tidied, dict(zip(members, layouts)), ps) if tidied else {}
        for r, (q, _, given, _, _) in zip(members, layouts):
            if r in placed:
                continue
            try:
                if r in found:
                    subset, roots = found[r]
                    placed[r] = _positions(model, ps[r], overrides[r], t, q, given, subset, roots, tidied.get(r), hints)
                else:
                    results[r] = consistent_initial_state(model, ps[r], values[r], overrides[r], t, hints)
            except HoloconError as error:
                results[r] = error
        measured = _batch_velocity_inputs(evaluate, placed, found, layouts[0][4], values, ps) if placed else {}
        batched = _batch_velocities(evaluate, placed, found, measured, layouts[0][4], values, ps, dict(zip(members, layouts))) if placed else {}
        for r, (_, qd, _, _, preferred) in zip(members, layouts):
            if r in batched:
                results[r] = batched[r]
            elif r in placed:
                try:
                    q, warnings = placed[r]
                    results[r] = _velocities(model, ps[r], values[r], overrides[r], t, q, qd, found[r][0], preferred, warnings, measured.get(r))
                except HoloconError as error:
                    results[r] = error
    return results  # type: ignore[return-value]


def _batch_velocity_inputs(
    evaluate: _Evaluator, placed: Mapping[int, tuple[np.ndarray, list[str]]],
    found: Mapping[int, tuple[list[int] | None, list[np.ndarray]]], preferred: Sequence[int],
    values: Sequence[Mapping[str, float]], ps: Sequence[np.ndarray],
) -> dict[int, tuple[np.ndarray, np.ndarray, bool]]:
    """_velocities' J and df/dt at each run's positions and whether its first velocity subset has full rank, all
    runs' together (the runs of one group give the same values: the same unknown velocities)."""
    model = evaluate.model
    runs = list(placed)
    q = np.array([placed[r][0] for r in runs], dtype=float)
    p = np.array([ps[r] for r in runs], dtype=float).reshape(len(runs), len(ps[runs[0]]))
    jacobians, rates = evaluate.jacobian(q, p), evaluate.rates(q, p)
    finite = np.isfinite(jacobians).all(axis=(1, 2)) & np.isfinite(rates).all(axis=1)
    by_columns: dict[tuple[int, ...], list[int]] = {}
    unknown_v = _velocity_unknowns(model, values[runs[0]])[1]  # the runs of a group have the same names given
    firsts: dict[tuple[int, ...], tuple[int, ...]] = {}
    measured: dict[int, tuple[np.ndarray, np.ndarray, bool]] = {}
    for slot, r in enumerate(runs):
        subset = tuple(found[r][0] or ())
        if subset not in firsts:
            firsts[subset] = tuple(_ordered(unknown_v, [*subset, *preferred])[: model.m])
        if finite[slot] and len(unknown_v) >= model.m:
            by_columns.setdefault(firsts[subset], []).append(slot)
        elif finite[slot]:  # no m velocities to solve: _velocities goes to _completed_velocities
            measured[r] = (jacobians[slot].copy(), rates[slot].copy(), False)
    for columns, slots in by_columns.items():
        full = _stacked_full_row_rank(jacobians[slots][:, :, list(columns)])
        for slot, ok in zip(slots, full.tolist()):
            measured[runs[slot]] = (jacobians[slot].copy(), rates[slot].copy(), bool(ok))  # fresh arrays, as the single-run code's
    return measured


def _batch_positions(
    evaluate: _Evaluator, found: Mapping[int, tuple[list[int] | None, list[np.ndarray]]],
    tidied: Mapping[int, tuple[list[np.ndarray], list[float]]], layouts: Mapping[int, tuple], ps: Sequence[np.ndarray],
) -> dict[int, tuple[np.ndarray, list[str]]]:
    """_positions of the runs with roots (the one of lowest potential energy, and the warning where there are
    several), runs with as many roots and the same subset together; a run with a non-finite energy or distance
    is left to _positions."""
    model, t = evaluate.model, evaluate.t
    names = model.info.coordinate_names
    groups: dict[tuple[int, tuple[int, ...]], list[int]] = {}
    for r, (roots, energies) in tidied.items():
        if all(math.isfinite(energy) for energy in energies):
            groups.setdefault((len(roots), tuple(found[r][0] or ())), []).append(r)
    placed: dict[int, tuple[np.ndarray, list[str]]] = {}
    for (count, subset), runs in groups.items():
        columns = list(subset)
        roots = np.array([tidied[r][0] for r in runs], dtype=float).reshape(len(runs), count, model.n)
        energies = np.array([tidied[r][1] for r in runs], dtype=float).reshape(len(runs), count)
        guesses = np.array([layouts[r][0] for r in runs], dtype=float).reshape(len(runs), model.n)
        lowest = energies.min(axis=1)
        candidates = energies <= (lowest + 1e-9 * _over_one(np.abs(lowest)))[:, None]
        distance = np.abs(roots[:, :, columns] - guesses[:, None, columns]).sum(axis=2)  # each root's sum, as alone
        usable = np.isfinite(distance).all(axis=1)
        chosen = np.where(candidates, distance, math.inf).argmin(axis=1)  # the first nearest candidate, as min() takes
        ties = candidates.sum(axis=1) > 1
        picked = roots[np.arange(len(runs)), chosen]
        zeroed = _batch_zeroed(evaluate, picked, np.array([ps[r] for r in runs], dtype=float).reshape(len(runs), -1),
                               [[i for i in range(model.n) if i not in layouts[r][2] and i not in subset] for r in runs]) if count > 1 else {}
        # each root's "name = value, ..." (root j of run k at k * count + j)
        texts = [f"{value:.6g}" for value in roots[:, :, columns].ravel().tolist()] if count > 1 else []
        labels, width = [f"{names[i]} = " for i in columns], len(columns)
        states = [", ".join(label + text for label, text in zip(labels, texts[w : w + width])) for w in range(0, len(texts), width)]
        for k, r in enumerate(runs):
            if not usable[k]:
                continue
            warnings: list[str] = []
            if count > 1:
                c_k = int(chosen[k])
                held_names = zeroed.get(k)
                if held_names is None:
                    held_names = [names[i] for i in range(model.n) if i not in layouts[r][2] and i not in subset
                                  and _in_constraints(model, t, picked[k], i, ps[r])]
                warnings.append(_several_positions(held_names, states[k * count + c_k],
                                                   [states[k * count + j] for j in range(count) if j != c_k],
                                                   bool(ties[k]), [names[i] for i in columns]))
            placed[r] = (picked[k].copy(), warnings)
    return placed


def _batch_zeroed(evaluate: _Evaluator, q: np.ndarray, p: np.ndarray, free: Sequence[Sequence[int]]) -> dict[int, list[str]]:
    """For each state (row k) the names of the coordinates free[k] that _in_constraints finds in the constraints,
    where the batch can vouch for it (finite constraint values); the others are left out, for _in_constraints."""
    names = evaluate.model.info.coordinate_names
    pairs = [(k, i) for k, listed in enumerate(free) for i in listed]
    result: dict[int, list[str]] = {k: [] for k in range(len(q))}
    if not pairs:
        return result
    rows = np.array([k for k, _ in pairs], dtype=np.intp)
    moved = q[rows]
    moved[np.arange(len(pairs)), [i for _, i in pairs]] += 0.5 * _over_one(np.abs(q[rows]).max(axis=1, initial=0.0))
    before, after = evaluate.constraints(q, p)[rows], evaluate.constraints(moved, p[rows])
    certain = np.isfinite(before).all(axis=1) & np.isfinite(after).all(axis=1)
    changed = ~(before == after).all(axis=1)
    for (k, i), sure, change in zip(pairs, certain.tolist(), changed.tolist()):
        if not sure:
            result.pop(k, None)
        elif k in result and change:
            result[k].append(names[i])
    return result


def _batch_velocities(
    evaluate: _Evaluator, placed: Mapping[int, tuple[np.ndarray, list[str]]], found: Mapping[int, tuple[list[int] | None, list[np.ndarray]]],
    measured: Mapping[int, tuple[np.ndarray, np.ndarray, bool]], preferred: Sequence[int], values: Sequence[Mapping[str, float]],
    ps: Sequence[np.ndarray], layouts: Mapping[int, tuple],
) -> dict[int, InitialState]:
    """_velocities of the runs whose first velocity subset has full rank (the dependent velocities solved, not
    projected) or whose given velocities _completed_velocities keeps, all runs' together: the stacked solves,
    roundings and inertia checks of the single-run code."""
    model = evaluate.model
    by_columns: dict[tuple[int, ...], list[int]] = {}
    firsts: dict[tuple[int, ...], tuple[int, ...]] = {}
    for r, (_, _, first_full) in measured.items():
        if first_full:
            subset = tuple(found[r][0] or ())
            if subset not in firsts:  # the runs of a group have the same names given: the same unknown velocities
                firsts[subset] = tuple(_ordered(_velocity_unknowns(model, values[r])[1], [*subset, *preferred])[: model.m])
            by_columns.setdefault(firsts[subset], []).append(r)
    states: dict[int, InitialState] = {}
    for columns, runs in by_columns.items():
        chosen = list(columns)
        # one matmul and one solve gufunc call for the stack: the same BLAS and LAPACK call for each block
        jacobian, rate, qd, right = _stacked_velocity_system(model.n, chosen, runs, measured, layouts)
        try:
            from numpy.linalg import _umath_linalg

            with np.errstate(call=_raise_linalg, invalid="call", over="ignore", divide="ignore", under="ignore"):
                qd[:, chosen] = _umath_linalg.solve1(np.ascontiguousarray(jacobian[:, :, chosen]), right, signature="dd->d")
        except (ImportError, AttributeError, TypeError, np.linalg.LinAlgError):
            continue  # the single-run code solves (or raises) for each of these runs
        scales = _over_one(np.abs(qd).max(axis=1, initial=0.0)).tolist()

        tidied = _batch_tidy(_velocity_residuals(jacobian, rate), qd, [chosen] * len(runs), np.array(scales))
        states.update(_batch_states(evaluate, runs, tidied, jacobian, placed, measured, ps))
    rest = [r for r, (_, _, first_full) in measured.items() if not first_full]
    kept = _batch_kept(evaluate, rest, found, measured, preferred, values, layouts) if rest else []
    for runs, qd in kept:
        states.update(_batch_states(evaluate, runs, qd, np.array([measured[r][0] for r in runs]), placed, measured, ps))
    return states


def _stacked_velocity_system(
    n: int, columns: Sequence[int], runs: Sequence[int], measured: Mapping[int, tuple[np.ndarray, np.ndarray, bool]],
    layouts: Mapping[int, tuple],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The runs' J, df/dt and velocities stacked, and the right side -(df/dt + J qd) over the other columns that the
    velocities at `columns` must meet."""
    others = [i for i in range(n) if i not in columns]
    jacobian = np.array([measured[r][0] for r in runs])
    rate = np.array([measured[r][1] for r in runs])
    qd = np.array([layouts[r][1] for r in runs], dtype=float)
    return jacobian, rate, qd, -(rate + (jacobian[:, :, others] @ qd[:, others, None])[:, :, 0])


def _velocity_residuals(jacobian: np.ndarray, rate: np.ndarray) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """_batch_tidy's measure for velocities: max |J qd + df/dt| of each trial, with its run's row of the stacks."""
    return lambda trials, rows: np.abs((jacobian[rows] @ trials[:, :, None])[:, :, 0] + rate[rows]).max(axis=1, initial=0.0)


def _batch_states(
    evaluate: _Evaluator, runs: Sequence[int], qd: np.ndarray, jacobian: np.ndarray, placed: Mapping[int, tuple[np.ndarray, list[str]]],
    measured: Mapping[int, tuple[np.ndarray, np.ndarray, bool]], ps: Sequence[np.ndarray],
) -> dict[int, InitialState]:
    """The InitialState of each run (row k of qd and jacobian) at its placed positions, with the inertia warning."""
    model = evaluate.model
    q = np.array([placed[r][0] for r in runs])
    p = np.array([ps[r] for r in runs], dtype=float).reshape(len(runs), -1)
    notes = _batch_inertia(evaluate, q, np.array(qd), p, jacobian)
    states: dict[int, InitialState] = {}
    for k, r in enumerate(runs):
        note = notes[k] if notes is not None else _inertia_warning(model, ps[r], evaluate.t, placed[r][0], qd[k], measured[r][0])
        warnings = placed[r][1]
        states[r] = InitialState(placed[r][0], qd[k].copy(), tuple([*warnings, note] if note else warnings))
    return states


def _batch_kept(
    evaluate: _Evaluator, runs: Sequence[int], found: Mapping[int, tuple[list[int] | None, list[np.ndarray]]],
    measured: Mapping[int, tuple[np.ndarray, np.ndarray, bool]], preferred: Sequence[int], values: Sequence[Mapping[str, float]],
    layouts: Mapping[int, tuple],
) -> list[tuple[list[int], np.ndarray]]:
    """_completed_velocities of the runs (of one group: the same names given) for which no velocity subset has
    full rank, all runs' together: the runs it keeps and their velocities, by the columns solved. A run with a
    full-rank subset after the first, or one it does not keep, is left to the single-run code."""
    model = evaluate.model
    m = model.m
    given_v, unknown_v = _velocity_unknowns(model, values[runs[0]])
    by_subset: dict[tuple[int, ...], list[int]] = {}
    for r in runs:
        by_subset.setdefault(tuple(found[r][0] or ()), []).append(r)
    open_: list[int] = []
    for subset, members in by_subset.items():
        jacobians = np.array([measured[r][0] for r in members])
        left = np.ones(len(members), dtype=bool)
        # _first_full_rank's subsets after the first (which measured found short of full rank)
        for number, columns in enumerate(itertools.combinations(_ordered(unknown_v, [*subset, *preferred]), m)):
            if number >= MAX_SUBSETS or not left.any():
                break
            if number:
                picked = np.flatnonzero(left)
                left[picked[_stacked_full_row_rank(jacobians[picked][:, :, list(columns)])]] = False
        open_ += [r for r, ok in zip(members, left.tolist()) if ok]
    by_columns: dict[tuple[int, ...], list[int]] = {}
    for r in open_:
        involved = tuple(i for i in unknown_v if measured[r][0][:, i].any())
        if involved:
            by_columns.setdefault(involved, []).append(r)
    result: list[tuple[list[int], np.ndarray]] = []
    for involved, members in by_columns.items():
        columns = list(involved)
        jacobian, rate, start, right = _stacked_velocity_system(model.n, columns, members, measured, layouts)
        qd = start.copy()
        solution, failed = _stacked_lstsq(np.ascontiguousarray(jacobian[:, :, columns]), right)
        qd[:, columns] = solution
        good = np.flatnonzero(~failed & np.isfinite(qd).all(axis=1))
        if not good.size:
            continue
        members, jacobian, rate, start, qd = [members[int(k)] for k in good], jacobian[good], rate[good], start[good], qd[good]

        tidied = _batch_tidy(_velocity_residuals(jacobian, rate), qd, [columns] * len(members), _over_one(np.abs(qd).max(axis=1, initial=0.0)))
        correction, failed = _stacked_lstsq(jacobian, (jacobian @ tidied[:, :, None])[:, :, 0] + rate)
        moved = np.abs(correction[:, list(given_v)]).max(axis=1, initial=0.0)
        keep = ~failed & (moved <= VELOCITY_ROUNDING * _over_one(np.abs(start).max(axis=1, initial=0.0)))
        if keep.any():
            result.append(([r for r, ok in zip(members, keep.tolist()) if ok], tidied[keep]))
    return result


def _batch_inertia(evaluate: _Evaluator, q: np.ndarray, qd: np.ndarray, p: np.ndarray, jacobian: np.ndarray) -> list[str | None] | None:
    """_inertia_warning of each state (rows), or None where the single-run code must decide: a mass matrix that
    is not positive definite (the warning's search), or numbers this path cannot vouch for."""
    model = evaluate.model
    values = evaluate.dynamics(q, qd, p)
    if values is None or not np.isfinite(values).all():
        return None
    n = model.n
    rows, columns = np.divmod(model.nonzero, n + model.m)
    inside = rows < n
    mass = np.zeros((len(q), n, n))
    mass[:, rows[inside], columns[inside]] = values[:, : len(model.nonzero)][:, inside]
    mass = (mass + mass.transpose(0, 2, 1)) / 2
    try:
        np.linalg.cholesky(mass)  # each block factorized as alone: it fails where one is not positive definite
    except np.linalg.LinAlgError:
        return None
    return [None] * len(q)


def _batch_roots(
    evaluate: _Evaluator, members: Sequence[int], layouts: Sequence[tuple], ps: Sequence[np.ndarray],
) -> dict[int, tuple[list[int] | None, list[np.ndarray]]]:
    """The position subset and merged roots of each run this path can vouch for, as consistent_initial_state finds them."""
    model, t = evaluate.model, evaluate.t
    unknown, preferred = layouts[0][3], layouts[0][4]
    q = np.array([layout[0] for layout in layouts], dtype=float).reshape(len(members), model.n)
    p = np.array([ps[r] for r in members], dtype=float).reshape(len(members), -1)
    subsets, doubtful = _batch_subsets(model, evaluate, unknown, preferred, q, p)
    found: dict[int, tuple[list[int] | None, list[np.ndarray]]] = {}
    by_subset: dict[tuple[int, ...], list[int]] = {}
    for slot, subset in enumerate(subsets):
        if doubtful[slot]:
            continue
        if subset is None:
            found[members[slot]] = (None, [])
        else:
            by_subset.setdefault(tuple(subset), []).append(slot)
    # a stack of Newton problems holds their Jacobians (problems x m x n): runs are taken a slice at a time
    per_run = len(_starts(q[0], range(model.m))) * model.m * model.n if len(q) else 1
    step = max(1, BATCH_NEWTON_CELLS // per_run)
    pieces = [(subset, slots[i : i + step]) for subset, slots in by_subset.items() for i in range(0, len(slots), step)]
    for subset, slots in pieces:
        columns = list(subset)
        owner, trials = _batch_starts(q, slots, columns)
        roots, ok, unsure = _batch_newton(evaluate, trials, p[owner], columns)
        unsure |= _tangent(evaluate, roots, p[owner], columns, ok & ~unsure)
        bad = np.zeros(len(q), dtype=bool)
        bad[owner[unsure]] = True
        kept = np.flatnonzero(ok & ~bad[owner])  # each slot's converged roots together, in the order of its starts
        wrapped = _batch_wrapped(model, t, roots[kept], q[owner[kept]], columns, p[owner[kept]])
        first = _first_distinct(wrapped, owner[kept])
        merged = _batch_merged(evaluate, wrapped[first], owner[kept][first], p, q)
        for slot in slots:
            if not bad[slot]:
                found[members[slot]] = (columns, merged.get(slot, []))
    return found


def _batch_starts(q: np.ndarray, slots: Sequence[int], columns: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The Newton starts of _roots for each slot (its guess q[slot] with `columns` set to each of _starts), slot
    by slot, and the slot of each."""
    by_scale: dict[float, np.ndarray] = {}  # _starts depends on the guess through its scale alone
    blocks = []
    # _scale of each guess (max(1.0, v) takes 1.0 for NaN, as _over_one does)
    for slot, scale in zip(slots, _over_one(np.abs(q[list(slots)]).max(axis=1, initial=0.0)).tolist()):
        if scale not in by_scale:
            by_scale[scale] = np.array(_starts(q[slot], columns), dtype=float).reshape(-1, len(columns))
        blocks.append(by_scale[scale])
    counts = np.array([len(block) for block in blocks], dtype=np.intp)
    owner = np.repeat(np.asarray(slots, dtype=np.intp), counts)
    trials = q[owner]
    trials[:, columns] = np.concatenate(blocks)
    return owner, trials


def _batch_wrapped(
    model: NumericModel, t: float, roots: np.ndarray, centres: np.ndarray, columns: list[int], parameters: np.ndarray,
) -> np.ndarray:
    """_wrapped of each root (row) about its centre, with its parameters (rows): only a root a half turn or more
    from its centre in some column goes through _wrapped, which leaves the others as they are."""
    roots = roots.copy()
    if roots.size:
        # round() and np.round both round half to even: the same turns, so the same roots are left alone
        turns = np.round((roots[:, columns] - centres[:, columns]) / (2 * math.pi))
        for k in np.flatnonzero((turns != 0).any(axis=1)).tolist():
            roots[k] = _wrapped(model, t, roots[k], centres[k], columns, parameters[k])
    return roots


def _first_distinct(roots: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """The indices of the first of equal roots of each slot, in order (-0.0 equals 0.0, as _roots' array_equal takes it)."""
    if not len(roots):
        return np.zeros(0, dtype=np.intp)
    key = roots + 0.0  # -0.0 + 0.0 is 0.0: equal roots get equal keys
    order = np.lexsort([*key.T[::-1], slots])  # stable: among equal roots the first found comes first
    key, owner = key[order], slots[order]
    new = np.ones(len(order), dtype=bool)
    new[1:] = (owner[1:] != owner[:-1]) | (key[1:] != key[:-1]).any(axis=1)
    return np.sort(order[new])


def _batch_tidied(
    evaluate: _Evaluator, found: Mapping[int, tuple[list[int] | None, list[np.ndarray]]], guesses: Mapping[int, np.ndarray],
    ps: Sequence[np.ndarray],
) -> dict[int, tuple[list[np.ndarray], list[float]]]:
    """_finish's tidied roots and their potential energies for each run with roots, every run's together."""
    model, t = evaluate.model, evaluate.t
    owners = [r for r, (subset, roots) in found.items() if subset and roots]
    if not owners:
        return {}
    counts = [len(found[r][1]) for r in owners]
    roots = np.array([root for r in owners for root in found[r][1]], dtype=float).reshape(sum(counts), model.n)
    p = np.repeat(np.array([ps[r] for r in owners], dtype=float).reshape(len(owners), -1), counts, axis=0)
    indices = [found[r][0] for r in owners for _ in found[r][1]]
    scales = np.repeat(_over_one(np.abs(np.array([guesses[r] for r in owners])).max(axis=1, initial=0.0)), counts)  # _scale of each
    tidy = _batch_tidy(lambda states, rows: _residual_array(evaluate, states, p[rows]), roots, indices, scales)  # type: ignore[arg-type]
    energies = evaluate.potentials(tidy, p)
    result: dict[int, tuple[list[np.ndarray], list[float]]] = {}
    position = 0
    for r, count in zip(owners, counts):
        mine, values = [root.copy() for root in tidy[position : position + count]], energies[position : position + count].tolist()
        if not all(math.isfinite(value) for value in values):  # where Python floats and numpy may part (overflow)
            values = [float(model.potential(t, root, ps[r])) for root in mine]
        result[r] = (mine, values)
        position += count
    return result


def _batch_tidy(
    residuals: Callable[[np.ndarray, np.ndarray], np.ndarray], values: np.ndarray, indices: Sequence[Sequence[int]], scales: np.ndarray,
) -> np.ndarray:
    """_tidy of each row of values (its indices and scale), residuals(states, their rows) its measure: one index
    of every row at a time, the residuals of all their trial roundings evaluated together."""
    values = values.copy()
    if not len(values):
        return values
    allowed = np.asarray(residuals(values, np.arange(len(values))), dtype=float)
    for position in range(max(len(listed) for listed in indices)):
        here = np.array([k for k, listed in enumerate(indices) if position < len(listed)], dtype=np.intp)
        column = np.array([indices[k][position] for k in here.tolist()], dtype=np.intp)
        local, candidates = _tidy_candidate_pairs(values[here, column].tolist(), scales[here].tolist())
        if not len(local):
            continue
        owner = here[local]
        trials = values[owner]
        trials[np.arange(len(owner)), column[local]] = candidates
        fits = np.asarray(residuals(trials, owner), dtype=float)
        better = np.flatnonzero(fits < allowed[owner])  # strictly: a rounding the constraints cannot tell apart is not kept
        first = better[np.unique(owner[better], return_index=True)[1]]  # the first that fits better, as _tidy breaks there
        values[owner[first]] = trials[first]
        allowed[owner[first]] = fits[first]
    return values


def _residual_array(evaluate: _Evaluator, states: np.ndarray, p: np.ndarray) -> np.ndarray:
    """_residual of each state (rows; p: its parameters' row), in one evaluation."""
    if not len(states):
        return np.zeros(0)
    f = evaluate.constraints(states, p)
    finite = np.isfinite(f).all(axis=1)
    return np.where(finite, np.abs(np.where(finite[:, None], f, 0.0)).max(axis=1, initial=0.0), math.inf)


# _batch_merged's distance tests hold at most about this many root pairs at once
MERGE_PAIRS = 4_000_000


def _batch_merged(evaluate: _Evaluator, roots: np.ndarray, slots: np.ndarray, p: np.ndarray, q: np.ndarray) -> dict[int, list[np.ndarray]]:
    """_merged of each slot's distinct roots (rows of `roots`, each slot's together; runs by their row in p and
    q), the clusters, means and residuals of all slots found together."""
    if not len(roots):
        return {}
    residual = _residual_array(evaluate, roots, p[slots])
    starts = np.flatnonzero(np.r_[True, slots[1:] != slots[:-1]])
    counts = np.diff(np.r_[starts, len(slots)])
    labels = np.zeros(len(roots), dtype=np.intp)  # each root's cluster: the index (in its slot) of its first member
    widest = int(counts.max())
    step = max(1, MERGE_PAIRS // (widest * widest))
    for first in range(0, len(starts), step):
        labels_of = _stacked_clusters(roots, starts[first : first + step], counts[first : first + step], q[slots[starts[first : first + step]]])
        for start, count, row in zip(starts[first : first + step].tolist(), counts[first : first + step].tolist(), labels_of):
            labels[start : start + count] = row[:count]
    # the clusters, each slot's in the order of their first members, members in order
    within = np.arange(len(roots)) - np.repeat(starts, counts)
    cluster_of = slots.astype(np.int64) * (widest + 1) + labels
    order = np.lexsort((within, cluster_of))
    bounds = np.flatnonzero(np.r_[True, cluster_of[order][1:] != cluster_of[order][:-1]])
    sizes = np.diff(np.r_[bounds, len(order)])
    chosen: list[np.ndarray] = [roots[order[b]] for b in bounds.tolist()]
    for size in np.unique(sizes[sizes > 1]).tolist():
        which = np.flatnonzero(sizes == size)
        members = order[bounds[which][:, None] + np.arange(size)[None, :]]  # (clusters, size)
        stacked = roots[members]
        if roots.shape[1] > 1:  # np.mean of each cluster's (size, n) array: the same sums in the same order
            means = stacked.mean(axis=1)
        else:  # a single column: np.mean sums it pairwise, as a batch along another axis would not
            means = np.array([np.mean(list(block), axis=0) for block in stacked])
        values = residual[members]
        best = values.argmin(axis=1)  # the first smallest, as min() takes it
        mean_values = _residual_array(evaluate, means, p[slots[members[:, 0]]])
        smallest = values[np.arange(len(which)), best].tolist()
        for i, (c, b) in enumerate(zip(which.tolist(), best.tolist())):
            chosen[c] = means[i] if mean_values[i] < smallest[i] else stacked[i, b]
    merged: dict[int, list[np.ndarray]] = {}
    for b, root in zip(bounds.tolist(), chosen):
        merged.setdefault(int(slots[order[b]]), []).append(root)
    return merged


def _stacked_clusters(roots: np.ndarray, starts: np.ndarray, counts: np.ndarray, guesses: np.ndarray) -> np.ndarray:
    """_clusters' labels (the first index each root reaches through near roots) of several slots' roots, padded."""
    width = int(counts.max())
    index = starts[:, None] + np.arange(width)[None, :]
    valid = np.arange(width)[None, :] < counts[:, None]
    padded = roots[np.where(valid, index, 0)]  # (slots, width, n)
    tolerance = MERGE_DISTANCE * _over_one(np.abs(guesses).max(axis=1, initial=0.0))
    near = valid[:, :, None] & valid[:, None, :]
    for j in range(roots.shape[1]):  # every column within the distance: the max over columns within it
        near &= np.abs(padded[:, :, None, j] - padded[:, None, :, j]) <= tolerance[:, None, None]
    label = np.broadcast_to(np.arange(width), (len(starts), width)).copy()
    while True:
        reached = np.where(near, label[:, None, :], width).min(axis=2)
        joined = np.minimum(label, reached)
        joined = np.take_along_axis(joined, joined, axis=1)
        if np.array_equal(joined, label):
            return label
        label = joined


class _Evaluator:
    """The constraints and the Jacobian of many states (rows) at once, with the single-state code's numbers."""

    def __init__(self, model: NumericModel, t: float) -> None:
        self.model, self.t = model, t
        code = model.code
        self.functions = {
            name: _batch_function(getattr(model, name), code.sources[name]) if code is not None and name in code.sources else None
            for name in ("constraints", "jacobian", "potential", "constraint_rate")
        }
        self._dynamics: list[Callable | None] = []  # the dynamics' array form, made on first use (its source is the longest)
        self.arrays = self.functions["constraints"] is not None and self.functions["jacobian"] is not None
        structure = model._solver.structure  # where the generated J entries sit in the m x n matrix
        self.rows, self.cols = structure.j_rows, structure.j_cols

    def _values(self, name: str, q: np.ndarray, p: np.ndarray, size: int) -> np.ndarray:
        """(states, size) outputs; NaN rows where a state's evaluation raised (the single-state code would raise too)."""
        count, function = len(q), self.functions[name]
        if function is not None:
            with np.errstate(all="ignore"):
                out = function(self.t, list(np.ascontiguousarray(q.T)), list(np.ascontiguousarray(p.T)))
                return np.array([np.broadcast_to(np.asarray(v, dtype=float), (count,)) for v in out]).reshape(size, count).T.copy()
        single = getattr(self.model, name)
        result = np.full((count, size), np.nan)
        for k in range(count):
            try:
                result[k] = np.asarray(single(self.t, q[k].tolist(), p[k].tolist()), dtype=float).reshape(size)
            except (ArithmeticError, ValueError, TypeError):
                pass
        return result

    def constraints(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """f, (states, m)."""
        return self._values("constraints", q, p, self.model.m)

    def rates(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """df/dt, (states, m)."""
        return self._values("constraint_rate", q, p, self.model.m)

    def potentials(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """float(model.potential(t, q, p)) of each state (consistent_initial_state passes arrays, not lists)."""
        function = self.functions["potential"]
        if function is None or not len(q):
            return np.array([float(self.model.potential(self.t, state, row)) for state, row in zip(q, p)])
        with np.errstate(all="ignore"):
            value = function(self.t, list(np.ascontiguousarray(q.T)), list(np.ascontiguousarray(p.T)))
        return np.broadcast_to(np.asarray(value, dtype=float), (len(q),)).copy()

    def dynamics(self, q: np.ndarray, qd: np.ndarray, p: np.ndarray) -> np.ndarray | None:
        """model.dynamics_values(t, q, qd, 0.0, p) of each state, (states, outputs); None where this path cannot
        vouch for every run's numbers (no array form, or a division by zero or invalid operation on the way, where
        Python floats raise)."""
        if not self._dynamics:
            code = self.model.code
            self._dynamics.append(_batch_function(self.model.dynamics, code.sources["dynamics"]) if code is not None else None)
        function = self._dynamics[0]
        if function is None or not len(q):
            return None
        try:
            with np.errstate(divide="raise", invalid="raise", over="ignore", under="ignore"):
                out = function(self.t, list(np.ascontiguousarray(q.T)), list(np.ascontiguousarray(qd.T)), 0.0, list(np.ascontiguousarray(p.T)))
        except (ArithmeticError, ValueError, TypeError):
            return None
        return np.array([np.broadcast_to(np.asarray(v, dtype=float), (len(q),)) for v in out]).T.copy()

    def jacobian(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """J, (states, m, n)."""
        entries = self._values("jacobian", q, p, len(self.rows))
        matrices = np.zeros((len(q), self.model.m, self.model.n))
        matrices[:, self.rows, self.cols] = entries
        return matrices


def _elementwise(source: str) -> bool:
    """Whether generated code computes the same numbers on arrays as on Python floats as it stands: no `**`
    (numpy's power takes x*x, 1/x and sqrt for the exponents 2, -1 and 0.5 where Python's calls C pow) and no
    `power` or `array` call; +, -, *, / are IEEE either way and numpy's functions run the same loop on one
    value as on many."""
    tree = ast.parse(source)
    return not any(isinstance(node, ast.Pow) for node in ast.walk(tree)) and _array_safe(tree)


def _array_safe(tree: ast.AST) -> bool:
    """No `power` or `array` call (numpy on scalars there, not Python floats) and no `**=`."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id in ("power", "array"):
            return False
        if isinstance(node, ast.AugAssign) and isinstance(node.op, ast.Pow):
            return False
    return True


def _c_pow(base: object, exponent: object) -> float:
    """base ** exponent as Python floats compute it (C pow; numpy's float64 scalars call the same pow), NaN
    where Python raises or gives a complex number: the single-state code cannot be vouched for there."""
    try:
        value = base ** exponent  # type: ignore[operator]
    except (ArithmeticError, ValueError, TypeError):
        return math.nan
    return float(value) if isinstance(value, (float, int)) else math.nan


_C_POW = np.frompyfunc(_c_pow, 2, 1)


def _array_pow(base: object, exponent: object) -> np.ndarray:
    """_c_pow elementwise on arrays (Python floats in, one C pow each): the bits of the single-state `**`."""
    return np.asarray(_C_POW(base, exponent), dtype=float)


_POW_NAME = "_holocon_c_pow"


class _PowCalls(ast.NodeTransformer):
    """Every `a ** b` written as a call of _array_pow."""

    def visit_BinOp(self, node: ast.BinOp) -> ast.AST:
        self.generic_visit(node)
        if isinstance(node.op, ast.Pow):
            return ast.copy_location(ast.Call(ast.Name(_POW_NAME, ast.Load()), [node.left, node.right], []), node)
        return node


def _batch_function(function: Callable, source: str) -> Callable | None:
    """The generated function to call on arrays of states with the single-state numbers: itself where it is
    elementwise, its `**` evaluated by _array_pow where it has powers, None where neither holds."""
    tree = ast.parse(source)
    if not _array_safe(tree) or not isinstance(getattr(function, "__globals__", None), dict):
        return None
    if not any(isinstance(node, ast.Pow) for node in ast.walk(tree)):
        return function
    tree = ast.fix_missing_locations(_PowCalls().visit(tree))
    definitions = [node for node in tree.body if isinstance(node, ast.FunctionDef)]
    if len(definitions) != 1:
        return None
    # the validated source's own names (numpy's elementary functions, no builtins), and the exact power
    namespace = {**function.__globals__, _POW_NAME: _array_pow}
    # as numeric.model builds its functions: the function is made from its compiled body, no module code runs
    module = compile(tree, "<holocon batch>", "exec")
    name = definitions[0].name
    body = next(const for const in module.co_consts if isinstance(const, types.CodeType) and const.co_name == name)
    return types.FunctionType(body, namespace, name)


def _over_one(values: np.ndarray) -> np.ndarray:
    """max(1.0, v) elementwise as Python's max takes it (1.0 unless v > 1.0, so NaN gives 1.0)."""
    return np.where(values > 1.0, values, 1.0)


def _batch_subsets(
    model: NumericModel, evaluate: _Evaluator, unknown: Sequence[int], preferred: Sequence[int], q: np.ndarray, p: np.ndarray,
) -> tuple[list[list[int] | None], np.ndarray]:
    """_solvable_subset of every run, and which runs it cannot vouch for (a non-finite Jacobian at a trial point)."""
    count, m = len(q), model.m
    rng = np.random.default_rng(20261213)  # the points of _numeric_full_rank: the same draws for every subset
    blocks, doubtful = [], np.zeros(count, dtype=bool)
    for _ in range(3):
        point = q.copy()
        point[:, list(unknown)] = rng.uniform(-1.3, 1.7, size=len(unknown))
        matrices = evaluate.jacobian(point, p)
        doubtful |= ~np.isfinite(matrices).all(axis=(1, 2))
        blocks.append(matrices)
    chosen: list[list[int] | None] = [None] * count
    if len(unknown) < m:
        return chosen, doubtful
    ordered = _ordered(unknown, preferred)
    open_ = np.flatnonzero(~doubtful)
    for number, subset in enumerate(itertools.combinations(ordered, m)):
        if number >= MAX_SUBSETS or not open_.size:
            break
        full = np.zeros(len(open_), dtype=bool)
        for matrices in blocks:
            full |= _stacked_full_row_rank(matrices[open_][:, :, list(subset)])
        for slot in open_[full]:
            chosen[int(slot)] = list(subset)
        open_ = open_[~full]
    return chosen, doubtful


def _stacked_full_row_rank(blocks: np.ndarray) -> np.ndarray:
    """_full_row_rank of each block of a stack of finite blocks."""
    rows = blocks.shape[1]
    full = blocks.any(axis=2).all(axis=1)
    if full.any():
        picked = blocks[full]
        values = np.linalg.svd(picked, compute_uv=False)
        tolerance = 1e-9 * _over_one(np.abs(picked).max(axis=(1, 2)))
        full[full] = np.count_nonzero(values > tolerance[:, None], axis=-1) == rows
    return full


def _stacked_lstsq(blocks: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.linalg.lstsq(blocks[k], right[k], rcond=None)[0] for every k, and where it failed (LinAlgError)."""
    rcond = np.finfo(float).eps * max(blocks.shape[1:])
    try:
        from numpy.linalg import _umath_linalg  # lstsq's own gufunc: the same LAPACK call per block, stacked

        with np.errstate(call=_raise_linalg, invalid="call", over="ignore", divide="ignore", under="ignore"):
            solution = _umath_linalg.lstsq(blocks, right[:, :, None], rcond, signature="ddd->ddid")[0][:, :, 0]
        return solution, np.zeros(len(blocks), dtype=bool)
    except (ImportError, AttributeError, TypeError, np.linalg.LinAlgError):
        pass
    solution, failed = np.zeros((len(blocks), blocks.shape[2])), np.zeros(len(blocks), dtype=bool)
    for k in range(len(blocks)):
        try:
            solution[k] = np.linalg.lstsq(blocks[k], right[k], rcond=None)[0]
        except np.linalg.LinAlgError:
            failed[k] = True
    return solution, failed


def _raise_linalg(error: object, flag: object) -> None:
    raise np.linalg.LinAlgError("least squares did not converge")


def _batch_newton(
    evaluate: _Evaluator, q: np.ndarray, p: np.ndarray, columns: list[int],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """_newton from every row of q: the final states, which converged, and which this path cannot vouch for."""
    q = q.copy()
    count = len(q)
    ok, unsure = np.zeros(count, dtype=bool), np.zeros(count, dtype=bool)
    final = np.full((count, evaluate.model.m), np.nan)  # f at each row's last state, for _newton's last test
    # the rows still iterating: their indices, states and parameters packed, each state written back as it leaves
    active, state, rows, stopped = np.arange(count), q.copy(), p, []
    for _ in range(NEWTON_ITERATIONS):
        if not active.size:
            break
        f = evaluate.constraints(state, rows)
        finite = np.isfinite(f).all(axis=1)
        scale = _over_one(np.abs(state).max(axis=1, initial=0.0))
        done = finite & (np.abs(f).max(axis=1) <= 1e-14 * scale)
        unsure[active[~finite]] = True
        ok[active[done]] = True
        final[active[done]] = f[done]
        going = finite & ~done
        block = evaluate.jacobian(state[going], rows[going])[:, :, columns]
        blocked = np.isfinite(block).all(axis=(1, 2))
        unsure[active[going][~blocked]] = True
        going[going] = blocked
        step, failed = _stacked_lstsq(block[blocked], -f[going]) if going.any() else (np.zeros((0, len(columns))), np.zeros(0, dtype=bool))
        unsure[active[going][failed]] = True
        going[going] = ~failed
        q[active[~going]] = state[~going]
        active, state, rows, scale, step = active[going], state[going], rows[going], scale[going], step[~failed]
        state[:, columns] += step
        small = np.abs(step).max(axis=1) <= 1e-15 * scale
        q[active[small]] = state[small]
        stopped.append(active[small])
        active, state, rows = active[~small], state[~small], rows[~small]
    q[active] = state
    last = np.concatenate([active, *stopped]).astype(np.intp)
    if last.size:
        f = evaluate.constraints(q[last], p[last])
        finite = np.isfinite(f).all(axis=1)
        unsure[last[~finite]] = True
        final[last] = f
        size = np.abs(np.where(finite[:, None], f, 0.0)).max(axis=1)
        ok[last[finite & (size <= ROOT_TOLERANCE * _over_one(np.abs(q[last]).max(axis=1)))]] = True
    accepted = np.flatnonzero(ok & ~unsure)
    if accepted.size:  # _newton's last test; a root that fails it is the single-run code's to refuse
        roots = q[accepted]
        small = _small_for_its_terms(final[accepted], evaluate.jacobian(roots, p[accepted]), roots)
        unsure[accepted[~small]] = True
    return q, ok & ~unsure, unsure


def _tangent(evaluate: _Evaluator, roots: np.ndarray, p: np.ndarray, columns: list[int], which: np.ndarray) -> np.ndarray:
    """Roots where _snapped would act (J[:, columns] nearly singular) or cannot be vouched for (non-finite J)."""
    result = np.zeros(len(roots), dtype=bool)
    picked = np.flatnonzero(which)
    if not picked.size:
        return result
    block = evaluate.jacobian(roots[picked], p[picked])[:, :, columns]
    finite = np.isfinite(block).all(axis=(1, 2))
    result[picked[~finite]] = True
    good = picked[finite]
    if good.size:
        values = np.linalg.svd(block[finite], compute_uv=False)
        result[good] = ~(values.min(axis=1) > SNAP_CONDITION * _over_one(values.max(axis=1)))
    return result
