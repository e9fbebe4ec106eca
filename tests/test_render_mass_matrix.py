"""The mass-matrix form in the reports (text, LaTeX, JSON), in the canonical part, and `holocon derive --explicit`."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy
from conftest import REPO, SYSTEMS_DIR, loaded
from helpers import run_holocon
from test_render_latex import compile_document

from holocon.io.expr import Namespace, parse_expression
from holocon.io.load import load_system_text
from holocon.model import Derivation, System
from holocon.render import json as render_json
from holocon.render import latex, text
from holocon.symbolic.calculus import total_derivative
from holocon.symbolic.canonical import canonical
from holocon.symbolic.derive import derive

sys.path.insert(0, str(REPO / "benchmarks"))
from chain import Chain, chain_yaml

SHAKEN = str(SYSTEMS_DIR / "shaken-pendulum.yaml")
NOTE_12 = (
    "accelerations left implicit: the exact solve of the linear system is estimated at 41,803,776 terms > 50,000"
    " (use --explicit to solve them symbolically)"
)

# Seven unknowns (six coordinates, one constraint) whose masses are sums of nine parameters: the reduced
# matrix is diagonal with 9-18 terms an entry, so the estimate (its permanent, 118,098 x the largest right
# side) is over the bound, yet the exact solve is cheap: the default is the mass-matrix form and --explicit
# has something to do.
TRIO = """\
name: trio
title: Three particles in a plane, two of them tied by a moving rule
coordinates: [x1, y1, x2, y2, x3, y3]
parameters:
  m1: 1.0
  m2: 2.0
  m3: 3.0
  a1: 0.1
  a2: 0.1
  a3: 0.1
  a4: 0.1
  a5: 0.1
  a6: 0.1
  a7: 0.1
  a8: 0.1
  k: 4.0
  v: 0.5
  g: 9.81
mu: 0.2
definitions:
  extra: a1 + a2 + a3 + a4 + a5 + a6 + a7 + a8
kinetic: >
  (m1 + extra)*(dot(x1)**2 + dot(y1)**2)/2 + (m2 + extra)*(dot(x2)**2 + dot(y2)**2)/2
  + (m3 + extra)*(dot(x3)**2 + dot(y3)**2)/2
potential: g*(m1*y1 + m2*y2 + m3*y3) + k*((x3 - x2)**2 + (y3 - y2)**2)/2
constraints:
  - x1 = x2 + v*t
"""


def run(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """`python -m holocon ARGS` as a real subprocess."""
    return run_holocon(*args, env=env, text=True)


def namespace(system: System) -> Namespace:
    """The system's names for reading holocon's printed expressions back with holocon's own parser."""
    names: dict[str, sympy.Expr] = {q.name: q for q in system.coordinates}
    names.update({p.name: p.symbol for p in system.parameters})
    names.update({system.time.name: system.time, "mu": system.mu})
    names.update({name: sympy.Symbol(name, real=True) for name in system.multiplier_names})
    names.update({"L" + name[1:]: sympy.Symbol("L" + name[1:], real=True) for name in system.multiplier_names})
    velocities = {q.name: v for q, v in zip(system.coordinates, system.velocities)}
    accelerations = {q.name: a for q, a in zip(system.coordinates, system.accelerations)}
    return Namespace(names, velocities, accelerations)


def vanishes(expr: sympy.Expr) -> bool:
    return sympy.expand(expr) == 0 or sympy.simplify(expr) == 0


def shaken_point(system: System, angle: float = 0.7, rate: float = -1.3, t: float = 0.37) -> dict:
    """A state of the shaken pendulum on its constraint manifold (velocity tangent to it), with mu = 0.3."""
    values = {p.name: p.value for p in system.parameters}
    l, a, nu = values["l"], values["a"], values["nu"]
    x, y = l * math.sin(angle), a * math.cos(nu * t) - l * math.cos(angle)
    vx, vy = l * math.cos(angle) * rate, -a * nu * math.sin(nu * t) + l * math.sin(angle) * rate
    point = {p.symbol: p.value for p in system.parameters}
    point.update(dict(zip(system.coordinates, (x, y))) | dict(zip(system.velocities, (vx, vy))))
    return point | {system.mu: 0.3, system.time: t}


