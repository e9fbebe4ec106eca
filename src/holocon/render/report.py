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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from holocon.errors import HoloconError
from holocon.io.files import replacing
from holocon.model import Derivation, Solution, System

PDFLATEX = "pdflatex"
MAX_RUNS = 3  # pdflatex passes: one sets everything here; more only while the log asks for a rerun
COMPILE_TIMEOUT = 300.0  # seconds per pass
TABLE_ROWS = 11
SOFTWARE = "holocon report"  # the PNG Software text of a report's plot: the mark of a file a report may replace
TEX_MARK = "% holocon report"  # the first line of a report's LaTeX source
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
    """The file name of the plot that the .tex report includes (beside it): one LaTeX reads literally.

    An output name with characters LaTeX would read as commands ('run#1', '50%', spaces, 'é') gives the
    plot a name of letters, digits, - and _ (holocon.escape.latex_file_name).
    """
    from holocon.escape import latex_file_name

    return latex_file_name(f"{output.stem}-solve.png")


def _png_software(path: Path) -> str | None:
    """The Software text of a PNG file (None: not a PNG, or none written)."""
    import struct

    with path.open("rb") as stream:
        if stream.read(8) != b"\x89PNG\r\n\x1a\n":
            return None
        for _ in range(64):  # matplotlib writes its text chunks right after the header
            head = stream.read(8)
            if len(head) < 8:
                return None
            length, kind = struct.unpack(">I4s", head)
            if kind == b"IDAT" or length > 1 << 20:
                return None
            data = stream.read(length)
            stream.read(4)
            if kind == b"tEXt" and data.startswith(b"Software\0"):
                return data[len(b"Software\0"):].decode("latin-1")
    return None


def ours(path: Path) -> bool:
    """Whether `path` is absent or a file an earlier report wrote (a plot marked SOFTWARE, or a .tex starting with TEX_MARK)."""
    if not path.exists():
        return True
    if not path.is_file():
        return False
    try:
        if path.suffix.lower() == ".png":
            return _png_software(path) == SOFTWARE
        with path.open("r", encoding="utf-8", errors="replace") as stream:
            return stream.readline().startswith(TEX_MARK)
    except OSError:
        return False


def check_ours(path: Path) -> None:
    """A ReportError unless `path` may be replaced: a report never overwrites a file it did not write."""
    if not ours(path):
        raise ReportError(
            f"{path} exists and was not written by holocon report: the report's plot (or LaTeX source) would replace it",
            "move or rename that file, or give -o another name",
        )


def _name(name: str) -> str:
    """A sample or parameter name (theta, dot(x1), lambda_2) as LaTeX math."""
    import sympy

    from holocon.render import latex

    return latex.math(sympy.Symbol(name))


def _assignments(values: Mapping[str, float], units: Mapping[str, str] | None = None) -> str:
    """Values as `$m = 0.3\\,\\mathrm{kg}$, ...` (a unit where the system gives one), or "none"."""
    from holocon.render.latex import unit

    units = units or {}

    def value_text(name: str, value: float) -> str:
        # "0.1 1/s" would read as a product: a unit starting with 1 goes in brackets
        known = units.get(name, "")
        if not known:
            return f"{value:.6g}"
        return f"{value:.6g}\\,[{unit(known)}]" if known.startswith("1") else f"{value:.6g}\\,{unit(known)}"

    return ", ".join(f"${_name(name)} = {value_text(name, value)}$" for name, value in values.items()) or "none"


def _closed_forms(solution: Solution) -> list[str]:
    """The closed form of one solution as align* rows (broken like the derivation's), or the note why there is none."""
    import sympy

    from holocon.render import latex, layout, prose, table

    mu = f"$\\mu = {solution.mu:g}$"
    if solution.closed_form is None:
        note = solution.diagnostics.get("closed_form_note", "")
        return [f"{mu}: no closed form" + (f" ({prose.typeset(str(note))})" if note else "") + "; numerical solution.", ""]
    rows = []
    for name, expr in solution.closed_form.items():
        left = f"{_name(name)}(t)"
        room = latex.LINE_EM - 6.0
        if isinstance(expr, sympy.Basic):
            lines = latex.display_lines(expr, room)
        else:  # a printed closed form (from the code cache) is broken on its TeX
            lines = layout.tex_lines(table.latex_expression(expr), room)
        rows.append(f"{left} &= {lines[0]}")
        rows.extend(f"&\\quad {line}" for line in lines[1:])
    return [f"{mu}: closed form", "\\begin{align*}", " \\\\\n".join(rows), "\\end{align*}"]


