"""Units in the derivation's outputs: the `units` objects of derive's and solve's JSON, the units of the text and
LaTeX reports (after the name of a derived quantity, after the value of a number), the report compiled by pdflatex,
and a system without units rendered byte for byte as before units existed (tests/units_free: copies of two shipped
files as they were before they got units, with the goldens of that time)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import unicodedata
from pathlib import Path

import pytest
from helpers import REPO, invoke, run_holocon, run_python

from holocon.io.load import load_system
from holocon.io.units import parse_unit
from holocon.render import latex, text
from holocon.render.json import derivation_document
from holocon.symbolic.derive import derive

UNITS_FREE = REPO / "tests" / "units_free"

DISK = """\
name: disk-on-incline
title: Disk of mass m and radius R rolling down an inclined plane without slipping
coordinates: [y, theta]
parameters:
  m: {value: 1.0, unit: kg, description: mass of the disk}
  R: {value: 0.5, unit: m, description: radius of the disk}
  g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}
  alpha: {value: 0.5235987755982988, unit: rad, description: angle of the incline}
units: {y: m, theta: rad}
mu: 0.1
kinetic: m*dot(y)**2/2 + m*R**2*dot(theta)**2/4
potential: -m*g*y*sin(alpha)
constraints:
  - y = R*theta
initial:
  theta: 0
  dot(theta): 0
"""

# The Cartesian pendulum: lambda_1 multiplies x^2 + y^2 - l^2 (m^2), so it has the dimension energy/m^2.
PENDULUM = """\
name: cartesian-pendulum
coordinates: [x, y]
parameters:
  m: {value: 1.0, unit: kg}
  l: {value: 1.0, unit: m}
  g: {value: 9.81, unit: m/s^2}
units: {x: m, y: m, t: s}
definitions:
  r: sqrt(x**2 + y**2)
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - x**2 + y**2 = l**2
initial:
  x: 0.5
  dot(x): 0
"""


def _write(tmp_path: Path, name: str, content: str) -> Path:
    path = tmp_path / name
    path.write_text(content, encoding="utf-8")
    return path


def _derive_json(path: Path, *options: str) -> dict:
    result = invoke("derive", str(path), "-f", "json", *options)
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_disk_json_units(tmp_path: Path) -> None:
    """derive -f json: lambda_1 in newtons, theta's acceleration in rad/s^2, every group keyed as the document."""
    units = _derive_json(_write(tmp_path, "disk.yaml", DISK))["units"]
    assert units["multipliers"] == {"lambda_1": "N"}
    assert units["accelerations"] == {"y": "m/s^2", "theta": "rad/s^2"}
    assert units["velocities"] == {"y": "m/s", "theta": "rad/s"}
    assert units["coordinates"] == {"y": "m", "theta": "rad"}
    assert units["constraint_forces"] == {"y": "N", "theta": "J/rad"}
    assert units["momenta"]["y"] == "kg*m/s"
    assert parse_unit(units["momenta"]["theta"]).dimension == parse_unit("kg*m^2/s").dimension
    assert units["parameters"] == {"m": "kg", "R": "m", "g": "m/s^2", "alpha": "rad"}
    assert units["constraints"] == {"f_1": "m"}
    assert (units["time"], units["energy"], units["mu"]) == ("s", "J", "1/s")
    assert units["definitions"] == {}


def test_disk_json_units_from_the_cache(tmp_path: Path) -> None:
    """A second derive (the cached derivation) writes the same units object."""
    path = _write(tmp_path, "disk.yaml", DISK)
    first = _derive_json(path)["units"]
    assert _derive_json(path)["units"] == first


def test_cartesian_pendulum_multiplier_is_energy_per_square_metre(tmp_path: Path) -> None:
    """lambda_1 of x^2 + y^2 = l^2 has the dimension J/m^2 (= N/m = kg/s^2); a definition gets its derived unit."""
    units = _derive_json(_write(tmp_path, "pendulum.yaml", PENDULUM))["units"]
    lam = parse_unit(units["multipliers"]["lambda_1"])
    assert lam.dimension == parse_unit("N/m").dimension == parse_unit("kg/s^2").dimension
    assert lam.dimension != parse_unit("N").dimension
    assert units["constraints"] == {"f_1": "m^2"}
    assert units["constraint_forces"] == {"x": "N", "y": "N"}
    assert units["definitions"] == {"r": "m"}