def chain_point(system: System, n: int, seed: int = 3) -> dict:
    """A state of the n-chain on its manifold: bobs at the file's angles, rods turning at random rates; mu = 0.1."""
    q, qd = Chain(n).moving_state(np.random.default_rng(seed).uniform(-1.5, 1.5, n))
    point = {p.symbol: p.value for p in system.parameters}
    point.update(dict(zip(system.coordinates, q)) | dict(zip(system.velocities, qd)))
    return point | {system.mu: 0.1, system.time: 0.9}


def numeric_solve(mass, jacobian, forcing, bias, point: dict) -> tuple[np.ndarray, np.ndarray]:
    """qdd and Lambda from [M -J^T; J 0][qdd; Lambda] = [forcing; -c] at a numeric point."""
    def value(expr: sympy.Expr) -> float:
        return float(sympy.sympify(expr).xreplace(point))

    n, m = len(forcing), len(bias)
    matrix = np.zeros((n + m, n + m))
    matrix[:n, :n] = [[value(e) for e in row] for row in mass]
    matrix[:n, n:] = -np.array([[value(e) for e in row] for row in jacobian]).reshape(m, n).T
    matrix[n:, :n] = np.array([[value(e) for e in row] for row in jacobian]).reshape(m, n)
    rhs = np.array([value(f) for f in forcing] + [-value(c) for c in bias])
    solution = np.linalg.solve(matrix, rhs)
    return solution[:n], solution[n:]


def entries(report: str, base: str) -> dict[str, str]:
    """'M[x1,x1]' -> right-hand side text, for the rows of the plain report starting with `base[`."""
    rows = [line.strip() for line in report.splitlines() if line.strip().startswith(base + "[")]
    return dict(row.split(" = ", 1) for row in rows)


def with_canonical(derivation: Derivation) -> Derivation:
    """The derivation with its canonical part, as `holocon derive` renders it."""
    return dataclasses.replace(derivation, canonical=canonical(derivation))


# --- text ------------------------------------------------------------------------------------------


def test_text_lists_every_nonzero_entry_of_the_linear_system() -> None:
    derivation = derive(loaded(SHAKEN), explicit=False)
    system = derivation.system
    report = text.render_derivation(derivation, styled=False)
    assert "Accelerations left implicit: M ddot(q) - J^T Lambda = forcing, J ddot(q) = -c" in report
    assert "\nAccelerations\n" not in report  # no solved accelerations section
    names = system.coordinate_names
    space = namespace(system)
    read = {
        base: {key: parse_expression(value, space) for key, value in entries(report, base).items()}
        for base in ("M", "forcing", "J", "c")
    }
    mass = derivation.mass_matrix
    expected_mass = {f"M[{names[i]},{names[j]}]": mass[i, j] for i in range(2) for j in range(2) if mass[i, j] != 0}
    assert set(read["M"]) == set(expected_mass) == {"M[x,x]", "M[y,y]"}
    assert all(vanishes(read["M"][key] - value) for key, value in expected_mass.items())
    expected_forcing = {f"forcing[{q}]": f for q, f in zip(names, derivation.forcing) if f != 0}
    assert set(read["forcing"]) == set(expected_forcing)
    assert all(vanishes(read["forcing"][key] - value) for key, value in expected_forcing.items())
    # J[1,x] = 2*x, J[1,y] = 2*(y - a*cos(nu*t)): the constraint's gradient
    x, y = system.coordinates
    a, nu = (p.symbol for p in system.parameters if p.name in ("a", "nu"))
    assert vanishes(read["J"]["J[1,x]"] - 2 * x) and vanishes(read["J"]["J[1,y]"] - 2 * (y - a * sympy.cos(nu * system.time)))
    assert set(read["c"]) == {"c[1]"} and vanishes(read["c"]["c[1]"] - derivation.constraint_bias[0])
    assert re.search(r"^  lambda_1 \[[^]]+\] = Lambda_1\*exp\(mu\*t\)$", report, re.MULTILINE)
    assert "entries not listed are 0" in report


