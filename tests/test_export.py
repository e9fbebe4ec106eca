"""holocon.render.export: the exported C (compiled with the system's C compiler, loaded with ctypes), Fortran (gfortran,
a driver reading states from stdin) and Python (imported) against holocon's numeric model at random states;
Julia and Octave against golden files, and run where the program exists.

Regenerate the golden files after an intended change with `python tests/test_export.py --update`;
`python tests/test_export.py --agreement 50` prints the deviations measured on 50 states per case.
"""

from __future__ import annotations

import ctypes
import functools
import importlib.util
import itertools
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import REPO, run_holocon, working_directory

from holocon.errors import EXIT_USAGE
from holocon.io.cache import cached_derive
from holocon.io.load import load_system, load_system_text
from holocon.numeric.integrate import consistent_initial_state, initial_values, parameter_values, project
from holocon.numeric.model import build_numeric_model
from holocon.render.export import COMMENTS, SUFFIXES, export_code, plan
from holocon.render.export.c import c_header, c_source

sys.path.insert(0, str(REPO / "benchmarks"))
from chain import chain_yaml

GOLDEN = REPO / "tests" / "golden" / "export"
TOLERANCE = 1e-12  # relative, norm-wise over each output vector
STATES = 6

# (system, explicit): explicit derivations, the mass-matrix form, time-dependent constraints, forces, no constraints
CASES = [
    ("disk", None),  # linear constraint, explicit
    ("pendulum", None),  # polynomial constraint, results reduced modulo x^2 + y^2 = l^2
    ("varying-length", None),  # r = l0 (1 + epsilon sin(nu t))
    ("shaken-pendulum", False),  # a time-dependent constraint, mass-matrix form
    ("drag-pendulum", None),  # forces
    ("drag-pendulum", False),  # forces, mass-matrix form
    ("caldirola-kanai", None),  # no constraints
    ("double-pendulum", False),  # mass-matrix form, two constraints
    ("chain-3", False),  # 9 x 9 linear system
    ("function-zoo", False),  # every function of the expression language, pi and E, a moving constraint
]
# Systems written here rather than shipped: the benchmark's 3-link chain and a printer test.
ZOO = """\
name: function-zoo
title: Bead on a moving catenary, with every function of the expression language (a printer test)
coordinates: [x, y]
parameters:
  m: 1.0
  g: 9.81
  a: 0.1
  k: 0.5
  c: 0.3
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: >-
  m*g*y + k*E*x**2/10 + k*sqrt(1 + x**2) + log(2 + sin(x)) + Abs(x)**3/100 + c*sec(x/3) + c*csc(x/5 + 1)
  + cot(x/4 + 1)/9 + atan(x)/7 + atan2(1, 2 + x**2) + asin(x/9) + acos(x/11) + sinh(x/5) + tanh(x)/3
  + tan(x/6) + cos(x)*exp(-x**2)
constraints:
  - y = cosh(x) - 1 + a*sin(pi*t)
forces:
  x: -c*tanh(dot(x)) - c*sign(dot(x))/10
initial:
  x: 0.3
"""
TEXTS = {"chain-3": chain_yaml(3), "function-zoo": ZOO}
GOLDEN_CASES = [("disk", None), ("drag-pendulum", False), ("function-zoo", False)]


def _case_id(case: tuple[str, bool | None]) -> str:
    return f"{case[0]}-{'mass-matrix' if case[1] is False else 'auto'}"


@functools.cache
def _derivation(name: str, explicit: bool | None):
    system = load_system_text(TEXTS[name], f"{name}.yaml") if name in TEXTS else load_system(name)
    return cached_derive(system, explicit=explicit)


@functools.cache
def _reference(name: str, explicit: bool | None):
    """Random states on the constraint manifold and holocon's numeric model's qdd, lambda and residuals there."""
    derivation = _derivation(name, explicit)
    system = derivation.system
    model = build_numeric_model(system)
    values = parameter_values(system, None)
    p = np.array([values[par.name] for par in system.parameters], dtype=float)
    base = consistent_initial_state(model, p, initial_values(system, values, None), [])
    # the parameters perturbed (and the states projected onto their manifold), so that no formula is right
    # only at the file's numbers
    rng = np.random.default_rng(15)
    p = p * rng.uniform(0.8, 1.25, len(p))
    rows = []
    for _ in range(STATES):
        t = float(rng.uniform(0.0, 3.0))
        mu = float(rng.uniform(-0.5, 0.5))
        q = base.q + rng.normal(0.0, 0.2, model.n)
        qd = rng.normal(0.0, 1.0, model.n)
        q, qd = project(model, t, q, qd, p)
        qdd, scaled = model.accelerations(t, q, qd, mu, p)
        f, g = model.residuals(t, q, qd, p)
        rows.append((t, mu, np.concatenate([q, qd]), qdd, scaled * math.exp(mu * t), f, g))
    return derivation, p, rows


