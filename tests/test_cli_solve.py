"""`holocon solve` through click's CliRunner, and once as a real subprocess."""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import struct
from pathlib import Path

import pytest
import sympy
from helpers import SYSTEMS_DIR, invoke, run_holocon

from holocon.io.files import temporaries


def run(*args: str, input: str | None = None):
    return invoke("solve", *args, input=input)


@pytest.mark.slow
def test_default_is_the_disk_with_closed_form_and_table():
    result = run("--mu", "0.1")
    assert result.exit_code == 0, result.output
    out = result.output
    assert "disk-on-incline" in out
    assert "theta(t) = 65.4*t - 654 + 654*exp(-0.1*t)" in out  # c/mu = 6.54/0.1, c/mu^2 = 654
    assert "lambda_1(t) = -1.635*exp(0.1*t)" in out  # -m g sin(alpha)/3 exp(mu t)
    table = [line for line in out.splitlines() if line.strip() and line.split()[0].replace(".", "", 1).isdigit()]
    assert len(table) == 101  # piped: every sample
    assert table[-1].split()[0] == "10"


@pytest.mark.slow
def test_csv_shape():
    result = run("disk", "--mu", "0.1", "--mu", "0", "--format", "csv", "--samples", "11")
    assert result.exit_code == 0, result.output
    rows = list(csv.reader(io.StringIO(result.output)))
    assert rows[0] == ["system", "mu [1/s]", "t [s]", "y [m]", "theta [rad]", "dot(y) [m/s]", "dot(theta) [rad/s]", "lambda_1 [N]"]
    assert len(rows) == 1 + 2 * 11
    assert {row[1] for row in rows[1:]} == {"0.1", "0.0"}
    last = rows[11]
    c = 2 * 9.81 * math.sin(0.5235987755982988) / 3 / 0.5
    assert float(last[4]) == __import__("pytest").approx(c * 10 / 0.1 - c / 0.01 * (1 - math.exp(-1)), rel=1e-12)


def test_json_document_follows_the_spec():
    result = run("disk", "--mu", "0.1", "--format", "json", "--samples", "5")
    assert result.exit_code == 0, result.output
    document = json.loads(result.output)
    for key in ("format", "version", "holocon", "system", "mu", "parameters", "initial", "closed_form", "samples", "diagnostics"):
        assert key in document
    assert document["format"] == "holocon/solution" and document["mu"] == 0.1
    assert set(document["initial"]) == {"y", "theta", "dot(y)", "dot(theta)"}
    assert set(document["samples"]) == {"t", "y", "theta", "dot(y)", "dot(theta)", "lambda_1"}
    assert all(len(values) == 5 for values in document["samples"].values())
    assert document["diagnostics"]["method"] == "closed-form"
    assert document["diagnostics"]["max_constraint_residual"] < 1e-12
    t = sympy.Symbol("t")
    theta = sympy.sympify(document["closed_form"]["theta"], locals={"t": t})
    assert abs(float(theta.subs(t, 10)) - document["samples"]["theta"][-1]) < 1e-9


@pytest.mark.slow
def test_jsonl_one_line_per_mu_and_json_set_for_several():
    result = run("pendulum", "--mu", "0", "--mu", "0.2", "--format", "jsonl", "--t-end", "2", "--samples", "3")
    assert result.exit_code == 0, result.output
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    assert [line["mu"] for line in lines] == [0.0, 0.2]
    assert lines[0]["closed_form"] is None and lines[0]["diagnostics"]["method"] == "DOP853"
    assert "energy_relative_drift" in lines[0]["diagnostics"] and "energy_relative_drift" not in lines[1]["diagnostics"]
    several = json.loads(run("disk", "--mu", "0", "--mu", "1", "--format", "json", "--samples", "3").output)
    assert several["format"] == "holocon/solutions" and len(several["solutions"]) == 2


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


