"""JSON output of json-output.md: one document per derivation or solution."""

from __future__ import annotations

import json
import math
from typing import Any

from holocon import __version__
from holocon.expr import to_text
from holocon.model import Derivation


def _number(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def derivation_document(derivation: Derivation) -> dict[str, Any]:
    """The derivation as the JSON-ready mapping of json-output.md."""
    system = derivation.system
    names = system.coordinate_names
    document: dict[str, Any] = {
        "format": "holocon/derivation",
        "version": 1,
        "holocon": __version__,
        "system": system.name,
        "title": system.title,
        "source": system.source,
        "time": system.time.name,
        "coordinates": list(names),
        "independent": [q.name for q in derivation.independent],
        "parameters": {p.name: _number(p.value) for p in system.parameters},
        "mu": "mu" if derivation.mu_value is None else derivation.mu_value,
        "lagrangian": to_text(derivation.lagrangian),
        "constraints": [to_text(f) for f in system.constraints],
        "equations": [
            {"coordinate": e.coordinate.name, "lhs": to_text(e.lhs), "rhs": to_text(e.rhs)} for e in derivation.equations
        ],
        "accelerations": dict(zip(names, map(to_text, derivation.accelerations))),
        "multipliers": dict(zip(system.multiplier_names, map(to_text, derivation.multipliers))),
        "constraint_forces": dict(zip(names, map(to_text, derivation.constraint_forces))),
        "momenta": dict(zip(names, map(to_text, derivation.momenta))),
        "dependent_velocities": {to_text(k): to_text(v) for k, v in derivation.dependent_velocities.items()},
        "mu_zero": {
            "accelerations": dict(zip(names, map(to_text, derivation.mu_zero.accelerations))),
            "multipliers": dict(zip(system.multiplier_names, map(to_text, derivation.mu_zero.multipliers))),
            "agrees_with_natural_lagrangian": derivation.mu_zero.agrees_with_natural_lagrangian,
        },
    }
    return document


def dumps(document: dict[str, Any], lines: bool = False) -> str:
    """Serialize a document: indented, or on one line for JSON Lines."""
    if lines:
        return json.dumps(document, separators=(",", ":"), allow_nan=False) + "\n"
    return json.dumps(document, indent=2, allow_nan=False) + "\n"


def render_derivation(derivation: Derivation, lines: bool = False) -> str:
    """The derivation as JSON text (one line when `lines`)."""
    return dumps(derivation_document(derivation), lines)
