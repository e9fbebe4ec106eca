"""The LaTeX renderer: fragments and standalone documents, compiled with a real pdflatex."""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import SYSTEMS_DIR, derived
from update_golden import GOLDEN_DIR, UPDATE_HINT, golden_outputs

from holocon.render import latex

PDFLATEX = shutil.which("pdflatex") or "/usr/bin/pdflatex"
DISK = str(SYSTEMS_DIR / "disk.yaml")


def compile_document(source: str, directory: Path) -> subprocess.CompletedProcess[str]:
    """Run pdflatex on `source` in `directory` (fails the test with the log when it does not compile)."""
    (directory / "doc.tex").write_text(source, encoding="utf-8")
    result = subprocess.run(
        [PDFLATEX, "-interaction=nonstopmode", "-halt-on-error", "doc.tex"],
        cwd=directory, capture_output=True, text=True, timeout=120, check=False,
    )
    assert result.returncode == 0, result.stdout[-3000:]
    assert (directory / "doc.pdf").stat().st_size > 0
    return result


@pytest.mark.slow
def test_standalone_document_compiles_with_pdflatex(system_path: Path, tmp_path: Path) -> None:
    document = latex.render_derivation(derived(str(system_path)), standalone=True)
    assert document.startswith("\\documentclass") and document.rstrip().endswith("\\end{document}")
    compile_document(document, tmp_path)


def test_latex_has_dot_notation_and_no_derivative_objects(system_path: Path) -> None:
    fragment = latex.render_derivation(derived(str(system_path)))
    assert "\\documentclass" not in fragment
    assert "\\begin{align*}" in fragment and "\\end{align*}" in fragment
    assert fragment.count("\\begin{align*}") == fragment.count("\\end{align*}")
    formulas = "".join(re.findall(r"\\begin\{align\*\}(.*?)\\end\{align\*\}", fragment, flags=re.DOTALL))
    for forbidden in ("Derivative", "\\frac{d}{d t}", "\\frac{d}{dt}", "dot(", "\\operatorname{dot}"):
        assert forbidden not in formulas, forbidden


def test_disk_latex_symbols() -> None:
    fragment = latex.render_derivation(derived(DISK))
    for expected in ("\\dot{\\theta}", "\\ddot{\\theta}", "\\ddot{y}", "\\lambda_{1}", "\\alpha", "p_{\\theta}",
                     "e^{\\mu t}"):
        assert expected in fragment, expected
    assert "\\ddot{\\theta}\\,[\\mathrm{rad}/\\mathrm{s}^{2}] &= - \\dot{\\theta} \\mu + \\frac{2 g \\sin{\\left(\\alpha \\right)}}{3 R}" in fragment
    assert "\\lambda_{1}\\,[\\mathrm{N}] &= - \\frac{g m e^{\\mu t} \\sin{\\left(\\alpha \\right)}}{3}" in fragment


def test_subscripted_names_get_latex_subscripts() -> None:
    fragment = latex.render_derivation(derived(str(SYSTEMS_DIR / "atwood.yaml")))
    for expected in ("m_{1}", "\\dot{y}_{1}", "\\ddot{y}_{2}", "\\dot{\\phi}", "\\lambda_{2}"):
        assert expected in fragment, expected


def test_escape_handles_every_special_character() -> None:
    assert latex.escape("a & b % c $ d # e _ f { g } h ~ i ^ j \\ k") == (
        "a \\& b \\% c \\$ d \\# e \\_ f \\{ g \\} h \\textasciitilde{} i \\textasciicircum{} j \\textbackslash{} k"
    )


def test_hostile_title_and_description_still_compile(tmp_path: Path) -> None:
    derivation = derived(DISK)
    hostile = "100% of $x_1 & #2 {braces} ~tilde^hat \\end{document} \\input{/etc/passwd} caf\u00e9 \u03bc=0.1 \u2713 \x1b[31m"
    system = dataclasses.replace(derivation.system, title=hostile, description=hostile)
    document = latex.render_derivation(dataclasses.replace(derivation, system=system), standalone=True)
    assert "\\input{/etc/passwd}" not in document
    compile_document(document, tmp_path)


def test_sections_are_selected_by_name() -> None:
    fragment = latex.render_derivation(derived(DISK), sections=["momenta"])
    assert "p_{y}" in fragment and "\\lambda_{1}\\,[\\mathrm{N}] &=" not in fragment


@pytest.mark.slow
def test_long_expressions_are_broken_across_lines(tmp_path: Path) -> None:
    document = latex.render_derivation(derived(str(SYSTEMS_DIR / "double-pendulum.yaml")), standalone=True)
    assert "&\\quad {}+" in document or "&\\quad {}-" in document
    compile_document(document, tmp_path)


def test_fragment_matches_golden(system_path: Path) -> None:
    name = f"{system_path.stem}.tex"
    golden = GOLDEN_DIR / name
    if not golden.exists():
        pytest.fail(f"missing golden file tests/golden/{name}: {UPDATE_HINT}")
    actual = golden_outputs(derived(str(system_path)), system_path)[name]
    assert actual == golden.read_text(encoding="utf-8"), (
        f"tests/golden/{name} differs from the output; if the change is intended, {UPDATE_HINT}"
    )
