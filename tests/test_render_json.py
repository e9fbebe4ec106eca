"""The JSON renderer against json-output.md: every key, its type, and every expression read back."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import sympy
from conftest import derived

from holocon.io.expr import Namespace, parse_expression
from holocon.model import Derivation
from holocon.render import json as render_json

TOP_KEYS = {
    "format": str, "version": int, "holocon": str, "system": str, "source": str, "time": str, "coordinates": list,
    "independent": list, "parameters": dict, "mu": (str, int, float), "lagrangian": str, "constraints": list,
    "equations": list, "accelerations": dict, "multipliers": dict, "constraint_forces": dict, "momenta": dict,
    "mu_zero": dict, "form": str, "form_note": str,
}


def names_of(derivation: Derivation) -> list[str]:
    """Every plain name an expression may contain: coordinates, parameters, t, mu, lambda_k."""
    system = derivation.system
    return [*system.coordinate_names, *(p.name for p in system.parameters), system.time.name, "mu", *system.multiplier_names]


def engine_symbols(derivation: Derivation) -> dict[str, sympy.Symbol]:
    """Name -> the engine's own Symbol, for plain names and dot(q)/ddot(q)."""
    system = derivation.system
    symbols = [*system.coordinates, *system.velocities, *system.accelerations, *(p.symbol for p in system.parameters),
               system.time, system.mu, *derivation.multiplier_symbols]
    return {symbol.name: symbol for symbol in symbols}


def from_sympify(text: str, derivation: Derivation) -> sympy.Expr:
    """Read an expression back with sympify (dot and ddot as Functions), then map to the engine's symbols."""
    dot, ddot = sympy.Function("dot"), sympy.Function("ddot")
    local = {name: sympy.Symbol(name) for name in names_of(derivation)}
    local.update(dot=dot, ddot=ddot)
    expr = sympy.sympify(text, locals=local)
    engine = engine_symbols(derivation)
    applications = {call: engine[f"{call.func.__name__}({call.args[0].name})"] for call in expr.atoms(dot, ddot)}
    expr = expr.xreplace(applications)
    return expr.xreplace({s: engine[s.name] for s in expr.free_symbols if s.name in engine})


def namespace_of(derivation: Derivation) -> Namespace:
    """A namespace for holocon's own parser with the engine's symbols."""
    engine = engine_symbols(derivation)
    system = derivation.system
    return Namespace(
        {name: engine[name] for name in names_of(derivation)},
        {q.name: v for q, v in zip(system.coordinates, system.velocities)},
        {q.name: a for q, a in zip(system.coordinates, system.accelerations)},
    )


def same(a: sympy.Expr, b: sympy.Expr) -> bool:
    """Exactly equal, or equal after simplification."""
    return a == b or sympy.simplify(a - b) == 0


def expression_pairs(document: dict, derivation: Derivation) -> list[tuple[str, str, sympy.Expr]]:
    """(where, text, engine expression) for every expression in the document."""
    system = derivation.system
    names = system.coordinate_names
    mult = system.multiplier_names
    pairs = [("lagrangian", document["lagrangian"], derivation.lagrangian)]
    pairs += [(f"constraints[{i}]", text, f) for i, (text, f) in enumerate(zip(document["constraints"], system.constraints))]
    for i, (entry, equation) in enumerate(zip(document["equations"], derivation.equations)):
        pairs += [(f"equations[{i}].lhs", entry["lhs"], equation.lhs), (f"equations[{i}].rhs", entry["rhs"], equation.rhs)]
    for key, values, keys in (
        ("accelerations", derivation.accelerations, names), ("multipliers", derivation.multipliers, mult),
        ("constraint_forces", derivation.constraint_forces, names), ("momenta", derivation.momenta, names),
    ):
        pairs += [(f"{key}.{k}", document[key][k], v) for k, v in zip(keys, values)]
    limit = document["mu_zero"]
    pairs += [(f"mu_zero.accelerations.{k}", limit["accelerations"][k], v) for k, v in zip(names, derivation.mu_zero.accelerations)]
    pairs += [(f"mu_zero.multipliers.{k}", limit["multipliers"][k], v) for k, v in zip(mult, derivation.mu_zero.multipliers)]
    return pairs


