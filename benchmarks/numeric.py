"""The numerical engine at scale (issue 13): linear-algebra layouts, chain scaling, cached solves, shipped systems.

    python benchmarks/numeric.py --part layouts                  # time per accelerations() call, n = 2..100
    python benchmarks/numeric.py --part scaling --runs 5         # cached solve of chain-10/40/100, whole process
    python benchmarks/numeric.py --part scaling --sizes 10,100 --baseline HEAD   # the same, this tree against HEAD
    python benchmarks/numeric.py --part evaluation --sizes 10,100 --baseline HEAD   # per evaluation and integration, in process
    python benchmarks/numeric.py --part cached --runs 5          # cached 8-chain solve vs LagrangesMethod pipeline
    python benchmarks/numeric.py --part shipped --runs 5 --baseline REV   # shipped systems: this tree vs REV
    python benchmarks/numeric.py --part all --busy               # everything, with and without a busy core

Whole-process numbers use benchmarks/run.py's harness: commands interleaved round by round, a warm-up
round first (it also fills the scratch cache, so every counted holocon run is a cached solve), medians.
`--busy` repeats each part while a second process keeps one core busy (`python -c "while True: pass"`,
started and stopped by this script). Peak memory and CPU time are the child's (os.wait4); the whole-process
numbers are run with OMP_NUM_THREADS=OPENBLAS_NUM_THREADS=1.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

from chain import chain_yaml
from lagrange import chain_residual
from run import PYTHON, WARMUP, compare, machine


def run_process(command: Sequence[str], env: dict[str, str]) -> tuple[float, str, float, float]:
    """Wall time, stdout, peak resident memory (MiB) and CPU time (user + system, s) of one process (os.wait4)."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        started = time.perf_counter()
        process = subprocess.Popen(list(command), stdout=out, stderr=err, env=env, cwd=REPO)
        _, status, usage = os.wait4(process.pid, 0)
        elapsed = time.perf_counter() - started
        process.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        if process.returncode != 0:
            raise RuntimeError(f"{' '.join(command)} failed ({process.returncode}):\n{err.read().decode().strip()[-2000:]}")
        return elapsed, out.read().decode(), usage.ru_maxrss / 1024, usage.ru_utime + usage.ru_stime


def interleaved(commands: dict[str, Sequence[str]], runs: int, env: dict[str, str]) -> dict[str, list[tuple[float, str, float]]]:
    """run.compare's round-robin, each process measured with its peak memory too."""
    return compare(commands, runs, env, measure=run_process)


def median(samples: list[tuple[float, str, float, float]]) -> float:
    return statistics.median(sample[0] for sample in samples)


def median_cpu(samples: list[tuple[float, str, float, float]]) -> float:
    return statistics.median(sample[3] for sample in samples)


@contextmanager
def busy_core(active: bool) -> Iterator[None]:
    """A second process spinning on one core while the block runs (when active)."""
    if not active:
        yield
        return
    spinner = subprocess.Popen([PYTHON, "-c", "while True: pass"])
    try:
        time.sleep(0.5)
        yield
    finally:
        spinner.kill()
        spinner.wait()


def chain_file(directory: Path, n: int) -> Path:
    path = directory / f"chain-{n}.yaml"
    if not path.exists():
        path.write_text(chain_yaml(n), encoding="utf-8")
    return path


def solve_command(path: Path, *extra: str) -> list[str]:
    return [PYTHON, "-m", "holocon", "solve", str(path), "--quiet", "--format", "json", *extra]


def residual_of(output: str, n: int) -> float:
    """The reported residual and the one recomputed from the samples: the larger."""
    import numpy as np

    document = json.loads(output)
    samples = document["samples"]
    positions = np.array([samples[f"{axis}{i}"] for i in range(1, n + 1) for axis in ("x", "y")])
    return max(float(document["diagnostics"]["max_constraint_residual"]), chain_residual(n, positions))


# ------------------------------------------------------------------------------------------------ parts


