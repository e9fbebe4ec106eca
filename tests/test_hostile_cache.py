"""Hostile cache entries (issue 22, class 2) and user names that meet generated code (class 5, numeric part).

Each tampered entry has a valid header (length and digest recomputed), so only its content is foreign: it must
count as damaged (logged "damaged", recomputed) without running anything, creating any file, or reaching an output.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import sympy
from conftest import PENDULUM_TEXT
from helpers import run_holocon

from holocon.errors import HoloconError
from holocon.io.cache import ENV_LOG, _pickle, cached_derive, clear_cache, read_entry, write_entry
from holocon.io.load import load_system_text
from holocon.numeric.integrate import solve
from holocon.numeric.model import (
    MAX_POWER_EXPONENT,
    UnsafeSource,
    check_closed_code,
    check_printed_latex,
    generate_code,
    validate_source,
)
from holocon.symbolic.derive import derive

pytestmark = pytest.mark.slow  # real CLI runs against planted cache entries


def run_cli(*args: str, cache: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return run_holocon(*args, cache=cache, env={ENV_LOG: str(cache.parent / "events.log")}, timeout=timeout)


def events(cache: Path) -> list[str]:
    log = cache.parent / "events.log"
    return [line.split(" ")[0] for line in log.read_text().splitlines()] if log.exists() else []


def rewrite(entry: Path, payload: bytes) -> None:
    """Replace an entry's payload and fix its header's length and digest, as a deliberate tamperer would."""
    fields = entry.read_bytes().partition(b"\n")[0].decode().split(" ")
    fields[4], fields[5] = str(len(payload)), hashlib.sha256(payload).hexdigest()
    entry.write_bytes(" ".join(fields).encode() + b"\n" + payload)


def entries(cache: Path, magic: bytes, marker: bytes = b"") -> list[Path]:
    found = []
    for entry in sorted(cache.glob("*.entry")):
        header, _, payload = entry.read_bytes().partition(b"\n")
        if header.startswith(magic + b" ") and marker in payload:
            found.append(entry)
    return found


# ---------------------------------------------------------------------------------------- value entries


class _Planted:
    """Reduces to a call of an arbitrary callable: what a hostile pickle holds."""

    def __init__(self, function: object, arguments: tuple) -> None:
        self.function, self.arguments = function, arguments

    def __reduce__(self) -> tuple:
        return self.function, self.arguments


def _with_node(payload: bytes, edit) -> bytes:
    document = json.loads(payload)
    edit(document)
    return json.dumps(document).encode()


def _symbol_index(document: dict, name: str) -> int:
    return next(i for i, node in enumerate(document["nodes"]) if node[:2] == ["s", name])


def _hostile_payloads(marker: Path) -> dict[str, bytes]:
    command = f"__import__('os').system('touch {marker}')"
    system = load_system_text(PENDULUM_TEXT, "bob.yaml")
    good = _pickle(derive(system))
    return {
        # the case: sympify would evaluate the string when Lambda (or sin, or Symbol's sympify) is built
        "pickle-lambda": pickle.dumps(_Planted(sympy.Lambda, ((), command))),
        "pickle-sin": pickle.dumps(_Planted(sympy.sin, (command,))),
        "pickle-system": pickle.dumps(_Planted(os.system, (f"touch {marker}",))),
        # the JSON node table: a class outside the set, a string where a node goes, a symbol whose name is code
        "node-lambda": _with_node(good, lambda d: d["nodes"].append(["Lambda", 0, 1])),
        "node-string-argument": _with_node(good, lambda d: d["nodes"].__setitem__(-1, ["sin", command])),
        "node-forward-reference": _with_node(good, lambda d: d["nodes"].__setitem__(0, ["sin", len(d["nodes"]) + 5])),
        "symbol-named-code": _with_node(good, lambda d: d["nodes"].__setitem__(_symbol_index(d, "x"), ["s", command, []])),
        "symbol-bad-assumption": _with_node(good, lambda d: d["nodes"].__setitem__(_symbol_index(d, "x"), ["s", "x", [["__class__", True]]])),
        "record-outside-the-set": _with_node(good, lambda d: d.__setitem__("value", {"r": "os.system", "f": [command]})),
        "float-infinite": _with_node(good, lambda d: d["nodes"].append(["f", 0, 0, 0, 1, 53])),
        "huge-integer": _with_node(good, lambda d: d["nodes"].append(["i", int("9" * 4000)])),
        "control-text": _with_node(good, lambda d: d["value"]["f"][0]["f"].__setitem__(4, "\x1b]52;c;aGk=\x07")),
    }


HOSTILE = list(_hostile_payloads(Path("/nonexistent")).keys())


@pytest.mark.parametrize("kind", HOSTILE)
def test_a_hostile_value_entry_is_damage_and_runs_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, kind: str) -> None:
    monkeypatch.setenv(ENV_LOG, str(tmp_path / "events.log"))
    monkeypatch.chdir(tmp_path)
    marker = tmp_path / "executed"
    system = load_system_text(PENDULUM_TEXT, "bob.yaml")
    cache = tmp_path / "cache"
    fresh = cached_derive(system, directory=cache)
    (entry,) = entries(cache, b"holocon-cache")
    rewrite(entry, _hostile_payloads(marker)[kind])
    key = entry.name.removesuffix(".entry")
    assert read_entry(entry, key, "bob.yaml") is None
    assert cached_derive(system, directory=cache) == fresh == derive(system)
    assert not marker.exists()
    logged = [line.split(" ")[0] for line in (tmp_path / "events.log").read_text().splitlines()]
    assert logged == ["miss", "stored", "damaged", "damaged", "miss", "stored"]  # read_entry's, then cached_derive's


def test_every_shipped_derivation_is_cached_faithfully(tmp_path: Path) -> None:
    """The allow-list admits all that holocon writes: every shipped system's derivation round-trips and is stored."""
    from conftest import SYSTEM_FILES, derived

    for path in SYSTEM_FILES:
        derivation = derived(str(path))
        target = tmp_path / f"{Path(path).stem}.entry"
        write_entry(target, "k" * 64, derivation)  # raises UnfaithfulEntry if anything were refused
        assert read_entry(target, "k" * 64) == derivation


