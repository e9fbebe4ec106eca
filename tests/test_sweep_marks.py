"""Sweep outputs a reader can use: mu recorded in every row, readable plot axes, failed runs marked in the plots."""

from __future__ import annotations

import csv
import io
import json

import pytest
from helpers import invoke

from holocon.render.sweep_plot import FAILED_COLOUR, axis_label, parameter_units, readable_name, sweep_figure

SMALL = ["--t-end", "1", "--samples", "5", "--no-cache"]


def test_csv_records_the_files_mu_when_mu_is_not_swept():
    result = invoke("sweep", "pendulum", "--initial", "x=0.2:0.6:3", *SMALL)
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader(io.StringIO(result.stdout)))
    assert list(rows[0])[:4] == ["run", "initial.x [m]", "mu [1/s]", "x [m]"]
    assert [row["mu [1/s]"] for row in rows] == ["0.1", "0.1", "0.1"]  # systems/pendulum.yaml: mu: 0.1


def test_jsonl_records_mu_and_a_swept_mu_is_not_doubled():
    result = invoke("sweep", "pendulum", "--initial", "x=0.2:0.6:2", "--format", "jsonl", *SMALL)
    assert [json.loads(line)["mu"] for line in result.stdout.splitlines()] == [0.1, 0.1]
    swept = invoke("sweep", "pendulum", "--mu", "0,0.3", *SMALL)
    header = swept.stdout.splitlines()[0].split(",")
    assert header.count("mu [1/s]") == 1 and header[:2] == ["run", "mu [1/s]"]
    assert [row["mu [1/s]"] for row in csv.DictReader(io.StringIO(swept.stdout))] == ["0.0", "0.3"]


@pytest.mark.parametrize(("column", "label"), [
    ("max_abs(lambda_1)", "max |λ₁|"),
    ("max(theta)", "max θ"),
    ("min(x)", "min x"),
    ("dot(theta)", "dθ/dt"),
    ("initial.x", "x at t = 0"),
    ("energy_drift", "energy drift"),
    ("omega", "ω (rad/s)"),
    ("parameter.run", "run"),
    ("x_tip", "x_tip"),
])
def test_axis_labels_read_as_quantities(column, label):
    assert axis_label(column, {"omega": "rad/s"}) == label


def test_units_come_from_the_parameters():
    from holocon.io.load import load_system

    assert parameter_units(load_system("pendulum")) == {"m": "kg", "l": "m", "g": "m/s^2"}
    assert readable_name("lambda_12") == "λ₁₂" and readable_name("Omega") == "Ω"


def _columns(status: list[str]) -> dict[str, list]:
    xs = [0.5, 1.0, 1.5] * 2
    ys = [0.0] * 3 + [1.0] * 3
    values = [1.0 if s == "ok" else float("nan") for s in status]
    return {"l": xs, "initial.x": ys, "max_abs(lambda_1)": values, "status": status}


def test_heat_map_marks_failed_runs_with_a_colour_and_a_legend():
    status = ["ok", "failed", "ok", "ok", "ok", "failed"]
    figure = sweep_figure(_columns(status), ["l", "initial.x"], "max_abs(lambda_1)", title="t\nm", grid=True, units={"l": "m"})
    ax = figure.axes[0]
    assert [text.get_text() for text in ax.get_legend().get_texts()] == ["failed (2 of 6)"]
    mesh = ax.collections[0]
    assert mesh.cmap.get_bad().tolist() == pytest.approx([0.55, 0.55, 0.55, 1.0]) and FAILED_COLOUR == "0.55"
    crosses = next(line for line in ax.get_lines() if line.get_marker() == "x")
    assert sorted(zip(crosses.get_xdata(), crosses.get_ydata())) == [(1.0, 0.0), (1.5, 1.0)]
    assert ax.get_xlabel() == "l (m)" and ax.get_ylabel() == "x at t = 0"


def test_line_plot_marks_failed_runs_and_has_no_legend_without_them():
    columns = {"x": [1.0, 2.0, 3.0], "max_abs(lambda_1)": [1.0, float("nan"), 2.0], "status": ["ok", "failed", "ok"]}
    ax = sweep_figure(columns, ["x"], "max_abs(lambda_1)", title="t", grid=True, units={}).axes[0]
    assert [text.get_text() for text in ax.get_legend().get_texts()] == ["failed (1 of 3)"]
    assert ax.get_ylabel() == "max |λ₁|"
    clean = {"x": [1.0, 2.0], "max_abs(lambda_1)": [1.0, 2.0], "status": ["ok", "ok"]}
    assert sweep_figure(clean, ["x"], "max_abs(lambda_1)", title="t", grid=True, units={}).axes[0].get_legend() is None
