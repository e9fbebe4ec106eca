"""The records in notebooks: typeset reprs, to_pandas/to_xarray, and holocon.symbolic.derive/solve from a path or name."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap

import pytest
import sympy
from conftest import SYSTEMS_DIR, derived, loaded

import holocon
from holocon.render import notebook
from holocon.render.latex import math as latex_math
from holocon.render.sections import SECTIONS, blocks
from holocon.render.text import render_derivation


@pytest.fixture(scope="module")
def disk_solution() -> holocon.Solution:
    from holocon.numeric.integrate import solve

    return solve(loaded(str(SYSTEMS_DIR / "disk.yaml")), mu=0.1, t_end=4.0, samples=9)


def test_derivation_markdown_has_every_section_of_the_text_report_typeset():
    derivation = derived(str(SYSTEMS_DIR / "disk.yaml"))
    markdown = derivation._repr_markdown_()
    # the multiplier lambda_1 = -g m exp(mu t) sin(alpha)/3, as the LaTeX report typesets it
    assert r"\lambda_{1}\,[\mathrm{N}] &= " + latex_math(derivation.multipliers[0]) in markdown
    assert r"\lambda_{1}\,[\mathrm{N}] &= - \frac{g m e^{\mu t} \sin{\left(\alpha \right)}}{3}" in markdown
    for block in blocks(derivation):
        assert block.name in SECTIONS
    headings = [line for line in markdown.splitlines() if line.startswith("#### ")]
    assert len(headings) == len(blocks(derivation))
    assert headings[0] == "#### System disk-on-incline"
    assert "Derivative(" not in markdown and "\\begin{align*}" not in markdown
    # every display is closed, and formulas never sit outside one
    assert markdown.count("$$") % 2 == 0
    assert markdown.count("\\begin{aligned}") == markdown.count("\\end{aligned}") == markdown.count("$$") // 2


def test_derivation_markdown_shows_prose_as_text_and_the_verdict():
    markdown = derived(str(SYSTEMS_DIR / "disk.yaml"))._repr_markdown_()
    assert "agrees with the natural Lagrangian L0: yes" in markdown
    # prose escapes what Markdown would take as emphasis: y = R*theta stays a product
    assert r"y = R\*theta" in markdown
    # pdflatex's escape of ^ inside \text{} would show literally under MathJax
    assert "\\textasciicircum" not in markdown
    # the unit typeset after the value, the description as a note; tags sit in a column of their own, since
    # neither MathJax nor KaTeX accepts \tag inside aligned
    assert r"g &= 9.81\,\mathrm{m}/\mathrm{s}^{2} && \text{gravitational acceleration}" in markdown and r"\tag" not in markdown


@pytest.mark.slow
def test_derivation_latex_compiles_with_pdflatex(tmp_path):
    import shutil

    if shutil.which("pdflatex") is None:
        pytest.fail("pdflatex is required (see the README's set-up)")
    latex = derived(str(SYSTEMS_DIR / "double-pendulum.yaml"))._repr_latex_()
    assert r"\lambda_{1}" in latex and r"\lambda_{2}" in latex
    document = "\\documentclass{article}\\usepackage{amsmath}\\usepackage[T1]{fontenc}\n\\begin{document}\n" + latex + "\\end{document}\n"
    (tmp_path / "d.tex").write_text(document)
    run = subprocess.run(
        ["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "d.tex"], cwd=tmp_path, capture_output=True, text=True, timeout=120, check=False
    )
    assert run.returncode == 0, run.stdout[-2000:]


@pytest.mark.slow
def test_pretty_text_is_the_plain_report():
    from IPython.lib.pretty import pretty

    derivation = derived(str(SYSTEMS_DIR / "disk.yaml"))
    assert pretty(derivation) == render_derivation(derivation, styled=False)


def test_solution_markdown_and_latex_show_closed_form_samples_and_diagnostics(disk_solution):
    markdown = disk_solution._repr_markdown_()
    assert markdown.startswith("#### disk-on-incline: Disk of mass m")
    assert r"\lambda_{1}(t) &= - 1.635 e^{0.1 t}" in markdown  # -m g sin(alpha)/3 exp(mu t) at the file's numbers
    table = [line for line in markdown.splitlines() if line.startswith("|")]
    assert table[0] == r"| $t$ | $y$ | $\theta$ | $\dot{y}$ | $\dot{\theta}$ | $\lambda_{1}$ |"
    assert len(table) == 2 + 9  # header, rule, every one of the 9 samples (fewer than TABLE_ROWS)
    assert "method closed-form" in markdown
    latex = disk_solution._repr_latex_()
    assert r"\begin{array}{rrrrrr}" in latex and r"\lambda_{1}(t)" in latex


def test_solution_table_in_a_notebook_is_a_spread_subset():
    from holocon.numeric.integrate import solve

    solution = solve(loaded(str(SYSTEMS_DIR / "disk.yaml")), t_end=10.0, samples=101)
    markdown = notebook.solution_markdown(solution)
    rows = [line for line in markdown.splitlines() if line.startswith("| ") and not line.startswith("| $")]
    assert len(rows) == notebook.TABLE_ROWS
    assert rows[0].startswith("| 0 |") and rows[-1].startswith("| 10 |")
    assert "11 of 101 samples" in markdown


def test_to_pandas_has_one_row_per_sample(disk_solution):
    frame = disk_solution.to_pandas()
    assert len(frame) == len(disk_solution.times) == 9
    assert list(frame.columns) == ["y", "theta", "dot(y)", "dot(theta)", "lambda_1"]
    assert frame.index.name == "t" and list(frame.index) == list(disk_solution.times)
    assert frame.attrs["system"] == "disk-on-incline" and frame.attrs["mu"] == 0.1
    # the rolling constraint y = R theta holds row by row, and lambda_1 is -m g sin(alpha) exp(mu t)/3
    R, m, g, alpha = 0.5, 1.0, 9.81, math.pi / 6
    assert (frame["y"] - R * frame["theta"]).abs().max() < 1e-12
    expected = [-m * g * math.sin(alpha) * math.exp(0.1 * t) / 3 for t in frame.index]
    assert max(abs(a - b) for a, b in zip(frame["lambda_1"], expected)) < 1e-12


def test_to_xarray_is_indexed_by_time(disk_solution):
    dataset = disk_solution.to_xarray()
    assert dict(dataset.sizes) == {"t": 9}
    assert set(dataset.data_vars) == {"y", "theta", "dot(y)", "dot(theta)", "lambda_1"}
    assert float(dataset["theta"].sel(t=4.0)) == pytest.approx(disk_solution.samples["theta"][-1], rel=0, abs=0)
    assert dataset.attrs["parameter_R"] == 0.5 and dataset.attrs["method"] == "closed-form"
    assert (dataset.to_dataframe() == disk_solution.to_pandas()).all().all()


def test_derive_and_solve_accept_a_path_or_a_builtin_name(disk_solution):
    by_name = holocon.derive("disk")
    by_path = holocon.derive(SYSTEMS_DIR / "disk.yaml")
    assert by_name.multipliers == by_path.multipliers == derived(str(SYSTEMS_DIR / "disk.yaml")).multipliers
    solution = holocon.solve(str(SYSTEMS_DIR / "disk.yaml"), mu=0.1, t_end=4.0, samples=9)
    assert solution.samples["theta"] == disk_solution.samples["theta"]
    assert holocon.as_system(loaded(str(SYSTEMS_DIR / "disk.yaml"))) is loaded(str(SYSTEMS_DIR / "disk.yaml"))


def test_a_missing_file_is_a_clear_error():
    with pytest.raises(holocon.SystemFileError, match="cannot read the file"):
        holocon.derive("no-such-system.yaml")


CHECK = """
import inspect
{imports}
assert inspect.isfunction(holocon.solve) and inspect.isfunction(holocon.sweep) and inspect.isfunction(holocon.derive)
# reaching the solve with the built-in disk loaded is enough here (the solve itself is tested in-process):
# its first check refuses one sample
try:
    holocon.solve("disk", samples=1)
