"""A sweep's initial states: one run at a time (consistent_initial_state) against a batch at once (consistent_initial_states).

    python benchmarks/initial_states.py [--repeats 5] [--side 20] [--baseline OLD/initial.py] [--systems DIR]

With --baseline, the batch of an older holocon/numeric/initial.py (a file, e.g. from `git show
HEAD:src/holocon/numeric/initial.py`) is imported next to this tree's and timed against it instead of the
one-at-a-time code, interleaved, with the same check that both give the same bits. --systems reads the
shipped systems from another directory (default: this tree's systems/).

For each case, `side` x `side` runs (or `side`**2 values of one coordinate) of distinct initial values, the states
made both ways, interleaved over the repeats; prints the medians of CPU and wall time per run, the ratio, and
whether the two ways gave the same bits (states, warnings, errors). Cases:
  double-pendulum  x1 in [-0.45, 0.45] x x2 in [-0.5, 0.5] (every run consistent; two roots each to choose from)
  double-pendulum-1d  x1 in [0.3, 0.9] with the file's x2 = 1.2 (the runs of benchmarks/sweep.py's cluster rows)
  pendulum  x in [-0.95, 0.95]
  failures  double-pendulum x1 in [-1, 1] x x2 in [-1.5, 1.5]: about 40 % of the runs fail and are diagnosed,
            which both ways do one run at a time
  rotating-ellipse  x in [-0.65, 0.65] (a Jacobian with `**`: two roots each)
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SYSTEMS = REPO / "systems"


def cases(side: int) -> dict[str, tuple[str, dict[str, list[float]]]]:
    """The systems and grids of initial values."""
    import numpy as np

    def grid(start: float, stop: float, count: int) -> list[float]:
        return [float(v) for v in np.linspace(start, stop, count)]

    return {
        "double-pendulum": ("double-pendulum", {"x1": grid(-0.45, 0.45, side), "x2": grid(-0.5, 0.5, side)}),
        "double-pendulum-1d": ("double-pendulum", {"x1": grid(0.3, 0.9, side * side)}),
        "pendulum": ("pendulum", {"x": grid(-0.95, 0.95, side * side)}),
        "failures": ("double-pendulum", {"x1": grid(-1.0, 1.0, max(2, side // 2)), "x2": grid(-1.5, 1.5, max(2, side // 2))}),
        "rotating-ellipse": ("rotating-ellipse", {"x": grid(-0.65, 0.65, side * side)}),
    }


def inputs(name: str, grid: dict[str, list[float]], systems: Path = SYSTEMS):
    """The model and, per run, the parameters, the initial values and the names given."""
    import numpy as np

    from holocon.io.load import load_system
    from holocon.numeric.cached import numeric_model
    from holocon.numeric.initial import initial_values, parameter_values

    system = load_system(systems / f"{name}.yaml")
    model = numeric_model(system, True)
    numbers = parameter_values(system, {})
    p = np.array([numbers[parameter.name] for parameter in system.parameters])
    names = list(grid)
    values = [initial_values(system, numbers, dict(zip(names, point))) for point in itertools.product(*grid.values())]
    return model, [p] * len(values), values, [names] * len(values)


def one_at_a_time(model, ps, values, overrides) -> list:
    """consistent_initial_state per run, its HoloconError kept as the result."""
    from holocon.errors import HoloconError
    from holocon.numeric.initial import consistent_initial_state

    results = []
    for p, given, names in zip(ps, values, overrides):
        try:
            results.append(consistent_initial_state(model, p, given, names))
        except HoloconError as error:
            results.append(error)
    return results


def same(a, b) -> bool:
    """The same state to the bit with the same warnings, or the same error (by class name: a baseline module
    defines its own InconsistentInitialError)."""
    from holocon.errors import HoloconError

    if isinstance(a, HoloconError) or isinstance(b, HoloconError):
        return type(a).__name__ == type(b).__name__ and (a.message, a.hint) == (b.message, b.hint)
    return (a.q.tobytes(), a.qd.tobytes(), a.warnings) == (b.q.tobytes(), b.qd.tobytes(), b.warnings)


def baseline(path: Path):
    """consistent_initial_states of an older initial.py, imported as its own module next to this tree's."""
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location("holocon.numeric.initial_baseline", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the file runs
    spec.loader.exec_module(module)
    return module.consistent_initial_states


def timed(function, *arguments) -> tuple[float, float, object]:
    """CPU and wall seconds of one call, and its result."""
    cpu, wall = time.process_time(), time.perf_counter()
    result = function(*arguments)
    return time.process_time() - cpu, time.perf_counter() - wall, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--side", type=int, default=20)
    parser.add_argument("--only", choices=sorted(cases(2)), action="append", help="Run these cases only (repeatable).")
    parser.add_argument("--baseline", type=Path, help="An older initial.py whose batch to time against this one's.")
    parser.add_argument("--systems", type=Path, help="The directory of the shipped systems to read.")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from threadpoolctl import threadpool_limits

    from holocon.errors import HoloconError
    from holocon.numeric.initial import consistent_initial_states

    threadpool_limits(1)
    reference_way = baseline(args.baseline) if args.baseline else one_at_a_time
    report = {}
    first = "baseline" if args.baseline else "single"
    print(f"{'case':20} {'runs':>6} {'failed':>6} {first + ' ms/run cpu (wall)':>26} {'batched ms/run cpu (wall)':>27} {'ratio cpu':>9} {'same':>5}")
    for case, (name, grid) in cases(args.side).items():
        if args.only and case not in args.only:
            continue
        model, ps, values, overrides = inputs(name, grid, args.systems or SYSTEMS)
        runs = len(values)
        single, batched, identical = [], [], True
        for _ in range(args.repeats):  # interleaved: the load of the machine hits both ways alike
            cpu, wall, reference = timed(reference_way, model, ps, values, overrides)
            single.append((cpu / runs, wall / runs))
            cpu, wall, states = timed(consistent_initial_states, model, ps, values, overrides)
            batched.append((cpu / runs, wall / runs))
            identical &= all(same(a, b) for a, b in zip(reference, states))
        failed = sum(isinstance(state, HoloconError) for state in reference)
        s_cpu, s_wall = (statistics.median(column) for column in zip(*single))
        b_cpu, b_wall = (statistics.median(column) for column in zip(*batched))
        report[case] = {"runs": runs, "failed": failed, f"{first}_cpu_ms": 1e3 * s_cpu, f"{first}_wall_ms": 1e3 * s_wall,
                        "batched_cpu_ms": 1e3 * b_cpu, "batched_wall_ms": 1e3 * b_wall, "ratio_cpu": s_cpu / b_cpu,
                        "identical": identical}
        print(f"{case:20} {runs:6} {failed:6} {1e3 * s_cpu:14.2f} ({1e3 * s_wall:8.2f}) {1e3 * b_cpu:15.2f} ({1e3 * b_wall:8.2f})"
              f" {s_cpu / b_cpu:9.2f} {identical!s:>5}", flush=True)
    print(json.dumps({"repeats": args.repeats, "side": args.side, "baseline": str(args.baseline or ""), "cases": report}))


if __name__ == "__main__":
    main()
