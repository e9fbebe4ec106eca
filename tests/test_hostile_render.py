"""Hostile text through every non-code output: the terminal, LaTeX compiled with pdflatex, matplotlib figures.

Titles, descriptions and names from a system file (and output file names) carry escape sequences, rich
markup, mathtext, LaTeX commands and specials, letters pdflatex has no glyph for, and names sympy prints
as \\mathscr/\\mathfrak; every command must finish, show the text inertly, and never read a file.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import unicodedata
from pathlib import Path

import pytest
from helpers import SYSTEMS_DIR, run_holocon

from holocon import escape
from holocon.io.load import MAX_TITLE_LENGTH

pytestmark = pytest.mark.slow  # pdflatex, matplotlib and real CLI runs on hostile text

DISK = SYSTEMS_DIR / "disk.yaml"

HOSTILE_TEXTS = [
    "\x1b]52;c;cHduZWQ=\x07",  # OSC 52: write the clipboard
    "\x1b[2J\x1b[H",  # clear the screen
    "\x1b]0;pwned\x07",  # window title
    "\x9b31m C1 CSI",
    "[red]x[/red] [bold]y [/nothing]",  # rich markup, one tag unbalanced
    "$\\undefinedmacro{x}$ and $$",  # mathtext
    "\\input{/etc/passwd}",
    "} { % # & _ ^ ~ \\ \\\\ \\par \\end{document}",
    "ħ ℏ Ωλ ŧ ŀ ﬁ Ａ",  # letters outside T1, math-only letters, compatibility forms
    "中文 日本語 한국어 😀 👍🏽",
    "abc\u202edef \u200f rtl",  # RTL override, RLM
    "ends with a backslash \\",
]
HOSTILE_TITLE = " | ".join(HOSTILE_TEXTS)
# sympy prints these names with commands from amssymb / eucal (\mathscr, \mathfrak, \beth, \hslash)
SCRIPT_NAMES = {"y": "yscr", "theta": "thetafrak", "R": "beth", "m": "hslash"}
ESCAPE_BYTES = re.compile(rb"[\x1b\x07\x9b]|\xc2\x9b")


def yaml_string(text: str) -> str:
    """A YAML double-quoted string of `text`, control and format characters as \\uXXXX (the file stays clean)."""
    quoted = json.dumps(text, ensure_ascii=False)
    return "".join(f"\\u{ord(char):04x}" if unicodedata.category(char)[0] == "C" else char for char in quoted)


def hostile_system(folder: Path) -> Path:
    """The built-in disk with a hostile title and description, and names sympy sets in script and fraktur."""
    text = DISK.read_text(encoding="utf-8")
    title = "title: " + yaml_string(HOSTILE_TITLE[: MAX_TITLE_LENGTH - 20])  # room for the renamed names; all of it in the descriptions
    description = "description: " + yaml_string("\n".join(HOSTILE_TEXTS)) + "\n"
    text = re.sub(r"(?m)^title: .*$", lambda match: title, text)
    text = re.sub(r"description: >\n(  .*\n)+", lambda match: description, text, count=1)
    assert "description: mass of the disk}" in text  # the hostile text must reach a parameter's description
    text = text.replace("description: mass of the disk}", "description: " + yaml_string(HOSTILE_TITLE) + "}")
    for old, new in SCRIPT_NAMES.items():
        text = re.sub(rf"\b{old}\b", new, text)
    # names, not units: `unit: m` and the values of `units: {yscr: m}` keep their metres
    restore = {new: old for old, new in SCRIPT_NAMES.items()}
    unit_text = re.compile(r"(unit: |units: \{.*?: |, [a-z]+: )(\w+)")
    text = "\n".join(unit_text.sub(lambda match: match.group(1) + restore.get(match.group(2), match.group(2)), line)
                     if "unit" in line else line for line in text.split("\n"))
    path = folder / "hostile.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def holocon(*arguments: str, cwd: Path) -> subprocess.CompletedProcess[bytes]:
    """A real `python -m holocon` run, output as bytes (so that any escape byte can be seen)."""
    return run_holocon(*arguments, cwd=cwd, env={"MPLBACKEND": "Agg", "NO_COLOR": ""}, timeout=600)


def pdf_text(path: Path) -> str:
    """The text of a PDF (pdftotext)."""
    return subprocess.run(["pdftotext", str(path), "-"], capture_output=True, text=True, check=True, timeout=60).stdout


def assert_inert(run: subprocess.CompletedProcess[bytes]) -> None:
    """Exit 0, no escape byte on stdout or stderr, no traceback."""
    assert run.returncode == 0, run.stderr.decode(errors="replace")
    assert not ESCAPE_BYTES.search(run.stdout) and not ESCAPE_BYTES.search(run.stderr)
    assert b"Traceback" not in run.stderr and b"internal error" not in run.stderr


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("hostile-render")
    hostile_system(path)
    return path


def test_the_hostile_file_loads(folder: Path) -> None:
    run = holocon("check", "hostile.yaml", cwd=folder)
    assert run.returncode == 0, run.stderr


# --- the escaping functions ------------------------------------------------------------------------------


@pytest.mark.parametrize("text", HOSTILE_TEXTS)
def test_terminal_and_one_line_leave_no_control_character(text: str) -> None:
    for shown in (escape.terminal(text), escape.one_line(text)):
        assert not any(char in shown for char in "\x1b\x07\x9b\u202e\u200f")
    assert "\n" not in escape.one_line(text + "\nnext")


def test_latex_text_of_every_hostile_text_compiles(tmp_path: Path) -> None:
    body = "\n\n".join(rf"\section*{{{escape.latex_text(text)}}}{escape.latex_text(text)}" for text in HOSTILE_TEXTS)
    document = "\\documentclass{article}\\usepackage[utf8]{inputenc}\\usepackage[T1]{fontenc}\\usepackage{amsmath}\n"
    document += "\\begin{document}\n" + body + "\n\\end{document}\n"
    compile_document(document, tmp_path)
    text = pdf_text(tmp_path / "d.pdf")
    assert "\\input{/etc/passwd}" in text and "root:x:0" not in text
    assert "[red]x[/red]" in text and "macro{x}$" in text  # (pdftotext drops the fi ligature of undefined)


@pytest.mark.parametrize("name", ["run#1-solve.png", "50%.png", "a b.png", "é.png", "$x&{y}~^z.png", "a.b.png", ".png", "中"])
def test_latex_file_name_is_literal_for_latex(name: str) -> None:
    safe = escape.latex_file_name(name)
    assert re.fullmatch(r"[A-Za-z0-9_-]+(\.[A-Za-z0-9]+)?", safe), safe
    assert escape.latex_file_name(safe) == safe
    assert escape.latex_file_name("run#1.png") != escape.latex_file_name("run%1.png")


def test_matplotlib_text_draws_every_hostile_text_literally(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib.figure import Figure

    from holocon.render.plot import plain_text

    with plain_text():
        for text in HOSTILE_TEXTS:
            figure = Figure()
            ax = figure.subplots()
            shown = escape.matplotlib_text(text)
            ax.set_title(shown + "$\\mu$")  # our own mathtext after the user's text still works
            ax.set_xlabel(shown)
            figure.savefig(tmp_path / "f.png")  # draws: a mathtext error would raise here
    assert escape.matplotlib_text("x" * 500, 40).endswith(" ...") and len(escape.matplotlib_text("x" * 500, 40)) <= 40


def compile_document(document: str, folder: Path, name: str = "d") -> None:
    """pdflatex the document in `folder` (a failure shows the log's first error)."""
    if shutil.which("pdflatex") is None:
        pytest.fail("pdflatex is required (see the README's set-up)")
    (folder / f"{name}.tex").write_text(document, encoding="utf-8")
    run = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "-no-shell-escape", f"{name}.tex"],
                         cwd=folder, capture_output=True, text=True, errors="replace", timeout=300, check=False)
    errors = [line for line in run.stdout.splitlines() if line.startswith("!")]
    assert run.returncode == 0, errors or run.stdout[-2000:]