@pytest.mark.slow
def test_plot_is_a_real_png(tmp_path: Path):
    target = tmp_path / "disk.png"
    result = run("--mu", "0.1", "--mu", "0.5", "--plot", str(target), "--format", "csv")
    assert result.exit_code == 0, result.output
    data = target.read_bytes()
    width, height = png_size(data)
    assert len(data) > 10_000 and 600 <= width <= 3000 and 400 <= height <= 3000
    assert temporaries(tmp_path) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["disk.png"]


def test_latex_format_has_the_closed_form():
    result = run("--mu", "0.1", "--format", "latex")
    assert result.exit_code == 0, result.output
    assert "\\begin{align*}" in result.output and "e^{- 0.1 t}" in result.output and "\\begin{tabular}" in result.output


def test_command_line_errors_exit_2():
    unknown = run("--set", "G=1")
    assert unknown.exit_code == 2 and "did you mean 'g'" in unknown.output
    assert run("--set", "g=abc").exit_code == 2
    assert run("--set", "g").exit_code == 2
    assert run("--t-end", "0").exit_code == 2
    assert run("--samples", "1").exit_code == 2
    bad_initial = run("--initial", "dot(theat)=1")
    assert bad_initial.exit_code == 2 and "dot(theta)" in bad_initial.output
    inconsistent = run("pendulum", "--initial", "x=0.5", "--initial", "y=0.5")
    assert inconsistent.exit_code == 2 and "violate constraint 1" in inconsistent.output
    assert run("no-such-system").exit_code == 2


def test_values_accept_constant_expressions_and_rounding_is_projected():
    result = run("pendulum", "--initial", "x=sin(pi/6)", "--initial", "y=-0.866", "--samples", "3", "--t-end", "1")
    assert result.exit_code == 0, result.output
    assert "projected onto the constraints" in result.stderr


@pytest.mark.slow
def test_system_errors_exit_1(tmp_path: Path):
    open_parameter = tmp_path / "open.yaml"
    open_parameter.write_text((SYSTEMS_DIR / "disk.yaml").read_text().replace(
        "g: {value: 9.81, unit: m/s^2, description: gravitational acceleration}", "g: {unit: m/s^2}"))
    result = run(str(open_parameter))
    assert result.exit_code == 1 and "parameter 'g' has no value" in result.stderr and "open.yaml:" in result.stderr
    assert run(str(open_parameter), "--set", "g=9.81", "--samples", "3").exit_code == 0
    failing = tmp_path / "vanishing.yaml"
    failing.write_text("name: vanishing-mass\ncoordinates: [x]\nkinetic: (1 - t)*dot(x)**2/2\npotential: x**2/2\ninitial: {x: 1}\n")
    output = tmp_path / "out.csv"
    result = run(str(failing), "--t-end", "2", "--rtol", "1e-6", "--atol", "1e-8", "--format", "csv", "--output", str(output))
    assert result.exit_code == 1 and "integration failed at t = " in result.stderr
    assert not output.exists()
    assert run("pendulum", "--method", "closed-form").exit_code == 1


@pytest.mark.slow
def test_real_subprocess_of_the_readme_command():
    completed = run_holocon("solve", "--mu", "0.1", env={"NO_COLOR": "1"}, text=True)
    assert completed.returncode == 0, completed.stderr
    assert "theta(t) = 65.4*t - 654 + 654*exp(-0.1*t)" in completed.stdout
    assert completed.stdout.count("\n") > 101
    assert completed.stderr == ""


# --- smooth plots, labels, panels, forces; integrators ----------------------------------------------


