"""JSON output of json-output.md: one document per derivation or solution."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from holocon import __version__
from holocon.columns import SOLVE_RESERVED, column
from holocon.columns import notes as column_notes
from holocon.model import Derivation, System

if TYPE_CHECKING:
    import sympy

# holocon.io.expr and render.sections (sympy) are imported by the derivation documents only: a cached solve
# writes its JSON without sympy.


def _number(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def _header(kind: str, system: System) -> dict[str, Any]:
    """The keys every document starts with: what it is, which holocon wrote it, and about which system."""
    return {
        "format": kind,
        "version": 1,
        "holocon": __version__,
        "system": system.name,
        "title": system.title,
        "source": system.source,
    }


def derivation_document(derivation: Derivation) -> dict[str, Any]:
    """The derivation as the JSON-ready mapping of json-output.md."""
    system = derivation.system
    names = system.coordinate_names
    # mass matrices, equations and the canonical part print the same expressions again (365 prints of 139
    # distinct ones for the 6-chain)
    from holocon.io.expr import text_printer
    from holocon.render.sections import implicit_note

    text = text_printer()
    document: dict[str, Any] = {
        **_header("holocon/derivation", system),
        "time": system.time.name,
        "coordinates": list(names),
        "independent": [q.name for q in derivation.independent],
        "parameters": {p.name: _number(p.value) for p in system.parameters},
        "mu": "mu" if derivation.mu_value is None else derivation.mu_value,
        "lagrangian": text(derivation.lagrangian),
        "constraints": [text(f) for f in system.constraints],
        "equations": _equations(derivation.equations, text),
        "accelerations": dict(zip(names, map(text, derivation.accelerations))),
        "multipliers": dict(zip(system.multiplier_names, map(text, derivation.multipliers))),
        "constraint_forces": dict(zip(names, map(text, derivation.constraint_forces))),
        "momenta": dict(zip(names, map(text, derivation.momenta))),
        "dependent_velocities": {text(k): text(v) for k, v in derivation.dependent_velocities.items()},
        "mu_zero": {
            "accelerations": dict(zip(names, map(text, derivation.mu_zero.accelerations))),
            "multipliers": dict(zip(system.multiplier_names, map(text, derivation.mu_zero.multipliers))),
            "agrees_with_natural_lagrangian": derivation.mu_zero.agrees_with_natural_lagrangian,
        },
        # the results above that are shorter written through the file's definitions, in those forms
        "abbreviated": _abbreviated(derivation, text),
        # M qdd - J^T Lambda = forcing, J qdd = -constraint_bias (always present; the only form of the
        # accelerations when "form" is "mass_matrix", where accelerations and multipliers are {})
        "form": derivation.form,
        # why the accelerations are left implicit and how to get them ("" in the explicit form)
        "form_note": implicit_note(derivation) if derivation.form == "mass_matrix" else "",
        "mass_matrix": _rows(derivation.mass_matrix, text),
        "forcing": dict(zip(names, map(text, derivation.forcing))),
        "constraint_jacobian": _rows(derivation.constraint_jacobian, text),
        "constraint_bias": list(map(text, derivation.constraint_bias)),
    }
    if derivation.canonical is not None:
        document.update(canonical_document(derivation.canonical, text))
    units = system.units
    if units:  # a system without units keeps today's document, key for key
        document["units"] = units_document(system, units)
    return document


def units_document(system: System, units: Mapping[str, str]) -> dict[str, Any]:
    """The `units` object of a derivation: System.units grouped as the document's own keys (a key only where known)."""
    names = system.coordinate_names

    def group(keys: dict[str, str]) -> dict[str, str]:
        # document key -> System.units key; absent where the unit cannot be derived (a name without unit)
        return {name: units[key] for name, key in keys.items() if key in units}

    document: dict[str, Any] = {key: units[name] for key, name in
                                (("time", system.time.name), ("energy", "energy"), ("mu", "mu")) if name in units}
    document.update({
        "coordinates": group({q: q for q in names}),
        "velocities": group({q: f"dot({q})" for q in names}),
        "accelerations": group({q: f"ddot({q})" for q in names}),
        "multipliers": group({name: name for name in system.multiplier_names}),
        # f_k: the unit of the k-th entry of "constraints" (its lhs - rhs)
        "constraints": group({f"f_{k + 1}": f"f_{k + 1}" for k in range(len(system.constraints))}),
        "constraint_forces": group({q: f"Q({q})" for q in names}),
        "momenta": group({q: f"p({q})" for q in names}),
        "parameters": group({p.name: p.name for p in system.parameters}),
        "definitions": group({name: name for name, _ in system.definitions}),
    })
    return document


