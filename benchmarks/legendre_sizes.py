"""Per system file: the sizes that choose the canonical part's Legendre form (canonical._bounded_inverse).

    python benchmarks/legendre_sizes.py systems/*.yaml benchmarks/systems/*.yaml

Prints the size of M and a, of M^-1 [s, -a] (canonical._entries_size), their ratio (the implicit form is given
above canonical.LEGENDRE_MAX_RATIO) and the CPU seconds of the inversion, in-process after derive.
"""

from __future__ import annotations

import resource
import sys
from pathlib import Path

import sympy

from holocon.io.load import load_system
from holocon.symbolic.canonical import _entries_size
from holocon.symbolic.derive import derive, solve_linear_columns
from holocon.symbolic.kinematics import velocity_derivatives


def cpu() -> float:
    """User CPU seconds of this process."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_utime


def main(paths: list[str]) -> None:
    """Print the Markdown table of the files' sizes and ratios."""
    print("| system | n | M and a | M^-1 (s - a) | ratio | inversion CPU (s) |\n|---|---|---|---|---|---|")
    for path in paths:
        derivation = derive(load_system(path))
        system = derivation.system
        first = velocity_derivatives(system.lagrangian0, system.velocities)
        linear = sympy.Matrix([f.xreplace({qd: 0 for qd in system.velocities}) for f in first])
        scaled = sympy.Matrix([sympy.Dummy(f"s_{q.name}") for q in system.coordinates])
        started = cpu()
        homogeneous, free = solve_linear_columns(derivation.mass_matrix, sympy.Matrix.hstack(scaled, -linear))
        seconds = cpu() - started
        given, solved = _entries_size([*derivation.mass_matrix, *linear]), _entries_size([*homogeneous, *free])
        print(f"| {Path(path).stem} | {len(system.coordinates)} | {given} | {solved} | {solved / given:.1f} | {seconds:.3f} |",
              flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
