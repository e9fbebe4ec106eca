"""Hostile text and names in `holocon export` (issue 22, classes 1 and 5): user text reaches exported code only
inside comments or string literals that cannot end early, and any name `check` accepts gives code that compiles.

Each hostile title / description / source file name is exported in every language and checked by the real
tool: Python imported in a subprocess (nothing runs, the numbers equal a plain-titled export's, TITLE holds the
exact text), C through gcc's preprocessor (the code after comments are removed equals the plain export's) and
compiler, Fortran through gfortran (the object defines the same symbols as the plain export's); Julia and Octave
(not installed here) by a lexical check: every line that differs from the plain export is a comment line that
cannot open a block comment.
"""

from __future__ import annotations

import functools
import itertools
import json
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from holocon.errors import SystemFileError
from holocon.escape import COMMENT_MARKERS, comment_lines
from holocon.io.load import CONSTANTS, FUNCTIONS, load_system_text
from holocon.render.export import LANGUAGES, MAX_IDENTIFIER, RESERVED, export_code, plan
from holocon.symbolic.derive import derive

pytestmark = pytest.mark.slow  # each test compiles or runs exported code (gcc, gfortran, python) for hostile names

MARKER = "pwned"  # the file every injection below tries to create in the current directory
PAYLOAD = f"__import__('os').system('touch {MARKER}')"

# name -> hostile text (titles, descriptions, file names): each closes or escapes a comment or literal somewhere
HOSTILE = {
    "triple-quote": f'"""\n{PAYLOAD}\n"""',
    "single-quote": f"'\n{PAYLOAD}\n'",
    "c-comment": f"*/ int injected(void) {{ return 1; }} /* \n */ {PAYLOAD}",
    "backslash": "C:\\xyz\\Nov\\",
    "backslash-space": "splice \\   ",
    "trigraph": "what??/\nint injected;",
    "trigraphs-run": "???/???/",
    "julia-block": f"#=\n{PAYLOAD}\n=#",
    "octave-block": f"%{{\n{PAYLOAD}\n%}}",
    "octave-hash-block": "#{\nx = 1\n#}",
    "carriage-return": f"title\r{PAYLOAD}",
    "crlf": f"title\r\n{PAYLOAD}",
    "line-separators": f"a\u2028{PAYLOAD}\u2029b\x85c\x0bd\x0ce\x1cf",
    "osc52": "\x1b]52;c;ZWNobyBwd25lZA==\x07 and \x1b[2J",
    "nul-and-controls": "a\x00b\x01c\x7f\td",
    "non-ascii": "\u0127 \u00dcn\u00efc\u00f8d\u00e9 \u4e2d\u6587 \U0001f600 \u202e\u200b",
    "encoding-cookie": "-*- coding: utf-7 -*- +AAo-" + PAYLOAD,
    "fortran": "\nend module\nmodule injected\n",
    "long": " ".join(["word"] * 30) + "x" * 40 + "\\",  # wrapped (over 100 characters), within the title's 200
}

PLAIN = "plain"


def _yaml_string(text: str) -> str:
    """A YAML double-quoted scalar holding exactly `text` (every character outside printable ASCII escaped)."""
    out = []
    for char in text:
        code = ord(char)
        if char in '"\\':
            out.append("\\" + char)
        elif 0x20 <= code < 0x7F:
            out.append(char)
        else:
            out.append(f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}")
    return '"' + "".join(out) + '"'


def _system_text(text: str, name: str = "hostile") -> str:
    """A constrained pendulum whose title, description and parameter descriptions are all `text`."""
    quoted = _yaml_string(text)
    return f"""\
name: {name}
title: {quoted}
description: {quoted}
coordinates: [x, y]
parameters:
  m: {{value: 1.5, description: {quoted}}}
  g: {{value: 9.81, description: {quoted}}}
  l: 2.0
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - x**2 + y**2 = l**2
forces:
  x: -dot(x)/10
"""


@functools.cache
def _derivation(text: str, explicit: bool | None):
    return derive(load_system_text(_system_text(text), "hostile.yaml"), explicit=explicit)


def _export(text: str, language: str, explicit: bool | None = None) -> str:
    return export_code(_derivation(text, explicit), language)


