"""The import rules of docs/architecture.md, read from the source (AST) and checked in a real interpreter.

1. No module of holocon.numeric, nor the modules a cached `holocon solve` imports (cli, cli.app, cli.solve, io.cache),
   imports sympy when it is imported: not itself, not through the holocon modules it imports at module level (and
   the packages above them); `if TYPE_CHECKING:` blocks are exempt. A cached solve runs on numpy and the generated
   code alone; sympy is imported inside the functions that generate code.
2. `import holocon` imports neither sympy, numpy nor scipy (the public functions import their stage on first call).
3. The library never imports the command line: no module under src/holocon imports holocon.cli, anywhere.
4. The command line (cli/) uses the library through its public modules: no private module (holocon._api) and no
   private name (`_name`) of a library module; the public functions and the stage packages are its interface.
"""

from __future__ import annotations

import ast
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from helpers import REPO, run_python

SOURCE = REPO / "src" / "holocon"
CLI = REPO / "cli"
STAGES = ("io", "symbolic", "numeric", "analysis", "render")
NUMERIC = sorted(path.stem for path in (SOURCE / "numeric").glob("*.py") if path.stem != "__init__")
# Beyond numeric/: the modules every cached `holocon solve` imports (the command group, the solve command, the cache).
CACHED_SOLVE = ("holocon.cli", "holocon.cli.app", "holocon.cli.solve", "holocon.io.cache")


@dataclass(frozen=True)
class Import:
    """One import statement's target module, where it stands, and whether it runs when its module is imported."""

    module: str
    line: int
    at_import: bool  # at module level (or in a class body), outside `if TYPE_CHECKING:`


def module_path(name: str) -> Path | None:
    """The file of a holocon module (cli/ installs as holocon.cli), or None for any other module."""
    parts = name.split(".")
    if parts[0] != "holocon":
        return None
    base, rest = (CLI, parts[2:]) if parts[1:2] == ["cli"] else (SOURCE, parts[1:])
    folder = base.joinpath(*rest)
    for candidate in (folder / "__init__.py", folder.with_suffix(".py")):
        if candidate.is_file():
            return candidate
    return None