def test_solve_json_units(tmp_path: Path) -> None:
    """solve -f json: a unit for every sample key, time included."""
    path = _write(tmp_path, "pendulum.yaml", PENDULUM)
    result = invoke("solve", str(path), "-f", "json", "--t-end", "0.5", "--samples", "5")
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    units = document["units"]
    assert set(units) == set(document["samples"])
    assert units["t"] == "s" and units["x"] == "m" and units["dot(y)"] == "m/s"
    assert parse_unit(units["lambda_1"]).dimension == parse_unit("kg/s^2").dimension


def test_cached_solve_json_has_the_same_units_without_sympy(tmp_path: Path) -> None:
    """The second solve of a file (from the code cache, sympy never imported) writes the same `units`."""
    path = _write(tmp_path, "pendulum.yaml", PENDULUM)
    code = ("import sys\nfrom holocon.cli import main\n"
            f"sys.argv = ['holocon', 'solve', {str(path)!r}, '-f', 'json', '--t-end', '0.5', '--samples', '3']\n"
            "try:\n    main()\nfinally:\n    print('SYMPY', 'sympy' in sys.modules, file=sys.stderr)\n")
    env = {"HOLOCON_CACHE_DIR": str(tmp_path / "cache")}
    first, second = run_python(code, env=env), run_python(code, env=env)
    assert "SYMPY True" in first.stderr and "SYMPY False" in second.stderr, second.stderr
    units = json.loads(second.stdout)["units"]
    assert units == json.loads(first.stdout)["units"]
    assert units["dot(x)"] == "m/s" and units["t"] == "s"


def test_text_report_shows_units(tmp_path: Path) -> None:
    """The plain report: numbers with their unit after them, derived quantities with theirs after the name."""
    result = invoke("derive", str(_write(tmp_path, "disk.yaml", DISK)))
    assert result.exit_code == 0, result.output
    lines = [line.strip() for line in result.stdout.splitlines()]
    assert "coordinates: y [m], theta [rad]" in lines
    assert "time: t [s]" in lines
    assert "time parameter mu [1/s] symbolic (file value 0.1)" in lines
    assert any(re.fullmatch(r"g = 9\.81 m/s\^2 +\(gravitational acceleration\)", line) for line in lines)
    expected = {"ddot(y) [m/s^2] = ", "ddot(theta) [rad/s^2] = ", "lambda_1 [N] = ", "F_y [N] = ", "F_theta [J/rad] = ",
                "p_y [kg*m/s] = ", "T [J] = ", "dot(y) [m/s] = ", "E [J] = ", "dot(E) [W] = "}
    assert {prefix for prefix in expected if any(line.startswith(prefix) for line in lines)} == expected
    assert "[]" not in result.stdout


def test_styled_report_shows_units(tmp_path: Path) -> None:
    """The terminal report has the same units beside its 2-D formulas."""
    derivation = derive(load_system(_write(tmp_path, "disk.yaml", DISK)))
    styled = text.render_derivation(derivation, styled=True, sections=["accelerations", "multipliers"], width=100)
    assert "[rad/s^2] =" in styled and "λ₁ [N] =" in styled


def test_latex_shows_units(tmp_path: Path) -> None:
    """-f latex: \\,[unit] after the name of a derived quantity, the unit after a parameter's value."""
    result = invoke("derive", str(_write(tmp_path, "disk.yaml", DISK)), "-f", "latex")
    assert result.exit_code == 0, result.output
    tex = result.stdout
    assert r"\ddot{\theta}\,[\mathrm{rad}/\mathrm{s}^{2}] &= " in tex
    assert r"\lambda_{1}\,[\mathrm{N}] &= " in tex
    assert r"g &= 9.81\,\mathrm{m}/\mathrm{s}^{2}" in tex
    assert r"\text{coordinates: } y \,[\mathrm{m}]" in tex


def test_partial_units_print_only_what_is_known(tmp_path: Path) -> None:
    """g without a unit: the accelerations have none (no empty brackets), the coordinates and m keep theirs."""
    partial = PENDULUM.replace("g: {value: 9.81, unit: m/s^2}", "g: 9.81")
    path = _write(tmp_path, "partial.yaml", partial)
    document = _derive_json(path)
    assert "g" not in document["units"]["parameters"] and document["units"]["parameters"]["m"] == "kg"
    assert document["units"]["coordinates"] == {"x": "m", "y": "m"}
    report = invoke("derive", str(path)).stdout
    assert "m = 1.0 kg" in report and "g = 9.81\n" in report
    assert "[]" not in report


