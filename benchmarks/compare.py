"""Whole-process timings of common commands: this checkout against an earlier revision, alternated, medians.

    python benchmarks/compare.py 1c208c8 --runs 5

The earlier revision is checked out with `git worktree` into a temporary folder and run from its source
(PYTHONPATH, with cli/ and systems/ linked in as holocon.cli and holocon.systems, as pyproject.toml installs
them); this checkout runs as installed (`pip install -e .`). Rounds alternate A B A B; the first round is a
warm-up (it also fills each tree's own scratch cache) and is dropped. BLAS runs single-threaded.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
COMMANDS = [
    ("derive disk -f json --no-cache", ["derive", "disk", "-f", "json", "--no-cache"]),
    ("derive double-pendulum -f json --no-cache", ["derive", "double-pendulum", "-f", "json", "--no-cache"]),
    ("derive disk -f json, cached", ["derive", "disk", "-f", "json"]),
    ("solve --mu 0.1, cached", ["solve", "--mu", "0.1"]),
    ("solve double-pendulum --t-end 10, cached", ["solve", "double-pendulum", "--t-end", "10"]),
    ("sweep pendulum, 400 runs, 11 samples", ["sweep", "pendulum", "--mu", "0:0.5:20", "--initial", "x=-0.9:0.9:20", "--samples", "11"]),
]


def checkout(revision: str, folder: Path) -> Path:
    """The source folder of `revision`, checked out under `folder`, importable with PYTHONPATH."""
    tree = folder / "tree"
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(tree), revision], check=True)
    (tree / "src" / "holocon" / "cli").symlink_to(tree / "cli")
    (tree / "src" / "holocon" / "systems").symlink_to(tree / "systems")
    return tree


def main() -> None:
    """Time every command under both trees and print a Markdown table of medians and ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("revision")
    parser.add_argument("--runs", type=int, default=5)
    arguments = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="holocon-compare-"))
    tree = checkout(arguments.revision, folder)
    trees = {arguments.revision: str(tree / "src"), "this checkout": None}
    environment = {key: value for key, value in os.environ.items() if key not in ("PYTHONDONTWRITEBYTECODE", "PYTHONPATH")}
    environment.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg")
    times: dict[tuple[str, str], list[float]] = {(name, label): [] for name in trees for label, _ in COMMANDS}
    try:
        for round_number in range(arguments.runs + 1):
            print(f"round {round_number} of {arguments.runs}", file=sys.stderr)
            for label, command in COMMANDS:
                for name, path in trees.items():
                    env = dict(environment, HOLOCON_CACHE_DIR=str(folder / f"cache-{name.replace(' ', '-')}"))
                    if path is not None:
                        env["PYTHONPATH"] = path
                    start = time.perf_counter()
                    subprocess.run([sys.executable, "-m", "holocon", *command], env=env, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL, check=True)
                    if round_number:
                        times[(name, label)].append(time.perf_counter() - start)
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)], check=False)
        shutil.rmtree(folder, ignore_errors=True)
    names = list(trees)
    print(f"| command | {names[0]} | {names[1]} | ratio |\n|---|---|---|---|")
    for label, _ in COMMANDS:
        before, after = (statistics.median(times[(name, label)]) for name in names)
        print(f"| `{label}` | {before:.3f} s | {after:.3f} s | {after / before:.2f} |")


if __name__ == "__main__":
    main()
