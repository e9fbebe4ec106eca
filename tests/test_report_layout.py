"""The report fit for a paper: long formulas broken within the page (real pdflatex logs), prose typeset, plots from the
dense output, --set/--initial on report and derive, and plot files that never replace a user's file."""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest
import sympy
from helpers import SYSTEMS_DIR, invoke, run_holocon

from holocon.errors import EXIT_SYSTEM, EXIT_USAGE
from holocon.io.load import load_system
from holocon.render import latex, layout
from holocon.render.prose import typeset
from holocon.render.report import SOFTWARE, _png_software
from holocon.symbolic.derive import derive
from holocon.symbolic.substitute import with_parameters

OVERFULL = re.compile(r"Overfull \\hbox \((\d+(?:\.\d+)?)pt too wide\)")
MAX_OVERFULL_PT = 10.0

# A pendulum on a block sliding on a sprung rail, in Cartesian coordinates: long accelerations and multipliers.
BLOCK_PENDULUM = """\
name: block-pendulum
title: A pendulum hanging from a sprung block on a rail
coordinates: [s, x, y]
parameters:
  M: {value: 2.0, description: mass of the block (kg)}
  m: {value: 1.0, description: mass of the bob (kg)}
  k: {value: 5.0, description: stiffness of the spring (N/m)}
  l: {value: 1.0, description: length of the pendulum (m)}
  g: {value: 9.81, description: gravitational acceleration (m/s^2)}
mu: 0.1
kinetic: M*dot(s)**2/2 + m*(dot(x)**2 + dot(y)**2)/2
potential: k*s**2/2 + m*g*y + k*(x - s)**4/8
constraints:
  - (x - s)**2 + y**2 = l**2
initial:
  s: 0.1
  x: 0.6
  dot(s): 0
  dot(x): 0
  dot(y): 0
"""


def _overfull(log: str) -> list[float]:
    return [float(points) for points in OVERFULL.findall(log)]


def _pdflatex(tex: Path) -> str:
    subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", tex.name], cwd=tex.parent,
                   capture_output=True, timeout=300, check=True)
    return tex.with_suffix(".log").read_text(encoding="latin-1")


@pytest.mark.slow
@pytest.mark.parametrize("system", ["double-pendulum", "shaken-pendulum", "own"])
def test_report_of_long_accelerations_has_no_overfull_box(system: str, tmp_path: Path) -> None:
    """The report's .tex, compiled by real pdflatex, sets no line more than 10 pt past the margin."""
    source = str(SYSTEMS_DIR / f"{system}.yaml")
    if system == "own":
        (tmp_path / "block.yaml").write_text(BLOCK_PENDULUM, encoding="utf-8")
        source = "block.yaml"
    result = run_holocon("report", source, "-o", "r.tex", "--t-end", "2", cwd=tmp_path, text=True)
    assert result.returncode == 0, result.stderr
    tex = (tmp_path / "r.tex").read_text(encoding="utf-8")
    assert "&\\quad {}+" in tex or "&\\quad {}-" in tex  # something long was broken
    log = _pdflatex(tmp_path / "r.tex")
    assert [points for points in _overfull(log) if points > MAX_OVERFULL_PT] == []


@pytest.mark.slow
def test_standalone_derivation_has_no_overfull_box(tmp_path: Path) -> None:
    """derive -f latex --standalone breaks the same way: no overfull box over 10 pt."""
    (tmp_path / "block.yaml").write_text(BLOCK_PENDULUM, encoding="utf-8")
    result = run_holocon("derive", "block.yaml", "-f", "latex", "--standalone", "-o", "d.tex", cwd=tmp_path, text=True)
    assert result.returncode == 0, result.stderr
    log = _pdflatex(tmp_path / "d.tex")
    assert [points for points in _overfull(log) if points > MAX_OVERFULL_PT] == []


