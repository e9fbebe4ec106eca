"""What the tests share besides fixtures: the repository's paths and the two ways of running the command line."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from collections.abc import Callable, Collection, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner, Result

REPO = Path(__file__).resolve().parent.parent
SYSTEMS_DIR = REPO / "systems"


def run_holocon(
    *args: str,
    cwd: Path | str | None = REPO,
    env: Mapping[str, str] | None = None,
    cache: Path | None = None,
    stdin: bytes | str | None = None,
    text: bool = False,
    timeout: float = 300,
) -> subprocess.CompletedProcess:
    """`python -m holocon ARGS` as a real subprocess with pipes (`env` over os.environ; `cache`: HOLOCON_CACHE_DIR)."""
    environment = {**os.environ, **(env or {})}
    if cache is not None:
        environment["HOLOCON_CACHE_DIR"] = str(cache)
    return subprocess.run(
        [sys.executable, "-m", "holocon", *args], input=stdin, capture_output=True, text=text, cwd=cwd, env=environment,
        timeout=timeout, check=False,
    )


@contextlib.contextmanager
def working_directory(path: Path) -> Iterator[Path]:
    """Run the block in `path` (for CliRunner tests that write relative files; click 8.4 deprecates isolated_filesystem)."""
    before = Path.cwd()
    os.chdir(path)
    try:
        yield path
    finally:
        os.chdir(before)


def run_python(code: str, *, cwd: Path | str | None = REPO, env: Mapping[str, str] | None = None,
               timeout: float = 300) -> subprocess.CompletedProcess:
    """`python -c CODE` in a fresh interpreter (text output), for what must hold in a process of its own."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd,
                          env={**os.environ, **(env or {})}, timeout=timeout, check=False)


def solve_noting_sympy(cache: Path, *args: str) -> subprocess.CompletedProcess:
    """`holocon solve ARGS` in a fresh interpreter that writes 'SYMPY [...]' (the sympy modules loaded) at exit."""
    script = (
        "import sys, atexit\n"
        "atexit.register(lambda: sys.stderr.write('SYMPY ' + str(sorted(m for m in sys.modules if m == 'sympy' or m.startswith('sympy.'))[:3]) + '\\n'))\n"
        "from holocon.cli import main\n"
        f"sys.argv = ['holocon', 'solve', *{list(args)!r}]\n"
        "main()\n"
    )
    env = {**os.environ, "HOLOCON_CACHE_DIR": str(cache)}
    return subprocess.run([sys.executable, "-c", script], capture_output=True, cwd=REPO, env=env, timeout=300, check=False)


def invoke(*args: str, input: str | bytes | None = None, catch_exceptions: bool = True) -> Result:
    """`holocon ARGS` in this process through click's CliRunner (fast; no real terminal, pipes or signals)."""
    from holocon.cli import main  # on first use, so that importing this module loads no command

    return CliRunner().invoke(main, list(args), input=input, catch_exceptions=catch_exceptions)


def slow_cases(
    values: Iterable[Any], slow: Collection[object], key: Callable[[Any], object] = lambda value: value
) -> list[Any]:
    """Parameters for pytest.mark.parametrize: the cases whose key is in `slow` marked slow, the others left quick."""
    return [pytest.param(value, marks=pytest.mark.slow) if key(value) in slow else value for value in values]


def assert_evaluator_is_the_generated_code(system: Any, model: Any, p: Any, seed: int, points: int) -> None:
    """A model's single-state evaluator (and the one read back from its JSON) gives the full generated dynamics' numbers."""
    import numpy as np

    from holocon.numeric.model import NumericCode, model_from_code

    again = model_from_code(NumericCode.checked(model.code.to_json()), system)
    rng = np.random.default_rng(seed)
    parameters = (p * rng.uniform(0.5, 1.5, p.shape)).tolist()
    for mu in (0.0, 0.3):
        for candidate in (model, again):
            evaluate = candidate.evaluator(mu, parameters)
            for t, y in zip(rng.uniform(0, 5, points), rng.standard_normal((points, 2 * model.n))):
                expected = model.dynamics_values(float(t), y[: model.n].tolist(), y[model.n :].tolist(), mu, parameters)
                assert np.allclose(evaluate(float(t), y), expected, rtol=1e-14, atol=1e-14)
