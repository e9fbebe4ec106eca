"""A Floquet sweep that survives a failing value: marked in the table, the JSON and the plot, and it goes on."""

from __future__ import annotations

import cmath
import json
import math
from pathlib import Path

import pytest
from helpers import run_holocon

from holocon.analysis.linearize import SweepPoint, floquet_sweep, prepare
from holocon.io.load import load_system
from holocon.render.linearize import _log_scale, sweep_figure

FORCED = Path(__file__).resolve().parent / "systems" / "forced-oscillator.yaml"
# At w = 2 = sqrt(k/m) the undamped oscillator is resonant: its response grows like t, no periodic orbit exists.
RESONANCE = (
    "no periodic orbit found near x = 0: shooting over the period T = 3.14159 did not converge (|z(T) - z(0)| = 0.785);"
    " a Floquet multiplier is 1 (Phi - I is singular): the driving is resonant with a free motion"
)


@pytest.fixture(scope="module")
def sweep() -> tuple[SweepPoint, ...]:
    system = load_system(str(FORCED))
    return floquet_sweep(system, "w", [1.5, 2.0, 2.5], prepared=prepare(system))


def test_the_resonant_value_fails_and_the_others_are_analysed(sweep):
    assert [point.failed for point in sweep] == [False, True, False]
    assert [point.value for point in sweep] == [1.5, 2.0, 2.5]
    failed = sweep[1]
    assert failed.result is None and failed.error == RESONANCE and failed.hint == "start elsewhere with `about` NAME=VALUE"


def test_the_analysed_values_have_the_textbook_multipliers(sweep):
    # x'' + 4 x = F cos(w t): the monodromy matrix of the free part is a rotation by 2 T, multipliers exp(+-2 i T)
    for point in (sweep[0], sweep[2]):
        period = 2 * math.pi / point.value
        assert point.result.period == pytest.approx(period, rel=1e-12)
        expected = sorted([cmath.exp(2j * period), cmath.exp(-2j * period)], key=lambda v: v.imag)
        found = sorted(point.result.floquet_multipliers, key=lambda v: v.imag)
        assert all(abs(a - b) < 1e-8 for a, b in zip(found, expected))
        # the periodic orbit: x(t) = F cos(w t) / (k - m w**2), at rest at t = 0
        assert point.result.equilibrium["x"] == pytest.approx(0.5 / (4 - point.value ** 2), rel=1e-8)


def test_the_plot_marks_the_failed_value(sweep):
    figure = sweep_figure(sweep, "w")
    ax = figure.axes[0]
    assert [text.get_text() for text in ax.get_legend().get_texts()] == ["marginal", "failed (1 of 3)"]
    failed = next(line for line in ax.get_lines() if line.get_label() == "failed (1 of 3)")
    assert list(failed.get_xdata()) == [2.0]
    assert ax.get_yscale() == "linear"


def test_a_wide_range_of_moduli_gets_a_log_axis():
    assert _log_scale([1.0, 1.2, 260.0])  # one outlier would flatten a linear axis
    assert _log_scale([0.001, 1.0])
    assert not _log_scale([0.9, 1.0, 1.7])


@pytest.mark.slow
def test_command_line_table_warning_and_plot(tmp_path):
    plot = tmp_path / "w.png"
    done = run_holocon("linearize", str(FORCED), "--floquet", "--sweep-param", "w=1:3:5", "--plot", str(plot), "--no-cache",
                       text=True)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "           w       max |rho|  verdict"
    assert lines[3] == f"           2               -  failed: {RESONANCE.replace('`about`', '--about')}"
    assert [line.split()[-1] for line in lines[1:]] == ["marginal", "marginal", RESONANCE.split()[-1], "marginal", "marginal"]
    assert done.stderr == (
        f"{FORCED}: warning: the Floquet analysis failed at 1 of 5 values of w (marked 'failed' in the output and x in the"
        f" plot): w = 2: {RESONANCE}\n"
    )
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_command_line_json_has_a_status_per_value(tmp_path):
    done = run_holocon("linearize", str(FORCED), "--floquet", "--sweep-param", "w=1.5:2.5:3", "--plot", str(tmp_path / "w.png"),
                       "--format", "json", "--no-cache", "--quiet", text=True)
    assert done.returncode == 0, done.stderr
    document = json.loads(done.stdout)
    assert document["format"] == "holocon/linearizations" and document["sweep"] == "w" and document["failed"] == 1
    entries = document["linearizations"]
    assert [entry["status"] for entry in entries] == ["ok", "failed", "ok"]
    failed = {key: entries[1][key] for key in ("format", "system", "parameters", "status", "error", "hint")}
    assert failed == {"format": "holocon/linearization", "system": "forced-oscillator", "parameters": {"w": 2.0},
                      "status": "failed", "error": RESONANCE, "hint": "start elsewhere with --about NAME=VALUE"}
    assert "floquet_multipliers" not in entries[1]
    assert entries[0]["error"] is None and len(entries[0]["floquet_multipliers"]) == 2


@pytest.mark.slow
def test_command_line_fails_only_when_every_value_fails(tmp_path):
    plot = tmp_path / "w.png"
    done = run_holocon("linearize", str(FORCED), "--floquet", "--sweep-param", "w=2:2:2", "--plot", str(plot), "--no-cache",
                       text=True)
    assert done.returncode == 1
    assert done.stderr == (
        f"{FORCED}: error: the Floquet analysis failed at all 2 values of w; at w = 2: {RESONANCE}\n"
        "  hint: start elsewhere with --about NAME=VALUE\n"
    )
    assert done.stdout == "" and not plot.exists()