# --- the commands ------------------------------------------------------------------------------------------


def test_derive_text_and_latex(folder: Path) -> None:
    assert_inert(holocon("derive", "hostile.yaml", cwd=folder))
    run = holocon("derive", "hostile.yaml", "-f", "latex", "--standalone", "-o", "derive.tex", cwd=folder)
    assert_inert(run)
    tex = (folder / "derive.tex").read_text(encoding="utf-8")
    assert "\\mathscr{y}" in tex and "\\mathfrak{theta}" in tex or "\\mathfrak{\\theta}" in tex
    assert "\\input{" not in tex
    compile_document(tex, folder, "derive")
    assert "root:x:0" not in pdf_text(folder / "derive.pdf")


def test_solve_on_the_terminal(folder: Path) -> None:
    run = holocon("solve", "hostile.yaml", "--samples", "5", cwd=folder)
    assert_inert(run)
    assert b"\\x1b]52;" in run.stdout  # shown, not run


def test_solve_styled_table_shows_rich_markup_as_text() -> None:
    from holocon.io.load import load_system_text
    from holocon.numeric.integrate import solve
    from holocon.render.table import render_table

    title = yaml_string("[red]x[/red] [/nothing] \x1b[2J Disk")
    with_markup = re.sub(r"(?m)^title: .*$", lambda match: "title: " + title, DISK.read_text(encoding="utf-8"))
    system = load_system_text(with_markup.encode(), "markup.yaml")
    text = render_table([solve(system, samples=3, t_end=0.1)], styled=True, width=200)
    assert "[red]x[/red] [/nothing]" in text and "\x1b[2J" not in text and "\\x1b[2J" in text