def module_name(path: Path) -> str:
    """The dotted name a file of src/holocon or cli/ is imported as."""
    base, prefix = (CLI, ["holocon", "cli"]) if path.is_relative_to(CLI) else (SOURCE, ["holocon"])
    parts = [*prefix, *path.relative_to(base).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _targets(node: ast.Import | ast.ImportFrom, package: str) -> list[str]:
    """The modules an import statement loads: `from a.b import c` loads a.b, and a.b.c where c is a submodule."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = node.module or ""
    if node.level:
        anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
        base = ".".join([*anchor, *([base] if base else [])])
    found = [base]
    for alias in node.names:
        if module_path(f"{base}.{alias.name}") is not None:
            found.append(f"{base}.{alias.name}")
    return found


def imports(path: Path) -> list[Import]:
    """Every import statement of a file of holocon, marked by whether it runs at import time."""
    name = module_name(path)
    return imports_of(path.read_text(encoding="utf-8"), name if path.name == "__init__.py" else name.rpartition(".")[0])


def imports_of(source: str, package: str) -> list[Import]:
    """Every import statement of a module's source (relative ones resolved in `package`), marked as `imports` says."""
    found: list[Import] = []

    def visit(nodes: list[ast.stmt], at_import: bool) -> None:
        for node in nodes:
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                found.extend(Import(target, node.lineno, at_import) for target in _targets(node, package))
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                visit(node.body, False)  # runs when called, not when imported
            elif isinstance(node, ast.If) and _is_type_checking(node.test):
                visit(node.body, False)
                visit(node.orelse, at_import)
            else:
                for field in ("body", "orelse", "finalbody", "handlers", "cases"):
                    for child in getattr(node, field, ()):
                        visit([child] if isinstance(child, ast.stmt) else child.body, at_import)

    visit(ast.parse(source).body, True)
    return found


def packages_above(name: str) -> Iterator[str]:
    """holocon.numeric.model -> holocon, holocon.numeric: importing a module first runs its packages' __init__."""
    parts = name.split(".")
    for end in range(1, len(parts)):
        yield ".".join(parts[:end])


def loaded_at_import(start: str) -> dict[str, list[str]]:
    """Every module that importing `start` loads by module-level imports, each with its chain of holocon modules."""
    chains: dict[str, list[str]] = {}
    pending = [(start, [start])]
    while pending:
        name, chain = pending.pop()
        for parent in packages_above(name):
            if parent not in chains:
                chains[parent] = [*chain, parent]
                pending.append((parent, [*chain, parent]))
        path = module_path(name)
        if path is None:
            continue
        for found in imports(path):
            if found.at_import and found.module not in chains:
                chains[found.module] = [*chain, f"{found.module} (line {found.line})"]
                if found.module.startswith("holocon"):
                    pending.append((found.module, chains[found.module]))
    return chains


def _third_party(chains: dict[str, list[str]], *roots: str) -> dict[str, list[str]]:
    return {name: chain for name, chain in chains.items() if name.split(".")[0] in roots}


# --- 1. numeric/ is free of sympy at import --------------------------------------------------------------------


SCANNED = """\
import json
from typing import TYPE_CHECKING
if TYPE_CHECKING:
    import sympy
else:
    import array
try:
    import yaml
except ImportError:
    import csv
class Table:
    import decimal
    def lookup(self):
        import pandas
def build():
    import scipy
from . import model
from .. import errors
from holocon.render import json as render_json
"""


def test_the_scan_reads_imports_as_python_runs_them() -> None:
    """Function bodies and TYPE_CHECKING blocks are exempt; class bodies, try/except, else branches are not."""
    found = {item.module: item.at_import for item in imports_of(SCANNED, "holocon.numeric")}
    assert found == {
        "json": True, "typing": True, "sympy": False, "array": True, "yaml": True, "csv": True, "decimal": True,
        "pandas": False, "scipy": False, "holocon.numeric": True, "holocon.numeric.model": True, "holocon": True,
        "holocon.errors": True, "holocon.render": True, "holocon.render.json": True,
    }
    # and transitively: holocon.io.load imports sympy at module level, so a module importing it would fail the rule
    assert "sympy" in loaded_at_import("holocon.io.load")


@pytest.mark.parametrize("name", [*(f"holocon.numeric.{name}" for name in NUMERIC), *CACHED_SOLVE])
def test_no_numeric_module_imports_sympy_at_module_level(name: str) -> None:
    """Each numeric module (and the cached solve's), what it imports at module level, their packages: no sympy."""
    chains = loaded_at_import(name)
    assert "holocon" in chains and name.rpartition(".")[0] in chains  # the packages above are scanned too
    sympy = _third_party(chains, "sympy")
    assert not sympy, "\n".join(" -> ".join(chain) for chain in sympy.values())


def test_importing_every_numeric_module_loads_no_sympy() -> None:
    """A fresh interpreter imports every module of holocon.numeric (and what they import): no sympy in sys.modules."""
    script = (
        "import importlib, json, sys\n"
        f"for name in {NUMERIC!r}:\n"
        "    importlib.import_module('holocon.numeric.' + name)\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    run = run_python(script, timeout=120)
    assert run.returncode == 0, run.stderr
    modules = json.loads(run.stdout)
    assert {f"holocon.numeric.{name}" for name in NUMERIC} <= set(modules) and "numpy" in modules
    assert [name for name in modules if name.split(".")[0] == "sympy"] == []


# --- 2. import holocon is light ---------------------------------------------------------------------------------


def test_import_holocon_scans_free_of_sympy_numpy_and_scipy() -> None:
    """The package, _api and the records it re-exports import no heavy library at module level."""
    heavy = _third_party(loaded_at_import("holocon"), "sympy", "numpy", "scipy")
    assert not heavy, "\n".join(" -> ".join(chain) for chain in heavy.values())


def test_import_holocon_loads_no_sympy_numpy_or_scipy() -> None:
    """In a fresh interpreter, `import holocon` and the public functions as attributes leave the heavy libraries out."""
    script = (
        "import json, sys, inspect\n"
        "import holocon\n"
        "assert all(inspect.isfunction(getattr(holocon, name)) for name in ('derive', 'solve', 'sweep', 'linearize'))\n"
        "print(json.dumps(sorted(sys.modules)))\n"
    )
    run = run_python(script, timeout=120)
    assert run.returncode == 0, run.stderr
    modules = json.loads(run.stdout)
    assert "holocon._api" in modules
    assert [name for name in modules if name.split(".")[0] in ("sympy", "numpy", "scipy")] == []


# --- 3. and 4. the command line sits on top ---------------------------------------------------------------------


def library_files() -> list[Path]:
    return sorted(SOURCE.rglob("*.py"))


def test_the_library_never_imports_the_command_line() -> None:
    """Only `python -m holocon` (__main__) reaches into holocon.cli; the stages and the API never do."""
    offenders = [
        f"{path.relative_to(REPO)}:{found.line}: {found.module}"
        for path in library_files() if path.name != "__main__.py"
        for found in imports(path) if found.module == "holocon.cli" or found.module.startswith("holocon.cli.")
    ]
    assert offenders == []


def test_the_command_line_uses_only_public_library_modules_and_names() -> None:
    """cli/ imports the records, the stage packages and holocon itself, never a private module or name of them."""
    offenders = []
    for path in sorted(CLI.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            modules = [alias.name for alias in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            for module in modules:
                if not module.startswith("holocon") or module.startswith("holocon.cli"):
                    continue
                names = [alias.name for alias in node.names] if isinstance(node, ast.ImportFrom) else []
                private = [part for part in module.split(".") if part.startswith("_")]
                private += [name for name in names if name.startswith("_") and not name.startswith("__")]
                first = module.split(".")[1] if "." in module else None
                if private or (first is not None and first not in _public_top_level()):
                    offenders.append(f"{path.relative_to(REPO)}:{node.lineno}: {module} {private}")
    assert offenders == []


def _public_top_level() -> list[str]:
    """The library's public first-level names: the stage packages and the top-level modules not named `_...`."""
    modules = [path.stem for path in SOURCE.glob("*.py") if not path.stem.startswith("_")]
    return [*STAGES, *modules]


def test_every_stage_module_is_scanned() -> None:
    """The scan sees every package the architecture names (so that a moved module cannot slip out of the rules)."""
    names = {module_name(path) for path in library_files()}
    assert {f"holocon.{stage}" for stage in STAGES} <= names
    assert {f"holocon.numeric.{name}" for name in NUMERIC} <= names and len(NUMERIC) >= 4
    assert all(module_path(name) is not None for name in names)


def test_every_package_folder_is_installed() -> None:
    """pyproject.toml lists packages one by one (cli/ and systems/ sit outside src/): a new folder must be added."""
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+

    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    folders = {
        ".".join(("holocon", *init.parent.relative_to(REPO / "src" / "holocon").parts))
        for init in (REPO / "src" / "holocon").rglob("__init__.py")
    }
    assert folders <= listed, sorted(folders - listed)
