"""Escaping of untrusted text (titles, descriptions, names, file names) for every output language holocon writes.

Every writer that puts text from a system file, a cache entry or the command line into an output goes through
one of these functions; none of them can be closed early by what they are given.
"""

from __future__ import annotations

import re
import textwrap
import unicodedata

# Characters that end a line for some reader: Python's str.splitlines set (C, Fortran, Julia and Octave
# compilers end a comment at \n or \r; editors and Python itself also at the others).
_LINE_BREAKS = re.compile("[\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029]+")


def _visible(char: str) -> str:
    """A control, format or unassigned character as \\xNN / \\uNNNN text; any other character itself."""
    return char if unicodedata.category(char)[0] != "C" else repr(char)[1:-1].replace("'", "")


def terminal(text: str) -> str:
    """Text for a terminal: control characters (escape codes, OSC sequences) shown as \\xNN, newlines kept."""
    return "".join(char if char == "\n" else _visible(char) for char in text)


def one_line(text: str) -> str:
    """Text on one line: every run of line breaks as one space, other control characters shown as \\xNN."""
    return "".join(_visible(char) for char in _LINE_BREAKS.sub(" ", text))


# --- code: comments and string literals of Python, C, Fortran, Julia and Octave ----------------------------
COMMENT_MARKERS = {"python": "#", "c": "//", "fortran": "!", "julia": "#", "octave": "%"}
COMMENT_WIDTH = 100  # characters of user text per comment line (Fortran's free form allows 132 in all)


def _code_line(line: str, language: str) -> str:
    """One line of printable ASCII (already free of line breaks) defused for a line comment of `language`.

    Why each rule: C -- a trigraph ??/ is a backslash, and a backslash at the end of a line (gcc: also before
    trailing spaces) splices the next line into a // comment, so no ?? survives and a final backslash is written
    \\x5c; */ and /* are split so that no compiler or reader sees a block comment. Python -- 'coding:' on
    line 1 or 2 is an encoding declaration (PEP 263). Julia -- #= and =# delimit block comments. Octave -- %{,
    #{, %} and #} delimit block comments (on their own line; split anywhere, for every reader).
    """
    if language == "c":
        line = re.sub(r"\?(?=\?)", "? ", line)
        line = line.replace("*/", "* /").replace("/*", "/ *")
        stripped = line.rstrip(" ")
        if stripped.endswith("\\"):
            line = stripped[:-1] + "\\x5c"
    elif language == "python":
        line = re.sub(r"(coding)([:=])", r"\1 \2", line, flags=re.IGNORECASE)
    elif language == "julia":
        line = line.replace("#=", "# =").replace("=#", "= #")
    elif language == "octave":
        line = re.sub(r"([%#])(?=[{}])", r"\1 ", line)
    elif language != "fortran":
        raise ValueError(f"no comment syntax for language {language!r}")
    return line


def comment(text: str, language: str) -> str:
    """Text for one line comment of `language` (python, c, fortran, julia, octave), ASCII, that cannot end early.

    Line breaks become spaces, control characters \\xNN and non-ASCII characters \\uNNNN (so that no compiler
    meets an encoding it refuses); then the language's own comment hazards are defused (_code_line).
    """
    return _code_line(one_line(text).encode("ascii", "backslashreplace").decode("ascii"), language)


def comment_lines(text: str, language: str, width: int = COMMENT_WIDTH) -> list[str]:
    """Text as whole comment lines of `language`, marker included: one or more per line of `text`, wrapped at `width`.

    Every returned line starts with the marker and a space and holds no line break, so nothing in `text` can
    leave the comment; an empty `text` gives the bare marker.
    """
    marker = COMMENT_MARKERS[language]
    lines = []
    for paragraph in _LINE_BREAKS.split(text):
        # wrapped before escaping, so that no \\xNN or \\uNNNN is cut in two (escapes make a line longer, never unsafe)
        pieces = textwrap.wrap(paragraph, width, break_on_hyphens=False, replace_whitespace=False, expand_tabs=False) or [""]
        lines += [f"{marker} {comment(piece, language)}".rstrip(" ") for piece in pieces]
    return lines


def python_string(text: str) -> str:
    """A Python string literal (quotes included) whose value is `text`: ASCII, one line, no way to close it early."""
    return ascii(text)


