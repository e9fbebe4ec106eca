"""holocon report: real pdflatex, real subprocesses; the PDF's pages, text (pdftotext) and image (pdfimages)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import REPO, SYSTEMS_DIR, run_holocon

from holocon.errors import EXIT_SYSTEM, EXIT_USAGE
from holocon.render.report import ReportError, compile_pdf, first_error, write_report

pytestmark = pytest.mark.slow  # each test builds a report and compiles it with pdflatex

sys.path.insert(0, str(REPO / "benchmarks"))
from chain import chain_yaml

# The derivation's headings, in the order of the document, then the motion.
DERIVATION_HEADINGS = [
    "System disk-on-incline", "Lagrangian", "Constraints", "Equations of motion", "Accelerations", "Multipliers",
    "Constraint forces", "Canonical momenta", "Limit", "Hamiltonian", "Reduced system", "Energy balance",
]


def _holocon(*arguments: str, cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return run_holocon(*arguments, cwd=cwd, env=env, text=True)


def _pages(pdf: Path) -> int:
    info = subprocess.run(["pdfinfo", str(pdf)], capture_output=True, text=True, check=True).stdout
    return int(re.search(r"^Pages:\s+(\d+)", info, re.MULTILINE).group(1))


def _text(pdf: Path, page: int | None = None) -> str:
    pages = ["-f", str(page), "-l", str(page)] if page else []
    return subprocess.run(["pdftotext", *pages, str(pdf), "-"], capture_output=True, text=True, check=True).stdout


def _images(pdf: Path) -> list[str]:
    listing = subprocess.run(["pdfimages", "-list", str(pdf)], capture_output=True, text=True, check=True).stdout
    return [line for line in listing.splitlines()[2:] if line.split()[2:3] == ["image"]]  # not the alpha masks


def _in_order(text: str, headings: list[str]) -> None:
    position = 0
    for heading in headings:
        found = text.find(heading, position)
        assert found >= 0, f"'{heading}' missing (or out of order) in the report"
        position = found + len(heading)


def test_disk_report_has_every_section_and_the_plot(tmp_path: Path) -> None:
    """The disk's PDF: the title, every derivation section in order, the mu -> 0 check, then the motion and its plot."""
    result = _holocon("report", "disk", "-o", "disk.pdf", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    pdf = tmp_path / "disk.pdf"
    assert result.stdout == ""
    pages = _pages(pdf)
    assert f"wrote disk.pdf ({pages} pages)" in result.stderr
    assert 3 <= pages <= 8
    text = _text(pdf)
    assert _text(pdf, 1).lstrip().startswith("Disk of mass m and radius R rolling down an inclined plane")
    _in_order(text, [*DERIVATION_HEADINGS, "Motion at"])
    assert "agrees with the natural Lagrangian L0: yes" in text
    # the motion: the closed form's multiplier (-m g sin(alpha)/3 = -1.635 at t = 0) and the method line
    motion = text[text.index("Motion at"):]
    assert "method closed-form" in motion and "1.635" in motion
    images = _images(pdf)
    assert len(images) == 1  # the solve plot, on the motion's page
    motion_page = next(page for page in range(1, pages + 1) if "Motion at" in _text(pdf, page))
    assert int(images[0].split()[0]) == motion_page
    assert not [path.name for path in tmp_path.iterdir() if path.name != "disk.pdf"]  # nothing else left behind


def test_mass_matrix_report(tmp_path: Path) -> None:
    """A 3-link Cartesian chain in the mass-matrix form: the linear system instead of solved accelerations."""
    (tmp_path / "chain-3.yaml").write_text(chain_yaml(3))
    result = _holocon("report", "chain-3.yaml", "--form", "mass-matrix", "--t-end", "2", "-o", "chain.pdf", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    pdf = tmp_path / "chain.pdf"
    text = _text(pdf)
    _in_order(text, ["3-link pendulum chain", "System chain-3", "Equations of motion", "Accelerations left implicit",
                     "entries not listed are 0", "Multipliers", "Canonical momenta", "Limit", "Energy balance", "Motion at"])
    assert "accelerations left implicit" in text  # the note saying why, in place of the solved ones
    assert "method DOP853" in text[text.index("Motion at"):]
    assert len(_images(pdf)) == 1
    assert _pages(pdf) >= 3


def test_missing_pdflatex_names_it_and_still_writes_the_tex(tmp_path: Path) -> None:
    """With a PATH lacking pdflatex: exit 1, an error naming pdflatex and the .tex, which compiles later."""
    empty = tmp_path / "bin"
    empty.mkdir()
    env = {**os.environ, "PATH": str(empty)}
    (tmp_path / "report.pdf").write_bytes(b"an older report")
    result = _holocon("report", "disk", "-o", "report.pdf", cwd=tmp_path, env=env)
    assert result.returncode == EXIT_SYSTEM
    assert "pdflatex not found on PATH" in result.stderr and "report.tex" in result.stderr
    assert "Traceback" not in result.stderr and result.stdout == ""
    assert (tmp_path / "report.pdf").read_bytes() == b"an older report"  # untouched
    assert sorted(path.name for path in tmp_path.iterdir()) == ["bin", "report-solve.png", "report.pdf", "report.tex"]
    # the source written is complete: it compiles where pdflatex exists, with its plot beside it
    subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "report.tex"], cwd=tmp_path, check=True,
                   capture_output=True)
    _in_order(_text(tmp_path / "report.pdf"), [*DERIVATION_HEADINGS, "Motion at"])


