"""Initial states whose given velocities the unknown ones complete (_given_velocities_kept): one run at a time,
a batch, the batch with those velocities routed to the single-run code, and an older initial.py's batch.

    python benchmarks/partial_velocities.py [--runs 400] [--repeats 7] [--baseline OLD/initial.py]

The Cartesian double pendulum (systems/double-pendulum.yaml), x1 in [0.3, 0.9] with the file's x2 = 1.2 and
dot(x1) = 0.8, dot(y1) on the first rod (to 16 digits): no two unknown velocities have an invertible block, so the
batch solves the lower ones by least squares. Cases: "partial" (dot(x2), dot(y2) solved), "partial+dot(x2)"
(dot(x2) = 0.1 given, dot(y2) solved) and "solved" (dot(y1) not given: the invertible-block path, for scale).
Prints the medians of CPU and wall time per run, interleaved over the repeats (each way first in turn); with --baseline, the older batch's
time and how many runs it refused or projected (it gives other states, so no bit comparison).
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _timed(function: Callable[[list, list], list], values: list, overrides: list) -> tuple[float, float, list]:
    """CPU and wall seconds of one call, and its result."""
    cpu, wall = time.process_time(), time.perf_counter()
    result = function(values, overrides)
    return time.process_time() - cpu, time.perf_counter() - wall, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--baseline", type=Path, help="An older initial.py whose batch to time next to this one's.")
    args = parser.parse_args()

    import numpy as np

    from holocon.errors import HoloconError
    from holocon.io.load import load_system
    from holocon.numeric import initial
    from holocon.numeric.cached import numeric_model

    old = None
    if args.baseline is not None:
        spec = importlib.util.spec_from_file_location("holocon.numeric.initial_baseline", args.baseline)
        assert spec is not None and spec.loader is not None
        old = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = old
        spec.loader.exec_module(old)
    system = load_system(REPO / "systems" / "double-pendulum.yaml")
    model = numeric_model(system, True)
    numbers = initial.parameter_values(system, {})
    p = np.array([numbers[parameter.name] for parameter in system.parameters])

    def runs(case: str) -> tuple[list[dict[str, float]], list[list[str]]]:
        given = []
        for x1 in np.linspace(0.3, 0.9, args.runs):
            values = {"x1": float(x1), "dot(x1)": 0.8}
            if case != "solved":
                values["dot(y1)"] = float(-x1 * 0.8 / -math.sqrt(1 - x1 * x1))
            if case == "partial+dot(x2)":
                values["dot(x2)"] = 0.1
            given.append(values)
        return [initial.initial_values(system, numbers, values) for values in given], [list(values) for values in given]

    def one_at_a_time(values: list, overrides: list) -> list:
        states = []
        for v, o in zip(values, overrides):
            try:
                states.append(initial.consistent_initial_state(model, p, v, o))
            except HoloconError as error:
                states.append(error)
        return states

    def outcome(states: list) -> str:
        refused = sum(isinstance(state, HoloconError) for state in states)
        projected = sum(not isinstance(state, HoloconError) and any("projected" in note for note in state.warnings) for state in states)
        return f"{refused} refused, {projected} projected"

    def same(a: object, b: object) -> bool:
        if isinstance(a, HoloconError) or isinstance(b, HoloconError):
            return type(a) is type(b) and (a.message, a.hint) == (b.message, b.hint)  # type: ignore[union-attr]
        return (a.q.tobytes(), a.qd.tobytes(), a.warnings) == (b.q.tobytes(), b.qd.tobytes(), b.warnings)  # type: ignore[attr-defined]

    cases = {case: runs(case) for case in ("solved", "partial", "partial+dot(x2)")}
    times: dict[tuple[str, str], list[tuple[float, float]]] = {}
    notes: dict[tuple[str, str], str] = {}
    identical: dict[str, bool] = {}
    singles: dict[str, list] = {}
    ways: dict[str, Callable[[list, list], list]] = {
        "one at a time": one_at_a_time,
        "batch": lambda values, overrides: initial.consistent_initial_states(model, [p] * len(values), values, overrides),
    }
    def routed(values: list, overrides: list) -> list:
        # the batch with the kept velocities left to the single-run code (_velocities per run), as before they
        # were vectorised: what _batch_kept saves
        kept = initial._batch_kept
        initial._batch_kept = lambda *arguments: []  # type: ignore[assignment]
        try:
            return initial.consistent_initial_states(model, [p] * len(values), values, overrides)
        finally:
            initial._batch_kept = kept

    ways["batch, routed"] = routed
    if old is not None:
        ways["baseline batch"] = lambda values, overrides: old.consistent_initial_states(model, [p] * len(values), values, overrides)
    order = list(ways)
    for repeat in range(args.repeats):
        for case, (values, overrides) in cases.items():
            results = {}
            rotated = order[repeat % len(order):] + order[: repeat % len(order)]  # each way first in turn
            # one at a time is 30 times slower: timed on the first repeat only, its states compared every time
            for way in rotated if repeat == 0 else [way for way in rotated if way != "one at a time"]:
                function = ways[way]
                cpu, wall, results[way] = _timed(function, values, overrides)
                times.setdefault((case, way), []).append((cpu / len(values), wall / len(values)))
                notes[(case, way)] = outcome(results[way])
            if repeat == 0:
                singles[case] = results["one at a time"]
            identical[case] = identical.get(case, True) and all(
                same(a, b) and same(a, c) for a, b, c in zip(singles[case], results["batch"], results["batch, routed"]))
    print(f"{'case':16} {'way':15} {'ms/run cpu':>10} {'(wall)':>8}  outcome")
    for case in cases:
        for way in order:
            measured = times[(case, way)]
            cpu = 1e3 * statistics.median(value for value, _ in measured)
            wall = 1e3 * statistics.median(value for _, value in measured)
            print(f"{case:16} {way:15} {cpu:10.3f} {wall:8.3f}  {notes[(case, way)]}")
    print("batch == batch, routed == one at a time, to the bit:", identical)


if __name__ == "__main__":
    main()