def _code_lines(code: str, language: str) -> list[str]:
    """The lines that are not whole-line comments (Python: nor the NAME, TITLE and SOURCE literals)."""
    marker = COMMENT_MARKERS[language]
    literals = ("NAME = ", "TITLE = ", "SOURCE = ") if language == "python" else ()
    return [line for line in code.split("\n") if not line.lstrip().startswith(marker) and not line.startswith(literals)]


def _assert_comments_are_sealed(code: str, plain: str, language: str) -> None:
    """Lexically: the hostile text changed only comment lines, each one line, none opening a block comment."""
    assert code.isascii()
    lines = code.split("\n")
    assert all(re.fullmatch(r"[\x20-\x7e]*", line) for line in lines), "a control character or line break in the code"
    assert _code_lines(code, language) == _code_lines(plain, language)
    marker = COMMENT_MARKERS[language]
    for line in set(lines) - set(plain.split("\n")):
        if language == "python" and line.startswith(("NAME = ", "TITLE = ", "SOURCE = ")):
            continue
        assert line == marker or line.startswith(marker + " "), line
        body = line[len(marker):]
        if language == "julia":
            assert "#=" not in line and "=#" not in line, line
        if language == "octave":
            assert not re.search(r"[%#][{}]", line), line
        if language == "c":
            assert "??" not in line and not line.rstrip().endswith("\\") and "*/" not in body and "/*" not in body, line
        if language == "python":
            assert not re.search(r"coding[:=]", line), line
        assert len(body) <= 140, line  # wrapped (Fortran's free form allows 132 characters a line)


def _nm(path: Path) -> list[str]:
    result = subprocess.run(["nm", "--defined-only", "--extern-only", str(path)], check=True, capture_output=True, text=True)
    return sorted(line.split()[-1] for line in result.stdout.splitlines() if line.strip())


def _compile_c(code: str, directory: Path) -> tuple[str, list[str]]:
    """gcc -std=c99 -Wall -Werror -c: the preprocessed text (comments removed by the compiler) and the symbols."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "export.c").write_text(code)
    flags = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror"]
    subprocess.run(["gcc", *flags, "-c", "export.c", "-o", "export.o"], check=True, capture_output=True, cwd=directory)
    preprocessed = subprocess.run(
        ["gcc", *flags, "-E", "-P", "export.c"], check=True, capture_output=True, text=True, cwd=directory,
    ).stdout
    return preprocessed, _nm(directory / "export.o")


def _compile_fortran(code: str, directory: Path) -> list[str]:
    """gfortran -std=f2008 -c: the symbols the object defines."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "export.f90").write_text(code)
    subprocess.run(["gfortran", "-std=f2008", "-c", "export.f90"], check=True, capture_output=True,
                   text=True, cwd=directory)
    return _nm(directory / "export.o")


_IMPORT = """\
import importlib.util, json, sys
import numpy as np
spec = importlib.util.spec_from_file_location("exported", sys.argv[1])
module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(module)
state = np.array([1.2, -1.6, 0.8, 0.6])
p = np.array([1.5, 9.81, 2.0])
print(json.dumps({
    "title": module.TITLE, "source": module.SOURCE,
    "rhs": [float(v) for v in module.rhs(0.3, state, 0.1, p)],
    "multipliers": [float(v) for v in module.multipliers(0.3, state, 0.1, p)],
    "residuals": [[float(v) for v in part] for part in module.residuals(0.3, state, p)],
}))
"""


def _import_python(code: str, directory: Path) -> dict:
    """Import the export in a fresh interpreter (cwd = directory) and evaluate it once; nothing else may happen."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "exported.py").write_text(code)
    result = subprocess.run([sys.executable, "-c", _IMPORT, str(directory / "exported.py")], capture_output=True, text=True,
                            cwd=directory, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    assert not (directory / MARKER).exists()
    return json.loads(result.stdout)


@pytest.fixture(scope="module")
def plain_built(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str, bool | None], Any]:
    """The plain export imported (Python) or compiled (C, Fortran) once per language and form: each case's reference."""
    folder = tmp_path_factory.mktemp("plain")

    @functools.cache
    def built(language: str, explicit: bool | None) -> Any:
        code, directory = _export(PLAIN, language, explicit), folder / f"{language}-{explicit}"
        if language == "python":
            return _import_python(code, directory)
        return _compile_c(code, directory) if language == "c" else _compile_fortran(code, directory)

    return built


