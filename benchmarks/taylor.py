"""The Taylor engine's costs: where a pendulum run's time goes, the check grid's interval, heyoka's JIT by chain size.

    python benchmarks/taylor.py [--part breakdown|widths|checks|jit|compact|all] [--runs 1024] [--repeats 5] [--links 10,20]
    python benchmarks/taylor.py --part against --base OTHER/src/holocon/numeric/taylor.py [--repeats 11]

breakdown: benchmarks/compiled.py's pendulum grid (t in [0, 10], 101 samples, rtol 1e-10): the whole
  integrate_batch_taylor, its heyoka propagation alone, its grid check, its samples, ensemble.project on the
  unprojected samples (the reference route the samples function stands for), the heyoka cfuncs of the checks and of
  the samples, and heyoka's bare batch loop (compiled.py's column); then how many sample columns the samples function
  could not project (they go to ensemble.project).
widths: heyoka's bare batch loop (compiled.py's column) at SIMD batch widths 4, 8 and 16, pendulum and double pendulum.
checks: an end-state sweep (samples at 0 and 10 only) for several CHECK_INTERVALS at rtol 1e-10 and 1e-8:
  cost per run, restarts per run, the largest residuals measured.
jit: benchmarks/chain.py's n-chains: derivation, equations from the source, JIT of the integrator and the checks.
compact: heyoka's default mode against compact mode (JIT and 40 runs) for the double pendulum and the 10-chain.
against: another version of holocon/numeric/taylor.py (e.g. a `git worktree add /tmp/base HEAD` copy), loaded beside
  this tree's: interleaved CPU and wall per run of both on the pendulum grid, its end-state sweep, the double pendulum
  (1,024 runs) and the 10-chain (40), with bare heyoka's column, and whether every output has the same bits; then
  the bits of every shipped system from its initial state at five mu (26 samples over [0, 2], and an end state).
Medians of interleaved repeats, CPU seconds (time.process_time) per run. Set OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from chain import chain_yaml
from compiled import REPO, TIMES, chain_batch, heyoka_system, pendulum_batch, prepared, run_heyoka


def breakdown(runs: int, repeats: int) -> None:
    from holocon.numeric import taylor
    from holocon.numeric.ensemble import project

    pendulum = prepared((REPO / "systems" / "pendulum.yaml").read_text(), "pendulum.yaml")
    model = taylor.build_taylor(pendulum.model)
    batch = pendulum_batch(pendulum, runs)
    count = batch.mu.shape[0]
    integrator, width, _ = heyoka_system(pendulum)
    grid, rows = taylor.check_grid(TIMES)
    y0, ids = np.concatenate([batch.q0, batch.qd0]), np.arange(count)
    states, _, outcomes = taylor._propagate(model, 1e-10, batch, grid, 0, ids, y0)
    pairs = (len(TIMES) - 1) * count
    flat = states[:, rows[1:]].reshape(4, pairs)
    t, run_of = np.repeat(TIMES[1:], count), np.tile(ids, len(TIMES) - 1)
    p = batch.p[:, run_of]
    pars = model.pars("samples", batch, ids, len(TIMES) - 1)

    sample_of_row = np.full(len(grid), -1)
    sample_of_row[rows] = np.arange(len(rows))

    def fresh() -> object:
        book = taylor._Runs(states=np.full((4, len(grid), count), np.nan), failed_row=np.full(count, len(grid)),
                            steps=np.zeros(count, dtype=np.intp), projections=np.zeros(count, dtype=np.intp),
                            position=np.zeros(count), velocity=np.zeros(count), sample_of_row=sample_of_row)
        book.states[:, 0] = y0
        return book

    checked = fresh()
    taylor._check(model, batch, grid, 0, ids, states.copy(), outcomes, checked, [""] * count, pendulum.constraints)
    stored = checked.values.copy()  # the check's samples values: _samples projects them in place

    def sampled() -> object:
        checked.values = stored.copy()
        return taylor._samples(model, pendulum.constraints, batch, TIMES, rows, checked, [""] * count)

    cases = {
        "whole integrate_batch_taylor": lambda: taylor.integrate_batch_taylor(model, batch, TIMES, constraints=pendulum.constraints),
        "heyoka propagation (_propagate)": lambda: taylor._propagate(model, 1e-10, batch, grid, 0, ids, y0),
        "grid check (_check, with the samples function)": lambda: taylor._check(model, batch, grid, 0, ids, states.copy(), outcomes, fresh(), [""] * count,
                                                     pendulum.constraints),
        "samples (_samples)": sampled,
        "  copy of the check's values (in the row above)": lambda: stored.copy(),
        "  of which ensemble.project": lambda: project(pendulum.model, pendulum.constraints, t, flat[:2], flat[2:], p),
        "  the checks cfunc (samples' states)": lambda: model.evaluate("checks", flat, t, model.pars("checks", batch, ids, len(TIMES) - 1)),
        "  states copy (in the check's row)": lambda: states.copy(),
        "  of which the samples cfunc": lambda: model.evaluate("samples", flat, t, pars),
        "heyoka column (compiled.py)": lambda: run_heyoka(integrator, width, batch),
    }
    for case in cases.values():
        case()
    used: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, case in cases.items():
            started = time.process_time()
            case()
            used[name].append(time.process_time() - started)
    for name, values in used.items():
        print(f"{name:<34} {1e3 * statistics.median(values) / count:.4f} ms/run cpu")
    values = model.evaluate("samples", flat, t, pars)
    layout = taylor.sample_layout(2, 1)
    scale = np.maximum(1.0, np.abs(flat[:2]).max(axis=0))
    within = int((np.abs(values[layout["f"]]).max(axis=0) <= taylor.POSITION_TOLERANCE * scale).sum())
    evaluations: list[int] = []
    function = model.evaluate

    def counting(name, y, *arguments, **options):
        evaluations.append(y.shape[1])
        return function(name, y, *arguments, **options)

    object.__setattr__(model, "evaluate", counting)  # count the columns of each Gauss-Newton evaluation
    slow = taylor.project_compiled(model, t, pars, flat.copy(), values, np.ones(pairs, dtype=bool))
    object.__delattr__(model, "evaluate")
    print(f"sample columns: {pairs}; already within POSITION_TOLERANCE {within}; columns evaluated again per Gauss-Newton "
          f"step {evaluations}; left to ensemble.project {int(slow.sum())}")


def widths(runs: int, repeats: int) -> None:
    """heyoka's bare batch loop at SIMD widths 4, 8, 16 (interleaved repeats)."""
    cases = {}
    for name in ("pendulum", "double-pendulum"):
        prep = prepared((REPO / "systems" / f"{name}.yaml").read_text(), f"{name}.yaml")
        batch = pendulum_batch(prep, runs) if name == "pendulum" else chain_batch(prep, runs)
        for width in (4, 8, 16):
            integrator, _, _ = heyoka_system(prep, width)
            cases[f"{name} heyoka width {width}"] = (lambda integrator=integrator, width=width, batch=batch:
                                                     run_heyoka(integrator, width, batch), batch.mu.shape[0])
    used: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, (case, _) in cases.items():
            started = time.process_time()
            case()
            used[name].append(time.process_time() - started)
    for name, values in used.items():
        print(f"{name:<34} {1e3 * statistics.median(values) / cases[name][1]:.4f} ms/run cpu")


