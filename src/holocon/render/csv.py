"""Solutions as CSV: a header row, then every sample of every solution (one block per mu)."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence

from holocon.columns import SOLVE_RESERVED, column
from holocon.model import Solution


def render_csv(solutions: Sequence[Solution]) -> str:
    """Columns system, mu, t and every sample key (a coordinate named system or t as coordinate.NAME); full double precision."""
    keys = list(solutions[0].samples)
    stream = io.StringIO()
    writer = csv.writer(stream, lineterminator="\n")
    # only a coordinate's key is a bare name (the others are dot(q) and lambda_k), so only it can collide
    writer.writerow(["system", "mu", "t", *(column(key, "coordinate", SOLVE_RESERVED) for key in keys)])
    for solution in solutions:
        for i, t in enumerate(solution.times):
            writer.writerow([solution.system.name, repr(float(solution.mu)), repr(t), *(repr(solution.samples[key][i]) for key in keys)])
    return stream.getvalue()
