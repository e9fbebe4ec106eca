"""Projection onto the constraint manifold: Gauss-Newton steps with J on f(q, t) = 0, then the minimum-norm
velocity correction onto J qd + df/dt = 0.

holocon.numeric.integrate projects one state with this module's `project`; holocon.numeric.ensemble projects
a batch of runs with the same steps, iteration count and tolerance (PROJECTION_ITERATIONS, POSITION_TOLERANCE),
but in its own batched arithmetic (sums in a fixed order, its stacked solve), so that a run's result does not
depend on the batch it is in: the two agree to rounding, not bit for bit, and keep their own linear algebra.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from holocon.numeric.model import NumericModel

PROJECTION_ITERATIONS = 8  # Gauss-Newton steps onto f(q, t) = 0 at most
POSITION_TOLERANCE = 1e-15  # |f| relative to max(1, |q|) at which the position steps stop


def project(model: NumericModel, t: float, q: np.ndarray, qd: np.ndarray, p: np.ndarray | Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """The nearest state on the manifold: Gauss-Newton on f(q, t) = 0, then qd onto J qd + df/dt = 0 (minimum norm).

    p: a vector, or the same numbers as Python floats (what the generated functions convert a vector to anyway)."""
    if not model.m:
        return q, qd
    q = q.copy()
    for _ in range(PROJECTION_ITERATIONS):
        f = model.constraint_values(t, q, p)
        if np.abs(f).max() <= POSITION_TOLERANCE * max(1.0, float(np.abs(q).max())):
            break
        q -= minimum_norm(model.jacobian_matrix(t, q, p), f)
    jacobian = model.jacobian_matrix(t, q, p)
    qd = qd - minimum_norm(jacobian, jacobian @ qd + model.rate_values(t, q, p))
    return q, qd


def minimum_norm(jacobian: np.ndarray, right: np.ndarray) -> np.ndarray:
    """The least-norm x with J x = right, J^T (J J^T)^-1 right, for J of full row rank; lstsq (SVD) where J J^T is singular.

    The normal equations took 0.3 ms for the 100-chain's 100 x 200 J where lstsq took 2.2 ms (same step to 5e-13);
    the steps are corrections of ~1e-10, so squaring J's condition number costs nothing visible.
    """
    try:
        return jacobian.T @ np.linalg.solve(jacobian @ jacobian.T, right)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(jacobian, right, rcond=None)[0]