@pytest.mark.slow
def test_plot_curves_are_drawn_from_the_dense_output_not_the_samples(tmp_path: Path):
    """With --samples 5 the table has 5 rows, and every plotted curve has thousands of points (a smooth parabola bead)."""
    from holocon.defaults import PLOT_POINTS
    from holocon.numeric.integrate import solve
    from holocon.render.plot import plot_figure

    target = tmp_path / "bead.png"
    result = run("rotating-parabola", "--samples", "5", "--t-end", "20", "--plot", str(target), "--format", "csv")
    assert result.exit_code == 0, result.output
    assert len(result.stdout.strip().splitlines()) == 1 + 5  # --samples keeps meaning the rows
    assert target.stat().st_size > 10_000
    from holocon.io.load import load_system

    solution = solve(load_system("rotating-parabola"), t_end=20, samples=5, plot_points=PLOT_POINTS)
    figure = plot_figure([solution])
    lines = [line for ax in figure.axes for line in ax.get_lines()]
    assert lines and all(len(line.get_xdata()) == PLOT_POINTS > 5 for line in lines)
    # consecutive plotted points are close: no straight chords between samples 5 s apart
    t = lines[0].get_xdata()
    assert float(max(b - a for a, b in itertools.pairwise(t))) <= 20 / (PLOT_POINTS - 1) + 1e-12


def test_plot_labels_are_mathtext_and_scales_get_their_own_panels():
    """The spinning hoop's phi grows far beyond theta: two coordinate panels, labelled in mathtext."""
    from holocon.io.load import load_system
    from holocon.numeric.integrate import solve
    from holocon.render.plot import math_label, plot_figure

    assert math_label("theta") == "$\\theta$" and math_label("lambda_1") == "$\\lambda_{1}$"
    assert math_label("dot(x2)") == "$\\dot{x_{2}}$" and math_label("phi") == "$\\phi$"
    system = load_system("spinning-hoop")
    solution = solve(system, t_end=10, samples=11, plot_points=501)
    figure = plot_figure([solution])
    labels = [[line.get_label() for line in ax.get_lines()] for ax in figure.axes]
    coordinates = [set(group) for group in labels if not any("lambda" in label for label in group)]
    # r (0.5) and theta (1.4) share a panel; phi (60 after 10 s) has its own
    assert sorted(map(sorted, coordinates)) == [["$\\phi$"], ["$\\theta$", "$r$"]]


@pytest.mark.slow
def test_plot_force_adds_the_physical_constraint_forces(tmp_path: Path):
    """--plot-force: a panel with exp(-mu t) lambda_k beside lambda_k; without --plot it is a usage error."""
    from holocon.io.load import load_system
    from holocon.numeric.integrate import solve
    from holocon.render.plot import plot_figure

    solution = solve(load_system("disk"), mu=0.5, t_end=4, samples=5, plot_points=201)
    plain, forces = plot_figure([solution]), plot_figure([solution], forces=True)
    assert len(forces.axes) == len(plain.axes) + 1
    scaled = forces.axes[-1].get_lines()[0]
    t, lam = solution.dense["t"], solution.dense["lambda_1"]
    assert all(abs(v - l * math.exp(-0.5 * ti)) <= 1e-12 * max(1.0, abs(l)) for ti, v, l in zip(t, scaled.get_ydata(), lam))
    # for the disk the physical force is constant (the paper's -m g sin(alpha)/3)
    assert max(scaled.get_ydata()) - min(scaled.get_ydata()) < 1e-9
    assert run("--plot-force").exit_code == 2
    target = tmp_path / "force.png"
    assert run("--mu", "0.5", "--plot", str(target), "--plot-force", "--format", "csv").exit_code == 0 and target.exists()


def test_integrator_option_and_plain_numbers_for_set():
    result = run("pendulum", "--integrator", "Radau", "--t-end", "1", "--samples", "3", "--format", "json", "--rtol", "1e-8")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["diagnostics"]["method"] == "Radau"
    assert run("pendulum", "--integrator", "Euler").exit_code == 2
    decimal = run("pendulum", "--set", "g=9.5", "--set", "l=2e0", "--t-end", "1", "--samples", "2", "--format", "json")
    expression = run("pendulum", "--set", "g=19/2", "--set", "l=sqrt(4)", "--t-end", "1", "--samples", "2", "--format", "json")
    assert decimal.exit_code == expression.exit_code == 0, decimal.output + expression.output
    assert json.loads(decimal.stdout)["parameters"] == json.loads(expression.stdout)["parameters"] == {"m": 1.0, "l": 2.0, "g": 9.5}
