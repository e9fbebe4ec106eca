"""The Fortran export: a Fortran 2003 module with subroutines rhs, multipliers and residuals in real(kind(1.0d0))
(Gaussian elimination with partial pivoting for the mass-matrix form)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import sympy

from holocon.render.export.plans import Computation, Plan, header_comment, named_constants

if TYPE_CHECKING:
    from sympy.printing.fortran import FCodePrinter


def fortran_source(plan: Plan) -> str:
    """The Fortran source of a plan."""
    printer = _printer()
    out = _module_head(plan)
    out += _explicit_subroutines(plan, printer) if plan.form == "explicit" else _mass_matrix_subroutines(plan, printer)
    out += _residuals_subroutine(plan, printer)
    out += ["", f"end module {plan.prefix}"]
    return "\n".join(out) + "\n"


def _printer() -> FCodePrinter:
    """sympy's free-form Fortran 2003 printer, with sign() for real arguments."""
    from sympy.printing.fortran import FCodePrinter

    class Printer(FCodePrinter):
        def _print_sign(self, expr: sympy.Expr) -> str:
            # sympy's prints merge(cmplx(0d0, 0d0), ...) for real arguments, which gfortran refuses
            argument = self._print(expr.args[0])
            return f"merge(0d0, sign(1d0, {argument}), {argument} == 0d0)"

    return Printer({"source_format": "free", "standard": 2003, "name_mangling": False})


def _module_head(plan: Plan) -> list[str]:
    """Header comment, usage, and the module's declarations up to `contains`."""
    prefix = plan.prefix
    return [
        *header_comment(plan, "fortran"),
        "!",
        f"! use {prefix}; then call rhs(t, state, mu, p, dstate, info), multipliers(t, state, mu, p, lam, info)",
        "! (info = 0, or 1 if the linear system is singular) and residuals(t, state, p, pos_residual, vel_residual).",
        "! Fortran 2003, real(kind(1.0d0)) throughout.",
        "",
        f"module {prefix}",
        "  implicit none",
        "  private",
        "  public :: rhs, multipliers, residuals",
        "  integer, parameter :: dp = kind(1.0d0)",
        f"  integer, parameter, public :: n_coordinates = {plan.n}, n_constraints = {plan.m}, n_parameters = {len(plan.parameter_names)}",
        "contains",
    ]


def _assign(printer: FCodePrinter, target: str, expr: sympy.Expr) -> list[str]:
    return ["    " + line for line in printer.doprint(expr, assign_to=sympy.Symbol(target)).splitlines()]


def _declarations(plan: Plan, computation: Computation) -> list[str]:
    """The named constants a computation uses, and its locals declared a few to a line."""
    names = [name for name, _, _ in plan.unpacking(computation)] + [symbol.name for symbol, _ in computation.temporaries]
    lines = [f"    real(dp), parameter :: {name} = {value}" for name, value in (
        ("pi", "3.14159265358979323846264338327950288_dp"), ("euler_e", "2.71828182845904523536028747135266250_dp"),
    ) if plan.uses(computation, name)]
    declaration = ""
    for name in names:  # lines well inside free form's 132 characters
        if declaration and len(declaration) + len(name) > 100:
            lines.append(declaration)
            declaration = ""
        declaration = f"{declaration}, {name}" if declaration else f"    real(dp) :: {name}"
    return lines + ([declaration] if declaration else [])


def _statements(plan: Plan, printer: FCodePrinter, computation: Computation) -> list[str]:
    """The locals read from state and p (1-based), the temporaries, the outputs."""
    lines = [f"    {name} = {source}({index + 1})" for name, source, index in plan.unpacking(computation)]
    for symbol, expr in computation.temporaries:
        lines += _assign(printer, symbol.name, expr)
    for array, index, expr in computation.outputs:
        lines += _assign(printer, f"{array}({', '.join(str(i + 1) for i in index)})", expr)
    return lines


def _body(plan: Plan, printer: FCodePrinter, computation: Computation) -> list[str]:
    computation = named_constants(computation)
    return _declarations(plan, computation) + _statements(plan, printer, computation)


def _arguments(plan: Plan) -> list[str]:
    return [
        "    real(dp), intent(in) :: t, mu",
        f"    real(dp), intent(in) :: state({2 * plan.n}), p({len(plan.parameter_names)})",
    ]


