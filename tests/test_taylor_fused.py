"""The Taylor engine's fused check: on the sample grid the samples function measures the rows, and its values are kept."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("heyoka", reason="the taylor engine needs heyoka (pip install '.[fast]'); .ci/run installs it")

from conftest import SYSTEMS_DIR
from helpers import batch_columns, file_state_batch

from holocon.analysis.sweep import prepare
from holocon.io.load import load_system
from holocon.numeric.taylor import (
    _copy_where,
    _integrate,
    _rows,
    check_grid,
    integrate_batch_taylor,
    sample_layout,
)

MUS = [0.0, 0.05, 0.1, 0.2, 0.35, 0.5, 0.7]


@pytest.fixture(scope="module")
def pendulum():
    return prepare(load_system(SYSTEMS_DIR / "pendulum.yaml"), use_cache=False, numeric="taylor")


@pytest.mark.parametrize("name", ["circling-pivot", "double-pendulum"])
def test_the_samples_function_measures_what_the_checks_function_does(name):
    """f, J qd + df/dt and the pivots from the samples function against the checks function, off the manifold too.

    The two compiled functions order some operations differently (measured: last-bit differences only); the check
    reads the samples function on the sample grid, the checks function on a refined one. circling-pivot's constraint
    depends on time.
    """
    prepared = prepare(load_system(SYSTEMS_DIR / f"{name}.yaml"), use_cache=False, numeric="taylor")
    taylor, n, m = prepared.compiled, prepared.model.n, prepared.model.m
    batch = file_state_batch(prepared, MUS)
    count = batch.mu.shape[0]
    rng = np.random.default_rng(13)
    y = np.concatenate([batch.q0 + 1e-3 * rng.standard_normal((n, count)), batch.qd0 + 1e-2 * rng.standard_normal((n, count))])
    t = np.linspace(0.0, 3.0, count)
    runs = np.arange(count)
    checks = taylor.evaluate("checks", y, t, taylor.pars("checks", batch, runs))
    samples = taylor.evaluate("samples", y, t, taylor.pars("samples", batch, runs))
    layout = sample_layout(n, m)
    assert np.abs(checks[:m]).min() > 1e-9  # off the manifold: the residuals are not rounding noise
    for ours, theirs in ((samples[layout["f"]], checks[:m]), (samples[layout["g"]], checks[m : 2 * m]),
                         (samples[layout["pivots"]], checks[2 * m :])):
        assert np.all(np.abs(ours - theirs) <= 1e-14 * np.maximum(1.0, np.abs(theirs)))


@pytest.mark.parametrize(("times", "rtol"), [(np.linspace(0.0, 2.0, 26), 1e-10), (np.linspace(0.0, 10.0, 6), 1e-6),
                                             (np.array([0.0, 10.0]), 1e-7)])
def test_the_kept_values_are_the_samples_function_at_the_stored_states(pendulum, times, rtol):
    """Bit for bit, after restarts too: on the sample grid, on a refined grid (checks between samples), an end-state sweep."""
    taylor = pendulum.compiled
    batch = file_state_batch(pendulum, MUS)
    count = batch.mu.shape[0]
    runs, messages = _integrate(taylor, batch, times, rtol, pendulum.constraints)
    assert messages == [""] * count
    if rtol > 1e-7:
        assert (runs.projections > 0).all()  # the restarts' propagations stored their rows
    _, sample_rows = check_grid(times)
    states = runs.states[:, sample_rows].reshape(2 * pendulum.model.n, -1)
    expected = taylor.evaluate("samples", states, np.repeat(times, count), taylor.pars("samples", batch, np.arange(count), len(times)))
    assert runs.values.reshape(len(expected), -1).tobytes() == np.ascontiguousarray(expected).tobytes()


def test_restarts_keep_the_output_independent_of_the_batch(pendulum):
    """The restart path's stored rows (a loose tolerance, few samples: restarts at the check grid's inner rows)."""
    batch = file_state_batch(pendulum, MUS)
    times = np.linspace(0.0, 10.0, 6)
    whole = integrate_batch_taylor(pendulum.compiled, batch, times, rtol=1e-6, constraints=pendulum.constraints)
    assert (whole.projections > 0).all()
    for runs in ([3], [6, 0, 2], [1, 4, 5]):
        part = integrate_batch_taylor(pendulum.compiled, batch_columns(batch, runs), times, rtol=1e-6, constraints=pendulum.constraints)
        for name in ("q", "qd", "multipliers"):
            assert getattr(part, name).tobytes() == getattr(whole, name)[:, :, runs].tobytes(), name
        for name in ("position_residual", "velocity_residual", "steps", "projections"):
            assert getattr(part, name).tobytes() == getattr(whole, name)[runs].tobytes(), name


@pytest.mark.parametrize("unselected", [0, 3, 60, 900])
def test_copy_where_is_copyto(unselected):
    rng = np.random.default_rng(unselected)
    target, source = rng.standard_normal((3, 1000)), rng.standard_normal((3, 1000))
    source[1, ::7] = np.nan
    where = np.ones(1000, dtype=bool)
    where[rng.choice(1000, unselected, replace=False)] = False
    expected = target.copy()
    np.copyto(expected, source, where=where)
    _copy_where(target, source, where)
    assert target.tobytes() == expected.tobytes()


def test_evaluate_into_an_output_array(pendulum):
    """`out` receives the same bits as a fresh evaluation, padded (a partial SIMD batch) or written by heyoka directly."""
    taylor, n = pendulum.compiled, pendulum.model.n
    rng = np.random.default_rng(7)
    for count in (8, 9):
        batch = file_state_batch(pendulum, list(rng.uniform(0.0, 1.0, count)))
        y = np.concatenate([batch.q0, batch.qd0]) + 1e-3 * rng.standard_normal((2 * n, count))
        pars, t = taylor.pars("samples", batch, np.arange(count)), np.linspace(0.0, 1.0, count)
        fresh = taylor.evaluate("samples", y, t, pars)
        out = np.full_like(fresh, np.nan)
        assert taylor.evaluate("samples", y, t, pars, out=out) is out
        assert out.tobytes() == np.ascontiguousarray(fresh).tobytes()


def test_rows_by_a_slice_is_the_fancy_index():
    states = np.arange(2 * 31 * 5, dtype=float).reshape(2, 31, 5)
    for rows in (np.arange(31), np.arange(11) * 3, np.array([0, 30]), np.array([0]), np.array([0, 2, 7])):
        picked = _rows(states, rows)
        assert picked.tobytes() == states[:, rows].tobytes() and not np.shares_memory(picked, states)
