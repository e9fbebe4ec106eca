"""Shared test fixtures: the shipped systems, loaded and derived once per session."""

from __future__ import annotations

import functools
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers import REPO, SYSTEMS_DIR

from holocon.io.load import load_system
from holocon.model import Derivation, System
from holocon.symbolic.derive import derive

__all__ = ["ABS_SPRING_TEXT", "PENDULUM_LENGTH_TEXT", "PENDULUM_TEXT", "REPO", "SYSTEMS_DIR", "SYSTEM_FILES", "SYSTEM_IDS", "derived", "loaded"]

SYSTEM_FILES = sorted(SYSTEMS_DIR.glob("*.yaml"))
SYSTEM_IDS = [path.stem for path in SYSTEM_FILES]


# A small valid system (a unit pendulum) that the loader and hostile-input tests break one line at a time.
PENDULUM_TEXT = """\
name: bob
coordinates: [x, y]
parameters:
  m: 1.0
  g: 9.81
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - x**2 + y**2 = 1
"""

# The same pendulum with its length a parameter l, for the initial-state tests (values off the circle).
PENDULUM_LENGTH_TEXT = """\
name: p
coordinates: [x, y]
parameters: {m: 1, l: 1, g: 9.81}
kinetic: m*(dot(x)**2 + dot(y)**2)/2
potential: m*g*y
constraints:
  - x**2 + y**2 = l**2
"""

# A spring whose potential calls Abs: heyoka has no abs(), so its compiled engines refuse it by name.
ABS_SPRING_TEXT = """\
name: abs-spring
coordinates: [x]
parameters:
  k: {value: 1.0}
kinetic: dot(x)**2/2
potential: k*Abs(x)**3
initial:
  x: 0.5
  dot(x): 0
"""


@functools.cache
def loaded(path: str) -> System:
    """A shipped system, loaded once."""
    return load_system(path)


@functools.cache
def derived(path: str) -> Derivation:
    """A shipped system, derived once with mu symbolic."""
    return derive(loaded(path))


@pytest.fixture(params=SYSTEM_FILES, ids=SYSTEM_IDS)
def system_path(request: pytest.FixtureRequest) -> Path:
    """Each file in systems/."""
    return request.param


@pytest.fixture(autouse=True, scope="session")
def _hermetic_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Point the derivation cache at a session directory, so tests never read or fill the user's cache."""
    previous = os.environ.get("HOLOCON_CACHE_DIR")
    os.environ["HOLOCON_CACHE_DIR"] = str(tmp_path_factory.mktemp("holocon-cache"))
    yield
    if previous is None:
        os.environ.pop("HOLOCON_CACHE_DIR", None)
    else:
        os.environ["HOLOCON_CACHE_DIR"] = previous
