"""docs/examples/disk.ipynb, executed with nbclient on a real ipykernel; its outputs are checked."""

from __future__ import annotations

import importlib.util
import json

import pytest
from conftest import REPO

pytestmark = pytest.mark.slow  # runs the tutorial notebook in a Jupyter kernel

EXAMPLES = REPO / "docs" / "examples"
NOTEBOOK = EXAMPLES / "disk.ipynb"
MULTIPLIER = r"\lambda_{1}\,[\mathrm{N}] &= - \frac{g m e^{\mu t} \sin{\left(\alpha \right)}}{3}"


def _execute_module():
    spec = importlib.util.spec_from_file_location("holocon_examples_execute", EXAMPLES / "execute.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def executed():
    """The notebook run top to bottom on a fresh kernel of this interpreter (the committed file is not touched)."""
    return _execute_module().execute(NOTEBOOK, timeout=120)


def _outputs(notebook, fragment: str) -> list[dict]:
    """The outputs of the one code cell whose source contains `fragment`."""
    cells = [cell for cell in notebook.cells if cell.cell_type == "code" and fragment in cell.source]
    assert len(cells) == 1, fragment
    return cells[0].outputs


def _data(outputs: list[dict], mime: str) -> str:
    found = [output["data"][mime] for output in outputs if mime in output.get("data", {})]
    assert found, f"no {mime} output"
    return found[0]


def test_every_cell_ran_without_an_error(executed):
    code = [cell for cell in executed.cells if cell.cell_type == "code"]
    assert code and all(cell.execution_count for cell in code)
    errors = [output for cell in code for output in cell.outputs if output.output_type == "error"]
    assert errors == []


def test_the_derivation_is_typeset_with_the_disk_multiplier(executed):
    outputs = _outputs(executed, 'holocon.derive("disk")')
    markdown = _data(outputs, "text/markdown")
    assert MULTIPLIER in markdown
    assert "#### Multipliers $\\lambda_k$" in markdown and "#### Limit $\\mu \\to 0$" in markdown
    assert r"\lambda_{1}" in _data(outputs, "text/latex")
    assert "lambda_1 [N] = -g*m*exp(mu*t)*sin(alpha)/3" in _data(outputs, "text/plain")  # the plain report


def test_the_multiplier_alone_is_sympy_typeset(executed):
    latex = _data(_outputs(executed, "derivation.multipliers[0]"), "text/latex")
    assert r"\frac{g m e^{\mu t} \sin{\left(\alpha \right)}}{3}" in latex


def test_the_solution_and_its_samples(executed):
    markdown = _data(_outputs(executed, "holocon.solve("), "text/markdown")
    assert r"\lambda_{1}(t) &= - 1.635 e^{0.1 t}" in markdown and "11 of 101 samples" in markdown
    html = _data(_outputs(executed, "to_pandas()"), "text/html")
    assert html.count("<tr>") == 1 + 5  # the header and frame.head()'s five rows
    assert "dot(theta)" in html and "lambda_1" in html


def test_the_plot_is_an_inline_figure(executed):
    outputs = _outputs(executed, "frame.plot(")
    assert len(_data(outputs, "image/png")) > 1000


def test_the_closed_form_agrees_with_the_integration(executed):
    deviation = float(_data(_outputs(executed, "closed_form_max_relative_deviation"), "text/plain"))
    assert 0 <= deviation < 1e-9


def test_the_committed_notebook_holds_real_outputs_of_its_own_cells(executed):
    committed = json.loads(NOTEBOOK.read_text(encoding="utf-8"))
    code = [cell for cell in committed["cells"] if cell["cell_type"] == "code"]
    assert [("".join(cell["source"])) for cell in code] == [cell.source for cell in executed.cells if cell.cell_type == "code"]
    # run by docs/examples/execute.py: every cell executed in order, the derivation shown typeset
    assert [cell["execution_count"] for cell in code] == list(range(1, len(code) + 1))
    shown = "".join("".join(output.get("data", {}).get("text/markdown", "")) for output in code[0]["outputs"])
    assert MULTIPLIER in shown