@pytest.mark.slow
def test_text_of_the_four_chain_says_where_the_accelerations_went(tmp_path: Path) -> None:
    path = tmp_path / "chain-4.yaml"
    path.write_text(chain_yaml(4), encoding="utf-8")
    result = run("derive", str(path), "--no-cache")
    assert result.returncode == 0, result.stderr
    report = result.stdout
    unwrapped = " ".join(report.split())  # the plain report wraps long notes
    # in the accelerations', multipliers', constraint forces' and mu -> 0 places
    assert unwrapped.count(NOTE_12) == 4
    for heading in ("Multipliers", "Constraint forces", "Limit mu -> 0"):
        section = report.split("\n" + heading, 1)[1].split("\n\n", 1)[0]
        assert NOTE_12 in " ".join(section.split()), heading
    mass = entries(report, "M")
    assert len(mass) == 8 and mass["M[x1,x1]"] == "m1" and mass["M[y4,y4]"] == "m4"  # diagonal: zeros left out
    assert entries(report, "J")["J[1,x1]"] == "2*x1" and len(entries(report, "J")) == 14
    assert len(entries(report, "c")) == 4 and len(entries(report, "forcing")) == 8
    assert "agrees with the natural Lagrangian L0: yes" in report


def test_styled_text_of_the_linear_system() -> None:
    report = text.render_derivation(derive(loaded(SHAKEN), explicit=False), styled=True, sections=["accelerations"], width=100)
    assert "M[x,x] = m" in report and "J[1,x] = 2⋅x" in report and "\x1b[" in report


# --- LaTeX -----------------------------------------------------------------------------------------


@pytest.mark.slow
def test_latex_of_the_four_chain_compiles(tmp_path: Path) -> None:
    path = tmp_path / "chain-4.yaml"
    path.write_text(chain_yaml(4), encoding="utf-8")
    result = run("derive", str(path), "--no-cache", "--format", "latex", "--standalone")
    assert result.returncode == 0, result.stderr
    document = result.stdout
    assert r"$M \ddot{q} - J^T \Lambda = F$, $J \ddot{q} = -c$" in document
    for row in (r"M_{x_{1}, x_{1}} &= m_{1}", r"J_{1, x_{1}} &= 2 x_{1}", r"F_{y_{1}} &= - \dot{y}_{1} m_{1} \mu - g m_{1}",
                r"\lambda_{1} &= \Lambda_{1} e^{\mu t}", "c_{4} &="):
        assert row in document, row
    assert "estimated at 41,803,776 terms \\textgreater{} 50,000" in document
    compile_document(document, tmp_path)


def test_latex_fragment_of_a_small_mass_matrix_form_compiles(tmp_path: Path) -> None:
    derivation = with_canonical(derive(loaded(SHAKEN), explicit=False))
    fragment = latex.render_derivation(derivation)
    assert r"M_{x, x} &= m" in fragment and "use --explicit" in fragment
    compile_document(latex.render_derivation(derivation, standalone=True), tmp_path)


# --- JSON ------------------------------------------------------------------------------------------


