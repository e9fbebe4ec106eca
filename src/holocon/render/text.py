"""Text report of a derivation: plain ASCII in the input language, or unicode + ANSI styling for a terminal."""

from __future__ import annotations

import io
import shutil
import textwrap
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import sympy
from sympy.printing.pretty.pretty import PrettyPrinter
from sympy.printing.pretty.stringpict import prettyForm

from holocon.escape import terminal
from holocon.io.expr import as_expr, text_printer, to_text
from holocon.model import Derivation
from holocon.render.sections import (
    Block,
    Entry,
    Label,
    Line,
    Relation,
    UnitMark,
    blocks,
    display_names,
    unit_after_value,
)

if TYPE_CHECKING:
    from rich.console import Console

# rich is imported by the styled functions only: the plain report, the default when piped, does not need
# its ~35 ms of imports.

HEADING_STYLE = "bold cyan"
NOTE_STYLE = "dim"
INDENT = "  "
PLAIN_WIDTH = 100  # prose is wrapped here; expressions stay on one line, greppable
NOTE_COLUMN = 72  # notes are aligned after bodies up to this wide
Printer = Callable[[sympy.Expr], str]  # to_text, or one document's remembering text_printer()


def clean_text(text: str) -> str:
    """User prose with control characters (escape codes) shown as \\xNN instead of acting (holocon.escape.terminal)."""
    return terminal(text)


# --- plain -------------------------------------------------------------------------------------


def _prose(row: Relation | Line) -> str | None:
    """The text of a row that is prose only (wrapped as text, not laid out as a formula)."""
    if isinstance(row, Line) and all(isinstance(part, str) for part in row.parts):
        return clean_text("".join(row.parts))  # type: ignore[arg-type]
    return None


def _plain_value(value: sympy.Expr | str | tuple[sympy.Expr, ...] | UnitMark, text: Printer = to_text) -> str:
    if isinstance(value, UnitMark):
        return f" [{value.text}]"
    if isinstance(value, str):
        return clean_text(value)
    if isinstance(value, tuple):
        return ", ".join(text(item) for item in value) if value else "(none)"
    return text(value)


def _plain_lhs(lhs: sympy.Expr | Label | Entry, text: Printer = to_text) -> str:
    if isinstance(lhs, Entry):
        return f"{lhs.base}[{','.join(str(i) if isinstance(i, int) else text(i) for i in lhs.indices)}]"
    return f"{lhs.base}_{lhs.index.name}" if isinstance(lhs, Label) else text(lhs)


def _plain_row(row: Relation | Line, tag_width: int, text: Printer = to_text) -> tuple[str, str]:
    """A row as (body, note); the note is printed aligned after the body."""
    prose = _prose(row)
    if prose is not None:
        return textwrap.fill(prose, PLAIN_WIDTH, initial_indent=INDENT, subsequent_indent=INDENT), ""
    if isinstance(row, Line):
        return INDENT + "".join(_plain_value(part, text) for part in row.parts), ""
    tag = f"{text(row.tag)}:".ljust(tag_width + 2) if row.tag is not None else ""
    lhs, rhs = _plain_lhs(row.lhs, text), _plain_value(row.rhs, text)
    # a number takes its unit after it (m = 0.3 kg); an expression, which may run for a thousand characters,
    # has it after the name, where it is read first (ddot(x) [m/s^2] = ...), as in a CSV header
    if row.unit and unit_after_value(row):
        rhs = f"{rhs} {row.unit}"
    elif row.unit:
        lhs = f"{lhs} [{row.unit}]"
    return f"{INDENT}{tag}{lhs} = {rhs}", clean_text(row.note)


def _tag_width(block: Block, text: Printer = to_text) -> int:
    tags = [len(text(row.tag)) for row in block.rows if isinstance(row, Relation) and row.tag is not None]
    return max(tags, default=0)


def plain_block(block: Block, text: Printer = to_text) -> str:
    """One section as plain ASCII lines: the title underlined, then one row a line (`text` prints expressions)."""
    width = _tag_width(block, text)
    rows = [_plain_row(row, width, text) for row in block.rows]
    # Notes line up after the short bodies only: one long expression must not push every note (and pad every
    # line with spaces) hundreds of columns to the right. A longer body has its note right after it.
    column = max((len(body) for body, note in rows if note and len(body) <= NOTE_COLUMN), default=0)
    lines = [block.title, "-" * len(block.title)]
    lines += [f"{body.ljust(column)}    ({note})" if note else body for body, note in rows]
    return "\n".join(lines) + "\n"