def test_broken_lines_fit_their_budget_and_keep_every_bracket_paired() -> None:
    """The layout of the double pendulum's acceleration: several lines, each within its budget, \\Bigl/\\Bigr paired."""
    derivation = derive(load_system(str(SYSTEMS_DIR / "double-pendulum.yaml")))
    expr = derivation.accelerations[0]
    lines = layout.lines(expr, latex.math, 30.0)
    assert len(lines) > 3
    assert max(layout.width(line) for line in lines) <= 30.0 + 1e-9
    joined = " ".join(lines)
    assert joined.count(r"\Bigl") == joined.count(r"\Bigr")
    assert joined.count(r"\left") == joined.count(r"\right")
    # every symbol of the expression is still printed
    for symbol in expr.free_symbols:
        assert latex.math(symbol) in joined


def test_width_of_a_fraction_is_its_wider_part() -> None:
    assert layout.width(r"\frac{a + b + c + d}{x}") == pytest.approx(layout.width("a + b + c + d") + 0.2)
    assert layout.width(r"\theta_{1}") < layout.width(r"\theta 1")


def test_printed_tex_is_broken_before_top_level_signs() -> None:
    tex = " + ".join(rf"\sin{{\left(x_{{{k}}} - y \right)}}" for k in range(20))
    lines = layout.tex_lines(tex, 20.0)
    assert len(lines) > 1 and all(line.count(r"\left") == line.count(r"\right") for line in lines)
    assert lines[1].startswith("{}+ ")


def test_prose_typesets_units_dots_and_greek_and_escapes_the_rest() -> None:
    assert typeset("gravitational acceleration (m/s^2)") == r"gravitational acceleration ($\mathrm{m}/\mathrm{s}^{2}$)"
    assert typeset("moment of inertia (kg m^2)") == r"moment of inertia ($\mathrm{kg}\,\mathrm{m}^{2}$)"
    assert typeset("power dissipated through mu") == r"power dissipated through $\mu$"
    assert typeset("dot(theta) = 0 and lambda_k") == r"$\dot{\theta}$ = 0 and $\lambda_{k}$"
    assert typeset("a speed of 3 m/s, k in N/m") == r"a speed of 3 $\mathrm{m}/\mathrm{s}$, k in $\mathrm{N}/\mathrm{m}$"
    # words that only contain a unit or a Greek name stay text; specials stay escaped
    assert typeset("a mass m, amu, mus, 50% #1 {x}") == r"a mass m, amu, mus, 50\% \#1 \{x\}"
    assert typeset(r"\input{/etc/passwd} (m)") == r"\textbackslash{}input\{/etc/passwd\} ($\mathrm{m}$)"


def test_set_substitutes_the_numbers_into_the_derivation() -> None:
    """Deriving with g = 10 substituted equals substituting g = 10 into the symbolic derivation."""
    system = load_system(str(SYSTEMS_DIR / "atwood.yaml"))
    g = next(parameter.symbol for parameter in system.parameters if parameter.name == "g")
    symbolic = derive(system)
    numeric = derive(with_parameters(system, {"g": 10.0}))
    for exact, substituted in zip(symbolic.accelerations, numeric.accelerations):
        assert sympy.simplify(exact.subs(g, 10) - substituted) == 0
        assert g not in substituted.free_symbols
    assert with_parameters(system, {"g": 10.0}).text != system.text  # caches keyed on the text tell them apart


def test_derive_set_and_initial_on_the_command_line() -> None:
    result = invoke("derive", str(SYSTEMS_DIR / "atwood.yaml"), "--set", "g=10", "-s", "accelerations")
    assert result.exit_code == 0, result.output
    assert "10*m1*r" in result.output and "g*" not in result.output
    refused = invoke("derive", str(SYSTEMS_DIR / "atwood.yaml"), "--initial", "phi=1")
    assert refused.exit_code == EXIT_USAGE
    assert "--initial: derive's results hold for every state" in refused.output
    assert "holocon solve FILE --initial NAME=VALUE" in refused.output
    unknown = invoke("derive", str(SYSTEMS_DIR / "atwood.yaml"), "--set", "q=1")
    assert unknown.exit_code == EXIT_USAGE
    assert "--set q: 'atwood-machine' has no parameter 'q'" in unknown.output
    assert "its parameters: m1, m2, I, r, ell, g" in unknown.output


