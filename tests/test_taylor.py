"""The Taylor engine (heyoka.py): agreement with the DOP853 engine, batch independence, projection, failures per run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("heyoka", reason="the taylor engine needs heyoka (pip install '.[fast]'); .ci/run installs it")

from conftest import ABS_SPRING_TEXT, SYSTEM_FILES, SYSTEM_IDS, SYSTEMS_DIR
from helpers import batch_columns, file_state_batch

import holocon
from holocon.analysis.sweep import Engine, Outputs, Settings, execute, make_plan, prepare
from holocon.errors import UsageError
from holocon.io.load import load_system, load_system_text
from holocon.numeric.ensemble import BatchInput, _residuals, accelerations, integrate_batch, project
from holocon.numeric.taylor import (
    CHECK_INTERVALS,
    build_taylor,
    check_grid,
    eliminate,
    integrate_batch_taylor,
    project_compiled,
    sample_layout,
)

TIMES = np.linspace(0.0, 2.0, 21)
MUS = [0.0, 0.05, 0.1, 0.2, 0.35, 0.5]


@pytest.fixture(scope="module")
def pendulum():
    """The pendulum prepared for the taylor engine (heyoka's JIT for it: a fraction of a second)."""
    return prepare(load_system(SYSTEMS_DIR / "pendulum.yaml"), use_cache=False, numeric="taylor")


def test_the_elimination_solves_the_augmented_system():
    """The fixed-order elimination on numpy arrays against LAPACK, for a full SPD M and a full-rank J (many at once)."""
    rng = np.random.default_rng(3)
    n, m, count = 4, 2, 50
    size = n + m
    matrices, rights = np.zeros((count, size, size)), rng.normal(size=(count, size))
    for b in range(count):
        a = rng.normal(size=(n, n))
        matrices[b, :n, :n] = a @ a.T + n * np.eye(n)
        jacobian = rng.normal(size=(m, n))
        matrices[b, n:, :n], matrices[b, :n, n:] = jacobian, -jacobian.T
    pattern = [i * size + j for i in range(size) for j in range(size) if matrices[0, i, j] != 0]
    entries = [matrices[:, i // size, i % size] for i in pattern]
    solution, pivots = eliminate(entries, list(rights.T), pattern, size)
    expected = np.linalg.solve(matrices, rights[..., None])[..., 0]
    assert np.allclose(np.array(solution).T, expected, rtol=1e-10, atol=1e-12)
    assert (np.array(pivots) > 0).all()  # M's pivots, then the Schur complement J M^-1 J^T's


def test_the_check_grid_keeps_the_samples_and_bounds_the_interval():
    ends = np.array([0.0, 10.0])
    grid, rows = check_grid(ends)
    assert len(grid) == CHECK_INTERVALS + 1 and grid[rows].tolist() == [0.0, 10.0]
    assert np.all(np.diff(grid) > 0)
    grid, rows = check_grid(TIMES)
    assert (grid[rows] == TIMES).all() and len(grid) - 1 >= CHECK_INTERVALS


def test_agrees_with_the_dop853_engine(pendulum):
    batch = file_state_batch(pendulum, MUS)
    reference = integrate_batch(pendulum.model, batch, TIMES, constraints=pendulum.constraints)
    result = integrate_batch_taylor(pendulum.compiled, batch, TIMES, constraints=pendulum.constraints)
    assert result.messages == reference.messages == ("",) * len(MUS)
    assert np.ptp(result.q[-1], axis=1).max() > 1e-3  # the runs move, and differently
    for ours, theirs in ((result.q, reference.q), (result.qd, reference.qd), (result.multipliers, reference.multipliers)):
        assert np.all(np.abs(ours - theirs) <= 1e-8 * np.maximum(1.0, np.abs(theirs)))
    assert (result.reached == len(TIMES)).all() and (result.steps > 0).all()
    assert (result.q[0] == batch.q0).all()  # the first sample is the initial state as given
    assert pendulum.compiled.compile_seconds > 0


def test_output_is_byte_identical_whatever_the_batch(pendulum):
    """Lanes of one SIMD batch are independent: alone, in other company or padded, a run gets the same bits."""
    batch = file_state_batch(pendulum, MUS + [0.7, 0.9, 1.2])
    whole = integrate_batch_taylor(pendulum.compiled, batch, TIMES, constraints=pendulum.constraints)
    for runs in ([4], [8, 1, 0], list(range(9))[::-1]):
        part = integrate_batch_taylor(pendulum.compiled, batch_columns(batch, runs), TIMES, constraints=pendulum.constraints)
        for name in ("q", "qd", "multipliers"):
            assert getattr(part, name).tobytes() == getattr(whole, name)[:, :, runs].tobytes(), name
        for name in ("position_residual", "velocity_residual", "steps", "projections"):
            assert getattr(part, name).tobytes() == getattr(whole, name)[runs].tobytes(), name


@pytest.mark.parametrize("name", ["double-pendulum", "four-bar", "triangle", "rotating-wire"])
def test_the_compiled_projection_is_ensemble_project(name):
    """The samples function's Gauss-Newton and velocity steps and multipliers against ensemble.project and accelerations.

    Off-manifold states (positions 1e-9, 1e-6 and 0 away, velocities 1e-2 away) at several times, m = 2 and 3 and a
    time-dependent constraint; a NaN column is handed back to ensemble.project, an inactive column left alone.
    """
    prepared = prepare(load_system(SYSTEMS_DIR / f"{name}.yaml"), use_cache=False, numeric="taylor")
    model, taylor = prepared.model, prepared.compiled
    n, m = model.n, model.m
    batch = file_state_batch(prepared, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7])
    count = batch.mu.shape[0]
    rng = np.random.default_rng(25)
    offsets = np.array([1e-9, 1e-6, 0.0, 1e-9, 1e-6, 0.0, 1e-9, 0.0])
    q = batch.q0 + offsets * rng.standard_normal((n, count))
    qd = batch.qd0 + 1e-2 * rng.standard_normal((n, count))
    q[:, -1] = np.nan
    t = np.linspace(0.0, 1.4, count)
    y = np.concatenate([q, qd])
    runs = np.arange(count)
    pars = taylor.pars("samples", batch, runs)
    values = taylor.evaluate("samples", y, t, pars)
    active = np.ones(count, dtype=bool)
    active[-2] = False
    before = y[:, -2].copy()
    unusable = project_compiled(taylor, t, pars, y, values, active)
    assert unusable.tolist() == [False] * (count - 1) + [True]
    assert y[:, -2].tolist() == before.tolist()
    expected_q, expected_qd, ok = project(model, prepared.constraints, t, q, qd, batch.p)
    assert ok[:-1].all()
    good = slice(0, count - 2)
    scale = np.maximum(1.0, np.abs(expected_qd[:, good]))
    assert np.all(np.abs(y[:n, good] - expected_q[:, good]) <= 1e-12 * np.maximum(1.0, np.abs(expected_q[:, good])))
    assert np.all(np.abs(y[n:, good] - expected_qd[:, good]) <= 1e-12 * scale)
    assert np.abs(y[n:, good] - qd[:, good]).max() > 1e-4  # the velocities did move
    _, lam, regular = accelerations(model, t, expected_q, expected_qd, batch.mu, batch.p)
    ours = values[sample_layout(n, m)["projected_multipliers"]]
    assert regular[good].all()
    assert np.all(np.abs(ours[:, good] - lam[:, good]) <= 1e-12 * np.maximum(1.0, np.abs(lam[:, good])))


def test_a_columns_bits_do_not_depend_on_its_place_in_the_call():
    """heyoka evaluates a partial SIMD batch by scalar code (its cos differs in the last bit): columns are padded to whole batches.

    circling-pivot's constraint has cos(omega t); without the padding 4 of these 101 columns alone differ from the whole call.
    """
    prepared = prepare(load_system(SYSTEMS_DIR / "circling-pivot.yaml"), use_cache=False, numeric="taylor")
    taylor, n = prepared.compiled, prepared.model.n
    rng = np.random.default_rng(26)
    count = 101
    y, t = rng.standard_normal((2 * n, count)), rng.uniform(0.0, 3.0, count)
    batch = BatchInput(rng.uniform(0.0, 0.5, count), rng.uniform(0.5, 2.0, (len(prepared.system.parameters), count)), y[:n], y[n:])
    pars = taylor.pars("samples", batch, np.arange(count))
    whole = taylor.evaluate("samples", y, t, pars)
    for k in range(count):
        alone = taylor.evaluate("samples", y[:, k : k + 1], t[k : k + 1], None if pars is None else pars[:, k : k + 1])
        assert alone.tobytes() == np.ascontiguousarray(whole[:, k : k + 1]).tobytes(), k


def test_a_drifting_run_is_projected_and_restarted(pendulum):
    """At a loose tolerance the residuals pass the bound between checks: restarts from projected states, residuals kept small."""
    batch = file_state_batch(pendulum, [0.0, 0.2])
    times = np.linspace(0.0, 10.0, 6)  # few samples: the check grid's intermediate rows do the checking
    loose = integrate_batch_taylor(pendulum.compiled, batch, times, rtol=1e-6, constraints=pendulum.constraints)
    assert loose.messages == ("", "") and (loose.projections > 0).all()
    assert (loose.position_residual > 1e-10).all()  # measured before the projections: the bound was passed
    n = pendulum.model.n
    for sample in range(1, len(times)):
        t = np.full(2, times[sample])
        position, velocity = _residuals(pendulum.model, pendulum.constraints, t, loose.q[sample], loose.qd[sample], batch.p)
        assert (position <= 1e-8).all() and (velocity <= 1e-8).all()
    # the restarts keep the loose run near the default one (a run left alone would drift off the circle)
    tight = integrate_batch_taylor(pendulum.compiled, batch, times, constraints=pendulum.constraints)
    assert np.abs(loose.q - tight.q).max() < 1e-3
    assert loose.q.shape[1] == n


def test_a_failing_run_is_reported_alone(pendulum):
    """A run with a zero mass (M's pivot is zero) fails at the start in its own row; the others are as if alone."""
    batch = file_state_batch(pendulum, [0.0, 0.1, 0.2], overrides={1: {"m": 0.0}})
    result = integrate_batch_taylor(pendulum.compiled, batch, TIMES, constraints=pendulum.constraints)
    assert result.messages[0] == result.messages[2] == ""
    assert result.messages[1].startswith("the integration failed at t = 0: ") and "singular" in result.messages[1]
    assert result.reached.tolist() == [len(TIMES), 0, len(TIMES)] and np.isnan(result.q[:, :, 1]).all()
    alone = integrate_batch_taylor(pendulum.compiled, batch_columns(batch, [2]), TIMES, constraints=pendulum.constraints)
    assert alone.q.tobytes() == result.q[:, :, [2]].tobytes()
    # a start state that is not finite: the DOP853 engine's message, the others unaffected
    broken = BatchInput(batch.mu, batch.p, batch.q0.copy(), batch.qd0)
    broken.q0[0, 2] = np.nan
    ours = integrate_batch_taylor(pendulum.compiled, broken, TIMES, constraints=pendulum.constraints)
    theirs = integrate_batch(pendulum.model, broken, TIMES, constraints=pendulum.constraints)
    assert ours.messages[2] == theirs.messages[2] != "" and ours.messages[0] == ""
    assert ours.q[:, :, 0].tobytes() == result.q[:, :, 0].tobytes()


def test_a_function_heyoka_lacks_is_refused_by_name():
    system = load_system_text(ABS_SPRING_TEXT.encode("utf-8"), "abs-spring.yaml")
    model = prepare(system, use_cache=False).model
    assert "abs(" in model.code.sources["dynamics"] or "sign(" in model.code.sources["dynamics"]
    with pytest.raises(UsageError, match=r"call (abs|sign)\(\), which heyoka does not have.*the compiled or the dop853 engine"):
        build_taylor(model)


def test_without_heyoka_the_engine_is_a_usage_error(pendulum, monkeypatch):
    """An interpreter where `import heyoka` fails (a None entry in sys.modules makes it raise ImportError)."""
    import sys

    monkeypatch.setitem(sys.modules, "heyoka", None)
    with pytest.raises(UsageError, match=r"the taylor engine needs heyoka: pip install 'holocon\[fast\]'"):
        build_taylor(pendulum.model)


def test_heyoka_stores_no_machine_code_on_disk(pendulum):
    """heyoka 7's disk cache of compiled code is on by default: the engine switches it off (issue 25: no machine code across processes)."""
    import heyoka

    assert pendulum.compiled.integrator(1e-10) is not None
    assert heyoka.llvm_state.get_diskcache_enabled() is False


def _csv(system, tmp_path: Path, name: str, **options) -> bytes:
    plan = make_plan(system, mu="0,0.3", initial={"x": "0.2,0.5,0.8,2,0.95"}, settings=Settings(t_end=2.0, samples=11))
    path = tmp_path / name
    execute(system, plan, outputs=Outputs(path, "csv"), **options)
    return path.read_bytes()


@pytest.mark.slow  # two worker processes, each importing holocon and heyoka and JIT-compiling the pendulum (a few s)
def test_the_sweep_rows_are_the_same_bytes_for_any_batch_and_any_workers(tmp_path: Path) -> None:
    system = load_system(SYSTEMS_DIR / "pendulum.yaml")
    reference = _csv(system, tmp_path, "one-batch.csv", batch_size=512, engine=Engine(numeric="taylor"))
    assert reference.count(b"\n") == 11 and reference.count(b",failed,") == 2
    for size in (1, 3):
        assert _csv(system, tmp_path, f"batch-{size}.csv", batch_size=size, engine=Engine(numeric="taylor")) == reference
    assert _csv(system, tmp_path, "two-workers.csv", batch_size=2, engine=Engine(jobs=2, numeric="taylor")) == reference


def test_holocon_sweep_takes_the_engine() -> None:
    system = load_system(SYSTEMS_DIR / "pendulum.yaml")
    options = {"mu": "0,0.3", "initial": {"x": "0.2,0.5,0.8,2,0.95"}, "t_end": 2.0, "samples": 11}
    taylor = holocon.sweep(system, engine="taylor", **options)
    default = holocon.sweep(system, **options)
    assert taylor.engine == "taylor" and taylor.compile_seconds > 0
    assert taylor.runs["status"].tolist() == default.runs["status"].tolist()
    assert taylor.runs["message"].tolist() == default.runs["message"].tolist()
    for column in ("x", "y", "dot(x)", "dot(y)", "max_abs(lambda_1)"):
        a, b = taylor.runs[column].to_numpy(), default.runs[column].to_numpy()
        assert np.allclose(a, b, rtol=1e-8, atol=1e-8 * np.nanmax(np.abs(b)), equal_nan=True), column


@pytest.mark.slow  # heyoka's JIT and the DOP853 reference per shipped system: about 50 s on 2 workers (shaken-pendulum 11 s)
@pytest.mark.parametrize("path", SYSTEM_FILES, ids=SYSTEM_IDS)
def test_every_shipped_system_agrees_with_the_dop853_engine(path):
    """Issue 25's check on every shipped file, from its initial state at three mu: 1e-8, the same messages."""
    prepared = prepare(load_system(path), use_cache=False, numeric="taylor")
    batch = file_state_batch(prepared, [0.0, 0.1, 0.3])
    reference = integrate_batch(prepared.model, batch, TIMES, constraints=prepared.constraints)
    result = integrate_batch_taylor(prepared.compiled, batch, TIMES, constraints=prepared.constraints)
    assert (reference.reached == len(TIMES)).all()  # every run moves through the whole interval: the check is not empty
    assert result.messages == reference.messages
    assert (result.reached == reference.reached).all()
    for ours, theirs in ((result.q, reference.q), (result.qd, reference.qd), (result.multipliers, reference.multipliers)):
        finite = np.isfinite(theirs)
        assert (np.isfinite(ours) == finite).all()
        # measured at most 9.5e-9 (four-bar's multipliers), where against rtol 1e-13 the DOP853 engine's q is off by
        # 2e-9 and the Taylor engine's by 4e-10: the difference is mostly the DOP853 engine's own error
        assert np.all(np.abs(ours[finite] - theirs[finite]) <= 1e-8 * np.maximum(1.0, np.abs(theirs[finite])))
