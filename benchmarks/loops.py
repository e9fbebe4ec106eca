"""Closed kinematic loops (issue 26 item 3): `holocon derive FILE --no-cache` against `import sympy`, whole processes.

    python benchmarks/loops.py --runs 5                  # the four-bar, the slider-crank, then every systems/*.yaml
    python benchmarks/loops.py --runs 5 --only-loops     # the two loops alone
    python benchmarks/loops.py --base /tmp/head systems/slider-crank.yaml    # also with a `git worktree` of HEAD

The conventions are benchmarks/run.py's (its compare, timed-process and holocon helpers are reused): every
command is a fresh process, the commands are interleaved round by round (import sympy, file 1, file 2, ...),
the first round is a warm-up and is dropped, and the table gives medians and ratios to `import sympy` of the
same run. Besides wall time it gives the children's CPU time (user + sys, from getrusage), which another
process's load inflates less; the target (<= 3 x) is read on wall time, as issue 26 states it.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from run import PYTHON, REPO, SYSTEM_TARGET, _unavailable, compare, holocon, system_files

LOOPS = ("systems/four-bar.yaml", "systems/slider-crank.yaml")
TIMEOUT = 900.0  # seconds per process: a derivation that does not return is reported, not waited for


def measured(command: Sequence[str], env: dict[str, str]) -> tuple[float, str, float]:
    """Wall time, stdout and the child's CPU time (user + sys) of one process; a failure or timeout is a row."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    try:
        done = subprocess.run(list(command), capture_output=True, text=True, env=env, cwd=REPO, check=False, timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        return TIMEOUT, "", float("nan")
    elapsed = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr.strip()}")
    return elapsed, done.stdout, cpu


def files(only_loops: bool) -> list[str]:
    """The two loops first, then every other system file run.py benchmarks."""
    others = [str(path.relative_to(REPO)) for path in system_files() if str(path.relative_to(REPO)) not in LOOPS]
    return list(LOOPS) + ([] if only_loops else others)


def table(runs: int, env: dict[str, str], only_loops: bool, base: Path | None = None, chosen: Sequence[str] = ()) -> list[str]:
    """Markdown rows: median wall and CPU seconds, their ratios to import sympy, the form and parts given up.

    base: another checkout (a `git worktree` of HEAD), whose holocon (its src/ first on the path) runs each file
    too, interleaved with this checkout's; chosen: these files instead of the default list.
    """
    commands = {"import sympy": [PYTHON, "-c", "import sympy"]}
    for name in chosen or files(only_loops):
        if base is not None:
            commands[f"{name} (base)"] = ["env", f"PYTHONPATH={base / 'src'}", *holocon("derive", name, "--format", "json")]
        commands[name] = holocon("derive", name, "--format", "json")
    results = compare(commands, runs, env, measure=measured)
    floor_wall = statistics.median(sample[0] for sample in results["import sympy"])
    floor_cpu = statistics.median(sample[2] for sample in results["import sympy"])
    lines = [
        f"| file | wall (s) | / import sympy | <= {SYSTEM_TARGET:g}? | CPU (s) | CPU / import sympy | parts past their bound |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, samples in results.items():
        wall = statistics.median(sample[0] for sample in samples)
        cpu = statistics.median(sample[2] for sample in samples)
        if name == "import sympy":
            lines.append(f"| {name} | {wall:.3f} | 1.00 | | {cpu:.3f} | 1.00 | |")
            continue
        output = samples[-1][1]
        given_up = (", ".join(_unavailable(output)) or "none") if output else f"timed out after {TIMEOUT:g} s"
        verdict = "yes" if wall / floor_wall <= SYSTEM_TARGET else "no"
        lines.append(
            f"| {name} | {wall:.3f} | {wall / floor_wall:.2f} | {verdict} | {cpu:.3f} | {cpu / floor_cpu:.2f} | {given_up} |"
        )
        print(lines[-1], file=sys.stderr, flush=True)
    return lines


def main() -> None:
    """Print the table (Markdown) with the machine's load before and after."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="counted rounds (after one warm-up round)")
    parser.add_argument("--only-loops", action="store_true", help="the four-bar and the slider-crank only")
    parser.add_argument("--base", type=Path, help="another checkout (e.g. a worktree of HEAD) to run each file with too")
    parser.add_argument("files", nargs="*", help="these system files only")
    arguments = parser.parse_args()
    environment = {key: value for key, value in os.environ.items() if key not in ("PYTHONDONTWRITEBYTECODE",)}
    environment.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg")
    with tempfile.TemporaryDirectory(prefix="holocon-loops-") as scratch:
        environment["HOLOCON_CACHE_DIR"] = scratch
        load = os.getloadavg()[0]
        lines = table(arguments.runs, environment, arguments.only_loops, arguments.base, arguments.files)
        print(f"load average {load:.1f} before, {os.getloadavg()[0]:.1f} after; {arguments.runs} counted rounds\n")
        print("\n".join(lines))


if __name__ == "__main__":
    main()