# --- styled ------------------------------------------------------------------------------------


def _dotted(expr: sympy.Basic) -> sympy.Basic:
    """Velocities and accelerations renamed so that pretty() prints them with dots (θ̇, ÿ)."""
    return expr.xreplace(display_names(expr))


def _pretty_form(value: sympy.Expr | str | Label | Entry | tuple[sympy.Expr, ...] | UnitMark, printer: PrettyPrinter) -> prettyForm:
    if isinstance(value, UnitMark):
        return prettyForm(f" [{value.text}]")
    if isinstance(value, str):
        return prettyForm(clean_text(value))
    if isinstance(value, Entry):
        form = prettyForm(value.base + "[")
        for position, index in enumerate(value.indices):
            piece = prettyForm(str(index)) if isinstance(index, int) else printer._print(index)
            form = prettyForm(*form.right("," if position else "", piece))
        return prettyForm(*form.right("]"))
    if isinstance(value, Label):
        # p_θ rather than sympy's pₜₕₑₜₐ: few letters have unicode subscripts
        return prettyForm(*prettyForm(value.base + "_").right(printer._print(value.index)))
    if isinstance(value, tuple):
        if not value:
            return prettyForm("(none)")
        form = printer._print(_dotted(value[0]))
        for item in value[1:]:
            form = prettyForm(*form.right(", ", printer._print(_dotted(item))))
        return form
    return printer._print(_dotted(as_expr(value)))


def _pretty_row(row: Relation | Line, printer: PrettyPrinter, width: int) -> str:
    prose = _prose(row)
    if prose is not None:
        return textwrap.fill(prose, width, initial_indent=INDENT, subsequent_indent=INDENT)
    if isinstance(row, Line):
        form = prettyForm("")
        for part in row.parts:
            form = prettyForm(*form.right(_pretty_form(part, printer)))
    else:
        form = _pretty_form(row.lhs, printer)
        value = _pretty_form(row.rhs, printer)
        if row.unit and unit_after_value(row):
            value = prettyForm(*value.right(" " + row.unit))
        elif row.unit:
            form = prettyForm(*form.right(f" [{row.unit}]"))
        form = prettyForm(*form.right(" = ", value))
        if row.tag is not None:
            form = prettyForm(*_pretty_form(row.tag, printer).right(": ", form))
    picture = form.render(wrap_line=True, num_columns=max(width - len(INDENT), 20), use_unicode=True)
    return "\n".join(INDENT + line.rstrip() for line in picture.split("\n"))


def styled_block(block: Block, console: Console, width: int) -> None:
    """One section printed to `console`: a styled heading and unicode 2-D expressions."""
    from rich.text import Text

    printer = PrettyPrinter({"use_unicode": True, "num_columns": width - len(INDENT), "wrap_line": True})
    console.print(Text(block.title, style=HEADING_STYLE), soft_wrap=True)
    for row in block.rows:
        # soft_wrap: rich must not re-wrap or crop the 2-D pictures sympy already laid out
        console.print(Text(_pretty_row(row, printer, width)), soft_wrap=True, end="")
        if isinstance(row, Relation) and row.note:
            console.print(Text("    " + clean_text(row.note), style=NOTE_STYLE), soft_wrap=True, end="")
        console.print()
    console.print()


def _console(width: int) -> tuple[Console, io.StringIO]:
    from rich.console import Console

    buffer = io.StringIO()
    # Every setting explicit so the result does not depend on NO_COLOR, TERM or COLUMNS.
    console = Console(
        file=buffer, width=width, height=24, force_terminal=True, color_system="standard", no_color=False,
        highlight=False, markup=False, emoji=False, legacy_windows=False, force_jupyter=False, force_interactive=False,
    )
    return console, buffer


def render_derivation(
    derivation: Derivation, styled: bool, sections: Sequence[str] | None = None, width: int | None = None
) -> str:
    """The derivation as a readable report: plain ASCII, or unicode with ANSI styling when `styled`."""
    chosen = blocks(derivation, sections)
    if not styled:
        # one remembering printer for the report: the reduced system and the mu -> 0 limit print the
        # accelerations and their denominators again (benchmarks/README.md, "Session 10, H1")
        text = text_printer()
        return "\n".join(plain_block(block, text) for block in chosen)
    columns = width or shutil.get_terminal_size((100, 24)).columns
    console, buffer = _console(columns)
    for block in chosen:
        styled_block(block, console, columns)
    return buffer.getvalue()
