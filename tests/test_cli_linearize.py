"""`holocon linearize` end to end: text, JSON and LaTeX output, errors and exit statuses, the Floquet sweep plot."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import pytest
from helpers import invoke as invoke_cli
from helpers import run_holocon, working_directory


def holocon(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """A real `python -m holocon` process (no cache, so that nothing outside the test is touched)."""
    return run_holocon(*args, "--no-cache", cwd=cwd, env={"NO_COLOR": "1"}, text=True)


def invoke(*args: str):
    return invoke_cli(*args, "--no-cache", catch_exceptions=False)


@pytest.mark.slow
def test_pendulum_text_reports_equilibrium_matrices_modes_and_verdict():
    done = holocon("linearize", "pendulum", "--mu", "0.1")
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert "Equilibrium\n-----------\n  x = 0\n  y = -1\n" in out
    assert "  K = [ 9.81 ]" in out and "  M = [ 1 ]" in out and "  C = [ 0.1 ]" in out
    assert "natural frequencies at mu = 0 (rad/s): 3.13209" in out
    assert "eigenvalues of A at mu = 0.1: -0.05 - 3.13169 i, -0.05 + 3.13169 i" in out
    assert "stable: every eigenvalue has a negative real part" in out
    assert "Traceback" not in done.stderr


def test_double_pendulum_json_keys_and_values():
    result = invoke("linearize", "double-pendulum", "--format", "json", "--mu", "0")
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    assert document["format"] == "holocon/linearization" and document["system"] == "double-pendulum-cartesian"
    for key in ("equilibrium", "residual", "independent", "mass_matrix", "stiffness_matrix", "state_matrix", "natural_frequencies",
                "eigenvalues", "stable"):
        assert key in document
    assert document["independent"] == ["x1", "x2"]
    assert document["equilibrium"]["y2"] == pytest.approx(-2.0)
    g = 9.81  # unit masses and rods: omega**2 = (2 -+ sqrt(2)) g
    assert document["natural_frequencies"] == pytest.approx([math.sqrt((2 - math.sqrt(2)) * g), math.sqrt((2 + math.sqrt(2)) * g)])
    assert all(abs(re) < 1e-9 for re, im in document["eigenvalues"])  # mu = 0: on the imaginary axis
    assert document["stable"] is None and document["verdict"] == "marginal"
    assert "floquet_multipliers" not in document
    assert len(document["state_matrix"]) == 4 and all(isinstance(v, float) for row in document["state_matrix"] for v in row)


def test_spinning_hoop_json_is_symbolic_where_the_reduced_system_is_explicit():
    result = invoke("linearize", "spinning-hoop", "--about", "theta=0", "--format", "json")
    document = json.loads(result.stdout)
    assert document["route"] == "reduced" and document["symbolic"] is True
    assert document["stiffness_matrix"] == [["R*m*(-R*omega**2 + g)"]]
    assert document["state_matrix"] == [["0", "1"], ["omega**2 - g/R", "-mu"]]
    assert document["values"]["stiffness_matrix"][0][0] == pytest.approx(0.1 * 0.5 * (9.81 - 0.5 * 36))
    assert document["stable"] is False and document["natural_frequencies"] == [None]
    assert document["velocities"]["phi"] == pytest.approx(6.0)


@pytest.mark.slow
def test_disk_has_no_equilibrium_exit_1_and_nothing_on_stdout():
    done = holocon("linearize", "disk")
    assert done.returncode == 1
    assert done.stdout == ""
    assert "disk: error: 'disk-on-incline' has no equilibrium" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.slow
@pytest.mark.parametrize("args, message", [
    (["linearize", "pendulum", "--about", "q=1"], "--about q: 'pendulum-cartesian' has no coordinate 'q'"),
    (["linearize", "pendulum", "--about", "x"], "is not NAME=VALUE"),
    (["linearize", "pendulum", "--sweep-param", "l=1:2:3", "--plot", "x.png"], "--sweep-param needs --floquet"),
    (["linearize", "pendulum", "--floquet", "--sweep-param", "l=1:2"], "is not NAME=LO:HI:N"),
    (["linearize", "pendulum", "--standalone"], "--standalone applies to --format latex only"),
    (["linearize", "shaken-pendulum", "--floquet", "--sweep-param", "w=1:2:3", "--plot", "x.png"], "has no parameter 'w'"),
])
def test_wrong_command_lines_exit_2(args, message, tmp_path):
    done = holocon(*args, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "x.png").exists()


@pytest.mark.slow
def test_periodic_driving_without_floquet_is_explained():
    done = holocon("linearize", "varying-length")
    assert done.returncode == 1
    assert "depend on t periodically" in done.stderr and "--floquet" in done.stderr


@pytest.mark.slow
def test_floquet_json_and_sweep_plot(tmp_path):
    result = invoke("linearize", "shaken-pendulum", "--floquet", "--about", "x=0", "--about", "y=0.55", "--format", "json")
    document = json.loads(result.stdout)
    assert document["period"] == pytest.approx(2 * math.pi / 200)
    assert len(document["floquet_multipliers"]) == 2 and document["stable"] is True  # the file's mu = 0.05 damps it
    plot = tmp_path / "kapitza.png"
    done = holocon("linearize", "shaken-pendulum", "--floquet", "--about", "x=0", "--about", "y=0.55", "--mu", "0",
                   "--sweep-param", "nu=30:150:3", "--plot", str(plot))
    assert done.returncode == 0, done.stderr
    rows = done.stdout.splitlines()[1:]
    assert [row.split()[-1] for row in rows] == ["unstable", "marginal", "marginal"]  # nu = 30, 90, 150: threshold ~63
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_latex_standalone_compiles(tmp_path):
    result = invoke("linearize", "spinning-hoop", "--format", "latex", "--standalone", "--about", "theta=1")
    assert result.exit_code == 0
    (tmp_path / "hoop.tex").write_text(result.stdout)
    done = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "hoop.tex"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stdout[-2000:]


@pytest.mark.slow
def test_every_linearize_json_key_is_in_the_reference(tmp_path: Path) -> None:
    import re

    from holocon.io.load import load_system
    from tests.test_docs import JSON_REFERENCE, _data_names, _document_keys

    keys: set[str] = set()
    for args in (["pendulum"], ["spinning-hoop"], ["shaken-pendulum", "--floquet", "--about", "x=0", "--about", "y=0.55"],
                 ["shaken-pendulum", "--floquet", "--about", "x=0", "--about", "y=0.55", "--sweep-param", "nu=90:100:2",
                  "--plot", "unused.png"]):
        with working_directory(tmp_path):
            result = invoke("linearize", *args, "--format", "json")
            assert result.exit_code == 0, result.output
        keys |= _document_keys(json.loads(result.stdout), _data_names(load_system(args[0])), set())
    reference = JSON_REFERENCE.read_text(encoding="utf-8")
    documented = set(re.findall(r'`"?([A-Za-z_][A-Za-z0-9_]*)"?`', reference)) | set(re.findall(r'"([A-Za-z_]\w*)":', reference))
    assert sorted(keys - documented) == [], "document these keys in docs/json-output.md"
