"""Which form derive gives each system, and the sizes it chooses by (issue 26: the shorter form wins).

    python benchmarks/forms.py            # a Markdown table: every systems/*.yaml and benchmarks/systems/*.yaml

For each file: the operation count of the linear system (M, J, forcing and bias), of the accelerations and
multipliers solved exactly (derive(explicit=True), simplified), their ratio, and the form derive gives by
default (the mass-matrix form where the solved results, as written on the manifold before simplification,
exceed EXPLICIT_MAX_RATIO times the linear system, or where the solve runs past its budget).
"""

from __future__ import annotations

from pathlib import Path

from holocon.io.load import load_system
from holocon.symbolic.calculus import operation_count
from holocon.symbolic.derive import EXPLICIT_MAX_RATIO, derive, linear_operations

REPO = Path(__file__).resolve().parent.parent


def main() -> None:
    """Print the table."""
    print(f"| system | linear system | solved (simplified) | ratio | default form (bound {EXPLICIT_MAX_RATIO} x) |")
    print("|---|---|---|---|---|")
    for path in [*sorted((REPO / "systems").glob("*.yaml")), *sorted((REPO / "benchmarks" / "systems").glob("*.yaml"))]:
        system = load_system(str(path))
        chosen = derive(system)
        solved = derive(system, explicit=True)
        linear = linear_operations(solved)
        size = sum(operation_count(value) for value in (*solved.accelerations, *solved.multipliers))
        print(f"| {path.stem} | {linear} | {size} | {size / max(linear, 1):.1f} | {chosen.form} |", flush=True)


if __name__ == "__main__":
    main()