@pytest.mark.parametrize("explicit", [None, False], ids=["explicit", "mass-matrix"])
@pytest.mark.parametrize("language", LANGUAGES)
@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_text_stays_in_comments_and_literals(
    case: str, language: str, explicit: bool | None, tmp_path: Path, plain_built: Callable[[str, bool | None], Any],
) -> None:
    """Title, description and parameter descriptions: the real compiler (or importer) sees the plain export's code."""
    text = HOSTILE[case]
    code, plain = _export(text, language, explicit), _export(PLAIN, language, explicit)
    _assert_comments_are_sealed(code, plain, language)
    if language == "python":
        assert code.split("\n")[0] == plain.split("\n")[0] and code.split("\n")[1] == plain.split("\n")[1]  # PEP 263 lines
        result, reference = _import_python(code, tmp_path / "hostile"), plain_built(language, explicit)
        assert result["title"] == text
        assert {key: result[key] for key in ("rhs", "multipliers", "residuals")} == {
            key: reference[key] for key in ("rhs", "multipliers", "residuals")}
        assert np.isfinite(result["rhs"]).all()
    elif language == "c":
        preprocessed, symbols = _compile_c(code, tmp_path / "hostile")
        assert (preprocessed, symbols) == plain_built(language, explicit)
        assert symbols == sorted(f"hostile_{name}" for name in ("multipliers", "residuals", "rhs"))
    elif language == "fortran":
        assert _compile_fortran(code, tmp_path / "hostile") == plain_built(language, explicit)


def test_text_in_comments_is_kept_readable() -> None:
    """Escaping loses nothing a reader needs: printable text verbatim, each line of the text its own comment line."""
    code = _export("Bead on a wire\nsecond line: 50% of (a*b)", "c")
    assert "// hostile: Bead on a wire" in code.split("\n")
    assert "// second line: 50% of (a*b)" in code.split("\n")
    assert "// C:\\xyz\\Nov\\x5c" in _export("C:\\xyz\\Nov\\", "c").split("\n")
    assert "! \\u0127bar" in _export("\u0127bar", "fortran").split("\n")
    wrapped = comment_lines("word " * 100, "julia")
    assert len(wrapped) == 5 and all(line.startswith("# word") for line in wrapped)


_HOSTILE_FILE_NAMES = [
    f'"""\n{PAYLOAD}\n""".yaml',
    "C:\\xyz\\Nov\\",
    "*?? #= %{ \u2028 \x1b]52;c;eA==\x07 \u0127.yaml",
]


@pytest.mark.parametrize("file_name", _HOSTILE_FILE_NAMES, ids=["triple-quote", "backslash", "mixed"])
def test_hostile_source_file_name_through_the_cli(file_name: str, tmp_path: Path) -> None:
    """`holocon export FILE` with a hostile FILE name: every language's output is sealed; Python imports inertly."""
    (tmp_path / file_name).write_text(_system_text(PLAIN))
    for language in LANGUAGES:
        result = subprocess.run([sys.executable, "-m", "holocon", "export", file_name, "--lang", language, "--no-cache"],
                                capture_output=True, text=True, cwd=tmp_path, check=False)
        assert result.returncode == 0, result.stderr
        _assert_comments_are_sealed(result.stdout, _export(PLAIN, language), language)
        if language == "python":
            assert _import_python(result.stdout, tmp_path / "import")["source"] == file_name
        elif language == "c":
            _compile_c(result.stdout, tmp_path / "c")
        elif language == "fortran":
            _compile_fortran(result.stdout, tmp_path / "fortran")
    assert not (tmp_path / MARKER).exists()


# Names `check` accepts that clash with something in some target: keywords, library and generated names, C
# macros, Fortran's case-blindness, the 63-character Fortran limit, the system's own prefix.
HOSTILE_NAMES = [
    "e", "np", "math", "numpy", "state", "p", "rhs", "lam", "w0", "W1", "M_PI", "M_SQRT2", "int", "real", "end", "function",
    "pi_", "state_", "dstate", "info", "dp", "n_coordinates", "zeros", "Inf", "ans", "i", "j", "x", "X", "xx", "xX",
    "hostile", "hostile_rhs", "hostile_linear_system", "double_", "a" * 62, "a" * 63, "b" * 64, "A" * 64,
]


