"""holocon sweep against the loops a user would write instead, as ratios of the time per run (medians, one process).

    python benchmarks/sweep.py [--repeats 3] [--runs 10000] [--loop-runs 200]

pendulum: 10,000 runs of systems/pendulum.yaml (100 initial angles x 100 values of mu, t in [0, 10], 101 samples)
  - sweep:   holocon.analysis.sweep in this process (batched DOP853, the default engine)
  - solve:   a Python loop of holocon.numeric.integrate.solve over the first --loop-runs runs (one prebuilt numeric model)
  - scipy:   a loop of scipy's solve_ivp (DOP853, same rtol/atol, the same samples) on the rhs of
             sympy.physics.mechanics.LagrangesMethod lambdified with cse (benchmarks/lagrange.py's pipeline)
double pendulum: 10,000 runs of systems/double-pendulum.yaml (100 values of mu in [0, 0.5] x 100 initial x1 in [0.3, 0.9], t in [0, 10]) on a
  LocalCluster with 1 and with 2 worker processes (cluster start included), and the check that the 2-worker rows
  are identical to the in-process sweep's.

Prints a table and one JSON line. Measurements are interleaved across repeats; BLAS is limited to one thread.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
REPO = HERE.parent

from chain import lagranges_method


def pendulum_values(runs: int) -> tuple[list[float], list[float]]:
    """sqrt(runs) initial x = sin(theta0), theta0 in [0.05, 1.5], and as many mu in [0, 1]."""
    import numpy as np

    side = round(runs**0.5)
    return [float(v) for v in np.sin(np.linspace(0.05, 1.5, side))], [float(v) for v in np.linspace(0.0, 1.0, side)]


def time_sweep(system, xs, mus) -> tuple[float, object]:
    import holocon

    started = time.perf_counter()
    frame = holocon.sweep(system, mu=mus, initial={"x": xs}).runs
    return time.perf_counter() - started, frame


def time_solve_loop(system, runs: list[tuple[float, float]]) -> tuple[float, list]:
    from holocon.io.cache import cached_derive
    from holocon.numeric.integrate import solve
    from holocon.numeric.model import build_numeric_model

    model = build_numeric_model(system, cached_derive(system, explicit=False))
    started = time.perf_counter()
    finals = []
    for mu, x in runs:
        solution = solve(system, mu=mu, initial={"x": x}, model=model)
        finals.append(solution.samples["x"][-1])
    return time.perf_counter() - started, finals


def scipy_rhs():
    """LagrangesMethod's rhs for the 1-link chain (the Cartesian pendulum), lambdified with cse."""
    import sympy

    method, q, qd, t, mu, parameters = lagranges_method(1)
    method.form_lagranges_equations()
    rhs = method.rhs()
    q_symbols, u_symbols = sympy.symbols("q0:2"), sympy.symbols("u0:2")
    replace = {**dict(zip(qd, u_symbols)), **dict(zip(q, q_symbols))}
    return sympy.lambdify([t, q_symbols, u_symbols, mu, parameters], rhs[:4, :].xreplace(replace), modules="numpy", cse=True)


def time_scipy_loop(function, runs: list[tuple[float, float]]) -> tuple[float, list]:
    import numpy as np
    from scipy.integrate import solve_ivp

    from holocon.defaults import DEFAULT_ATOL, DEFAULT_RTOL

    p = np.array([9.81, 1.0, 1.0])  # g, m1, l1: the values of systems/pendulum.yaml
    times = np.linspace(0.0, 10.0, 101)
    started = time.perf_counter()
    finals = []
    for mu, x in runs:
        def derivative(t: float, y: np.ndarray, mu: float = mu) -> np.ndarray:
            return np.asarray(function(t, y[:2], y[2:], mu, p), dtype=float).reshape(4)

        y0 = np.array([x, -(1.0 - x * x) ** 0.5, 0.0, 0.0])
        result = solve_ivp(derivative, (0.0, 10.0), y0, method="DOP853", rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL, t_eval=times)
        finals.append(float(result.y[0, -1]))
    return time.perf_counter() - started, finals


def time_cluster(system, workers: int, mus: list[float], angles: list[float]) -> tuple[float, object]:
    import holocon

    started = time.perf_counter()
    frame = holocon.sweep(system, mu=mus, initial={"x1": angles}, scheduler="local", jobs=workers, batch_size=250).runs
    return time.perf_counter() - started, frame