except holocon.UsageError as error:
    assert error.message == "at least 2 samples are needed, got 1", error.message
else:
    raise AssertionError("holocon.solve did not reach the solve")
import holocon.numeric.integrate as module
assert callable(module.solve) and module.solve is not holocon.solve
print("ok")
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    "imports",
    [
        "import holocon",
        "import holocon.numeric.integrate\nimport holocon",
        "from holocon.numeric.integrate import solve\nimport holocon",
        "from holocon import solve\nimport holocon\nassert solve is holocon.solve",
        "import holocon\nimport holocon.analysis.sweep\nimport holocon.symbolic.derive",
    ],
    ids=["lazy", "module-first", "function-first", "from-package", "package-first"],
)
def test_holocon_solve_is_a_function_whatever_was_imported_first(imports):
    script = CHECK.format(imports=imports)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr


@pytest.mark.slow
def test_import_holocon_loads_neither_numpy_nor_scipy():
    script = textwrap.dedent("""
        import sys
        import holocon
        holocon.derive, holocon.load_system, holocon.Solution
        assert "solve" in dir(holocon)
        print(sorted(name for name in ("numpy", "scipy", "pandas", "holocon.numeric.integrate") if name in sys.modules))
    """)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=False)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]"


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'solver'"):
        holocon.solver  # noqa: B018


@pytest.mark.slow
def test_a_solution_from_the_code_cache_displays_the_same(tmp_path, monkeypatch, disk_solution):
    from holocon.numeric.integrate import solve
    from holocon.numeric.model import system_info

    monkeypatch.setenv("HOLOCON_CACHE_DIR", str(tmp_path))
    system = loaded(str(SYSTEMS_DIR / "disk.yaml"))
    fresh = solve(system, mu=0.1, t_end=4.0, samples=9, use_cache=True)
    cached = solve(system_info(system), mu=0.1, t_end=4.0, samples=9, use_cache=True)  # as `holocon solve` does
    assert not isinstance(next(iter(cached.closed_form.values())), sympy.Basic)  # printed text, no sympy
    assert cached._repr_markdown_() == fresh._repr_markdown_() == disk_solution._repr_markdown_()
    assert cached._repr_latex_() == fresh._repr_latex_()
    assert cached.to_pandas().equals(fresh.to_pandas())


@pytest.mark.slow
def test_every_shipped_system_displays_and_its_latex_compiles(tmp_path):
    import shutil

    from conftest import SYSTEM_FILES

    if shutil.which("pdflatex") is None:
        pytest.fail("pdflatex is required (see the README's set-up)")
    parts = []
    for path in SYSTEM_FILES:
        derivation = derived(str(path))
        markdown = derivation._repr_markdown_()
        assert markdown.count("\\begin{aligned}") == markdown.count("\\end{aligned}") == markdown.count("$$") // 2 > 0, path.name
        assert "Derivative(" not in markdown and "\\begin{align*}" not in markdown, path.name
        parts.append(derivation._repr_latex_())
    document = "\\documentclass{article}\\usepackage{amsmath}\\usepackage[T1]{fontenc}\\usepackage[margin=1cm]{geometry}\n"
    document += "\\begin{document}\n" + "\n\\newpage\n".join(parts) + "\\end{document}\n"
    (tmp_path / "all.tex").write_text(document)
    run = subprocess.run(
        ["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "all.tex"],
        check=False, cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )
    assert run.returncode == 0, run.stdout[-3000:]
