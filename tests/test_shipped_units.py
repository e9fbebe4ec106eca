"""Every shipped system file gives a unit to each parameter, coordinate and the time, and passes the dimension check.

The files are systems/*.yaml (the built-in systems), tests/systems/*.yaml and the tutorial's docs/examples/wedge.yaml.
A file that lost a unit would load with a partial-units warning, one with a wrong dimension would be refused: both
fail here, so every shipped file is checked in CI. The disk's units are the issue's worked example.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from helpers import REPO, SYSTEMS_DIR, invoke, run_holocon

from holocon.errors import SystemFileError
from holocon.io.load import load_system, load_system_text

SHIPPED = sorted(SYSTEMS_DIR.glob("*.yaml")) + sorted((REPO / "tests" / "systems").glob("*.yaml"))
SHIPPED.append(REPO / "docs" / "examples" / "wedge.yaml")
IDS = [str(path.relative_to(REPO)) for path in SHIPPED]
TUTORIAL = REPO / "docs" / "tutorial.md"
FORMAT = REPO / "docs" / "system-format.md"
# Short text in parentheses at the end of a description: how the files wrote units before they had `unit:`.
PROSE_UNIT = re.compile(r"\([^()]{1,20}\)\s*$")


def test_the_shipped_files_are_all_here():
    assert len(SHIPPED) == 25 + 5 + 1


@pytest.mark.parametrize("path", SHIPPED, ids=IDS)
def test_every_name_has_a_unit_and_nothing_is_missing(path: Path):
    system = load_system(path)
    units = system.units
    assert system.warnings == ()
    assert units[system.time.name] == "s"
    for q in system.coordinate_names:
        assert units[q] in {"m", "rad"}, q  # the shipped files are SI: lengths and angles only
        assert units[f"dot({q})"] == units[q] + "/s"
        assert units[f"ddot({q})"] == units[q] + "/s^2"
        assert units[f"p({q})"], q
        assert units[f"Q({q})"], q
    for parameter in system.parameters:
        assert parameter.unit, parameter.name
        assert units[parameter.name] == parameter.unit
        assert not PROSE_UNIT.search(parameter.description), (parameter.name, parameter.description)
    for name, _ in system.definitions:
        assert units[name], name
    for k in range(1, len(system.constraints) + 1):
        assert units[f"lambda_{k}"], k
        assert units[f"f_{k}"], k
    assert units["energy"] == "J"
    assert units["mu"] == "1/s"


def test_the_disk_has_the_units_of_the_issue():
    system = load_system("disk")
    units = system.units
    assert units["lambda_1"] == "N"  # energy / [y - R*theta] = J/m
    assert units["ddot(theta)"] == "rad/s^2"
    assert units["ddot(y)"] == "m/s^2"
    assert units["f_1"] == "m"
    assert units["Q(y)"] == "N"
    assert {p.name: p.unit for p in system.parameters} == {"m": "kg", "R": "m", "g": "m/s^2", "alpha": "rad"}
    assert {p.name: p.description for p in system.parameters}["m"] == "mass of the disk"


def test_units_that_involve_radians_and_fractions():
    # A torque for an angle and the helix's pitch in m/rad: the radians stay in the text.
    assert load_system("cylinders").units["Q(phi)"] == "J/rad"
    helix = load_system("helix")
    assert {p.name: p.unit for p in helix.parameters}["c"] == "m/rad"
    varying = load_system("varying-length")
    assert {p.name: p.unit for p in varying.parameters}["epsilon"] == "1"
    assert varying.units["lambda_1"] == "N"


def test_every_shipped_file_passes_holocon_check_in_a_subprocess():
    result = run_holocon("check", *(str(path) for path in SHIPPED), text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.count(": ok (") == len(SHIPPED)
    assert "warning" not in result.stderr


def test_a_shipped_file_with_one_unit_removed_warns():
    text = (SYSTEMS_DIR / "disk.yaml").read_text(encoding="utf-8")
    text = text.replace("{value: 9.81, unit: m/s^2, description:", "{value: 9.81, description:")
    system = load_system_text(text, "disk.yaml")
    assert len(system.warnings) == 1
    assert "g (parameter)" in system.warnings[0]


def test_a_shipped_file_with_one_mistake_is_refused_at_its_term():
    text = (SYSTEMS_DIR / "disk.yaml").read_text(encoding="utf-8")
    assert "kinetic: m*dot(y)**2/2 + m*R**2*dot(theta)**2/4" in text
    text = text.replace("kinetic: m*dot(y)**2/2 + m*R**2*dot(theta)**2/4", "kinetic: m*dot(y)**2/2 + m*R**2*theta**2/4")
    line = text.splitlines().index("kinetic: m*dot(y)**2/2 + m*R**2*theta**2/4") + 1
    with pytest.raises(SystemFileError) as raised:
        load_system_text(text, "disk.yaml")
    message = raised.value.format()
    assert f"disk.yaml:{line}:{len('kinetic: m*dot(y)**2/2 + ') + 1}:" in message
    assert "m*R**2*theta**2/4" in message
    assert "dot(theta)" in message


def _tutorial_mistake() -> tuple[str, str]:
    """The tutorial's one-mistake wedge file and what `holocon check` prints for it."""
    wedge = (REPO / "docs" / "examples" / "wedge.yaml").read_text(encoding="utf-8")
    wrong = wedge.replace("kinetic: m*(dot(x)**2 + dot(y)**2)/2", "kinetic: m*(x**2 + dot(y)**2)/2")
    assert wrong != wedge
    return wedge, wrong