def _abbreviated(derivation: Derivation, text: Callable[[object], str]) -> dict[str, Any]:
    """The definitions and the results written through them (Derivation.abbreviated), grouped as the expanded keys."""
    document: dict[str, Any] = {
        "definitions": {name: text(value) for name, value in derivation.system.definitions},
        "accelerations": {}, "multipliers": {}, "constraint_forces": {}, "mu_zero": {"accelerations": {}, "multipliers": {}},
    }
    for key, value in derivation.abbreviated.items():
        *group, name = key.split(".")
        target = document
        for part in group:
            target = target[part]
        target[name] = text(value)
    return document


def _equations(equations, text: Callable[[sympy.Expr], str]) -> list[dict[str, str]]:
    return [{"coordinate": e.coordinate.name, "lhs": text(e.lhs), "rhs": text(e.rhs)} for e in equations]


def _rows(matrix: sympy.Matrix, text: Callable[[sympy.Expr], str]) -> list[list[str]]:
    return [[text(entry) for entry in matrix.row(i)] for i in range(matrix.rows)]


def _texts(pairs, text: Callable[[sympy.Expr], str]) -> dict[str, str]:
    return {text(key): text(value) for key, value in pairs}


def _legendre_document(
    transform, note: str, text: Callable[[sympy.Expr], str]
) -> tuple[dict[str, Any], list[dict[str, str]]]:
    """A Legendre transform as the `hamiltonian` mapping and the `hamilton_equations` list."""
    if transform is None:
        document = {"available": False, "note": note, "momenta": {}, "velocities": {}, "hamiltonian": None}
        return {**document, "form": None, "implicit": None}, []
    import sympy

    velocities = [sympy.Symbol(f"dot({q.name})") for q in transform.coordinates]
    momenta = _texts(zip(transform.momentum_symbols, transform.momenta), text)
    if getattr(transform, "implicit", False):
        # no inversion of M: the explicit keys are null, the implicit form has its own mapping
        document = {"available": True, "note": note, "momenta": momenta, "velocities": None, "hamiltonian": None,
                    "form": "implicit", "implicit": _implicit_document(transform, text)}
        return document, []
    document = {
        "available": True,
        "note": note,
        "momenta": momenta,
        "velocities": _texts(zip(velocities, transform.velocities), text),
        "hamiltonian": text(transform.hamiltonian),
        "form": "explicit",
        "implicit": None,
    }
    equations = [
        {
            "coordinate": e.coordinate.name,
            "momentum": e.momentum.name,
            "dot_coordinate": text(e.coordinate_rate),
            "dot_momentum": text(e.momentum_rate),
        }
        for e in transform.equations
    ]
    return document, equations


def _implicit_document(transform, text: Callable[[sympy.Expr], str]) -> dict[str, Any]:
    """The implicit form of a Legendre transform: M dot(q) = p exp(-mu t) - a, H and Hamilton's equations at dot(q)."""
    return {
        "reason": transform.reason,
        "mass_matrix": _rows(transform.mass_matrix, text),
        "velocity_equations": {q.name: text(rhs) for q, rhs in zip(transform.coordinates, transform.velocity_rhs)},
        "hamiltonian": text(transform.hamiltonian),
        "hamilton_equations": [
            {"coordinate": e.coordinate.name, "momentum": e.momentum.name, "dot_coordinate": text(e.coordinate_rate),
             "dot_momentum": text(e.momentum_rate)}
            for e in transform.equations
        ],
    }


def canonical_document(canonical, text: Callable[[sympy.Expr], str] | None = None) -> dict[str, Any]:
    """The keys `hamiltonian`, `hamilton_equations`, `reduced`, `energy` of a holocon.symbolic.canonical.Canonical."""
    if text is None:
        from holocon.io.expr import to_text as text
    hamiltonian, equations = _legendre_document(canonical.hamiltonian.transform, canonical.hamiltonian.note, text)
    hamiltonian["multipliers"] = {f"lambda_{k + 1}": text(value) for k, value in enumerate(canonical.hamiltonian.multipliers)}
    reduced = canonical.reduced
    reduced_hamiltonian, reduced_equations = _legendre_document(reduced.hamiltonian, reduced.hamiltonian_note, text)
    energy = canonical.energy
    available = getattr(energy, "available", True)

    def text_or_none(expr: sympy.Expr | None) -> str | None:
        return None if expr is None else text(expr)

    return {
        "hamiltonian": hamiltonian,
        "hamilton_equations": equations,
        "reduced": {
            "available": reduced.available,
            "note": reduced.note,
            "independent": [q.name for q in reduced.independent],
            "dependent": _texts(reduced.dependent.items(), text),
            "lagrangian": None if reduced.lagrangian is None else text(reduced.lagrangian),
            "equations": _equations(reduced.equations, text),
            "accelerations": {q.name: text(a) for q, a in zip(reduced.independent, reduced.accelerations)},
            "hamiltonian": reduced_hamiltonian if reduced.available else None,
            "hamilton_equations": reduced_equations,
        },
        "energy": {
            "available": available,
            "note": getattr(energy, "note", ""),
            "source": energy.source,
            "kinetic": text_or_none(energy.kinetic),
            "potential": text_or_none(energy.potential),
            "energy": text_or_none(energy.energy),
            "rate": {
                "dissipation": text_or_none(energy.dissipation),
                "forces": text_or_none(energy.forces),
                "constraints": text_or_none(energy.constraints),
                "constraints_in_multipliers": text_or_none(energy.constraints_in_multipliers),
                "explicit_time": text_or_none(energy.explicit_time),
                "remainder": text_or_none(energy.remainder),
                "total": text_or_none(energy.rate),
            } if available else None,
            "energy_function": text_or_none(energy.energy_function),
            "energy_function_rate": {
                "explicit_time": text_or_none(energy.energy_function_explicit_time),
                "forces": text_or_none(energy.energy_function_forces),
                "constraints": text_or_none(energy.energy_function_constraints),
                "total": text_or_none(energy.energy_function_rate),
            } if available else None,
        },
    }


