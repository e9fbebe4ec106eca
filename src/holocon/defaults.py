"""Defaults shared by the library and the command line, importable without numpy or scipy."""

from __future__ import annotations

METHODS = ("auto", "closed-form", "numeric")
INTEGRATOR = "DOP853"
# --integrator: auto is DOP853, switching to LSODA where stiffness shows (holocon.numeric.integrate); the others are scipy's.
INTEGRATORS = ("auto", "DOP853", "RK45", "RK23", "Radau", "BDF", "LSODA")
# --evaluator: how a solve evaluates its equations; auto is numpy, then heyoka's compiled function from the step where
# compiling pays for the rest (holocon.numeric.jit; heyoka is the optional `fast` extra)
EVALUATORS = ("auto", "numpy", "heyoka")
# Points per curve of --plot, from the integrator's dense output: more than a plot's width in pixels,
# so curves are smooth whatever --samples is (which stays the number of table/CSV/JSON rows).
PLOT_POINTS = 2001
# DOP853 is of order 8, so tight tolerances cost few extra steps; 1e-10 keeps the global error of a
# typical run near 1e-9 relative (the closed forms are matched to 1e-8), and atol 1e-12 bounds the
# error of components that pass through zero (a disk starting from rest).
DEFAULT_RTOL = 1e-10
DEFAULT_ATOL = 1e-12
DEFAULT_T_END = 10.0
DEFAULT_SAMPLES = 101
DEFAULT_BATCH_SIZE = 512  # sweep runs integrated together: bounds the memory; the results do not depend on it