def test_a_unit_starting_with_1_stands_after_the_name(tmp_path: Path) -> None:
    """'w = 2.0 1/s' would read as a product: 1/s and a dimensionless 1 go in brackets after the name."""
    oscillator = ("name: osc\ncoordinates: [x]\nunits: {x: m}\nkinetic: m*dot(x)**2/2\npotential: k*m*w**2*x**2/2\n"
                  "parameters:\n  m: {value: 1.0, unit: kg}\n  w: {value: 2.0, unit: 1/s}\n  k: {value: 3.0, unit: 1}\n")
    path = _write(tmp_path, "osc.yaml", oscillator)
    lines = [line.strip() for line in invoke("derive", str(path), "--section", "system").stdout.splitlines()]
    assert {"m = 1.0 kg", "w [1/s] = 2.0", "k [1] = 3.0"} <= set(lines)
    tex = invoke("derive", str(path), "-f", "latex", "--section", "system").stdout
    assert r"w\,[1/\mathrm{s}] &= 2.0" in tex and r"k\,[1] &= 3.0" in tex


def test_unit_prints_canonical_and_description_stays_escaped(tmp_path: Path) -> None:
    """A unit written loosely prints in canonical form everywhere; TeX in a description stays escaped."""
    loose = DISK.replace("unit: m/s^2, description: gravitational acceleration",
                         r"unit: 'm  s**-2', description: '\input{/etc/passwd} $x$ 50%'")
    path = _write(tmp_path, "disk.yaml", loose)
    assert _derive_json(path)["units"]["parameters"]["g"] == "m/s^2"
    assert "g = 9.81 m/s^2" in invoke("derive", str(path)).stdout
    tex = invoke("derive", str(path), "-f", "latex").stdout
    assert r"g &= 9.81\,\mathrm{m}/\mathrm{s}^{2}" in tex
    assert r"\input{" not in tex and "s**-2" not in tex and "m  s" not in tex
    assert r"\textbackslash{}input" in tex and r"50\%" in tex


@pytest.mark.parametrize("name", ["pendulum", "disk"])
def test_system_without_units_renders_as_before(name: str) -> None:
    """A file that gives no unit: text and LaTeX byte-identical to the goldens of before units, no JSON `units`."""
    path = UNITS_FREE / f"{name}.yaml"
    system = load_system(path)
    assert dict(system.units) == {}
    derivation = derive(system)
    import dataclasses

    portable = dataclasses.replace(derivation, system=dataclasses.replace(system, source=f"systems/{name}.yaml"))
    assert text.render_derivation(portable, styled=False) == (UNITS_FREE / f"{name}.txt").read_text(encoding="utf-8")
    assert latex.render_derivation(portable) == (UNITS_FREE / f"{name}.tex").read_text(encoding="utf-8")
    assert "units" not in derivation_document(derivation)


def test_solve_json_without_units_has_no_units_key() -> None:
    """solve -f json of a file without units keeps today's keys."""
    result = invoke("solve", str(UNITS_FREE / "pendulum.yaml"), "-f", "json", "--t-end", "0.2", "--samples", "3")
    assert result.exit_code == 0, result.output
    assert "units" not in json.loads(result.stdout)


OVERFULL = re.compile(r"Overfull \\hbox \((\d+(?:\.\d+)?)pt too wide\)")


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("pdflatex") is None or shutil.which("pdftotext") is None, reason="needs TeX Live")
def test_report_with_units_compiles_without_overfull_boxes(tmp_path: Path) -> None:
    """holocon report of a file with units: pdflatex sets no line 10 pt past the margin, and the units are in the PDF."""
    _write(tmp_path, "disk.yaml", DISK)
    result = run_holocon("report", "disk.yaml", "-o", "r.tex", "--t-end", "1", cwd=tmp_path, text=True)
    assert result.returncode == 0, result.stderr
    subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "r.tex"], cwd=tmp_path,
                   capture_output=True, timeout=300, check=True)
    log = (tmp_path / "r.log").read_text(encoding="latin-1")
    assert [float(p) for p in OVERFULL.findall(log) if float(p) > 10.0] == []
    pdf_text = subprocess.run(["pdftotext", "r.pdf", "-"], cwd=tmp_path, capture_output=True, text=True,
                              check=True).stdout
    # pdftotext spaces math at random and may compose the dots: compare without white space, in one normal form
    flat = unicodedata.normalize("NFC", "".join(pdf_text.split()))
    for piece in ("coordinates:y[m],θ[rad]", "time:t[s]", "m=1.0kg", "g=9.81m/s2", "θ̈[rad/s2]", "λ1[N]",
                  "Fθ[J/rad]", "Ė[W]", "Parameters:m=1kg,R=0.5m", "θ̇=0rad/s"):
        assert unicodedata.normalize("NFC", piece) in flat, piece
