"""Periodic time dependence: its period, and the monodromy matrix of linear equations over one period.

The period is read off the expressions: t may occur only inside sin/cos/tan/sec/csc/cot of arguments
linear in t, with frequencies whose ratios are rational (small denominators); the fundamental frequency is
their greatest common divisor. The monodromy matrix Phi(T) of d(dz)/dt = A(t) dz is integrated with
DOP853 together with the path z(t) it is linearized about, so that A(t) is always taken on that path.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import sympy

from holocon.io.expr import as_expr

TRIGONOMETRIC = (sympy.sin, sympy.cos, sympy.tan, sympy.sec, sympy.csc, sympy.cot)
MAX_DENOMINATOR = 64  # frequency ratios p/q with q above this count as incommensurate
RATIO_TOLERANCE = 1e-9


@dataclass(frozen=True)
class TimeDependence:
    """How expressions depend on t: not at all, periodically (period given), or otherwise (reason given)."""

    kind: str  # "none", "periodic" or "other"
    period: float | None = None
    frequencies: tuple[float, ...] = ()
    reason: str = ""


def time_dependence(exprs: Sequence[sympy.Expr], t: sympy.Symbol, numbers: Mapping[sympy.Symbol, sympy.Expr]) -> TimeDependence:
    """Classify the explicit t in exprs (parameters replaced by `numbers`), with the period when periodic."""
    frequencies: list[float] = []
    problems: list[str] = []

    def visit(expr: sympy.Basic) -> None:
        if t not in expr.free_symbols:
            return
        if isinstance(expr, TRIGONOMETRIC):
            rate = sympy.diff(expr.args[0], t)
            if rate.has(t):
                problems.append(f"{expr} has an argument that is not linear in {t}")
                return
            value = complex(sympy.N(rate.xreplace(numbers)))
            if value.imag or not math.isfinite(value.real):
                problems.append(f"the frequency of {expr} is not a real number")
            elif value.real:
                frequencies.append(abs(value.real))
            return
        if expr == t:
            problems.append(f"{t} occurs outside a periodic function")
            return
        for argument in expr.args:
            visit(argument)
            if problems:
                return

    for expr in exprs:
        visit(as_expr(expr))
        if problems:
            return TimeDependence("other", reason=problems[0])
    if not frequencies:
        return TimeDependence("none")
    base = frequencies[0]
    ratios = []
    for frequency in frequencies:
        ratio = Fraction(frequency / base).limit_denominator(MAX_DENOMINATOR)
        if abs(float(ratio) - frequency / base) > RATIO_TOLERANCE * max(1.0, frequency / base):
            return TimeDependence("other", frequencies=tuple(frequencies),
                                  reason=f"the frequencies {base:g} and {frequency:g} rad/s are incommensurate")
        ratios.append(ratio)
    denominator = math.lcm(*(ratio.denominator for ratio in ratios))
    numerators = [ratio.numerator * denominator // ratio.denominator for ratio in ratios]
    fundamental = base * math.gcd(*numerators) / denominator
    return TimeDependence("periodic", 2 * math.pi / fundamental, tuple(sorted(set(frequencies))))


# (t, z) -> (dz/dt, A): the motion and the matrix of its variational equation at that point
Variational = Callable[[float, np.ndarray], tuple[np.ndarray, np.ndarray]]


def monodromy(variational: Variational, z0: np.ndarray, tangent0: np.ndarray, t0: float, period: float,
              rtol: float = 1e-11, atol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """z(t0 + T) and Phi(T) tangent0, integrating dz/dt and d(Phi)/dt = A(t) Phi together (DOP853)."""
    from scipy.integrate import solve_ivp

    size, columns = tangent0.shape

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        z = y[: len(z0)]
        rate, matrix = variational(t, z)
        return np.concatenate([rate, (matrix @ y[len(z0):].reshape(size, columns)).ravel()])

    y0 = np.concatenate([np.asarray(z0, dtype=float), np.asarray(tangent0, dtype=float).ravel()])
    result = solve_ivp(rhs, (t0, t0 + period), y0, method="DOP853", rtol=rtol, atol=atol)
    if not result.success:
        from holocon.errors import SolveError

        raise SolveError(f"the variational equations could not be integrated over one period: {result.message}")
    end = result.y[:, -1]
    return end[: len(z0)], end[len(z0):].reshape(size, columns)