def test_json_linear_system_agrees_with_the_explicit_accelerations() -> None:
    system = loaded(SHAKEN)
    implicit, explicit = derive(system, explicit=False), derive(system, explicit=True)
    document = json.loads(render_json.render_derivation(implicit))
    assert document["form"] == "mass_matrix" and document["accelerations"] == {} and document["multipliers"] == {}
    space = namespace(system)

    def read(value: str) -> sympy.Expr:
        return parse_expression(value, space)

    mass = [[read(e) for e in row] for row in document["mass_matrix"]]
    jacobian = [[read(e) for e in row] for row in document["constraint_jacobian"]]
    forcing = [read(document["forcing"][name]) for name in system.coordinate_names]
    bias = [read(c) for c in document["constraint_bias"]]
    for angle, rate, t in ((0.7, -1.3, 0.37), (2.4, 0.6, 1.9)):
        point = shaken_point(system, angle, rate, t)
        qdd, scaled = numeric_solve(mass, jacobian, forcing, bias, point)
        expected_qdd = [float(a.xreplace(point)) for a in explicit.accelerations]
        expected_lambda = [float(lam.xreplace(point)) for lam in explicit.multipliers]
        assert np.allclose(qdd, expected_qdd, rtol=1e-9, atol=1e-9)
        # lambda_k = Lambda_k exp(mu t)
        assert np.allclose(scaled * math.exp(0.3 * t), expected_lambda, rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_derive_explicit_flag_gives_the_explicit_form_and_its_own_cache_entry(tmp_path: Path) -> None:
    path = tmp_path / "trio.yaml"
    path.write_text(TRIO, encoding="utf-8")
    log = tmp_path / "cache.log"
    env = {"HOLOCON_CACHE_DIR": str(tmp_path / "cache"), "HOLOCON_CACHE_LOG": str(log)}
    default = run("derive", str(path), "--format", "json", env=env)
    forced = run("derive", str(path), "--format", "json", "--explicit", env=env)
    again = run("derive", str(path), "--format", "json", "--explicit", env=env)
    assert default.returncode == forced.returncode == again.returncode == 0, default.stderr + forced.stderr
    implicit, explicit = json.loads(default.stdout), json.loads(forced.stdout)
    assert implicit["form"] == "mass_matrix" and implicit["accelerations"] == {}
    assert explicit["form"] == "explicit" and list(explicit["accelerations"]) == implicit["coordinates"]
    assert json.loads(again.stdout) == explicit
    # the option is part of the key: the forced run missed, the repeat hit
    events = [line.split()[0] for line in log.read_text().splitlines()]
    assert events == ["miss", "stored", "miss", "stored", "hit"]

    system = load_system_text(TRIO, "trio.yaml")
    space = namespace(system)
    point = {p.symbol: p.value for p in system.parameters} | {system.mu: 0.2, system.time: 1.3}
    rng = np.random.default_rng(11)
    q, qd = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6)
    q[0], qd[0] = q[2] + 0.5 * 1.3, qd[2] + 0.5  # on the manifold x1 = x2 + v t
    point |= dict(zip(system.coordinates, q)) | dict(zip(system.velocities, qd))
    qdd, scaled = numeric_solve(
        [[parse_expression(e, space) for e in row] for row in implicit["mass_matrix"]],
        [[parse_expression(e, space) for e in row] for row in implicit["constraint_jacobian"]],
        [parse_expression(implicit["forcing"][name], space) for name in system.coordinate_names],
        [parse_expression(c, space) for c in implicit["constraint_bias"]],
        point,
    )
    solved = [float(parse_expression(explicit["accelerations"][name], space).xreplace(point)) for name in system.coordinate_names]
    assert np.allclose(qdd, solved, rtol=1e-9, atol=1e-9)
    multiplier = float(parse_expression(explicit["multipliers"]["lambda_1"], space).xreplace(point))
    assert math.isclose(scaled[0] * math.exp(0.2 * 1.3), multiplier, rel_tol=1e-9, abs_tol=1e-9)


@pytest.mark.slow
def test_explicit_flag_on_a_small_file_keeps_the_explicit_form() -> None:
    result = run("derive", "shaken-pendulum", "--format", "json", "--explicit", "--no-cache")
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    assert document["form"] == "explicit" and set(document["accelerations"]) == {"x", "y"}


