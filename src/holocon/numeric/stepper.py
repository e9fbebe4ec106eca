"""scipy's DOP853 with a leaner step: the same arithmetic, fewer Python and numpy calls per stage (holocon.numeric.integrate).

scipy's RungeKutta step slices K[:s].T and A[s, :s] and multiplies numpy scalars anew at every stage of every
step; here those views and the stage times' coefficients are made once per solver, and each stage's sum is
scaled and offset in place. Every number is computed by the same operation on the same operands as in scipy
(the same np.dot on the same views, the same scalar products, the error norm as numpy.linalg.norm computes
it), so the steps, the evaluation count and the dense output are scipy's to the last bit; tests compare them
with scipy's own solver. Dense output, step size selection and the solver's attributes are inherited.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.integrate import DOP853

try:
    from scipy.integrate._ivp.rk import MAX_FACTOR, MIN_FACTOR, SAFETY  # the step size control's own constants
except ImportError:  # a scipy that moved them: LeanDOP853 then takes scipy's own steps
    MAX_FACTOR = MIN_FACTOR = SAFETY = None

# what a subclass relies on: scipy's names for the tableau and the solver state (checked once per solver)
REQUIRED_ATTRIBUTES = ("A", "B", "C", "E3", "E5", "K", "n_stages", "h_abs", "max_step", "direction", "t_bound",
                       "error_exponent", "rtol", "atol", "f", "y", "t")


class LeanDOP853(DOP853):
    """DOP853 whose _step_impl takes the same steps as scipy's with fewer numpy and Python calls per stage."""

    # set by the caller when fun(t, y, out) writes its value into out and returns it: the inner stages are then
    # evaluated into their rows of K instead of copied there
    fills_rows = False

    def __init__(self, fun: Callable[[float, np.ndarray], np.ndarray], t0: float, y0: np.ndarray, t_bound: float,
                 **options: Any) -> None:
        super().__init__(fun, t0, y0, t_bound, **options)
        # a scipy whose DOP853 lacks what the lean steps read takes its own steps (the same numbers, more calls)
        self.lean = SAFETY is not None and all(hasattr(self, name) for name in REQUIRED_ATTRIBUTES)
        if not self.lean:
            return
        K, A = self.K, self.A
        # (K[:s].T, A[s, :s], C[s]) as scipy's rk_step forms them per stage: the same views, made once
        self.stages = tuple((K[:s].T, A[s, :s], self.C[s], K[s]) for s in range(1, self.n_stages))
        self.final = K[:-1].T
        self.transposed = K.T

    def _error_norm(self, h: Any, scale: np.ndarray) -> Any:
        """DOP853._estimate_error_norm of self.K, numpy.linalg.norm written out (x.dot(x), its sqrt, squared)."""
        err5 = np.dot(self.transposed, self.E5) / scale
        err3 = np.dot(self.transposed, self.E3) / scale
        err5_norm_2 = np.sqrt(err5.dot(err5)) ** 2
        err3_norm_2 = np.sqrt(err3.dot(err3)) ** 2
        if err5_norm_2 == 0 and err3_norm_2 == 0:
            return 0.0
        denom = err5_norm_2 + 0.01 * err3_norm_2
        return np.abs(h) * err5_norm_2 / np.sqrt(denom * len(scale))

    def _stages(self, t: Any, y: np.ndarray, h: Any) -> tuple[np.ndarray, np.ndarray]:
        """scipy's rk_step on self.K: the stages, y_new and f_new."""
        K, fun, fills = self.K, self.fun, self.fills_rows
        K[0] = self.f
        for left, a, c, row in self.stages:
            dy = np.dot(left, a)
            dy *= h  # np.dot(...) * h, in place
            dy += y  # y + dy (addition commutes exactly)
            if fills:
                fun(t + c * h, dy, row)
            else:
                row[...] = fun(t + c * h, dy)
        y_new = y + h * np.dot(self.final, self.B)
        f_new = fun(t + h, y_new)
        K[-1] = f_new
        return y_new, f_new

    def _step_impl(self) -> tuple[bool, str | None]:
        """RungeKutta._step_impl with the stages above."""
        if not self.lean:
            return super()._step_impl()
        t, y = self.t, self.y
        max_step, rtol, atol = self.max_step, self.rtol, self.atol
        min_step = 10 * np.abs(np.nextafter(t, self.direction * np.inf) - t)
        if self.h_abs > max_step:
            h_abs = max_step
        elif self.h_abs < min_step:
            h_abs = min_step
        else:
            h_abs = self.h_abs
        step_accepted = step_rejected = False
        while not step_accepted:
            if h_abs < min_step:
                return False, self.TOO_SMALL_STEP
            h = h_abs * self.direction
            t_new = t + h
            if self.direction * (t_new - self.t_bound) > 0:
                t_new = self.t_bound
            h = t_new - t
            h_abs = np.abs(h)
            y_new, f_new = self._stages(t, y, h)
            scale = atol + np.maximum(np.abs(y), np.abs(y_new)) * rtol
            error_norm = self._error_norm(h, scale)
            if error_norm < 1:
                factor = MAX_FACTOR if error_norm == 0 else min(MAX_FACTOR, SAFETY * error_norm ** self.error_exponent)
                if step_rejected:
                    factor = min(1, factor)
                h_abs *= factor
                step_accepted = True
            else:
                h_abs *= max(MIN_FACTOR, SAFETY * error_norm ** self.error_exponent)
                step_rejected = True
        self.h_previous = h
        self.y_old = y
        self.t = t_new
        self.y = y_new
        self.h_abs = h_abs
        self.f = f_new
        return True, None