def test_json_has_every_key_with_the_right_type(system_path: Path) -> None:
    derivation = derived(str(system_path))
    document = json.loads(render_json.render_derivation(derivation))
    for key, kind in TOP_KEYS.items():
        assert key in document, key
        assert isinstance(document[key], kind), (key, document[key])
    system = derivation.system
    assert document["format"] == "holocon/derivation" and document["version"] == 1
    assert document["mu"] == "mu" and document["time"] == system.time.name
    assert document["coordinates"] == list(system.coordinate_names)
    assert set(document["independent"]) <= set(document["coordinates"])
    assert all(isinstance(name, str) for name in document["coordinates"] + document["independent"])
    assert list(document["parameters"]) == [p.name for p in system.parameters]
    assert all(v is None or isinstance(v, (int, float)) for v in document["parameters"].values())
    assert all(isinstance(f, str) for f in document["constraints"]) and len(document["constraints"]) == len(system.constraints)
    assert [e["coordinate"] for e in document["equations"]] == document["coordinates"]
    assert all(isinstance(e["lhs"], str) and isinstance(e["rhs"], str) for e in document["equations"])
    explicit = document["form"] == "explicit"
    # the mass-matrix form (the rigid triangle) leaves accelerations and multipliers to the linear system, and says why
    assert document["form"] in ("explicit", "mass_matrix")
    assert (document["form_note"] == "") == explicit
    assert explicit or (
        ("estimated at" in document["form_note"] or "operations, more than" in document["form_note"]) and "use --explicit" in document["form_note"]
    )
    solved = ("accelerations", "constraint_forces") if explicit else ()
    for key in (*solved, "momenta"):
        assert list(document[key]) == document["coordinates"], key
        assert all(isinstance(v, str) for v in document[key].values()), key
    assert list(document["multipliers"]) == (list(system.multiplier_names) if explicit else [])
    limit = document["mu_zero"]
    assert list(limit["accelerations"]) == (document["coordinates"] if explicit else [])
    assert list(limit["multipliers"]) == (list(system.multiplier_names) if explicit else [])
    assert isinstance(limit["agrees_with_natural_lagrangian"], bool)


@pytest.mark.slow
def test_every_expression_reads_back_through_sympify_and_holocons_parser(system_path: Path) -> None:
    derivation = derived(str(system_path))
    document = json.loads(render_json.render_derivation(derivation))
    namespace = namespace_of(derivation)
    for where, text, expected in expression_pairs(document, derivation):
        assert same(from_sympify(text, derivation), sympy.sympify(expected)), f"{where}: sympify({text!r})"
        assert same(parse_expression(text, namespace), sympy.sympify(expected)), f"{where}: parse_expression({text!r})"


def test_json_and_jsonl_agree(system_path: Path) -> None:
    derivation = derived(str(system_path))
    lines = render_json.render_derivation(derivation, lines=True)
    assert lines.endswith("\n") and lines.count("\n") == 1
    assert json.loads(lines) == json.loads(render_json.render_derivation(derivation))


def test_disk_multiplier_string_is_the_papers() -> None:
    from conftest import SYSTEMS_DIR

    derivation = derived(str(SYSTEMS_DIR / "disk.yaml"))
    document = json.loads(render_json.render_derivation(derivation))
    m, g, alpha, t, mu = sympy.symbols("m g alpha t mu")
    read = sympy.sympify(document["multipliers"]["lambda_1"], locals={"m": m, "g": g, "alpha": alpha, "t": t, "mu": mu})
    assert read == -m * g * sympy.sin(alpha) * sympy.exp(mu * t) / 3
    assert document["dependent_velocities"] == {"dot(y)": "R*dot(theta)"}
