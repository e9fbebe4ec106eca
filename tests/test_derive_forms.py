"""Which form derive gives, and the Lagrangian's shortest form: the size rule and reduced_lagrangian."""

from __future__ import annotations

import dataclasses
import math
import random
import sys
from pathlib import Path

import sympy
from helpers import REPO, SYSTEMS_DIR, run_holocon

from holocon.io.load import load_system, load_system_text
from holocon.symbolic.calculus import operation_count
from holocon.symbolic.derive import EXPLICIT_MAX_RATIO, derive, implicit_reason, linear_operations
from holocon.symbolic.simplify import reduced_lagrangian

sys.path.insert(0, str(REPO / "benchmarks"))
from nlink import nlink_yaml


def test_a_solved_form_far_longer_than_its_linear_system_is_left_implicit() -> None:
    derivation = derive(load_system(SYSTEMS_DIR / "four-bar.yaml"))
    assert derivation.form == "mass_matrix" and derivation.accelerations == ()
    assert derivation.explicit_operations > EXPLICIT_MAX_RATIO * linear_operations(derivation)
    reason = implicit_reason(derivation)
    assert f"{derivation.explicit_operations:,} operations" in reason and f"more than {EXPLICIT_MAX_RATIO} x" in reason


def test_explicit_true_still_solves_and_agrees_with_the_linear_system() -> None:
    system = load_system(SYSTEMS_DIR / "four-bar.yaml")
    implicit, explicit = derive(system), derive(system, explicit=True)
    assert explicit.form == "explicit" and explicit.explicit_operations is None
    # the solved accelerations satisfy M qdd - J^T Lambda = forcing, J qdd = -c at a state on the loop
    values = {p.symbol: p.value for p in system.parameters} | {system.mu: 0.05, system.time: 0.3}
    theta1, theta2, theta3 = system.coordinates
    state = {theta1: 1.0}
    a, b, c, d = (values[p.symbol] for p in system.parameters if p.name in "abcd")
    import scipy.optimize

    closure = scipy.optimize.fsolve(  # the loop a + b = d + c at theta1 = 1, on the file's assembly
        lambda x: [a * math.cos(1.0) + b * math.cos(x[0]) - c * math.cos(x[1]) - d,
                   a * math.sin(1.0) + b * math.sin(x[0]) - c * math.sin(x[1])], [0.3, 1.5])
    state.update({theta2: float(closure[0]), theta3: float(closure[1])})
    jacobian = implicit.constraint_jacobian.xreplace(values | state)
    rate = sympy.Matrix(jacobian[:, 1:]).LUsolve(-jacobian[:, 0])  # dependent velocities for dot(theta1) = 1
    qd = system.velocities
    state.update({qd[0]: 1.0, qd[1]: float(rate[0]), qd[2]: float(rate[1])})
    point = values | state
    qdd = sympy.Matrix([value.xreplace(point) for value in explicit.accelerations])
    lam = sympy.Matrix([(value * sympy.exp(-system.mu * system.time)).xreplace(point) for value in explicit.multipliers])
    mass = implicit.mass_matrix.xreplace(point)
    forcing = sympy.Matrix([value.xreplace(point) for value in implicit.forcing])
    bias = sympy.Matrix([value.xreplace(point) for value in implicit.constraint_bias])
    assert max(abs(v) for v in mass * qdd - jacobian.T * lam - forcing) < 1e-9
    assert max(abs(v) for v in jacobian * qdd + bias) < 1e-9


def test_linked_rods_get_the_textbook_mass_matrix() -> None:
    """3 rods as definitions: M_ij = l_i l_j (m_j + ... + m_n) cos(th_i - th_j), no sin^2 + cos^2 left over."""
    system = load_system_text(nlink_yaml(3))
    derivation = derive(system)
    by_name = {p.name: p.symbol for p in system.parameters}
    th = system.coordinates
    for i in range(3):
        for j in range(3):
            below = sum(by_name[f"m{k + 1}"] for k in range(max(i, j), 3))
            expected = by_name[f"l{i + 1}"] * by_name[f"l{j + 1}"] * below * sympy.cos(th[i] - th[j])
            assert sympy.simplify(derivation.mass_matrix[i, j] - expected) == 0
    assert all(operation_count(entry) <= 8 for entry in derivation.mass_matrix)


def test_the_reduced_lagrangian_is_the_same_function() -> None:
    system = load_system_text(nlink_yaml(4))
    reduced = reduced_lagrangian(system.lagrangian0, system.velocities)
    assert operation_count(reduced) < operation_count(sympy.expand(system.lagrangian0))
    rng = random.Random(3)
    for _ in range(5):
        point = {symbol: sympy.Float(rng.uniform(-2, 2), 30) for symbol in system.lagrangian0.free_symbols}
        assert abs(sympy.N((reduced - system.lagrangian0).xreplace(point), 30)) < 1e-20


def test_a_lagrangian_without_sines_is_returned_as_given() -> None:
    system = load_system(SYSTEMS_DIR / "atwood.yaml")
    assert reduced_lagrangian(system.lagrangian0, system.velocities) is system.lagrangian0


def test_a_cached_derivation_prints_the_reduced_energies_as_a_fresh_one(tmp_path: Path) -> None:
    path = tmp_path / "nlink-3.yaml"
    path.write_text(nlink_yaml(3), encoding="utf-8")
    fresh = run_holocon("derive", str(path), "--no-cache", text=True)
    first = run_holocon("derive", str(path), cache=tmp_path / "cache", text=True)
    again = run_holocon("derive", str(path), cache=tmp_path / "cache", text=True)
    assert fresh.returncode == first.returncode == again.returncode == 0, fresh.stderr
    assert fresh.stdout == first.stdout == again.stdout
    assert "T = dot(th1)**2*l1**2*(m1 + m2 + m3)/2" in again.stdout


def test_the_form_note_reads_the_estimate_derive_measured() -> None:
    """derive() stores its size estimate; the note built from it is the one measured again from the matrices."""
    derivation = derive(load_system(SYSTEMS_DIR / "four-bar.yaml"))
    assert derivation.form == "mass_matrix" and derivation.explicit_terms is not None
    assert implicit_reason(derivation) == implicit_reason(dataclasses.replace(derivation, explicit_terms=None))
    requested = derive(load_system(SYSTEMS_DIR / "pendulum.yaml"), explicit=False)
    assert requested.explicit_terms is not None
    assert implicit_reason(requested).endswith("mass-matrix form requested")
    assert implicit_reason(requested) == implicit_reason(dataclasses.replace(requested, explicit_terms=None))
