"""derive's skipped steps (session 13, H2) against the steps they replace, in one process, on the inputs a derive gives them.

For each file: every (field, numerator, denominator) that rational.lowest_terms receives, timed through field.new
(sympy's gcd) and lowest_terms; every (value, fraction) that simplify.known_fraction receives, timed through
cancel_fraction(value) (the conversion it replaces) and known_fraction. CPU seconds, minimum of 5, sympy's cache
cleared before each pass. Usage: python benchmarks/skipped_steps.py FILE...
"""

from __future__ import annotations

import contextlib
import io
import sys
import time
from collections.abc import Callable, Sequence

from sympy.core.cache import clear_cache

import holocon
import holocon.symbolic.derive as derive_module
from holocon.symbolic import rational, simplify


def captured(path: str) -> tuple[list[tuple], list[tuple]]:
    """The inputs of lowest_terms and of known_fraction (with a fraction) in one derive of the file."""
    pairs: list[tuple] = []
    knowns: list[tuple] = []
    lowest_terms, known_fraction = rational.lowest_terms, derive_module.known_fraction

    def recorded_lowest_terms(field, numerator, denominator):
        pairs.append((field, numerator, denominator))
        return lowest_terms(field, numerator, denominator)

    def recorded_known_fraction(value, fraction):
        if fraction is not None:
            knowns.append((value, fraction))
        return known_fraction(value, fraction)

    rational.lowest_terms, derive_module.known_fraction = recorded_lowest_terms, recorded_known_fraction
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            holocon.derive(path, use_cache=False)
    finally:
        rational.lowest_terms, derive_module.known_fraction = lowest_terms, known_fraction
    return pairs, knowns


def best(step: Callable[[tuple], object], items: Sequence[tuple], repeats: int = 5) -> float:
    """The least CPU time of `step` over all items, sympy's cache cleared before each pass."""
    times = []
    for _ in range(repeats):
        clear_cache()
        started = time.process_time()
        for item in items:
            step(item)
        times.append(time.process_time() - started)
    return min(times)


def main(paths: Sequence[str]) -> None:
    print("| file (gcds / fractions) | field.new | lowest_terms | saved | cancel_fraction | known_fraction | saved |")
    print("|---|---|---|---|---|---|---|")
    for path in paths:
        pairs, knowns = captured(path)
        new = best(lambda item: item[0].new(item[1], item[2]), pairs)
        lowest = best(lambda item: rational.lowest_terms(*item), pairs)
        converted = best(lambda item: simplify.cancel_fraction(item[0]), knowns)
        known = best(lambda item: simplify.known_fraction(*item), knowns)
        print(f"| {path} ({len(pairs)} / {len(knowns)}) | {new:.3f} | {lowest:.3f} | {new - lowest:.3f} | {converted:.3f} | "
              f"{known:.3f} | {converted - known:.3f} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