# --- canonical -------------------------------------------------------------------------------------


def test_canonical_part_of_the_four_chain_degrades_gracefully() -> None:
    system = load_system_text(chain_yaml(4), "chain-4.yaml")
    derivation = derive(system)
    assert derivation.form == "mass_matrix"
    part = canonical(derivation)
    # The Legendre transform needs no solve for the accelerations (the mass matrix is diagonal) ...
    transform = part.hamiltonian.transform
    assert transform is not None and len(transform.equations) == 8
    lam = derivation.multiplier_symbols
    assert transform.equations[0].momentum_rate.has(lam[0], lam[1])
    # ... but the multipliers in canonical variables do: left out, with the reason
    assert part.hamiltonian.multipliers == () and "left implicit" in part.hamiltonian.note
    assert not part.reduced.available and part.reduced.note
    # dE/dt along the motion, checked against d/dt(T + V) with the accelerations of a numeric linear solve
    point = chain_point(system, 4)
    qdd, _ = numeric_solve(derivation.mass_matrix.tolist(), derivation.constraint_jacobian.tolist(),
                           derivation.forcing, derivation.constraint_bias, point)
    energy = part.energy
    direct = total_derivative(energy.energy, system.time, system.coordinates, system.velocities, system.accelerations)
    direct_value = float(direct.xreplace(dict(zip(system.accelerations, qdd))).xreplace(point))
    assert math.isclose(float(energy.rate.xreplace(point)), direct_value, rel_tol=1e-9, abs_tol=1e-9)
    document = render_json.derivation_document(dataclasses.replace(derivation, canonical=part))
    assert document["hamiltonian"]["available"] is True and document["hamiltonian"]["multipliers"] == {}
    assert document["reduced"]["available"] is False and document["reduced"]["note"]
    report = text.render_derivation(dataclasses.replace(derivation, canonical=part), styled=False, sections=["hamiltonian"])
    assert "the multipliers lambda_k are left implicit (mass-matrix form)" in report


def test_energy_rate_with_symbolic_multipliers_matches_the_motion() -> None:
    """A time-dependent constraint does work: with lambda_k left as symbols, put in their numeric values, dE/dt agrees."""
    system = loaded(SHAKEN)
    derivation = derive(system, explicit=False)
    energy = canonical(derivation).energy
    assert energy.constraints.has(derivation.multiplier_symbols[0])
    point = shaken_point(system)
    qdd, scaled = numeric_solve(derivation.mass_matrix.tolist(), derivation.constraint_jacobian.tolist(),
                                derivation.forcing, derivation.constraint_bias, point)
    multipliers = {lam: value * math.exp(0.3 * point[system.time]) for lam, value in zip(derivation.multiplier_symbols, scaled)}
    direct = total_derivative(energy.energy, system.time, system.coordinates, system.velocities, system.accelerations)
    direct_value = float(direct.xreplace(dict(zip(system.accelerations, qdd))).xreplace(point))
    rate = float(energy.rate.xreplace(multipliers).xreplace(point))
    assert abs(direct_value) > 1e-3  # the support's work makes it nonzero: the check has something to compare
    assert math.isclose(rate, direct_value, rel_tol=1e-8, abs_tol=1e-9)


def test_reduced_system_needs_no_explicit_solve() -> None:
    """Linear constraints (the disk's y = R theta): the reduced system is there in the mass-matrix form too."""
    system = loaded(str(SYSTEMS_DIR / "disk.yaml"))
    implicit = canonical(derive(system, explicit=False)).reduced
    explicit = canonical(derive(system, explicit=True)).reduced
    assert implicit.available and implicit.independent == explicit.independent
    assert all(vanishes(a - b) for a, b in zip(implicit.accelerations, explicit.accelerations))
    assert len(implicit.accelerations) == 1