def checks(runs: int, repeats: int) -> None:
    from holocon.numeric import taylor

    pendulum = prepared((REPO / "systems" / "pendulum.yaml").read_text(), "pendulum.yaml")
    model = taylor.build_taylor(pendulum.model)
    batch = pendulum_batch(pendulum, runs)
    ends = np.array([0.0, 10.0])
    print(f"{'rtol':>6} {'intervals':>9} {'ms/run':>8} {'restarts':>8} {'max f':>8} {'max g':>8}")
    for rtol in (1e-10, 1e-8):
        taylor.integrate_batch_taylor(model, batch, ends, rtol=rtol, constraints=pendulum.constraints)  # the JIT at this tol
        for intervals in (10, 25, 50, 100):
            taylor.CHECK_INTERVALS = intervals  # check_grid reads it at each call
            used = []
            for _ in range(repeats):
                started = time.process_time()
                result = taylor.integrate_batch_taylor(model, batch, ends, rtol=rtol, constraints=pendulum.constraints)
                used.append(time.process_time() - started)
            print(f"{rtol:>6g} {intervals:>9} {1e3 * statistics.median(used) / batch.mu.shape[0]:>8.4f} {result.projections.mean():>8.2f} "
                  f"{result.position_residual.max():>8.1e} {result.velocity_residual.max():>8.1e}")


