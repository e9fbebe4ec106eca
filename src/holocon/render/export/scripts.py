"""What the Julia and Octave exports share: 1-based arrays, functions returning new vectors, backslash for the
linear system. A Dialect holds where the two differ in the shared functions; julia.py and octave.py add the rest."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from holocon.render.export.plans import Computation, Plan, named_constants


@dataclass(frozen=True)
class Dialect:
    """The spelling of one scripting language in the shared function bodies."""

    printer: object  # a sympy CodePrinter (doprint)
    end: str  # after a statement: ";" to keep Octave quiet, "" in Julia
    open: str  # array indexing brackets: "[" "]" in Julia, "(" ")" in Octave
    close: str
    column: str  # zeros(k{column}): a column vector
    constants: frozenset | None  # the number symbols printed as named constants (None: the printer's own)
    function: Callable[[str, str, str, Sequence[str], str], list[str]]  # (name, arguments, result, lines, doc) -> lines

    def zeros(self, count: int) -> str:
        """A column of zeros."""
        return f"zeros({count}{self.column})"

    def element(self, array: str, where: str) -> str:
        """array[where] / array(where)."""
        return f"{array}{self.open}{where}{self.close}"


def body(plan: Plan, dialect: Dialect, computation: Computation) -> list[str]:
    """A function body: the state entries and parameters it reads, the temporaries, the outputs (1-based)."""
    if dialect.constants is not None:
        computation = named_constants(computation, dialect.constants)
    lines = ["    euler_e = exp(1.0)"] if dialect.constants is not None and plan.uses(computation, "euler_e") else []
    lines += [f"    {name} = {dialect.element(source, str(index + 1))}{dialect.end}" for name, source, index in plan.unpacking(computation)]
    for symbol, expr in computation.temporaries:
        lines.append(f"    {symbol.name} = {dialect.printer.doprint(expr)}{dialect.end}")  # type: ignore[attr-defined]
    for array, index, expr in computation.outputs:
        where = ", ".join(str(i + 1) for i in index)
        lines.append(f"    {dialect.element(array, where)} = {dialect.printer.doprint(expr)}{dialect.end}")  # type: ignore[attr-defined]
    return lines


ARGUMENTS = "t, state, mu, p"


def explicit_functions(plan: Plan, dialect: Dialect) -> list[str]:
    """rhs and multipliers from the explicit formulas."""
    n, m, end = plan.n, plan.m, dialect.end
    out = dialect.function("rhs", ARGUMENTS, "dstate", [
        f"    dstate = {dialect.zeros(2 * n)}{end}",
        f"    {dialect.element('dstate', f'1:{n}')} = {dialect.element('state', f'{n + 1}:{2 * n}')}{end}",
        *body(plan, dialect, plan.dynamics),
    ], "d(state)/dt = [dot(q); ddot(q)] at time t (a state on the constraint manifold).")
    out += dialect.function("multipliers", ARGUMENTS, "lam", [
        f"    lam = {dialect.zeros(m)}{end}", *body(plan, dialect, plan.multipliers),  # type: ignore[arg-type]
    ], "lambda_1..lambda_m at time t (a state on the constraint manifold).")
    return out


def linear_system_function(plan: Plan, dialect: Dialect) -> list[str]:
    """linear_system: [M -J^T; J 0] assembled and solved by backslash."""
    size, end = plan.size, dialect.end
    return dialect.function("linear_system", ARGUMENTS, "solution", [
        f"    aug_matrix = zeros({size}, {size}){end}",
        f"    aug_rhs = {dialect.zeros(size)}{end}",
        *body(plan, dialect, plan.dynamics),
        f"    solution = aug_matrix \\ aug_rhs{end}",
    ], "[ddot(q); Lambda]: the solution of [M -J^T; J 0] x = [F; -c].")


def residuals_function(plan: Plan, dialect: Dialect, result: str) -> list[str]:
    """residuals: the constraints and their time derivatives, returned as `result`."""
    m, end = plan.m, dialect.end
    lines = [f"    pos_residual = {dialect.zeros(m)}{end}", f"    vel_residual = {dialect.zeros(m)}{end}", *body(plan, dialect, plan.residuals)]
    return dialect.function("residuals", "t, state, p", result, lines,
                            "(f_k(q, t), J dot(q) + df_k/dt): both vanish on the constraint manifold.")


def joined(lines: Sequence[str]) -> str:
    """The source text: the lines, one newline at the end."""
    return "\n".join(lines).rstrip("\n") + "\n"
