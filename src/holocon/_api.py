"""The public functions: each takes a path, a built-in name or a System, and shares its defaults with the others.

They import the stages they need on their first call, so that `import holocon` stays free of sympy and numpy.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from holocon.budget import SIMPLIFY_SECONDS, SOLVE_SECONDS, Budgets, Profile
from holocon.defaults import DEFAULT_ATOL, DEFAULT_RTOL, DEFAULT_SAMPLES, DEFAULT_T_END
from holocon.model import Derivation, Solution, System

if TYPE_CHECKING:
    from holocon.analysis.linearize import Linearization
    from holocon.analysis.sweep import SweepResult
    from holocon.numeric.model import SystemInfo
    from holocon.render.report import Written

SystemLike = System | str | os.PathLike  # what every public function takes


def as_system(system: SystemLike) -> System:
    """A System as given, or the system a path or built-in name holds."""
    if isinstance(system, System):
        return system
    from holocon.io.load import as_system as load

    return load(system)


def derive(system: SystemLike, *, mu: float | None = None, explicit: bool | None = None, canonical: bool = False,
           use_cache: bool = True, solve_budget: float | None = SOLVE_SECONDS, simplify_budget: float | None = SIMPLIFY_SECONDS,
           profile: Profile | None = None, parameters: Mapping[str, float] | None = None) -> Derivation:
    """The equations of motion, accelerations, multipliers, momenta and mu -> 0 limit (mu symbolic by default)."""
    # parameters (name -> number) are substituted into every result, as `holocon derive --set` does
    # solve_budget: CPU seconds of the exact solve before the mass-matrix form is given instead (explicit=True: no
    # budget); simplify_budget: CPU seconds of simplifying the results, past which they are kept as solved (None:
    # unbounded for either); `profile` (a holocon.budget.Profile the caller owns) collects the seconds of each step.
    from holocon.io.cache import cached_derive
    from holocon.symbolic.substitute import with_parameters

    budgets = Budgets(solve_budget, simplify_budget)
    return cached_derive(with_parameters(as_system(system), parameters or {}), mu, use_cache=use_cache, with_canonical=canonical, explicit=explicit,
                         budgets=budgets, profile=profile)


def solve(
    system: SystemLike,
    *,
    mu: float | None = None,
    parameters: Mapping[str, float | str] | None = None,
    initial: Mapping[str, float | str] | None = None,
    t_end: float = DEFAULT_T_END,
    samples: int = DEFAULT_SAMPLES,
    method: str = "auto",
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    integrator: str = "auto",
    plot_points: int = 0,
    use_cache: bool = True,
    evaluator: str = "auto",
) -> Solution:
    """The motion for one mu: a consistent initial state, the closed form where one exists, DOP853 always."""
    # a parameter or initial value may be text with a unit ("80cm", "30deg"): it is read in the system's units
    from holocon.numeric.cached import cached_model, numeric_model
    from holocon.numeric.integrate import solve as integrate

    # `holocon solve`'s policy: an unchanged file's generated code comes from the cache without sympy (the
    # solution then carries the file's sympy-free SystemInfo); anything else is loaded and its code generated once.
    model = cached_model(system) if use_cache and not isinstance(system, System) else None
    target = model.info if model is not None else as_system(system)
    if model is None:
        model = numeric_model(target, use_cache)
    parameters, initial = _in_units(parameters, target, "parameters"), _in_units(initial, target, "initial")
    return integrate(
        target, mu=mu, parameters=parameters, initial=initial, t_end=t_end, samples=samples, method=method,
        rtol=rtol, atol=atol, integrator=integrator, plot_points=plot_points, model=model, use_cache=use_cache,
        evaluator=evaluator,
    )


def _in_units(values: Mapping[str, float | str] | None, system: System | SystemInfo, setting: str) -> dict[str, float] | None:
    """Values of a setting with the texts among them ("80cm") read as numbers in the system's units."""
    if values is None or not any(isinstance(value, str) for value in values.values()):
        return None if values is None else dict(values)
    from holocon.errors import ExpressionError, UsageError
    from holocon.io.units import value_in_unit
    from holocon.numeric.initial import check_names

    # a misspelt name is reported as such, not as a name without a unit
    check_names(system, values if setting == "parameters" else {}, values if setting == "initial" else {})
    units = system.units
    converted: dict[str, float] = {}
    for name, value in values.items():
        try:
            converted[name] = value_in_unit(value, units.get(name, ""), name) if isinstance(value, str) else value
        except ExpressionError as error:
            raise UsageError(f"`{setting}` {error.message}", error.hint) from None
    return converted