def note(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--runs", type=int, default=10_000)
    parser.add_argument("--loop-runs", type=int, default=200)
    parser.add_argument("--only", choices=("pendulum", "cluster"), default=None, help="Run one of the two comparisons.")
    args = parser.parse_args()

    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    import numpy as np

    from holocon.io.load import load_system

    pendulum = load_system(REPO / "systems" / "pendulum.yaml")
    double = load_system(REPO / "systems" / "double-pendulum.yaml")
    xs, mus = pendulum_values(args.runs)
    runs = len(xs) * len(mus)
    grid = [(mu, x) for mu in mus for x in xs]  # the sweep's run order: mu slowest
    loop_runs = grid[:: max(1, len(grid) // args.loop_runs)][: args.loop_runs]
    function = scipy_rhs()
    side = round(args.runs**0.5)
    double_mus = [float(v) for v in np.linspace(0.0, 0.5, side)]
    angles = [float(v) for v in np.linspace(0.3, 0.9, side)]  # x2 = 1.2 (the file's) needs x1 >= 0.2
    time_sweep(pendulum, xs[:2], mus[:2])  # derive and generate once (the disk cache), as any later sweep would

    timings: dict[str, list[float]] = {"sweep": [], "solve": [], "scipy": [], "cluster1": [], "cluster2": []}
    for _ in range(args.repeats):
        if args.only == "cluster":
            break
        seconds, frame = time_sweep(pendulum, xs, mus)
        timings["sweep"].append(seconds / runs)
        note(f"sweep {seconds:.1f} s")
        seconds, finals = time_solve_loop(pendulum, loop_runs)
        timings["solve"].append(seconds / len(loop_runs))
        note(f"solve loop {seconds:.1f} s")
        index = [grid.index(run) for run in loop_runs]
        agreement = float(np.max(np.abs(frame["x"].to_numpy()[index] - np.array(finals))))
        seconds, scipy_finals = time_scipy_loop(function, loop_runs)
        timings["scipy"].append(seconds / len(loop_runs))
        note(f"scipy loop {seconds:.1f} s")
    for _ in range(args.repeats if args.only != "pendulum" else 0):
        for workers in (1, 2):
            seconds, cluster_frame = time_cluster(double, workers, double_mus, angles)
            timings[f"cluster{workers}"].append(seconds / len(cluster_frame))
            note(f"LocalCluster {workers} worker(s) {seconds:.1f} s")
    result: dict[str, object] = {"runs": runs, "loop_runs": len(loop_runs), "all_repeats": timings}
    if args.only != "pendulum":
        started = time.perf_counter()
        in_process = __import__("holocon").sweep(double, mu=double_mus, initial={"x1": angles}, batch_size=97).runs
        timings["double_in_process"] = [(time.perf_counter() - started) / len(in_process)]
        result["cluster_rows_identical_to_in_process"] = bool(in_process.equals(cluster_frame))
        result["local_2_vs_1_worker"] = statistics.median(timings["cluster1"]) / statistics.median(timings["cluster2"])
    median = {key: statistics.median(values) for key, values in timings.items() if values}
    result["seconds_per_run"] = median
    if args.only != "cluster":
        result.update({
            "sweep_vs_solve_loop": median["solve"] / median["sweep"],
            "sweep_vs_scipy_loop": median["scipy"] / median["sweep"],
            "max_abs_difference_sweep_vs_solve_x_end": agreement,
            "max_abs_difference_sweep_vs_scipy_x_end": float(np.max(np.abs(frame["x"].to_numpy()[index] - np.array(scipy_finals)))),
        })
    print(f"{'pipeline':52} {'ms per run':>11}")
    rows = [
        ("sweep", f"holocon.analysis.sweep, in process ({runs} pendulum runs)"),
        ("solve", f"loop of holocon.numeric.integrate.solve ({len(loop_runs)} runs)"),
        ("scipy", f"loop of solve_ivp on LagrangesMethod rhs ({len(loop_runs)})"),
        ("double_in_process", f"double pendulum, in process ({len(double_mus) * len(angles)})"),
        ("cluster1", "double pendulum, LocalCluster 1 worker"),
        ("cluster2", "double pendulum, LocalCluster 2 workers"),
    ]
    for key, label in rows:
        if key in median:
            print(f"{label:52} {1e3 * median[key]:11.3f}")
    for key in ("sweep_vs_solve_loop", "sweep_vs_scipy_loop", "local_2_vs_1_worker", "cluster_rows_identical_to_in_process"):
        if key in result:
            print(f"{key}: {result[key]}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
