"""Operation counts of every derivation's printed results, this checkout against an earlier revision.

    python benchmarks/opcounts.py [--base DIR] [FILES...]

For each system file (default: systems/*.yaml and benchmarks/systems/*.yaml) it derives in a fresh interpreter
with this checkout's holocon and, with --base, with the holocon of another checkout (a `git worktree add DIR
HEAD`), and prints the operation counts (holocon.symbolic.calculus.operation_count, equal to sympy.count_ops) of
the accelerations, multipliers, constraint forces and mu -> 0 limits as stored (expanded) and as printed (through
the file's definitions where that is shorter); a file whose stored or printed count grew is listed at the end. It also builds the plain hand derivation of the rotating ellipse with sympy
alone: Lagrange with one multiplier, the constraint differentiated twice, the linear system solved by LU,
nothing simplified.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

# Run in the child interpreter: one file's counts as JSON (the holocon imported is the one on its sys.path).
CHILD = r"""
import json, sys
from holocon.io.load import load_system
from holocon.symbolic.calculus import operation_count
from holocon.symbolic.derive import derive
path = sys.argv[1]
try:
    derivation = derive(load_system(path))
except Exception as error:
    print(json.dumps({"error": f"{type(error).__name__}: {error}"[:200]}))
    raise SystemExit(0)
shorter = getattr(derivation, "abbreviated", {})
system, limit = derivation.system, derivation.mu_zero
groups = {"accelerations": derivation.accelerations, "multipliers": derivation.multipliers,
          "constraint_forces": derivation.constraint_forces, "mu_zero": (*limit.accelerations, *limit.multipliers)}
names = {"accelerations": system.coordinate_names, "multipliers": system.multiplier_names,
         "constraint_forces": system.coordinate_names,
         "mu_zero": [f"accelerations.{q}" for q in system.coordinate_names][:len(limit.accelerations)]
         + [f"multipliers.{k}" for k in system.multiplier_names][:len(limit.multipliers)]}
result = {"form": derivation.form}
for group, values in groups.items():
    result[group] = sum(operation_count(value) for value in values)
    result[group + "_printed"] = sum(operation_count(shorter.get(f"{group}.{name}", value)) for name, value in zip(names[group], values))
print(json.dumps(result))
"""


def counts(checkout: Path, path: Path) -> dict:
    """One file's counts, derived by the holocon of a checkout (its src/ first on the path)."""
    environment = {**os.environ, "PYTHONPATH": str(checkout / "src")}
    done = subprocess.run([sys.executable, "-c", CHILD, str(path)], capture_output=True, text=True, env=environment,
                          timeout=900, check=False)
    if done.returncode != 0 or not done.stdout.strip():
        return {"error": (done.stderr.strip().splitlines() or ["no output"])[-1][:200]}
    return json.loads(done.stdout.strip().splitlines()[-1])


def hand_count() -> int:
    """The plain hand derivation of the rotating ellipse: accelerations plus multiplier, in operations."""
    import sympy as sp

    t, mu, m, a, b, w, g = sp.symbols("t mu m a b w g", real=True)
    x, y = sp.Function("x")(t), sp.Function("y")(t)
    lam = sp.Symbol("lambda_1")
    u = x * sp.cos(w * t) + y * sp.sin(w * t)
    v = -x * sp.sin(w * t) + y * sp.cos(w * t)
    f = u**2 / a**2 + v**2 / b**2 - 1
    lagrangian = (m * (x.diff(t) ** 2 + y.diff(t) ** 2) / 2 - m * g * y) * sp.exp(mu * t)
    equations = [sp.diff(lagrangian.diff(q.diff(t)), t) - lagrangian.diff(q) - lam * f.diff(q) for q in (x, y)]
    equations.append(f.diff(t, 2))
    unknowns = [x.diff(t, 2), y.diff(t, 2), lam]
    matrix, rhs = sp.linear_eq_to_matrix(equations, unknowns)
    solution = matrix.LUsolve(rhs)
    # in holocon's state symbols, as holocon counts them (a Derivative would count as operations of its own)
    state = {x.diff(t): sp.Symbol("dot(x)", real=True), y.diff(t): sp.Symbol("dot(y)", real=True)}
    plain = {x: sp.Symbol("x", real=True), y: sp.Symbol("y", real=True)}
    return sum(sp.count_ops(value.subs(state).subs(plain)) for value in solution)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, help="another checkout to compare with (e.g. a worktree of HEAD)")
    parser.add_argument("files", nargs="*", type=Path)
    options = parser.parse_args()
    files = options.files or sorted((REPO / "systems").glob("*.yaml")) + sorted((REPO / "benchmarks" / "systems").glob("*.yaml"))
    columns = ("accelerations", "multipliers", "constraint_forces", "mu_zero")
    print("| system | " + " | ".join(f"{c} before (printed) | {c} after (printed)" for c in columns) + " |")
    print("|---|" + "---|---|" * len(columns))
    worse = []
    for path in files:
        after = counts(REPO, path)
        before = counts(options.base, path) if options.base else {}
        if "error" in before and path.is_relative_to(REPO) and (options.base / path.relative_to(REPO)).exists():
            # the file may use keys the earlier loader lacks (a new kind of drawing): its own copy there
            before = counts(options.base, options.base / path.relative_to(REPO))
        cells = []
        for column in columns:
            old = before.get(column, "error" if "error" in before else "-")
            printed = before.get(column + "_printed")
            new = f"{after[column]} ({after[column + '_printed']})" if column in after else "error"
            cells += [f"{old} ({printed})" if printed is not None else str(old), new]
            if isinstance(old, int) and column in after and (
                after[column] > old or (printed is not None and after[column + "_printed"] > printed)
            ):
                worse.append(f"{path.stem} {column}")
        print(f"| {path.stem} | " + " | ".join(cells) + " |", flush=True)
    print()
    print(f"rotating ellipse, plain hand derivation (accelerations + multiplier): {hand_count()} operations")
    if worse:
        print("longer than before: " + ", ".join(worse))


if __name__ == "__main__":
    main()
