"""The unit check of system files (issue 24): for each check a correct file and a one-mistake file, refused
at the offending term's line and column with its exact message, through `holocon check`; the derived units
of System.units; the partial-units warning; files without units unchanged."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import invoke, run_holocon

from holocon.errors import SystemFileError
from holocon.io.load import load_system, load_system_text

HEAD = """\
name: bob
coordinates: [x, y]
parameters:
  m: {value: 1.0, unit: kg}
  l: {value: 1.0, unit: m}
  g: {value: 9.81, unit: m/s^2}
units: {x: m, y: m}
"""
KINETIC = "kinetic: m*(dot(x)**2 + dot(y)**2)/2\n"
POTENTIAL = "potential: m*g*y\n"
CONSTRAINT = "constraints:\n  - x**2 + y**2 = l**2\n"
GOOD = HEAD + KINETIC + POTENTIAL + CONSTRAINT


def check(tmp_path: Path, text: str, status: int = 1) -> str:
    """`holocon check` on a file holding `text`: its output with the path shortened to f.yaml."""
    path = tmp_path / "f.yaml"
    path.write_text(text)
    result = invoke("check", str(path))
    assert result.exit_code == status, result.output
    return result.output.replace(str(path), "f.yaml").strip()


# (what, the file, the error line 1, the hint line or None); each file differs from a correct one by one mistake
MISTAKES = [
    (
        "kinetic term without a velocity",
        HEAD + "kinetic: m*x**2/2 + m*dot(y)**2/2\n" + POTENTIAL,
        "f.yaml:8:10: error: in 'kinetic': the term m*x**2/2 has dimension kg*m^2, expected energy kg*m^2/s^2",
        "did you mean dot(x)?",
    ),
    (
        "a dot forgotten inside a term (the issue's example)",
        HEAD + "kinetic: m*(x**2 + dot(y)**2)/2\n" + POTENTIAL,
        "f.yaml:8:13: error: in 'kinetic': the term x**2 has dimension m^2, expected m^2/s^2 as the term dot(y)**2",
        "did you mean dot(x)?",
    ),
    (
        "potential of the wrong dimension",
        HEAD + KINETIC + "potential: m*y\n",
        "f.yaml:9:12: error: in 'potential': the term m*y has dimension kg*m, expected energy kg*m^2/s^2",
        None,
    ),
    (
        "constraint sides",
        HEAD + KINETIC + POTENTIAL + "constraints:\n  - x**2 + y**2 = l\n",
        "f.yaml:11:19: error: the two sides of constraint 1 differ: x**2 + y**2 is m^2, l is m",
        "both sides of an equation have one dimension",
    ),
    (
        "force",
        HEAD + KINETIC + POTENTIAL + "forces:\n  x: -m*g*x\n",
        "f.yaml:11:6: error: in the force on 'x': the term -m*g*x has dimension J, expected N (energy/[x], x in m)",
        "a generalized force on q does work Q*dq: energy per unit of q",
    ),
    (
        "function argument",
        HEAD + KINETIC + "potential: m*g*l*cos(x)\n",
        "f.yaml:9:22: error: in 'potential': the argument x of cos has dimension m, expected 1 (dimensionless)",
        "functions such as sin, exp and log take dimensionless numbers (radians count as dimensionless)",
    ),
    (
        "mu",
        HEAD + "mu: {value: 0.1, unit: m/s}\n" + KINETIC + POTENTIAL,
        "f.yaml:8:24: error: the unit of 'mu' is m/s, of dimension velocity; mu has dimension 1/time (1/s)",
        "mu is a rate: give it in 1/s, 1/min, Hz, ...",
    ),
    (
        "a definition used as it is derived",
        HEAD + "definitions:\n  r2: x**2 + y**2\n" + KINETIC + "potential: m*g*r2\n",
        "f.yaml:11:12: error: in 'potential': the term m*g*r2 has dimension kg*m^3/s^2, expected energy kg*m^2/s^2",
        None,
    ),
    (
        "a definition against its declared unit",
        HEAD.replace("units: {x: m, y: m}", "units: {x: m, y: m, r: cm}") + "definitions:\n  r: sqrt(x**2 + y**2)\n" + KINETIC + POTENTIAL,
        "f.yaml:7:24: error: definition 'r' is in m by its expression, but its unit is given as cm: they differ by a factor of 100",
        "give the unit its expression has, or correct the expression",
    ),
    (
        "a sum inside a definition",
        HEAD + "definitions:\n  r: sqrt(x**2 + y)\n" + KINETIC + POTENTIAL,
        "f.yaml:9:18: error: in definition 'r': the term y has dimension m, expected m^2 as the term x**2",
        None,
    ),
    (
        "a power with a dimensioned exponent",
        HEAD + KINETIC + "potential: m*g*l*(x/l)**y\n",
        "f.yaml:9:25: error: in 'potential': the exponent y has dimension m, expected 1 (dimensionless)",
        None,
    ),
    (
        "a dimensioned base raised to a symbol",
        HEAD.replace("  g: {value: 9.81, unit: m/s^2}", "  g: {value: 9.81, unit: m/s^2}\n  n: {value: 2, unit: 1}")
        + KINETIC + "potential: m*g*y + m*g*l*x**n/l**n\n",
        "f.yaml:10:26: error: in 'potential': x, in m, is raised to the power n, which is not a number",
        "a quantity with a unit can be raised to a number only, such as 2 or 1/2",
    ),
    (
        "mixed scales",
        HEAD.replace("units: {x: m, y: m}", "units: {x: m, y: cm}") + KINETIC,
        "f.yaml:8:25: error: in 'kinetic': the term dot(y)**2 is in cm^2/s^2 and the term dot(x)**2 in m^2/s^2: they differ by a factor of 10000",
        "use one unit per dimension",
    ),
    (
        "mixed scales between energy terms",
        HEAD.replace("  m: {value: 1.0, unit: kg}", "  m: {value: 1.0, unit: kg}\n  k: {value: 1.0, unit: g/s^2}")
        + KINETIC + "potential: k*x**2/2\n",
        "f.yaml:10:12: error: in 'potential': the term k*x**2/2 is in g*m^2/s^2, the energy in J: they differ by a factor of 1000",
        "use one unit per dimension",
    ),
    (
        "an angle in degrees inside sin",
        HEAD.replace("units: {x: m, y: m}", "units: {x: m, y: m, phi: deg}").replace("coordinates: [x, y]", "coordinates: [x, y, phi]")
        + KINETIC + "potential: m*g*l*sin(phi)\n",
        "f.yaml:9:22: error: in 'potential': the argument phi of sin is in deg; sin needs a number of scale 1",
        "holocon takes sin of the number: give phi in rad",
    ),
    (
        "atan2 of two dimensions",
        HEAD.replace("  g: {value: 9.81, unit: m/s^2}", "  g: {value: 9.81, unit: m/s^2}\n  w: {value: 1.0, unit: 1/s}")
        + KINETIC + "potential: m*g*l*atan2(y, w)\n",
        "f.yaml:10:27: error: in 'potential': the two arguments of atan2 differ: y is m, w is 1/s",
        "atan2(y, x) takes two lengths (or two quantities) in one unit",
    ),
    (
        "a name given a unit twice",
        HEAD.replace("units: {x: m, y: m}", "units: {x: m, y: m, m: g}") + KINETIC,
        "f.yaml:7:21: error: 'm' is given a unit twice (first at line 4)",
        "keep one of them",
    ),
    (
        "an unknown unit",
        HEAD.replace("unit: kg}", "unit: kgs}") + KINETIC,
        "f.yaml:4:25: error: in the unit of parameter 'm': unknown unit 'kgs'",
        "did you mean 'kg'?",
    ),
    (
        "a bad power in a unit",
        HEAD.replace("unit: m/s^2}", "unit: m/s^x}") + KINETIC,
        "f.yaml:6:30: error: in the unit of parameter 'g': a power in a unit must be an integer such as 2 or -1, or a fraction such as (1/2)",
        None,
    ),
]


@pytest.mark.parametrize(("what", "text", "first", "hint"), MISTAKES, ids=[case[0] for case in MISTAKES])
def test_one_mistake_is_refused_at_its_term(tmp_path: Path, what: str, text: str, first: str, hint: str | None) -> None:
    output = check(tmp_path, text)
    lines = output.splitlines()
    assert lines[0] == first
    assert lines[1:] == ([f"  hint: {hint}"] if hint else [])


CORRECT = [
    ("pendulum", GOOD),
    ("forces", HEAD + KINETIC + POTENTIAL + "forces:\n  x: -m*g\n  y: -m*dot(y)*sqrt(g/l)\n"),
    ("functions", HEAD + KINETIC + "potential: m*g*l*cos(x/l) + m*g*y*exp(-y/l) + m*g*sqrt(x**2 + y**2)\n"),
    ("mu", HEAD + "mu: {value: 6, unit: 1/min}\n" + KINETIC + POTENTIAL),
    ("definitions", HEAD.replace("units: {x: m, y: m}", "units: {x: m, y: m, r: m}") + "definitions:\n  r: sqrt(x**2 + y**2)\n"
     + "kinetic: m*dot(r)**2/2 + m*(dot(x)**2 + dot(y)**2)/2\n" + "potential: m*g*r - m*g*l*atan2(y, x)*0\n"),
    ("zero and numbers", HEAD + KINETIC + "potential: 0 + m*g*(y + 0) + 2*m*g*l\n"),
    ("powers", HEAD + KINETIC + "potential: m*g*l**(1/2)*Abs(y)**(1/2) + m*g*y**3/l**2\n"),
    ("lagrangian", HEAD + "lagrangian: m*(dot(x)**2 + dot(y)**2)/2 - m*g*y\n"),
]


@pytest.mark.parametrize(("what", "text"), CORRECT, ids=[case[0] for case in CORRECT])
def test_a_correct_file_passes(tmp_path: Path, what: str, text: str) -> None:
    output = check(tmp_path, text, status=0)
    assert output.endswith("ok (bob: 2 coordinates, " + ("1 constraint)" if "constraints" in text else "0 constraints)"))
    assert "warning" not in output


def test_mu_with_a_unit_is_converted_to_the_unit_of_time() -> None:
    assert load_system_text(HEAD + "mu: {value: 6, unit: 1/min}\n" + KINETIC).mu_value == pytest.approx(0.1)
    in_minutes = HEAD.replace("units: {x: m, y: m}", "units: {x: m, y: m, t: min}").replace("unit: m/s^2", "unit: m/min^2")
    assert load_system_text(in_minutes + "mu: {value: 0.5, unit: Hz}\n" + KINETIC).mu_value == pytest.approx(30)


def test_derived_units_of_the_pendulum() -> None:
    system = load_system_text(GOOD)
    assert dict(system.units) == {
        "t": "s", "x": "m", "y": "m", "m": "kg", "l": "m", "g": "m/s^2",
        "dot(x)": "m/s", "ddot(x)": "m/s^2", "dot(y)": "m/s", "ddot(y)": "m/s^2",
        "f_1": "m^2", "lambda_1": "kg/s^2", "Q(x)": "N", "Q(y)": "N", "p(x)": "kg*m/s", "p(y)": "kg*m/s",
        "energy": "J", "mu": "1/s",
    }  # fmt: skip
    assert system.warnings == ()
    assert [p.unit for p in system.parameters] == ["kg", "m", "m/s^2"]


def test_disk_units_rolling_with_radians() -> None:
    text = """\
