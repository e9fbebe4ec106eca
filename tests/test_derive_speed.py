"""derive's cheaper steps (issue 26): the floating-point determinant test of the manifold, the reduced route's results
found one by one, and the size bound that stops the exact solve before the results it would discard."""

from __future__ import annotations

from collections.abc import Iterator

import sympy
from helpers import derive_linear_system

from holocon.io.load import load_system
from holocon.symbolic import derive as derive_module
from holocon.symbolic.derive import EXPLICIT_MAX_RATIO, derive, implicit_reason, linear_operations
from holocon.symbolic.kinematics import Kinematics, velocity_derivatives
from holocon.symbolic.manifold import _determinant_free_of, _determinant_varies, choose_manifold
from holocon.symbolic.routes import explicit_estimate, reduced_solve, solve_exactly, solved_in_order

x, y, q = sympy.symbols("x y q", real=True)


def test_determinant_test_rules_out_only_blocks_that_depend_on_the_coordinates() -> None:
    varying = sympy.Matrix([[2 * x, 2 * y], [1, 3]])  # det 6x - 2y
    rotation = sympy.Matrix([[sympy.cos(q), -sympy.sin(q)], [sympy.sin(q), sympy.cos(q)]])  # det 1
    constant = sympy.Matrix([[x, y], [2 * x, 2 * y + 1]])  # det x
    assert _determinant_varies(varying, [x, y]) and not _determinant_free_of(varying, [x, y])
    assert not _determinant_varies(rotation, [q]) and _determinant_free_of(rotation, [q])
    assert _determinant_varies(constant, [x, y]) and not _determinant_free_of(constant, [x, y])
    assert not _determinant_varies(constant, [y])  # det x is free of y: equal values, the exact test decides
    assert _determinant_free_of(constant, [y])


def test_reduced_results_come_one_by_one_and_agree_with_the_whole_system() -> None:
    linear, _ = derive_linear_system("systems/four-bar.yaml")
    assert linear.dependent is not None
    args = (linear.mass, linear.forcing, linear.jacobian, linear.bias, linear.dependent)
    found = list(solved_in_order(*args))
    assert sorted(index for index, _ in found) == list(range(5))
    assert [index for index, _ in found][:3] == [0, 1, 2]  # the accelerations before the multipliers
    routed = solve_exactly(*args)
    assert routed == [value for _, value in sorted(found, key=lambda pair: pair[0])]
    point = {symbol: sympy.Rational(17 + 3 * k, 11) for k, symbol in enumerate(sorted(linear.mass.free_symbols
             | linear.forcing.free_symbols | linear.jacobian.free_symbols | linear.bias.free_symbols, key=str))}
    # the whole augmented system solved exactly at the point (solving it symbolically first costs minutes of CPU;
    # tests/test_derive.py solves it whole on smaller systems)
    at = (matrix.xreplace(point) for matrix in (linear.mass, linear.forcing, linear.jacobian, linear.bias))
    full = solve_exactly(*at, None, route="full")
    for mine, reference in zip(routed, full, strict=True):  # the reduced route against the whole system, exactly
        assert sympy.nsimplify(sympy.N(mine.xreplace(point) - reference, 30), tolerance=1e-20) == 0


def test_a_shared_reduced_solve_gives_the_same_estimate() -> None:
    for name in ("double-atwood", "four-bar", "slider-crank"):
        linear, _ = derive_linear_system(f"systems/{name}.yaml")
        bias = sympy.Matrix(linear.constraint_bias)
        reduced = reduced_solve(linear.mass, linear.forcing, linear.jacobian, bias, linear.dependent)
        alone = explicit_estimate(linear.mass, linear.forcing, linear.jacobian, linear.constraint_bias, linear.dependent)
        shared = explicit_estimate(linear.mass, linear.forcing, linear.jacobian, linear.constraint_bias, linear.dependent, reduced)
        assert alone == shared > 0


def test_the_size_bound_stops_the_solve_before_its_later_results() -> None:
    linear, _ = derive_linear_system("systems/four-bar.yaml")
    taken: list[int] = []

    def counted() -> Iterator[tuple[int, sympy.Expr]]:
        for index, value in solved_in_order(linear.mass, linear.forcing, linear.jacobian, linear.bias, linear.dependent):
            taken.append(index)
            yield index, value

    limit = EXPLICIT_MAX_RATIO * derive_module._linear_size(linear)
    size = derive_module._on_manifold(counted(), linear.manifold, limit)
    assert isinstance(size, int) and size > limit
    assert len(taken) < 5  # the multipliers were never solved
    whole = derive_module._on_manifold(iter(solved_in_order(
        linear.mass, linear.forcing, linear.jacobian, linear.bias, linear.dependent)), linear.manifold, None)
    assert isinstance(whole, list) and len(whole) == 5
    assert size <= derive_module._operations(whole)  # a lower bound on the whole solved form
    unbounded = derive_module._on_manifold(iter(enumerate([x, y])), linear.manifold, None)
    assert unbounded == [x, y]


def test_the_four_bar_is_judged_too_long_without_solving_it_whole() -> None:
    derivation = derive(load_system("systems/four-bar.yaml"))
    assert derivation.form == "mass_matrix"
    assert derivation.explicit_operations is not None
    assert derivation.explicit_operations > EXPLICIT_MAX_RATIO * linear_operations(derivation)
    reason = implicit_reason(derivation)
    assert f"at least {derivation.explicit_operations:,} operations" in reason


def test_the_triangle_keeps_its_dependent_coordinates() -> None:
    system = load_system("systems/triangle.yaml")
    kin = Kinematics.of(system)
    _, jacobian = derive_module._mass_and_jacobian(system, velocity_derivatives(system.lagrangian0, kin.qd))
    manifold = choose_manifold(system, kin, jacobian)
    # no 3 x 3 block of its Jacobian has a coordinate-free determinant: the first generically invertible one
    assert [q.name for q in manifold.independent] == ["y2", "x3", "y3"]
    assert manifold.dependent_velocities == {}