def linearize(
    system: SystemLike,
    *,
    about: Mapping[str, float] | None = None,
    mu: float | None = None,
    parameters: Mapping[str, float] | None = None,
    floquet: bool = False,
    use_cache: bool = True,
) -> Linearization:
    """The equilibrium (or, with floquet=True, the periodic orbit) near `about`, its linear equations and stability."""
    from holocon.analysis.linearize import linearize as linearize_system
    from holocon.analysis.linearize import prepare

    loaded = as_system(system)
    prepared = prepare(loaded, derive(loaded, explicit=False, use_cache=use_cache))
    return linearize_system(loaded, about=about, mu=mu, parameters=parameters, floquet=floquet, prepared=prepared)


def export(system: SystemLike, language: str, *, explicit: bool | None = None, use_cache: bool = True,
           solve_budget: float | None = SOLVE_SECONDS, simplify_budget: float | None = SIMPLIFY_SECONDS) -> str:
    """The source code of the right-hand side, multipliers and residuals in `language` (mu an argument)."""
    from holocon.render.export import export_code

    derivation = derive(system, explicit=explicit, use_cache=use_cache, solve_budget=solve_budget, simplify_budget=simplify_budget)
    return export_code(derivation, language)


def report(
    system: SystemLike,
    output: str | os.PathLike,
    *,
    mu: float | tuple[float, ...] | None = None,
    t_end: float = DEFAULT_T_END,
    samples: int = DEFAULT_SAMPLES,
    explicit: bool | None = None,
    use_cache: bool = True,
    solve_budget: float | None = SOLVE_SECONDS,
    simplify_budget: float | None = SIMPLIFY_SECONDS,
    parameters: Mapping[str, float] | None = None,
    initial: Mapping[str, float] | None = None,
) -> Written:
    """Write the report of a system (its derivation and its motion for each mu) to a .pdf or .tex file."""
    # parameters are substituted into the derivation and used for the motion; initial sets the motion's initial state
    from holocon.render.report import solutions_for, write_report
    from holocon.symbolic.substitute import with_parameters

    loaded = with_parameters(as_system(system), parameters or {})
    mus = () if mu is None else (mu,) if isinstance(mu, (int, float)) else tuple(mu)
    derivation = derive(loaded, explicit=explicit, canonical=True, use_cache=use_cache, solve_budget=solve_budget,
                        simplify_budget=simplify_budget)
    solutions = solutions_for(loaded, mus, t_end=t_end, samples=samples, use_cache=use_cache, parameters=parameters,
                              initial=initial)
    return write_report(derivation, solutions, Path(output))


def sweep(
    system: SystemLike,
    *,
    mu: object = None,
    parameters: Mapping[str, object] | None = None,
    initial: Mapping[str, object] | None = None,
    zipped: bool = False,
    random: int | None = None,
    seed: int = 0,
    t_end: float = DEFAULT_T_END,
    samples: int = DEFAULT_SAMPLES,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    trajectories: bool = False,
    batch_size: int | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    client: object | None = None,
    progress: Callable[[int, int], None] | None = None,
    use_cache: bool = True,
    engine: str = "dop853",
) -> SweepResult:
    """Solve `system` for every combination of the given values (a grid, zipped pairs or random draws): rows, samples."""
    # engine: "dop853" (numpy-batched, the default), "compiled" (numba) or "taylor" (heyoka.py; both `pip install
    # 'holocon[fast]'`), as `holocon sweep --engine`; the result says which ran and the seconds its compilation took.
    from holocon.analysis.sweep import (
        Engine,
        Settings,
        SweepResult,
        data_frame,
        execute,
        make_plan,
        trajectory_dataset,
    )
    from holocon.defaults import DEFAULT_BATCH_SIZE
    from holocon.errors import UsageError
    from holocon.settings import ENGINES

    if engine not in ENGINES:
        raise UsageError(f"`engine` must be one of {', '.join(ENGINES)}, got {engine!r}")
    loaded = as_system(system)
    plan = make_plan(
        loaded, mu=mu, parameters=parameters, initial=initial, zipped=zipped, random=random, seed=seed,
        settings=Settings(float(t_end), int(samples), float(rtol), float(atol)),
    )
    result = execute(
        loaded, plan, engine=Engine(jobs, scheduler, client, numeric=engine),
        batch_size=DEFAULT_BATCH_SIZE if batch_size is None else batch_size, use_cache=use_cache,
        keep_trajectories=trajectories, progress=progress,
    )
    trajectory = trajectory_dataset(loaded, plan, result) if trajectories else None
    return SweepResult(data_frame(result), trajectory, result.engine, result.compile_seconds)
