"""A typeset report of one system: every section of the LaTeX derivation (render/latex), the motion with its plot
(render/plot) and diagnostics, compiled with pdflatex in a temporary directory and written atomically.

The document is render_derivation(..., standalone=True) with graphicx added to its preamble, a title in front
and a Motion section before \\end{document}; nothing of the derivation is written a second time here.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from holocon.errors import HoloconError
from holocon.io.files import replacing
from holocon.model import Derivation, Solution, System

PDFLATEX = "pdflatex"
MAX_RUNS = 3  # pdflatex passes: one sets everything here; more only while the log asks for a rerun
COMPILE_TIMEOUT = 300.0  # seconds per pass
TABLE_ROWS = 11
_BEGIN, _END = "\\begin{document}\n", "\\end{document}\n"
_RERUN = re.compile(r"Rerun to get|Label\(s\) may have changed|There were undefined references")


COMPILE_HINT = (
    "pdflatex stopped at the error quoted (the .tex written beside the output has the source); a very long or"
    " unusual title or description is the usual cause: shorten it in the system file, or typeset the .tex yourself"
)


class ReportError(HoloconError):
    """The report could not be typeset: pdflatex missing or failing."""


@dataclass(frozen=True)
class Written:
    """What write_report produced."""

    path: Path
    pages: int | None  # of the PDF (None for a .tex report)
    extra: tuple[Path, ...] = ()  # the plot written beside a .tex report


def plot_name(output: Path) -> str:
    """The file name of the solve plot that the .tex report includes (beside it): one LaTeX reads literally.

    An output name with characters LaTeX would read as commands ('run#1', '50%', spaces, 'é') gives the
    plot a name of letters, digits, - and _ (holocon.escape.latex_file_name).
    """
    from holocon.escape import latex_file_name

    return latex_file_name(f"{output.stem}-solve.png")


def _motion_section(solutions: Sequence[Solution], figure: str) -> str:
    """The solve results: parameters and initial state, the plot, the closed forms and a table, the diagnostics."""
    from holocon.escape import latex_file_name
    from holocon.render import latex, table

    header = table.header_lines(solutions)
    mus = ", ".join(f"{solution.mu:g}" for solution in solutions)
    lines = [rf"\section*{{Motion at $\mu = {mus}$}}", latex.escape(header[1]) + r"\\", latex.escape(header[2]), ""]
    lines += [r"\begin{itemize}", *(rf"\item {latex.escape(line)}" for line in table.diagnostic_lines(solutions)), r"\end{itemize}"]
    lines += [r"\begin{center}", rf"\includegraphics[width=0.92\linewidth]{{{latex_file_name(figure)}}}", r"\end{center}", ""]
    # render_latex gives the closed forms and a tabular of samples; a wide one (many coordinates) is shrunk to fit
    samples = table.render_latex(solutions, TABLE_ROWS)
    samples = samples.replace(r"\begin{tabular}", r"\begin{center}\resizebox{\ifdim\width>\linewidth\linewidth\else\width\fi}{!}{\begin{tabular}")
    lines.append(samples.replace(r"\end{tabular}", r"\end{tabular}}\end{center}"))
    return "\n".join(lines)


def report_tex(derivation: Derivation, solutions: Sequence[Solution], figure: str) -> str:
    """The LaTeX document: title, every section of the derivation, then the motion (plot file `figure`)."""
    from holocon import __version__
    from holocon.render import latex

    document = latex.render_derivation(derivation, standalone=True)
    if document.count(_BEGIN) != 1 or not document.endswith(_END):
        raise ReportError("internal error: render_derivation(standalone=True) is not a complete document")
    preamble, body = document.split(_BEGIN)
    system = derivation.system
    source = Path(system.source).name if system.source else system.name
    title = [
        r"\begin{center}",
        rf"{{\LARGE {latex.escape(system.title or system.name)}}}\\[6pt]",
        (rf"{{\large \texttt{{{latex.escape(system.name)}}}: a holocon {latex.escape(__version__)} report of"
         rf" \texttt{{{latex.escape(source)}}}}}"),
        r"\end{center}",
        "",
    ]
    # Latin Modern, where installed, gives vector fonts (T1 Computer Modern falls back to bitmaps without cm-super)
    preamble += "\\usepackage{graphicx}\n\\IfFileExists{lmodern.sty}{\\usepackage{lmodern}}{}\n"
    middle = body[: -len(_END)]
    return preamble + _BEGIN + "\n".join(title) + middle + _motion_section(solutions, figure) + _END


ERROR_CHARACTERS = 300  # of the log's error line quoted in a message


def first_error(log: str) -> str:
    """The first error of a pdflatex log, one line safe for a terminal: its '!' line and the 'l.N' line that locates it."""
    from holocon.escape import one_line

    def shown(text: str) -> str:
        # the log quotes the document, so user text: no escape sequences, and not a whole 240 KB title
        text = one_line(text.strip())
        return text if len(text) <= ERROR_CHARACTERS else text[:ERROR_CHARACTERS] + " ..."

    lines = log.splitlines()
    for index, line in enumerate(lines):
        # '!' starts the line in the log; on the terminal output it may follow the files read, '...cfg))! Unable'
        error = re.match(r"(?:!|.*?\)!(?= ))(.*)", line)
        if error:
            where = next((text for text in lines[index + 1: index + 12] if re.match(r"l\.\d+", text)), "")
            return shown(error.group(1)) + (f" (at {shown(where)})" if where else "")
    return "no error message in the log"


def _page_count(log: str) -> int | None:
    match = re.search(r"Output written on .*?\((\d+) pages?", log, re.DOTALL)
    return int(match.group(1)) if match else None


def compile_pdf(tex: str, figures: dict[str, Path], program: str = PDFLATEX) -> tuple[bytes, int | None]:
    """Typeset `tex` (with `figures`: name -> file copied beside it) in a temporary directory; the PDF's bytes and pages."""
    executable = shutil.which(program)
    if executable is None:
        raise ReportError(f"{program} not found on PATH", "install TeX Live (e.g. apt-get install texlive-latex-recommended)")
    with tempfile.TemporaryDirectory(prefix="holocon-report-") as directory:
        folder = Path(directory)
        (folder / "report.tex").write_text(tex, encoding="utf-8")
        for name, path in figures.items():
            shutil.copyfile(path, folder / name)
        log = ""
        for _ in range(MAX_RUNS):
            try:
                result = subprocess.run(
                    [executable, "-interaction=nonstopmode", "-halt-on-error", "-no-shell-escape", "report.tex"],
                    cwd=folder, stdin=subprocess.DEVNULL, capture_output=True, timeout=COMPILE_TIMEOUT, check=False,
                )
            except subprocess.TimeoutExpired:
                raise ReportError(f"{program} did not finish within {COMPILE_TIMEOUT:g} s") from None
            log_file = folder / "report.log"
            log = log_file.read_text(encoding="latin-1") if log_file.exists() else result.stdout.decode("latin-1")
            if result.returncode != 0 or not (folder / "report.pdf").exists():
                # some errors (a line past TeX's buffer) reach stderr only, not the log
                output = b"\n".join((result.stdout, result.stderr)).decode("latin-1")
                raise ReportError(f"{program} failed: {first_error(log + chr(10) + output)}", COMPILE_HINT)
            if not _RERUN.search(log):
                break
        return (folder / "report.pdf").read_bytes(), _page_count(log)


