"""Solutions as CSV: a header row, then every sample of every solution (one block per mu)."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from typing import TYPE_CHECKING

from holocon.columns import SOLVE_RESERVED, column
from holocon.model import Solution, System

if TYPE_CHECKING:
    from holocon.numeric.model import SystemInfo


def labelled(header: str, unit: str) -> str:
    """A column header with its unit in brackets (`x [m]`), or the bare header where the unit is not known."""
    return f"{header} [{unit}]" if unit else header


def time_name(system: System | SystemInfo) -> str:
    """The name of the time variable of a System or of its cached summary (numeric.model.SystemInfo)."""
    return getattr(system, "time_name", None) or system.time.name


def render_csv(solutions: Sequence[Solution]) -> str:
    """Columns system, mu, t and every sample key (a coordinate named system or t as coordinate.NAME); full double precision."""
    keys = list(solutions[0].samples)
    system = solutions[0].system
    units = system.units
    stream = io.StringIO()
    writer = csv.writer(stream, lineterminator="\n")
    # only a coordinate's key is a bare name (the others are dot(q) and lambda_k), so only it can collide
    names = [("mu", "mu"), (time_name(system), "t"), *((key, column(key, "coordinate", SOLVE_RESERVED)) for key in keys)]
    writer.writerow(["system", *(labelled(header, units.get(key, "")) for key, header in names)])
    for solution in solutions:
        for i, t in enumerate(solution.times):
            writer.writerow([solution.system.name, repr(float(solution.mu)), repr(t), *(repr(solution.samples[key][i]) for key in keys)])
    return stream.getvalue()