def jit(links: list[int]) -> None:
    from holocon.numeric import taylor

    for size in links:
        started = time.process_time()
        prep = prepared(chain_yaml(size), f"chain-{size}.yaml")
        derived = time.process_time()
        model = taylor.build_taylor(prep.model)
        built = time.process_time()
        integrator = model.integrator(1e-10)
        compiled = time.process_time()
        model.function("checks")
        done = time.process_time()
        model.function("samples")
        sampled = time.process_time()
        # the first and second runs of 4 (one SIMD batch): any compilation heyoka defers to its first use shows as the difference
        first_run, again = _twice(taylor, model, prep, chain_batch(prep, 4))
        print(f"{size}-chain (n {prep.model.n}, m {prep.model.m}, {taylor._operations(model.equations)} operations, compact "
              f"{integrator.compact_mode}): derive {derived - started:.2f} s, equations {built - derived:.2f} s, JIT integrator "
              f"{compiled - built:.2f} s, JIT checks {done - compiled:.2f} s, JIT samples {sampled - done:.2f} s; 4 runs: first {first_run:.2f} s, again "
              f"{again:.2f} s (cpu)")


def _twice(taylor: Any, model: Any, prep: Any, batch: Any) -> tuple[float, float]:
    """CPU seconds of a first and a second integration of the batch (compilation deferred to the first use shows)."""
    started = time.process_time()
    taylor.integrate_batch_taylor(model, batch, TIMES, constraints=prep.constraints)
    between = time.process_time()
    taylor.integrate_batch_taylor(model, batch, TIMES, constraints=prep.constraints)
    return between - started, time.process_time() - between


def compact(runs: int) -> None:
    """heyoka's default mode against compact mode: JIT and run time, the double pendulum and the 10-chain."""
    from holocon.numeric import taylor

    for name, text in (("double-pendulum", (REPO / "systems" / "double-pendulum.yaml").read_text()), ("10-chain", chain_yaml(10))):
        prep = prepared(text, f"{name}.yaml")
        batch = chain_batch(prep, runs)
        for threshold, label in ((10**9, "default"), (0, "compact")):
            taylor.COMPACT_OPERATIONS = threshold  # TaylorModel.integrator reads it when it compiles
            model = taylor.build_taylor(prep.model)
            started = time.process_time()
            model.integrator(1e-10)
            model.function("checks")
            model.function("samples")
            compiled = time.process_time()
            _, again = _twice(taylor, model, prep, batch)
            print(f"{name} {label} mode ({taylor._operations(model.equations)} operations): JIT {compiled - started:.2f} s, "
                  f"{1e3 * again / runs:.3f} ms/run (cpu)")