def dumps(document: dict[str, Any], lines: bool = False) -> str:
    """Serialize a document: indented, or on one line for JSON Lines."""
    if lines:
        return json.dumps(document, separators=(",", ":"), allow_nan=False) + "\n"
    return json.dumps(document, indent=2, allow_nan=False) + "\n"


def render_derivation(derivation: Derivation, lines: bool = False) -> str:
    """The derivation as JSON text (one line when `lines`)."""
    return dumps(derivation_document(derivation), lines)


def _json_safe(value: Any) -> Any:
    """Diagnostics as JSON values: finite floats, None for NaN/inf, nested mappings and lists kept."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return _number(float(value)) if isinstance(value, float) else int(value)
    if isinstance(value, dict) or hasattr(value, "items"):
        return {str(key): _json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(item) for item in value]
    return str(value)


def _closed_text(expr: object) -> str:
    """A closed-form expression in holocon's language: as printed when cached, else printed now (imports sympy)."""
    if isinstance(getattr(expr, "text", None), str):
        return expr.text
    from holocon.io.expr import to_text

    return to_text(expr)


def solution_document(solution) -> dict[str, Any]:
    """A holocon.model.Solution as the JSON-ready mapping of json-output.md (`holocon solve`)."""
    system = solution.system
    closed = solution.closed_form
    samples: dict[str, Any] = {"t": [_number(t) for t in solution.times]}
    # a coordinate named t (with another time variable) must not replace the time axis: it is coordinate.t
    keys = {name: column(name, "coordinate", SOLVE_RESERVED) for name in solution.samples}
    samples.update({keys[name]: [_number(v) for v in values] for name, values in solution.samples.items()})
    renames = {name: key for name, key in keys.items() if key != name}
    document = {
        **_header("holocon/solution", system),
        "mu": float(solution.mu),
        "parameters": {name: _number(value) for name, value in solution.parameters.items()},
        "initial": {name: _number(value) for name, value in solution.initial.items()},
        "closed_form": None if closed is None else {name: _closed_text(expr) for name, expr in closed.items()},
        "samples": samples,
        "diagnostics": _json_safe(dict(solution.diagnostics)),
        "warnings": [*solution.warnings, *column_notes(renames)],
    }
    units = system.units
    if units:  # a system without units keeps today's document, key for key
        document["units"] = _sample_units(system, units, keys)
    return document


def _sample_units(system, units: Mapping[str, str], keys: Mapping[str, str]) -> dict[str, str]:
    """Sample key ("t", "x", "dot(x)", "lambda_1") -> its unit, for the samples whose unit is known."""
    # a System (solve after derive) names its time by a symbol, the cached solve's SystemInfo by text
    time = system.time.name if hasattr(system, "time") else system.time_name
    document = {"t": units[time]} if time in units else {}
    document.update({keys[name]: units[name] for name in keys if name in units})
    return document


def render_solution(solution, lines: bool = False) -> str:
    """A solution as JSON text (one line when `lines`)."""
    return dumps(solution_document(solution), lines)


def render_solutions(solutions, lines: bool = False) -> str:
    """Several solutions of one system (several --mu): one line each for JSON Lines, else a `holocon/solutions` document."""
    solutions = list(solutions)
    if lines:
        return "".join(render_solution(solution, lines=True) for solution in solutions)
    if len(solutions) == 1:
        return render_solution(solutions[0])
    return dumps({"format": "holocon/solutions", "version": 1, "holocon": __version__,
                  "solutions": [solution_document(solution) for solution in solutions]})