def part_layouts(sizes: Sequence[int], directory: Path, env: dict[str, str]) -> list[str]:
    """Time per accelerations() call of each layout (in-process, generated code from the cache), medians of
    interleaved batches, with BLAS limited to one thread as in the integration; and dense with default threads."""
    script = r'''
import json, statistics, sys, time
import numpy as np
from holocon.numeric.cached import numeric_model
from holocon.io.load import load_system
from holocon.numeric.model import model_from_code
from holocon.numeric.integrate import single_threaded_blas
path, rounds = sys.argv[1], int(sys.argv[2])
system = load_system(path)
base = numeric_model(system, True)
layouts = ["dense", "schur", "banded"]
models = {}
for layout in layouts:
    try:
        models[layout] = model_from_code(base.code, system, layout)
    except ValueError:
        pass
rng = np.random.default_rng(1)
q = rng.uniform(-1, 1, base.n); qd = rng.uniform(-1, 1, base.n)
p = np.array([v for v in [p.value for p in system.parameters]], dtype=float)
reference = models["dense"].accelerations(0.0, q, qd, 0.1, p)
timings = {name: [] for name in [*models, "dense, BLAS threads"]}
def batch(model, calls=200):
    start = time.perf_counter()
    for _ in range(calls):
        model.accelerations(0.0, q, qd, 0.1, p)
    return (time.perf_counter() - start) / calls
for _ in range(rounds):
    timings["dense, BLAS threads"].append(batch(models["dense"]))
    with single_threaded_blas():
        for name, model in models.items():
            timings[name].append(batch(model))
agree = max(float(np.abs(m.accelerations(0.0, q, qd, 0.1, p)[0] - reference[0]).max()) for m in models.values())
auto = model_from_code(base.code, system).layout
print(json.dumps({"n": base.n, "m": base.m, "auto": auto, "agree": agree,
                  "us": {k: 1e6 * statistics.median(v) for k, v in timings.items()}}))
'''
    lines = [
        "| links | n + m | dense (us) | dense, default BLAS threads (us) | schur (us) | banded (us) | auto picks | max difference |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for links in sizes:
        path = chain_file(directory, links)
        done = subprocess.run([PYTHON, "-c", script, str(path), "7"], capture_output=True, text=True, env=env, cwd=REPO, check=False)
        if done.returncode != 0:
            lines.append(f"| {links} | FAILED: {done.stderr.strip().splitlines()[-1][:100]} |")
            continue
        data = json.loads(done.stdout.strip().splitlines()[-1])
        us = data["us"]
        cell = lambda key, us=us: f"{us[key]:.0f}" if key in us else "-"
        lines.append(
            f"| {links} | {data['n'] + data['m']} | {cell('dense')} | {cell('dense, BLAS threads')} | {cell('schur')} | {cell('banded')}"
            f" | {data['auto']} | {data['agree']:.1e} |"
        )
        print(lines[-1], file=sys.stderr, flush=True)
    return lines


def part_scaling(sizes: Sequence[int], runs: int, directory: Path, env: dict[str, str], baseline: str | None = None) -> list[str]:
    """Cached solves of the n-chain over [0, 10] with the defaults, whole process, interleaved (with `baseline`: that git
    revision's tree too, in the same rounds, each tree with its own cache)."""
    trees = {"this tree": env, **({f"{baseline}": baseline_env(baseline, directory, env)} if baseline else {})}
    commands = {f"{tree}|{n}": (solve_command(chain_file(directory, n)), tree_env) for tree, tree_env in trees.items() for n in sizes}
    results: dict[str, list] = {name: [] for name in commands}
    for round_ in range(runs + WARMUP):
        for name, (command, tree_env) in commands.items():
            outcome = run_process(command, tree_env)
            if round_ >= WARMUP:
                results[name].append(outcome)
    lines = [
        (f"| tree | chain | coordinates + constraints | wall (s) | / chain-{sizes[0]} | CPU (s) | / chain-{sizes[0]} | rhs evaluations"
         " | steps | layout | max residual | peak memory (MiB) |"),
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for tree in trees:
        first = results[f"{tree}|{sizes[0]}"]
        for n in sizes:
            samples = results[f"{tree}|{n}"]
            output = samples[-1][1]
            diagnostics = json.loads(output)["diagnostics"]
            memory = statistics.median(s[2] for s in samples)
            lines.append(
                f"| {tree} | {n} | {3 * n} | {median(samples):.2f} | {median(samples) / median(first):.2f} | {median_cpu(samples):.2f}"
                f" | {median_cpu(samples) / median_cpu(first):.2f} | {diagnostics['rhs_evaluations']} | {diagnostics['steps']}"
                f" | {diagnostics['linear_algebra']} | {residual_of(output, n):.1e} | {memory:.0f} |"
            )
    return lines


EVALUATION_SCRIPT = r'''
import json, sys, time
import numpy as np
import scipy.integrate  # imported by the first solve: 0.7 s that is start-up, not integration
from holocon.numeric.cached import cached_model
from holocon.numeric.integrate import single_threaded_blas, solve
path, calls = sys.argv[1], int(sys.argv[2])
model = cached_model(path)
p = [float(parameter.value) for parameter in model.info.parameters]
y = np.random.default_rng(1).uniform(-1, 1, 2 * model.n)
evaluate, solve_values = model.evaluator(0.1, p), model._solver.solve
with single_threaded_blas():
    values = evaluate(0.0, y)
    started = time.process_time()
    for _ in range(calls):
        evaluate(0.0, y)
    evaluation = (time.process_time() - started) / calls
    started = time.process_time()
    for _ in range(calls):
        solve_values(values)
    linear = (time.process_time() - started) / calls
started, wall = time.process_time(), time.perf_counter()
solution = solve(model.info, model=model, method="numeric", use_cache=True)
print(json.dumps({"evaluate_us": 1e6 * evaluation, "solve_us": 1e6 * linear, "integration_cpu": time.process_time() - started,
                  "integration_wall": time.perf_counter() - wall, "evaluations": solution.diagnostics["rhs_evaluations"]}))
'''


def part_evaluation(sizes: Sequence[int], runs: int, directory: Path, env: dict[str, str], baseline: str | None) -> list[str]:
    """In process, CPU time: one dynamics evaluation and one linear solve of the cached n-chain model (the integrator's
    two calls per evaluation), and the whole integration of a solve without start-up; this tree against `baseline`,
    processes interleaved round by round, medians."""
    trees = {"this tree": env, **({f"{baseline}": baseline_env(baseline, directory, env)} if baseline else {})}
    results: dict[tuple[str, int], list[dict]] = {(tree, n): [] for tree in trees for n in sizes}
    for tree, tree_env in trees.items():  # fill each tree's cache
        for n in sizes:
            run_process(solve_command(chain_file(directory, n), "--t-end", "0.01"), tree_env)
    for _ in range(runs):
        for n in sizes:
            for tree, tree_env in trees.items():
                _, out, _, _ = run_process([PYTHON, "-c", EVALUATION_SCRIPT, str(chain_file(directory, n)), "2000"], tree_env)
                results[(tree, n)].append(json.loads(out.strip().splitlines()[-1]))
    lines = ["| tree | chain | evaluate (us CPU) | solve (us CPU) | integration CPU (s) | integration wall (s) | evaluations | CPU per evaluation, all in (us) |",
             "|---|---|---|---|---|---|---|---|"]
    for tree in trees:
        for n in sizes:
            rows = results[(tree, n)]
            middle = {key: statistics.median(row[key] for row in rows) for key in rows[0]}
            lines.append(f"| {tree} | {n} | {middle['evaluate_us']:.1f} | {middle['solve_us']:.1f} | {middle['integration_cpu']:.2f}"
                         f" | {middle['integration_wall']:.2f} | {middle['evaluations']:.0f} | {1e6 * middle['integration_cpu'] / middle['evaluations']:.1f} |")
    return lines


def baseline_env(baseline: str, directory: Path, env: dict[str, str]) -> dict[str, str]:
    """The environment that runs holocon from a `git archive` of `baseline` (extracted once into the scratch directory)."""
    old = directory / "baseline"
    if not old.exists():
        old.mkdir()
        archive = subprocess.run(["git", "archive", baseline, "src", "cli", "systems"], capture_output=True, cwd=REPO, check=True)
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive.stdout, check=True)
        # the installed package maps holocon.cli onto cli/; give the old tree the same layout on its path
        (old / "src" / "holocon" / "cli").symlink_to(old / "cli")
        (old / "src" / "holocon" / "systems").exists() or (old / "src" / "holocon" / "systems").symlink_to(old / "systems")
    return {**env, "PYTHONPATH": str(old / "src"), "HOLOCON_CACHE_DIR": str(directory / "baseline-cache")}


def part_cached(runs: int, directory: Path, env: dict[str, str]) -> list[str]:
    """Cached 8-chain solve (numeric, the reference's tolerances) vs the LagrangesMethod + lambdify + solve_ivp script."""
    path = chain_file(directory, 8)
    tolerances = ["--rtol", "1e-09", "--atol", "1e-09", "--method", "numeric"]
    # CSV: the JSON renderer (holocon.render.json) imports sympy for derivations, the table and CSV do not
    csv = [*solve_command(path, *tolerances)[:-2], "--format", "csv"]
    commands = {"holocon": csv, "holocon-json": solve_command(path, *tolerances),
                "reference": [PYTHON, str(HERE / "lagrange.py"), "solve", "8"]}
    results = interleaved(commands, runs, env)
    mine, theirs, as_json = median(results["holocon"]), median(results["reference"]), median(results["holocon-json"])
    reference = json.loads(results["reference"][-1][1])
    importtime = subprocess.run([PYTHON, "-X", "importtime", *csv[1:]], capture_output=True, text=True, env=env, cwd=REPO,
                                check=False)
    modules = [line.rsplit("|", 1)[-1].strip() for line in importtime.stderr.splitlines() if line.startswith("import time:")]
    sympy_modules = [name for name in modules if name.split(".")[0] == "sympy"]
    return [
        "| command | median (s) | ratio | max residual |",
        "|---|---|---|---|",
        f"| holocon solve chain-8 (cached, --format csv) | {mine:.2f} | {mine / theirs:.2f} | {residual_of(results['holocon-json'][-1][1], 8):.1e} |",
        f"| holocon solve chain-8 (cached, --format json) | {as_json:.2f} | {as_json / theirs:.2f} | |",
        f"| LagrangesMethod + lambdify(cse) + solve_ivp | {theirs:.2f} | 1.00 | {reference['max_constraint_residual']:.1e} |",
        "",
        f"`python -X importtime -m holocon solve chain-8.yaml ... --format csv` (cached): {len(modules)} modules, sympy modules: {len(sympy_modules)}",
    ]


SHIPPED = ("disk", "pendulum", "double-pendulum", "spherical", "spinning-hoop", "cone", "drag-pendulum", "shaken-pendulum", "yoyo")


def part_shipped(runs: int, baseline: str | None, directory: Path, env: dict[str, str]) -> list[str]:
    """Cached solves of shipped systems with the defaults: this tree against a checkout of `baseline` (git rev)."""
    lines = ["| system | this tree (s) | baseline (s) | ratio | method |", "|---|---|---|---|---|"]
    old_env = baseline_env(baseline, directory, env) if baseline else None
    for name in SHIPPED:
        command = [PYTHON, "-m", "holocon", "solve", name, "--quiet", "--format", "json"]
        if old_env is None:
            results = interleaved({"new": command}, runs, env)
            lines.append(f"| {name} | {median(results['new']):.2f} | | | |")
            continue
        results: dict[str, list] = {"new": [], "old": []}
        for round_ in range(runs + WARMUP):
            for key, environment in (("new", env), ("old", old_env)):
                outcome = run_process(command, environment)
                if round_ >= WARMUP:
                    results[key].append(outcome)
        new, old_time = median(results["new"]), median(results["old"])
        method = json.loads(results["new"][-1][1])["diagnostics"]["method"]
        lines.append(f"| {name} | {new:.2f} | {old_time:.2f} | {new / old_time:.2f} | {method} |")
        print(lines[-1], file=sys.stderr, flush=True)
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("all", "layouts", "scaling", "evaluation", "cached", "shipped"), default="all")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--sizes", default="10,40,100", help="chain sizes for --part scaling")
    parser.add_argument("--layout-sizes", default="2,4,6,8,10,12,15,20,30,40,60,100")
    parser.add_argument("--baseline", default=None, help="git revision to compare the shipped systems against")
    parser.add_argument("--busy", action="store_true", help="also run each part with one core kept busy")
    parser.add_argument("--memory", action="store_true", help="accepted for older command lines: peak memory is always measured now")
    parser.add_argument("--cache-dir", default=None, help="a scratch cache to reuse between invocations (default: a new one)")
    arguments = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        directory = Path(arguments.cache_dir or scratch)
        directory.mkdir(parents=True, exist_ok=True)
        env = {**{k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}, "HOLOCON_CACHE_DIR": str(directory / "cache"),
               "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        out: list[str] = []
        for busy in (False, True) if arguments.busy else (False,):
            condition = "one core kept busy by a second process" if busy else "no extra load from this benchmark"
            with busy_core(busy):
                if arguments.part in ("all", "layouts"):
                    sizes = [int(s) for s in arguments.layout_sizes.split(",")]
                    out += [f"### accelerations() per call, n-chain ({condition})", "", *part_layouts(sizes, directory, env), ""]
                if arguments.part in ("all", "scaling"):
                    sizes = [int(s) for s in arguments.sizes.split(",")]
                    out += [f"### cached solve of the n-chain over [0, 10], defaults ({condition}; {arguments.runs} runs)", "",
                            *part_scaling(sizes, arguments.runs, directory, env, arguments.baseline), ""]
                if arguments.part in ("all", "evaluation"):
                    sizes = [int(s) for s in arguments.sizes.split(",")]
                    out += [f"### one evaluation and one solve of the n-chain, and its integration, in process ({condition}; {arguments.runs} runs)",
                            "", *part_evaluation(sizes, arguments.runs, directory, env, arguments.baseline), ""]
                if arguments.part in ("all", "cached"):
                    out += [f"### cached 8-chain solve against the LagrangesMethod pipeline ({condition}; {arguments.runs} runs)", "",
                            *part_cached(arguments.runs, directory, env), ""]
                if arguments.part in ("all", "shipped"):
                    out += [f"### shipped systems, cached solve with the defaults ({condition}; {arguments.runs} runs)", "",
                            *part_shipped(arguments.runs, arguments.baseline, directory, env), ""]
            print("\n".join(out[-40:]), file=sys.stderr, flush=True)
        out.append(f"machine: {machine()}")
    print("\n".join(out))


if __name__ == "__main__":
    main()