def _names_text(names: list[str], coordinates: int, name: str = "hostile") -> str:
    """A chain of springs: the first `coordinates` names are coordinates, the rest parameters (> 0)."""
    qs, ps = names[:coordinates], names[coordinates:]
    kinetic = " + ".join(f"dot({q})**2/2" for q in qs)
    # every parameter enters the potential, so the code reads every name
    weight = " + ".join(ps)
    potential = " + ".join(f"({q} - {other})**2/2" for q, other in itertools.pairwise(qs)) + f" + ({weight})*{qs[0]}**2/2"
    parameters = "\n".join(f"  {p}: {0.5 + index / 10}" for index, p in enumerate(ps))
    return f"""\
name: {name}
coordinates: [{", ".join(qs)}]
parameters:
{parameters}
kinetic: {kinetic}
potential: {potential}
constraints:
  - {qs[0]} + {qs[1]} = sin(t)
"""


def _evaluate(code: str, state: np.ndarray, p: np.ndarray) -> np.ndarray:
    namespace: dict = {}
    exec(compile(code, "exported.py", "exec"), namespace)  # noqa: S102  (holocon's own generated code)
    return np.concatenate([namespace["rhs"](0.4, state, 0.2, p), namespace["multipliers"](0.4, state, 0.2, p)])


