"""holocon: equations of motion of systems with time-dependent holonomic constraints.

Data flows one way: load (YAML -> System) -> derive (System -> Derivation) -> solve (-> Solution)
-> render (text, LaTeX, JSON).
"""

import importlib
import os
import sys
import types


class _CallableModule(types.ModuleType):
    """The module holocon.solve, callable as its own solve function: holocon.solve(system, ...)."""

    def __call__(self, system, /, *args, **kwargs):
        if isinstance(system, (str, os.PathLike)):  # a path or a built-in name (loading it imports sympy)
            system = importlib.import_module("holocon.load").as_system(system)
        return self.solve(system, *args, **kwargs)


class _Package(types.ModuleType):
    """The holocon package: whichever way holocon.solve is imported, the name stays callable."""

    def __setattr__(self, name: str, value: object) -> None:
        # the import system binds a submodule on its package with setattr once it has run
        if name == "solve" and isinstance(value, types.ModuleType) and not isinstance(value, _CallableModule):
            value.__class__ = _CallableModule
        super().__setattr__(name, value)


# First, before any submodule is imported: `import holocon` stays free of numpy and scipy, which
# holocon.solve loads, so the solve function is reached lazily through __getattr__ below.
sys.modules[__name__].__class__ = _Package

from holocon.derive import derive, with_mu
from holocon.errors import DerivationError, HoloconError, SolveError, SystemFileError, UsageError
from holocon.expr import parse_expression, to_text
from holocon.load import as_system, builtin_systems, load_system, load_system_text
from holocon.model import Derivation, Parameter, Solution, System

__version__ = "0.1.0"


def __getattr__(name: str) -> object:
    """holocon.solve, imported on first use."""
    if name == "solve":
        return importlib.import_module("holocon.solve")
    raise AttributeError(f"module 'holocon' has no attribute '{name}'")


def __dir__() -> list[str]:
    return sorted({*globals(), "solve"})


__all__ = [
    "Derivation",
    "DerivationError",
    "HoloconError",
    "Parameter",
    "Solution",
    "SolveError",
    "System",
    "SystemFileError",
    "UsageError",
    "__version__",
    "as_system",
    "builtin_systems",
    "derive",
    "load_system",
    "load_system_text",
    "parse_expression",
    "solve",
    "to_text",
    "with_mu",
]
