"""The n-link pendulum in angle coordinates, as a holocon system file and as the same Lagrangian for
sympy.physics.mechanics.LagrangesMethod, and whole-process timings of both derivations (issue 26).

Rod i makes the angle th_i with the downward vertical; bob i (a point mass m_i at the end of the massless
rod i, of length l_i) sits at x_i = x_(i-1) + l_i sin(th_i), y_i = y_(i-1) - l_i cos(th_i) (y up, bob 0 the
origin), written in the file as `definitions`: n coordinates, no constraints, L = exp(mu t) (T - V).

    python benchmarks/nlink.py yaml 5 > nlink-5.yaml     # the system file of the 5-link pendulum
    python benchmarks/nlink.py lagrange 5                # LagrangesMethod.form_lagranges_equations() alone
    python benchmarks/nlink.py --sizes 3,5,8 --runs 5    # holocon derive FILE --no-cache against it, medians

The timed commands alternate round by round (holocon, reference, holocon, ...); the first round is a
warm-up and is dropped. holocon runs with its default output (text, canonical part included) and
`--no-cache`, in a scratch cache directory.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

MU = 0.1
GRAVITY = 9.81


def masses(n: int) -> tuple[float, ...]:
    """m_i: 1, 1.25, 1.5, 1, ... (not all equal, so no term cancels by symmetry)."""
    return tuple(1.0 + 0.25 * (i % 3) for i in range(n))


def lengths(n: int) -> tuple[float, ...]:
    """l_i: 1, 0.95, 0.9, 0.85, 1, ..."""
    return tuple(1.0 - 0.05 * (i % 4) for i in range(n))


def nlink_yaml(n: int) -> str:
    """The holocon system file of the n-link pendulum in angle coordinates."""
    lines = [
        f"name: nlink-{n}",
        f"title: {n}-link pendulum in angle coordinates",
        "coordinates: [" + ", ".join(f"th{i}" for i in range(1, n + 1)) + "]",
        "parameters:",
        f"  g: {GRAVITY!r}",
    ]
    for i, (mass, length) in enumerate(zip(masses(n), lengths(n)), start=1):
        lines += [f"  m{i}: {mass!r}", f"  l{i}: {length!r}"]
    lines.append(f"mu: {MU!r}")
    lines.append("definitions:")
    for i in range(1, n + 1):
        x_before, y_before = (f"x{i - 1} + ", f"y{i - 1} ") if i > 1 else ("", "")
        lines.append(f"  x{i}: {x_before}l{i}*sin(th{i})")
        lines.append(f"  y{i}: {y_before}- l{i}*cos(th{i})" if i > 1 else f"  y{i}: -l{i}*cos(th{i})")
    lines.append("kinetic: " + " + ".join(f"m{i}*(dot(x{i})**2 + dot(y{i})**2)/2" for i in range(1, n + 1)))
    lines.append("potential: " + " + ".join(f"m{i}*g*y{i}" for i in range(1, n + 1)))
    lines.append("initial:")
    lines += [f"  th{i}: {round(0.3 + 0.15 * (i - 1), 6)!r}" for i in range(1, n + 1)]
    return "\n".join(lines) + "\n"


def lagranges_method(n: int):
    """The same Lagrangian for sympy.physics.mechanics: (LagrangesMethod, angles, time, mu)."""
    import sympy
    from sympy.physics.mechanics import LagrangesMethod, dynamicsymbols

    t = dynamicsymbols._t
    mu, g = sympy.symbols("mu g", real=True)
    m = sympy.symbols(f"m1:{n + 1}", real=True)
    l = sympy.symbols(f"l1:{n + 1}", real=True)
    th = dynamicsymbols(f"th1:{n + 1}")
    x, y, kinetic, potential = sympy.Integer(0), sympy.Integer(0), sympy.Integer(0), sympy.Integer(0)
    for i in range(n):
        x, y = x + l[i] * sympy.sin(th[i]), y - l[i] * sympy.cos(th[i])
        kinetic += m[i] * (x.diff(t) ** 2 + y.diff(t) ** 2) / 2
        potential += m[i] * g * y
    return LagrangesMethod(sympy.exp(mu * t) * (kinetic - potential), list(th)), th, t, mu


def lagrange_seconds(n: int) -> float:
    """In-process seconds of building the Lagrangian and form_lagranges_equations()."""
    started = time.perf_counter()
    method, *_ = lagranges_method(n)
    method.form_lagranges_equations()
    return time.perf_counter() - started


def _timed(command: list[str], env: dict[str, str]) -> float:
    started = time.perf_counter()
    subprocess.run(command, check=True, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - started


def main() -> None:
    """Time holocon derive against LagrangesMethod, alternated, and print a Markdown table of medians."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="3,5,8")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=1)
    arguments = parser.parse_args()
    sizes = [int(size) for size in arguments.sizes.split(",")]
    folder = Path(tempfile.mkdtemp(prefix="holocon-nlink-"))
    env = {key: value for key, value in os.environ.items() if key != "PYTHONDONTWRITEBYTECODE"}
    env.update(HOLOCON_CACHE_DIR=str(folder / "cache"), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    commands = {}
    for n in sizes:
        path = folder / f"nlink-{n}.yaml"
        path.write_text(nlink_yaml(n))
        commands[n] = {
            "holocon": [sys.executable, "-m", "holocon", "derive", str(path), "--no-cache"],
            "LagrangesMethod": [sys.executable, str(Path(__file__).resolve()), "lagrange", str(n)],
        }
    times: dict[tuple[int, str], list[float]] = {(n, name): [] for n in sizes for name in ("holocon", "LagrangesMethod")}
    for round_number in range(arguments.warmup + arguments.runs):
        print(f"round {round_number + 1} of {arguments.warmup + arguments.runs}", file=sys.stderr)
        for n in sizes:
            for name, command in commands[n].items():
                seconds = _timed(command, env)
                if round_number >= arguments.warmup:
                    times[n, name].append(seconds)
    print("| n | holocon derive --no-cache | LagrangesMethod form_lagranges_equations | ratio |")
    print("|---|---|---|---|")
    for n in sizes:
        ours, reference = statistics.median(times[n, "holocon"]), statistics.median(times[n, "LagrangesMethod"])
        print(f"| {n} | {ours:.2f} s | {reference:.2f} s | {ours / reference:.2f} |")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] in ("yaml", "lagrange") and sys.argv[2].isdigit() and int(sys.argv[2]) >= 1:
        n = int(sys.argv[2])
        if sys.argv[1] == "yaml":
            sys.stdout.write(nlink_yaml(n))
        else:
            print(f"{lagrange_seconds(n):.3f}")
    else:
        main()