# --- LaTeX (text mode and file names) and matplotlib text -------------------------------------------------
# Characters pdflatex sets with inputenc utf8 and the T1 and TS1 (textcomp) encodings: the code points of
# TeX Live's t1enc.dfu and ts1enc.dfu, as ranges. Any other character stops pdflatex ("Unicode character ...
# not set up for use with LaTeX"), so latex_text replaces it.
_LATEX_RANGES = (
    "00A0-00B7 00B9-00FF 0100-0125 0128-0137 0139-013E 0141-0148 014A-0165 0168-017E 0192 01C4-01D4 01E2-01E3"
    " 01E6-01EB 01F0 01F4-01F5 0218-021B 0232-0233 0237 02C7 02D8-02D9 02DB 02DD 0E3F 1E02-1E03 1E0D 1E1E-1E21"
    " 1E25 1E30-1E31 1E37 1E43 1E45 1E47 1E5B 1E63 1E6D 1E8E-1E91 1E9E 1EF2-1EF3 2010-2016 2018-2022 2030-2031"
    " 2039-203B 203D 2044 204E 2052 20A1 20A4 20A6 20A9 20AB 20AC 20B1 2103 2116-2117 211E 2120 2122 2126-2127"
    " 212E 2190-2193 2329-232A 2422-2423 25E6 25EF 266A 27E8-27E9 3008-3009 FB00-FB06"
)
_LATEX_CHARS = frozenset(
    chr(code)
    for part in _LATEX_RANGES.split()
    for start, _, end in [part.partition("-")]
    for code in range(int(start, 16), int(end or start, 16) + 1)
)
_LATEX_SPECIAL = {
    "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{", "}": r"\}",
    "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "\\": r"\textbackslash{}",
    "<": r"\textless{}", ">": r"\textgreater{}", "|": r"\textbar{}",
}
# Letters LaTeX has in math mode only (amsmath, amssymb): set there from text.
_LATEX_MATH_LETTERS = {"\u0127": r"\hbar", "\u210f": r"\hbar", "\u2113": r"\ell", "\u2135": r"\aleph"}
_GREEK_LETTERS = frozenset({
    "alpha", "beta", "gamma", "delta", "epsilon", "zeta", "eta", "theta", "iota", "kappa", "lamda", "lambda", "mu",
    "nu", "xi", "pi", "rho", "sigma", "tau", "upsilon", "phi", "chi", "psi", "omega",
})
_LATEX_UPPER_GREEK = frozenset({"gamma", "delta", "theta", "lambda", "xi", "pi", "sigma", "upsilon", "phi", "psi", "omega"})
_GREEK_AS_LATIN = {
    "alpha": "A", "beta": "B", "epsilon": "E", "zeta": "Z", "eta": "H", "iota": "I", "kappa": "K", "mu": "M", "nu": "N",
    "rho": "P", "tau": "T", "chi": "X",
}
LATEX_UNKNOWN = "?"  # what latex_text sets for a character pdflatex has no glyph for (CJK, emoji, ...)


def _greek_command(name: str) -> str | None:
    """\\alpha for GREEK SMALL LETTER ALPHA, \\Omega for GREEK CAPITAL LETTER OMEGA; None for others."""
    words = name.split()
    if len(words) != 4 or words[:2] != ["GREEK", "SMALL"] and words[:2] != ["GREEK", "CAPITAL"] or words[2] != "LETTER":
        return None
    letter = words[3].lower().replace("lamda", "lambda")
    if letter == "omicron":
        return "o" if words[1] == "SMALL" else "O"
    if letter not in _GREEK_LETTERS:
        return None
    if words[1] == "SMALL":
        return "\\" + letter
    # capitals without a command of their own are the Latin letters they look like (Alpha is A)
    return "\\" + letter.capitalize() if letter in _LATEX_UPPER_GREEK else _GREEK_AS_LATIN.get(letter)


def _latex_char(char: str) -> str:
    if char in _LATEX_SPECIAL:
        return _LATEX_SPECIAL[char]
    if char.isascii():
        return char if char.isprintable() else " "
    if unicodedata.category(char)[0] in "CZ":  # controls, format characters (U+202E), odd spaces
        return " "
    if char in _LATEX_CHARS:
        return char
    if char in _LATEX_MATH_LETTERS:
        return rf"\ensuremath{{{_LATEX_MATH_LETTERS[char]}}}"
    command = _greek_command(unicodedata.name(char, ""))
    if command is not None:
        return rf"\ensuremath{{{command}}}" if command.startswith("\\") else command
    decomposed = unicodedata.normalize("NFKD", char)
    if decomposed != char:  # a letter with an accent T1 lacks, a ligature, a fullwidth form: its parts
        return "".join(_latex_char(part) for part in decomposed if unicodedata.category(part) != "Mn")
    return LATEX_UNKNOWN


def latex_text(text: str) -> str:
    """Text for LaTeX's text mode: specials escaped, one line, every character one pdflatex can set (else ?)."""
    return "".join(_latex_char(char) for char in re.sub(r"\s+", " ", text))


_FILE_NAME_UNSAFE = re.compile(r"[^A-Za-z0-9_-]+")


def latex_file_name(name: str) -> str:
    """A file name LaTeX reads literally (\\includegraphics): ASCII letters, digits, - and _ and one dot.

    A name that had to change gets 8 hex digits of its hash, so that two names differing only in the
    characters replaced ('run#1', 'run%1') stay apart.
    """
    ascii_name = "".join(c for c in unicodedata.normalize("NFKD", name) if unicodedata.category(c) != "Mn")
    stem, dot, extension = ascii_name.rpartition(".")
    if not dot:
        stem, extension = name, ""
    safe_stem = _FILE_NAME_UNSAFE.sub("_", stem).strip("_") or "file"
    safe_extension = _FILE_NAME_UNSAFE.sub("", extension)
    if safe_stem != stem or safe_extension != extension or ascii_name != name:
        import hashlib

        safe_stem += "-" + hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    return f"{safe_stem}.{safe_extension}" if safe_extension else safe_stem


def matplotlib_text(text: str, width: int | None = None) -> str:
    """Text for a matplotlib label or title: one line (shortened to `width`), no mathtext, no control characters.

    matplotlib parses text between two unescaped $ as mathtext (where \\undefinedmacro is an error at draw
    time); every $ is escaped, and a trailing backslash, which would escape a $ written after it, is spaced off.
    """
    line = one_line(text)
    if width is not None and len(line) > width:
        line = line[: max(width - 4, 1)].rstrip() + " ..."
    line = line.replace("$", r"\$")
    return line + " " if line.endswith("\\") else line