def test_a_value_outside_the_set_is_not_stored(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from holocon.io.cache import UnfaithfulEntry

    with pytest.raises(UnfaithfulEntry):
        write_entry(tmp_path / "x.entry", "k" * 64, sympy.Lambda((sympy.Symbol("x"),), sympy.Symbol("x")))
    assert not (tmp_path / "x.entry").exists()


def test_the_cli_refuses_a_planted_derivation_entry(tmp_path: Path) -> None:
    cache, marker = tmp_path / "cache", tmp_path / "executed"
    (tmp_path / "bob.yaml").write_text(PENDULUM_TEXT)
    first = run_cli("derive", str(tmp_path / "bob.yaml"), "--format", "json", cache=cache)
    assert first.returncode == 0, first.stderr.decode()
    for kind in ("pickle-lambda", "symbol-named-code", "node-lambda"):
        (entry,) = entries(cache, b"holocon-cache")
        rewrite(entry, _hostile_payloads(marker)[kind])
        again = run_cli("derive", str(tmp_path / "bob.yaml"), "--format", "json", cache=cache)
        assert again.returncode == 0, again.stderr.decode()
        assert again.stdout == first.stdout
        assert events(cache)[-3:] == ["damaged", "miss", "stored"]
        assert not marker.exists()


# ----------------------------------------------------------------------------------------- closed forms


def test_a_cached_closed_form_cannot_put_input_into_a_report(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    first = run_cli("report", "disk", "-o", str(tmp_path / "first.tex"), cache=cache)
    assert first.returncode == 0, first.stderr.decode()
    tampered = 0
    for entry in entries(cache, b"holocon-code", b'"latex"'):
        document = json.loads(entry.read_bytes().partition(b"\n")[2])
        for _, printed in document["expressions"]:
            printed["latex"] = r"\input{/etc/passwd}"
        rewrite(entry, json.dumps(document).encode())
        tampered += 1
    assert tampered >= 1
    second = run_cli("report", "disk", "-o", str(tmp_path / "second.tex"), cache=cache)
    assert second.returncode == 0, second.stderr.decode()
    text = (tmp_path / "second.tex").read_text()
    assert r"\input" not in text and "root:" not in text
    assert "damaged" in events(cache)
    assert text == (tmp_path / "first.tex").read_text().replace("first-solve.png", "second-solve.png")


@pytest.mark.parametrize("latex", [
    r"\input{/etc/passwd}", r"\include{x}", r"\openin5=/etc/passwd", r"\def\x{y}\x", r"\catcode`\^=7",
    "^^5cinput{/etc/passwd}", r"x \% y", "x # y", r"\immediate\write18{touch x}", "}{", r"\csname input\endcsname",
    "\\", "x\ny", r"\text{$\input{x}$}",
])
def test_printed_latex_outside_sympys_commands_is_refused(latex: str) -> None:
    with pytest.raises(UnsafeSource):
        check_printed_latex(latex)


def test_printed_latex_admits_what_sympy_prints() -> None:
    t = sympy.Symbol("t")
    names = ["t", "tau", "t_1", "xdot", "alpha_bar", "hbar", "Omega", "xprime", "ell", "xmathring", "theta_vec"]
    functions = [sympy.sin, sympy.cos, sympy.tan, sympy.exp, sympy.log, sympy.sqrt, sympy.Abs, sympy.sign, sympy.asinh,
                 sympy.atan, sympy.sinh, sympy.cosh, sympy.acot]
    for name in names:
        symbol = sympy.Symbol(name)
        for function in functions:
            check_printed_latex(sympy.latex(sympy.Float(0.25) * function(symbol) * sympy.exp(-0.5 * symbol) + symbol ** sympy.Rational(3, 2)))
    check_printed_latex(sympy.latex(sympy.atan2(t, 1 + t) + sympy.I * t + sympy.oo + sympy.zoo))


def test_a_closed_form_entry_with_a_hostile_field_is_refused() -> None:
    good = {"expressions": [["x", {"text": "0.1*cos(t)", "short": "0.1*cos(t)", "latex": r"0.1 \cos{\left(t \right)}"}]],
            "source": "def f(t):\n    return [cos(t)]\n", "multipliers": False, "reason": ""}
    check_closed_code(json.dumps(good))
    for field, value in (("text", "x\x1b[2J"), ("short", "os.system('x')"), ("latex", r"\input{x}")):
        bad = json.loads(json.dumps(good))
        bad["expressions"][0][1][field] = value
        with pytest.raises(UnsafeSource):
            check_closed_code(json.dumps(bad))
    with pytest.raises(UnsafeSource):
        check_closed_code(json.dumps({"expressions": None, "reason": "no\x1b]0;title\x07"}))


# ----------------------------------------------------------------------------------------- numeric code


BOMBS = {
    "power-tower": "zz = 9**9**9",
    "float-power": "zz = 2.0**99999.0",
    "big-exponent": f"zz = x0**{MAX_POWER_EXPONENT * 10}.0",
    "nested-constant-powers": "zz = 2.0**(2.0**2.0)",
    "integer-squarings": "zz = 123456789012345678901234567890*123456789012345678901234567890",
    "huge-integer-in-division": "zz = " + "9" * 400 + "/3",
    "infinite-float": "zz = 1e999",
    "import": "import os",
    "dunder-import": "zz = __import__('os')",
    "attribute": "zz = t.__class__",
    "subscript": "zz = t[0]",
    "deep-nesting": "zz = " + "-" * 950 + "t",
    "lambda": "zz = (lambda: 0)()",
    "string": "zz = 'x'",
}


@pytest.mark.parametrize("bomb", list(BOMBS))
def test_the_validator_refuses_resource_bombs_and_foreign_code(bomb: str) -> None:
    source = f"def f(t):\n    x0 = t\n    {BOMBS[bomb]}\n    return [x0]\n"
    with pytest.raises(UnsafeSource):
        validate_source(source)


def test_the_validator_refuses_a_long_source() -> None:
    from holocon.numeric.model import MAX_SOURCE_CHARS

    with pytest.raises(UnsafeSource):
        validate_source("def f(t):\n" + "    x0 = t\n" * (MAX_SOURCE_CHARS // 11 + 1) + "    return [t]\n")


def test_the_validator_admits_every_shipped_systems_code() -> None:
    """What the generator emits for every shipped system (and big rationals) passes: the bounds are not too tight."""
    from conftest import SYSTEM_FILES, loaded

    for path in SYSTEM_FILES:
        for source in generate_code(loaded(str(path)), derivation=derive(loaded(str(path)), explicit=False)).sources.values():
            validate_source(source)
    big = PENDULUM_TEXT.replace("g: 9.81", "g: 9.8100000000000000000000000000000000001234567890123")
    for source in generate_code(load_system_text(big, "big.yaml")).sources.values():
        validate_source(source)


@pytest.mark.parametrize("bomb", ["power-tower", "integer-squarings", "dunder-import"])
def test_a_bomb_in_cached_numeric_code_is_refused_by_the_cli(tmp_path: Path, bomb: str) -> None:
    cache = tmp_path / "cache"
    (tmp_path / "bob.yaml").write_text(PENDULUM_TEXT)
    arguments = ("solve", str(tmp_path / "bob.yaml"), "--t-end", "1", "--samples", "3", "--format", "csv")
    first = run_cli(*arguments, cache=cache)
    assert first.returncode == 0, first.stderr.decode()
    (entry,) = entries(cache, b"holocon-code", b'"dynamics"')
    document = json.loads(entry.read_bytes().partition(b"\n")[2])
    source = document["sources"]["dynamics"]
    document["sources"]["dynamics"] = source.replace("):\n", f"):\n    {BOMBS[bomb]}\n", 1)
    rewrite(entry, json.dumps(document).encode())
    started = time.monotonic()
    again = run_cli(*arguments, cache=cache, timeout=120)
    assert again.returncode == 0, again.stderr.decode()
    assert time.monotonic() - started < 60
    assert again.stdout == first.stdout
    assert "damaged" in events(cache)


# ------------------------------------------------------------------------------------------ cache clear


def test_cache_clear_removes_its_entries_and_lists_the_rest(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    assert run_cli("derive", "pendulum", cache=cache).returncode == 0
    ours = sorted(cache.glob("*.entry"))
    assert ours
    (cache / "notes.txt").write_text("not ours")
    (cache / ("a" * 64 + ".entry")).mkdir()
    (cache / ("b" * 64 + ".entry")).symlink_to(tmp_path / "notes-elsewhere")
    (tmp_path / "notes-elsewhere").write_text("kept")
    (cache / "odd\x1b[31mname").write_text("")
    stale = cache / (".0123456789abcdef.x1y2z3.tmp")
    stale.write_text("half an entry")
    result = run_cli("cache", "clear", cache=cache)
    assert result.returncode == 0, result.stderr.decode()
    assert f"removed {len(ours)} entr" in result.stdout.decode()
    assert not any(path.exists() for path in ours) and not stale.exists()
    assert (cache / "notes.txt").read_text() == "not ours" and (cache / ("a" * 64 + ".entry")).is_dir()
    assert (tmp_path / "notes-elsewhere").read_text() == "kept" and (cache / ("b" * 64 + ".entry")).is_symlink()
    stderr = result.stderr.decode()
    assert "left 4 files" in stderr and "notes.txt" in stderr and "\x1b" not in stderr and "not a regular file" in stderr
    info = run_cli("cache", "info", cache=cache)
    assert info.returncode == 0 and "entries:   0" in info.stdout.decode()


def test_cache_clear_of_a_file_says_so(tmp_path: Path) -> None:
    blocked = tmp_path / "cache"
    blocked.write_text("a file")
    for command in ("clear", "info"):
        result = run_cli("cache", command, cache=blocked)
        assert result.returncode == 1
        assert "is not a directory" in result.stderr.decode() and "Traceback" not in result.stderr.decode()
    assert blocked.read_text() == "a file"
    assert clear_cache(tmp_path / "missing").entries == 0


# ------------------------------------------------------------------------------------------------ names


NAMES = ["e", "power", "hypot", "abs", "log10", "array", "math", "np", "numpy", "state", "p", "t0", "y0", "result", "out"]


def _renamed(name: str, role: str) -> str | None:
    """The pendulum with its parameter g (role "parameter") or coordinate x (role "coordinate") called `name`."""
    old = "g" if role == "parameter" else "x"
    text = re.sub(rf"\b{old}\b", name, PENDULUM_TEXT.replace("name: bob", "name: renamed"))
    try:
        load_system_text(text, "renamed.yaml")
    except HoloconError:
        return None
    return text


def _numbers(text: str, **options: object) -> np.ndarray:
    solution = solve(load_system_text(text, "s.yaml"), t_end=1.0, samples=6, **options)
    return np.array([solution.samples[key] for key in solution.samples])


@pytest.mark.parametrize("role", ["parameter", "coordinate"])
@pytest.mark.parametrize("name", NAMES)
def test_any_name_check_accepts_solves_like_the_plain_system(name: str, role: str) -> None:
    text = _renamed(name, role)
    if text is None:
        pytest.skip(f"the loader refuses '{name}' as a {role}")
    plain = _numbers(PENDULUM_TEXT)
    assert np.array_equal(_numbers(text), plain)  # positional names: the very same generated code
    code = generate_code(load_system_text(text, "s.yaml"))
    assert all(re.search(rf"\b{re.escape(name)}\b", source) is None for source in code.sources.values())


def test_a_name_of_numpys_solves_through_the_cli_and_its_cache(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    text = re.sub(r"\bm\b", "power", re.sub(r"\bg\b", "e", PENDULUM_TEXT))  # parameters e and power
    (tmp_path / "named.yaml").write_text(text)
    (tmp_path / "plain.yaml").write_text(PENDULUM_TEXT)
    arguments = ("--t-end", "1", "--samples", "4", "--format", "json")
    runs = [run_cli("solve", str(tmp_path / "named.yaml"), *arguments, cache=cache) for _ in range(2)]  # derived, then cached
    assert all(run.returncode == 0 for run in runs), runs[0].stderr.decode()
    assert events(cache)[-2:] == ["hit", "hit"]
    plain = run_cli("solve", str(tmp_path / "plain.yaml"), *arguments, cache=cache)
    named_doc, plain_doc = json.loads(runs[1].stdout), json.loads(plain.stdout)
    assert named_doc["parameters"] == {"power": 1.0, "e": 9.81}
    assert named_doc["samples"] == plain_doc["samples"]
