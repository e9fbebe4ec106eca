"""The canonical part in the implicit form (issue 26): where derive leaves the accelerations implicit, the
Hamiltonian and Hamilton's equations are given with the velocities left as the solution of M dot(q) = p exp(-mu t) - a.

Checked at random numeric states against independent routes: the explicit Legendre transform of the same
system (forced explicit), the textbook H = T + V at mu = 0, and sympy.physics.mechanics.LagrangesMethod's
accelerations differentiating the momenta along the motion.
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pytest
import sympy
from helpers import SYSTEMS_DIR, invoke

from holocon.io.load import load_system
from holocon.symbolic.canonical import IMPLICIT_MULTIPLIERS, canonical
from holocon.symbolic.derive import derive

# Two links in angle coordinates, positions through definitions, unequal masses and rods, a damping
# force on the lower joint and a time-dependent torque on the upper one (so Q and t enter dot(p)).
TWO_LINK = """\
name: two-link
coordinates: [a, b]
parameters:
  g: 9.81
  m1: 1.3
  m2: 0.7
  l1: 1.1
  l2: 0.8
  c: 0.2
mu: 0.1
definitions:
  x1: l1*sin(a)
  y1: -l1*cos(a)
  x2: x1 + l2*sin(b)
  y2: y1 - l2*cos(b)
kinetic: m1*(dot(x1)**2 + dot(y1)**2)/2 + m2*(dot(x2)**2 + dot(y2)**2)/2
potential: m1*g*y1 + m2*g*y2
forces:
  a: c*sin(t)
  b: -c*dot(b)
