"""Values with units on the command line: --set l=80cm, --initial theta=30deg, --mu 0.1/min, read in the file's units."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import invoke, run_holocon

from holocon.errors import EXIT_USAGE

POLAR = """\
name: polar
coordinates: [theta]
parameters:
  m: {value: 0.3, unit: kg}
  g: {value: 9.81, unit: m/s^2}
  l: {value: 1.0, unit: m, description: length of the rod}
units: {theta: rad, t: s}
mu: {value: 0.1, unit: 1/s}
kinetic: m*l**2*dot(theta)**2/2
potential: -m*g*l*cos(theta)
initial:
  theta: 0.2
"""
# no unit anywhere
PLAIN = (POLAR.replace("{value: 0.3, unit: kg}", "0.3").replace("{value: 9.81, unit: m/s^2}", "9.81")
         .replace("{value: 1.0, unit: m, description: length of the rod}", "1.0").replace("units: {theta: rad, t: s}\n", "")
         .replace("{value: 0.1, unit: 1/s}", "0.1"))
SOLVE = ("-f", "csv", "--t-end", "1", "--samples", "4", "-q", "--no-cache")


@pytest.fixture
def polar(tmp_path: Path) -> Path:
    path = tmp_path / "polar.yaml"
    path.write_text(POLAR)
    return path


@pytest.fixture
def plain(tmp_path: Path) -> Path:
    path = tmp_path / "plain.yaml"
    path.write_text(PLAIN)
    return path


def _solve(path: Path, *args: str) -> str:
    result = invoke("solve", str(path), *args, *SOLVE)
    assert result.exit_code == 0, result.output
    return result.stdout


@pytest.mark.parametrize(("with_unit", "number"), [
    (("--set", "l=80cm"), ("--set", "l=0.8")),
    (("--set", "l=80 cm"), ("--set", "l=0.8")),
    (("--set", "l=800*mm"), ("--set", "l=0.8")),
    (("--initial", "theta=30deg"), ("--initial", "theta=0.5235987755982988")),
    (("--initial", "dot(theta)=60 deg/s"), ("--initial", "dot(theta)=1.0471975511965976")),
    (("--set", "g=32.174 ft/s^2"), ("--set", "g=9.8066352")),
    (("--mu", "12/min"), ("--mu", "0.2")),
])
def test_a_value_with_a_unit_gives_the_same_numbers_as_the_number_in_the_files_units(
    polar: Path, with_unit: tuple[str, str], number: tuple[str, str]
) -> None:
    converted = _solve(polar, *with_unit)
    assert converted == _solve(polar, *number)
    assert converted != _solve(polar)  # the value changed the motion


def test_plain_numbers_and_constant_expressions_stay_in_the_files_units(polar: Path, plain: Path) -> None:
    assert _solve(polar, "--initial", "theta=0.25") != _solve(polar)  # a number is in the file's unit (rad)
    # a file without units reads the same constant expression as the same number (its header has no units)
    rows = [line.split(",")[1:] for line in _solve(plain, "--set", "l=sqrt(2)/2").splitlines()[1:]]
    assert rows == [line.split(",")[1:] for line in _solve(polar, "--set", "l=0.7071067811865476").splitlines()[1:]]


@pytest.mark.parametrize(("args", "message"), [
    (("--set", "l=80s"), "error: --set l is in m; '80s' has dimension time"),
    (("--initial", "theta=2 m"), "error: --initial theta is in rad; '2 m' has dimension length"),
    (("--initial", "dot(theta)=2 rad"), "error: --initial dot(theta) is in rad/s"),
    (("--mu", "0.1 m"), "error: --mu mu is in 1/s; '0.1 m' has dimension length"),
    (("--set", "l=80 furlong"), "unknown unit 'furlong'"),
    (("--set", "ll=80cm"), "error: --set ll: 'polar' has no parameter 'll'"),
])
def test_a_unit_of_the_wrong_dimension_is_a_usage_error(polar: Path, args: tuple[str, str], message: str) -> None:
    result = invoke("solve", str(polar), *args, *SOLVE)
    assert result.exit_code == EXIT_USAGE, result.output
    assert message in result.stderr, result.stderr
    assert result.stdout == "" and "Traceback" not in result.output


def test_a_unit_for_a_name_without_one_is_refused(plain: Path) -> None:
    result = invoke("solve", str(plain), "--set", "l=80cm", *SOLVE)
    assert result.exit_code == EXIT_USAGE
    assert "error: --set l has no unit in the system; '80cm' has the unit cm" in result.stderr
    assert _solve(plain, "--set", "l=0.8")  # the number alone is fine


def test_the_exit_status_and_message_of_a_real_process(polar: Path, tmp_path: Path) -> None:
    result = run_holocon("solve", str(polar), "--set", "l=80s", *SOLVE, cache=tmp_path / "cache", text=True)
    assert result.returncode == EXIT_USAGE
    assert "--set l is in m; '80s' has dimension time" in result.stderr and "Traceback" not in result.stderr
    assert result.stdout == ""


def test_derive_and_linearize_read_values_with_units(polar: Path) -> None:
    def output(*args: str) -> str:
        result = invoke(*args, "-q", "--no-cache")
        assert result.exit_code == 0, result.output
        return result.stdout

    assert output("derive", str(polar), "--set", "l=80cm") == output("derive", str(polar), "--set", "l=0.8")
    assert output("linearize", str(polar), "--set", "l=80cm", "--about", "theta=10deg") == \
        output("linearize", str(polar), "--set", "l=0.8", "--about", "theta=0.17453292519943295")
    refused = invoke("linearize", str(polar), "--set", "l=3kg", "-q", "--no-cache")
    assert refused.exit_code == EXIT_USAGE and "--set l is in m; '3kg' has dimension mass" in refused.stderr


def test_the_library_reads_values_with_units_too(polar: Path) -> None:
    import holocon
    from holocon.errors import UsageError

    converted = holocon.solve(str(polar), parameters={"l": "80cm"}, initial={"theta": "30deg"}, t_end=1.0, samples=3, use_cache=False)
    plain = holocon.solve(str(polar), parameters={"l": 0.8}, initial={"theta": 0.5235987755982988}, t_end=1.0, samples=3, use_cache=False)
    assert converted.samples == plain.samples and converted.parameters["l"] == 0.8
    with pytest.raises(UsageError, match=r"`parameters` l is in m; '80s' has dimension time"):
        holocon.solve(str(polar), parameters={"l": "80s"}, t_end=1.0, samples=3, use_cache=False)
