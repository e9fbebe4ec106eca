"""Units in the numeric outputs: solve's CSV and table headers, plot axes, the sweep's CSV, and the cached solve."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest
from helpers import invoke, solve_noting_sympy

from holocon.io.load import load_system
from holocon.numeric.integrate import solve
from holocon.numeric.model import SystemInfo, system_info
from holocon.render.csv import render_csv
from holocon.render.plot import plot_figure
from holocon.render.table import render_latex, render_plain

# a bead on an inclined line: lambda_1 = energy/[y - k x] = J/m, a force in N
INCLINE = """\
name: incline
coordinates: [x, y]
parameters:
  m: {value: 0.3, unit: kg, description: mass of the bead}
  g: {value: 9.81, unit: m/s^2}
  k: {value: 0.5, unit: 1}
units: {x: m, y: m, t: s}
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - y = k*x
initial:
  x: 1
"""
# the same system with no unit anywhere
PLAIN = (INCLINE.replace("{value: 0.3, unit: kg, description: mass of the bead}", "0.3").replace("{value: 9.81, unit: m/s^2}", "9.81")
         .replace("{value: 0.5, unit: 1}", "0.5").replace("units: {x: m, y: m, t: s}\n", "").replace("name: incline", "name: plain"))
UNITS_HEADER = "system,mu [1/s],t [s],x [m],y [m],dot(x) [m/s],dot(y) [m/s],lambda_1 [N]"
PLAIN_HEADER = "system,mu,t,x,y,dot(x),dot(y),lambda_1"


@pytest.fixture
def files(tmp_path: Path) -> tuple[Path, Path]:
    """The incline with units and without, as files."""
    (tmp_path / "incline.yaml").write_text(INCLINE)
    (tmp_path / "plain.yaml").write_text(PLAIN)
    return tmp_path / "incline.yaml", tmp_path / "plain.yaml"


def _csv(*args: str) -> str:
    result = invoke("solve", *args, "-f", "csv", "--t-end", "1", "--samples", "4", "-q", "--no-cache")
    assert result.exit_code == 0, result.output
    return result.stdout


def test_solve_csv_header_carries_the_units(files: tuple[Path, Path]) -> None:
    with_units, plain = files
    header, *rows = _csv(str(with_units)).splitlines()
    assert header == UNITS_HEADER
    # only the header differs: the same numbers (the units are SI), the system's name aside
    plain_header, *plain_rows = _csv(str(plain)).splitlines()
    assert plain_header == PLAIN_HEADER
    assert [row.split(",")[1:] for row in rows] == [row.split(",")[1:] for row in plain_rows]


def test_a_file_without_units_writes_exactly_the_old_csv(files: tuple[Path, Path]) -> None:
    """No units: System.units is empty and the CSV is what render_csv always wrote (header of plain names)."""
    _, plain = files
    system = load_system(str(plain))
    assert dict(system.units) == {}
    solution = solve(system, t_end=1.0, samples=3)
    text = render_csv([solution])
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == PLAIN_HEADER.split(",")
    assert rows[1][:3] == ["plain", "0.0", "0.0"] and len(rows) == 4


def test_units_in_the_table_and_latex_headers(files: tuple[Path, Path]) -> None:
    with_units, plain = files
    solution = solve(load_system(str(with_units)), t_end=1.0, samples=3)
    text = render_plain([solution])
    header = next(line for line in text.splitlines() if line.lstrip().startswith("t [s]"))
    assert header.split() == ["t", "[s]", "x", "[m]", "y", "[m]", "dot(x)", "[m/s]", "dot(y)", "[m/s]", "lambda_1", "[N]"]
    assert "parameters: m = 0.3 kg, g = 9.81 m/s^2, k = 0.5\n" in text  # a dimensionless value gets no "1"
    latex = render_latex([solution])
    assert r"$\dot{x}\ [\mathrm{m}/\mathrm{s}]$" in latex and r"$t\ [\mathrm{s}]$" in latex
    two = [solve(load_system(str(with_units)), mu=mu, t_end=1.0, samples=3) for mu in (0.1, 0.2)]
    assert "x [m] (mu=0.1)" in render_plain(two)
    plain_text = render_plain([solve(load_system(str(plain)), t_end=1.0, samples=3)])
    assert "[" not in plain_text and "parameters: m = 0.3, g = 9.81, k = 0.5\n" in plain_text


def test_plot_axes_are_labelled_with_units(files: tuple[Path, Path]) -> None:
    with_units, plain = files
    figure = plot_figure([solve(load_system(str(with_units)), t_end=1.0, samples=5)], forces=True)
    labels = [axis.get_ylabel() for axis in figure.axes]
    assert labels[0] == r"coordinates [$\mathrm{m}$]"  # x and y share metres
    assert labels[1] == r"$\lambda_{1}$ [$\mathrm{N}$]"
    assert labels[2].endswith(r"(constraint forces) [$\mathrm{N}$]")  # exp(-mu t) is dimensionless
    assert figure.axes[-1].get_xlabel() == r"time $t$ [$\mathrm{s}$]"
    figure = plot_figure([solve(load_system(str(plain)), t_end=1.0, samples=5)], forces=True)
    assert [axis.get_ylabel() for axis in figure.axes][:2] == ["coordinates", r"multipliers $\lambda_k$"]
    assert figure.axes[-1].get_xlabel() == "time $t$"


def test_the_sweep_csv_header_carries_units_and_parquet_keys_stay_plain(files: tuple[Path, Path], tmp_path: Path) -> None:
    with_units, plain = files
    args = ["--set", "m=0.2,0.3", "--t-end", "0.5", "--samples", "3", "-q", "--no-cache"]
    result = invoke("sweep", str(with_units), *args)
    assert result.exit_code == 0, result.output
    header = result.stdout.splitlines()[0].split(",")
    assert header[:4] == ["run", "m [kg]", "mu [1/s]", "x [m]"]
    for column in ("dot(y) [m/s]", "min(x) [m]", "max(y) [m]", "max_abs(lambda_1) [N]", "energy_drift", "status", "message"):
        assert column in header
    plain_result = invoke("sweep", str(plain), *args)
    assert plain_result.stdout.splitlines()[0].split(",")[:4] == ["run", "m", "mu", "x"]
    import pyarrow.parquet

    out = tmp_path / "rows.parquet"
    assert invoke("sweep", str(with_units), *args, "-f", "parquet", "-o", str(out)).exit_code == 0
    names = pyarrow.parquet.read_table(out).column_names
    assert names[:4] == ["run", "m", "mu", "x"] and "max_abs(lambda_1)" in names


def test_sweep_plot_labels_use_the_system_units(files: tuple[Path, Path]) -> None:
    from holocon.analysis.sweep import column_units, make_plan
    from holocon.render.sweep_plot import axis_label, sweep_figure

    system = load_system(str(files[0]))
    plan = make_plan(system, parameters={"m": "0.2,0.3"})
    units = column_units(system, plan)
    assert units["m"] == "kg" and units["min(x)"] == "m" and "energy_drift" not in units
    assert axis_label("max_abs(lambda_1)", units, brackets=True) == "max |λ₁| [N]"
    assert axis_label("dot(x)", units, brackets=True) == "dx/dt [m/s]"
    columns = {"m": [0.2, 0.3], "min(x)": [-1.0, -0.9], "status": ["ok", "ok"]}
    figure = sweep_figure(columns, ["m"], "min(x)", title="incline", grid=True, units=units, brackets=True)
    assert figure.axes[0].get_xlabel() == "m [kg]" and figure.axes[0].get_ylabel() == "min x [m]"


def test_system_info_carries_the_units_through_json(files: tuple[Path, Path]) -> None:
    system = load_system(str(files[0]))
    info = system_info(system)
    assert dict(info.units) == dict(system.units) and info.units["lambda_1"] == "N"
    again = SystemInfo.from_json(info.to_json())
    assert dict(again.units) == dict(system.units)
    damaged = info.to_json()
    damaged["units"] = {"x": "$\\input{/etc/passwd}$"}  # a unit from the cache is printed into labels: refused
    with pytest.raises(ValueError):
        SystemInfo.from_json(damaged)


@pytest.mark.slow
def test_a_cached_solve_prints_the_same_units_without_sympy(files: tuple[Path, Path], tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    args = [str(files[0]), "-f", "csv", "--t-end", "1", "--samples", "4", "-q"]
    first = solve_noting_sympy(cache, *args)
    assert first.returncode == 0, first.stderr.decode()
    assert "SYMPY ['sympy'" in first.stderr.decode()
    second = solve_noting_sympy(cache, *args)
    assert second.returncode == 0, second.stderr.decode()
    assert "SYMPY []" in second.stderr.decode(), second.stderr.decode()
    assert second.stdout == first.stdout
    assert second.stdout.decode().splitlines()[0] == UNITS_HEADER
    # the table's units come from the cache too
    table = solve_noting_sympy(cache, *args[:1], "--t-end", "1", "--samples", "4", "-q")
    assert "SYMPY []" in table.stderr.decode() and "x [m]" in table.stdout.decode()