"""


@pytest.fixture(scope="module")
def two_link(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("implicit") / "two-link.yaml"
    path.write_text(TWO_LINK)
    return path


def _value(expr: sympy.Expr, values: dict[str, float]) -> float:
    """expr at the numbers named in values (every free symbol must be named)."""
    expr = sympy.sympify(expr)
    return float(expr.xreplace({s: sympy.Float(values[s.name], 30) for s in expr.free_symbols}).evalf(30))


def _random_state(system, rng: random.Random, momenta: bool = True) -> dict[str, float]:
    """Parameters at their file values, t, mu, and random coordinates, velocities and momenta."""
    values = {p.name: float(p.value) for p in system.parameters}
    values.update(t=rng.uniform(0.1, 2.0), mu=rng.uniform(0.05, 0.5))
    for q in system.coordinates:
        values[q.name] = rng.uniform(-2.0, 2.0)
        values[f"dot({q.name})"] = rng.uniform(-2.0, 2.0)
        if momenta:
            values[f"p_{q.name}"] = rng.uniform(-3.0, 3.0)
    for k in range(len(system.constraints)):
        values[f"lambda_{k + 1}"] = rng.uniform(-2.0, 2.0)
    return values


def _solve_velocities(transform, values: dict[str, float]) -> dict[str, float]:
    """dot(q) from M dot(q) = p exp(-mu t) - a, solved numerically at the state `values`."""
    mass = np.array([[_value(entry, values) for entry in transform.mass_matrix.row(i)] for i in range(transform.mass_matrix.rows)])
    rhs = np.array([_value(r, values) for r in transform.velocity_rhs])
    solved = np.linalg.solve(mass, rhs)
    return {f"dot({q.name})": float(v) for q, v in zip(transform.coordinates, solved)}


def test_implicit_form_matches_the_explicit_legendre_transform(two_link: Path) -> None:
    system = load_system(two_link)
    implicit = canonical(derive(system, explicit=False), seconds=None).hamiltonian.transform
    explicit = canonical(derive(system, explicit=True), seconds=None).hamiltonian.transform
    assert implicit is not None and implicit.implicit and implicit.velocities == ()
    assert explicit is not None and not explicit.implicit and len(explicit.velocities) == 2
    rng = random.Random(26)
    for _ in range(3):
        values = _random_state(system, rng)
        values.update(_solve_velocities(implicit, values))
        for q, v in zip(explicit.coordinates, explicit.velocities):
            assert _value(v, values) == pytest.approx(values[f"dot({q.name})"], rel=1e-10)
        assert _value(implicit.hamiltonian, values) == pytest.approx(_value(explicit.hamiltonian, values), rel=1e-10)
        for mine, theirs in zip(implicit.equations, explicit.equations):
            assert _value(mine.coordinate_rate, values) == pytest.approx(_value(theirs.coordinate_rate, values), rel=1e-10)
            assert _value(mine.momentum_rate, values) == pytest.approx(_value(theirs.momentum_rate, values), rel=1e-10, abs=1e-12)


def test_implicit_hamiltonian_is_t_plus_v_at_mu_zero(two_link: Path) -> None:
    system = load_system(two_link)
    transform = canonical(derive(system, mu=0, explicit=False), seconds=None).hamiltonian.transform
    rng = random.Random(5)
    for _ in range(3):
        values = _random_state(system, rng)
        values.update(_solve_velocities(transform, values))
        textbook = _value(system.kinetic + system.potential, values)
        assert _value(transform.hamiltonian, values) == pytest.approx(textbook, rel=1e-10)


def _lagranges_method_accelerations(values: dict[str, float]) -> list[float]:
    """ddot(a), ddot(b) of TWO_LINK from sympy.physics.mechanics, written here from its own Lagrangian."""
    from sympy.physics.mechanics import LagrangesMethod, ReferenceFrame, dynamicsymbols

    t = dynamicsymbols._t
    mu, g, m1, m2, l1, l2, c = sympy.symbols("mu g m1 m2 l1 l2 c", real=True)
    a, b = dynamicsymbols("a b")
    x1, y1 = l1 * sympy.sin(a), -l1 * sympy.cos(a)
    x2, y2 = x1 + l2 * sympy.sin(b), y1 - l2 * sympy.cos(b)
    kinetic = m1 * (x1.diff(t) ** 2 + y1.diff(t) ** 2) / 2 + m2 * (x2.diff(t) ** 2 + y2.diff(t) ** 2) / 2
    potential = m1 * g * y1 + m2 * g * y2
    method = LagrangesMethod(sympy.exp(mu * t) * (kinetic - potential), [a, b], frame=ReferenceFrame("N"))
    method.form_lagranges_equations()
    # the generalized forces enter as exp(mu t) Q on the right side, as in holocon's equation (2)
    forcing = method.forcing + sympy.exp(mu * t) * sympy.Matrix([c * sympy.sin(t), -c * b.diff(t)])
    state = {a.diff(t): values["dot(a)"], b.diff(t): values["dot(b)"], a: values["a"], b: values["b"]}
    numbers = {**state, t: values["t"], mu: values["mu"], g: values["g"], m1: values["m1"], m2: values["m2"],
               l1: values["l1"], l2: values["l2"], c: values["c"]}
    mass = np.array(method.mass_matrix.xreplace(numbers).evalf(30), dtype=float)
    return [float(v) for v in np.linalg.solve(mass, np.array(forcing.xreplace(numbers).evalf(30), dtype=float).ravel())]


def test_hamilton_equations_follow_lagranges_method(two_link: Path) -> None:
    """dot(p) of the implicit form equals d/dt of holocon's momenta along LagrangesMethod's motion."""
    system = load_system(two_link)
    derivation = derive(system, explicit=False)
    transform = canonical(derivation, seconds=None).hamiltonian.transform
    q, qd = system.coordinates, system.velocities
    rng = random.Random(7)
    for _ in range(3):
        values = _random_state(system, rng, momenta=False)
        accelerations = _lagranges_method_accelerations(values)
        for momentum, symbol in zip(transform.momenta, transform.momentum_symbols):
            values[symbol.name] = _value(momentum, values)
        # the momenta determine the velocities again through the implicit form's linear system
        for name, velocity in _solve_velocities(transform, values).items():
            assert velocity == pytest.approx(values[name], rel=1e-10)
        for momentum, equation in zip(transform.momenta, transform.equations):
            rate = sympy.diff(momentum, system.time) + sum(
                sympy.diff(momentum, qi) * qdi + sympy.diff(momentum, qdi) * sympy.Float(acc, 30)
                for qi, qdi, acc in zip(q, qd, accelerations)
            )
            assert _value(equation.momentum_rate, values) == pytest.approx(_value(rate, values), rel=1e-9, abs=1e-12)


def test_constrained_mass_matrix_form_keeps_the_multipliers(tmp_path: Path) -> None:
    """The two links with the lower bob on a horizontal line (y2 = -3/2), forced to the mass-matrix form: the same
    Hamilton's equations as the explicit transform, lambda_1 as a symbol."""
    path = tmp_path / "two-link-on-a-line.yaml"
    path.write_text(TWO_LINK + "constraints:\n  - y2 = -1.5\n")
    system = load_system(path)
    implicit_part = canonical(derive(system, explicit=False), seconds=None)
    explicit = canonical(derive(system, explicit=True), seconds=None).hamiltonian.transform
    implicit = implicit_part.hamiltonian.transform
    assert implicit.implicit and implicit_part.hamiltonian.note == IMPLICIT_MULTIPLIERS
    assert any(e.momentum_rate.has(sympy.Symbol("lambda_1", real=True)) for e in implicit.equations)
    assert not implicit_part.reduced.available  # x**2 + y**2 = l**2: no branch is guessed, as before
    values = _random_state(system, random.Random(11))
    values.update(_solve_velocities(implicit, values))
    assert _value(implicit.hamiltonian, values) == pytest.approx(_value(explicit.hamiltonian, values), rel=1e-10)
    for mine, theirs in zip(implicit.equations, explicit.equations):
        assert _value(mine.momentum_rate, values) == pytest.approx(_value(theirs.momentum_rate, values), rel=1e-10, abs=1e-12)