@pytest.mark.parametrize("explicit", [None, False], ids=["explicit", "mass-matrix"])
def test_hostile_names_compile_and_compute_like_plain_names(explicit: bool | None, tmp_path: Path) -> None:
    """Every name above (as coordinate and as parameter) gives C, Fortran and Python that compile and agree."""
    coordinates = len(HOSTILE_NAMES) // 2
    for names in (HOSTILE_NAMES, HOSTILE_NAMES[coordinates:] + HOSTILE_NAMES[:coordinates]):
        plain_names = [f"q{index}" for index in range(coordinates)] + [f"k{index}" for index in range(len(names) - coordinates)]
        hostile = derive(load_system_text(_names_text(names, coordinates), "names.yaml"), explicit=explicit)
        plain = derive(load_system_text(_names_text(plain_names, coordinates), "names.yaml"), explicit=explicit)
        exported = plan(hostile)
        identifiers = [*exported.state_names, *exported.parameter_names]
        assert len({name.lower() for name in identifiers}) == len(identifiers)
        assert all(len(name) <= MAX_IDENTIFIER and name.lower() not in RESERVED for name in identifiers)
        _compile_c(export_code(hostile, "c"), tmp_path / "c")
        _compile_fortran(export_code(hostile, "fortran"), tmp_path / "fortran")
        rng = np.random.default_rng(4)
        state, p = rng.normal(size=2 * coordinates), rng.uniform(0.5, 2.0, len(names) - coordinates)
        np.testing.assert_allclose(_evaluate(export_code(hostile, "python"), state, p),
                                   _evaluate(export_code(plain, "python"), state, p), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("system_name", ["rhs\n", "x" * 65, "a b", "a\x1bb"])
def test_system_names_no_export_could_take_are_refused_by_the_loader(system_name: str) -> None:
    """A name with a line break, a space or an escape, or longer than 64 characters, never reaches an export."""
    with pytest.raises(SystemFileError, match="system name|'name'"):
        load_system_text(_names_text(["x", "y", "k"], 2, name=_yaml_string(system_name)), "names.yaml")


@pytest.mark.parametrize("system_name", ["rhs", "9lives", "-", "M_PI", "x" * 64, "a-b_c-"])
def test_hostile_system_names_give_code_that_compiles(system_name: str, tmp_path: Path) -> None:
    """The system name makes C's function names and the Fortran module name: always a valid, free identifier."""
    text = _names_text(["x", "y", "k"], 2, name=_yaml_string(system_name))
    derivation = derive(load_system_text(text, "names.yaml"))
    prefix = plan(derivation).prefix
    assert re.fullmatch(r"[a-z][a-z0-9_]*", prefix) and len(prefix) <= 48 and prefix not in RESERVED
    _, symbols = _compile_c(export_code(derivation, "c"), tmp_path / "c")
    assert f"{prefix}_rhs" in symbols
    _compile_fortran(export_code(derivation, "fortran"), tmp_path / "fortran")
    assert (tmp_path / "fortran" / f"{prefix}.mod").exists()
    assert np.isfinite(_import_python(export_code(derivation, "python"), tmp_path / "python")["rhs"]).all()


# Names the generated code uses only where no user name is in scope (the linear solver's locals, module constants).
_SCAFFOLD = {
    "a", "b", "factor", "largest", "pivot", "row", "swap", "sum", "maxloc", "dim", "dtype",
    "NAME", "TITLE", "SOURCE", "STATE", "PARAMETERS", "PARAMETER_VALUES", "MULTIPLIERS",
}


def _identifier_tokens(code: str, language: str) -> set[str]:
    """Identifiers outside comments and string literals (not after a '.', which reads an attribute)."""
    if language == "c":  # block comments, and the directive words of #include, #ifndef, #define
        code = re.sub(r"^\s*#\s*\w+", " ", re.sub(r"/\*.*?\*/", " ", code, flags=re.DOTALL), flags=re.MULTILINE)
    code = re.sub(r'"""[^"]*"""', " ", code)
    code = "\n".join(line for line in code.split("\n") if not line.lstrip().startswith(COMMENT_MARKERS[language]))
    code = re.sub(r"'(?:[^'\\]|\\.)*'|\"(?:[^\"\\]|\\.)*\"", " ", code)
    code = re.sub(r"\b\d+(?:\.\d*)?(?:[eEdD][-+]?\d+)?(?:_dp)?\b", " ", code)  # numbers: 1.0d0, 2.5_dp
    return set(re.findall(r"(?<![\w.])[A-Za-z_]\w*", code))


def test_every_name_the_printers_write_is_reserved() -> None:
    """The code printers write no name outside RESERVED and the names `check` refuses: the rename table is complete."""
    zoo = Path(__file__).with_name("test_export.py").read_text().split('ZOO = """\\\n', 1)[1].split('"""', 1)[0]
    refused = {name.lower() for name in (*FUNCTIONS, *CONSTANTS)}
    for explicit in (None, False):
        derivation = derive(load_system_text(zoo, "zoo.yaml"), explicit=explicit)
        exported = plan(derivation)
        own = {name.lower() for name in (*exported.state_names, *exported.parameter_names)}
        own |= {exported.prefix, *(f"{exported.prefix}_{suffix}" for suffix in
                                   ("rhs", "multipliers", "residuals", "linear_system", "solve_linear", "coordinates",
                                    "constraints", "parameters"))}
        for language in LANGUAGES:
            unknown = {
                token for token in _identifier_tokens(export_code(derivation, language), language)
                if token.lower() not in RESERVED | refused | own and token not in _SCAFFOLD and not re.fullmatch(r"w\d+", token)
            }
            assert not unknown, (language, sorted(unknown))


@pytest.mark.parametrize("language", ["julia", "octave"])
def test_hostile_exports_run_where_installed(language: str, tmp_path: Path) -> None:
    """Where julia or octave-cli is on PATH, a hostile-titled export loads and prints the plain export's numbers."""
    program = {"julia": ["julia", "--startup-file=no"], "octave": ["octave-cli", "--no-gui", "--quiet"]}[language]
    if shutil.which(program[0]) is None:
        pytest.skip(f"{program[0]} is not installed (the lexical check above covers the text)")
    outputs = []
    for index, text in enumerate([HOSTILE["julia-block"] + HOSTILE["octave-block"] + HOSTILE["triple-quote"], PLAIN]):
        source = tmp_path / f"export{index}{'.jl' if language == 'julia' else '.m'}"
        source.write_text(_export(text, language))
        call = ("println(rhs(0.3, [1.2, -1.6, 0.8, 0.6], 0.1, [1.5, 9.81, 2.0]))" if language == "julia"
                else "disp(rhs(0.3, [1.2; -1.6; 0.8; 0.6], 0.1, [1.5; 9.81; 2.0]))")
        script = tmp_path / f"run{index}{'.jl' if language == 'julia' else '.m'}"
        script.write_text((f'include("{source}")' if language == "julia" else f"source('{source}');") + "\n" + call + "\n")
        result = subprocess.run([*program, str(script)], capture_output=True, text=True, cwd=tmp_path, timeout=300, check=True)
        outputs.append(result.stdout)
    assert outputs[0] == outputs[1]
    assert not (tmp_path / MARKER).exists()