def _explicit_subroutines(plan: Plan, printer: FCodePrinter) -> list[str]:
    """rhs and multipliers from the explicit formulas."""
    n, m = plan.n, plan.m
    return [
        "",
        "  subroutine rhs(t, state, mu, p, dstate, info)",
        *_arguments(plan),
        f"    real(dp), intent(out) :: dstate({2 * n})",
        "    integer, intent(out) :: info",
        *_body(plan, printer, plan.dynamics),
        f"    dstate(1:{n}) = state({n + 1}:{2 * n})",
        "    info = 0",
        "  end subroutine rhs",
        "",
        "  subroutine multipliers(t, state, mu, p, lam, info)",
        *_arguments(plan),
        f"    real(dp), intent(out) :: lam({m})",
        "    integer, intent(out) :: info",
        *_body(plan, printer, plan.multipliers),  # type: ignore[arg-type]
        "    info = 0",
        "  end subroutine multipliers",
    ]


def _solve_linear_subroutine(size: int) -> list[str]:
    """solve_linear: Gaussian elimination with partial pivoting on a size x size system."""
    return [
        "",
        "  ! Gaussian elimination with partial pivoting: a x = b, x returned in b; info = 1 if a is singular.",
        "  subroutine solve_linear(a, b, info)",
        f"    real(dp), intent(inout) :: a({size}, {size}), b({size})",
        "    integer, intent(out) :: info",
        f"    real(dp) :: row({size}), swap, factor",
        "    integer :: i, k, pivot",
        "    info = 0",
        f"    do k = 1, {size}",
        f"      pivot = k - 1 + maxloc(abs(a(k:{size}, k)), dim=1)",
        "      if (.not. (abs(a(pivot, k)) > 0.0_dp)) then",
        "        info = 1",
        "        return",
        "      end if",
        "      if (pivot /= k) then",
        "        row = a(k, :)",
        "        a(k, :) = a(pivot, :)",
        "        a(pivot, :) = row",
        "        swap = b(k)",
        "        b(k) = b(pivot)",
        "        b(pivot) = swap",
        "      end if",
        f"      do i = k + 1, {size}",
        "        factor = a(i, k) / a(k, k)",
        f"        a(i, k + 1:{size}) = a(i, k + 1:{size}) - factor * a(k, k + 1:{size})",
        "        b(i) = b(i) - factor * b(k)",
        "      end do",
        "    end do",
        f"    do i = {size}, 1, -1",
        f"      b(i) = (b(i) - sum(a(i, i + 1:{size}) * b(i + 1:{size}))) / a(i, i)",
        "    end do",
        "  end subroutine solve_linear",
    ]


def _mass_matrix_subroutines(plan: Plan, printer: FCodePrinter) -> list[str]:
    """solve_linear and linear_system (assembles [M -J^T; J 0]), and rhs and multipliers from its solution."""
    n, m, size = plan.n, plan.m, plan.size
    dynamics = named_constants(plan.dynamics)
    return [
        *_solve_linear_subroutine(size),
        "",
        "  ! [ddot(q), Lambda] of [M -J^T; J 0] x = [F; -c]",
        "  subroutine linear_system(t, state, mu, p, aug_rhs, info)",
        *_arguments(plan),
        f"    real(dp), intent(out) :: aug_rhs({size})",
        "    integer, intent(out) :: info",
        f"    real(dp) :: aug_matrix({size}, {size})",
        *_declarations(plan, dynamics),
        "    aug_matrix = 0.0_dp",
        *_statements(plan, printer, dynamics),
        "    call solve_linear(aug_matrix, aug_rhs, info)",
        "  end subroutine linear_system",
        "",
        "  subroutine rhs(t, state, mu, p, dstate, info)",
        *_arguments(plan),
        f"    real(dp), intent(out) :: dstate({2 * n})",
        "    integer, intent(out) :: info",
        f"    real(dp) :: solution({size})",
        "    call linear_system(t, state, mu, p, solution, info)",
        f"    dstate(1:{n}) = state({n + 1}:{2 * n})",
        f"    dstate({n + 1}:{2 * n}) = solution(1:{n})",
        "  end subroutine rhs",
        "",
        "  subroutine multipliers(t, state, mu, p, lam, info)",
        *_arguments(plan),
        f"    real(dp), intent(out) :: lam({m})",
        "    integer, intent(out) :: info",
        f"    real(dp) :: solution({size})",
        "    call linear_system(t, state, mu, p, solution, info)",
        f"    lam = solution({n + 1}:{size}) * exp(mu * t)",
        "  end subroutine multipliers",
    ]


def _residuals_subroutine(plan: Plan, printer: FCodePrinter) -> list[str]:
    """residuals: the constraints and their time derivatives."""
    n, m = plan.n, plan.m
    return [
        "",
        "  subroutine residuals(t, state, p, pos_residual, vel_residual)",
        "    real(dp), intent(in) :: t",
        f"    real(dp), intent(in) :: state({2 * n}), p({len(plan.parameter_names)})",
        f"    real(dp), intent(out) :: pos_residual({m}), vel_residual({m})",
        *_body(plan, printer, plan.residuals),
        "  end subroutine residuals",
    ]
