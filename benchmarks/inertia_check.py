"""CPU time of the initial state's inertia check (numeric/initial.py:_inertia_warning) against the whole
consistent_initial_state, at each file's initial values: medians of 5 rounds of 300 calls."""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable

import numpy as np

from holocon.io.load import load_system
from holocon.numeric import initial
from holocon.numeric.model import build_numeric_model


def _median_cpu(function: Callable[[], object], calls: int = 300, rounds: int = 5) -> float:
    """The median over rounds of the CPU seconds per call."""
    times = []
    for _ in range(rounds):
        start = time.process_time()
        for _ in range(calls):
            function()
        times.append((time.process_time() - start) / calls)
    return sorted(times)[rounds // 2]


def main(paths: list[str]) -> None:
    """Print one table row per system file."""
    print("| system | consistent_initial_state, whole (us CPU) | of which the inertia check (us CPU) |")
    print("|---|---|---|")
    for path in paths:
        system = load_system(path)
        model = build_numeric_model(system)
        p = np.array([float(parameter.value) for parameter in system.parameters])
        values = {key: float(value) for key, value in system.initial.items()}
        state = initial.consistent_initial_state(model, p, values)
        jacobian = model.jacobian_matrix(0.0, state.q, p)
        whole = _median_cpu(functools.partial(initial.consistent_initial_state, model, p, values))
        check = _median_cpu(functools.partial(initial._inertia_warning, model, p, 0.0, state.q, state.qd, jacobian))
        print(f"| {system.name} | {whole * 1e6:.0f} | {check * 1e6:.0f} |")


if __name__ == "__main__":
    main(sys.argv[1:] or ["systems/double-pendulum.yaml", "systems/four-bar.yaml"])