name: disk
coordinates: [y, theta]
units: {y: m, theta: rad}
parameters:
  m: {value: 1.0, unit: kg}
  R: {value: 0.5, unit: m}
  g: {value: 9.81, unit: m/s^2}
  tau: {value: 0.1, unit: N*m/rad}
kinetic: m*dot(y)**2/2 + m*R**2*dot(theta)**2/4
potential: -m*g*y
constraints:
  - y = R*theta
forces:
  theta: -tau
"""
    units = load_system_text(text).units
    assert (units["ddot(theta)"], units["lambda_1"], units["f_1"], units["Q(theta)"]) == ("rad/s^2", "N", "m", "J/rad")
    assert (units["p(theta)"], units["p(y)"], units["energy"]) == ("kg*m^2/(rad*s)", "kg*m/s", "J")
    # the constraint written the other way round, and the terms of T reversed: the same units
    turned = text.replace("y = R*theta", "R*theta - y = 0").replace(
        "m*dot(y)**2/2 + m*R**2*dot(theta)**2/4", "R**2*m*dot(theta)**2/4 + dot(y)**2*m/2"
    )
    assert dict(load_system_text(turned).units) == dict(units)


def test_partial_units_warn_and_skip_the_unknown_terms(tmp_path: Path) -> None:
    text = HEAD.replace("units: {x: m, y: m}", "units: {x: m}").replace("  g: {value: 9.81, unit: m/s^2}", "  g: 9.81") + KINETIC + POTENTIAL
    system = load_system_text(text)
    warning = (
        "units are given for some names but not for y (coordinate) and g (parameter): their terms are not checked;"
        " give them under `units:` or as `unit:`"
    )
    assert system.warnings == (warning,)
    assert "dot(x)" in system.units and "dot(y)" not in system.units and "Q(y)" not in system.units
    assert system.units["energy"] == "J"  # m*dot(x)**2/2 is known: T's other term and V are skipped
    path = tmp_path / "f.yaml"
    path.write_text(text)
    result = invoke("check", str(path))
    assert result.exit_code == 0
    assert result.stderr.strip() == f"warning: {path}: {warning}"
    # two coordinates and two parameters missing: plurals
    two = text.replace("units: {x: m}", "units: {}").replace("  l: {value: 1.0, unit: m}", "  l: 1.0")
    plural = (
        "units are given for some names but not for x, y (coordinates) and l, g (parameters): their terms are not"
        " checked; give them under `units:` or as `unit:`"
    )
    assert load_system_text(two.replace("units: {}", "units: {t: s}")).warnings == (plural,)


def test_a_file_without_units_is_unchanged(tmp_path: Path) -> None:
    plain = "name: bob\ncoordinates: [x, y]\nparameters: {m: 1, l: 1, g: 9.81}\n" + "kinetic: m*(dot(x)**2 + dot(y)**2)/2 + m*x**2/2\n" + CONSTRAINT
    system = load_system_text(plain)
    assert system.units == {} and system.warnings == () and all(p.unit == "" for p in system.parameters)
    path = tmp_path / "f.yaml"
    path.write_text(plain)
    result = invoke("check", str(path))
    assert result.exit_code == 0 and result.stderr == ""


def test_the_check_in_a_real_subprocess(tmp_path: Path) -> None:
    path = tmp_path / "f.yaml"
    path.write_text(HEAD + "kinetic: m*x**2/2 + m*dot(y)**2/2\n" + POTENTIAL)
    result = run_holocon("check", str(path), text=True)
    assert result.returncode == 1
    assert result.stderr.splitlines() == [
        f"{path}:8:10: error: in 'kinetic': the term m*x**2/2 has dimension kg*m^2, expected energy kg*m^2/s^2",
        "  hint: did you mean dot(x)?",
    ]
    assert "Traceback" not in result.stderr and result.stdout == ""


def test_the_check_works_on_systems_built_in_python() -> None:
    import holocon

    built = holocon.system(
        coordinates=["x"], parameters={"m": {"value": 1, "unit": "kg"}, "k": 2}, kinetic="m*dot(x)**2/2",
        potential="k*x**2/2", units={"x": "cm", "k": "N/m"},
    )
    assert (built.units["x"], built.units["k"], built.parameters[0].unit) == ("cm", "N/m", "kg")
    assert load_system_text(built.to_yaml()).units == built.units
    with pytest.raises(SystemFileError) as caught:
        holocon.system(coordinates=["x"], parameters={"m": {"value": 1, "unit": "kg"}}, kinetic="m*x**2/2", units={"x": "m"})
    assert caught.value.position is None
    assert caught.value.message == "in 'kinetic': the term m*x**2/2 has dimension kg*m^2, expected energy kg*m^2/s^2"
    assert caught.value.hint == "did you mean dot(x)?"


def test_to_yaml_round_trip_with_units() -> None:
    text = HEAD.replace("units: {x: m, y: m}", "units: {x: m, y: m, t: s, r: m}") + "mu: {value: 6, unit: 1/min}\n" + (
        "definitions:\n  r: sqrt(x**2 + y**2)\n"
    ) + KINETIC + POTENTIAL + CONSTRAINT
    system = load_system_text(text)
    again = load_system_text(system.to_yaml())
    assert again.units == system.units and again.parameters == system.parameters and again.mu_value == system.mu_value
    assert "    unit: kg" in system.to_yaml() and "units:\n  t: s\n  x: m\n  y: m\n  r: m\n" in system.to_yaml()


def test_every_shipped_system_with_units_passes_the_check() -> None:
    from holocon.io.load import builtin_systems

    for name, path in builtin_systems().items():
        system = load_system(path)
        assert system.warnings == (), name
        if system.units:
            assert "energy" in system.units, name
