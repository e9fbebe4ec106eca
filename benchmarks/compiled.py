"""Which compiled engine: heyoka.py's batch mode, holocon's numba and Taylor engines and the numpy DOP853 engine, per run.

    python benchmarks/compiled.py [--runs 1024] [--chain-runs 200] [--repeats 3] [--no-heyoka]

pendulum: systems/pendulum.yaml over sqrt(runs) initial angles x sqrt(runs) values of mu (benchmarks/sweep.py's
grid), t in [0, 10], 101 samples, rtol 1e-10 / atol 1e-12 (holocon's defaults; heyoka's tol 1e-10):
  - dop853:   holocon.numeric.ensemble.integrate_batch in batches of 512 (the default sweep engine)
  - compiled: holocon.numeric.compiled.integrate_batch_compiled (numba; the same method, projection included)
  - taylor:   holocon.numeric.taylor.integrate_batch_taylor (heyoka's batch mode on the equations eliminated from
              holocon's generated source; residual check at the samples, restarts, every sample projected)
  (both: one DOP853 integration over [0, 10] per run, samples from its dense output; evaluations, steps and
  projections per run are printed too)
  - heyoka:   heyoka.taylor_adaptive_batch (SIMD batch mode, propagate_grid) on holocon's explicit Cartesian
              accelerations (the index-1 system solved symbolically), no projection
double-pendulum: systems/double-pendulum.yaml (Cartesian, 4 coordinates, 2 constraints) from its initial state over
  `runs` values of mu in [0, 0.5], the three engines as for the pendulum.
10-chain: benchmarks/chain.py's 10-link chain in mass-matrix form (20 coordinates, 10 constraints), chain-runs
  values of mu, same times and tolerances: dop853 against compiled and taylor (heyoka alone cannot take the implicit
  form; the taylor engine eliminates it symbolically, in compact mode past taylor.COMPACT_OPERATIONS).

Setup (derivation, code generation, compilation, heyoka's JIT) is timed apart from the runs: the first compilation
in a process includes the model-independent integrator's, later ones only the model's functions. Last, a one-off
`holocon solve FILE --t-end 10` process (cache warm) is timed against what the compiled engine would add to it. Repeats are
interleaved; the table gives medians of wall time and of CPU time (getrusage) per run. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
REPO = HERE.parent

from chain import chain_yaml

TIMES = np.linspace(0.0, 10.0, 101)


def cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def timed(function: Callable[[], object]) -> tuple[float, float, object]:
    """Wall and CPU seconds of one call, and its result."""
    wall, used = time.perf_counter(), cpu()
    result = function()
    return time.perf_counter() - wall, cpu() - used, result


def prepared(text: str, source: str):
    from holocon.analysis.sweep import prepare
    from holocon.io.load import load_system_text

    return prepare(load_system_text(text.encode("utf-8"), source), use_cache=False)


def pendulum_batch(prep, runs: int):
    """The pendulum grid as a BatchInput (initial states made consistent once per angle)."""
    from holocon.numeric.ensemble import BatchInput
    from holocon.numeric.initial import consistent_initial_state, initial_values, parameter_values

    system, model = prep.system, prep.model
    side = round(runs**0.5)
    xs, mus = np.sin(np.linspace(0.05, 1.5, side)), np.linspace(0.0, 1.0, side)
    values = parameter_values(system, {})
    p = np.array([values[parameter.name] for parameter in system.parameters])
    states = [consistent_initial_state(model, p, initial_values(system, values, {"x": float(x)}), ["x"]) for x in xs]
    q0 = np.array([state.q for state in states for _ in mus]).T.copy()
    qd0 = np.array([state.qd for state in states for _ in mus]).T.copy()
    mu = np.tile(mus, side)
    return BatchInput(mu, np.repeat(p[:, None], side * side, axis=1), q0, qd0)


def chain_batch(prep, runs: int):
    from holocon.numeric.ensemble import BatchInput
    from holocon.numeric.initial import consistent_initial_state, initial_values, parameter_values

    system, model = prep.system, prep.model
    values = parameter_values(system, {})
    p = np.array([values[parameter.name] for parameter in system.parameters])
    state = consistent_initial_state(model, p, initial_values(system, values, {}), [])
    return BatchInput(np.linspace(0.0, 0.5, runs), np.repeat(p[:, None], runs, axis=1),
                      np.repeat(state.q[:, None], runs, axis=1), np.repeat(state.qd[:, None], runs, axis=1))


def run_dop853(prep, batch, size: int = 512):
    from holocon.numeric.ensemble import BatchInput, integrate_batch

    finals = []
    for start in range(0, batch.mu.shape[0], size):
        part = slice(start, start + size)
        piece = BatchInput(batch.mu[part], np.ascontiguousarray(batch.p[:, part]), np.ascontiguousarray(batch.q0[:, part]),
                           np.ascontiguousarray(batch.qd0[:, part]))
        finals.append(integrate_batch(prep.model, piece, TIMES, constraints=prep.constraints).q[-1])
    return np.concatenate(finals, axis=1)


def run_compiled(compiled, batch):
    from holocon.numeric.compiled import integrate_batch_compiled

    return integrate_batch_compiled(compiled, batch, TIMES).q[-1]


def heyoka_system(prep, width: int | None = None):
    """heyoka's batch integrator on a system's explicit accelerations (state q, qd; pars mu, then the parameters).

    width: the SIMD batch size (heyoka's recommended_simd_size() by default, the taylor engine's).
    """
    import heyoka as hy
    import sympy

    from holocon.symbolic.derive import augmented_matrix, derive

    system = prep.system
    derivation = derive(system, explicit=False)
    n = len(system.coordinates)
    augmented = augmented_matrix(derivation.mass_matrix, derivation.constraint_jacobian)
    right = sympy.Matrix([*derivation.forcing, *(-c for c in derivation.constraint_bias)])
    accelerations = [sympy.simplify(e) for e in augmented.LUsolve(right)[:n]]
    q, qd = list(system.coordinates), list(system.velocities)
    positions = hy.make_vars(*(f"q{k}" for k in range(n)))
    speeds = hy.make_vars(*(f"v{k}" for k in range(n)))
    positions, speeds = ([positions] if n == 1 else list(positions)), ([speeds] if n == 1 else list(speeds))
    symbols = {**dict(zip(q, positions)), **dict(zip(qd, speeds)), system.mu: hy.par[0]}
    for index, parameter in enumerate(system.parameters, start=1):
        symbols[parameter.symbol] = hy.par[index]
    equations = [*zip(positions, speeds), *zip(speeds, (hy.from_sympy(e, s_dict=symbols) for e in accelerations))]
    width = width or hy.recommended_simd_size()
    started = time.perf_counter()
    integrator = hy.taylor_adaptive_batch(equations, np.zeros((2 * n, width)), tol=1e-10,
                                          pars=np.zeros((1 + len(system.parameters), width)))
    return integrator, width, time.perf_counter() - started


def run_taylor(model, prep, batch):
    from holocon.numeric.taylor import integrate_batch_taylor

    return integrate_batch_taylor(model, batch, TIMES, constraints=prep.constraints).q[-1]


def run_heyoka(integrator, width: int, batch):
    count, n = batch.mu.shape[0], batch.q0.shape[0]
    finals = np.empty((n, count))
    grid = np.repeat(TIMES[:, None], width, axis=1)
    for start in range(0, count, width):
        part = slice(start, min(start + width, count))
        used = part.stop - part.start
        integrator.set_time(0.0)
        state = np.zeros((2 * n, width))
        pars = np.zeros_like(integrator.pars)
        state[:n, :used], state[n:, :used] = batch.q0[:, part], batch.qd0[:, part]
        pars[0, :used], pars[1:, :used] = batch.mu[part], batch.p[:, part]
        state[:, used:], pars[:, used:] = state[:, :1], pars[:, :1]
        integrator.state[:] = state
        integrator.pars[:] = pars
        out = integrator.propagate_grid(grid)[-1]
        finals[:, part] = out[-1, :n, :used]
    return finals


def solve_seconds(path: Path) -> tuple[float, float]:
    """Wall and CPU seconds of one `holocon solve FILE --t-end 10` process (the cache warmed by a first run)."""
    import subprocess

    command = [sys.executable, "-m", "holocon", "solve", str(path), "--t-end", "10", "--samples", "101", "-f", "json"]
    subprocess.run(command, check=True, capture_output=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.perf_counter() - wall, (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=1024)
    parser.add_argument("--chain-runs", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-heyoka", action="store_true", help="skip heyoka's column and the taylor engine's")
    args = parser.parse_args()

    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    from holocon.numeric.compiled import compile_model

    pendulum = prepared((REPO / "systems" / "pendulum.yaml").read_text(), "pendulum.yaml")
    double = prepared((REPO / "systems" / "double-pendulum.yaml").read_text(), "double-pendulum.yaml")
    chain = prepared(chain_yaml(10), "chain-10.yaml")
    setup = {}
    # the first compilation in a process includes the model-independent integrator's; the others are the model's alone
    wall, used, compiled_pendulum = timed(lambda: compile_model(pendulum.model))
    setup["compiled pendulum compile (first: integrator + model)"] = (wall, used)
    wall, used, compiled_double = timed(lambda: compile_model(double.model))
    setup["compiled double-pendulum compile"] = (wall, used)
    wall, used, compiled_chain = timed(lambda: compile_model(chain.model))
    setup["compiled 10-chain compile"] = (wall, used)
    wall, used, _ = timed(lambda: compile_model(pendulum.model))
    setup["compiled pendulum compile (again)"] = (wall, used)
    heyoka, taylor = {}, {}
    if not args.no_heyoka:
        from holocon.numeric.taylor import build_taylor

        for name, prep in (("pendulum", pendulum), ("double-pendulum", double), ("10-chain", chain)):
            # the equations from the generated source, then heyoka's JIT of the integrator, the grid checks and the samples
            wall, used, taylor[name] = timed(lambda prep=prep: build_taylor(prep.model))
            built = timed(lambda name=name: taylor[name].integrator(1e-10))
            checked = timed(lambda name=name: taylor[name].function("checks"))
            sampled = timed(lambda name=name: taylor[name].function("samples"))
            setup[f"taylor {name} (equations + JIT)"] = (wall + built[0] + checked[0] + sampled[0],
                                                         used + built[1] + checked[1] + sampled[1])
            setup[f"taylor {name}: JIT of the samples function alone"] = sampled[:2]
        for name, prep in (("pendulum", pendulum), ("double-pendulum", double)):
            wall, used, heyoka[name] = timed(lambda prep=prep: heyoka_system(prep))
            setup[f"heyoka {name} (derive + from_sympy + JIT)"] = (wall, used)
    batches = {"pendulum": pendulum_batch(pendulum, args.runs), "double-pendulum": chain_batch(double, args.runs),
               "10-chain": chain_batch(chain, args.chain_runs)}
    systems = {"pendulum": (pendulum, compiled_pendulum), "double-pendulum": (double, compiled_double), "10-chain": (chain, compiled_chain)}
    cases: dict[str, Callable[[], np.ndarray]] = {}
    for name, (prep, compiled) in systems.items():
        batch = batches[name]
        cases[f"{name} dop853"] = lambda prep=prep, batch=batch: run_dop853(prep, batch)
        cases[f"{name} compiled"] = lambda compiled=compiled, batch=batch: run_compiled(compiled, batch)
        if name in taylor:
            cases[f"{name} taylor"] = lambda name=name, prep=prep, batch=batch: run_taylor(taylor[name], prep, batch)
        if name in heyoka:
            cases[f"{name} heyoka"] = lambda name=name, batch=batch: run_heyoka(heyoka[name][0], heyoka[name][1], batch)
    counts = {name: batches[name.rsplit(" ", 1)[0]].mu.shape[0] for name in cases}
    walls: dict[str, list[float]] = {name: [] for name in cases}
    cpus: dict[str, list[float]] = {name: [] for name in cases}
    finals: dict[str, np.ndarray] = {}
    for _ in range(args.repeats):
        for name, case in cases.items():
            wall, used, finals[name] = timed(case)
            walls[name].append(wall)
            cpus[name].append(used)
    per_run = {name: (statistics.median(walls[name]) / counts[name], statistics.median(cpus[name]) / counts[name]) for name in cases}
    print(f"{'case':<28} {'runs':>6} {'wall ms/run':>12} {'cpu ms/run':>11}")
    for name in cases:
        print(f"{name:<28} {counts[name]:>6} {1e3 * per_run[name][0]:>12.4f} {1e3 * per_run[name][1]:>11.4f}")
    for name, (wall, used) in setup.items():
        print(f"setup: {name}: {wall:.2f} s wall, {used:.2f} s cpu")
    agreement, ratios = {}, {}
    for name in systems:
        agreement[f"{name} compiled vs dop853"] = float(np.max(np.abs(finals[f"{name} compiled"] - finals[f"{name} dop853"])))
        ratios[f"{name} dop853 / compiled (cpu)"] = per_run[f"{name} dop853"][1] / per_run[f"{name} compiled"][1]
        if name in taylor:
            agreement[f"{name} taylor vs dop853"] = float(np.max(np.abs(finals[f"{name} taylor"] - finals[f"{name} dop853"])))
            ratios[f"{name} dop853 / taylor (cpu)"] = per_run[f"{name} dop853"][1] / per_run[f"{name} taylor"][1]
        if name in taylor and name in heyoka:
            ratios[f"{name} taylor / heyoka (cpu)"] = per_run[f"{name} taylor"][1] / per_run[f"{name} heyoka"][1]
        if name in heyoka:
            agreement[f"{name} heyoka vs dop853"] = float(np.max(np.abs(finals[f"{name} heyoka"] - finals[f"{name} dop853"])))
            ratios[f"{name} compiled / heyoka (cpu)"] = per_run[f"{name} compiled"][1] / per_run[f"{name} heyoka"][1]
    for name, value in {**agreement, **ratios}.items():
        print(f"{name}: {value:.3g}")
    # the work per run, counted (the same for both holocon engines: they take the same steps)
    from holocon.numeric.compiled import integrate_batch_compiled

    work = {}
    for name, (_, compiled) in systems.items():
        result = integrate_batch_compiled(compiled, batches[name], TIMES)
        projections = getattr(result, "projections", np.zeros(1))  # absent before session 11
        work[name] = {"evaluations": float(result.evaluations.mean()), "steps": float(result.steps.mean()),
                      "projections": float(projections.mean())}
        print(f"{name} per run: {work[name]['evaluations']:.0f} evaluations, {work[name]['steps']:.0f} steps, "
              f"{work[name]['projections']:.2f} projections (means)")
        if name in taylor:
            from holocon.numeric.taylor import integrate_batch_taylor

            result = integrate_batch_taylor(taylor[name], batches[name], TIMES, constraints=systems[name][0].constraints)
            work[f"{name} taylor"] = {"steps": float(result.steps.mean()), "projections": float(result.projections.mean())}
            print(f"{name} taylor per run: {result.steps.mean():.1f} Taylor steps, {result.projections.mean():.2f} restarts (means)")
    # a one-off 10 s solve: the current (cached, scipy DOP853) process against compiling in that process first
    single = {}
    for name, path, compiled_name in (("pendulum", REPO / "systems" / "pendulum.yaml", "pendulum compiled"),
                                      ("10-chain", None, "10-chain compiled")):
        if path is None:
            path = Path(tempfile.mkdtemp()) / "chain-10.yaml"
            path.write_text(chain_yaml(10))
        wall, used = solve_seconds(path)
        first = setup["compiled pendulum compile (first: integrator + model)"][1]
        model_only = setup["compiled pendulum compile (again)" if name == "pendulum" else "compiled 10-chain compile"][1]
        single[name] = {"holocon solve process cpu s": used, "holocon solve process wall s": wall,
                        "compiled engine: compile (first in process) + one run, cpu s": first + per_run[compiled_name][1],
                        "compiled engine: model compile alone, cpu s": model_only}
        if name in taylor:
            single[name]["taylor engine: equations + JIT + one run, cpu s"] = (
                setup[f"taylor {name} (equations + JIT)"][1] + per_run[f"{name} taylor"][1])
            print(f"single 10 s solve, {name}: the taylor engine would take {single[name]['taylor engine: equations + JIT + one run, cpu s']:.2f} s"
                  " cpu (equations, JIT, one run)")
        print(f"single 10 s solve, {name}: holocon solve {wall:.2f} s wall / {used:.2f} s cpu; compiled engine would add "
              f"{first:.2f} s cpu of compilation (model alone {model_only:.2f} s) to save at most the solve's integration")
    print(json.dumps({"per_run_wall_cpu_s": per_run, "setup_wall_cpu_s": setup, "max_abs_final_difference": agreement,
                      "ratios": ratios, "single_solve": single, "work_per_run": work}))


if __name__ == "__main__":
    main()
