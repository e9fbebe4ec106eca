"""The canonical part follows the sizes of what it forms (issue 26): the implicit Legendre form where M^-1 would be
large or its exact inversion runs past its CPU budget, and the constraint power formed without expanding the
solved multipliers.

Checked at random numeric states against independent routes: H = sum p dot(q) - L and dot(p) = dL/dq (Euler-Lagrange,
no forces or constraints) from the file's Lagrangian differentiated here, and the constraint power
-exp(-mu t) sum lambda_k df_k/dt from derive's multipliers.
"""

from __future__ import annotations

import random

import sympy
from helpers import SYSTEMS_DIR

from holocon.io.load import load_system, load_system_text
from holocon.symbolic import canonical as C
from holocon.symbolic.derive import derive

# Three links in angle coordinates, positions as definitions, unequal masses and rods: derive's accelerations are
# explicit (the 3 x 3 solve is small), while M^-1 is 18 x the size of M.
THREE_LINK = """\
name: three-link
coordinates: [th1, th2, th3]
parameters: {g: 9.81, m1: 1.0, l1: 1.0, m2: 1.25, l2: 0.95, m3: 1.5, l3: 0.9}
mu: 0.1
definitions:
  x1: l1*sin(th1)
  y1: -l1*cos(th1)
  x2: x1 + l2*sin(th2)
  y2: y1 - l2*cos(th2)
  x3: x2 + l3*sin(th3)
  y3: y2 - l3*cos(th3)
kinetic: m1*(dot(x1)**2 + dot(y1)**2)/2 + m2*(dot(x2)**2 + dot(y2)**2)/2 + m3*(dot(x3)**2 + dot(y3)**2)/2
potential: m1*g*y1 + m2*g*y2 + m3*g*y3
initial: {th1: 0.3, th2: -0.2, th3: 0.5}
"""


def _point(system, seed: int) -> dict[sympy.Symbol, sympy.Float]:
    """Random numbers for the parameters, mu, t, the coordinates and the velocities."""
    rng = random.Random(seed)
    values = {p.symbol: sympy.Float(p.value) for p in system.parameters}
    values[system.mu] = sympy.Float(0.1)
    values[system.time] = sympy.Float(rng.uniform(0.1, 2.0))
    for symbol in (*system.coordinates, *system.velocities):
        values[symbol] = sympy.Float(rng.uniform(-1.0, 1.0))
    return values


def test_large_inverse_gives_the_implicit_form_with_correct_hamiltonian() -> None:
    derivation = derive(load_system_text(THREE_LINK))
    assert derivation.form == "explicit"
    canonical = C.canonical(derivation)
    transform = canonical.hamiltonian.transform
    assert transform is not None and transform.implicit and transform.velocities == ()
    assert f"more than {C.LEGENDRE_MAX_RATIO} x" in transform.reason
    assert canonical.reduced.hamiltonian is transform  # no constraints: the reduced Hamiltonian is the same one
    system = derivation.system
    lagrangian = system.lagrangian0 * sympy.exp(system.mu * system.time)  # independent route: L itself
    for seed in range(3):
        at = _point(system, seed)
        momenta = [sympy.diff(lagrangian, qd).xreplace(at) for qd in system.velocities]
        at_p = {**at, **dict(zip(transform.momentum_symbols, momenta))}
        # the stated velocities solve M dot(q) = p exp(-mu t) - a at p = dL/d(dot q)
        residual = transform.mass_matrix.xreplace(at_p) * sympy.Matrix([at[qd] for qd in system.velocities])
        for row, rhs in zip(residual, transform.velocity_rhs):
            assert abs(row - rhs.xreplace(at_p)) < 1e-12
        expected = sum(p * at[qd] for p, qd in zip(momenta, system.velocities)) - lagrangian.xreplace(at)
        assert abs(transform.hamiltonian.xreplace(at_p) - expected) < 1e-10
        for equation, q in zip(transform.equations, system.coordinates):
            assert abs(equation.momentum_rate.xreplace(at_p) - sympy.diff(lagrangian, q).xreplace(at)) < 1e-10


def test_small_inverse_stays_explicit() -> None:
    canonical = C.canonical(derive(load_system(SYSTEMS_DIR / "slider-crank.yaml")))
    transform = canonical.hamiltonian.transform
    assert transform is not None and not transform.implicit and len(transform.velocities) == 3
    assert len(canonical.hamiltonian.multipliers) == 2  # the multipliers in canonical variables, as before


def test_inversion_past_its_budget_gives_the_implicit_form() -> None:
    derivation = derive(load_system(SYSTEMS_DIR / "double-atwood.yaml"))
    system = derivation.system
    zero = [sympy.Integer(0)] * len(system.coordinates)
    effort = C.Effort(C.tidy, C._light, 1e-4)  # far less than the 4 x 4 inversion takes
    cut = C._legendre(system, system.lagrangian0, derivation.mu, system.coordinates, system.velocities, system.forces,
                      zero, effort)
    assert isinstance(cut, C.Legendre) and cut.implicit and "ran past its budget" in cut.reason
    whole = C._legendre(system, system.lagrangian0, derivation.mu, system.coordinates, system.velocities,
                        system.forces, zero, C.Effort(C.tidy, C._light, None))
    assert isinstance(whole, C.Legendre) and not whole.implicit
    # both forms give the same H at a state: the implicit one at its velocities, the explicit one at p
    at = _point(system, 7)
    grow = sympy.exp(system.mu * system.time)
    momenta = [(grow * sympy.diff(system.lagrangian0, qd)).xreplace(at) for qd in system.velocities]
    at_p = {**at, **dict(zip(cut.momentum_symbols, momenta))}
    assert abs(cut.hamiltonian.xreplace(at_p) - whole.hamiltonian.xreplace(at_p)) < 1e-10


def test_constraint_power_agrees_with_the_multipliers_and_is_short() -> None:
    derivation = derive(load_system(SYSTEMS_DIR / "rotating-ellipse.yaml"))
    system = derivation.system
    energy = C.canonical(derivation).energy
    assert energy.available and energy.constraints is not None
    t, mu = system.time, derivation.mu
    expected = -sympy.exp(-mu * t) * sum(
        (lam * sympy.diff(f, t) for lam, f in zip(derivation.multipliers, system.constraints)), sympy.Integer(0)
    )
    on_manifold = dict(derivation.dependent_velocities)
    for seed in range(3):
        at = _point(system, seed)
        value = energy.constraints.xreplace(at)
        reference = expected.xreplace(on_manifold).xreplace(at)
        assert abs(value - reference) <= 1e-9 * max(1.0, abs(reference))
    # formed per multiplier: the expansion of the whole sum had 28,370 operations
    assert C.operation_count(energy.constraints) < 2000


def test_unbounded_canonical_has_no_solve_budget() -> None:
    derivation = derive(load_system(SYSTEMS_DIR / "pendulum.yaml"))
    assert C._effort(derivation, None).solve_seconds is None
    assert C._effort(derivation).solve_seconds == C.LEGENDRE_SOLVE_SECONDS