def _motion_section(solutions: Sequence[Solution], figure: str) -> str:
    """The solve results: parameters and initial state, the diagnostics, the plot, the closed forms and a table."""
    import dataclasses

    from holocon.escape import latex_file_name
    from holocon.render import prose, table

    first = solutions[0]
    mus = ", ".join(f"{solution.mu:g}" for solution in solutions)
    units = first.system.units
    lines = [rf"\section*{{Motion at $\mu = {mus}$}}", f"Parameters: {_assignments(first.parameters, units)}.\\\\",
             f"Initial state: {_assignments(first.initial, units)}.", ""]
    diagnostics = []
    for line in table.diagnostic_lines(solutions):
        head, _, rest = line.partition(": ")  # 'mu = 0.1: method ...'
        value = head.removeprefix("mu = ")
        diagnostics.append(rf"\item $\mu = {value}$: {prose.typeset(rest)}" if value != head else rf"\item {prose.typeset(line)}")
    lines += [r"\begin{itemize}", *diagnostics, r"\end{itemize}"]
    lines += [r"\begin{center}", rf"\includegraphics[width=0.92\linewidth]{{{latex_file_name(figure)}}}", r"\end{center}", ""]
    for solution in solutions:
        lines += _closed_forms(solution)
    # render_latex gives a tabular of samples (the closed forms are set above); a wide one is shrunk to fit
    samples = table.render_latex([dataclasses.replace(solution, closed_form=None) for solution in solutions], TABLE_ROWS)
    samples = samples.replace(r"\begin{tabular}", r"\begin{center}\resizebox{\ifdim\width>\linewidth\linewidth\else\width\fi}{!}{\begin{tabular}")
    lines.append(samples.replace(r"\end{tabular}", r"\end{tabular}}\end{center}"))
    return "\n".join(lines)


def report_tex(derivation: Derivation, solutions: Sequence[Solution], figure: str) -> str:
    """The LaTeX document: title, every section of the derivation, then the motion (plot file `figure`)."""
    from holocon import __version__
    from holocon.render import latex, prose

    document = latex.render_derivation(derivation, standalone=True)
    if document.count(_BEGIN) != 1 or not document.endswith(_END):
        raise ReportError("internal error: render_derivation(standalone=True) is not a complete document")
    preamble, body = document.split(_BEGIN)
    system = derivation.system
    source = Path(system.source).name if system.source else system.name
    title = [
        r"\begin{center}",
        rf"{{\LARGE {prose.typeset(system.title or system.name)}}}\\[6pt]",
        (rf"{{\large \texttt{{{latex.escape(system.name)}}}: a holocon {latex.escape(__version__)} report of"
         rf" \texttt{{{latex.escape(source)}}}}}"),
        r"\end{center}",
        "",
    ]
    # Latin Modern, where installed, gives vector fonts (T1 Computer Modern falls back to bitmaps without cm-super)
    preamble += "\\usepackage{graphicx}\n\\IfFileExists{lmodern.sty}{\\usepackage{lmodern}}{}\n"
    middle = body[: -len(_END)]
    mark = f"{TEX_MARK} {latex.escape(__version__)} of {latex.escape(system.name)}\n"
    return mark + preamble + _BEGIN + "\n".join(title) + middle + _motion_section(solutions, figure) + _END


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
    """The .tex and its plot beside `output` (each atomically); neither replaces a file a report did not write.

    A requested .tex is the user's to replace; the .tex beside a .pdf is written only where no other file is.
    """
    tex_path = output.with_suffix(".tex")
    figure_path = output.with_name(plot_name(tex_path))
    check_ours(figure_path)
    if tex_path != output:
        check_ours(tex_path)
    with replacing(figure_path) as temporary:
        shutil.copyfile(plot, temporary)
    with replacing(tex_path) as temporary:
        temporary.write_text(tex, encoding="utf-8")
    return tex_path, figure_path


def solutions_for(
    system: System, mus: Sequence[float], *, t_end: float, samples: int, use_cache: bool,
    parameters: Mapping[str, float] | None = None, initial: Mapping[str, float] | None = None,
) -> list[Solution]:
    """The motion for each mu (default: the file's), with one numeric model for all of them.

    `parameters` and `initial` override the file's values as in solve; the plot is drawn from the dense output.
    """
    from holocon.defaults import PLOT_POINTS
    from holocon.io.cache import cached_derive
    from holocon.numeric.integrate import solve
    from holocon.numeric.model import build_numeric_model

    model = build_numeric_model(system, cached_derive(system, use_cache=use_cache, explicit=False))
    return [
        solve(system, mu=mu, parameters=parameters, initial=initial, t_end=t_end, samples=samples, model=model,
              use_cache=use_cache, plot_points=max(PLOT_POINTS, 2 * samples - 1))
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
        write_plot(solutions, plot, software=SOFTWARE)
        tex = report_tex(derivation, solutions, figure)
        if not pdf:
            tex_path, figure_path = _write_tex(tex, plot, output)  # checks the plot before anything is written
            return Written(tex_path, None, (figure_path,))
        on_stage("typesetting")
        try:
            content, pages = compile_pdf(tex, {figure: plot}, program)
        except ReportError as error:
            try:
                tex_path = _write_tex(tex, plot, output)[0]
            except ReportError as refused:
                raise ReportError(f"{error.message}; the LaTeX source was not written: {refused.message}", error.hint) from None
            raise ReportError(f"{error.message}; the LaTeX source is in {tex_path}", error.hint) from None
    with replacing(output) as temporary:
        temporary.write_bytes(content)
    return Written(output, pages)
