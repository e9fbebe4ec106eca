"""Solutions as CSV: a header row, then every sample of every solution (one block per mu)."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence

from holocon.model import Solution


def render_csv(solutions: Sequence[Solution]) -> str:
    """Columns system, mu, t and every sample key; numbers with full double precision."""
    keys = list(solutions[0].samples)
    stream = io.StringIO()
    writer = csv.writer(stream, lineterminator="\n")
    writer.writerow(["system", "mu", "t", *keys])
    for solution in solutions:
        for i, t in enumerate(solution.times):
            writer.writerow([solution.system.name, repr(float(solution.mu)), repr(t), *(repr(solution.samples[key][i]) for key in keys)])
    return stream.getvalue()
