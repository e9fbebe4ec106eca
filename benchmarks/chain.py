"""The n-link pendulum chain in Cartesian coordinates, as a holocon system file and as the same
system written for sympy.physics.mechanics.LagrangesMethod (the benchmark's reference pipeline).

Bob i sits at (x_i, y_i) (y up), hangs from bob i-1 (bob 0 is the origin) on a massless rod of
length l_i, and has mass m_i: 2n coordinates, n constraints, L = exp(mu t) (T - V).

    python benchmarks/chain.py 6 > chain-6.yaml      # write the system file of the 6-chain
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass

MU = 0.1
GRAVITY = 9.81


@dataclass(frozen=True)
class Chain:
    """Numbers of the n-chain: masses, rod lengths, and a consistent initial state at rest."""

    n: int

    @property
    def masses(self) -> tuple[float, ...]:
        return tuple(1.0 + 0.25 * (i % 3) for i in range(self.n))

    @property
    def lengths(self) -> tuple[float, ...]:
        return tuple(1.0 - 0.05 * (i % 4) for i in range(self.n))

    @property
    def angles(self) -> tuple[float, ...]:
        """Initial angle of each rod from the downward vertical (rad)."""
        return tuple(0.3 + 0.15 * i for i in range(self.n))

    def moving_state(self, rates: Sequence[float]) -> tuple[list[float], list[float]]:
        """(q, qd) on the manifold: bobs at the initial angles, rod i turning at rates[i] (rad/s)."""
        q, qd = [], []
        x = y = vx = vy = 0.0
        for length, angle, rate in zip(self.lengths, self.angles, rates):
            x, y = x + length * math.sin(angle), y - length * math.cos(angle)
            vx, vy = vx + length * math.cos(angle) * rate, vy + length * math.sin(angle) * rate
            q += [x, y]
            qd += [vx, vy]
        return q, qd

    def initial_positions(self) -> list[tuple[float, float]]:
        """(x_i, y_i) of every bob in the initial state, exactly on the constraints."""
        x = y = 0.0
        points = []
        for length, angle in zip(self.lengths, self.angles):
            x, y = x + length * math.sin(angle), y - length * math.cos(angle)
            points.append((x, y))
        return points


def chain_yaml(n: int) -> str:
    """The holocon system file of the n-chain."""
    chain = Chain(n)
    lines = [
        f"name: chain-{n}",
        f"title: {n}-link pendulum chain in Cartesian coordinates",
        "coordinates: [" + ", ".join(f"x{i}, y{i}" for i in range(1, n + 1)) + "]",
        "parameters:",
        f"  g: {GRAVITY!r}",
    ]
    for i, (mass, length) in enumerate(zip(chain.masses, chain.lengths), start=1):
        lines += [f"  m{i}: {mass!r}", f"  l{i}: {length!r}"]
    lines.append(f"mu: {MU!r}")
    lines.append("kinetic: " + " + ".join(f"m{i}*(dot(x{i})**2 + dot(y{i})**2)/2" for i in range(1, n + 1)))
    lines.append("potential: " + " + ".join(f"m{i}*g*y{i}" for i in range(1, n + 1)))
    lines.append("constraints:")
    for i in range(1, n + 1):
        if i == 1:
            lines.append("  - x1**2 + y1**2 = l1**2")
        else:
            lines.append(f"  - (x{i} - x{i - 1})**2 + (y{i} - y{i - 1})**2 = l{i}**2")
    lines.append("initial:")
    for i, (x, y) in enumerate(chain.initial_positions(), start=1):
        lines += [f"  x{i}: {x!r}", f"  y{i}: {y!r}"]
    return "\n".join(lines) + "\n"


def parameter_values(n: int) -> dict[str, float]:
    """Parameter name -> value, as in the system file."""
    chain = Chain(n)
    values = {"g": GRAVITY}
    for i, (mass, length) in enumerate(zip(chain.masses, chain.lengths), start=1):
        values[f"m{i}"], values[f"l{i}"] = mass, length
    return values


def lagranges_method(n: int):
    """The n-chain for sympy.physics.mechanics: (LagrangesMethod, q, qd, time, mu, parameter symbols)."""
    import sympy
    from sympy.physics.mechanics import LagrangesMethod, dynamicsymbols

    t = dynamicsymbols._t
    mu, g = sympy.symbols("mu g", real=True)
    m = sympy.symbols(f"m1:{n + 1}", real=True)
    l = sympy.symbols(f"l1:{n + 1}", real=True)
    x = dynamicsymbols(f"x1:{n + 1}")
    y = dynamicsymbols(f"y1:{n + 1}")
    q = [c for pair in zip(x, y) for c in pair]
    qd = [c.diff(t) for c in q]
    kinetic = sum(m[i] * (x[i].diff(t) ** 2 + y[i].diff(t) ** 2) / 2 for i in range(n))
    potential = sum(m[i] * g * y[i] for i in range(n))
    constraints = [x[0] ** 2 + y[0] ** 2 - l[0] ** 2] + [
        (x[i] - x[i - 1]) ** 2 + (y[i] - y[i - 1]) ** 2 - l[i] ** 2 for i in range(1, n)
    ]
    method = LagrangesMethod(sympy.exp(mu * t) * (kinetic - potential), q, hol_coneqs=constraints)
    return method, q, qd, t, mu, [g, *[s for pair in zip(m, l) for s in pair]]


if __name__ == "__main__":
    if len(sys.argv) != 2 or not sys.argv[1].isdigit() or int(sys.argv[1]) < 1:
        sys.exit("usage: python benchmarks/chain.py N   (N >= 1 links)")
    sys.stdout.write(chain_yaml(int(sys.argv[1])))
