"""holocon against `import sympy` and the sympy.physics.mechanics pipeline, in one run on one machine.

    python benchmarks/run.py                       # everything: disk, derive and solve for n = 1..10
    python benchmarks/run.py --part derive --sizes 1,2,4,6 --runs 3
    python benchmarks/run.py --part systems --runs 3   # every systems/*.yaml and benchmarks/systems/*.yaml

Every measurement is a whole process (python -m holocon ..., python benchmarks/lagrange.py ...), timed
with time.perf_counter around subprocess.run. The compared commands are interleaved round by round
(A B A B ...) so that load from other processes hits both alike; the first round is a warm-up (page
cache, .pyc files) and is not counted. The table gives medians and the ratio holocon / reference.
holocon runs with --no-cache (the derivation cache would otherwise answer every run after the first).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

from chain import chain_yaml
from lagrange import T_END, TOLERANCE, chain_residual

PYTHON = sys.executable


def timed(command: Sequence[str], env: dict[str, str]) -> tuple[float, str]:
    """Wall time of one process and its stdout; a failing process stops the benchmark with its stderr."""
    started = time.perf_counter()
    done = subprocess.run(list(command), capture_output=True, text=True, env=env, cwd=REPO, check=False)
    elapsed = time.perf_counter() - started
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr.strip()}")
    return elapsed, done.stdout


WARMUP = 1  # rounds run first and not counted (page cache, .pyc files, the scratch derivation cache)


def compare(
    commands: dict[str, Sequence[str]], runs: int, env: dict[str, str], measure: Callable[[Sequence[str], dict[str, str]], tuple] = timed
) -> dict[str, list[tuple]]:
    """Run the commands round-robin, WARMUP warm-up rounds + `runs` counted rounds; `measure` times one process."""
    results: dict[str, list[tuple]] = {name: [] for name in commands}
    for round_ in range(runs + WARMUP):
        for name, command in commands.items():
            outcome = measure(command, env)
            if round_ >= WARMUP:
                results[name].append(outcome)
    return results


def median(samples: list[tuple[float, str]]) -> float:
    return statistics.median(elapsed for elapsed, _ in samples)


def holocon(*args: str, cache: bool = False) -> list[str]:
    """`python -m holocon ARGS`, with --no-cache unless `cache` (the cache then lives in the scratch dir)."""
    return [PYTHON, "-m", "holocon", *args, *(("--quiet",) if args[0] == "solve" else ()), *(() if cache else ("--no-cache",))]


def chain_file(directory: Path, n: int) -> Path:
    path = directory / f"chain-{n}.yaml"
    path.write_text(chain_yaml(n), encoding="utf-8")
    return path


def bench_disk(runs: int, env: dict[str, str]) -> list[str]:
    commands = {
        "import sympy": [PYTHON, "-c", "import sympy"],
        "derive (no cache)": holocon("derive", "systems/disk.yaml", "--format", "json"),
        "derive (cached)": holocon("derive", "systems/disk.yaml", "--format", "json", cache=True),
    }
    results = compare(commands, runs, env)
    floor = median(results["import sympy"])
    lines = ["| command | median (s) | / import sympy |", "|---|---|---|"]
    for name, samples in results.items():
        lines.append(f"| {name} | {median(samples):.3f} | {median(samples) / floor:.2f} |")
    return lines


SYSTEM_TARGET = 3.0  # issue 12: every shipped system derives in at most 3 x `import sympy`


def system_files() -> list[Path]:
    """Every shipped system and the benchmark-only rows (issue 12's flywheel pendulum and Atwood machine)."""
    return sorted((REPO / "systems").glob("*.yaml")) + sorted((HERE / "systems").glob("*.yaml"))


def bench_systems(runs: int, env: dict[str, str]) -> list[str]:
    """`holocon derive FILE --format json --no-cache` for every system file, interleaved with `import sympy`."""
    files = system_files()
    commands = {"import sympy": [PYTHON, "-c", "import sympy"]}
    commands.update({str(path.relative_to(REPO)): holocon("derive", str(path.relative_to(REPO)), "--format", "json") for path in files})
    results = compare(commands, runs, env)
    floor = median(results["import sympy"])
    lines = [f"| file | median (s) | / import sympy | <= {SYSTEM_TARGET:g}? | parts past their effort bound |", "|---|---|---|---|---|"]
    for name, samples in results.items():
        ratio = median(samples) / floor
        missing = "" if name == "import sympy" else ", ".join(_unavailable(samples[-1][1])) or "none"
        verdict = "" if name == "import sympy" else ("yes" if ratio <= SYSTEM_TARGET else "no")
        lines.append(f"| {name} | {median(samples):.3f} | {ratio:.2f} | {verdict} | {missing} |")
    return lines


def _unavailable(output: str) -> list[str]:
    """The parts a derivation document gave up at their effort bound, and the mass-matrix form if it fell back to it."""
    document = json.loads(output)
    parts = {key: document[key] for key in ("hamiltonian", "reduced", "energy")}
    if document["reduced"].get("hamiltonian"):
        parts["reduced hamiltonian"] = document["reduced"]["hamiltonian"]
    given_up = [name for name, part in parts.items() if not part.get("available", True) and "effort bound" in part.get("note", "")]
    return given_up + (["accelerations (mass-matrix form)"] if document["form"] == "mass_matrix" else [])


def bench_derive(sizes: Sequence[int], runs: int, env: dict[str, str], directory: Path) -> list[str]:
    lines = [
        "| n | coords | holocon derive (s) | LagrangesMethod form+rhs, process (s) | ratio | LM form+rhs in-process (s) |",
        "|---|---|---|---|---|---|",
    ]
    for n in sizes:
        path = chain_file(directory, n)
        results = compare(
            {"holocon": holocon("derive", str(path), "--format", "json"), "lm": [PYTHON, str(HERE / "lagrange.py"), "derive", str(n)]},
            runs, env,
        )
        inner = statistics.median(json.loads(out)["form_rhs"] for _, out in results["lm"])
        mine, theirs = median(results["holocon"]), median(results["lm"])
        lines.append(f"| {n} | {2 * n} | {mine:.2f} | {theirs:.2f} | {mine / theirs:.2f} | {inner:.2f} |")
        print(lines[-1], file=sys.stderr, flush=True)
    return lines


def bench_solve(sizes: Sequence[int], runs: int, env: dict[str, str], directory: Path) -> list[str]:
    lines = [
        (
            "| n | holocon solve, no cache (s) | LM + lambdify + solve_ivp (s) | ratio | holocon solve, cached derivation (s)"
            " | ratio | holocon max residual | LM max residual |"
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    tolerances = ["--rtol", repr(TOLERANCE), "--atol", repr(TOLERANCE)]
    for n in sizes:
        path = chain_file(directory, n)
        arguments = ("solve", str(path), "--t-end", repr(T_END), *tolerances, "--method", "numeric", "--format", "json")
        commands = {
            "holocon": holocon(*arguments),
            "lm": [PYTHON, str(HERE / "lagrange.py"), "solve", str(n)],
            "cached": holocon(*arguments, cache=True),  # after the warm-up round the scratch cache holds the derivation
        }
        try:
            results = compare(commands, runs, env)
        except RuntimeError as error:
            lines.append(f"| {n} | FAILED: {str(error).splitlines()[-1][:120]} | | | | | | |")
            print(lines[-1], file=sys.stderr, flush=True)
            continue
        mine, theirs, cached = median(results["holocon"]), median(results["lm"]), median(results["cached"])
        residual = max(_holocon_residual(results[name][-1][1], n) for name in ("holocon", "cached"))
        theirs_residual = json.loads(results["lm"][-1][1])["max_constraint_residual"]
        lines.append(
            f"| {n} | {mine:.2f} | {theirs:.2f} | {mine / theirs:.2f} | {cached:.2f} | {cached / theirs:.2f} | {residual:.1e}"
            f" | {theirs_residual:.1e} |"
        )
        print(lines[-1], file=sys.stderr, flush=True)
    return lines


def _holocon_residual(output: str, n: int) -> float:
    """The reported residual, and the one recomputed from the samples: the larger of the two."""
    import numpy as np

    document = json.loads(output)
    samples = document["samples"]
    positions = np.array([samples[f"{axis}{i}"] for i in range(1, n + 1) for axis in ("x", "y")])
    return max(float(document["diagnostics"]["max_constraint_residual"]), chain_residual(n, positions))


def growth(lines: list[str], column: int) -> str:
    """Least-squares exponent k of time ~ n^k over the rows of a table."""
    points = []
    for line in lines[2:]:
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        try:
            points.append((math.log(int(cells[0])), math.log(float(cells[column]))))
        except ValueError:
            continue
    if len(points) < 2:
        return "n/a"
    mean_x = statistics.fmean(x for x, _ in points)
    mean_y = statistics.fmean(y for _, y in points)
    slope = sum((x - mean_x) * (y - mean_y) for x, y in points) / sum((x - mean_x) ** 2 for x, _ in points)
    return f"{slope:.2f}"


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import sympy

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (
        f"{cpu}, {os.cpu_count()} cores, load average {load:.1f} at the end, Python {platform.python_version()},"
        f" sympy {sympy.__version__}, {platform.system()} {platform.release()}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("all", "disk", "derive", "solve", "systems"), default="all")
    parser.add_argument("--sizes", default="1,2,3,4,5,6,7,8,9,10", help="chain sizes n, comma-separated")
    parser.add_argument("--runs", type=int, default=5, help="counted runs per command (after the warm-up)")
    parser.add_argument("--warmup", type=int, default=WARMUP, help="uncounted warm-up rounds before them")
    arguments = parser.parse_args()
    globals()["WARMUP"] = arguments.warmup
    sizes = [int(size) for size in arguments.sizes.split(",")]
    with tempfile.TemporaryDirectory() as scratch:
        directory = Path(scratch)
        # PYTHONDONTWRITEBYTECODE (set on some CI and sandbox machines) would recompile holocon's modules in every
        # process (~50 ms each) while sympy's installed .pyc files load: users' installs have .pyc files.
        env = {**{k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}, "HOLOCON_CACHE_DIR": str(directory / "cache")}
        out = [f"runs: {arguments.runs} counted + {arguments.warmup} warm-up per command, interleaved; medians", ""]
        if arguments.part in ("all", "disk"):
            out += ["### derive of the disk, whole process", "", *bench_disk(arguments.runs, env), ""]
        if arguments.part in ("all", "systems"):
            out += ["### derive of every system file, whole process, `--format json --no-cache`", "", *bench_systems(arguments.runs, env), ""]
        if arguments.part in ("all", "derive"):
            table = bench_derive(sizes, arguments.runs, env, directory)
            out += ["### derive of the n-chain (2n coordinates, n constraints)", "", *table, ""]
            out += [f"growth exponent (time ~ n^k, least squares): holocon {growth(table, 2)}, LagrangesMethod {growth(table, 3)}", ""]
        if arguments.part in ("all", "solve"):
            table = bench_solve(sizes, arguments.runs, env, directory)
            out += [f"### solve of the n-chain over [0, {T_END:g}], rtol = atol = {TOLERANCE:g}", "", *table, ""]
            out += [f"growth exponent: holocon {growth(table, 1)}, reference {growth(table, 2)}", ""]
        out.append(f"machine: {machine()}")
    print("\n".join(out))


if __name__ == "__main__":
    main()