def test_tex_output_and_bad_options(tmp_path: Path) -> None:
    """-o FILE.tex writes the source and its plot; other suffixes and missing folders are usage errors (exit 2)."""
    result = _holocon("report", "pendulum", "--t-end", "1", "-o", "pendulum.tex", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    tex = (tmp_path / "pendulum.tex").read_text()
    assert "\\includegraphics[width=0.92\\linewidth]{pendulum-solve.png}" in tex
    assert (tmp_path / "pendulum-solve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for arguments in (["-o", "report.docx"], ["-o", "missing/report.pdf"], ["--mu", "nan"]):
        wrong = _holocon("report", "disk", *arguments, cwd=tmp_path)
        assert wrong.returncode == EXIT_USAGE, (arguments, wrong.stderr)
        assert "error:" in wrong.stderr and "Traceback" not in wrong.stderr
    assert not (tmp_path / "report.docx").exists()


def test_a_latex_error_is_reported_from_the_log() -> None:
    """A document that does not compile: the log's first error, with its line."""
    with pytest.raises(ReportError) as caught:
        compile_pdf("\\documentclass{article}\n\\begin{document}\n\\undefinedcommand\n\\end{document}\n", {})
    assert caught.value.message == "pdflatex failed: Undefined control sequence. (at l.3 \\undefinedcommand)"
    assert first_error("no errors here\n") == "no error message in the log"


def test_a_failing_compiler_leaves_the_old_pdf_and_writes_the_tex(tmp_path: Path) -> None:
    """write_report with a compiler that fails: the .pdf is not replaced, the .tex is written beside it."""
    from conftest import loaded

    from holocon.io.cache import cached_derive
    from holocon.render.report import solutions_for

    system = loaded(str(SYSTEMS_DIR / "disk.yaml"))
    derivation = cached_derive(system, with_canonical=True)
    solutions = solutions_for(system, (), t_end=1.0, samples=11, use_cache=True)
    target = tmp_path / "disk.pdf"
    target.write_bytes(b"old")
    with pytest.raises(ReportError) as caught:
        write_report(derivation, solutions, target, program="false")
    assert caught.value.message.startswith("false failed: no error message in the log; the LaTeX source is in ")
    assert target.read_bytes() == b"old"
    tex = (tmp_path / "disk.tex").read_text()
    assert tex.startswith("% holocon report") and tex.splitlines()[1].startswith("\\documentclass")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["disk-solve.png", "disk.pdf", "disk.tex"]
