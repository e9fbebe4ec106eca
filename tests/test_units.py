"""holocon.io.units: the unit grammar, exact scales from sympy.physics.units, canonical text, LaTeX and command-line
values with units (issue 24)."""

from __future__ import annotations

from fractions import Fraction

import pytest
from helpers import run_python

from holocon.errors import ExpressionError
from holocon.io.units import MAX_UNIT_LENGTH, _table, parse_unit, sympy_table, unit_latex, value_in_unit

CANONICAL = [
    ("kg", "kg"),
    ("m/s^2", "m/s^2"),
    ("m s^-2", "m/s^2"),
    ("m*s**-2", "m/s^2"),
    ("rad/s^2", "rad/s^2"),
    ("1/s", "1/s"),
    ("1 / min", "1/min"),
    ("s^-1", "1/s"),
    ("kg m^2", "kg*m^2"),
    ("kg*m^2/(rad*s)", "kg*m^2/(rad*s)"),
    ("kg m^2 / (rad s)", "kg*m^2/(rad*s)"),
    ("m*m/m", "m"),
    ("m/m", "1"),
    ("1", "1"),
    ("Hz^(1/2)", "Hz^(1/2)"),
    ("m^(-1/2)", "1/m^(1/2)"),
    ("(kg*m)/(s*s)", "N"),  # SI scale 1 and a newton's dimension: N
    ("kg*m/s^2", "N"),
    ("kg*m^2/s^2", "J"),
    ("N*m", "J"),
    ("kg*m^2/s^3", "W"),
    ("kg/(m*s^2)", "Pa"),
    ("kg*m^2/(rad*s^2)", "J/rad"),  # radians re-attached
    ("N*m*rad", "J*rad"),
    ("g*cm^2/s^2", "g*cm^2/s^2"),  # not SI scale: as written
    ("kN", "kN"),
    ("N/m", "N/m"),
    ("km/h", "km/h"),
    ("deg/s", "deg/s"),
    ("kg m^2 s^-1", "kg*m^2/s"),
]


@pytest.mark.parametrize(("text", "canonical"), CANONICAL)
def test_canonical_text(text: str, canonical: str) -> None:
    assert parse_unit(text).text == canonical
    assert parse_unit(parse_unit(text).text).text == canonical  # canonical text reads back to itself


EXACT = [
    ("cm", Fraction(1, 100), 0),
    ("mm", Fraction(1, 1000), 0),
    ("km", Fraction(1000), 0),
    ("g", Fraction(1, 1000), 0),
    ("kg", Fraction(1), 0),
    ("mg", Fraction(1, 10**6), 0),
    ("min", Fraction(60), 0),
    ("h", Fraction(3600), 0),
    ("day", Fraction(86400), 0),
    ("ms", Fraction(1, 1000), 0),
    ("ft", Fraction(3048, 10000), 0),
    ("inch", Fraction(254, 10000), 0),
    ("lb", Fraction(45359237, 10**8), 0),
    ("deg", Fraction(1, 180), 1),
    ("rad", Fraction(1), 0),
    ("rpm", Fraction(1, 30), 1),  # 2*pi rad per 60 s
    ("kN", Fraction(1000), 0),
    ("J", Fraction(1), 0),
    ("uN", Fraction(1, 10**6), 0),
]


@pytest.mark.parametrize(("text", "rational", "pi_power"), EXACT)
def test_scales_are_exact(text: str, rational: Fraction, pi_power: int) -> None:
    assert parse_unit(text).exact_scale == (rational, pi_power)


def test_dimensions_and_radians() -> None:
    assert parse_unit("rad").dimensionless and parse_unit("deg").dimensionless and parse_unit("sr").dimensionless
    assert parse_unit("N").dimension == parse_unit("kg*m/s^2").dimension
    assert parse_unit("rad/s").dimension == parse_unit("Hz").dimension == parse_unit("rpm").dimension
    assert parse_unit("J/rad").dimension == parse_unit("J").dimension and parse_unit("J/rad").text == "J/rad"
    assert (parse_unit("m") * parse_unit("m")).text == "m^2"
    assert (parse_unit("J") / parse_unit("m")).text == "N"
    assert (parse_unit("m") ** Fraction(1, 2)).text == "m^(1/2)"
    assert parse_unit("cm").scale == pytest.approx(0.01)


BAD = [
    ("kgs", "unknown unit 'kgs'", 0, "did you mean 'kg'?"),
    ("meters", "unknown unit 'meters'", 0, "did you mean 'm'?"),
    ("m/seconds", "unknown unit 'seconds'", 2, "did you mean 's'?"),
    ("c", "unknown unit 'c'", 0, "did you mean 'C'?"),  # the speed of light is not a unit
    ("G", "unknown unit 'G'", 0, "did you mean 'g'?"),
    ("planck", "unknown unit 'planck'", 0, "units: SI names with prefixes (m, cm, kg, s, N, J, rad, deg, ...), ft, inch, lb, rpm"),
    ("2*m", "expected a unit name, found '2'", 0, "a unit is names such as kg, m, s with *, /, ^ and parentheses; numbers other than 1 are not units"),
    ("m/", "expected a unit name, found the end", 2, "a unit is names such as kg, m, s with *, /, ^ and parentheses; numbers other than 1 are not units"),
    ("(m", "unclosed '(' in the unit", 0, None),
    ("m)", "unexpected ')' in the unit", 1, None),
    ("m^13", "a power in a unit is at most 12 (in size)", 2, None),
    ("((m^12)^12)", "a power in a unit is at most 12 (in size)", 7, None),
    ("m^x", "a power in a unit must be an integer such as 2 or -1, or a fraction such as (1/2)", 2, None),
    ("m^(1/0)", "a power in a unit divides by zero", 2, None),
    ("m^2^2", "unexpected '^' in the unit", 3, None),
    ("m.s", "unexpected character '.' in the unit", 1, "a unit is names such as kg, m, s with *, /, ^ and parentheses"),
    ("__import__", "unexpected character '_' in the unit", 0, "a unit is names such as kg, m, s with *, /, ^ and parentheses"),
    ("", "the unit is empty", 0, "write 1 for a dimensionless quantity"),
    ("(" * 11 + "m" + ")" * 11, "unit is nested more than 10 levels deep (limit 10)", 10, None),
    ("m" * (MAX_UNIT_LENGTH + 1), f"unit is longer than {MAX_UNIT_LENGTH} characters (limit {MAX_UNIT_LENGTH})", MAX_UNIT_LENGTH, None),
]


