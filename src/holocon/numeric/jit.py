"""A compiled right-hand side for one `holocon solve`: the model's equations JIT-compiled by heyoka, where that pays.

holocon.numeric.integrate evaluates d(q, qd)/dt with numpy: the generated dynamics and one structured linear solve,
some tens of numpy calls per evaluation whatever the system's size. For a large system over a long interval those
calls are most of the solve. One heyoka compiled function of the eliminated equations (holocon.numeric.taylor's, from
the validated generated source, no sympy) does the same in a single call. Compiling costs heyoka's import (which
loads sympy), the elimination on expressions and LLVM's time, so integrate looks every DECISION_STEPS accepted steps
whether it pays, from an estimate that depends on the steps and the system's size only, never on a clock (a solve's
numbers must not depend on the machine's load): the evaluations to come, extrapolated from the rate since the last
look, times the saving per evaluation, against the compilation. Both are modelled from the size of the generated
equations, with constants measured on the reference machine (benchmarks/README.md, "Session 14").

The function's outputs are qd, qdd, f, J qd + df/dt and the elimination's pivots (the elimination is Gaussian without
pivoting in the Taylor engine's fixed order: M first, then the Schur complement J M^-1 J^T, both positive definite
where M is and J has full rank). The residuals after each step come from the last evaluation, at the step's end (the
stepper's FSAL). A pivot that is not positive there returns the rest of the solve to numpy (one that is zero inside a
step makes the accelerations not finite, which fails the solve as numpy's singular matrix does). Results agree with the
numpy evaluation to rounding, not bit for bit: the linear solve is another algorithm. heyoka is optional (`pip install
'holocon[fast]'`); without it every solve evaluates with numpy. Its machine code is compiled in the solving process
and never stored (holocon.numeric.taylor switches heyoka's disk cache off).
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from holocon.errors import UsageError
from holocon.numeric.model import NumericModel

DECISION_STEPS = 20  # a solve looks every this many accepted steps whether compiling would pay for the rest
# The cost model, in microseconds of the reference machine (benchmarks/README.md, "Session 14"): heyoka's import and
# the fixed part of a compilation; LLVM's time per generated operation; numpy's cost per evaluation (fixed, and per
# entry of the dynamics output) against the compiled call's (fixed, and per generated operation)
COMPILE_FIXED_US = 550_000.0
COMPILE_PER_OPERATION_US = 30.0
NUMPY_FIXED_US = 17.6
NUMPY_PER_ENTRY_US = 0.03
COMPILED_FIXED_US = 8.0
COMPILED_PER_OPERATION_US = 0.001


@dataclass(frozen=True)
class CompiledDerivative:
    """heyoka's compiled function of a state y = (q, qd): [qd, qdd, f, J qd + df/dt, pivots], for one mu and p."""

    function: Any  # heyoka cfunc
    pars: np.ndarray | None  # [mu, p...] as far as the function reads them (None where it reads none)
    time_dependent: bool
    n: int
    m: int
    seconds: float  # building the expressions and compiling them

    @property
    def size(self) -> int:
        """The number of outputs."""
        return 3 * self.n + 3 * self.m

    def residual_slices(self) -> tuple[slice, slice, slice]:
        """Where f, J qd + df/dt and the pivots are in the outputs."""
        n, m = self.n, self.m
        return slice(2 * n, 2 * n + m), slice(2 * n + m, 2 * n + 2 * m), slice(2 * n + 2 * m, self.size)


def operations(model: NumericModel) -> int:
    """The size measure of the model's equations that the cost model reads: generated source tokens and elimination updates."""
    from holocon.numeric.ensemble import elimination_plan

    code = model.code
    if code is None:
        return 0
    source = sum(len(code.sources[name]) for name in ("dynamics", "constraints", "jacobian", "constraint_rate"))
    plan, back = elimination_plan(tuple(int(i) for i in model.pattern), model.n + model.m)
    updates = sum(2 * len(columns) + 2 for _, _, columns in plan) + sum(len(columns) + 1 for columns in back)
    return source // 6 + updates


@dataclass(frozen=True)
class Costs:
    """The cost model's estimates for one model, in reference microseconds."""

    saving_us: float  # per evaluation, numpy's against the compiled function's
    compile_us: float  # heyoka's import, the expressions and the compilation

    def pays(self, evaluations: float) -> bool:
        """Whether compiling pays for this many evaluations to come."""
        return evaluations * self.saving_us > self.compile_us


def costs(model: NumericModel) -> Costs | None:
    """The cost model's estimates for this model, or None where it cannot be compiled (heyoka missing, no source)."""
    if model.code is None or importlib.util.find_spec("heyoka") is None:
        return None
    size = operations(model)
    entries = len(model.nonzero) + model.n + model.m
    numpy_us = NUMPY_FIXED_US + NUMPY_PER_ENTRY_US * entries
    compiled_us = COMPILED_FIXED_US + COMPILED_PER_OPERATION_US * size
    return Costs(numpy_us - compiled_us, COMPILE_FIXED_US + COMPILE_PER_OPERATION_US * size)


def compile_derivative(model: NumericModel, mu: float, p: Sequence[float]) -> CompiledDerivative | None:
    """The model's derivative compiled by heyoka for this mu and p, or None where heyoka cannot take the equations."""
    from holocon.numeric.taylor import _expressions, _require_heyoka, equations_on_expressions

    started = time.perf_counter()
    try:
        hy = _require_heyoka()
        e = equations_on_expressions(hy, model)
    except UsageError:  # heyoka missing, or a function it lacks (abs, sign): numpy evaluates
        return None
    n = model.n
    outputs = _expressions(hy, [*e.qd, *e.solution[:n], *e.f, *e.velocity, *e.pivots])
    # opt_level 0 and one JIT thread: a fraction of the default's compile time for about twice its time per call, which
    # pays sooner over the evaluations of one solve (benchmarks/README.md, "Session 14")
    function = hy.cfunc(outputs, [*e.q, *e.qd], compact_mode=True, opt_level=0, parjit=False)
    pars = np.array([mu, *p], dtype=float)[: function.nparams] if function.nparams else None
    return CompiledDerivative(function, pars, bool(function.is_time_dependent), n, model.m, time.perf_counter() - started)