def test_a_diagonal_mass_matrix_is_still_inverted() -> None:
    """The Cartesian double pendulum in the mass-matrix form: M is diagonal, so H stays explicit in (q, p, t)."""
    part = canonical(derive(load_system(SYSTEMS_DIR / "double-pendulum.yaml"), explicit=False), seconds=None)
    transform = part.hamiltonian.transform
    assert not transform.implicit and len(transform.velocities) == 4
    assert part.hamiltonian.note == IMPLICIT_MULTIPLIERS


def test_no_constraints_reduced_system_reuses_the_derivation(two_link: Path) -> None:
    derivation = derive(load_system(two_link), explicit=False)
    part = canonical(derivation, seconds=None)
    assert part.reduced.available and part.reduced.equations == derivation.equations
    assert part.reduced.accelerations == () and part.reduced.hamiltonian is part.hamiltonian.transform


def test_outputs_show_the_implicit_form(two_link: Path) -> None:
    """Text, LaTeX and JSON through the command line (the 2-link is explicit by default: forced implicit via Python)."""
    from holocon.render import json as render_json
    from holocon.render import latex, text

    derivation = derive(load_system(two_link), explicit=False)
    derivation = type(derivation)(**{**derivation.__dict__, "canonical": canonical(derivation, seconds=None)})
    plain = text.render_derivation(derivation, styled=False)
    assert "M dot(q)[a] = " in plain and "implicit form (M is not inverted, as the accelerations are not" in plain
    assert "dot(a) = dot(a)" not in plain
    assert "M as in the linear system above" in plain
    tex = latex.render_derivation(derivation, standalone=True)
    assert r"(M \dot{q})_{a}" in tex
    document = json.loads(render_json.render_derivation(derivation))
    hamiltonian = document["hamiltonian"]
    assert hamiltonian["available"] and hamiltonian["form"] == "implicit"
    assert hamiltonian["hamiltonian"] is None and hamiltonian["velocities"] is None
    assert set(hamiltonian["implicit"]["velocity_equations"]) == {"a", "b"}
    assert [e["dot_coordinate"] for e in hamiltonian["implicit"]["hamilton_equations"]] == ["dot(a)", "dot(b)"]
    assert len(hamiltonian["implicit"]["mass_matrix"]) == 2 and document["hamilton_equations"] == []
    # the explicit form by default: the explicit keys as before, and the new ones say so
    result = invoke("derive", str(two_link), "-f", "json", "--no-cache")
    assert result.exit_code == 0, result.output
    explicit = json.loads(result.output)["hamiltonian"]
    assert explicit["form"] == "explicit" and explicit["implicit"] is None and explicit["hamiltonian"]


def test_energy_balance_of_the_mass_matrix_form_follows_the_motion(two_link: Path) -> None:
    """dE/dt and dh/dt in the mass-matrix form (written from 2 T and T + V) against d/dt along LagrangesMethod's motion."""
    system = load_system(two_link)
    derivation = derive(system, explicit=False)
    energy = canonical(derivation, seconds=None).energy
    t, q, qd, qdd = system.time, system.coordinates, system.velocities, system.accelerations
    rng = random.Random(3)
    for _ in range(3):
        values = _random_state(system, rng, momenta=False)
        accelerations = dict(zip(qdd, (sympy.Float(a, 30) for a in _lagranges_method_accelerations(values))))
        for expected, quantity in ((energy.rate, energy.energy), (energy.energy_function_rate, energy.energy_function)):
            direct = sympy.diff(quantity, t) + sum(sympy.diff(quantity, a) * b for a, b in zip(q, qd)) + sum(
                sympy.diff(quantity, b) * acc for b, acc in zip(qd, qdd))
            direct_value = _value(direct.xreplace(accelerations), values)
            assert abs(direct_value) > 1e-3  # damping, the torque and mu make it nonzero
            assert _value(expected, values) == pytest.approx(direct_value, rel=1e-9)