def test_the_tutorial_and_the_format_show_what_check_prints_for_the_mistake(tmp_path, monkeypatch):
    _, wrong = _tutorial_mistake()
    (tmp_path / "wedge.yaml").write_text(wrong, encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    result = invoke("check", "wedge.yaml")
    assert result.exit_code == 1
    printed = result.stderr
    block = "$ holocon check wedge.yaml\n" + printed
    assert block in TUTORIAL.read_text(encoding="utf-8"), "docs/tutorial.md is stale: paste the check output again"
    assert printed in FORMAT.read_text(encoding="utf-8"), "docs/system-format.md is stale: paste the check output again"


def _first_constraint_line(text: str) -> int | None:
    """The index of the first constraint's line ('  - lhs = rhs') of a system file, or None when it has none."""
    lines = text.splitlines()
    if "constraints:" not in lines:
        return None
    index = lines.index("constraints:") + 1
    assert lines[index].startswith("  - ") and " = " in lines[index], lines[index]
    return index


@pytest.mark.parametrize("path", SHIPPED, ids=IDS)
def test_a_forgotten_dot_in_any_shipped_file_is_refused(path: Path):
    # The units of every shipped file are complete enough that the check sees a velocity written as a position.
    text = path.read_text(encoding="utf-8")
    start = text.index("\nkinetic:")
    found = re.compile(r"dot\((\w+)\)").search(text, start)
    assert found is not None
    wrong = text[: found.start()] + found.group(1) + text[found.end():]
    with pytest.raises(SystemFileError) as raised:
        load_system_text(wrong, path.name)
    message = raised.value.format()
    assert "dimension" in message and ("in 'kinetic'" in message or "in 'potential'" in message), message
    assert raised.value.position is not None


@pytest.mark.parametrize("path", SHIPPED, ids=IDS)
def test_a_constraint_with_a_time_added_in_any_shipped_file_is_refused(path: Path):
    text = path.read_text(encoding="utf-8")
    index = _first_constraint_line(text)
    if index is None:
        pytest.skip("no constraint")
    lines = text.splitlines(keepends=True)
    lines[index] = lines[index].replace(" = ", " + t = ", 1)
    with pytest.raises(SystemFileError) as raised:
        load_system_text("".join(lines), path.name)
    assert raised.value.position is not None and raised.value.position.line == index + 1, raised.value.format()
    assert "constraint 1" in raised.value.format()