def _close(actual: np.ndarray, expected: np.ndarray, floor: float = 1e-300) -> float:
    """max |actual - expected| / max |expected| (the residuals, near 0 on the manifold, against a floor of 1)."""
    actual, expected = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape
    if not expected.size:
        return 0.0
    return float(np.abs(actual - expected).max() / max(float(np.abs(expected).max()), floor))


def _check(row, dstate, lam, f, g) -> None:
    _, _, state, qdd, lam_expected, f_expected, g_expected = row
    n = len(qdd)
    assert np.array_equal(dstate[:n], state[n:])
    assert _close(dstate[n:], qdd) < TOLERANCE
    assert _close(lam, lam_expected) < TOLERANCE
    assert _close(f, f_expected, 1.0) < TOLERANCE
    assert _close(g, g_expected, 1.0) < TOLERANCE


Outputs = list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]  # (dstate, lambda, f, J qd + df/dt) per state


def _run_python(derivation, p: np.ndarray, rows: list, directory: Path) -> Outputs:
    """Import the Python export and evaluate it at every state."""
    path = directory / "exported.py"
    path.write_text(export_code(derivation, "python"))
    spec = importlib.util.spec_from_file_location("exported", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    system = derivation.system
    assert module.PARAMETERS == tuple(par.name for par in system.parameters)
    assert module.STATE[: len(system.coordinates)] == system.coordinate_names
    return [
        (module.rhs(t, state, mu, p), module.multipliers(t, state, mu, p), *module.residuals(t, state, p))
        for t, mu, state, *_ in rows
    ]


def _compile_c(source: str, directory: Path) -> ctypes.CDLL:
    (directory / "exported.c").write_text(source)
    compiler = shutil.which("cc") or shutil.which("gcc")
    assert compiler, "a C compiler is needed (cc or gcc)"
    subprocess.run(
        [compiler, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2", "-fPIC", "-shared",
         str(directory / "exported.c"), "-o", str(directory / "exported.so"), "-lm"],
        check=True, capture_output=True, text=True,
    )
    return ctypes.CDLL(str(directory / "exported.so"))


def _run_c(derivation, p: np.ndarray, rows: list, directory: Path) -> Outputs:
    """Compile the C export warning-free as C99 into a shared library and call it through ctypes at every state."""
    exported = plan(derivation)
    library = _compile_c(export_code(derivation, "c"), directory)
    n, m = exported.n, exported.m
    vector = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
    rhs, multipliers, residuals = (getattr(library, f"{exported.prefix}_{name}") for name in ("rhs", "multipliers", "residuals"))
    for function in (rhs, multipliers):
        function.argtypes = [ctypes.c_double, vector, ctypes.c_double, vector, vector]
        function.restype = ctypes.c_int
    residuals.argtypes = [ctypes.c_double, vector, vector, vector, vector]
    residuals.restype = None
    parameters = np.ascontiguousarray(p, dtype=float) if len(p) else np.zeros(1)
    outputs = []
    for t, mu, state, *_ in rows:
        dstate, lam, f, g = np.zeros(2 * n), np.zeros(max(m, 1)), np.zeros(max(m, 1)), np.zeros(max(m, 1))
        assert rhs(t, state, mu, parameters, dstate) == 0
        assert multipliers(t, state, mu, parameters, lam) == 0
        residuals(t, state, parameters, f, g)
        outputs.append((dstate, lam[:m], f[:m], g[:m]))
    return outputs


def _fortran_driver(module: str, n: int, m: int, count: int) -> str:
    """A program reading `t mu state p` lines from stdin and printing rhs, multipliers and residuals per line."""
    return f"""program driver
  use {module}
  implicit none
  integer, parameter :: dp = kind(1.0d0)
  real(dp) :: t, mu, state({2 * n}), p({count}), dstate({2 * n}), lam({m}), f({m}), g({m})
  integer :: info, info2, samples, s
  read (*, *) samples
  do s = 1, samples
    read (*, *) t, mu, state, p
    call rhs(t, state, mu, p, dstate, info)
    call multipliers(t, state, mu, p, lam, info2)
    call residuals(t, state, p, f, g)
    write (*, '(i2, 1x, i2, *(1x, es25.17e3))') info, info2, dstate, lam, f, g
  end do
end program driver
"""


def _run_fortran(derivation, p: np.ndarray, rows: list, directory: Path) -> Outputs:
    """Compile the Fortran module with gfortran -std=f2008 and a driver, and feed it every state on stdin."""
    compiler = shutil.which("gfortran")
    assert compiler, "gfortran is needed (.ci/run installs it)"
    exported = plan(derivation)
    n, m = exported.n, exported.m
    (directory / "exported.f90").write_text(export_code(derivation, "fortran"))
    (directory / "driver.f90").write_text(_fortran_driver(exported.prefix, n, m, len(p)))
    subprocess.run(
        [compiler, "-std=f2008", "-O2", "exported.f90", "driver.f90", "-o", "driver"],
        check=True, capture_output=True, text=True, cwd=directory,
    )
    lines = [str(len(rows))] + [" ".join(repr(float(v)) for v in [t, mu, *state, *p]) for t, mu, state, *_ in rows]
    result = subprocess.run([str(directory / "driver")], input="\n".join(lines) + "\n", check=True, capture_output=True, text=True)
    outputs = []
    for line in result.stdout.split("\n")[: len(rows)]:
        numbers = line.split()
        assert numbers[:2] == ["0", "0"]  # info of rhs and multipliers: no singular matrix
        values = np.array([float(v) for v in numbers[2:]])
        assert len(values) == 2 * n + 3 * m
        outputs.append((values[: 2 * n], values[2 * n: 2 * n + m], values[2 * n + m: 2 * n + 2 * m], values[2 * n + 2 * m:]))
    return outputs


RUNNERS = {"python": _run_python, "c": _run_c, "fortran": _run_fortran}


@pytest.mark.slow
@pytest.mark.parametrize("language", list(RUNNERS))
@pytest.mark.parametrize("case", CASES, ids=_case_id)
def test_export_agrees_with_the_numeric_model(case, language: str, tmp_path: Path) -> None:
    """Python imported, C compiled with the system's compiler, Fortran with gfortran: holocon's qdd, lambda, residuals."""
    derivation, p, rows = _reference(*case)
    assert derivation.form == ("mass_matrix" if case[1] is False else "explicit")
    outputs = RUNNERS[language](derivation, p, rows, tmp_path)
    assert len(outputs) == len(rows)
    for row, (dstate, lam, f, g) in zip(rows, outputs):
        _check(row, dstate, lam, f, g)


def _golden_path(case: tuple[str, bool | None], language: str) -> Path:
    return GOLDEN / f"{_case_id(case)}{SUFFIXES[language]}"


@pytest.mark.parametrize("language", ["julia", "octave"])
@pytest.mark.parametrize("case", GOLDEN_CASES, ids=_case_id)
def test_julia_and_octave_exports_match_the_golden_files(case, language: str) -> None:
    """Julia and Octave are not installed here: their output is pinned by golden files (reviewed by hand)."""
    derivation = _derivation(*case)
    assert export_code(derivation, language) == _golden_path(case, language).read_text()


_PROGRAMS = {"julia": ["julia", "--startup-file=no"], "octave": ["octave-cli", "--no-gui", "--quiet"]}


def _run_script(derivation, p: np.ndarray, rows: list, directory: Path, language: str) -> Outputs:
    """Run the Julia or Octave export at every state with the installed program."""
    source = directory / f"exported{SUFFIXES[language]}"
    source.write_text(export_code(derivation, language))
    vector = lambda values: "[" + "; ".join(repr(float(v)) for v in values) + "]"
    calls = []
    for t, mu, state, *_ in rows:
        arguments = f"{t!r}, {vector(state)}, {mu!r}, {vector(p)}"
        if language == "julia":
            calls.append(f"f, g = residuals({t!r}, {vector(state)}, {vector(p)}); "
                         f"println(join(map(repr, vcat(rhs({arguments}), multipliers({arguments}), f, g)), \" \"))")
        else:
            calls.append(f"[f, g] = residuals({t!r}, {vector(state)}, {vector(p)}); "
                         f"printf('%.17g ', [rhs({arguments}); multipliers({arguments}); f; g]); printf('\\n');")
    prelude = f'include("{source}")' if language == "julia" else f"source('{source}');"
    script = directory / ("run.jl" if language == "julia" else "run.m")
    script.write_text("\n".join([prelude, *calls]) + "\n")
    result = subprocess.run([*_PROGRAMS[language], str(script)], check=True, capture_output=True, text=True, timeout=300)
    n, m = len(derivation.system.coordinates), len(derivation.system.constraints)
    outputs = []
    for line in result.stdout.strip().split("\n"):
        values = np.array([float(v) for v in line.split()])
        outputs.append((values[: 2 * n], values[2 * n: 2 * n + m], values[2 * n + m: 2 * n + 2 * m], values[2 * n + 2 * m:]))
    return outputs


@pytest.mark.parametrize("language", ["julia", "octave"])
def test_julia_and_octave_exports_run_where_installed(language: str, tmp_path: Path) -> None:
    """Where julia or octave is on PATH, the golden cases' exports run and agree with the numeric model to 1e-12."""
    if shutil.which(_PROGRAMS[language][0]) is None:
        pytest.skip(f"{_PROGRAMS[language][0]} is not installed (the golden-file test pins the text)")
    for case in GOLDEN_CASES:
        derivation, p, rows = _reference(*case)
        outputs = _run_script(derivation, p, rows, tmp_path, language)
        assert len(outputs) == len(rows)
        for row, (dstate, lam, f, g) in zip(rows, outputs):
            _check(row, dstate, lam, f, g)


def test_header_names_the_system_state_order_and_parameter_order() -> None:
    """Every language's header comment gives the system name, the state ordering, the parameter order and descriptions."""
    derivation = _derivation("disk", None)
    for language in SUFFIXES:
        code = export_code(derivation, language)
        marker = COMMENTS[language]
        head = "\n".join(itertools.takewhile(lambda line, marker=marker: line.startswith(marker), code.splitlines()))
        assert "m: mass of the disk [kg]" in head and "g: gravitational acceleration [m/s^2]" in head
        assert "disk-on-incline" in head
        assert "state (length 4): y, theta, dot(y), dot(theta)" in head
        assert "parameters p (length 4): m = 1.0, R = 0.5, g = 9.81, alpha = 0.5235987755982988" in head
        assert "mu: an argument" in head


def test_names_that_clash_with_keywords_are_renamed(tmp_path: Path) -> None:
    """Coordinates and parameters named like C/Python/Fortran keywords or like the code's own names still compile."""
    long = "q" * 64  # a valid holocon name (64 characters), too long for Fortran (63)
    text = f"""\
name: clash
coordinates: [double, lam, {long}]
parameters:
  int: 2.0
  state: 0.5
  M: 1.0
  m: 3.0
kinetic: M*dot(double)**2/2 + m*dot(lam)**2/2 + dot({long})**2/2
potential: int*double**2/2 + state*lam**2 + {long}**2
constraints:
  - double = lam + sin(t)
"""
    system = load_system_text(text, "clash.yaml")
    derivation = cached_derive(system)
    exported = plan(derivation)
    assert exported.state_names == ("double_", "lam_", long[:55] + "_2", "double_dot", "lam_dot", long[:55] + "_5")
    assert exported.parameter_names == ("int_", "state_", "M", "m_")
    library = _compile_c(export_code(derivation, "c"), tmp_path)
    assert hasattr(library, "clash_rhs")
    (tmp_path / "clash.f90").write_text(export_code(derivation, "fortran"))
    subprocess.run(["gfortran", "-std=f2008", "-c", "clash.f90"], check=True, capture_output=True, cwd=tmp_path)
    namespace: dict = {}
    exec(compile(export_code(derivation, "python"), "clash.py", "exec"), namespace)  # noqa: S102  (holocon's generated code)
    state = np.array([math.sin(0.3) + 0.1, 0.1, 0.4, math.cos(0.3) + 0.2, 0.2, 0.5])
    assert np.isfinite(namespace["rhs"](0.3, state, 0.1, np.array([2.0, 0.5, 1.0, 3.0]))).all()


def _holocon(*arguments: str, cwd: Path) -> subprocess.CompletedProcess:
    return run_holocon(*arguments, cwd=cwd, text=True)


@pytest.mark.slow
def test_cli_writes_the_file_and_refuses_a_bad_language(tmp_path: Path) -> None:
    """`holocon export disk --lang c -o disk.c` writes the C; an unknown --lang is a usage error (exit 2)."""
    written = _holocon("export", "disk", "--lang", "c", "-o", "disk.c", cwd=tmp_path)
    assert written.returncode == 0, written.stderr
    assert written.stdout == ""
    exported = plan(_derivation("disk", None))
    assert (tmp_path / "disk.c").read_text() == c_source(exported, "disk.h")
    assert (tmp_path / "disk.h").read_text() == c_header(exported, "disk.h")
    printed = _holocon("export", "pendulum", "--lang", "python", "--form", "mass-matrix", cwd=tmp_path)
    assert printed.returncode == 0 and "np.linalg.solve(aug_matrix, aug_rhs)" in printed.stdout
    wrong = _holocon("export", "disk", "--lang", "rust", cwd=tmp_path)
    assert wrong.returncode == EXIT_USAGE and "rust" in wrong.stderr and "Traceback" not in wrong.stderr
    missing = _holocon("export", "no-such-system", "--lang", "c", "-o", "x.c", cwd=tmp_path)
    assert missing.returncode == EXIT_USAGE and "no-such-system" in missing.stderr and not (tmp_path / "x.c").exists()


def _cpp_driver(prefix: str, header: str) -> str:
    """A C++ program (C where no C++ compiler is installed) that includes the header twice and evaluates stdin's states."""
    upper = prefix.upper()
    return f"""#include <stdio.h>
#include "{header}"
#include "{header}"

int main(void)
{{
    enum {{ N = {upper}_COORDINATES, M = {upper}_CONSTRAINTS, P = {upper}_PARAMETERS }};
    double t, mu, state[2 * N], p[P > 0 ? P : 1], dstate[2 * N], lam[M > 0 ? M : 1], f[M > 0 ? M : 1], g[M > 0 ? M : 1];
    int samples;
    if (scanf("%d", &samples) != 1) return 2;
    for (int s = 0; s < samples; ++s) {{
        if (scanf("%lf %lf", &t, &mu) != 2) return 2;
        for (int i = 0; i < 2 * N; ++i) if (scanf("%lf", &state[i]) != 1) return 2;
        for (int i = 0; i < P; ++i) if (scanf("%lf", &p[i]) != 1) return 2;
        if ({prefix}_rhs(t, state, mu, p, dstate) || {prefix}_multipliers(t, state, mu, p, lam)) return 3;
        {prefix}_residuals(t, state, p, f, g);
        for (int i = 0; i < 2 * N; ++i) printf("%.17g ", dstate[i]);
        for (int k = 0; k < M; ++k) printf("%.17g %.17g %.17g ", lam[k], f[k], g[k]);
        printf("\\n");
    }}
    return 0;
}}
"""


@pytest.mark.slow
@pytest.mark.parametrize("case", [("pendulum", None), ("double-pendulum", False)], ids=_case_id)
def test_c_export_with_its_header_compiles_warning_free_as_c_and_cpp_and_agrees(case, tmp_path: Path) -> None:
    """-o model.c writes model.h too: gcc -Werror on the .c, a C++ driver through the header (twice), the numbers right."""
    name, explicit = case
    form = ["--form", "mass-matrix"] if explicit is False else []
    written = _holocon("export", name, "--lang", "c", *form, "-o", "model.c", cwd=tmp_path)
    assert written.returncode == 0, written.stderr
    header = (tmp_path / "model.h").read_text()
    assert '#include "model.h"' in (tmp_path / "model.c").read_text()
    assert header.splitlines()[1].startswith("// Exported by holocon")
    assert '#ifdef __cplusplus\nextern "C" {\n#endif' in header and "#ifndef HOLOCON_" in header
    gcc = shutil.which("gcc") or shutil.which("cc")
    assert gcc, "a C compiler is needed (gcc or cc)"
    strict = ["-Wall", "-Wextra", "-Werror", "-pedantic"]
    subprocess.run([gcc, "-std=c99", *strict, "-Wmissing-prototypes", "-O2", "-c", "model.c", "-o", "model.o"],
                   cwd=tmp_path, check=True, capture_output=True, text=True)
    cpp = shutil.which("g++")
    driver = tmp_path / ("driver.cpp" if cpp else "driver.c")
    exported = plan(_derivation(name, explicit))
    driver.write_text(_cpp_driver(exported.prefix, "model.h"))
    compiler = [cpp, "-std=c++11"] if cpp else [gcc, "-std=c99"]
    built = subprocess.run([*compiler, *strict, driver.name, "model.o", "-o", "driver", "-lm"],
                           cwd=tmp_path, capture_output=True, text=True, check=False)
    assert built.returncode == 0, built.stderr
    _, p, rows = _reference(name, explicit)
    lines = [str(len(rows))] + [" ".join(repr(float(v)) for v in (t, mu, *state, *p)) for t, mu, state, *_ in rows]
    run = subprocess.run([str(tmp_path / "driver")], input="\n".join(lines) + "\n", capture_output=True, text=True, check=True)
    n, m = exported.n, exported.m
    for row, line in zip(rows, run.stdout.splitlines(), strict=True):
        values = np.array(line.split(), dtype=float)
        extra = values[2 * n :].reshape(m, 3) if m else np.zeros((0, 3))
        _check(row, values[: 2 * n], extra[:, 0], extra[:, 1], extra[:, 2])


def test_the_c_header_never_overwrites_a_file_holocon_did_not_write(tmp_path: Path) -> None:
    """An existing model.h of the user's: exit 2 before any work, both files untouched; holocon's own header is replaced."""
    from click.testing import CliRunner
    from holocon.cli import main

    runner = CliRunner()
    with working_directory(tmp_path) as folder:
        Path("model.h").write_text("/* my own header */\n")
        refused = runner.invoke(main, ["export", "caldirola-kanai", "--lang", "c", "-o", "model.c"])
        assert refused.exit_code == EXIT_USAGE, refused.output
        assert refused.stderr == (
            "error: --output model.c: model.h exists and holocon did not write it\n"
            "  hint: the C export writes its header there: move model.h away, or give -o another name\n"
        )
        assert sorted(path.name for path in Path(folder).iterdir()) == ["model.h"]
        assert Path("model.h").read_text() == "/* my own header */\n"
        Path("model.h").unlink()
        for _ in range(2):  # the second run replaces the header the first one wrote
            again = runner.invoke(main, ["export", "caldirola-kanai", "--lang", "c", "-o", "model.c"])
            assert again.exit_code == 0, again.output
        assert sorted(path.name for path in Path(folder).iterdir()) == ["model.c", "model.h"]
        quoted = runner.invoke(main, ["export", "caldirola-kanai", "--lang", "c", "-o", 'a"b.c'])
        assert quoted.exit_code == EXIT_USAGE
        assert "error: --output a\"b.c: the header a\"b.h: its name has '\"', which an #include cannot hold" in quoted.stderr
        printed = runner.invoke(main, ["export", "caldirola-kanai", "--lang", "c"])  # standard output: one self-contained file
        assert printed.exit_code == 0 and "#include \"" not in printed.stdout and "_COORDINATES = 1" in printed.stdout
        other = runner.invoke(main, ["export", "caldirola-kanai", "--lang", "c", "-o", "other.txt"])  # not a .c: no header
        assert other.exit_code == 0 and not Path("other.h").exists()
        assert "#include \"" not in Path("other.txt").read_text()


def update_golden() -> None:
    """Rewrite tests/golden/export/* from the current code."""
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for case in GOLDEN_CASES:
        for language in ("julia", "octave"):
            _golden_path(case, language).write_text(export_code(_derivation(*case), language))
            print("wrote", _golden_path(case, language).relative_to(REPO))


def agreement_table(states: int) -> None:
    """Print the largest relative deviation of each language's qdd, lambda and residuals from the numeric model."""
    import tempfile

    global STATES
    STATES = states
    _reference.cache_clear()
    print(f"largest relative deviation over {states} random states: qdd, lambda, residuals")
    for case in CASES:
        derivation, p, rows = _reference(*case)
        line = f"{_case_id(case):28s} {derivation.form:12s}"
        for language, runner in RUNNERS.items():
            with tempfile.TemporaryDirectory() as directory:
                outputs = runner(derivation, p, rows, Path(directory))
            worst = [0.0, 0.0, 0.0]
            for row, (dstate, lam, f, g) in zip(rows, outputs):
                n = len(row[3])
                deviations = (_close(dstate[n:], row[3]), _close(lam, row[4]), _close(np.concatenate([f, g]), np.concatenate(row[5:]), 1.0))
                worst = [max(a, b) for a, b in zip(worst, deviations)]
            line += f" | {language} " + " ".join(f"{value:.1e}" for value in worst)
        print(line)


if __name__ == "__main__":
    if sys.argv[1:] == ["--update"]:
        update_golden()
    elif sys.argv[1:2] == ["--agreement"]:
        agreement_table(int(sys.argv[2]) if len(sys.argv) > 2 else 50)
    else:
        sys.exit("usage: python tests/test_export.py --update | --agreement [STATES]")