def against(base: str, repeats: int) -> None:
    """This tree's taylor.py against `base` (a path to another taylor.py), interleaved, and their outputs' bits."""
    import importlib.util

    from holocon.numeric import taylor as ours

    spec = importlib.util.spec_from_file_location("taylor_base", base)
    theirs = importlib.util.module_from_spec(spec)
    sys.modules["taylor_base"] = theirs  # dataclasses look their module up by name
    spec.loader.exec_module(theirs)
    pendulum = prepared((REPO / "systems" / "pendulum.yaml").read_text(), "pendulum.yaml")
    double = prepared((REPO / "systems" / "double-pendulum.yaml").read_text(), "double-pendulum.yaml")
    chain = prepared(chain_yaml(10), "chain-10.yaml")
    setups = [("pendulum (1024)", pendulum, pendulum_batch(pendulum, 1024), TIMES),
              ("pendulum end state (1024)", pendulum, pendulum_batch(pendulum, 1024), np.array([0.0, 10.0])),
              ("double pendulum (1024)", double, chain_batch(double, 1024), TIMES), ("10-chain (40)", chain, chain_batch(chain, 40), TIMES)]
    cases = {}
    for label, prep, batch, times in setups:
        for tag, module in (("base", theirs), ("ours", ours)):
            model = module.build_taylor(prep.model)
            cases[label, tag] = (lambda module=module, model=model, prep=prep, batch=batch, times=times:
                                 module.integrate_batch_taylor(model, batch, times, constraints=prep.constraints), batch.mu.shape[0])
    integrator, width, _ = heyoka_system(pendulum)
    cases["pendulum (1024)", "bare heyoka"] = (lambda: run_heyoka(integrator, width, setups[0][2]), 1024)
    results = {key: case() for key, (case, _) in cases.items()}
    cpu: dict = {key: [] for key in cases}
    wall: dict = {key: [] for key in cases}
    for _ in range(repeats):
        for key, (case, count) in cases.items():
            started, used = time.perf_counter(), time.process_time()
            case()
            cpu[key].append(1e3 * (time.process_time() - used) / count)
            wall[key].append(1e3 * (time.perf_counter() - started) / count)
    print(f"{'case':<28} {'base cpu':>9} {'ours cpu':>9} {'ours/base':>9} {'base wall':>9} {'ours wall':>9}  outputs")
    for label, *_ in setups:
        base_cpu, our_cpu = statistics.median(cpu[label, "base"]), statistics.median(cpu[label, "ours"])
        a, b = results[label, "base"], results[label, "ours"]
        differ = [name for name in ("q", "qd", "multipliers", "position_residual", "velocity_residual", "reached", "steps",
                                    "projections", "messages") if np.asarray(getattr(a, name)).tobytes() != np.asarray(getattr(b, name)).tobytes()]
        print(f"{label:<28} {base_cpu:>9.4f} {our_cpu:>9.4f} {our_cpu / base_cpu:>9.3f} {statistics.median(wall[label, 'base']):>9.4f} "
              f"{statistics.median(wall[label, 'ours']):>9.4f}  {'same bits' if not differ else 'differ: ' + ', '.join(differ)}")
    bare = statistics.median(cpu["pendulum (1024)", "bare heyoka"])
    print(f"bare heyoka pendulum {bare:.4f} ms/run cpu; pendulum ours / bare {statistics.median(cpu['pendulum (1024)', 'ours']) / bare:.3f}, "
          f"base / bare {statistics.median(cpu['pendulum (1024)', 'base']) / bare:.3f}")
    # every shipped system from its initial state at five mu, on a 26-sample grid (the check grid is the sample grid)
    # and an end-state sweep (a refined one): the outputs whose bits differ, with the largest relative difference
    from holocon.analysis.sweep import prepare
    from holocon.io.load import load_system

    for path in sorted((REPO / "systems").glob("*.yaml")):
        prep = prepare(load_system(path), use_cache=False)
        batch = _file_batch(prep, [0.0, 0.1, 0.3, 0.6, 1.0])
        for times in (np.linspace(0.0, 2.0, 26), np.array([0.0, 2.0])):
            a, b = (module.integrate_batch_taylor(module.build_taylor(prep.model), batch, times, constraints=prep.constraints)
                    for module in (theirs, ours))
            differ = []
            for name in ("q", "qd", "multipliers", "position_residual", "velocity_residual", "reached", "steps", "projections", "messages"):
                x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
                if x.tobytes() != y.tobytes():
                    with np.errstate(all="ignore"):
                        size = np.nanmax(np.abs(x - y) / np.abs(x)) if x.dtype.kind == "f" else float("nan")
                    differ.append(f"{name} ({size:.1e} relative)")
            print(f"{path.stem:<20} {len(times):>3} samples: {'same bits' if not differ else 'differ: ' + ', '.join(differ)}")


def _file_batch(prep, mus: list[float]):
    """The system's file state (made consistent) at several mu, as a BatchInput."""
    from holocon.numeric.ensemble import BatchInput
    from holocon.numeric.initial import consistent_initial_state, initial_values, parameter_values

    values = parameter_values(prep.system, {})
    p = np.array([values[parameter.name] for parameter in prep.system.parameters])
    state = consistent_initial_state(prep.model, p, initial_values(prep.system, values, {}), [])
    count = len(mus)
    return BatchInput(np.array(mus), np.repeat(p[:, None], count, axis=1), np.repeat(state.q[:, None], count, axis=1),
                      np.repeat(state.qd[:, None], count, axis=1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--part", choices=["breakdown", "widths", "checks", "jit", "compact", "against", "all"], default="all")
    parser.add_argument("--base", help="--part against: the other taylor.py")
    parser.add_argument("--runs", type=int, default=1024)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--links", default="10,20")
    args = parser.parse_args()
    if args.part in ("breakdown", "all"):
        breakdown(args.runs, args.repeats)
    if args.part in ("widths", "all"):
        widths(args.runs, args.repeats)
    if args.part in ("checks", "all"):
        checks(args.runs, max(1, args.repeats // 2))
    if args.part in ("jit", "all"):
        jit([int(size) for size in args.links.split(",")])
    if args.part in ("compact", "all"):
        compact(40)
    if args.part == "against":
        if not args.base:
            parser.error("--part against needs --base")
        against(args.base, args.repeats)


if __name__ == "__main__":
    main()