@pytest.mark.parametrize(("text", "message", "offset", "hint"), BAD)
def test_bad_units_are_refused_at_their_offset(text: str, message: str, offset: int, hint: str | None) -> None:
    with pytest.raises(ExpressionError) as caught:
        parse_unit(text)
    assert (caught.value.message, caught.value.offset, caught.value.hint) == (message, offset, hint)


@pytest.mark.parametrize(
    ("text", "latex"),
    [
        ("m/s^2", r"\mathrm{m}/\mathrm{s}^{2}"),
        ("kg*m^2/(rad*s)", r"\mathrm{kg}\,\mathrm{m}^{2}/(\mathrm{rad}\,\mathrm{s})"),
        ("1/s", r"1/\mathrm{s}"),
        ("1", "1"),
        ("J/rad", r"\mathrm{J}/\mathrm{rad}"),
        ("m^(1/2)", r"\mathrm{m}^{1/2}"),
        ("uN", r"\mu\mathrm{N}"),
        ("ohm", r"\Omega"),
    ],
)
def test_unit_latex(text: str, latex: str) -> None:
    assert unit_latex(text) == latex


VALUES = [
    ("80cm", "m", 0.8),
    ("80 cm", "m", 0.8),
    ("80*cm", "m", 0.8),
    ("0.8", "m", 0.8),
    ("-2.5e1cm", "m", -0.25),
    ("1e-3 m", "mm", 1.0),
    ("30deg", "rad", 0.5235987755982988),
    ("pi/6 rad", "deg", 30.0),
    ("2*pi", "", 6.283185307179586),
    ("2*pi rad/s", "rpm", 60.0),
    ("200cm/s^2", "m/s^2", 2.0),
    ("0.5/s", "1/min", 30.0),
    ("6/min", "1/s", 0.1),
    ("3 ft", "m", 0.9144),
    ("1 kN", "N", 1000.0),
    ("sqrt(2) m", "cm", 141.4213562373095),
    ("2^3 cm", "m", 0.08),
    ("-(1 + 2)*1e-2 m", "cm", -3.0),
]


@pytest.mark.parametrize(("text", "unit", "number"), VALUES)
def test_value_in_unit_converts(text: str, unit: str, number: float) -> None:
    assert value_in_unit(text, unit, "l") == pytest.approx(number, rel=1e-14)


@pytest.mark.parametrize(
    ("text", "unit", "message", "hint"),
    [
        ("80 s", "m", "l is in m; '80 s' has dimension time", "give a value in m or a unit of the same dimension"),
        ("80cm", "s", "l is in s; '80cm' has dimension length", "give a value in s or a unit of the same dimension"),
        ("1 N", "m", "l is in m; '1 N' has dimension force", "give a value in m or a unit of the same dimension"),
        ("1 m", "", "l has no unit in the system; '1 m' has the unit m", "give the number alone, or give the name a unit in the system file"),
        ("cm", "m", "l: 'cm' has no number before its unit", "write for example 80cm or 0.8"),
        ("80 kgs", "kg", "l: in '80 kgs': unknown unit 'kgs'", "did you mean 'kg'?"),
        ("1e400 m", "m", "l: '1e400 m' is not a finite number", None),
        ("2**x", "m", "l: '2**x' is not a number (with a unit after it)", "write for example 80cm or 0.8"),
    ],
)
def test_value_in_unit_refuses(text: str, unit: str, message: str, hint: str | None) -> None:
    with pytest.raises(ExpressionError) as caught:
        value_in_unit(text, unit, "l")
    assert (caught.value.message, caught.value.hint) == (message, hint)


def test_importing_units_and_plain_values_need_no_sympy() -> None:
    code = (
        "import sys; from holocon.io.units import unit_latex, value_in_unit\n"
        "assert unit_latex('kg*m^2/s^2') and value_in_unit('0.8', 'm', 'l') == 0.8 and value_in_unit('-1e-3', '', 'x') == -0.001\n"
        "assert value_in_unit('80cm', 'm', 'l') == 0.8 and abs(value_in_unit('30 deg', 'rad', 'a') - 0.5235987755982988) < 1e-15\n"
        "assert abs(value_in_unit('pi/6 rad', 'deg', 'a') - 30) < 1e-12 and value_in_unit('2*pi', '', 'a') == 2 * 3.141592653589793\n"
        "print('sympy' in sys.modules)"
    )
    result = run_python(code)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"


def test_the_table_is_sympy_physics_units() -> None:
    # the written-out table (read without importing sympy) is what sympy.physics.units says, entry by entry
    assert _table() == sympy_table()
    assert {"c", "G", "planck", "hbar", "e", "k_B"}.isdisjoint(_table())  # physical constants are not units
