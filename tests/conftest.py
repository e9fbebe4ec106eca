"""Shared test fixtures: the shipped systems, loaded and derived once per session."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest

from holocon.derive import derive
from holocon.load import load_system
from holocon.model import Derivation, System

REPO = Path(__file__).resolve().parent.parent
SYSTEMS_DIR = REPO / "systems"
SYSTEM_FILES = sorted(SYSTEMS_DIR.glob("*.yaml"))
SYSTEM_IDS = [path.stem for path in SYSTEM_FILES]


@functools.lru_cache(maxsize=None)
def loaded(path: str) -> System:
    """A shipped system, loaded once."""
    return load_system(path)


@functools.lru_cache(maxsize=None)
def derived(path: str) -> Derivation:
    """A shipped system, derived once with mu symbolic."""
    return derive(loaded(path))


@pytest.fixture(params=SYSTEM_FILES, ids=SYSTEM_IDS)
def system_path(request: pytest.FixtureRequest) -> Path:
    """Each file in systems/."""
    return request.param
