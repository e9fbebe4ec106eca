"""The text renderer: plain ASCII in the input language, styled unicode with ANSI codes, golden files."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest
import sympy
from conftest import SYSTEMS_DIR, derived, loaded
from update_golden import GOLDEN_DIR, UPDATE_HINT, golden_outputs

from holocon.errors import UsageError
from holocon.io.expr import Namespace, parse_expression
from holocon.render import text
from holocon.symbolic.derive import derive

DISK = str(SYSTEMS_DIR / "disk.yaml")


def disk_namespace() -> tuple[Namespace, dict[str, sympy.Symbol]]:
    """A namespace for reading the disk's printed expressions back, with independent real symbols."""
    names = {n: sympy.Symbol(n, real=True) for n in ("y", "theta", "m", "R", "g", "alpha", "t", "mu", "lambda_1")}
    velocities = {q: sympy.Symbol(f"dot({q})", real=True) for q in ("y", "theta")}
    accelerations = {q: sympy.Symbol(f"ddot({q})", real=True) for q in ("y", "theta")}
    return Namespace(names, velocities, accelerations), names


def section_lines(report: str, title_start: str) -> list[str]:
    """The rows (stripped) of the plain section whose title starts with `title_start`."""
    blocks = report.split("\n\n")
    for block in blocks:
        lines = block.strip("\n").split("\n")
        if lines[0].startswith(title_start):
            return [line.strip() for line in lines[2:]]
    raise AssertionError(f"no section {title_start!r} in:\n{report}")


def value_of(rows: list[str], lhs: str, namespace: Namespace) -> sympy.Expr:
    """The right-hand side of the row `lhs = ...` (or `lhs [unit] = ...`), parsed back with holocon's parser."""
    matches = [row.split(" = ", 1)[1] for row in rows if re.match(re.escape(lhs) + r"( \[[^]]+\])? = ", row)]
    assert len(matches) == 1, f"expected one row '{lhs} = ...' in {rows}"
    return parse_expression(matches[0], namespace)


def test_plain_output_is_ascii_without_escape_codes(system_path: Path) -> None:
    report = text.render_derivation(derived(str(system_path)), styled=False)
    assert report.isascii()
    assert "\x1b" not in report
    for heading in ("System", "Lagrangian", "Constraints", "Equations of motion", "Accelerations", "Multipliers",
                    "Constraint forces", "Canonical momenta", "Limit mu -> 0"):
        assert f"\n{heading}" in "\n" + report, heading


def test_disk_plain_text_has_the_papers_results() -> None:
    report = text.render_derivation(derived(DISK), styled=False)
    namespace, s = disk_namespace()
    dot = namespace.velocities
    m, R, g, alpha, t, mu = (s[n] for n in ("m", "R", "g", "alpha", "t", "mu"))

    accelerations = section_lines(report, "Accelerations")
    theta_dd = value_of(accelerations, "ddot(theta)", namespace)
    assert sympy.simplify(theta_dd - (2 * g * sympy.sin(alpha) / (3 * R) - mu * dot["theta"])) == 0
    y_dd = value_of(accelerations, "ddot(y)", namespace)
    assert sympy.simplify(y_dd - (2 * g * sympy.sin(alpha) / 3 - R * mu * dot["theta"])) == 0

    multiplier = value_of(section_lines(report, "Multipliers"), "lambda_1", namespace)
    assert sympy.simplify(multiplier - (-m * g * sympy.sin(alpha) * sympy.exp(mu * t) / 3)) == 0

    momenta = section_lines(report, "Canonical momenta")
    assert sympy.simplify(value_of(momenta, "p_y", namespace) - m * dot["y"] * sympy.exp(mu * t)) == 0
    p_theta = value_of(momenta, "p_theta", namespace)
    assert sympy.simplify(p_theta - m * R**2 * dot["theta"] * sympy.exp(mu * t) / 2) == 0

    limit = section_lines(report, "Limit mu -> 0")
    assert sympy.simplify(value_of(limit, "ddot(theta)", namespace) - 2 * g * sympy.sin(alpha) / (3 * R)) == 0
    assert sympy.simplify(value_of(limit, "lambda_1", namespace) + m * g * sympy.sin(alpha) / 3) == 0
    assert "agrees with the natural Lagrangian L0: yes" in limit

    equations = section_lines(report, "Equations of motion")
    assert any(row.startswith("y:") and row.endswith("= lambda_1") for row in equations), equations
    assert any(row.startswith("theta:") and row.endswith("= -R*lambda_1") for row in equations), equations
    assert "f_1: -R*theta + y = 0" in section_lines(report, "Constraints")
    assert any(re.fullmatch(r"m = 1\.0 kg +\(mass of the disk\)", row) for row in section_lines(report, "System"))


def test_styled_output_has_ansi_codes_and_unicode() -> None:
    report = text.render_derivation(derived(DISK), styled=True, width=100)
    assert "\x1b[" in report
    assert "\u03b8\u0308" in report  # theta with a combining diaeresis: θ̈
    assert "\u03b8\u0307" in report  # θ̇
    assert "\u03bb\u2081" in report  # λ₁
    assert "dot(" not in report and "Derivative" not in report


def test_styled_dots_on_subscripted_names() -> None:
    report = text.render_derivation(derived(str(SYSTEMS_DIR / "atwood.yaml")), styled=True, width=120)
    assert "y\u0307\u2081" in report  # ẏ₁: the dot on y, not on the 1


def test_sections_are_selected_by_name_in_the_given_order() -> None:
    report = text.render_derivation(derived(DISK), styled=False, sections=["momenta", "multipliers"])
    assert report.index("Canonical momenta") < report.index("Multipliers")
    assert "Accelerations" not in report and "System" not in report
    with pytest.raises(UsageError, match="unknown section 'hamiltonain'"):
        text.render_derivation(derived(DISK), styled=False, sections=["hamiltonain"])


def test_control_characters_in_user_text_do_not_reach_the_terminal() -> None:
    derivation = derived(DISK)
    system = dataclasses.replace(derivation.system, title="red \x1b[31malert\x07")
    report = text.render_derivation(dataclasses.replace(derivation, system=system), styled=False)
    assert "\x1b" not in report and "\x07" not in report
    assert "red \\x1b[31malert\\x07" in report


def test_forced_mu_is_shown_as_a_number() -> None:
    report = text.render_derivation(derive(loaded(DISK), mu=0.1), styled=False)
    assert any(re.fullmatch(r"mu \[1/s\] = 0\.1 +\(forced\)", row) for row in section_lines(report, "System"))
    assert "ddot(theta) [rad/s^2] = -dot(theta)/10 + 2*g*sin(alpha)/(3*R)" in section_lines(report, "Accelerations")


def test_plain_text_matches_golden(system_path: Path) -> None:
    name = f"{system_path.stem}.txt"
    golden = GOLDEN_DIR / name
    if not golden.exists():
        pytest.fail(f"missing golden file tests/golden/{name}: {UPDATE_HINT}")
    expected = golden.read_text(encoding="utf-8")
    actual = golden_outputs(derived(str(system_path)), system_path)[name]
    assert actual == expected, f"tests/golden/{name} differs from the output; if the change is intended, {UPDATE_HINT}"
