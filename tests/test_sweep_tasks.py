"""What a sweep's Dask task carries: its runs' indices (a range where consecutive), rebuilt on the worker from the
plan sent once, the same runs iter_runs makes for a grid, a zip and a random sample."""

from __future__ import annotations

import pickle

import pytest
from conftest import SYSTEMS_DIR

from holocon.analysis.sweep import _indices, make_plan
from holocon.io.load import load_system


@pytest.fixture(scope="module")
def pendulum():
    return load_system(SYSTEMS_DIR / "pendulum.yaml")


@pytest.mark.parametrize("combine", ["grid", "zip", "random"])
def test_runs_at_their_indices_are_the_runs_of_the_plan(pendulum, combine: str) -> None:
    options = {"zip": {"zipped": True}, "random": {"random": 13, "seed": 5}}.get(combine, {})
    plan = make_plan(pendulum, mu="0:1:3", parameters={"g": "9,10,11"}, initial={"x": "0.1,0.2,0.3"}, **options)
    runs = list(plan.iter_runs())
    assert len(runs) == {"grid": 27, "zip": 3, "random": 13}[combine]
    assert plan.runs_at(range(len(runs))) == runs
    assert plan.runs_at([len(runs) - 1, 0]) == [runs[-1], runs[0]]


def test_a_batch_travels_as_a_range_of_indices(pendulum) -> None:
    plan = make_plan(pendulum, initial={"x": "0.1:0.9:1000"})
    runs = list(plan.iter_runs())
    assert _indices(runs[512:1000]) == range(512, 1000) and len(pickle.dumps(_indices(runs[512:1000]))) < 100
    assert _indices([runs[3], runs[7]]) == (3, 7)  # a resumed sweep's batch may skip runs