@pytest.mark.slow
def test_report_set_and_initial_reach_the_derivation_and_the_motion(tmp_path: Path) -> None:
    result = run_holocon("report", "atwood", "-o", "a.tex", "--set", "g=10", "--initial", "dot(phi)=0.5", "--t-end", "1",
                         cwd=tmp_path, text=True)
    assert result.returncode == 0, result.stderr
    tex = (tmp_path / "a.tex").read_text(encoding="utf-8")
    accelerations = tex[tex.index(r"\section*{Accelerations}"):tex.index(r"\section*{Multipliers")]
    assert "10 m_{1}" in accelerations and " g " not in accelerations
    motion = tex[tex.index(r"\section*{Motion"):]
    assert r"$g = 10\,\mathrm{m}/\mathrm{s}^{2}$" in motion and r"$\dot{\phi} = 0.5\,\mathrm{rad}/\mathrm{s}$" in motion
    assert tex.startswith("% holocon report")


@pytest.mark.slow
def test_report_plot_is_drawn_from_the_dense_output() -> None:
    from holocon.defaults import PLOT_POINTS
    from holocon.render.report import solutions_for

    [solution] = solutions_for(load_system(str(SYSTEMS_DIR / "pendulum.yaml")), (), t_end=2.0, samples=11, use_cache=False)
    assert len(solution.times) == 11
    assert solution.dense and len(solution.dense["t"]) == PLOT_POINTS


@pytest.mark.slow
def test_report_never_replaces_a_plot_it_did_not_write(tmp_path: Path) -> None:
    """A user's cart-solve.png is refused (exit 2, untouched); the report's own plot is replaced on the next run."""
    user = tmp_path / "cart-solve.png"
    user.write_bytes(b"the user's picture")
    refused = run_holocon("report", "disk", "-o", "cart.tex", cwd=tmp_path, text=True)
    assert refused.returncode == EXIT_USAGE
    assert "cart-solve.png exists and was not written by holocon report" in refused.stderr
    assert "move or rename that file, or give -o another name" in refused.stderr
    assert user.read_bytes() == b"the user's picture" and not (tmp_path / "cart.tex").exists()
    user.unlink()
    for _ in range(2):  # the second run replaces the plot the first one wrote
        written = run_holocon("report", "disk", "-o", "cart.tex", "--t-end", "1", cwd=tmp_path, text=True)
        assert written.returncode == 0, written.stderr
        assert _png_software(user) == SOFTWARE
        assert "cart-solve.png" in (tmp_path / "cart.tex").read_text(encoding="utf-8")


@pytest.mark.slow
def test_pdf_fallback_does_not_replace_a_users_tex(tmp_path: Path) -> None:
    """Without pdflatex the .tex beside the .pdf is not written over a user's file of that name; the error says so."""
    (tmp_path / "disk.tex").write_text("my notes\n", encoding="utf-8")
    env = {"PATH": os.path.dirname(os.sys.executable)}
    result = run_holocon("report", "disk", "-o", "disk.pdf", "--t-end", "1", cwd=tmp_path, env=env, text=True)
    assert result.returncode == EXIT_SYSTEM
    assert "pdflatex not found on PATH; the LaTeX source was not written: " in result.stderr
    assert "disk.tex exists and was not written by holocon report" in result.stderr
    assert (tmp_path / "disk.tex").read_text(encoding="utf-8") == "my notes\n"
    assert not (tmp_path / "disk-solve.png").exists() and not (tmp_path / "disk.pdf").exists()