def test_solve_plot_and_animate(folder: Path) -> None:
    run = holocon("solve", "hostile.yaml", "--samples", "4", "--t-end", "0.12", "--plot", "p.png", "--animate", "a.gif", cwd=folder)
    assert_inert(run)
    assert (folder / "p.png").stat().st_size > 0 and (folder / "a.gif").stat().st_size > 0


def test_sweep_plot(folder: Path) -> None:
    run = holocon("sweep", "hostile.yaml", "--mu", "0.1:0.3:2", "--t-end", "0.2", "--plot", "s.png", cwd=folder)
    assert_inert(run)
    assert (folder / "s.png").stat().st_size > 0


@pytest.mark.parametrize("output", ["run#1.pdf", "50%.pdf", "a b.pdf", "é.pdf"])
def test_report_with_hostile_text_and_file_names(folder: Path, output: str) -> None:
    run = holocon("report", "hostile.yaml", "--samples", "20", "-o", output, cwd=folder)
    assert_inert(run)
    text = pdf_text(folder / output)
    assert "root:x:0" not in text and "\\input{/etc/passwd}" in text


def test_report_tex_names_a_plot_latex_can_read(folder: Path) -> None:
    run = holocon("report", "hostile.yaml", "--samples", "20", "-o", "r#1 x.tex", cwd=folder)
    assert_inert(run)
    tex = (folder / "r#1 x.tex").read_text(encoding="utf-8")
    figure = re.search(r"\\includegraphics\[[^]]*\]\{([^}]*)\}", tex).group(1)
    assert re.fullmatch(r"[A-Za-z0-9_-]+\.png", figure) and (folder / figure).is_file()
    compile_document(tex, folder, "r1x")


def test_a_failing_pdflatex_names_its_error(tmp_path: Path) -> None:
    from holocon.render.report import ReportError, compile_pdf

    with pytest.raises(ReportError) as raised:
        compile_pdf("\\documentclass{article}\\begin{document}\\undefinedmacro \x1b[2J\\end{document}\n", {})
    message = raised.value.format()
    assert "Undefined control sequence" in message and "\x1b" not in message and raised.value.hint