def _write_tex(tex: str, plot: Path, output: Path) -> tuple[Path, Path]:
    """The .tex and its plot beside `output` (each atomically)."""
    tex_path = output.with_suffix(".tex")
    figure_path = output.with_name(plot_name(tex_path))
    with replacing(figure_path) as temporary:
        shutil.copyfile(plot, temporary)
    with replacing(tex_path) as temporary:
        temporary.write_text(tex, encoding="utf-8")
    return tex_path, figure_path


def solutions_for(system: System, mus: Sequence[float], *, t_end: float, samples: int, use_cache: bool) -> list[Solution]:
    """The motion for each mu (default: the file's), with one numeric model for all of them."""
    from holocon.io.cache import cached_derive
    from holocon.numeric.integrate import solve
    from holocon.numeric.model import build_numeric_model

    model = build_numeric_model(system, cached_derive(system, use_cache=use_cache, explicit=False))
    return [
        solve(system, mu=mu, t_end=t_end, samples=samples, model=model, use_cache=use_cache)
        for mu in (mus or (None,))
    ]


def write_report(
    derivation: Derivation, solutions: Sequence[Solution], output: Path, *, program: str = PDFLATEX,
    on_stage: Callable[[str], None] = lambda stage: None,
) -> Written:
    """Write the report to `output`: a .tex (plus its plot beside it), or a .pdf compiled with `program`.

    When the program is missing or fails, the .tex and its plot are still written beside the .pdf and the
    ReportError says where.
    """
    from holocon.render.plot import write_plot

    pdf = output.suffix.lower() == ".pdf"
    if not pdf and output.suffix.lower() != ".tex":
        raise ReportError(f"the report is a .pdf or a .tex file, not '{output.name}'")
    if not solutions:
        raise ReportError("internal error: a report needs at least one solution")
    with tempfile.TemporaryDirectory(prefix="holocon-plot-") as directory:
        figure = plot_name(output.with_suffix(".tex"))
        plot = Path(directory) / figure
        on_stage("plotting")
        write_plot(solutions, plot)
        tex = report_tex(derivation, solutions, figure)
        if not pdf:
            tex_path, figure_path = _write_tex(tex, plot, output)
            return Written(tex_path, None, (figure_path,))
        on_stage("typesetting")
        try:
            content, pages = compile_pdf(tex, {figure: plot}, program)
        except ReportError as error:
            tex_path = _write_tex(tex, plot, output)[0]
            raise ReportError(f"{error.message}; the LaTeX source is in {tex_path}", error.hint) from None
    with replacing(output) as temporary:
        temporary.write_bytes(content)
    return Written(output, pages)
