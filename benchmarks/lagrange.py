"""The reference pipeline a user would write instead of holocon, for the n-chain of chain.py.

    python benchmarks/lagrange.py derive N    # LagrangesMethod: form_lagranges_equations() + rhs()
    python benchmarks/lagrange.py solve N     # ... + lambdify(cse=True) + solve_ivp over [0, 10], rtol = atol = 1e-9

Prints one JSON line on stdout with the time of each stage (seconds, measured inside the process)
and, for solve, the largest position-constraint residual |f_k| over the 101 output samples.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from chain import MU, Chain, lagranges_method, parameter_values

T_END = 10.0
TOLERANCE = 1e-9


def chain_residual(n: int, positions) -> float:
    """max |(x_i - x_(i-1))^2 + (y_i - y_(i-1))^2 - l_i^2| over the samples (columns of positions)."""
    import numpy as np

    x = np.vstack([np.zeros(positions.shape[1]), positions[0::2]])
    y = np.vstack([np.zeros(positions.shape[1]), positions[1::2]])
    lengths = np.array(Chain(n).lengths)[:, None]
    return float(np.max(np.abs(np.diff(x, axis=0) ** 2 + np.diff(y, axis=0) ** 2 - lengths**2)))


def run(mode: str, n: int) -> dict[str, float]:
    """Run the pipeline up to `mode` and return its stage timings."""
    started = time.perf_counter()
    method, q, qd, t, mu, parameters = lagranges_method(n)
    method.form_lagranges_equations()
    rhs = method.rhs()
    result = {"form_rhs": time.perf_counter() - started}
    if mode == "derive":
        return result

    import numpy as np
    import sympy
    from scipy.integrate import solve_ivp

    started = time.perf_counter()
    # state symbols instead of functions of t, so that lambdify sees plain arguments
    q_symbols = sympy.symbols(f"q0:{2 * n}")
    u_symbols = sympy.symbols(f"u0:{2 * n}")
    replace = {**dict(zip(qd, u_symbols)), **dict(zip(q, q_symbols))}
    # [qd; qdd]; the rows after are the multipliers. xreplace, not subs: the replacement is exact and subs
    # spent ~5 s of n = 4's 5.4 s lambdify stage (and minutes at n = 8) on checks it does not need here.
    state_rhs = rhs[: 4 * n, :].xreplace(replace)
    function = sympy.lambdify([t, q_symbols, u_symbols, mu, parameters], state_rhs, modules="numpy", cse=True)
    result["lambdify"] = time.perf_counter() - started

    values = parameter_values(n)
    p = np.array([values["g"], *[values[f"{kind}{i}"] for i in range(1, n + 1) for kind in ("m", "l")]])
    y0 = np.concatenate([np.array([c for point in Chain(n).initial_positions() for c in point]), np.zeros(2 * n)])

    def derivative(time_: float, y: np.ndarray) -> np.ndarray:
        return np.asarray(function(time_, y[: 2 * n], y[2 * n :], MU, p), dtype=float).reshape(4 * n)

    started = time.perf_counter()
    solution = solve_ivp(derivative, (0.0, T_END), y0, rtol=TOLERANCE, atol=TOLERANCE, t_eval=np.linspace(0.0, T_END, 101))
    result["integrate"] = time.perf_counter() - started
    result["steps"] = int(solution.nfev)
    result["max_constraint_residual"] = chain_residual(n, solution.y[: 2 * n])
    return result


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] not in ("derive", "solve") or not sys.argv[2].isdigit():
        sys.exit("usage: python benchmarks/lagrange.py derive|solve N")
    print(json.dumps(run(sys.argv[1], int(sys.argv[2]))))
