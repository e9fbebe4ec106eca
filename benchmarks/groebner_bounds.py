"""CPU seconds of the lex and grevlex Groebner bases of a few driven constraint sets (the bounds of trig_reduction).

    python benchmarks/groebner_bounds.py [--seconds 120]

Each basis runs in a fresh interpreter under a CPU limit (RLIMIT_CPU); "> limit" where it did not end.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys

CHILD = r"""
import sys, time, sympy
x1, y1, x2, y2, x3, y3, z1, s1, c1, s2, c2, a, l1, l2, l3 = sympy.symbols("x1 y1 x2 y2 x3 y3 z1 s1 c1 s2 c2 a l1 l2 l3")
cases = {
    "hoop bead (sphere + turning plane)": ([x1**2 + y1**2 + z1**2 - l1**2, x1*s1 - y1*c1, s1**2 + c1**2 - 1], (x1, y1, z1, s1, c1)),
    "pivot-driven double pendulum (2 rods, 1 pair)": ([(x1 - a*c1)**2 + (y1 - a*s1)**2 - l1**2, (x2 - x1)**2 + (y2 - y1)**2 - l2**2, s1**2 + c1**2 - 1], (x1, y1, x2, y2, s1, c1)),
    "pivot-driven triple pendulum (3 rods, 1 pair)": ([(x1 - a*c1)**2 + (y1 - a*s1)**2 - l1**2, (x2 - x1)**2 + (y2 - y1)**2 - l2**2, (x3 - x2)**2 + (y3 - y2)**2 - l3**2, s1**2 + c1**2 - 1], (x1, y1, x2, y2, x3, y3, s1, c1)),
    "two turning planes, 2 rods, 2 pairs": ([x1*s1 - y1*c1, x2*s2 - y2*c2, (x2 - x1)**2 + (y2 - y1)**2 - l2**2, x1**2 + y1**2 - l1**2, s1**2 + c1**2 - 1, s2**2 + c2**2 - 1], (x1, y1, x2, y2, s1, c1, s2, c2)),
}
polys, gens = cases[sys.argv[1]]
start = time.process_time()
sympy.groebner(polys, *gens, order=sys.argv[2])
print(f"{time.process_time() - start:.3f}")
"""
NAMES = ("hoop bead (sphere + turning plane)", "pivot-driven double pendulum (2 rods, 1 pair)",
         "pivot-driven triple pendulum (3 rods, 1 pair)", "two turning planes, 2 rods, 2 pairs")


def timed(name: str, order: str, seconds: int) -> str:
    """One basis's CPU seconds in a fresh interpreter, or "> seconds" where the limit ended it."""
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_CPU, (seconds, seconds + 1))
    done = subprocess.run([sys.executable, "-c", CHILD, name, order], capture_output=True, text=True, preexec_fn=limit,
                          env={**os.environ}, check=False)
    return done.stdout.strip() if done.returncode == 0 else f"> {seconds}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=120)
    options = parser.parse_args()
    print("| positions | lex CPU s | grevlex CPU s |")
    print("|---|---|---|")
    for name in NAMES:
        print(f"| {name} | {timed(name, 'lex', options.seconds)} | {timed(name, 'grevlex', options.seconds)} |", flush=True)


if __name__ == "__main__":
    main()
