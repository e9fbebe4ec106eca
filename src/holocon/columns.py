"""Output column names that never collide: user names that equal a reserved column are written qualified.

Tabular and JSON outputs have columns of their own (a sweep's run, status and message; a solution's t).
A user name is an identifier (letters, digits, _), so it never contains a dot, and no reserved column does:
a coordinate or parameter whose name is a reserved column of the output is written as `coordinate.NAME`
or `parameter.NAME` (as a swept initial value is `initial.NAME`), with a note saying so. Derived columns
(`dot(NAME)`, `min(NAME)`, ...) contain parentheses and keep the plain name inside them.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping

# the columns each command writes itself, in every one of its formats (the same names in CSV, JSON and Parquet)
SOLVE_RESERVED = frozenset({"system", "mu", "t"})
SWEEP_RESERVED = frozenset({"run", "t", "mu", "status", "message", "constraint_residual", "velocity_residual", "energy_drift"})


def column(name: str, kind: str, reserved: Collection[str]) -> str:
    """The column of a user name of `kind` ("coordinate" or "parameter"): the name, or `kind.name` where it is reserved."""
    return f"{kind}.{name}" if name in reserved else name


def renamed(names: Iterable[tuple[str, str]], reserved: Collection[str]) -> dict[str, str]:
    """(kind, name) pairs -> the columns of those whose name is reserved (the others keep their name)."""
    return {name: column(name, kind, reserved) for kind, name in names if name in reserved}


def notes(renames: Mapping[str, str]) -> list[str]:
    """One note per renamed column, for stderr or a document's warnings."""
    return [f"'{name}' is written as the column '{new}' ('{name}' is a column of its own in this output)" for name, new in renames.items()]
