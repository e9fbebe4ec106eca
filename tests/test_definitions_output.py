"""Results printed through the file's definitions in text, LaTeX and JSON; JSON keeps the expanded forms too."""

from __future__ import annotations

import json
import re
import subprocess

import pytest
from helpers import REPO, invoke, run_holocon

from holocon.io.cache import cached_derive
from holocon.io.load import load_system

ELLIPSE = str(REPO / "systems" / "rotating-ellipse.yaml")


def _section(text: str, title: str) -> str:
    """The lines of one section of `holocon derive` text output (up to the next blank line)."""
    lines = text.splitlines()
    start = lines.index(title)
    end = next((i for i in range(start + 2, len(lines)) if not lines[i].strip()), len(lines))
    return "\n".join(lines[start:end])


def test_text_prints_accelerations_and_multiplier_in_the_definitions():
    result = invoke("derive", ELLIPSE, "--no-cache")
    assert result.exit_code == 0, result.output
    accelerations = _section(result.output, "Accelerations")
    assert "written with the definitions u, v of the system section and their time derivatives" in accelerations
    assert "x*cos(t*w)" not in accelerations and "dot(u)" in accelerations
    assert len(accelerations) < 2500  # the expanded pair was over 10,000 characters
    assert "written with the definitions u, v" in _section(result.output, "Multipliers")
    # the definitions themselves are listed once, in the system section
    assert result.output.count("u [m] = x*cos(t*w) + y*sin(t*w)") == 1


def test_json_keeps_the_expanded_forms_and_adds_the_abbreviated_ones():
    result = invoke("derive", ELLIPSE, "-f", "json", "--no-cache")
    assert result.exit_code == 0, result.output
    document = json.loads(result.output)
    shorter = document["abbreviated"]
    assert shorter["definitions"] == {"u": "x*cos(t*w) + y*sin(t*w)", "v": "-x*sin(t*w) + y*cos(t*w)"}
    assert set(shorter["accelerations"]) == {"x", "y"} and set(shorter["multipliers"]) == {"lambda_1"}
    assert set(shorter["mu_zero"]) == {"accelerations", "multipliers"}
    for name, text in document["accelerations"].items():
        assert not _names(text) & {"u", "v"}, name  # the existing keys: fully expanded, in the coordinates
        assert {"u", "v"} <= _names(shorter["accelerations"][name])


def _names(text: str) -> set[str]:
    """The identifiers in an expression printed by holocon (dot(q) counted as q's name)."""
    return set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", text)) - {"cos", "sin", "exp", "dot", "ddot", "t"}


def test_json_of_a_system_without_definitions_has_empty_abbreviations():
    result = invoke("derive", str(REPO / "systems" / "pendulum.yaml"), "-f", "json", "--no-cache")
    shorter = json.loads(result.output)["abbreviated"]
    assert shorter["definitions"] == {} and shorter["accelerations"] == {} and shorter["mu_zero"]["multipliers"] == {}


def test_latex_prints_the_definitions_and_typesets(tmp_path):
    result = invoke("derive", ELLIPSE, "-f", "latex", "--standalone", "--no-cache", "-s", "accelerations", "-s", "multipliers")
    assert result.exit_code == 0, result.output
    assert r"\dot{u}" in result.output and r"\text{written with the definitions } u, v" in result.output
    tex = tmp_path / "sections.tex"
    tex.write_text(result.output)
    done = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", tex.name], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stdout[-2000:]
    pages = subprocess.run(["pdfinfo", "sections.pdf"], cwd=tmp_path, capture_output=True, text=True, check=True).stdout
    assert int(next(line.split()[-1] for line in pages.splitlines() if line.startswith("Pages:"))) <= 2


def test_the_cache_keeps_the_abbreviated_forms(tmp_path, monkeypatch):
    monkeypatch.setenv("HOLOCON_CACHE_DIR", str(tmp_path))
    system = load_system(ELLIPSE)
    first = cached_derive(system)
    second = cached_derive(system)
    assert first.abbreviated and dict(second.abbreviated) == dict(first.abbreviated)


@pytest.mark.slow
def test_report_accelerations_and_multiplier_take_at_most_two_pages(tmp_path):
    output = tmp_path / "ellipse.pdf"
    done = run_holocon("report", ELLIPSE, "-o", str(output), "--t-end", "1", "--samples", "50", "-q", cache=tmp_path / "cache")
    assert done.returncode == 0, done.stderr
    pages = []
    page = 1
    while True:
        text = subprocess.run(["pdftotext", "-f", str(page), "-l", str(page), str(output), "-"], capture_output=True, text=True,
                              check=False)
        if text.returncode != 0 or page > 200:
            break
        pages.append(text.stdout)
        page += 1
        if page > int(_pages(output)):
            break
    first = next(i for i, text in enumerate(pages) if "Accelerations" in text)
    last = next(i for i, text in enumerate(pages) if "Constraint forces" in text)
    assert last - first + 1 <= 2


def _pages(pdf) -> str:
    info = subprocess.run(["pdfinfo", str(pdf)], capture_output=True, text=True, check=True).stdout
    return next(line.split()[-1] for line in info.splitlines() if line.startswith("Pages:"))
